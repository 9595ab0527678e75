"""Plants: the nonlinear arm (Pinocchio) and its linearisation, stepped one control period at a time.

The nonlinear plant is :class:`PlantModel`, on the per-cycle contract (:mod:`comanip.cycle`)::

    model = PlantModel.build(arm, dt, substeps=1, limits=DivergenceLimits(), backend="auto")
    data = model.create_data()                 # every buffer of one run, at rest at q = 0
    model.reset(data, q0)                      # the state, and the origin of the excursion check
    inp, out = model.create_input(data), model.create_output(data)
    inp.torque[:], inp.force[:] = u, force     # the active torques [N·m], the operator's in-plane force [N]
    status = model.update(data, inp, out)      # one control period: Status.SATURATED, Status.DIVERGED
    if status & Status.DIVERGED:
        raise model.divergence(data)           # what diverged and what to do

One period integrates the arm's dynamics

    M(q) q̈ + h(q, q̇) = S u − D q̇ + J(q)ᵀ F

over ``dt`` by ``substeps`` classic RK4 steps, on Pinocchio's ABA with the external force ``F`` on the handle.
The torques are clipped to the effort limits and held over the period (zero-order hold). The force is sampled at
the start of the period in the plane's basis, turned into the handle frame's coordinates and held there: a force
along the arm's tangent (the paper's C_h = L‖F_h‖) is applied exactly; a force fixed in the world turns with the
handle by at most θ̇·dt within one period. After the period ``out`` holds the state and the handle's kinematics
there (position, velocity, Jacobian), which the operator looks at; a diverged period leaves the kinematics of
the previous state.

The ``python`` backend below is the specification: RK4 on ``pinocchio.aba`` written as the formulas. The
``native`` backend runs the same period compiled (``comanip/native/plant.cpp``, Pinocchio's C++ ABA), one call
per period, tested against it (``tests/test_sim_native.py``). The records are views of the data's buffers:
``out.snapshot`` is ``(q, v, handle position, handle velocity)`` in one array, a row of the recording.

:class:`NonlinearPlant` is a convenience over it that keeps its own data and raises on divergence;
:class:`LinearPlant` is the model linearised at an equilibrium, discretised exactly. Both hold the handle's
kinematics at their state after every period (``handle_pos``, ``handle_vel``, ``handle_jac``), which the
simulator hands to the operator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import scipy.linalg
from numpy.typing import ArrayLike

from comanip.compiled import NATIVE_AVAILABLE, arm_model, native_module
from comanip.cycle import PlantInput, PlantOutput, Status
from comanip.exceptions import DivergenceError, InvalidParameter
from comanip.model import PlanarArm

__all__ = ["NATIVE_AVAILABLE", "DivergenceLimits", "LinearPlant", "NonlinearPlant", "PlantData", "PlantModel"]

_native = native_module()  # None when comanip was installed without its compiled part
#: Every union of the Status flags, by value (one look-up per period instead of an IntFlag construction).
_STATUS = tuple(Status(k) for k in range(2 * max(Status)))


@dataclass(frozen=True)
class DivergenceLimits:
    """When a run stops as diverged.

    Attributes:
        max_velocity: |q̇| [rad/s] above which any joint counts as runaway.
        max_excursion: |q − q(0)| [rad] above which the active joints count as runaway (a co-manipulated
            arm moves slowly; several turns mean the loop is unstable).
    """

    max_velocity: float = 50.0
    max_excursion: float = 4.0 * math.pi

    def __post_init__(self) -> None:
        for name in ("max_velocity", "max_excursion"):
            value = getattr(self, name)
            if not value > 0:
                raise InvalidParameter(f"divergence.{name}", value, "must be > 0")


class PlantData:
    """Every buffer and state of one run of a :class:`PlantModel`.

    Attributes:
        t: the time [s] of the state (advanced by ``dt`` per period).
        q0: the state's origin for the excursion check (set by :meth:`PlantModel.reset`).
        compiled: the compiled plant (``comanip._native.Rk4Plant``) of the native backend, else None.
    """

    def __init__(self, model: PlantModel) -> None:
        n, na = model.n, model.na
        self.owner = model
        self.t = 0.0
        self.q0 = np.zeros(n)
        # (q, v, handle position, handle velocity, handle Jacobian row-major): the outputs, one buffer
        self.state = np.zeros(4 * n + 4)
        self.applied_torque = np.zeros(na)
        self.applied_force = np.zeros(2)
        self.saturated = False
        self.compiled = None
        if model.backend == "native":
            self.compiled = model.compiled_plant()
            self.compiled.bind(self.state[: 2 * n], self.state[2 * n :], self.applied_torque, self.applied_force)
        else:
            self.pin_data = model.arm.model.createData()
            self.fext = pin.StdVec_Force()
            for _ in range(model.arm.model.njoints):
                self.fext.append(pin.Force.Zero())
            self.rotation = np.eye(3)  # the handle frame's orientation at the state
            self.torque = np.zeros(n)  # S u, the applied torques in joint space


class PlantModel:
    """The nonlinear plant's period (see the module docstring); build it with :meth:`build`."""

    def __init__(self, arm: PlanarArm, dt: float, substeps: int, saturate: bool, limits: DivergenceLimits,
                 backend: str) -> None:
        self.arm, self.dt, self.substeps, self.limits, self.backend = arm, dt, substeps, limits, backend
        self.n, self.na = arm.n, len(arm.active_indices)
        self.active = [int(i) for i in arm.active_indices]
        self.damping = np.asarray(arm.damping, dtype=float)
        self.effort_limit = np.asarray(arm.effort_limit, dtype=float)[self.active] if saturate else None
        frame = arm.model.frames[arm.handle_frame_id]
        self.handle_joint, self.handle_placement = frame.parentJoint, frame.placement
        self.basis = np.asarray(arm.plane.basis, dtype=float)  # 3 × 2: the plane's axes in the world

    @classmethod
    def build(cls, arm: PlanarArm, dt: float, *, substeps: int = 1, saturate: bool = True,
              limits: DivergenceLimits | None = None, backend: str = "auto") -> PlantModel:
        """The plant of ``arm`` at the control period ``dt`` [s].

        Args:
            arm: the plant's model (may differ from the controller's: model mismatch).
            substeps: RK4 steps per control period.
            saturate: clip the active torques to the arm's effort limits (the actuators' own limits).
            limits: when a period counts as diverged.
            backend: ``"native"`` (the compiled period), ``"python"`` (RK4 on ``pinocchio.aba``), or ``"auto"``:
                native when it was built.
        """
        if not (dt > 0 and math.isfinite(dt)):
            raise InvalidParameter("dt", dt, "the control period must be a finite number of seconds > 0")
        if not (isinstance(substeps, int) and substeps >= 1):
            raise InvalidParameter("substeps", substeps, "an integer ≥ 1 (RK4 steps per control period)")
        if backend not in ("auto", "native", "python"):
            raise InvalidParameter("backend", backend, "'auto', 'native' or 'python'")
        if backend == "native" and _native is None:
            raise InvalidParameter(
                "backend", backend, "the compiled plant, which this installation lacks (it was installed "
                "without building comanip/native): reinstall with a C++ compiler, or use 'python'",
            )
        resolved = "python" if backend == "python" or _native is None else "native"
        return cls(arm, float(dt), substeps, saturate, limits or DivergenceLimits(), resolved)

    def compiled_plant(self) -> object:
        """A new compiled plant (``comanip._native.Rk4Plant``) built from the arm's own Pinocchio model."""
        arm = self.arm
        nat = _native.Rk4Plant(
            model=arm_model(arm.model), damping=self.damping, active=self.active,
            effort_limit=np.zeros(0) if self.effort_limit is None else self.effort_limit,
            handle_joint=int(self.handle_joint), handle_placement=self.handle_placement.homogeneous,
            plane_basis=self.basis, plane_origin=np.asarray(arm.plane.origin, dtype=float), dt=self.dt,
            substeps=self.substeps,
        )
        nat.set_limits(self.limits.max_velocity, self.limits.max_excursion)
        return nat

    def create_data(self) -> PlantData:
        """A new run's data, at rest at q = 0."""
        data = PlantData(self)
        self.reset(data, np.zeros(self.n))
        return data

    def create_input(self, data: PlantData) -> PlantInput:
        """A zero torque and force."""
        return PlantInput(self.na)

    def create_output(self, data: PlantData) -> PlantOutput:
        """A :class:`PlantOutput` whose arrays are views of ``data``'s buffers."""
        n = self.n
        out = PlantOutput.__new__(PlantOutput)
        out.snapshot = data.state[: 2 * n + 4]
        out.q, out.v = data.state[:n], data.state[n : 2 * n]
        out.handle_position, out.handle_velocity = data.state[2 * n : 2 * n + 2], data.state[2 * n + 2 : 2 * n + 4]
        out.handle_jacobian = data.state[2 * n + 4 :].reshape(2, n)
        out.applied_torque, out.applied_force = data.applied_torque, data.applied_force
        out.saturated = data.saturated
        return out

    def reset(self, data: PlantData, q: np.ndarray, v: np.ndarray | None = None, t: float = 0.0) -> None:
        """Set the state: angles ``q`` [rad], velocities ``v`` [rad/s] (default 0), time ``t`` [s]; ``q`` is also
        the origin of the excursion check."""
        n = self.n
        q = np.asarray(q, dtype=float)
        if q.shape != (n,) or not np.all(np.isfinite(q)):
            raise InvalidParameter("q", q.tolist(), f"{n} finite joint angles [rad]")
        v = np.zeros(n) if v is None else np.asarray(v, dtype=float)
        if v.shape != (n,) or not np.all(np.isfinite(v)):
            raise InvalidParameter("v", v.tolist(), f"{n} finite joint velocities [rad/s]")
        data.t = float(t)
        data.q0[:] = q
        if data.compiled is not None:
            data.compiled.reset(q, v)  # writes the state and the handle's kinematics into data.state
            return
        data.state[:n], data.state[n : 2 * n] = q, v
        self._kinematics(data)

    def update(self, data: PlantData, inp: PlantInput, out: PlantOutput) -> Status:
        """One control period under ``inp`` (torque, force); ``out`` (views of ``data``) holds the new state."""
        if data.owner is not self or out.q.base is not data.state:
            raise InvalidParameter("data/out", type(out).__name__,
                                   "the data of this plant and its output: make them with create_data() and "
                                   "create_output(data)")
        if data.compiled is not None:
            status = _STATUS[data.compiled.step(inp.torque, inp.force)]
        else:
            status = self._period(data, inp)
        data.t += self.dt
        data.saturated = out.saturated = bool(status & Status.SATURATED)
        return status

    def _period(self, data: PlantData, inp: PlantInput) -> Status:
        """The period in Python: the specification of the compiled one."""
        n, h = self.n, self.dt / self.substeps
        u = np.asarray(inp.torque, dtype=float)
        status = Status.OK
        if self.effort_limit is not None:
            if np.any((u > self.effort_limit) | (u < -self.effort_limit)):
                status |= Status.SATURATED
            u = np.clip(u, -self.effort_limit, self.effort_limit)
        data.applied_torque[:] = u
        data.applied_force[:] = inp.force
        data.torque[:] = 0.0
        data.torque[self.active] = u
        # the force in the handle frame at the start of the period, as a spatial force on its parent joint
        f_handle = data.rotation.T @ (self.basis @ data.applied_force)
        data.fext[self.handle_joint] = self.handle_placement.act(pin.Force(f_handle, np.zeros(3)))
        q, v = data.state[:n].copy(), data.state[n : 2 * n].copy()
        for _ in range(self.substeps):
            a1 = self._acceleration(data, q, v)
            q2, v2 = q + 0.5 * h * v, v + 0.5 * h * a1
            a2 = self._acceleration(data, q2, v2)
            q3, v3 = q + 0.5 * h * v2, v + 0.5 * h * a2
            a3 = self._acceleration(data, q3, v3)
            q4, v4 = q + h * v3, v + h * a3
            a4 = self._acceleration(data, q4, v4)
            q = q + ((h / 6.0) * (v + v4) + (h / 3.0) * (v2 + v3))
            v = v + ((h / 6.0) * (a1 + a4) + (h / 3.0) * (a2 + a3))
        data.state[:n], data.state[n : 2 * n] = q, v
        if self.divergence(data) is not None:
            return status | Status.DIVERGED
        self._kinematics(data)
        return status

    def _acceleration(self, data: PlantData, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """q̈ = ABA(q, q̇, S u − D q̇, F)."""
        return pin.aba(self.arm.model, data.pin_data, q, v, data.torque - self.damping * v, data.fext).copy()

    def _kinematics(self, data: PlantData) -> None:
        """The handle's position, velocity and Jacobian at the state, and its frame's orientation."""
        n = self.n
        q, v = data.state[:n], data.state[n : 2 * n]
        pos, vel, jac = self.arm.handle_kinematics(q.copy(), v.copy())
        data.state[2 * n : 2 * n + 2], data.state[2 * n + 2 : 2 * n + 4] = pos, vel
        data.state[2 * n + 4 :] = np.asarray(jac).reshape(-1)
        pin.framesForwardKinematics(self.arm.model, data.pin_data, q.copy())
        data.rotation = data.pin_data.oMf[self.arm.handle_frame_id].rotation.copy()

    def divergence(self, data: PlantData) -> DivergenceError | None:
        """What diverged at the state of ``data``, and what to do; None if nothing did."""
        n, lim, names = self.n, self.limits, self.arm.joint_names
        xl = data.state[: 2 * n].tolist()
        if not all(map(math.isfinite, xl)):
            return DivergenceError(
                data.t, xl,
                "the state is no longer finite: the integration blew up (raise plant substeps, or check the "
                "torques the controller sends)",
            )
        vl = xl[n:]
        j = max(range(n), key=lambda i: abs(vl[i]))
        if abs(vl[j]) > lim.max_velocity:
            return DivergenceError(
                data.t, xl,
                f"joint {names[j]!r} turns at {vl[j]:.3g} rad/s (> {lim.max_velocity:g}): the closed loop is "
                "unstable — check the LQR weights, the gain schedule's range and the model mismatch; or raise "
                "plant.divergence.max_velocity if this speed is meant",
            )
        q0 = data.q0.tolist()
        for i in self.active:
            if abs(xl[i] - q0[i]) > lim.max_excursion:
                return DivergenceError(
                    data.t, xl,
                    f"joint {names[i]!r} moved {abs(xl[i] - q0[i]):.3g} rad from its start (> "
                    f"{lim.max_excursion:g}): the arm is running away — check the controller's sign convention "
                    "and gains",
                )
        return None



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
    :class:`PlantModel` with its data, stepped one period at a time.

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
        self.handle_pos, self.handle_vel = out.handle_position, out.handle_velocity
        self.handle_jac = out.handle_jacobian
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
