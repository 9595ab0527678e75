"""The robot link's controller side compiled (comanip/native/udp.cpp, :class:`comanip.link.native.NativeUdpRobot`)
against its specification, the Python side (comanip.link.packet, :class:`comanip.link.udp.UdpRobot`).

- the codec: the C++ encoder and decoder against the packets built by hand from the format's table
  (``hand_packet``) and against :class:`PacketWriter` / :class:`PacketReader`, both kinds, the bad packets refused
  with the same outcome;
- the port and the Python robot side by side against one robot played here, period by period, with the
  measurements of tests/test_robot_link_udp.py (fresh, stale, duplicate, late, foreign, corrupted, a gap, silence
  to the sensor fault and back): the same readings (to round-off: 1e-12 on the handle's kinematics, the two
  implementations of the arm's; exactly elsewhere), the same commands, the same counts;
- the start's errors (another version, another joint count) as the Python robot raises them (a robot that does
  not answer: tests/test_robot_link_udp.py);
- a short run of the compiled loop against a robot that answers every command.
"""

from __future__ import annotations

import math
import socket
import threading
import time

import numpy as np
import pytest
from test_robot_link_packet import hand_packet
from test_robot_link_udp import FakeRobot, arm  # noqa: F401 (arm: the penducobot fixture)

from comanip.compiled import native_module
from comanip.link import UdpRobot
from comanip.link.packet import (
    COMMAND,
    MEASUREMENT,
    NO_ECHO,
    LinkJointMismatch,
    LinkVersionMismatch,
    MeasurementFlag,
    Outcome,
    PacketReader,
    PacketWriter,
)
from comanip.model import PlanarArm

nat = native_module()
pytestmark = pytest.mark.skipif(nat is None, reason="comanip was installed without its compiled part")

DT = 1e-3
FRESH, WATCHDOG, CLIPPED = (int(MeasurementFlag.FORCE_FRESH), int(MeasurementFlag.WATCHDOG),
                            int(MeasurementFlag.CLIPPED))
_OK, _FOREIGN, _BAD_VERSION, _BAD_KIND, _BAD_JOINTS, _BAD_CRC = 0, 1, 2, 3, 4, 6  # comanip::link::Check


# ---------------------------------------------------------------------------------------------------- the codec
def test_the_codec_writes_what_the_format_and_the_python_writer_write() -> None:
    for kind, joints, payload in ((COMMAND, 2, [1.5, -2.25]), (MEASUREMENT, 3, [0.1 * i - 0.3 for i in range(8)])):
        writer = PacketWriter(kind, joints)
        writer.seq = 2**32 - 1  # the wrap of seq
        writer.payload[:] = payload
        py = bytes(writer.encode(1, 12.5, 7, 3.25, 1e-4))
        cpp = nat.link_encode(kind, 1, joints, 2**32 - 1, 12.5, 7, 3.25, 1e-4, np.array(payload))
        assert cpp == py == hand_packet(kind, 1, joints, 2**32 - 1, 12.5, 7, 3.25, 1e-4, payload)


def _python_outcome(data: bytes, kind: int, joints: int) -> str:
    reader = PacketReader(kind, joints)
    reader.buffer[: len(data)] = data
    try:
        outcome = reader.check(len(data))
    except LinkVersionMismatch:
        return "version"
    except LinkJointMismatch:
        return "joints"
    return "accepted" if outcome == Outcome.ACCEPTED else "invalid"


_CPP_OUTCOME = {_OK: "accepted", _FOREIGN: "invalid", _BAD_KIND: "invalid", _BAD_CRC: "invalid",
                _BAD_VERSION: "version", _BAD_JOINTS: "joints"}


@pytest.mark.parametrize("kind", [MEASUREMENT, COMMAND])
def test_the_decoder_accepts_and_refuses_what_the_python_reader_does(kind: int) -> None:
    joints = 3
    m = 2 * joints + 2 if kind == MEASUREMENT else joints
    payload = [0.5 * i for i in range(m)]
    good = hand_packet(kind, 5, joints, 9, 2.0, 4, 1.5, 2e-4, payload)
    other = COMMAND if kind == MEASUREMENT else MEASUREMENT
    cases = {
        "good": (good, "accepted"),
        "foreign magic": (hand_packet(kind, 0, joints, 9, 2.0, 4, 1.5, 0, payload, magic=b"CMNQ"), "invalid"),
        "short": (good[:51], "invalid"),
        "version 2": (hand_packet(kind, 0, joints, 9, 2.0, 4, 1.5, 0, payload, version=2), "version"),
        "other kind": (hand_packet(other, 0, joints, 9, 2.0, 4, 1.5, 0, payload), "invalid"),
        "other joints": (hand_packet(kind, 0, joints + 1, 9, 2.0, 4, 1.5, 0, payload), "joints"),
        "truncated": (good[:-8], "invalid"),
        "one byte more": (good + b"\0", "invalid"),
        "bad crc": (good[:-1] + bytes([good[-1] ^ 1]), "invalid"),
        "a flipped payload bit": (good[:60] + bytes([good[60] ^ 4]) + good[61:], "invalid"),
    }
    for name, (data, expected) in cases.items():
        check, h, got = nat.link_decode(data, kind, joints, m)
        assert _python_outcome(data, kind, joints) == expected, name
        assert _CPP_OUTCOME[check] == expected, name
    check, h, got = nat.link_decode(good, kind, joints, m)
    reader = PacketReader(kind, joints)
    reader.buffer[: len(good)] = good
    assert reader.check(len(good)) == Outcome.ACCEPTED
    assert got == reader.payload.tolist() == payload
    assert (h["flags"], h["seq"], h["time"], h["echo_seq"], h["echo_time"], h["hold"]) == (
        reader.flags, reader.seq, reader.time, reader.echo_seq, reader.echo_time, reader.hold)


# ------------------------------------------------------------------------ the port beside the Python robot
class ScriptedRobot(FakeRobot):
    """The robot's side on one socket of 127.0.0.1 for several controllers: while :attr:`answering` it sends
    every controller that sent a command a measurement (``q, v, force``) every millisecond; then the test sends
    each controller the same datagrams, with ``seq`` counted per controller."""

    def __init__(self, q: list[float], v: list[float], force: list[float], *, version: int = 1,
                 joints: int = 2) -> None:
        self.version, self.joints = version, joints
        self.next_seq: dict[tuple, int] = {}
        self.commands: dict[tuple, list[bytes]] = {}
        self.answering = threading.Event()
        self.answering.set()
        super().__init__(q, v, force)

    def _serve(self) -> None:
        while not self.stopped.is_set():
            try:
                data, peer = self.sock.recvfrom(1000)
                self.commands.setdefault(peer, []).append(data)
            except (TimeoutError, OSError):
                pass
            if self.answering.is_set():
                for peer in list(self.commands):
                    self.send(peer, 0, FRESH, self.payload, version=self.version, joints=self.joints)

    def send(self, peer: tuple, offset: int, flags: int, payload: list[float], *, echo: tuple = (NO_ECHO, 0.0, 0.0),
             version: int = 1, joints: int = 2, advance: bool = True) -> None:
        """A measurement ``offset`` after the peer's next ``seq`` (0: the next; -1: the newest again)."""
        seq = self.next_seq.get(peer, 0) + offset
        if advance:
            self.next_seq[peer] = seq + 1
        self.sock.sendto(hand_packet(MEASUREMENT, flags, joints, seq & 0xFFFFFFFF, time.perf_counter(), *echo,
                                     payload, version=version), peer)


def _native_robot(arm: PlanarArm, port: int, **kwargs):
    from comanip.link import NativeUdpRobot

    return NativeUdpRobot(arm, DT, "127.0.0.1", port, bind=("127.0.0.1", 0), **kwargs)


def test_the_port_reads_like_the_python_robot(arm: PlanarArm) -> None:
    q, v, force = [-0.7, 0.1], [0.05, -0.02], [3.0, -1.0]
    q2, v2, force2 = [-0.6, 0.2], [0.1, 0.03], [-2.0, 0.5]
    n, timeout = arm.n, 5
    robot = ScriptedRobot(q, v, force)
    try:
        py = UdpRobot(arm, DT, "127.0.0.1", robot.port, timeout_periods=timeout, bind=("127.0.0.1", 0))
        cpp = _native_robot(arm, robot.port, timeout_periods=timeout)
        py.start()
        cpp.start()
        robot.answering.clear()
        time.sleep(0.05)
        peers = {"py": ("127.0.0.1", py.sock.getsockname()[1]), "cpp": ("127.0.0.1", cpp.local_port)}
        reading = py.create_reading()
        py.read(reading)  # what the start left waiting
        cpp.port.read()
        base = {"py": py.stats(), "cpp": cpp.stats()}
        assert base["py"].received >= 2 and base["cpp"].received >= 2  # the start (each took its own time)

        def period(*datagrams) -> tuple:
            """Send both the same datagrams, then one period each: the two readings."""
            for who, peer in peers.items():
                for d in datagrams:
                    if isinstance(d, bytes):
                        robot.sock.sendto(d, peer)
                    else:
                        offset, flags, payload, kwargs = d
                        robot.send(peer, offset, flags, payload, **kwargs)
            time.sleep(0.01)
            py.read(reading)
            state, fx, fy, fresh = cpp.port.read()
            return (reading.state.copy(), [*reading.force], reading.fresh), (np.array(state), [fx, fy], fresh)

        bad_crc = hand_packet(MEASUREMENT, FRESH, n, 10**6, 0.0, NO_ECHO, 0.0, 0.0, robot.payload)
        script = [
            [(0, FRESH, [*q, *v, *force], {})],  # a fresh force sample
            [(0, 0, [*q, *v, *force], {})],  # a new measurement, the force not a new sample
            [(-1, FRESH, [*q2, *v2, *force2], {"advance": False}),  # a duplicate, a late one, foreign, corrupted
             (-3, FRESH, [*q2, *v2, *force2], {"advance": False}), b"hello", bad_crc[:-1] + b"\0"],
            [(2, WATCHDOG | CLIPPED, [*q2, *v2, *force2], {"echo": (0, time.perf_counter() - 1e-3, 2e-4)})],  # 2 lost
            *[[] for _ in range(timeout + 3)],  # silence: advanced at the velocity, then the sensor fault
            [(0, FRESH, [*q, *v, *force], {})],  # back
        ]
        results = []
        for datagrams in script:
            (sp, fp, frp), (sc, fc, frc) = period(*datagrams)
            np.testing.assert_array_equal(sc[: 2 * n], sp[: 2 * n])  # q advanced, v: the same operations
            np.testing.assert_allclose(sc[2 * n :], sp[2 * n :], rtol=0, atol=1e-12)  # the handle: round-off
            assert np.array_equal(fc, fp, equal_nan=True) and frc == frp
            results.append((sp[:n].copy(), fp, frp))
        # the rules themselves (the Python robot's, tests/test_robot_link_udp.py): fresh, advance, fault
        assert [r[2] for r in results] == [True, False, False, False] + [False] * (timeout + 3) + [True]
        np.testing.assert_allclose(results[2][0], np.add(q, np.multiply(v, DT)), rtol=0, atol=1e-15)
        faults = [math.isnan(r[1][0]) for r in results[4:-1]]
        assert faults == [False] * (timeout - 1) + [True] * 4
        # the commands: the same torques (clipped to the effort limit), HOLD at the stop
        limit = float(np.asarray(arm.effort_limit)[list(arm.active_indices)][0])
        tau = np.array([10 * limit])
        py.write(tau)
        cpp.port.write(tau, np.zeros(1))  # (the second argument, u_ff, is not used by the link)
        for r in (py, cpp):
            assert list(r.applied_torque) == [limit] and r.saturated
        time.sleep(0.02)
        py.stop()
        cpp.stop()
        time.sleep(0.05)
        for peer in peers.values():
            sent = robot.commands[peer]
            assert sent[-4][6] == COMMAND and sent[-4][7] == 0 and np.frombuffer(sent[-4], "<f8", 1, 48)[0] == limit
            assert [c[7] for c in sent[-3:]] == [1, 1, 1]  # HOLD
        sp, sc = py.stats().to_dict(), cpp.stats().to_dict()
        for key in sp:
            if key.startswith("rtt"):
                continue
            assert sc[key] - base["cpp"].to_dict()[key] == sp[key] - base["py"].to_dict()[key], key
        assert (sp["lost"] - base["py"].lost, sp["duplicate"] - base["py"].duplicate, sp["late"] - base["py"].late,
                sp["invalid"] - base["py"].invalid, sp["faults"], sp["fault_periods"]) == (2, 1, 1, 2, 1, 4)
        assert sp["watchdog_periods"] == sp["clipped_periods"] == 1 + timeout + 3  # the flags of the newest
        # the round-trip time of the one echo: 1 ms - 0.2 ms held + the time to read it, on the two clocks' bins
        assert 0.8e-3 <= sc["rtt_max"] < 0.8e-3 + 0.05 and abs(sc["rtt_max"] - sp["rtt_max"]) < 0.02
        assert sc["rtt_p50"] == pytest.approx(math.ceil(sc["rtt_max"] * 1e6 + 1e-9) * 1e-6, abs=1.01e-6)
    finally:
        robot.close()


@pytest.mark.parametrize("peer, error, text", [
    ({"version": 2}, LinkVersionMismatch, "packets of version 2, this end speaks version 1"),
    ({"joints": 3}, LinkJointMismatch, "MEASUREMENT packets for 3 joints"),
])
def test_a_refused_robot_is_refused_at_the_start_as_by_the_python_robot(arm, peer, error, text) -> None:
    robot = ScriptedRobot([0.0] * peer.get("joints", 2), [0.0] * peer.get("joints", 2), [0.0, 0.0], **peer)
    try:
        for make in (lambda: UdpRobot(arm, DT, "127.0.0.1", robot.port, connect_timeout=2.0),
                     lambda: _native_robot(arm, robot.port, connect_timeout=2.0)):
            with pytest.raises(error, match=text) as e:
                make().start()
            assert f"the robot at udp://127.0.0.1:{robot.port}" in str(e.value)
    finally:
        robot.close()


# ------------------------------------------------------------------------------------------- the compiled loop
@pytest.fixture(scope="module")
def crane():
    from tests.test_live_loop import crane_controller

    return crane_controller()


def test_the_compiled_loop_runs_against_a_robot_over_the_link(crane):
    from comanip.live import NativeRealTimeLoop

    _, controller = crane
    arm = controller.arm
    n = arm.n
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(DT)
    q0 = list(controller.q0)
    stop = threading.Event()
    got: list[bytes] = []

    def serve() -> None:  # the robot at rest at q0, a measurement every period echoing the newest command
        seq, peer, echo = 0, None, (NO_ECHO, 0.0)
        reader = PacketReader(COMMAND, len(arm.active_names))
        while not stop.is_set():
            try:
                nbytes, peer = sock.recvfrom_into(reader.buffer)
                got.append(bytes(reader.buffer[:nbytes]))
                if reader.check(nbytes) == Outcome.ACCEPTED:
                    echo = (reader.seq, reader.time)
            except TimeoutError:
                pass
            if peer is not None:
                seq += 1
                sock.sendto(hand_packet(MEASUREMENT, 0, n, seq, time.perf_counter(), *echo, 0.0,
                                        [*q0, *([0.0] * n), 0.0, 0.0]), peer)

    th = threading.Thread(target=serve)
    th.start()
    try:
        robot = _native_robot(arm, sock.getsockname()[1])
        robot.start()
        holds = robot.stats().sent
        stats = NativeRealTimeLoop(controller, robot).run(duration=0.5)
        robot.stop()  # the loop's end sent the HOLDs already: nothing more
        time.sleep(0.05)
    finally:
        stop.set()
        th.join()
        sock.close()
    k = robot.stats()
    assert k.sent == holds + stats.periods + 3 and k.received >= 0.5 * stats.periods, k
    assert got[0][7] == 1 and [c[7] for c in got[-3:]] == [1, 1, 1] and got[len(got) // 2][7] == 0
    assert 0 < k.rtt_p50 <= k.rtt_p99 <= k.rtt_max + 1e-6 and k.rtt_p50 < 0.05 and stats.status == "completed"
    assert stats.backend == "native"
