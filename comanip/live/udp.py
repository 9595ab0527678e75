"""A real robot behind the link of issue 16, for the compiled live loop: :class:`UdpRobot`.

The controller's side of the link is compiled (``comanip/native/udp.cpp``, a C++ robot port speaking the packet
format version 1 of :mod:`comanip.link.packet`): each period the loop's thread takes the newest valid
MEASUREMENT (q, v and the force sensor's reading; the handle's position and velocity from the arm's kinematics)
and sends one COMMAND (the active torques). The robot side is any program that speaks the format (``comanip
robot`` serves the simulated plant). Until the first measurement the commands say HOLD; once
``timeout_periods`` periods pass without one, the force sample is invalid once (the generator's fault stop)
and the commands carry the feedforward torque alone until measurements come back::

    from comanip.live import NativeRealTimeLoop
    from comanip.live.udp import UdpRobot

    robot = UdpRobot(controller.arm, controller.dt, robot=("192.168.0.10", 9870))
    stats = NativeRealTimeLoop(controller, robot).run(duration=60.0)
    robot.check()                  # LinkRefused if the robot speaks another version or has other joints
    print(robot.link_stats())      # received, lost, duplicate, late, invalid, round-trip time, ...
"""

from __future__ import annotations

from typing import Any

from comanip.compiled import native_module
from comanip.exceptions import ComanipError, InvalidParameter

__all__ = ["LinkRefused", "UdpRobot"]

_BAD_VERSION, _BAD_JOINTS = 2, 4  # comanip::link::Check


class LinkRefused(ComanipError):
    """The robot's packets are of another format version, or for another number of joints."""

    def __init__(self, what: str, ours: int, theirs: int) -> None:
        self.what, self.ours, self.theirs = what, ours, theirs
        super().__init__(f"the robot sends packets with {what} {theirs}, this controller expects {ours}: run a "
                         f"robot side of the same comanip version and robot model (its {what} must be {ours})")


class UdpRobot:
    """The robot at ``robot`` (host, port), reached over UDP from ``local`` (host, port; port 0: any free one).

    Args:
        arm: the robot's model (its joints, model order, passive included; the handle's kinematics).
        dt: the control period [s] (the robot paces itself on its own clock at the same period).
        timeout_periods: periods without a measurement after which the link counts as lost.

    Attributes:
        port: the compiled robot port (``comanip._native.UdpPort``) the loop drives; local_port: the port bound.
    """

    def __init__(self, arm: Any, dt: float, *, robot: tuple[str, int] = ("127.0.0.1", 9870),
                 local: tuple[str, int] = ("0.0.0.0", 0), timeout_periods: int = 20) -> None:
        nat = native_module()
        if nat is None:
            raise ComanipError("the robot link's controller side is compiled: reinstall comanip with its compiled "
                               "part (pip install comanip, not SKBUILD_WHEEL_CMAKE=false)")
        if not (isinstance(timeout_periods, int) and timeout_periods >= 1):
            raise InvalidParameter("timeout_periods", timeout_periods, "a number of periods >= 1")
        from comanip.sim.plant import PlantModel

        self.arm, self.dt = arm, float(dt)
        self._kinematics = PlantModel.build(arm, self.dt, backend="native").compiled_plant()
        try:
            self.port = nat.UdpPort(str(local[0]), int(local[1]), str(robot[0]), int(robot[1]), self._kinematics,
                                    len(arm.active_names), timeout_periods)
        except (ValueError, RuntimeError) as e:
            raise ComanipError(str(e)) from e
        self.local_port = int(self.port.local_port)

    def link_stats(self) -> dict[str, Any]:
        """The link's counters (read them once the loop ended): received, accepted, lost, duplicate, late,
        invalid, refused; sent, send_errors; missing_periods, link_faults; rtt_last, rtt_mean, rtt_max [s]."""
        return dict(self.port.counters)

    def check(self) -> None:
        """Raise :class:`LinkRefused` if the robot sent packets of another version or joint count."""
        c = self.port.counters
        if c["refused"]:
            nat = native_module()
            if c["refused_check"] == _BAD_VERSION:
                raise LinkRefused("format version", int(nat.LINK_VERSION), int(c["peer_version"]))
            if c["refused_check"] == _BAD_JOINTS:
                raise LinkRefused("joint count", self.arm.n, int(c["peer_joints"]))
