"""The robot link under a bad network: a UDP relay in the test process between ``comanip run`` and ``comanip
serve-plant`` drops, duplicates, reorders, truncates and forges datagrams, or silences the robot; the counts both
ends report are compared with what the relay did.

The relay reads nothing of what it forwards but, for the silent robot, the flags and first torque of the
commands (at their offsets in the packet format).
"""

from __future__ import annotations

import json
import random
import selectors
import socket
import struct
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from test_robot_link import CLI, finish, start_server

RUN_SECONDS = 2.5


class Relay:
    """Forwards datagrams between the controller (who sends to :attr:`port`) and the robot at ``robot_port``,
    through ``impair(direction, data) -> list of datagrams to send`` (direction ``"command"`` or
    ``"measurement"``)."""

    def __init__(self, robot_port: int, impair) -> None:  # type: ignore[no-untyped-def]
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.to_robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_robot.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.robot = ("127.0.0.1", robot_port)
        self.controller = None
        self.impair = impair

    def serve(self, proc: subprocess.Popen, timeout: float) -> None:
        """Relay until ``proc`` (the controller) ends."""
        sel = selectors.DefaultSelector()
        sel.register(self.sock, selectors.EVENT_READ, "command")
        sel.register(self.to_robot, selectors.EVENT_READ, "measurement")
        deadline = time.monotonic() + timeout
        while proc.poll() is None and time.monotonic() < deadline:
            for key, _ in sel.select(timeout=0.05):
                sock: socket.socket = key.fileobj  # type: ignore[assignment]
                data, addr = sock.recvfrom(65536)
                if key.data == "command":
                    self.controller = addr
                    for out in self.impair("command", data):
                        self.to_robot.sendto(out, self.robot)
                else:
                    for out in self.impair("measurement", data):
                        if self.controller is not None:
                            self.sock.sendto(out, self.controller)
        # the controller's last HOLD commands, if they came after its end
        self.sock.setblocking(False)
        try:
            while True:
                data, _ = self.sock.recvfrom(65536)
                self.to_robot.sendto(data, self.robot)
        except BlockingIOError:
            pass

    def close(self) -> None:
        self.sock.close()
        self.to_robot.close()


def run_through(tmp_path: Path, impair, *run_args: str, seconds: float = RUN_SECONDS):  # type: ignore[no-untyped-def]
    """The two ends through a relay: (the controller's JSON, the robot's JSON, the relay)."""
    server, port = start_server("--duration", "60", "--json", str(tmp_path / "robot.json"))
    relay = Relay(port, impair)
    try:
        proc = subprocess.Popen([*CLI, "run", "--robot", f"udp://127.0.0.1:{relay.port}", "--duration", str(seconds),
                                 "--json", str(tmp_path / "run.json"), *run_args],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        relay.serve(proc, timeout=60)
        code, out, err = finish(proc)
        assert code == 0, err
    finally:
        s_code, _, s_err = finish(server)
        relay.close()
    assert s_code == 0, s_err
    return (json.loads((tmp_path / "run.json").read_text()), json.loads((tmp_path / "robot.json").read_text()),
            relay)


class Impairment:
    """One kind of impairment, applied to both directions; ``done`` counts what it did per direction."""

    def __init__(self, kind: str, seed: int = 7) -> None:
        self.kind = kind
        self.rng = random.Random(seed)
        self.count = {"command": 0, "measurement": 0}
        self.done = {"command": 0, "measurement": 0}
        self.held: dict[str, bytes | None] = {"command": None, "measurement": None}

    def __call__(self, direction: str, data: bytes) -> list[bytes]:
        self.count[direction] += 1
        i = self.count[direction]
        if i < 50:  # the connection's first packets pass
            return [data]
        if self.kind == "loss":
            if self.rng.random() < 0.05:
                self.done[direction] += 1
                return []
            return [data]
        if self.kind == "duplicate":
            if i % 10 == 0:
                self.done[direction] += 1
                return [data, data]
            return [data]
        if self.kind == "reorder":  # every 20th is held and sent after the next one
            if self.held[direction] is not None:
                held, self.held[direction] = self.held[direction], None
                return [data, held]  # type: ignore[list-item]
            if i % 20 == 0:
                self.held[direction] = data
                self.done[direction] += 1
                return []
            return [data]
        # corrupt: every 25th truncated by 4 bytes, every 30th followed by a foreign datagram
        out = [data[:-4]] if i % 25 == 0 else [data]
        if i % 30 == 0:
            out.append(b"GET / HTTP/1.1\r\n\r\n")
        self.done[direction] += (i % 25 == 0) + (i % 30 == 0)
        return out


@pytest.mark.parametrize("kind", ["loss", "duplicate", "reorder", "corrupt"])
def test_network_faults_are_counted_and_the_run_completes(tmp_path: Path, kind: str) -> None:
    imp = Impairment(kind)
    # the relay runs in this process: on a loaded machine it stalls for tens of milliseconds while the compiled
    # loop (SCHED_FIFO) keeps its periods, and 20 silent periods are a sensor fault; these impairments are not
    # one at 100 either
    run, robot, _ = run_through(tmp_path, imp, "--timeout-periods", "100")
    loop, link = run["loop"], run["link"]
    assert run["status"] == "completed"
    assert robot["status"] == "finished"
    meas, cmds = imp.done["measurement"], imp.done["command"]
    assert meas > 20 and cmds > 20, imp.done  # the impairment did happen, in both directions
    tail = 3  # the last packets of a direction may be impaired after its receiver stopped counting
    if kind == "loss":
        # a lost packet is seen as a gap in the sequence when the next one comes
        assert meas - tail <= loop["packets_lost"] <= meas
        assert cmds - tail <= robot["lost"] <= cmds
        assert link["duplicate"] == link["late"] == link["invalid"] == 0
    elif kind == "duplicate":
        assert meas - tail <= link["duplicate"] <= meas and cmds - tail <= robot["duplicate"] <= cmds
        assert loop["packets_lost"] == loop["packets_late"] == robot["lost"] == robot["late"] == 0
    elif kind == "reorder":
        # the newer packet comes first (a gap of one: counted lost), then the held one (late)
        assert meas - tail <= loop["packets_late"] <= meas and cmds - tail <= robot["late"] <= cmds
        assert loop["packets_lost"] == loop["packets_late"] and robot["lost"] == robot["late"]
    else:
        truncated_m = sum(1 for i in range(50, imp.count["measurement"] + 1) if i % 25 == 0)
        assert meas - tail <= loop["packets_invalid"] <= meas
        assert cmds - tail <= robot["invalid"] <= cmds
        assert truncated_m - tail <= loop["packets_lost"] <= truncated_m  # a truncated packet's seq is missing
    # none of these is a sensor fault, and the controller keeps tracking (a period's measurement missing at most)
    assert loop["sensor_fault_periods"] == 0
    assert max(run["metrics"]["tracking_rms_rad"]) < 1e-2


def test_silent_robot_stops_smoothly(tmp_path: Path) -> None:
    """The robot's measurements stop reaching the controller in motion: after ``--timeout-periods`` the controller
    reads a sensor fault, the generator stops within ε_f at a bounded deceleration, and the torque the robot
    receives falls back to the feedforward: no step larger than twice the run's largest normal one, no fall to
    zero."""
    from comanip.log.reader import read_log
    from comanip.scenario import load_scenario, paper_scenario_path

    silence_after = 1800  # measurements (about 1.8 s into the run: the paper's sine force pushes from ~0.75 s)
    commands: list[float] = []
    count = {"measurement": 0}

    def impair(direction: str, data: bytes) -> list[bytes]:
        if direction == "command":
            if struct.unpack_from("<B", data, 7)[0] == 0:  # a torque command (not HOLD): tau[0] at offset 48
                commands.append(struct.unpack_from("<d", data, 48)[0])
            return [data]
        count["measurement"] += 1
        return [data] if count["measurement"] <= silence_after else []

    log = tmp_path / "run.mcap"
    run, robot, _ = run_through(tmp_path, impair, "--timeout-periods", "20", "--out", str(log), seconds=3.5)
    assert run["status"] == "completed" and robot["status"] == "finished"
    assert run["loop"]["sensor_fault_periods"] > 1000  # silent to the end
    assert robot["watchdog_trips"] == 0  # the controller kept commanding
    # the generator's stop, from the controller's log: the first fault, the reference speed after it
    c = load_scenario(paper_scenario_path()).controller
    state = read_log(log).state
    fault = np.flatnonzero(state["fault"])
    assert fault.size, "no fault stop in the log"
    k = int(fault[0])
    speed = state["ref_speed"]
    assert speed[k - 1] > 0.5 * c.v0  # moving when the fault came
    stop = k + round(c.eps_f / 1e-3) + 2
    assert np.all(speed[stop : stop + 200] <= 1e-9)  # stopped within ε_f
    # the quintic's deceleration bound 1.875·V0/ε_f [m/s²] (paper eq. 4), per period, with 1 % for rounding
    assert np.abs(np.diff(speed[k - 1 : stop])).max() <= 1.01 * 1.875 * c.v0 / c.eps_f * 1e-3
    # the torques the robot received: no jump at the fault, never towards zero
    tau = np.array(commands)
    steps = np.abs(np.diff(tau))
    silent_at = silence_after + 20  # about where the fault began, in commands
    before, around = steps[100 : silent_at - 30], steps[silent_at - 30 : silent_at + 60]
    assert around.max() <= 2 * before.max(), (around.max(), before.max())
    assert np.abs(tau[silent_at:]).min() > 0.5 * np.abs(tau[:silent_at]).min()
