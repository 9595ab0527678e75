"""The controller's side (UdpRobot) against a robot played by the test with hand-built packets: connection,
the handle's kinematics, a late measurement advanced at its velocity, clipping to the URDF's effort limits, the sensor fault after N silent periods, HOLD at
the end, and the errors of a bad address or a robot that does not answer."""

from __future__ import annotations

import math
import socket
import threading
import time
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from test_robot_link_packet import hand_packet

from comanip.compiled import native_module
from comanip.data import penducobot_urdf
from comanip.exceptions import InvalidParameter
from comanip.link import LinkTimeout, NativeUdpRobot, UdpRobot, parse_udp_url
from comanip.link.packet import COMMAND, MEASUREMENT
from comanip.model import PlanarArm

DT = 1e-3


@pytest.fixture(scope="module")
def arm() -> PlanarArm:
    return PlanarArm.from_urdf(penducobot_urdf())


def test_url() -> None:
    assert parse_udp_url("udp://127.0.0.1:9870") == ("127.0.0.1", 9870)
    for bad in ("tcp://127.0.0.1:9870", "udp://127.0.0.1", "udp://:9870", "127.0.0.1:9870", "udp://h:99999"):
        with pytest.raises(InvalidParameter, match="udp://HOST:PORT"):
            parse_udp_url(bad)


@pytest.mark.parametrize("backend", [
    "python",
    pytest.param("native", marks=pytest.mark.skipif(native_module() is None, reason="no compiled part")),
])
def test_a_robot_that_does_not_answer(arm: PlanarArm, backend: str) -> None:
    """Both controller's ends (the compiled one: tests/test_robot_link_native.py)."""
    quiet = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    quiet.bind(("127.0.0.1", 0))
    robot = (UdpRobot if backend == "python" else NativeUdpRobot)(arm, DT, "127.0.0.1", quiet.getsockname()[1],
                                                                 connect_timeout=0.2)
    t0 = time.monotonic()
    with pytest.raises(LinkTimeout, match="start the robot side first"):
        robot.start()
    assert time.monotonic() - t0 < 2.0
    assert quiet.recv(1000)[6:8] == bytes([COMMAND, 1])  # it did send HOLD commands
    quiet.close()


class FakeRobot:
    """A robot that sends the measurement ``q, v, force`` (seq counting up) every millisecond to whoever sent it
    a datagram last, unless :attr:`silent`."""

    def __init__(self, q: list[float], v: list[float], force: list[float]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(DT)
        self.port = self.sock.getsockname()[1]
        self.payload = [*q, *v, *force]
        self.received: list[bytes] = []
        self.silent = threading.Event()
        self.stopped = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        seq, peer = 0, None
        while not self.stopped.is_set():
            try:
                data, peer = self.sock.recvfrom(1000)
                self.received.append(data)
            except TimeoutError:
                pass
            if peer is not None and not self.silent.is_set():
                self.sock.sendto(hand_packet(MEASUREMENT, 1, 2, seq, time.perf_counter(), 0, 0.0, 0.0,
                                             self.payload), peer)
                seq += 1

    def close(self) -> None:
        self.stopped.set()
        self.thread.join(2)
        self.sock.close()


def test_reads_clips_faults_and_holds(arm: PlanarArm) -> None:
    q, v, force = [-0.7, 0.1], [0.05, -0.02], [3.0, -1.0]
    fake = FakeRobot(q, v, force)
    try:
        robot = UdpRobot(arm, DT, "127.0.0.1", fake.port, timeout_periods=5, connect_timeout=5.0)
        robot.start()
        reading = robot.create_reading()
        for _ in range(100):  # a period with a new measurement
            robot.read(reading)
            if reading.fresh:
                break
            time.sleep(DT)
        assert reading.q.tolist() == q and reading.v.tolist() == v and reading.force.tolist() == force
        assert reading.fresh
        np.testing.assert_allclose(reading.handle_pos, arm.handle_position(q), atol=1e-12)
        np.testing.assert_allclose(reading.handle_vel, arm.handle_jacobian(q) @ v, atol=1e-12)
        # the effort limit of the active joint, read from the URDF text itself
        root = ET.parse(penducobot_urdf()).getroot()
        limit = float(next(j for j in root.iter("joint") if j.get("name") == "theta").find("limit").get("effort"))
        robot.write(np.array([10 * limit]))
        time.sleep(0.05)
        sent = fake.received[-1]
        assert sent[6] == COMMAND and sent[7] == 0  # a torque command
        assert np.frombuffer(sent, "<f8", 1, 48)[0] == limit
        assert robot.applied_torque.tolist() == [limit] and robot.saturated
        # silent: the sample is a sensor fault after timeout_periods periods without a measurement
        fake.silent.set()
        time.sleep(0.05)
        robot.read(reading)  # drains what came before the silence
        faults = []
        for s in range(1, 9):
            robot.read(reading)
            faults.append(math.isnan(reading.force[0]))
            # the last measurement advanced at its velocity over the periods since (up to the fault)
            np.testing.assert_allclose(reading.q, np.add(q, np.multiply(v, min(s, 5) * DT)), rtol=0, atol=1e-15)
        assert faults == [False] * 4 + [True] * 4
        assert not reading.fresh
        assert robot.stats().fault_periods == 4 and robot.stats().faults == 1
        robot.stop()
        time.sleep(0.05)
        assert fake.received[-1][7] == 1  # HOLD
    finally:
        fake.close()
