"""The robot link: the controller in real time against a robot in another process, over UDP.

- :mod:`comanip.link.packet`: the packet format (version 1), the one statement of it: :class:`PacketWriter`,
  :class:`PacketReader`, the checks and the sequence bookkeeping.
- :class:`UdpRobot` (:mod:`comanip.link.udp`): the controller's side, a :class:`~comanip.live.robot.RobotIO` that
  :class:`~comanip.live.loop.RealTimeLoop` drives; :class:`NativeUdpRobot` (:mod:`comanip.link.native`): the same
  with its per-period work compiled, for :class:`~comanip.live.native.NativeRealTimeLoop`.
- :class:`PlantServer` (:mod:`comanip.link.plant_server`): the robot's side, the simulated plant of ``comanip
  simulate`` paced in real time (what ``comanip serve-plant`` runs).
- :func:`run_robot` (:mod:`comanip.link.session`): what ``comanip run --robot udp://HOST:PORT`` runs.
"""

from comanip.link.native import NativeUdpRobot
from comanip.link.packet import (
    LinkError,
    LinkJointMismatch,
    LinkVersionMismatch,
    PacketReader,
    PacketWriter,
)
from comanip.link.plant_server import PlantServer, ServerStats
from comanip.link.session import RobotRun, run_robot
from comanip.link.udp import LinkStats, LinkTimeout, UdpRobot, parse_udp_url

__all__ = [
    "LinkError",
    "LinkJointMismatch",
    "LinkStats",
    "LinkTimeout",
    "LinkVersionMismatch",
    "NativeUdpRobot",
    "PacketReader",
    "PacketWriter",
    "PlantServer",
    "RobotRun",
    "ServerStats",
    "UdpRobot",
    "parse_udp_url",
    "run_robot",
]
