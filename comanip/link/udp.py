"""The controller's side of the robot link: :class:`UdpRobot`, a :class:`~comanip.live.robot.RobotIO` over UDP.

The real-time loop (:class:`~comanip.live.loop.RealTimeLoop`) drives it as it drives the simulated robot::

    robot = UdpRobot.from_url("udp://127.0.0.1:9870", arm, dt)
    robot.start()          # HOLD commands until the robot's first measurement (or LinkTimeout)
    ... RealTimeLoop(controller, robot).run(duration) ...
    robot.stop()           # HOLD: the robot puts its brakes on

Each period :meth:`read` drains the socket without blocking and takes the newest valid measurement (the packet
format and its checks: :mod:`comanip.link.packet`); the handle's position and velocity come from the measured
``q``, ``v`` through the arm's kinematics. A period without a new measurement advances the last one's angles at its
velocity (a robot a little late, a lost datagram). After ``timeout_periods`` periods without a measurement the sample is
a **sensor fault**: the force read is NaN, so that the trajectory generator latches its fault and stops within
ε_f, and the controller, whose measurement is invalid, commands its feedforward alone (``u_ff``, the inverse
dynamics of the stopping reference: no feedback on a stale state, no jump to zero). :meth:`write` clips the
torques to the URDF's effort limits and sends one COMMAND echoing the newest measurement.
"""

from __future__ import annotations

import math
import socket
import time
import urllib.parse
from dataclasses import dataclass
from typing import Any

import numpy as np

from comanip.exceptions import InvalidParameter
from comanip.link.packet import (
    COMMAND,
    MEASUREMENT,
    NO_ECHO,
    CommandFlag,
    LinkError,
    MeasurementFlag,
    Outcome,
    PacketCounts,
    PacketReader,
    PacketWriter,
)
from comanip.live.loop import histogram_quantile
from comanip.live.robot import RobotReading
from comanip.model import PlanarArm

__all__ = ["LinkEnd", "LinkStats", "LinkTimeout", "UdpRobot", "open_socket", "parse_udp_url"]

_RTT_BINS = 50_000  # 1 µs bins up to 50 ms, the last one for anything later


class LinkTimeout(LinkError):
    """The robot did not answer within ``timeout`` seconds."""

    def __init__(self, address: str, timeout: float) -> None:
        self.address, self.timeout = address, float(timeout)
        super().__init__(f"no measurement from the robot at {address} within {self.timeout:g} s: start the robot "
                         f"side first (comanip serve-plant --port PORT, or the robot's driver) and check the host "
                         "and port")


def parse_udp_url(url: str) -> tuple[str, int]:
    """``udp://HOST:PORT`` as (host, port).

    Raises:
        InvalidParameter: another scheme, no host or no port.
    """
    parts = urllib.parse.urlsplit(url)
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme != "udp" or not parts.hostname or port is None or parts.path not in ("", "/"):
        raise InvalidParameter("--robot", url, "udp://HOST:PORT, the robot side's address (e.g. udp://127.0.0.1:9870)")
    return parts.hostname, port


def open_socket(host: str, port: int) -> socket.socket:
    """A non-blocking UDP socket bound to ``(host, port)`` (IPv6 when ``host`` has a colon; port 0: a free one)."""
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, int(port)))
    except BaseException:
        sock.close()
        raise
    sock.setblocking(False)
    return sock


@dataclass(frozen=True)
class LinkStats(PacketCounts):
    """What the controller's end of the link counted.

    Attributes:
        sent: commands sent; received: measurements accepted; lost, duplicate, late, invalid: measurements
            missing in the sequence, duplicated, late or reordered, foreign or corrupted (:class:`PacketCounts
            <comanip.link.packet.PacketCounts>`).
        fault_periods: periods read as a sensor fault (no measurement for ``timeout_periods``); faults: how often
            one began.
        rtt_p50, rtt_p99, rtt_max: [s] round-trip times (1 µs resolution); watchdog_periods, clipped_periods:
            measurements the robot flagged WATCHDOG, CLIPPED.
    """

    fault_periods: int
    faults: int
    rtt_p50: float
    rtt_p99: float
    rtt_max: float
    watchdog_periods: int
    clipped_periods: int


class LinkEnd:
    """What both controller's ends of the link (:class:`UdpRobot`, :class:`~comanip.link.native.NativeUdpRobot`)
    take and check.

    Args:
        arm: the controller's model of the robot; dt: the control period [s].
        host, port: the robot side's address.
        timeout_periods: periods without a measurement that make the sample a sensor fault (N ≥ 1).
        connect_timeout: [s] :meth:`start` waits this long for the first measurement.
        phase: [s] :meth:`start` returns this long after a measurement arrived (default half a period), so that
            a loop started then reads each measurement about ``phase`` after the robot sent it: a robot or a
            controller late by less than that still meets the other's period.
        bind: the local (host, port) to send from (default: any free port).
    """

    def __init__(self, arm: PlanarArm, dt: float, host: str, port: int, *, timeout_periods: int = 20,
                 connect_timeout: float = 5.0, phase: float | None = None,
                 bind: tuple[str, int] | None = None) -> None:
        if not (isinstance(timeout_periods, int) and timeout_periods >= 1):
            raise InvalidParameter("timeout_periods", timeout_periods, "a number of periods >= 1")
        if not (isinstance(connect_timeout, int | float) and connect_timeout > 0):
            raise InvalidParameter("connect_timeout", connect_timeout, "a time [s] > 0")
        self.arm, self.dt = arm, float(dt)
        self.phase = 0.5 * self.dt if phase is None else float(phase)
        if not 0.0 <= self.phase < self.dt:
            raise InvalidParameter("phase", phase, f"a time [s] in [0, dt = {self.dt:g})")
        self.address = (host, int(port))
        self.timeout_periods, self.connect_timeout = timeout_periods, float(connect_timeout)
        self.bind = bind

    @classmethod
    def from_url(cls, url: str, arm: PlanarArm, dt: float, **kwargs: Any) -> Any:
        """A robot at ``udp://HOST:PORT``."""
        host, port = parse_udp_url(url)
        return cls(arm, dt, host, port, **kwargs)

    @property
    def url(self) -> str:
        return f"udp://{self.address[0]}:{self.address[1]}"


class UdpRobot(LinkEnd):
    """A robot behind the UDP link (see the module documentation; the arguments: :class:`LinkEnd`)."""

    def __init__(self, arm: PlanarArm, dt: float, host: str, port: int, **options: Any) -> None:
        super().__init__(arm, dt, host, port, **options)
        self._bind = self.bind or ("0.0.0.0" if ":" not in host else "::", 0)
        self.n, self.active = arm.n, list(arm.active_indices)
        self.limit = np.asarray(arm.effort_limit, dtype=float)[self.active]
        self.applied_torque = np.zeros(len(self.active))
        self.saturated = False
        self.reader = PacketReader(MEASUREMENT, self.n, peer=f"the robot at {self.url}")
        self.writer = PacketWriter(COMMAND, len(self.active))
        # the newest measurement: q, v, force, flags, when it was received (this end's clock)
        self._q, self._v, self._force = np.zeros(self.n), np.zeros(self.n), np.zeros(2)
        self._flags = 0
        self._seq, self._time, self._received_at = NO_ECHO, 0.0, 0.0
        self._silent = 0  # periods since the last accepted measurement
        self._rtt = np.zeros(_RTT_BINS, dtype=np.int64)
        self._rtt_max = 0.0
        self._last_echo = NO_ECHO
        self.fault_periods = self.faults = self.watchdog_periods = self.clipped_periods = 0
        self.sock: socket.socket | None = None

    # ------------------------------------------------------------------ start and stop
    def start(self) -> None:
        """Open the socket and send HOLD commands every period until the robot's first valid measurement.

        Raises:
            LinkTimeout: no measurement within ``connect_timeout``.
            LinkVersionMismatch, LinkJointMismatch: the robot speaks another version or has another joint count.
        """
        self.sock = open_socket(*self._bind)
        deadline = time.perf_counter() + self.connect_timeout
        try:
            while self.reader.sequence.accepted == 0:
                if time.perf_counter() > deadline:
                    raise LinkTimeout(self.url, self.connect_timeout)
                self._send(CommandFlag.HOLD)
                time.sleep(self.dt)
                self._drain()
            self._sync(deadline)
        except BaseException:
            self.sock.close()
            self.sock = None
            raise
        self._silent = 0

    def _sync(self, deadline: float) -> None:
        """Wait (blocking) for the robot's next measurement, sent right after the robot's period, then ``phase``
        more: a loop started then runs its periods ``phase`` after the robot's (on one clock; a robot on
        another drifts slowly)."""
        sock = self.sock
        accepted = self.reader.sequence.accepted
        try:
            while self.reader.sequence.accepted == accepted:
                remaining = deadline - time.perf_counter()
                if remaining <= 0:
                    raise LinkTimeout(self.url, self.connect_timeout)
                sock.settimeout(remaining)  # type: ignore[union-attr]
                try:
                    nbytes = sock.recv_into(self.reader.buffer)  # type: ignore[union-attr]
                except TimeoutError:
                    continue
                except OSError:
                    continue
                self._accept(nbytes)
        finally:
            sock.setblocking(False)  # type: ignore[union-attr]
        until = self._received_at + self.phase
        while time.perf_counter() < until:
            pass

    def stop(self) -> None:
        """Send HOLD (a few times: a datagram may be lost) and close the socket."""
        if self.sock is None:
            return
        try:
            for _ in range(3):
                self._send(CommandFlag.HOLD)
        finally:
            self.sock.close()
            self.sock = None

    close = stop

    def __enter__(self) -> UdpRobot:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ per period
    def _send(self, flags: int) -> None:
        now = time.perf_counter()
        hold = now - self._received_at if self._seq != NO_ECHO else 0.0
        packet = self.writer.encode(flags, now, self._seq, self._time, hold)
        try:
            self.sock.sendto(packet, self.address)  # type: ignore[union-attr]
        except OSError:  # the robot's port is closed, or the network is down: its watchdog stops it
            return

    def _drain(self) -> bool:
        """Receive every waiting datagram; keep the newest valid measurement. True if one was accepted."""
        reader, sock = self.reader, self.sock
        got = False
        while True:
            try:
                nbytes = sock.recv_into(reader.buffer)  # type: ignore[union-attr]
            except (BlockingIOError, InterruptedError):
                return got
            except OSError:  # an ICMP error of an earlier send (port unreachable): nothing received
                continue
            got = self._accept(nbytes) or got

    def _accept(self, nbytes: int) -> bool:
        """Check a received datagram; keep it if it is the newest valid measurement."""
        reader = self.reader
        if reader.check(nbytes) != Outcome.ACCEPTED:
            return False
        now = time.perf_counter()
        p, n = reader.payload, self.n
        self._q[:] = p[:n]
        self._v[:] = p[n : 2 * n]
        self._force[:] = p[2 * n :]
        self._flags, self._seq, self._time, self._received_at = reader.flags, reader.seq, reader.time, now
        if reader.echo_seq != NO_ECHO and reader.echo_seq != self._last_echo:  # echoes a new command
            self._last_echo = reader.echo_seq
            rtt = now - reader.echo_time - reader.hold
            if rtt > self._rtt_max:
                self._rtt_max = rtt
            b = int(rtt * 1e6)
            self._rtt[min(max(b, 0), _RTT_BINS - 1)] += 1
        return True

    def create_reading(self) -> RobotReading:
        return RobotReading(self.n)

    def read(self, reading: RobotReading) -> None:
        """The newest measurement into ``reading`` (its angles advanced by its velocity over the periods since it
        came); after ``timeout_periods`` without one, a sensor fault (the force NaN)."""
        self._silent = 0 if self._drain() else self._silent + 1
        # a measurement `silent` periods old is advanced to now at its velocity: the controller's feedback
        # compares the state with the reference of its own period, and one period of motion is a large error
        np.multiply(self._v, min(self._silent, self.timeout_periods) * self.dt, out=reading.q)
        reading.q += self._q
        reading.v[:] = self._v
        pos, vel, _ = self.arm.handle_kinematics(self._q, self._v)
        reading.handle_pos[:] = pos
        reading.handle_vel[:] = vel
        flags = self._flags
        if flags & MeasurementFlag.WATCHDOG:
            self.watchdog_periods += 1
        if flags & MeasurementFlag.CLIPPED:
            self.clipped_periods += 1
        if self._silent >= self.timeout_periods:
            if self._silent == self.timeout_periods:
                self.faults += 1
            self.fault_periods += 1
            reading.force[:] = math.nan
            reading.fresh = False
        else:
            reading.force[:] = self._force
            reading.fresh = self._silent == 0 and bool(flags & MeasurementFlag.FORCE_FRESH)

    def write(self, tau: np.ndarray) -> None:
        """Send ``tau`` [N·m] (n_active,), clipped to the effort limits, as this period's COMMAND."""
        np.clip(tau, -self.limit, self.limit, out=self.applied_torque)
        self.saturated = bool((self.applied_torque != tau).any()) or bool(self._flags & MeasurementFlag.CLIPPED)
        self.writer.payload[:] = self.applied_torque
        self._send(0)

    # ------------------------------------------------------------------ figures
    def stats(self) -> LinkStats:
        return LinkStats.of(self.reader, self.writer.seq, fault_periods=self.fault_periods, faults=self.faults,
                            rtt_p50=histogram_quantile(self._rtt, 0.5), rtt_p99=histogram_quantile(self._rtt, 0.99),
                            rtt_max=self._rtt_max, watchdog_periods=self.watchdog_periods,
                            clipped_periods=self.clipped_periods)
