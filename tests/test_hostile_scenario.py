"""Hostile scenario files, numbers and CSV recordings (issue 13 items 2 and 7): each is refused with one line
that names the key (by its scenario name), the file and the fix — through :func:`load_scenario` and through
``comanip simulate`` (exit 2, one stderr line, no traceback) — never a numpy allocation, an overflow or a
recursion traceback."""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
import types
import typing

import pytest

from comanip import cli
from comanip.exceptions import InvalidParameter
from comanip.scenario import (
    KEY_RANGES,
    MAX_DURATION,
    MAX_SCENARIO_BYTES,
    ScenarioError,
    check_duration,
    load_scenario,
    paper_scenario_path,
    parse_scenario,
)


def _simulate(capsys, *argv: str) -> tuple[int, list[str]]:
    """``comanip simulate ARGV``: the exit code and the lines it wrote to stderr."""
    code = cli.main(["simulate", "-q", *argv])
    err = capsys.readouterr().err
    return code, err.splitlines()


def _one_line_error(capsys, argv: list[str], pattern: str) -> str:
    code, lines = _simulate(capsys, *argv)
    assert code == 2, lines
    assert len(lines) == 1, lines
    assert "Traceback" not in lines[0]
    assert re.search(pattern, lines[0]), lines[0]
    return lines[0]


# --------------------------------------------------------------------------- #
# numbers: the issue's exact inputs                                            #
# --------------------------------------------------------------------------- #
# (TOML text, the key the error must name, what it must say)
NUMBERS = [
    ("[run]\nduration = 1e9\n", "run.duration", r"≤ 86400 s"),
    ("[run]\ndt = 1e-12\n", "run.dt", r"≥ 1e-5 and ≤ 0.1 s"),
    ("[run]\nduration = 1e300\n", "run.duration", r"≤ 86400 s"),
    ("[controller]\neps_r = 1e300\n", "controller.eps_r", r"≤ 60 s"),
    ("[operator]\nkind = \"ramp\"\nrise = 1e300\n", "operator.rise", r"≤ 86400 s"),
    ("[operator]\nperiod = 1e300\n", "operator.period", r"≤ 86400 s"),
    ("[run]\nflush_every = inf\n", "run.flush_every", r"≤ 10 s"),
    ("[sensor]\nlatency = 1e300\n", "sensor.latency", r"≤ 2 s"),
    ("[operator]\ndelay = 1e300\n", "operator.delay", r"≤ 2 s"),
    ("[plant]\nsubsteps = 2147483648\n", "plant.substeps", r"≤ 1000"),  # 2**31
    ("[controller]\nschedule_points = 1000000000000000000\n", "controller.schedule_points", r"≤ 200"),  # 10**18
    ("[controller]\nschedule_max_points = 100001\n", "controller.schedule_max_points", r"≤ 100000"),
    # a duration shorter than one period is an error, not "completed, 0 s"
    ("[run]\nduration = 0.0004\n", "run.duration", r"at least one control period, run\.dt = 0\.001 s"),
    ("[run]\ntf_rate = 2000.0\n", "run.tf_rate", r"≤ 1/run\.dt = 1000 Hz"),
    ("[sensor]\ncutoff = 600.0\n", "sensor.cutoff", r"≤ 1/\(2·run\.dt\) = 500 Hz"),
    # the OTG's constraints, by the scenario's key names (not on_neg, off_neg, turn_rate_max, force_max…)
    ("[controller]\nthreshold_neg = -0.5\n", "controller.threshold_neg",
     r"≤ −1 N, −controller\.hysteresis \(its default\)"),
    ("[controller]\nhysteresis = 5.0\n", "controller.threshold_pos", r"≥ controller\.hysteresis = 5 N"),
    ("[controller]\nturn_rate = -1.0\n", "controller.turn_rate", r"> 0 and ≤ 100 rad/s"),
    ("[controller]\nforce_max = 4.0\n", "controller.force_max", r"> the largest threshold, 4.475 N"),
    ("[controller]\nthreshold_pos = 200.0\n", "controller.threshold_pos", r"controller\.force_max = 150 N"),
    ("[controller]\nstale_timeout = 0.0005\n", "controller.stale_timeout", r"≥ run\.dt = 0\.001 s"),
    ("[controller]\neps_f = 0.0005\n", "controller.eps_f", r"≥ run\.dt = 0\.001 s"),
    ("[operator]\nkind = \"step\"\nt_on = 3.0\nt_off = 2.0\n", "operator.t_off", r"after operator\.t_on = 3 s"),
    ("[operator]\nkind = \"table\"\ntimes = [0.0, 2.0, 1.0]\nvalues = [0, 1, 2]\n", r"operator.times\[2\]",
     r"after operator\.times\[1\] = 2 s"),
    ("[sensor]\nbias = [1.0]\n", "sensor.bias", r"two numbers"),
]


@pytest.mark.parametrize(("text", "key", "says"), NUMBERS, ids=[f"{n[1]}-{i}" for i, n in enumerate(NUMBERS)])
def test_a_number_out_of_range_is_refused_naming_key_and_file(tmp_path, capsys, text, key, says):
    path = tmp_path / "hostile.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    message = str(info.value)
    assert re.fullmatch(rf"invalid {key} = .*: .*{says}.* \(in {re.escape(str(path))}\)\.", message), message
    assert "\n" not in message
    _one_line_error(capsys, [str(path)], rf"^comanip: error: invalid {key} = .*{says}.*\(in .*hostile\.toml\)\.$")


def test_duration_on_the_command_line_is_checked_as_run_duration(capsys, tmp_path):
    _one_line_error(capsys, ["--duration", "1e9"], r"^comanip: error: invalid --duration = 1000000000\.0: .*≤ 86400 s")
    _one_line_error(capsys, ["--duration", "1e300"], r"invalid --duration = 1e\+300: ")
    _one_line_error(capsys, ["--duration", "nan"], r"invalid --duration = nan: ")
    _one_line_error(capsys, ["--duration", "0.0004"],
                    r"invalid --duration = 0\.0004: must be at least one control period, run\.dt = 0\.001 s")
    # against the period the run will have, after --set
    _one_line_error(capsys, ["--duration", "0.005", "--set", "run.dt=0.01"], r"run\.dt = 0\.01 s")
    # the default scenario of --urdf: refused by its own name before the robot is loaded
    _one_line_error(capsys, ["--urdf", "crane_2dof", "--duration", "1e9"], r"invalid --duration = 1000000000\.0")
    _one_line_error(capsys, ["--urdf", "crane_2dof", "--duration", "0.0004"], r"invalid --duration = 0\.0004")
    assert check_duration(MAX_DURATION, 1e-3) == MAX_DURATION and check_duration(1e-3, 1e-3) == 1e-3


def test_set_with_a_value_nested_too_deep_is_one_line(capsys):
    deep = "[" * 5000 + "]" * 5000
    _one_line_error(capsys, ["--set", f"run.duration={deep}"], r"invalid run\.duration = '\[\[\[.*a number")


# --------------------------------------------------------------------------- #
# files                                                                        #
# --------------------------------------------------------------------------- #
def test_binary_garbage_as_the_scenario_is_one_line(tmp_path, capsys):
    path = tmp_path / "garbage.toml"
    path.write_bytes(bytes(range(128, 256)) * 20)  # no UTF-8 text starts with a continuation byte
    with pytest.raises(ScenarioError, match=r"UTF-8 text .*byte 0x80 at offset 0 is not UTF-8"):
        load_scenario(path)
    _one_line_error(capsys, [str(path)], r"^comanip: error: invalid \(file\) = '.*garbage\.toml': UTF-8 text")


@pytest.mark.parametrize("nested", ["x = " + "[" * 5000 + "]" * 5000, "x = " + "{a = " * 5000 + "1" + "}" * 5000])
def test_toml_nested_5000_deep_is_one_line(tmp_path, capsys, nested):
    path = tmp_path / "deep.toml"
    path.write_text(nested + "\n")
    with pytest.raises(ScenarioError, match=r"nested at most a few hundred deep"):
        load_scenario(path)
    _one_line_error(capsys, [str(path)], r"^comanip: error: invalid \(syntax\) = '.*deep\.toml': TOML whose arrays")


def test_a_huge_file_a_directory_and_a_bom(tmp_path, capsys):
    big = tmp_path / "big.toml"
    big.write_text("#" * MAX_SCENARIO_BYTES + "\n")
    with pytest.raises(ScenarioError, match=r"at most 4 MiB"):
        load_scenario(big)
    _one_line_error(capsys, [str(tmp_path)], r"is a directory; name a scenario TOML file in it")
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + paper_scenario_path().read_bytes())  # as Windows editors save it
    assert load_scenario(bom) == load_scenario(paper_scenario_path())


# --------------------------------------------------------------------------- #
# the table of ranges                                                          #
# --------------------------------------------------------------------------- #
def _sections():
    """The scenario's sections: the fields of :class:`Scenario` that are tables."""
    from comanip.scenario import Scenario

    hints = typing.get_type_hints(Scenario)
    return {f.name: hints[f.name] for f in dataclasses.fields(Scenario) if dataclasses.is_dataclass(hints[f.name])}


def _numeric_fields():
    """(section, field, item type, container) of every numeric scenario key, from the dataclasses' types."""
    from comanip.scenario.ranges import Angle

    out = []
    for name, cls in _sections().items():
        hints = typing.get_type_hints(cls, include_extras=True)
        for f in dataclasses.fields(cls):
            tp, container = hints[f.name], None
            if typing.get_origin(tp) in (typing.Union, types.UnionType):
                args = [a for a in typing.get_args(tp) if a is not type(None) and a is not str]
                tp = args[0] if len(args) == 1 else tp
            if typing.get_origin(tp) is tuple:
                container, tp = "list", typing.get_args(tp)[0]
            elif typing.get_origin(tp) is dict:
                container, tp = "table", typing.get_args(tp)[1]
            if tp in (float, int, Angle):
                out.append((name, f.name, tp, container))
    return out


def test_every_numeric_key_has_a_range_and_every_range_a_key():
    numeric = {f"{s}.{k}" for s, k, _, _ in _numeric_fields()}
    assert len(numeric) > 50
    assert numeric - set(KEY_RANGES) == set(), "numeric keys without a range in KEY_RANGES"
    fields = {f"{s}.{f.name}" for s, cls in _sections().items() for f in dataclasses.fields(cls)}
    extra = {k for k in KEY_RANGES if k.split("[")[0] not in fields}
    assert extra == set(), "ranges of keys that do not exist"
    for s, cls in _sections().items():  # documented where the section is
        for key in (k for k in KEY_RANGES if k.startswith(f"{s}.") and "[" not in k):
            assert f"``{key.partition('.')[2]}``" in " ".join((cls.__doc__ or "").split()), key


def _outside(rng, tp):
    """Values just outside a range (below and above), of the key's type."""
    below = rng.lo - max(1.0, abs(rng.lo))
    above = rng.hi + max(1.0, abs(rng.hi))
    if tp is int:
        return [int(below), int(above)]
    return [below, above, math.nan if not rng.inf_ok else -math.inf]


@pytest.mark.parametrize(("section", "name", "tp", "container"), _numeric_fields(),
                         ids=[f"{s}.{k}" for s, k, _, _ in _numeric_fields()])
def test_just_outside_each_range_is_refused_by_the_key(section, name, tp, container):
    key = f"{section}.{name}"
    rng = KEY_RANGES[key]
    for x in _outside(rng, tp):
        value = {"list": [x], "table": {"load": x}}.get(container, x)
        named = {"list": rf"{re.escape(key)}\[0\]", "table": rf"{re.escape(key)}\.load"}.get(container, re.escape(key))
        with pytest.raises(ScenarioError, match=rf"^invalid {named} = .* \(in t\.toml\)\.$"):
            parse_scenario({section: {name: value}}, source="t.toml")


def test_the_bounds_themselves_are_accepted():
    r = KEY_RANGES
    ok = [
        {"run": {"duration": MAX_DURATION}}, {"run": {"dt": 1e-5, "tf_rate": 1e5, "flush_every": 1e-5}},
        {"run": {"dt": 0.1, "tf_rate": 10.0, "duration": 0.1}, "operator": {"period": 0.2}},
        {"run": {"flush_every": 10.0}}, {"sensor": {"latency": 2.0}}, {"operator": {"delay": 2.0}},
        {"plant": {"substeps": 1000}}, {"controller": {"schedule_points": 200, "schedule_max_points": 100_000}},
        {"sensor": {"cutoff": 500.0}}, {"controller": {"eps_f": 1e-3, "stale_timeout": 1e-3}},
        {"robot": {"q_active": ["720deg"], "q_passive": "-720deg"}},
        {"operator": {"kind": "step", "t_on": 0.0, "t_off": math.inf}},
    ]
    for data in ok:
        parse_scenario(data)
    assert r["run.duration"].expected().startswith("must be > 0 and ≤ 86400 s")
    assert r["sensor.faults[].t_end"].interval == "[0, 86400] s or inf"


def test_too_many_faults_or_table_entries_are_refused():
    faults = [{"t_start": float(i), "t_end": i + 0.5} for i in range(1001)]
    with pytest.raises(ScenarioError, match=r"sensor\.faults = '<1001 entries>': at most 1000 entries"):
        parse_scenario({"sensor": {"faults": faults}})
    with pytest.raises(ScenarioError, match=r"invalid sensor\.faults\[0\]\.t_start = 1e\+300"):
        parse_scenario({"sensor": {"faults": [{"t_start": 1e300, "t_end": math.inf}]}})


def test_the_gain_schedule_grid_is_bounded_against_the_robot():
    from comanip.scenario.build import load_arm

    s = parse_scenario({"robot": {"urdf": "crane_3dof"}, "controller": {"schedule_points": 50}}, source="my.toml")
    with pytest.raises(ScenarioError, match=r"^invalid controller\.schedule_points = 50: 50\^3 = 125000 grid points "
                       r".*at most controller\.schedule_max_points = 2000.*\(in my\.toml\)\.$"):
        load_arm(s)


# --------------------------------------------------------------------------- #
# the OTG's constraints, checked up front by scenario key                       #
# --------------------------------------------------------------------------- #
def test_the_mirrored_otg_defaults_are_the_otgs():
    from comanip.otg import OTGParams, Thresholds
    from comanip.scenario import ranges as sc

    assert sc.OTG_DEFAULT_HYSTERESIS == Thresholds().hysteresis
    assert sc.OTG_DEFAULT_FORCE_MAX == OTGParams().force_max


def _otg_as_build_controller_makes_it(c, dt):
    """The OTG parameters comanip.sim.simulate.build_controller makes of a scenario's [controller]."""
    from comanip.otg import OTGParams, Thresholds

    th = {"on_pos": c.threshold_pos, "on_neg": c.threshold_neg}
    if c.hysteresis is not None:
        th["hysteresis"] = c.hysteresis
    kw = {name: getattr(c, key) for key, name in (("stale_timeout", "stale_timeout"), ("force_max", "force_max"),
                                                  ("turn_rate", "turn_rate_max")) if getattr(c, key) is not None}
    return OTGParams(v0=c.v0, eps_r=c.eps_r, eps_f=c.eps_f, dt=dt, thresholds=Thresholds(**th),
                     filter_tau=c.filter_tau, v_max=c.v_max, **kw)


def test_a_scenario_loads_exactly_when_its_otg_can_be_built():
    """Over a grid around every OTG constraint: the scenario refuses (by a scenario key) exactly the controller
    sections that OTGParams / Thresholds would refuse later (by their own names)."""
    grid = itertools.product(
        [0.5, 4.475, 149.9, 150.0, 200.0],  # threshold_pos
        [-0.5, -4.45, -150.0],  # threshold_neg
        [None, 0.0, 0.5, 1.0, 3.0],  # hysteresis
        [None, 4.0, 150.0, 300.0],  # force_max
        [5e-4, 1e-3, 0.3],  # eps_f
        [None, 5e-4, 1e-3],  # stale_timeout
        [(0.2, 0.25), (0.3, 0.25)],  # v0, v_max
    )
    counts = {True: 0, False: 0}
    for pos, neg, hyst, fmax, eps_f, stale, (v0, vmax) in grid:
        c = {"threshold_pos": pos, "threshold_neg": neg, "eps_f": eps_f, "v0": v0, "v_max": vmax}
        c.update({k: v for k, v in (("hysteresis", hyst), ("force_max", fmax), ("stale_timeout", stale))
                  if v is not None})
        try:
            s = parse_scenario({"controller": c})
            loads = True
        except ScenarioError as e:
            loads = False
            assert re.match(r"invalid (controller|run)\.\w+ = ", str(e)), str(e)
        try:
            _otg_as_build_controller_makes_it(
                s.controller if loads else dataclasses.replace(parse_scenario({}).controller, **c), 1e-3)
            builds = True
        except InvalidParameter:
            builds = False
        assert loads == builds, c
        counts[loads] += 1
    assert counts[True] > 100 and counts[False] > 100  # both sides of every constraint were visited


# --------------------------------------------------------------------------- #
# CSV recordings                                                               #
# --------------------------------------------------------------------------- #
def _csv_scenario(tmp_path, name: str) -> str:
    path = tmp_path / "csv.toml"
    path.write_text(f'[operator]\nkind = "csv"\npath = "{name}"\ndirection = "fixed"\n'
                    "[run]\nduration = 0.05\n")
    return str(path)


CSV_BAD = [
    (b"time,fx,fy\n0,1,0\n1,\xff\xfe,0\n", r"UTF-8 text; byte 0xff of line 3 \(column 3\) is not UTF-8"),
    (b"time,fx,fy\n0,1,0\n1," + b"1" * 140_000 + b",0\n", r"line 3: field larger than field limit \(131072\)"),
    (b"time,fx,fy,fx\n0,1,0,5\n1,1,0,5\n", r"names each column once; 'fx' is column 2 and column 4"),
    (b"time,fx,fy\n0,1,0\n1," + b"1" * (1 << 20) + b"\n", r"line 3 is over 1048576 bytes"),
    (b"time,fx,fy\n0,1,0\n1,1\n", r"line 3: 2 fields where the header has 3"),
    (b"time,f\n0,1\n0,2\n", r"line 3: time 0 s is not after the previous sample's 0 s"),
]


@pytest.mark.parametrize(("content", "says"), CSV_BAD, ids=["latin", "field", "duplicate", "line", "short", "times"])
def test_a_bad_csv_recording_is_one_line_naming_the_file_and_line(tmp_path, capsys, content, says):
    from comanip.sim.operators import CSVForce

    path = tmp_path / "push.csv"
    path.write_bytes(content)
    with pytest.raises(ScenarioError, match=rf"^invalid operator\.path = '.*push\.csv': .*{says}"):
        CSVForce(path)
    _one_line_error(capsys, [_csv_scenario(tmp_path, "push.csv")],
                    rf"^comanip: error: invalid operator\.path = '.*push\.csv': .*{says}")


def test_a_csv_recording_with_a_bom_is_read(tmp_path, capsys):
    from comanip.sim.operators import CSVForce

    path = tmp_path / "push.csv"
    path.write_bytes(b"\xef\xbb\xbftime,fx,fy\r\n0,0,0\r\n1,2,-2\r\n")  # as spreadsheet programs save it
    op = CSVForce(path)
    assert op.force(0.25, (0, 0), (0, 0), (1, 0)) == pytest.approx((0.5, -0.5), abs=1e-15)
    code, lines = _simulate(capsys, _csv_scenario(tmp_path, "push.csv"))
    assert code == 0, lines


def test_the_python_api_checks_its_duration_as_the_cli_does():
    """simulate(duration=1e9) from Python is refused by name before anything is allocated."""
    from comanip.scenario import ScenarioError, load_scenario, paper_scenario_path
    from comanip.sim.simulate import simulate

    scenario = load_scenario(paper_scenario_path())
    for bad in (1e9, 1e300, float("inf"), 1e-6, -1.0):
        with pytest.raises(ScenarioError, match=r"invalid duration"):
            simulate(scenario, duration=bad, progress=False)
