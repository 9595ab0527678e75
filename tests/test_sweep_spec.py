"""Sweep files: keys, grids, random draws, run ids (no simulation, no Dask)."""

from __future__ import annotations

import math
import statistics
import subprocess
import sys
from pathlib import Path

import pytest

from comanip.scenario import ScenarioError, load_scenario, paper_scenario_path
from comanip.sweep.parse import load_sweep, parse_sweep
from comanip.sweep.spec import SweepError, apply_values, parse_key

ROOT = Path(__file__).resolve().parents[1]


def sweep(**data):
    return parse_sweep({"scenario": "paper", **data})


def test_parse_key_addresses_fields_table_entries_and_list_items():
    assert parse_key("run.duration") == ("run", "duration", None, None)
    assert parse_key("plant.mass_scale.load") == ("plant", "mass_scale", "load", None)
    assert parse_key("controller.Q[1]") == ("controller", "Q", None, 1)
    with pytest.raises(SweepError, match=r"has no key 'mas_scale'.*mass_scale"):
        parse_key("plant.mas_scale.load")
    with pytest.raises(SweepError, match=r"unknown section 'plnt'.*plant"):
        parse_key("plnt.damping")
    with pytest.raises(SweepError, match=r"run.duration is not a table"):
        parse_key("run.duration.x")
    with pytest.raises(SweepError, match=r"controller.v0 is not a list"):
        parse_key("controller.v0[0]")


def test_apply_values_merges_table_entries_and_replaces_list_items():
    base = load_scenario(paper_scenario_path()).with_values({"plant.damping": {"theta": 0.1}})
    s = apply_values(base, {"plant.damping.phi": 0.5, "plant.mass_scale.load": 1.5, "controller.Q[1]": 2.0,
                            "plant.initial_error": [0, "5deg"]})
    assert s.plant.damping == {"theta": 0.1, "phi": 0.5}
    assert s.plant.mass_scale == {"load": 1.5}
    assert s.controller.Q == (1.0, 2.0, 1e-8, 1e-1)
    assert s.plant.initial_error == (0.0, math.radians(5))
    with pytest.raises(ScenarioError, match=r"sensor.noise.*≥ 0"):
        apply_values(base, {"sensor.noise": -1.0})
    with pytest.raises(SweepError, match="4 items"):
        apply_values(base, {"controller.Q[7]": 1.0})


def test_grid_is_a_product_first_axis_slowest_with_spaces_and_zipped_keys():
    s = sweep(grid=[
        {"key": "plant.mass_scale.load", "linspace": [0.5, 2.0, 4]},
        {"name": "weights", "keys": ["controller.Q", "controller.R"], "labels": ["a", "b"],
         "values": [[[1, 0, 0, 0], [1e-9]], [[2, 0, 0, 0], [1e-8]]]},
    ])
    runs = s.runs()
    assert len(s) == len(runs) == 8 and s.points == 8
    assert [r.params["plant.mass_scale.load"] for r in runs] == [0.5, 0.5, 1.0, 1.0, 1.5, 1.5, 2.0, 2.0]
    assert [r.labels["weights"] for r in runs[:2]] == ["a", "b"]
    assert runs[1].params["controller.R"] == [1e-8]
    assert [r.index for r in runs] == list(range(8))
    geo = sweep(grid=[{"key": "controller.v0", "geomspace": [0.01, 0.1, 3]}]).runs()
    assert [r.params["controller.v0"] for r in geo] == pytest.approx([0.01, math.sqrt(0.001), 0.1], rel=1e-12)
    assert geo[-1].params["controller.v0"] == 0.1
    log = sweep(grid=[{"key": "controller.v0", "logspace": [-2, -1, 2]}]).runs()
    assert [r.params["controller.v0"] for r in log] == pytest.approx([0.01, 0.1], rel=1e-12)


def test_random_draws_depend_on_seed_sample_and_key_only():
    draws = [{"key": "plant.damping.phi", "distribution": "uniform", "low": 0.0, "high": 0.5},
             {"key": "sensor.seed", "distribution": "seed"}]
    a = sweep(seed=7, samples=50, random=draws, grid=[{"key": "controller.v0", "values": [0.1, 0.2]}])
    runs = a.runs()
    first, second = runs[:50], runs[50:]
    # common random numbers: every grid point sees the same draws
    assert [r.params["plant.damping.phi"] for r in first] == [r.params["plant.damping.phi"] for r in second]
    assert all(0.0 <= r.params["plant.damping.phi"] <= 0.5 for r in runs)
    assert len({r.params["sensor.seed"] for r in runs}) == 50
    # the same file gives the same draws (and ids); another seed, other draws
    assert [r.run_id for r in a.runs()] == [r.run_id for r in runs]
    b = sweep(seed=8, samples=50, random=draws, grid=[{"key": "controller.v0", "values": [0.1, 0.2]}])
    assert [r.params for r in b.runs()] != [r.params for r in runs]
    # adding a draw leaves the others as they were
    c = sweep(seed=7, samples=50, random=[*draws, {"key": "sensor.noise", "distribution": "uniform", "low": 0,
                                                    "high": 1}],
              grid=[{"key": "controller.v0", "values": [0.1, 0.2]}])
    assert [r.params["plant.damping.phi"] for r in c.runs()] == [r.params["plant.damping.phi"] for r in runs]
    # a run's id does not depend on its place: extending the grid keeps the ids of the existing runs
    d = sweep(seed=7, samples=50, random=draws, grid=[{"key": "controller.v0", "values": [0.1, 0.2, 0.15]}])
    assert [r.run_id for r in d.runs()[:100]] == [r.run_id for r in runs]


def test_distributions_have_their_moments():
    def values(dist, **p):
        s = sweep(seed=1, samples=4000, random=[{"key": "sensor.noise", "distribution": dist, **p}])
        return [r.params["sensor.noise"] for r in s.runs()]

    n = values("normal", mean=1.0, std=0.2)
    assert statistics.fmean(n) == pytest.approx(1.0, abs=0.02)
    assert statistics.stdev(n) == pytest.approx(0.2, rel=0.05)
    clipped = values("normal", mean=0.0, std=1.0, low=0.0)
    assert min(clipped) == 0.0
    lu = values("loguniform", low=0.01, high=1.0)
    assert min(lu) >= 0.01 and max(lu) <= 1.0
    assert statistics.fmean(math.log10(x) for x in lu) == pytest.approx(-1.0, abs=0.03)
    ints = values("integers", low=2, high=4)
    assert set(ints) == {2, 3, 4} and all(isinstance(i, int) for i in ints)
    ch = values("choice", values=[0.1, 0.2])
    assert set(ch) == {0.1, 0.2}


def test_context_changes_every_id():
    grid = [{"key": "plant.mass_scale.load", "values": [1.0, 2.0]}]
    a = sweep(grid=grid)
    b = sweep(grid=grid, set={"run.duration": 5.0})
    assert {r.run_id for r in a.runs()}.isdisjoint({r.run_id for r in b.runs()})
    assert b.scenario.run.duration == 5.0
    assert b.scenario.output.mcap is None  # a sweep writes no per-run logs


@pytest.mark.parametrize(("data", "message"), [
    ({"grid": [{"key": "plant.mas_scale.load", "values": [1]}]}, r"grid\[0\].key.*has no key 'mas_scale'"),
    ({"grid": [{"key": "run.duration", "values": [1]}, {"key": "run.duration", "values": [2]}]}, "already swept"),
    ({"grid": [{"key": "run.duration"}]}, "exactly one of values"),
    ({"grid": [{"key": "run.duration", "values": [1], "linspace": [0, 1, 2]}]}, "exactly one of values"),
    ({"grid": [{"keys": ["controller.Q", "controller.R"], "values": [[1]]}]}, r"values\[0\].*a list of 2 values"),
    ({"grid": [{"key": "run.duration", "values": [1, 2], "labels": ["a"]}]}, "2 strings"),
    ({"random": [{"key": "sensor.noise", "distribution": "uniform", "low": 0, "high": 1}]}, "samples"),
    ({"samples": 3}, "identical runs"),
    ({"samples": 2, "random": [{"key": "sensor.noise", "distribution": "gauss"}]}, "one of 'uniform'"),
    ({"samples": 2, "random": [{"key": "sensor.noise", "distribution": "uniform", "low": 0}]}, "high.*required"),
    ({"samples": 2, "random": [{"key": "sensor.noise", "distribution": "uniform", "low": 0, "high": 1, "std": 1}]},
     "not a parameter of 'uniform'"),
    ({"samples": 2, "random": [{"key": "sensor.noise", "distribution": "loguniform", "low": 0, "high": 1}]}, "> 0"),
    ({"set": {"run.durashun": 1}}, r"set.run.durashun.*\[run\] has no key"),
    ({"set": {"run.duration": -1}}, "refuses it.*run.duration"),
    ({"plot": {"metrics": ["sway"]}}, "a metric"),
    ({"plot": {"x": "run.duration"}}, "one of the swept keys"),
    ({"scenario": "nope.toml"}, "no such scenario file"),
    ({"sed": 1}, "unknown key"),
    ({"grid": [{"keys": ["controller.Q", "controller.R"], "name": "status", "values": [[[1, 1, 1, 1], [1]]]}]},
     "not a column"),
])
def test_errors_name_the_key_and_say_what_is_allowed(data, message):
    with pytest.raises(SweepError, match=message):
        sweep(**data)


def test_list_items_need_the_list_in_the_base():
    with pytest.raises(SweepError, match=r"no plant.initial_error with an item 1.*\[set\]"):
        sweep(grid=[{"key": "plant.initial_error[1]", "values": ["1deg", "2deg"]}])
    s = sweep(set={"plant.initial_error": [0, 0]}, grid=[{"key": "plant.initial_error[1]", "values": ["2deg"]}])
    assert apply_values(s.scenario, s.runs()[0].params).plant.initial_error == (0.0, math.radians(2))


def test_the_example_sweep_file():
    s = load_sweep(ROOT / "examples" / "sweep_load_mass.toml")
    assert len(s) == 14 and s.scenario.name == "penducobot-paper"
    masses = sorted({2.0 * r.params["plant.mass_scale.load"] for r in s.runs()})
    assert masses == pytest.approx([1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0])
    assert {r.labels["weights"] for r in s.runs()} == {"Q1R1", "Q2R2"}


def test_scenario_path_is_relative_to_the_sweep_file(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "base.toml").write_text(paper_scenario_path().read_text())
    (tmp_path / "sub" / "s.toml").write_text('scenario = "base.toml"\n[set]\n"run.duration" = 2.0\n')
    s = load_sweep(tmp_path / "sub" / "s.toml")
    assert s.name == "s" and s.scenario.run.duration == 2.0 and len(s) == 1


def test_importing_the_command_imports_no_dask():
    code = ("import sys, comanip.cli.sweep, comanip.sweep; "
            "bad = [m for m in ('dask', 'distributed', 'pyarrow') if m in sys.modules]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_set_accepts_quoted_dotted_keys_and_subtables():
    a = sweep(set={"run.duration": 3.0, "plant.mass_scale.load": 1.5})
    b = sweep(set={"run": {"duration": 3.0}, "plant": {"mass_scale": {"load": 1.5}}})
    assert a.scenario == b.scenario and a.context_hash == b.context_hash
    assert a.scenario.run.duration == 3.0 and a.scenario.plant.mass_scale == {"load": 1.5}


def test_each_run_has_a_wall_clock_limit_from_its_duration_the_file_or_the_command_line():
    # the default: max(60 s, 20 × run.duration) of each run's own duration (the paper's base run lasts 20 s)
    s = sweep(grid=[{"key": "run.duration", "values": [1.0, 10.0, 20.0, 100.0]}])
    assert [s.run_limit(r) for r in s.runs()] == [60.0, 200.0, 400.0, 2000.0]
    base = sweep()
    assert base.scenario.run.duration == 20.0 and base.run_limit(base.runs()[0]) == 400.0
    assert "max(60 s, 20 × run.duration)" in base.limit_text() and "400 s" in base.limit_text()
    # the sweep file's run_timeout, then the command line's --run-timeout; 0 is no limit
    f = sweep(run_timeout=7, grid=[{"key": "run.duration", "values": [1.0, 100.0]}])
    assert [f.run_limit(r) for r in f.runs()] == [7.0, 7.0]
    assert [f.run_limit(r, 0.5) for r in f.runs()] == [0.5, 0.5]
    assert f.run_limit(f.runs()[0], 0) is None and sweep(run_timeout=0).run_limit(base.runs()[0]) is None
    assert "(run_timeout)" in f.limit_text() and "(--run-timeout)" in f.limit_text(0.5)
    # changing the limit keeps the run ids: a resume with a larger limit and --retry-failed finds its runs
    assert [r.run_id for r in f.runs()] == [r.run_id for r in sweep(
        grid=[{"key": "run.duration", "values": [1.0, 100.0]}]).runs()]


@pytest.mark.parametrize("value", [-1, "10", float("inf"), float("nan"), True])
def test_run_timeout_must_be_seconds(value):
    with pytest.raises(SweepError, match=r"invalid run_timeout"):
        sweep(run_timeout=value)


def test_describe_run_names_the_sweep_file_and_every_varied_key(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('scenario = "paper"\nseed = 2\nsamples = 2\n'
                    '[[grid]]\nname = "w"\nkeys = ["controller.Q", "controller.R"]\nlabels = ["a"]\n'
                    'values = [[[1.0, 2.0, 3.0, 4.0], [1e-9]]]\n'
                    '[[random]]\nkey = "sensor.seed"\ndistribution = "seed"\n')
    s = load_sweep(path)
    run = s.runs()[1]
    seed = run.params["sensor.seed"]
    assert s.describe_run(run) == (f"sweep {path}, run 1 (w = a; controller.Q = [1.0, 2.0, 3.0, 4.0], "
                                   f"controller.R = [1e-09], sensor.seed = {seed})")
    assert sweep().describe_run(sweep().runs()[0]) == "sweep 'sweep', run 0"
