"""The seam between the real-time loop and a robot: :class:`RobotIO`, and the simulated robot behind it.

The loop (:mod:`comanip.live.loop`) talks to a robot through two calls per period, so that the same loop can drive
the simulated plant here or a real arm behind a link (:mod:`comanip.link`)::

    robot.start()                       # whoever owns the robot: before the loop's first period
    reading = robot.create_reading()    # once: every buffer of the exchange
    robot.read(reading)                 # the measured joint state, handle and force, in place
    robot.write(tau)                    # the active torques [N·m] for the coming period (zero-order hold)
    robot.stop()                        # after the loop's last period

:class:`SimulatedRobot` is the one place where the live code uses the simulator's plant
(:class:`~comanip.sim.plant.NonlinearPlant`): the person in front of the viewer pushes the simulated handle, so the
force the plant feels and the force the sensor reports are both the operator's newest sample
(:class:`~comanip.live.operator.OperatorInput`).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from comanip.live.operator import OperatorInput
from comanip.model import PlanarArm

__all__ = ["RobotIO", "RobotReading", "SimulatedRobot"]


class RobotReading:
    """One period's measurement, filled in place by :meth:`RobotIO.read`.

    Attributes:
        q, v: joint angles [rad] and velocities [rad/s] (n,), model order.
        force: the force sensor's reading [N] (2,), in the plane's basis (e1, e2).
        fresh: the force is a new sample (False: the controller holds the last one).
        handle_pos, handle_vel: the handle's position [m] and velocity [m/s] (2,), in-plane.
        state: ``(q, v, handle_pos, handle_vel)`` (2n + 4,): the four arrays above are views of it, so that the
            loop records them in one copy.
    """

    __slots__ = ("force", "fresh", "handle_pos", "handle_vel", "q", "state", "v")

    def __init__(self, n: int) -> None:
        self.state = np.zeros(2 * n + 4)
        self.q, self.v = self.state[:n], self.state[n : 2 * n]
        self.handle_pos, self.handle_vel = self.state[2 * n : 2 * n + 2], self.state[2 * n + 2 :]
        self.force = np.zeros(2)
        self.fresh = True


class RobotIO(Protocol):
    """What the real-time loop needs of a robot (simulated or real).

    Attributes:
        arm: the robot's model; dt: its control period [s].
        applied_torque: the torques [N·m] (n_active,) the last :meth:`write` applied, after the robot's own
            limits (kept current in place); saturated: it clipped them.
    """

    arm: PlanarArm
    dt: float
    applied_torque: np.ndarray
    saturated: bool

    def create_reading(self) -> RobotReading:
        """The buffers of one period's measurement."""
        ...

    def read(self, reading: RobotReading) -> None:
        """Measure: the joint state, the handle and the force, written into ``reading``."""
        ...

    def write(self, tau: np.ndarray) -> None:
        """Apply the active torques ``tau`` [N·m] for one period."""
        ...

    def start(self) -> None:
        """Before the first period: connect (a robot behind a link waits for its first measurement here)."""
        ...

    def stop(self) -> None:
        """After the last period: release the robot (a link sends HOLD: brakes on)."""
        ...


class SimulatedRobot:
    """The simulated arm the operator pushes from the viewer.

    Args:
        arm: the plant's model.
        q0: the initial configuration [rad] (n,), at rest.
        dt: the control period [s]; substeps: RK4 steps per period.
        operator: where the operator's force comes from.
        max_velocity: the plant's divergence threshold [rad/s] (None: the plant's default).
    """

    def __init__(self, arm: PlanarArm, q0: np.ndarray, dt: float, operator: OperatorInput, *, substeps: int = 1,
                 max_velocity: float | None = None) -> None:
        from comanip.sim.plant import DivergenceLimits, NonlinearPlant

        limits = DivergenceLimits() if max_velocity is None else DivergenceLimits(max_velocity=max_velocity)
        self.arm, self.dt = arm, float(dt)
        self.operator = operator
        self.plant = NonlinearPlant(arm, dt, substeps=substeps, limits=limits)
        self.plant.reset(np.asarray(q0, dtype=float))
        self._force = np.zeros(2)  # the operator's force over the coming period [N]
        self.applied_torque = self.plant.applied_torque  # kept current by the plant

    @property
    def saturated(self) -> bool:
        return bool(self.plant.saturated)

    def create_reading(self) -> RobotReading:
        return RobotReading(self.arm.n)

    def read(self, reading: RobotReading) -> None:
        reading.state[:] = self.plant.snapshot  # q, v, the handle's position and velocity
        self.operator.current(self._force)
        reading.force[:] = self._force
        reading.fresh = True  # the sensor reports every period: the newest sample, or zero once it is too old

    def write(self, tau: np.ndarray) -> None:
        self.plant.step(tau, self._force)

    def start(self) -> None:
        """Nothing to connect: the plant is in this process."""

    def stop(self) -> None:
        """Nothing to release."""
