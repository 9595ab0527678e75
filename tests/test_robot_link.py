"""The robot link end to end: ``comanip serve-plant`` and ``comanip run --robot`` as two processes on 127.0.0.1.

Issue 16's first acceptance item (5 s of the paper scenario at 1 kHz, tracking compared with ``comanip simulate``),
a peer with another joint count (refused by both ends, each naming both counts) and a killed controller (the robot
side applies zero torque, reports it and ends). The helpers here start the two ends; the faults of the network are
in ``test_robot_link_faults.py``.
"""

from __future__ import annotations

import json
import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from comanip.cli import main
from comanip.compiled import native_module

PAPER_SECONDS = 5.0
CLI = [sys.executable, "-m", "comanip.cli"]


def start_server(*args: str, timeout: float = 60.0) -> tuple[subprocess.Popen, int]:
    """``comanip serve-plant --port 0 ARGS``, once it listens: the process and its port (read from its stderr)."""
    proc = subprocess.Popen([*CLI, "serve-plant", "--port", "0", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    sel = selectors.DefaultSelector()
    sel.register(proc.stderr, selectors.EVENT_READ)  # type: ignore[arg-type]
    deadline = time.monotonic() + timeout
    seen = []
    while time.monotonic() < deadline:
        if not sel.select(timeout=0.5):
            if proc.poll() is not None:
                break
            continue
        line = proc.stderr.readline()  # type: ignore[union-attr]
        if not line and proc.poll() is not None:
            break
        seen.append(line)
        if "listening on udp://" in line:
            return proc, int(line.rsplit(":", 1)[1])
    proc.kill()
    raise AssertionError(f"serve-plant did not start: {''.join(seen)}")


def finish(proc: subprocess.Popen, timeout: float = 60.0) -> tuple[int, str, str]:
    """Wait for ``proc`` (killed after ``timeout``): exit code, stdout, stderr."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"{proc.args} did not end within {timeout} s: {out}\n{err}") from None
    return proc.returncode, out, err


def run_controller(port: int, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, "run", "--robot", f"udp://127.0.0.1:{port}", *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.mark.parametrize("backend", [
    pytest.param("native", marks=pytest.mark.skipif(native_module() is None, reason="no compiled part")),
    "python",
])
def test_paper_scenario_over_udp_tracks_like_simulate(tmp_path: Path, backend: str) -> None:
    """Two processes, 5 s of the paper scenario, with the compiled loop and port (and controller) or the Python
    ones: the run completes; tracking RMS within 2× simulate's, or under 1e-4 rad where simulate tracks to
    round-off (issue 16); the JSON has simulate's keys, the loop's figures and the backend that ran."""
    sim_json = tmp_path / "sim.json"
    assert main(["simulate", "--duration", str(PAPER_SECONDS), "--json", str(sim_json), "-q"]) == 0
    sim = json.loads(sim_json.read_text())
    server, port = start_server("--duration", "60", "--json", str(tmp_path / "robot.json"))
    try:
        run = run_controller(port, "--duration", str(PAPER_SECONDS), "--json", str(tmp_path / "run.json"),
                             "--out", str(tmp_path / "run.mcap"), "--backend", backend)
    finally:
        code, _, err = finish(server)
    assert run.returncode == 0, run.stderr
    assert code == 0, err
    res = json.loads((tmp_path / "run.json").read_text())
    assert res["status"] == "completed" and res["loop"]["backend"] == backend
    assert set(sim) <= set(res) and set(sim["metrics"]) == set(res["metrics"])  # simulate's keys, and the loop's
    for key in ("jitter_p50_us", "jitter_p99_us", "jitter_max_us", "missed_deadlines", "packets_lost",
                "packets_late", "packets_invalid", "rtt_p99_us"):
        assert isinstance(res["loop"][key], int | float), key
    assert 0 < res["loop"]["jitter_p50_us"] <= res["loop"]["jitter_p99_us"] <= res["loop"]["jitter_max_us"]
    assert res["loop"]["rtt_p99_us"] > 0
    assert res["loop"]["packets_lost"] == res["loop"]["packets_late"] == res["loop"]["packets_invalid"] == 0
    # The criterion presumes both ends keep their period: a loaded machine (the two shared cores, other jobs)
    # delays either end by milliseconds, and the plant runs on meanwhile under the torque it holds. There the run
    # must still be stable (1e-2 rad) and the strict check is reported as skipped for want of real time.
    strict = res["loop"]["jitter_p99_us"] <= 1000 and res["loop"]["skipped"] == 0
    bound = 1e-4 if strict else 1e-2
    for got, ref in zip(res["metrics"]["tracking_rms_rad"], sim["metrics"]["tracking_rms_rad"], strict=True):
        assert got <= max(2 * ref, bound), (res["metrics"]["tracking_rms_rad"], res["loop"])
    robot = json.loads((tmp_path / "robot.json").read_text())
    assert robot["status"] == "finished"  # the controller's HOLD ended it
    assert robot["received"] == res["link"]["sent"]  # loopback: every command arrived
    assert (tmp_path / "run.mcap").read_bytes().endswith(b"\x89MCAP0\r\n")  # a finished log
    if not strict:
        pytest.skip(f"tracking within 1e-4 rad not checked: the machine did not keep the period (jitter p99 "
                    f"{res['loop']['jitter_p99_us']:.0f} us, {res['loop']['skipped']} periods skipped); "
                    f"tracking RMS {res['metrics']['tracking_rms_rad']} rad")


def test_another_joint_count_is_refused_by_both_ends(tmp_path: Path) -> None:
    """The 4-joint crane (3 active) against the penducobot's plant (1 active): both ends exit 2, naming
    both counts."""
    server, port = start_server("--duration", "30")
    try:
        run = run_controller(port, "--urdf", "crane_3dof", "--duration", "2", "--connect-timeout", "10")
    finally:
        code, _, err = finish(server)
    assert code == 2, err
    assert "COMMAND packets for 3 active joints" in err and "has 1" in err and "refused" in err
    assert run.returncode == 2, run.stderr
    assert "MEASUREMENT packets for 2 joints" in run.stderr and "has 4" in run.stderr and "refused" in run.stderr


def test_killed_controller_stops_the_robot(tmp_path: Path) -> None:
    """SIGKILL of the controller in motion: the robot side's watchdog applies zero torque, reports it, and the
    server ends after its grace time ("controller lost", exit 0)."""
    robot_json = tmp_path / "robot.json"
    server, port = start_server("--duration", "60", "--grace", "0.5", "--json", str(robot_json))
    controller = subprocess.Popen([*CLI, "run", "--robot", f"udp://127.0.0.1:{port}", "--duration", "30"],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(6.0)  # the controller's start-up (~2 s on a loaded machine), then seconds in motion
        assert controller.poll() is None, "the controller ended before it was killed"
        os.kill(controller.pid, signal.SIGKILL)
        controller.wait(10)
        t_kill = time.monotonic()
        code, out, err = finish(server, timeout=30)
        ended_after = time.monotonic() - t_kill
    finally:
        if controller.poll() is None:
            controller.kill()
    assert code == 0, err
    robot = json.loads(robot_json.read_text())
    assert robot["status"] == "controller lost"
    assert robot["periods"] > 100  # it ran before the kill
    assert robot["watchdog_trips"] >= 1
    assert robot["watchdog_periods"] >= 0.5 / 1e-3 - 50  # about the grace time at zero torque
    assert "zero torque (watchdog)" in err
    assert ended_after < 10
