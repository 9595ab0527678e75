"""Live co-manipulation: the controller in real time against the simulated robot, pushed from Foxglove or
Lichtblick.

- :class:`LiveSession` (:mod:`comanip.live.session`): a session from a scenario, in a thread or in the caller's;
  ``push`` a force, read the ``state``, ``set_parameters`` from Python; what ``comanip live`` runs.
- :class:`RealTimeLoop`, :class:`LoopStats` (:mod:`comanip.live.loop`): the fixed-rate loop, its jitter, missed
  deadlines and controller time, the watchdog and the controller swap at STOP: the specification, in Python.
- :class:`NativeRealTimeLoop` (:mod:`comanip.live.native`): the same loop compiled, on a C++ thread of its own
  (the native controller; what a session runs when the controller is native).
- :class:`RobotIO`, :class:`SimulatedRobot` (:mod:`comanip.live.robot`): the seam between the loop and a robot.
- :class:`OperatorInput` (:mod:`comanip.live.operator`): the clients' force messages, validated and timed out.
- :class:`LiveParameters` (:mod:`comanip.live.params`), :class:`LiveServer` (:mod:`comanip.live.server`).
"""

from comanip.live.loop import LoopStats, RealTimeLoop
from comanip.live.native import NativeRealTimeLoop
from comanip.live.operator import OperatorInput
from comanip.live.params import LIVE_PARAMETERS, LiveParameters
from comanip.live.robot import RobotIO, RobotReading, SimulatedRobot
from comanip.live.server import FORCE_TOPICS, LiveServer
from comanip.live.session import LiveSession

__all__ = [
    "FORCE_TOPICS",
    "LIVE_PARAMETERS",
    "LiveParameters",
    "LiveServer",
    "LiveSession",
    "LoopStats",
    "NativeRealTimeLoop",
    "OperatorInput",
    "RealTimeLoop",
    "RobotIO",
    "RobotReading",
    "SimulatedRobot",
]
