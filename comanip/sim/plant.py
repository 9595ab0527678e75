"""Plants: the nonlinear arm (Pinocchio) and its linearisation, stepped one control period at a time.

Both apply the command with a zero-order hold over the control period ``dt``. The operator's force is held
constant **in the handle frame** over the period: it is sampled at the start of the period in the plane's
basis, turned into the handle frame's coordinates, and applied through Pinocchio's ``aba`` with an external
force on the handle's parent joint. A force along the arm's tangent (the paper's C_h = L‖F_h‖) is therefore
applied exactly; a force fixed in the world turns with the handle by at most ``θ̇·dt`` within one period.

The nonlinear plant is :class:`comanip.sim.plant_model.PlantModel` on the per-cycle contract (a compiled
and a Python backend, tested equal to round-off); :class:`NonlinearPlant` is a convenience over it that keeps
its own data and raises on divergence. After every period the plants hold the handle's kinematics at their new
state (``handle_pos``, ``handle_vel``, ``handle_jac``), which the simulator hands to the operator.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
from numpy.typing import ArrayLike

from comanip.compiled import NATIVE_AVAILABLE
from comanip.cycle import Status
from comanip.exceptions import DivergenceError, InvalidParameter
from comanip.model import PlanarArm
from comanip.sim.plant_model import DivergenceLimits, PlantModel

__all__ = ["NATIVE_AVAILABLE", "DivergenceLimits", "LinearPlant", "NonlinearPlant", "PlantModel"]


class _HandleKinematics:
    """The plant's state and the handle's kinematics there, in one buffer ``(q, v, pos, vel, J)``.

    ``snapshot`` is its first ``2n + 4`` values (q, v, the handle's position and velocity): the simulator
    records it as one row per period.
    """

    def _init_kinematics(self, n: int) -> None:
        self._snap = np.zeros(4 * n + 4)
        self.snapshot = self._snap[: 2 * n + 4]
        self.handle_pos = self._snap[2 * n : 2 * n + 2]
        self.handle_vel = self._snap[2 * n + 2 : 2 * n + 4]
        self.handle_jac = self._snap[2 * n + 4 :].reshape(2, n)

    def _store_kinematics(self, arm: PlanarArm) -> None:
        q, v = np.array(self.q, dtype=float), np.array(self.v, dtype=float)
        n = q.size
        self._snap[:n] = q
        self._snap[n : 2 * n] = v
        pos, vel, jac = arm.handle_kinematics(q, v)
        self.handle_pos[:] = pos
        self.handle_vel[:] = vel
        self.handle_jac[:] = jac


class NonlinearPlant:
    """The arm's full dynamics, M q̈ + h = S u − D q̇ + Jᵀ F, integrated by fixed-step RK4: a
    :class:`~comanip.sim.plant_model.PlantModel` with its data, stepped one period at a time.

    Args:
        arm: the plant's model (may differ from the controller's: model mismatch).
        dt: control period [s]; one :meth:`step` advances the state by ``dt``.
        substeps: RK4 steps per control period.
        saturate: clip the active torques to the arm's effort limits (the actuators' own limits).
        limits: when the run counts as diverged.
        backend: ``"native"`` (the compiled period), ``"python"`` (the same RK4 in Python, calling
            ``pinocchio.aba``), or ``"auto"``: native when it was built.

    Attributes:
        q, v, snapshot, handle_pos, handle_vel, handle_jac, applied_torque, applied_force: views of the
            model's output (:class:`~comanip.cycle.PlantOutput`), updated in place by :meth:`step`.
        saturated: the last period clipped a torque.
    """

    def __init__(self, arm: PlanarArm, dt: float, *, substeps: int = 1, saturate: bool = True,
                 limits: DivergenceLimits | None = None, backend: str = "auto") -> None:
        self.model = PlantModel.build(arm, dt, substeps=substeps, saturate=saturate, limits=limits, backend=backend)
        self.arm, self.dt, self.substeps = arm, self.model.dt, substeps
        self.limits, self.backend = self.model.limits, self.model.backend
        self.data = self.model.create_data()
        self._inp, self._out = self.model.create_input(self.data), self.model.create_output(self.data)
        out = self._out
        self.q, self.v, self.snapshot = out.q, out.v, out.snapshot
        self.handle_pos, self.handle_vel, self.handle_jac = out.handle_position, out.handle_velocity, out.handle_jacobian
        self.applied_torque, self.applied_force = out.applied_torque, out.applied_force
        self.saturated = False

    @property
    def t(self) -> float:
        """The time [s] of the state."""
        return self.data.t

    @t.setter
    def t(self, value: float) -> None:
        self.data.t = float(value)

    @property
    def compiled(self) -> object | None:
        """The compiled plant (``comanip._native.Rk4Plant``) this plant's periods run on, or None (Python)."""
        return self.data.compiled

    def reset(self, q: np.ndarray, v: np.ndarray | None = None, t: float = 0.0) -> None:
        """Set the state: angles ``q`` [rad], velocities ``v`` [rad/s] (default 0), time ``t`` [s]."""
        self.model.reset(self.data, q, v, t)
        self.saturated = False

    def step(self, u: ArrayLike, force: ArrayLike | None = None) -> None:
        """Advance one control period with active torques ``u`` [N·m] and the operator's in-plane force [N]
        (None: no force).

        Raises:
            DivergenceError: the state diverged (what diverged and what to do).
        """
        self._inp.torque[:] = u
        self._inp.force[:] = 0.0 if force is None else force
        status = self.model.update(self.data, self._inp, self._out)
        self.saturated = self._out.saturated
        if status & Status.DIVERGED:
            self.raise_divergence()

    def raise_divergence(self) -> None:
        """Raise the :class:`~comanip.exceptions.DivergenceError` of a period that diverged."""
        raise self.model.divergence(self.data) or DivergenceError(
            self.t, self.snapshot[: 2 * self.arm.n].tolist(), "the plant diverged")

    def energy(self) -> float:
        """Total mechanical energy [J] of the current state (kinetic + gravitational)."""
        return self.arm.kinetic_energy(self.q, self.v) + self.arm.potential_energy(self.q)


class LinearPlant(_HandleKinematics):
    """The model linearised about an equilibrium, ż = A z + B w + B_F F, discretised exactly (ZOH).

    ``z = (q − q₀, q̇)`` in the model's joint order, ``w = u − u₀`` the active torques' deviation from the
    holding torque ``u₀`` and ``F`` the operator's in-plane force (its joint torque ``J(q₀)ᵀ F`` frozen at
    the equilibrium). The discretisation over ``dt`` is exact for inputs held over the period.

    Args:
        A: (2n × 2n) state matrix; B: (2n × n_active) torque input; B_F: (2n × 2) force input.
        q0: equilibrium angles [rad]; u0: holding torque [N·m]; dt: control period [s].
        arm: the model whose handle kinematics the plant reports at its state (none: they stay 0).
    """

    def __init__(
        self, A: np.ndarray, B: np.ndarray, B_F: np.ndarray, q0: np.ndarray, u0: np.ndarray, dt: float,
        *, effort_limit: np.ndarray | None = None, limits: DivergenceLimits | None = None,
        joint_names: tuple[str, ...] | None = None, arm: PlanarArm | None = None,
    ) -> None:
        if not (dt > 0 and math.isfinite(dt)):
            raise InvalidParameter("dt", dt, "the control period must be a finite number of seconds > 0")
        A, B, B_F = (np.asarray(x, dtype=float) for x in (A, B, B_F))
        n2 = A.shape[0]
        nu = B.shape[1]
        big = np.zeros((n2 + nu + 2, n2 + nu + 2))
        big[:n2, :n2] = A
        big[:n2, n2 : n2 + nu] = B
        big[:n2, n2 + nu :] = B_F
        e = scipy.linalg.expm(big * dt)
        self.Ad = e[:n2, :n2]
        self.Bd = e[:n2, n2 : n2 + nu]
        self.BFd = e[:n2, n2 + nu :]
        self.dt = float(dt)
        self.n = n2 // 2
        self.q0 = np.asarray(q0, dtype=float).copy()
        self.u0 = np.asarray(u0, dtype=float).copy()
        self._umax = None if effort_limit is None else np.asarray(effort_limit, dtype=float)
        self.limits = limits or DivergenceLimits()
        self.joint_names = joint_names or tuple(f"q{i}" for i in range(self.n))
        self.z = np.zeros(n2)
        self.t = 0.0
        self.saturated = False
        self.applied_torque = np.zeros(nu)
        self.applied_force = np.zeros(2)
        self._arm = arm
        self._init_kinematics(self.n)

    @property
    def q(self) -> np.ndarray:
        return self.q0 + self.z[: self.n]

    @property
    def v(self) -> np.ndarray:
        return self.z[self.n :]

    def reset(self, q: np.ndarray, v: np.ndarray | None = None, t: float = 0.0) -> None:
        self.z[: self.n] = np.asarray(q, dtype=float) - self.q0
        self.z[self.n :] = 0.0 if v is None else np.asarray(v, dtype=float)
        self.t = float(t)
        if self._arm is not None:
            self._store_kinematics(self._arm)

    def step(self, u: np.ndarray, force: np.ndarray | None = None) -> None:
        if self._umax is not None:
            np.clip(u, -self._umax, self._umax, out=self.applied_torque)
            self.saturated = bool(np.any(np.abs(u) > self._umax))
        else:
            self.applied_torque[:] = u
        z = self.Ad @ self.z + self.Bd @ (self.applied_torque - self.u0)
        if force is not None:
            z += self.BFd @ force
            self.applied_force[:] = force
        self.z[:] = z
        self.t += self.dt
        if not np.all(np.isfinite(z)) or float(np.max(np.abs(z[self.n :]))) > self.limits.max_velocity:
            raise DivergenceError(
                self.t, np.concatenate([self.q, self.v]),
                "the linearised closed loop is unstable (check the LQR weights and the sign convention)",
            )
        if self._arm is not None:
            self._store_kinematics(self._arm)
