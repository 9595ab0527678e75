"""The controller's side of the robot link compiled, for the compiled live loop: :class:`NativeUdpRobot`.

The same robot as :class:`~comanip.link.udp.UdpRobot` (the specification: its rules, its handshake, its
:class:`~comanip.link.udp.LinkStats`), with the per-period work in C++ (``comanip/native/udp.cpp``, a robot port
that :class:`~comanip.live.native.NativeRealTimeLoop`'s thread drives without the GIL)::

    robot = NativeUdpRobot.from_url("udp://127.0.0.1:9870", arm, dt)
    robot.start()          # HOLD commands until the robot's first measurement, then in phase (or LinkTimeout)
    ... NativeRealTimeLoop(controller, robot).run(duration) ...
    robot.stop()           # HOLD (once: the loop's end already sent it), then check(): a refused robot raises
    print(robot.stats())

The compiled port cannot raise in the loop's thread: packets of another version or joint count arriving while the
loop runs are dropped and counted, the sensor fault follows after ``timeout_periods``, and :meth:`check` (called by
:meth:`stop`) raises the error the Python robot would have raised at once.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from comanip.compiled import native_module
from comanip.exceptions import ComanipError, InvalidParameter
from comanip.link.packet import MEASUREMENT, VERSION, LinkJointMismatch, LinkVersionMismatch
from comanip.link.udp import LinkEnd, LinkStats, LinkTimeout
from comanip.model import PlanarArm

__all__ = ["NativeUdpRobot"]

_BAD_VERSION, _BAD_JOINTS = 2, 4  # comanip::link::Check


class NativeUdpRobot(LinkEnd):
    """A robot behind the UDP link, its controller's side compiled (the arguments:
    :class:`~comanip.link.udp.LinkEnd`; IPv4 only).

    Attributes:
        port: the compiled robot port (``comanip._native.UdpPort``) the loop drives; local_port: the port bound.
    """

    def __init__(self, arm: PlanarArm, dt: float, host: str, port: int, **options: Any) -> None:
        nat = native_module()
        if nat is None:
            raise ComanipError("the compiled robot link needs comanip's compiled part: reinstall comanip with it "
                               "(pip install comanip, not SKBUILD_WHEEL_CMAKE=false), or run the Python backend "
                               "(--backend python)")
        super().__init__(arm, dt, host, port, **options)
        from comanip.sim.plant import PlantModel

        self._kinematics = PlantModel.build(arm, self.dt, backend="native").compiled_plant()
        limit = np.asarray(arm.effort_limit, dtype=float)[list(arm.active_indices)]
        local = self.bind or ("0.0.0.0", 0)
        try:
            self.port = nat.UdpPort(str(local[0]), int(local[1]), str(host), int(port), self._kinematics,
                                    limit.tolist(), self.timeout_periods, self.dt)
        except (ValueError, RuntimeError) as e:
            raise InvalidParameter("--robot", self.url, f"an IPv4 address and a free local port ({e})") from e
        self.local_port = int(self.port.local_port)

    @property
    def applied_torque(self) -> np.ndarray:
        return np.asarray(self.port.applied_torque)

    @property
    def saturated(self) -> bool:
        return bool(self.port.saturated)

    def start(self) -> None:
        """:meth:`UdpRobot.start <comanip.link.udp.UdpRobot.start>` through the compiled port: HOLD commands every
        period until the robot's first valid measurement, then wait for its next one and ``phase`` more.

        Raises:
            LinkTimeout: no measurement within ``connect_timeout``.
            LinkVersionMismatch, LinkJointMismatch: the robot speaks another version or has another joint count.
        """
        port = self.port
        port.start()
        deadline = time.perf_counter() + self.connect_timeout
        while port.counters["accepted"] == 0:
            if time.perf_counter() > deadline:
                raise LinkTimeout(self.url, self.connect_timeout)
            port.send_hold()
            time.sleep(self.dt)
            port.drain()
            self.check()
        remaining = deadline - time.perf_counter()
        if not port.wait_measurement(max(remaining, 0.0)):
            self.check()
            raise LinkTimeout(self.url, self.connect_timeout)
        port.start_in_phase(self.phase)

    def stop(self) -> None:
        """Send HOLD (three times, unless the loop's end already did), then :meth:`check`."""
        self.port.stop()
        self.check()

    def __enter__(self) -> NativeUdpRobot:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.port.stop()

    def check(self) -> None:
        """Raise the error of a refused robot (another version or joint count), if its packets came."""
        c = self.port.counters
        if not c["refused"]:
            return
        peer = f"the robot at {self.url}"
        if c["refused_check"] == _BAD_VERSION:
            raise LinkVersionMismatch(c["peer_version"], VERSION, peer)
        raise LinkJointMismatch(c["peer_joints"], self.arm.n, MEASUREMENT, peer)

    def stats(self) -> LinkStats:
        """The link's counts (:class:`~comanip.link.udp.LinkStats`, as :meth:`UdpRobot.stats
        <comanip.link.udp.UdpRobot.stats>`)."""
        c, port = self.port.counters, self.port
        return LinkStats(sent=c["sent"], received=c["accepted"], lost=c["lost"], duplicate=c["duplicate"],
                         late=c["late"], invalid=c["invalid"], fault_periods=c["fault_periods"], faults=c["faults"],
                         rtt_p50=port.rtt_quantile(0.5), rtt_p99=port.rtt_quantile(0.99), rtt_max=c["rtt_max"],
                         watchdog_periods=c["watchdog_periods"], clipped_periods=c["clipped_periods"])
