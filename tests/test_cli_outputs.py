"""The command line a newcomer meets: output mistakes refused before the run (exit 2, one line, nothing left
behind), shipped robot names wherever a URDF is taken, ``--start-time``, exit codes, plain help texts, and a
quick start that imports neither Pinocchio nor numpy."""

from __future__ import annotations

import calendar
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from comanip.cli import build_parser, main
from comanip.cli.run import exit_code, parse_start_time
from comanip.exceptions import InvalidParameter

REPO = Path(__file__).resolve().parent.parent
SHORT = ["--duration", "0.5", "-q"]


def _refused(capsys, argv, *patterns):
    """``main(argv)`` refuses with exit code 2 and one stderr line holding every pattern; returns that line."""
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("comanip: error: "), err
    assert "Traceback" not in err
    for p in patterns:
        assert p in lines[0], lines[0]
    return lines[0]


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.fixture
def cwd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_file").write_text("not a directory\n")
    (tmp_path / "a_dir").mkdir()
    return tmp_path


# --------------------------------------------------------------------------- #
# outputs refused before the run                                               #
# --------------------------------------------------------------------------- #
OUTPUT_CASES = {
    "--out names a directory": (["--out", "a_dir"], ["--out 'a_dir'", "is a directory"]),
    "--out under a regular file": (["--out", "a_file/run.mcap"], ["--out", "'a_file' is a file, not a directory"]),
    "--out in a missing directory": (["--out", "missing/sub/run.mcap"], ["--out", "'missing/sub' does not exist"]),
    "--json into a missing directory": (["--json", "missing/m.json"], ["--json", "'missing' does not exist"]),
    "--json under a regular file": (["--json", "a_file/m.json"], ["--json", "'a_file' is a file"]),
    "--json names a directory": (["--json", "a_dir"], ["--json 'a_dir'", "is a directory"]),
    "--out and --json the same file": (["--out", "x.mcap", "--json", "x.mcap"], ["--json", "also the log's path"]),
}


@pytest.mark.parametrize("case", list(OUTPUT_CASES))
def test_output_mistakes_are_refused_before_the_run(cwd, capsys, case):
    argv, patterns = OUTPUT_CASES[case]
    before = _tree(cwd)
    t0 = time.perf_counter()
    _refused(capsys, ["simulate", *argv, *SHORT], *patterns)
    assert time.perf_counter() - t0 < 2.0  # refused before the controller's gains are designed
    assert _tree(cwd) == before  # nothing left behind: no log, no .part, no directory


@pytest.mark.parametrize(("key", "value", "pattern"), [
    ("mcap", "a_dir", "is a directory"),
    ("mcap", "a_file/run.mcap", "'a_file' is a file"),
    ("json", "missing/m.json", "'missing' does not exist"),
])
def test_the_scenarios_output_keys_are_checked_the_same_way(cwd, capsys, key, value, pattern):
    scenario = cwd / "my.toml"
    scenario.write_text(f'[run]\nduration = 0.5\n\n[output]\n{key} = "{value}"\n')
    before = _tree(cwd)
    _refused(capsys, ["simulate", str(scenario), "-q"], f"output.{key} (in {scenario})", pattern)
    assert _tree(cwd) == before


def test_an_existing_log_is_kept_when_the_run_is_refused_and_replaced_when_it_ends(cwd, capsys):
    out = cwd / "run.mcap"
    out.write_bytes(b"an earlier run")
    bad = cwd / "bad.toml"
    bad.write_text("[controller]\nR = [1e-9, 1e-9]\n")  # two weights for one active joint
    _refused(capsys, ["simulate", str(bad), "--out", str(out), *SHORT], "controller.R", f"(in {bad})")
    assert out.read_bytes() == b"an earlier run" and not (cwd / "run.mcap.part").exists()
    assert main(["simulate", "--out", str(out), "--json", "m.json", *SHORT]) == 0
    capsys.readouterr()
    assert out.read_bytes()[-8:] == b"\x89MCAP0\r\n"  # a finished MCAP file now
    assert json.loads((cwd / "m.json").read_text())["status"] == "completed"
    assert sorted(_tree(cwd)) == ["a_dir", "a_file", "bad.toml", "m.json", "run.mcap"]


def test_help_says_that_out_and_json_are_overwritten(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "an existing FILE.mcap is overwritten" in text and "(an existing file is overwritten" in text


def test_sweep_out_that_is_a_file_is_refused(cwd, capsys):
    sweep = REPO / "examples" / "sweep_load_mass.toml"
    pytest.importorskip("pyarrow")
    _refused(capsys, ["sweep", str(sweep), "--out", "a_file", "--workers", "0", "-q"], "--out 'a_file'",
             "is a file, not a directory")
    _refused(capsys, ["sweep", str(sweep), "--out", "a_file/results", "--workers", "0", "-q"],
             "'a_file' is a file")
    assert _tree(cwd) == {"a_dir", "a_file"}


def test_a_refusal_through_the_real_command_is_one_line_without_traceback(tmp_path):
    (tmp_path / "a_dir").mkdir()
    proc = subprocess.run([sys.executable, "-m", "comanip.cli", "simulate", "--out", "a_dir", *SHORT],
                          cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("comanip: error: cannot write --out 'a_dir'")
    assert sorted(os.listdir(tmp_path)) == ["a_dir"]


# --------------------------------------------------------------------------- #
# shipped robot names                                                          #
# --------------------------------------------------------------------------- #
def test_check_and_gains_take_a_shipped_robots_name(cwd, capsys):
    assert main(["check", "penducobot", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert Path(report["source"]) == REPO / "urdf" / "penducobot.urdf"
    assert report["active_joints"] == ["theta"] and report["passive_joint"] == "phi"
    assert main(["gains", "crane_2dof", "--at", "0.2,-1.2", "--Q", "1,1,1,1,1,1", "--R", "1,1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["inputs"] == ["boom_joint", "jib_joint"]


def test_an_unknown_robot_name_lists_the_shipped_ones(cwd, capsys):
    _refused(capsys, ["check", "crane_4dof"], "URDF file not found: 'crane_4dof'",
             "crane_2dof, crane_3dof, penducobot")


# --------------------------------------------------------------------------- #
# --start-time                                                                 #
# --------------------------------------------------------------------------- #
MAY_1_NOON_UTC = calendar.timegm((2024, 5, 1, 12, 0, 0)) * 10**9


@pytest.mark.parametrize("text", ["2024-05-01T12:00:00Z", "2024-05-01T14:00:00+02:00", "2024-05-01 12:00:00+00:00",
                                  "1714564800", "1714564800.0"])
def test_start_time_forms(text):
    assert parse_start_time(text) == MAY_1_NOON_UTC


def test_start_time_without_a_zone_is_local_time():
    assert parse_start_time("2024-05-01T12:00:00") == int(time.mktime((2024, 5, 1, 12, 0, 0, 0, 0, -1))) * 10**9
    assert parse_start_time("1.5") == 1_500_000_000


@pytest.mark.parametrize("text", ["yesterday", "2024-13-01T00:00:00", "-5", "nan", "inf", "", "1e300", "9999-01-01"])
def test_bad_start_times_are_refused(text):
    with pytest.raises(InvalidParameter, match="--start-time"):
        parse_start_time(text)


def test_start_time_is_the_logs_time_of_t_zero(cwd, capsys):
    mcap_reader = pytest.importorskip("mcap.reader")
    assert main(["simulate", "--out", "run.mcap", "--start-time", "2024-05-01T14:00:00+02:00", *SHORT]) == 0
    capsys.readouterr()
    with open(cwd / "run.mcap", "rb") as f:
        times = [m.log_time for _, ch, m in mcap_reader.make_reader(f).iter_messages() if ch.topic == "/comanip/state"]
    assert times[0] == MAY_1_NOON_UTC and times[1] - times[0] == 1_000_000  # t = 0, then dt = 1 ms later


# --------------------------------------------------------------------------- #
# exit codes                                                                   #
# --------------------------------------------------------------------------- #
def test_exit_codes_are_128_plus_the_signal():
    assert exit_code("completed") == 0 and exit_code("diverged") == 1
    assert exit_code("interrupted", signal.SIGINT) == 130 and exit_code("interrupted", signal.SIGTERM) == 143
    assert exit_code("interrupted") == 130  # Ctrl-C when the run does not say which signal
    # a real SIGINT / SIGTERM of `comanip simulate`: tests/test_log_simulate.py (exit code 128 + signal)


# --------------------------------------------------------------------------- #
# help texts and start-up                                                      #
# --------------------------------------------------------------------------- #
COMMANDS = ["check", "simulate", "gains", "inspect", "plot", "recover", "layout", "sweep"]


@pytest.mark.parametrize("command", COMMANDS)
def test_help_texts_are_plain_text(capsys, command):
    with pytest.raises(SystemExit) as e:
        main([command, "--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith(f"usage: comanip {command}")
    assert "`" not in text and ":func:" not in text and ":class:" not in text


def test_the_quick_parser_lists_the_commands_as_the_full_one_does():
    """The command list of ``comanip --help`` (placeholders, nothing imported) is the modules' own."""
    assert build_parser(full=False).format_help() == build_parser().format_help()
    for command in COMMANDS:
        assert f"    {command} " in build_parser(full=False).format_help()


def _imports_of(*argv: str, first: str = "") -> list[str]:
    """The heavy modules loaded once ``main(argv)`` has run in a fresh interpreter (after the code ``first``)."""
    code = (f"import sys\n{first}\nfrom comanip.cli import main\ntry:\n    main(sys.argv[1:])\nexcept SystemExit:\n"
            "    pass\nprint(sorted(m for m in ('pinocchio', 'numpy', 'scipy', 'control') if m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1].replace("'", '"'))


@pytest.mark.parametrize("argv", [["--help"], ["--version"], ["check", "--help"], ["simulate", "--help"], []])
def test_the_command_line_starts_without_pinocchio_or_numpy(argv):
    assert _imports_of(*argv) == []


def test_the_import_probe_sees_a_heavy_module_when_one_is_loaded():
    assert _imports_of("--version", first="import numpy") == ["numpy"]


def test_the_parsers_operator_choices_are_the_defaults():
    from comanip.cli.args import OPERATORS
    from comanip.scenario.defaults import OPERATORS as DEFAULT_OPERATORS

    assert OPERATORS == DEFAULT_OPERATORS
