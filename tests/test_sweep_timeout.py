"""Sweeps cannot hang (issue 13, item 5): a per-run wall-clock limit, ``timeout`` rows with their elapsed time,
resume that keeps them unless ``--retry-failed``, error texts that name the sweep file and the varied keys."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("pyarrow")

from comanip.cli.sweep import main
from comanip.scenario import load_scenario, paper_scenario_path
from comanip.sweep import load_sweep, read_results, run_one, run_sweep
from comanip.sweep.child import RunProcess
from comanip.sweep.results import Journal

# the issue's row, as a sweep file writes it (1e6 is a TOML float), and the same number as an integer
SUBSTEPS_1E6 = """
name = "substeps"
scenario = "paper"
run_timeout = 5

[[grid]]
key = "plant.substeps"
values = [1e6, 1000000]
"""

# valid but slow: the paper's 20 s run with the most RK4 substeps the scenario accepts (1000: ≈ 2.5 ms per 1 ms
# period, ≈ 50 s of wall time), and the same run as it normally is (≈ 0.4 s)
SLOW = """
name = "slow"
scenario = "paper"

[[grid]]
key = "plant.substeps"
values = [1000]
"""


def write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(text))
    return p


def marked_processes(marker: str) -> list[int]:
    """Processes whose environment carries ``marker`` (a driver started with it and its child processes)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            env = (entry / "environ").read_bytes()
        except OSError:
            continue
        if marker.encode() in env:
            pids.append(int(entry.name))
    return pids


def test_the_issue_row_substeps_1e6_never_blocks_the_sweep_nor_runs_again(tmp_path):
    path = write(tmp_path, SUBSTEPS_1E6)
    spec = load_sweep(path)
    t0 = time.perf_counter()
    res = run_sweep(spec, tmp_path / "out", workers=0, progress=False)
    # refused by the scenario's range check at load time (failed), or cancelled at the file's 5 s limit
    assert time.perf_counter() - t0 < 30
    assert [r["status"] for r in res.rows] in (["failed", "failed"], ["failed", "timeout"])
    for r, written in zip(res.rows, ("1000000.0", "1000000")):
        # where it comes from: the sweep file, the run, the varied key with its value; then the run's own error
        assert r["error"].startswith(f"sweep {path}, run {r['run']} (plant.substeps = {written}): ")
        if r["status"] == "failed":
            assert "invalid plant.substeps" in r["error"]
        else:
            assert 5.0 <= r["wall_time_s"] < 8.0
    # resuming keeps the rows: nothing runs again unless asked
    again = run_sweep(spec, tmp_path / "out", workers=0, progress=False)
    assert again.ran == 0 and again.reused == 2
    assert [r["status"] for r in again.rows] == [r["status"] for r in res.rows]
    retried = run_sweep(spec, tmp_path / "out", workers=0, progress=False, retry_failed=True)
    assert retried.ran == 2 and retried.reused == 0


def _assert_cancelled_at(row: dict, limit: float, path: Path) -> None:
    assert row["status"] == "timeout"
    assert limit <= row["wall_time_s"] < limit + 1.0  # its elapsed time: the limit, and the kill
    assert row["error"].startswith(f"sweep {path}, run 0 (plant.substeps = 1000): cancelled after ")
    assert f"past its limit of {limit:g} s" in row["error"] and "--retry-failed" in row["error"]


def test_a_valid_but_slow_run_is_cancelled_at_its_limit_serially(tmp_path):
    path = write(tmp_path, SLOW)
    spec = load_sweep(path)
    t0 = time.perf_counter()
    res = run_sweep(spec, tmp_path / "out", workers=0, progress=False, run_timeout=0.5)
    assert time.perf_counter() - t0 < 15  # a child's start (≈ 1 s, 5 s on a loaded machine), 0.5 s, the kill
    assert res.mode == "serial, one run at a time in a child process"
    _assert_cancelled_at(res.rows[0], 0.5, path)
    assert read_results(tmp_path / "out")[0]["status"] == "timeout"
    # the journal keeps it: a resume does not run it again, --retry-failed does (here: into the same limit)
    assert run_sweep(spec, tmp_path / "out", workers=0, progress=False, run_timeout=0.5).ran == 0
    again = run_sweep(spec, tmp_path / "out", workers=0, progress=False, run_timeout=0.5, retry_failed=True)
    assert again.ran == 1
    _assert_cancelled_at(again.rows[0], 0.5, path)


def test_a_valid_but_slow_run_is_cancelled_at_its_limit_on_a_local_cluster(tmp_path):
    pytest.importorskip("dask.distributed")
    path = write(tmp_path, SLOW)
    t0 = time.perf_counter()
    res = run_sweep(load_sweep(path), tmp_path / "out", workers=1, progress=False, run_timeout=0.5)
    assert time.perf_counter() - t0 < 30
    assert res.mode.startswith("local Dask cluster (1 worker")
    _assert_cancelled_at(res.rows[0], 0.5, path)


def test_the_command_line_takes_run_timeout_and_retry_failed(tmp_path, capsys):
    path = write(tmp_path, SLOW)
    out = tmp_path / "res"
    assert main([str(path), "--out", str(out), "--workers", "0", "-q", "--no-plot", "--run-timeout", "0.5"]) == 0
    text = capsys.readouterr()
    assert "0.5 s of wall time per run (--run-timeout)" in text.err
    assert "slow: 1 of 1 runs (1 timeout)" in text.out
    assert "run 0 (plant.substeps = 1000): timeout: cancelled after" in text.out  # the keys once, not twice
    assert "--retry-failed runs only them again" in text.err
    assert main([str(path), "--out", str(out), "--workers", "0", "-q", "--no-plot"]) == 0
    assert "all 1 runs already in" in capsys.readouterr().err
    assert main([str(path), "--dry-run"]) == 0
    assert "max(60 s, 20 × run.duration) of wall time per run (the default; 400 s" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        main([str(path), "--run-timeout", "-1"])
    assert e.value.code == 2 and "--run-timeout: must be a finite number of seconds ≥ 0" in capsys.readouterr().err


def test_retry_failed_runs_failed_and_timed_out_rows_only(tmp_path):
    spec = load_sweep(write(tmp_path, """
        name = "retry"
        scenario = "paper"
        [set]
        "run.duration" = 0.2
        [[grid]]
        key = "plant.mass_scale.load"
        values = [1.0, 1.1, 1.2, 1.3, 1.4]
    """))
    runs = spec.runs()
    statuses = ["completed", "diverged", "failed", "timeout", "interrupted"]
    journal = Journal(tmp_path / "out")
    journal.open()
    for r, status in zip(runs, statuses):
        journal.append({"run_id": r.run_id, "params": r.params, "status": status, "error": None if
                        status == "completed" else f"an earlier {status}", "wall_time_s": 1.0})
    journal.close()
    # (no limit: these runs go in this process, which is all the statuses need)
    res = run_sweep(spec, tmp_path / "out", workers=0, progress=False, run_timeout=0)
    assert res.mode == "serial, in this process"
    assert res.ran == 1 and res.reused == 4  # an interrupted run is always run again
    assert [r["status"] for r in res.rows] == ["completed", "diverged", "failed", "timeout", "completed"]
    res = run_sweep(spec, tmp_path / "out", workers=0, progress=False, retry_failed=True, run_timeout=0)
    assert res.ran == 2 and res.reused == 3  # a divergence is the run's result: kept
    assert [r["status"] for r in res.rows] == ["completed", "diverged", "completed", "completed", "completed"]
    assert res.rows[1]["error"] == f"sweep {spec.source}, run 1 (plant.mass_scale.load = 1.1): an earlier diverged"


def test_a_run_in_the_child_process_gives_the_record_of_a_run_in_this_process():
    base = load_scenario(paper_scenario_path()).with_values({"run.duration": 1.0})
    params = {"plant.mass_scale": {"load": 1.5}, "sensor.noise": 0.2, "sensor.seed": 4}
    here = run_one(base, params, "x")
    with RunProcess() as child:
        there = child.run(base, params, "x", 60.0)
    for rec in (here, there):
        rec.pop("wall_time_s"), rec.pop("real_time_factor")
    assert here["status"] == "completed" and there == here


def test_a_child_that_dies_during_a_run_is_a_failed_row_and_the_next_run_gets_a_new_one():
    base = load_scenario(paper_scenario_path())
    with RunProcess() as child:
        child.run(base, {"run.duration": 0.05}, "warm", 60.0)
        pid = child.pid
        killer = threading.Timer(0.3, os.kill, (pid, signal.SIGKILL))
        killer.start()
        rec = child.run(base, {"plant.substeps": 1000}, "killed", 60.0)
        killer.join()
        assert rec["status"] == "failed" and "killed by SIGKILL" in rec["error"]
        assert 0.3 <= rec["wall_time_s"] < 5.0
        rec = child.run(base, {"run.duration": 0.05}, "after", 60.0)
        assert rec["status"] == "completed" and child.pid != pid


def _journal_length(out: Path) -> int:
    return len((out / "runs.jsonl").read_text().splitlines()) if (out / "runs.jsonl").is_file() else 0


@pytest.mark.parametrize("how", ["SIGINT to the driver", "SIGKILL to the driver"])
def test_no_run_process_outlives_its_sweep(tmp_path, how):
    """Ctrl-C: the driver kills the child on its way out; a kill of the driver alone: the child notices and
    exits (within about a second)."""
    path = write(tmp_path, SLOW.replace("values = [1000]", "values = [1, 1000]"))
    out = tmp_path / "out"
    marker = f"COMANIP_TEST_MARKER={os.getpid()}-{time.monotonic_ns()}"
    env = {**os.environ, marker.split("=")[0]: marker.split("=")[1]}
    proc = subprocess.Popen([sys.executable, "-m", "comanip.sweep", str(path), "--out", str(out), "--workers", "0",
                             "-q", "--no-plot"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None and _journal_length(out) < 1:
            time.sleep(0.05)  # the first run done: the slow one is running in the child
        assert proc.poll() is None, proc.stderr.read().decode()
        assert len(marked_processes(marker)) == 2  # the driver and its child
        proc.send_signal(signal.SIGINT if how.startswith("SIGINT") else signal.SIGKILL)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and marked_processes(marker):
            time.sleep(0.05)
        assert marked_processes(marker) == []
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    if how.startswith("SIGINT"):
        assert proc.returncode == 130
        assert [json.loads(ln)["status"] for ln in (out / "runs.jsonl").read_text().splitlines()] == ["completed"]
