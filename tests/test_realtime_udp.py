"""The robot link's controller side compiled (comanip/native/udp.cpp, :class:`comanip.live.udp.UdpRobot`): its
packets against the format written out here with ``struct`` and ``zlib.crc32`` (an independent codec), and the
port driven period by period from Python, which plays the robot over a UDP socket on 127.0.0.1: HOLD before the
first measurement, the newest measurement taken, lost / duplicate / late / invalid / refused packets counted,
the echo and the round-trip time, the timeout (an invalid force sample once, then the feedforward alone), HOLD
at the stop. Then a short run of the compiled loop against a robot that answers every command."""

from __future__ import annotations

import math
import socket
import struct
import threading
import time
import zlib

import numpy as np
import pytest

from comanip.compiled import native_module

nat = native_module()
pytestmark = pytest.mark.skipif(nat is None, reason="comanip was installed without its compiled part")

MEASUREMENT, COMMAND = 1, 2
FORCE_FRESH, CLIPPED = 1, 4
HOLD = 1
NO_ECHO = 0xFFFFFFFF


def packet(kind: int, flags: int, joints: int, seq: int, t: float, echo_seq: int, echo_time: float, hold: float,
           payload, version: int = 1) -> bytes:
    """The format of common.md, written out independently."""
    body = struct.pack("<4sHBBHHIdIIdd", b"CMNP", version, kind, flags, joints, 0, seq, t, echo_seq, 0, echo_time,
                       hold) + struct.pack(f"<{len(payload)}d", *payload)
    return body + struct.pack("<I", zlib.crc32(body))


def unpack(data: bytes):
    magic, version, kind, flags, joints, _, seq, t, echo_seq, _, echo_time, hold = struct.unpack_from(
        "<4sHBBHHIdIIdd", data)
    m = (len(data) - 52) // 8
    assert magic == b"CMNP" and struct.unpack_from("<I", data, 48 + 8 * m)[0] == zlib.crc32(data[: 48 + 8 * m])
    return dict(version=version, kind=kind, flags=flags, joints=joints, seq=seq, time=t, echo_seq=echo_seq,
                echo_time=echo_time, hold=hold), list(struct.unpack_from(f"<{m}d", data, 48))


def test_the_codec_writes_and_reads_the_format_byte_for_byte():
    tau = np.array([1.5, -2.25])
    data = nat.link_encode(COMMAND, HOLD, 2, 7, 12.5, NO_ECHO, 0.0, 0.0, tau)
    assert data == packet(COMMAND, HOLD, 2, 7, 12.5, NO_ECHO, 0.0, 0.0, tau.tolist()) and len(data) == 52 + 16
    meas = packet(MEASUREMENT, FORCE_FRESH, 3, 2**32 - 1, 3.0, 6, 2.5, 1e-4, list(range(8)))
    check, h, payload = nat.link_decode(meas, MEASUREMENT, 3, 8)
    assert check == 0 and payload == list(map(float, range(8)))
    assert (h["seq"], h["time"], h["echo_seq"], h["echo_time"], h["hold"], h["flags"]) == (2**32 - 1, 3.0, 6, 2.5,
                                                                                          1e-4, FORCE_FRESH)
    # the receiver's checks, in order: foreign, version, kind, joints, size and crc
    assert nat.link_decode(b"CMNQ" + meas[4:], MEASUREMENT, 3, 8)[0] == 1
    assert nat.link_decode(meas[:51], MEASUREMENT, 3, 8)[0] == 1
    assert nat.link_decode(packet(MEASUREMENT, 0, 3, 0, 0, 0, 0, 0, [0] * 8, version=2), MEASUREMENT, 3, 8)[0] == 2
    assert nat.link_decode(meas, COMMAND, 3, 8)[0] == 3
    assert nat.link_decode(meas, MEASUREMENT, 4, 10)[0] == 4
    assert nat.link_decode(meas[:-1] + bytes([meas[-1] ^ 1]), MEASUREMENT, 3, 8)[0] == 6
    assert nat.link_decode(meas + b"\0", MEASUREMENT, 3, 8)[0] == 6


@pytest.fixture(scope="module")
def crane():
    from tests.test_live_loop import crane_controller

    return crane_controller()


class FakeRobot:
    """The robot's side on a UDP socket of 127.0.0.1."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.port = self.sock.getsockname()[1]
        self.peer = None

    def command(self):
        data, self.peer = self.sock.recvfrom(65536)
        return unpack(data)

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.peer)


def test_the_port_takes_the_newest_measurement_and_counts_the_others(crane):
    from comanip.live.udp import LinkRefused, UdpRobot

    _, controller = crane
    arm = controller.arm
    n, na = arm.n, len(arm.active_names)
    fake = FakeRobot()
    robot = UdpRobot(arm, controller.dt, robot=("127.0.0.1", fake.port), local=("127.0.0.1", 0), timeout_periods=3)
    port = robot.port
    tau, u_ff = np.full(na, 0.5), np.full(na, 0.25)
    # no measurement yet: zero force, and the commands say HOLD
    _, fx, fy, _ = port.read()
    assert (fx, fy) == (0.0, 0.0)
    port.write(tau, u_ff)
    h, payload = fake.command()
    assert h["kind"] == COMMAND and h["flags"] & HOLD and h["joints"] == na and h["echo_seq"] == NO_ECHO
    # two measurements: the newest is taken; q, v, the force, the handle by the arm's kinematics
    q = np.array(controller.q0) + 0.05
    v = np.linspace(-0.1, 0.2, n)

    def meas(seq: int, echo=(NO_ECHO, 0.0, 0.0), q=q, flags=FORCE_FRESH, version=1, joints=n):
        return packet(MEASUREMENT, flags, joints, seq, time.monotonic(), *echo, [*q, *v, 4.0, -1.0], version)

    fake.send(meas(10, q=q - 0.1))
    fake.send(meas(11))
    time.sleep(0.02)
    state, fx, fy, fresh = port.read()
    np.testing.assert_allclose(state[:n], q, rtol=0, atol=0)
    np.testing.assert_allclose(state[n : 2 * n], v, rtol=0, atol=0)
    pos, vel, _ = arm.handle_kinematics(q, v)  # the Python model's kinematics: an independent reference
    np.testing.assert_allclose(state[2 * n :], [*pos, *vel], rtol=0, atol=1e-12)
    assert (fx, fy, fresh) == (4.0, -1.0, True)
    port.write(tau, u_ff)
    h, payload = fake.command()
    assert h["flags"] == 0 and payload == tau.tolist() and h["echo_seq"] == 11 and 0 <= h["hold"] < 1.0
    # duplicate, late, a gap (2 lost), foreign bytes, a bad crc; another version and another joint count
    fake.send(meas(11))
    fake.send(meas(9))
    fake.send(b"hello")
    fake.send(meas(12)[:-1] + b"\0")
    fake.send(meas(13, version=2))
    fake.send(meas(14, joints=n + 1))
    fake.send(meas(14, echo=(h["seq"], h["time"], 0.001)))  # echoes the command: the round-trip time
    time.sleep(0.02)
    port.read()
    c = robot.link_stats()
    assert (c["accepted"], c["duplicate"], c["late"], c["lost"], c["invalid"], c["refused"]) == (3, 1, 1, 2, 2, 2)
    assert 0 <= c["rtt_last"] < 0.5 and c["rtt_last"] == c["rtt_max"]
    with pytest.raises(LinkRefused, match="format version 2, this controller expects 1"):
        robot.check()
    # three periods without a measurement: the force is invalid once, then zero; the feedforward alone is sent
    reads = [port.read()[1] for _ in range(4)]
    assert reads[:2] == [4.0, 4.0] and math.isnan(reads[2]) and reads[3] == 0.0
    port.write(tau, u_ff)
    assert fake.command()[1] == u_ff.tolist()
    assert robot.link_stats()["link_faults"] == 1
    port.stop()  # the loop's end: HOLD
    assert fake.command()[0]["flags"] & HOLD


def test_the_compiled_loop_runs_against_a_robot_over_the_link(crane):
    from comanip.live import NativeRealTimeLoop
    from comanip.live.udp import UdpRobot

    _, controller = crane
    arm = controller.arm
    n = arm.n
    fake = FakeRobot()
    fake.sock.settimeout(0.2)
    q0 = list(controller.q0)
    stop = threading.Event()
    got: list[dict] = []

    def serve() -> None:  # answers every command with the robot at rest at q0, echoing it
        seq = 0
        while not stop.is_set():
            try:
                h, _ = fake.command()
            except TimeoutError:
                continue
            got.append(h)
            seq += 1
            fake.send(packet(MEASUREMENT, 0, n, seq, time.monotonic(), h["seq"], h["time"], 0.0,
                             [*q0, *([0.0] * n), 0.0, 0.0]))

    th = threading.Thread(target=serve)
    th.start()
    robot = UdpRobot(arm, controller.dt, robot=("127.0.0.1", fake.port), local=("127.0.0.1", 0))
    stats = NativeRealTimeLoop(controller, robot).run(duration=0.5)
    time.sleep(0.05)
    stop.set()
    th.join()
    c = robot.link_stats()
    robot.check()
    assert c["sent"] == stats.periods + 1 and c["accepted"] >= 0.5 * stats.periods, c  # + the HOLD at the end
    assert got[0]["flags"] & HOLD and got[-1]["flags"] & HOLD and not got[len(got) // 2]["flags"] & HOLD
    assert 0 < c["rtt_mean"] < 0.05 and stats.status == "completed"
