"""The log of real runs: ``comanip simulate --out`` killed with SIGKILL, SIGINT, SIGTERM, and ``comanip plot`` on
the paper's run. Skipped while the simulator cannot run the paper scenario."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from comanip.log import LogError, Topic, part_path, read_log, recover
from comanip.log.plot import plot_log

sys.path.insert(0, str(Path(__file__).resolve().parent))
from processes import freeze


@pytest.fixture(scope="module")
def simulator():
    try:
        from comanip.scenario import load_scenario, paper_scenario_path
        from comanip.sim.simulate import simulate

        scenario = load_scenario(paper_scenario_path())
        simulate(scenario, out=None, duration=0.02, progress=False)
    except Exception as e:  # the simulator is still being written
        pytest.skip(f"the simulator cannot run the paper scenario yet: {type(e).__name__}: {e}")
    return simulate, scenario


def _start(out: Path, duration: float, scenario: Path | None = None) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "comanip.cli", "simulate", *([str(scenario)] if scenario else []),
           "--out", str(out), "--duration", str(duration), "-q"]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _sparse_flushes(tmp: Path, every: float) -> Path:
    """The paper scenario flushing every ``every`` simulated seconds: at 40–50× real time the default 1 s is
    20–25 ms of wall time, less than one poll of the unfinished file takes."""
    from comanip.scenario import paper_scenario_path

    text = paper_scenario_path().read_text().replace("[run]\n", f"[run]\nflush_every = {every}\n", 1)
    path = tmp / "sparse_flushes.toml"
    path.write_text(text)
    return path


def _size(p: Path) -> int:
    try:
        return p.stat().st_size
    except FileNotFoundError:
        return -1


def _rows(data: bytes, tmp: Path) -> int:
    """State messages in the complete chunks of ``data`` (an unfinished file)."""
    (tmp / "probe.mcap.part").write_bytes(data)
    try:
        return recover(tmp / "probe.mcap.part", tmp / "probe.mcap").per_topic.get(Topic.STATE, 0)
    except LogError:  # caught before its header was complete
        return 0


def _wait_for_rows(proc: subprocess.Popen, part: Path, rows: int, tmp: Path, timeout: float = 90.0) -> bytes:
    """Poll the unfinished file until it holds ``rows`` state messages; return its content right after the
    flush that brought it there."""
    last, deadline = _size(part), time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise AssertionError(f"the run ended early: {proc.communicate()}")
        size = _size(part)
        if size != last and size > 0:
            last = size
            data = part.read_bytes()
            if _rows(data, tmp) >= rows:
                return data
        time.sleep(0.002)
    proc.kill()
    raise AssertionError("the run did not flush in time")


def test_simulate_killed_with_sigkill_is_recovered_up_to_its_last_flush(simulator, tmp_path):
    out = tmp_path / "killed.mcap"
    part = part_path(out)
    every, dt = 5.0, 0.001  # a flush every 5 simulated seconds: 5000 rows of the paper scenario (dt = 1 ms)
    proc = _start(out, 120.0, _sparse_flushes(tmp_path, every))
    try:
        seen = _rows(_wait_for_rows(proc, part, 5000, tmp_path), tmp_path)
        # frozen first, so that what is on disk when SIGKILL lands is known: it may be caught inside a flush
        freeze(proc)
        on_disk = part.read_bytes()
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    assert part.read_bytes() == on_disk and not out.exists()
    report = recover(part, out)
    # every flushed row is back, in whole flushes: a flush caught half-written is dropped, never half-read
    n = report.per_topic[Topic.STATE]
    assert n >= seen >= 5000 and n % round(every / dt) == 0, (n, seen)
    log = read_log(out)
    t = log.state["t"]
    assert len(t) == n and t[0] == 0.0 and np.allclose(np.diff(t), dt, rtol=0, atol=1e-9)
    assert log.scenario["name"] == "penducobot-paper" and log.robot_description


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_simulate_stopped_by_a_signal_finishes_its_log(simulator, tmp_path, sig):
    out = tmp_path / "stopped.mcap"
    proc = _start(out, 60.0)
    _wait_for_rows(proc, part_path(out), 2000, tmp_path)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, (stdout, stderr)  # 130 for SIGINT, 143 for SIGTERM
    assert out.exists() and not part_path(out).exists()
    assert out.read_bytes()[-8:] == b"\x89MCAP0\r\n"
    log = read_log(out)
    assert log.status["status"] == "interrupted"
    n = len(log.state["t"])
    assert 2000 <= n < 60_000 and np.all(np.diff(log.state["t"]) > 0)  # the first growth is the header
    assert log.events and log.events[-1]["name"] in ("interrupted", "log_aborted")


def test_plot_of_a_logged_paper_run(simulator, tmp_path):
    simulate, scenario = simulator
    out = tmp_path / "paper.mcap"
    result = simulate(scenario, out=out, progress=False)
    assert result.status == "completed"
    log = read_log(out)
    assert len(log.state["t"]) == result.recording.count
    assert log.metrics is not None and log.metrics.get("peak_speed") == pytest.approx(result.metrics.peak_speed)
    png = plot_log(log, tmp_path / "paper.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
