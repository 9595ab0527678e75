"""Running sweeps: the same rows serially, on a LocalCluster and on a given scheduler; failing and diverging
runs as rows; a killed sweep resumed with only its missing runs; the command line."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytest.importorskip("pyarrow")

from comanip.cli.sweep import main
from comanip.sweep import load_sweep, read_results, run_sweep
from comanip.sweep.results import Journal
from comanip.sweep.runner import SweepInterrupted, _need_dask

TIMING = ("wall_time_s", "real_time_factor")

# 4 cases × 5 Monte-Carlo samples of sensor noise and seed = 20 runs of 1 s. "diverging": a 50-fold load
# swings the passive joint faster than the 1 rad/s allowed (the plant stops the run as diverged); "invalid":
# a negative LQR weight, which the controller refuses before the run.
SWEEP_20 = """
name = "acceptance"
scenario = "paper"
seed = 3
samples = 5

[set]
"run.duration" = 1.0

[[grid]]
name = "case"
keys = ["plant.mass_scale.load", "plant.max_velocity", "controller.Q[0]"]
labels = ["nominal", "heavy", "diverging", "invalid"]
values = [[1.0, 50.0, 1.0], [1.5, 50.0, 1.0], [50.0, 1.0, 1.0], [1.0, 50.0, -1.0]]

[[random]]
key = "sensor.noise"
distribution = "uniform"
low = 0.0
high = 0.5

[[random]]
key = "sensor.seed"
distribution = "seed"

[plot]
metrics = ["tracking_rms_rad[phi]", "sway_max_deg"]
"""


def write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def without_timing(rows):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in rows]


@pytest.fixture(scope="module")
def serial_20(tmp_path_factory):
    d = tmp_path_factory.mktemp("serial")
    spec = load_sweep(write(d, SWEEP_20))
    return spec, run_sweep(spec, d / "out", workers=0, progress=False)


def test_serial_sweep_has_a_row_per_run_with_failures_as_rows(serial_20):
    spec, res = serial_20
    rows = res.rows
    assert res.complete and res.ran == 20 and res.reused == 0
    assert [r["run"] for r in rows] == list(range(20))
    by_case = {c: [r for r in rows if r["case"] == c] for c in ("nominal", "heavy", "diverging", "invalid")}
    assert all(r["status"] == "completed" and r["error"] is None for c in ("nominal", "heavy") for r in by_case[c])
    for r in by_case["diverging"]:
        assert r["status"] == "diverged"
        assert "diverged" in r["error"] and "'phi'" in r["error"]
        assert r["sway_max_deg"] is not None  # the metrics up to the divergence
    for r in by_case["invalid"]:
        assert r["status"] == "failed" and "invalid controller.Q[0]" in r["error"] and r["sway_max_deg"] is None
    # parameters, metrics and timings are columns of the Parquet table, in run order
    table = read_results(res.directory)
    assert without_timing(table) == without_timing(rows)
    for col in ("run_id", "case", "plant.mass_scale.load", "sensor.noise", "sensor.seed", "status", "error",
                "wall_time_s", "tracking_rms_rad[theta]", "tracking_rms_rad[phi]", "peak_torque[theta]"):
        assert col in table[0]
    assert all(r["wall_time_s"] > 0 for r in table)
    assert (res.directory / "runs.jsonl").is_file() and (res.directory / "sweep.toml").read_text() == spec.text
    # the noise draws differ between samples, and are the same for every case
    noise = [[r["sensor.noise"] for r in by_case[c]] for c in by_case]
    assert len(set(noise[0])) == 5 and all(n == noise[0] for n in noise)


def test_local_cluster_and_scheduler_give_exactly_the_serial_rows(serial_20, tmp_path):
    pytest.importorskip("dask.distributed")
    from comanip.sweep.runner import local_cluster

    spec, serial = serial_20
    local = run_sweep(spec, tmp_path / "local", workers=2, progress=False)
    assert local.mode.startswith("local Dask cluster (2 worker")
    assert without_timing(local.rows) == without_timing(serial.rows)
    assert without_timing(read_results(tmp_path / "local")) == without_timing(serial.rows)
    with local_cluster(2) as cluster:  # an existing scheduler, reached by its address
        remote = run_sweep(spec, tmp_path / "remote", scheduler=cluster.scheduler_address, progress=False)
    assert remote.mode.startswith("Dask scheduler tcp://")
    assert without_timing(remote.rows) == without_timing(serial.rows)


def test_short_runs_go_several_to_a_dask_task_and_fewer_towards_the_end():
    from comanip.sweep.runner import TASK_SECONDS, batch_size

    tenth = TASK_SECONDS / 10
    assert batch_size([], 100, 2) == 1  # nothing known yet
    assert batch_size([tenth] * 5, 100, 2) == 10  # TASK_SECONDS of runs
    assert batch_size([tenth] * 3 + [50 * tenth] * 2, 100, 2) == 10  # the median: one slow run changes nothing
    assert batch_size([tenth] * 5, 12, 2) == 3  # half of each thread's share of the 12 left
    assert batch_size([tenth] * 5, 3, 2) == 1
    assert batch_size([3 * TASK_SECONDS], 100, 2) == 1  # long runs: one per task


SWEEP_12 = """
name = "resume"
scenario = "paper"

[set]
"run.duration" = 1.5

[[grid]]
key = "plant.mass_scale.load"
linspace = [0.5, 2.0, 12]
"""


def journal_ids(directory: Path) -> list[str]:
    lines = (directory / "runs.jsonl").read_text().splitlines()
    return [json.loads(ln)["run_id"] for ln in lines]


def test_a_killed_sweep_resumes_with_only_the_missing_runs(tmp_path):
    pytest.importorskip("dask.distributed")
    path = write(tmp_path, SWEEP_12)
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "comanip.sweep", str(path), "--out", str(out), "--workers", "2",
                             "-q", "--no-plot"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "runs.jsonl").is_file() and len(journal_ids(out)) >= 4:
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.stderr.read().decode()
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver and its worker processes, at once
        proc.wait()
    done = journal_ids(out)
    assert 4 <= len(done) < 12
    assert not (out / "results.parquet").exists()  # killed: no table yet, the journal has what finished

    spec = load_sweep(path)
    res = run_sweep(spec, out, workers=0, progress=False)  # resumed in another mode: the ids are the same
    assert res.reused == len(done) and res.ran == 12 - len(done)
    ids = journal_ids(out)
    assert len(ids) == len(set(ids)) == 12 and ids[: len(done)] == done
    assert [r["run"] for r in res.rows] == list(range(12)) and all(r["status"] == "completed" for r in res.rows)
    again = run_sweep(spec, out, workers=0, progress=False)
    assert again.ran == 0 and again.reused == 12 and len(journal_ids(out)) == 12


def test_sigint_stops_a_serial_sweep_keeping_what_finished(tmp_path):
    path = write(tmp_path, SWEEP_12.replace('"run.duration" = 1.5', '"run.duration" = 1.0'))
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "comanip.sweep", str(path), "--out", str(out), "--workers", "0",
                             "-q", "--no-plot"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / "runs.jsonl").is_file() and len(journal_ids(out)) >= 2:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "run the same command again" in err
    rows = read_results(out)  # the table of what finished is written on the way out
    assert 2 <= len(rows) < 12 and all(r["status"] == "completed" for r in rows)
    assert len(journal_ids(out)) == len(rows)


def test_command_line_prints_a_summary_and_draws_the_plot(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    path = write(tmp_path, """
        name = "cli"
        scenario = "paper"
        [set]
        "run.duration" = 0.5
        [[grid]]
        key = "plant.mass_scale.load"
        values = [1.0, 2.0]
        [[grid]]
        key = "controller.R[0]"
        values = [1e-9, -1.0]
    """)
    out = tmp_path / "res"
    assert main([str(path), "--out", str(out), "--workers", "0", "-q"]) == 0
    text = capsys.readouterr()
    assert "cli: 4 of 4 runs (2 completed, 2 failed)" in text.out
    assert "runs that did not complete:" in text.out and "invalid controller.R[0]" in text.out
    assert (out / "plot.png").stat().st_size > 10_000 and (out / "summary.txt").is_file()
    assert "running 4 of 4 runs, serial" in text.err
    assert main([str(path), "--out", str(out), "--workers", "0", "-q", "--no-plot"]) == 0
    assert "all 4 runs already in" in capsys.readouterr().err
    assert main([str(path), "--dry-run"]) == 0
    assert "4 runs (4 grid points × 1 samples)" in capsys.readouterr().out


def test_command_line_errors_are_one_line(tmp_path, capsys):
    assert main([str(tmp_path / "missing.toml")]) == 2
    assert capsys.readouterr().err.startswith("comanip: error: sweep file not found")
    bad = write(tmp_path, '[[grid]]\nkey = "plant.mas_scale.load"\nvalues = [1]\n')
    assert main([str(bad)]) == 2
    err = capsys.readouterr().err
    assert "grid[0].key" in err and "mass_scale" in err and "Traceback" not in err
    assert main([str(bad), "--workers", "2", "--scheduler", "tcp://x:1"]) == 2


def test_without_dask_the_error_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(Exception, match=r"pip install 'comanip\[sweep\]'"):
        _need_dask()


def test_journal_drops_a_line_cut_short_by_a_kill(tmp_path):
    j = Journal(tmp_path)
    j.open()
    j.append({"run_id": "a", "status": "completed"})
    j.append({"run_id": "b", "status": "interrupted"})
    j.close()
    with open(tmp_path / "runs.jsonl", "a") as f:
        f.write('{"run_id": "c", "sta')
    assert set(j.read()) == {"a", "b"}
    j.open()
    j.append({"run_id": "d", "status": "failed"})
    j.close()
    assert set(j.read()) == {"a", "b", "d"}
    assert (tmp_path / "runs.jsonl").read_text().count("\n") == 3


def test_a_second_sweep_on_the_same_directory_is_refused(tmp_path):
    spec = load_sweep(write(tmp_path, SWEEP_12))
    with Journal(tmp_path / "out").lock(), pytest.raises(Exception, match="another sweep is writing"):
        run_sweep(spec, tmp_path / "out", workers=0)


def test_interrupted_error_says_how_to_resume(tmp_path):
    e = SweepInterrupted(3, 10, tmp_path)
    assert "3 of 10" in str(e) and "only the missing" in str(e)


def test_registered_in_the_comanip_command_line(capsys):
    from comanip import cli

    with pytest.raises(SystemExit) as e:
        cli.main(["sweep", "--help"])
    assert e.value.code == 0 and "--scheduler ADDRESS" in capsys.readouterr().out
