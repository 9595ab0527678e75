"""Plants: the nonlinear arm (Pinocchio) and its linearisation, stepped one control period at a time.

Both apply the command with a zero-order hold over the control period ``dt``. The operator's force is held
constant **in the handle frame** over the period: it is sampled at the start of the period in the plane's
basis, turned into the handle frame's coordinates, and applied through Pinocchio's ``aba`` with an external
force on the handle's parent joint. A force along the arm's tangent (the paper's C_h = L‖F_h‖) is therefore
applied exactly; a force fixed in the world turns with the handle by at most ``θ̇·dt`` within one period.

The nonlinear plant's period runs in compiled code (``comanip._native``, built at install from
``comanip/native/``: the same RK4 on Pinocchio's C++ ``aba``) when it is available, else in Python; both give
the same trajectory to round-off (``tests/test_sim_native.py``). After every period the plant also holds
the handle's kinematics at its new state (``handle_pos``, ``handle_vel``, ``handle_jac``), which the
simulator hands to the operator.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
import scipy.linalg

from comanip.compiled import NATIVE_AVAILABLE, arm_model, native_module
from comanip.exceptions import DivergenceError, InvalidParameter
from comanip.model import PlanarArm

__all__ = ["NATIVE_AVAILABLE", "DivergenceLimits", "LinearPlant", "NonlinearPlant"]

_native = native_module()  # None when comanip was installed without its compiled part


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


class _Scatter:
    """``view[:] = values`` for a non-contiguous set of indices."""

    def __init__(self, target: np.ndarray, idx: np.ndarray) -> None:
        self.target, self.idx = target, idx

    def __setitem__(self, key: slice, values: object) -> None:
        self.target[self.idx] = values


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


def _native_model(arm: PlanarArm, dt: float, substeps: int, umax: np.ndarray | None) -> object:
    """The compiled plant, built from the arm's own Pinocchio model (joints, placements, inertias)."""
    frame = arm.model.frames[arm.handle_frame_id]
    return _native.Rk4Plant(
        model=arm_model(arm.model),
        damping=np.asarray(arm.damping, dtype=float),
        active=[int(i) for i in arm.active_indices],
        effort_limit=np.zeros(0) if umax is None else umax,
        handle_joint=int(frame.parentJoint),
        handle_placement=frame.placement.homogeneous,
        plane_basis=np.asarray(arm.plane.basis, dtype=float),
        plane_origin=np.asarray(arm.plane.origin, dtype=float),
        dt=dt,
        substeps=substeps,
    )


class NonlinearPlant(_HandleKinematics):
    """The arm's full dynamics, M q̈ + h = S u − D q̇ + Jᵀ F, integrated by fixed-step RK4.

    Args:
        arm: the plant's model (may differ from the controller's: model mismatch).
        dt: control period [s]; one :meth:`step` advances the state by ``dt``.
        substeps: RK4 steps per control period.
        saturate: clip the active torques to the arm's effort limits (the actuators' own limits).
        limits: when the run counts as diverged.
        backend: ``"native"`` (the compiled period), ``"python"`` (the same RK4 in Python, calling
            ``pinocchio.aba``), or ``"auto"``: native when it was built.
    """

    def __init__(
        self,
        arm: PlanarArm,
        dt: float,
        *,
        substeps: int = 1,
        saturate: bool = True,
        limits: DivergenceLimits | None = None,
        backend: str = "auto",
    ) -> None:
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
        self.arm = arm
        self.dt = float(dt)
        self.substeps = substeps
        self.limits = limits or DivergenceLimits()
        self._h = self.dt / substeps
        n = arm.n
        self._n = n
        self._model = arm.model
        self._data = arm.model.createData()
        self._negD = -np.asarray(arm.damping, dtype=float)
        act = np.asarray(arm.active_indices)
        self._act = act
        self._passive = arm.passive_index
        self._umax = np.asarray(arm.effort_limit, dtype=float)[act] if saturate else None
        self._umaxl = None if self._umax is None else self._umax.tolist()
        self._tau = np.zeros(n)
        # external force on the handle's parent joint, in that joint's frame
        frame = arm.model.frames[arm.handle_frame_id]
        self._fjoint = frame.parentJoint
        # G: in-plane force, in the handle frame's orientation at q = 0, -> spatial force on the parent joint
        model, data = arm.model, arm.model.createData()
        q_zero = np.zeros(n)
        pin.framesForwardKinematics(model, data, q_zero)
        jMf = frame.placement
        x_act = np.zeros((6, 3))
        x_act[:3] = jMf.rotation
        x_act[3:] = pin.skew(jMf.translation) @ jMf.rotation
        self._G = x_act @ data.oMf[arm.handle_frame_id].rotation.T @ np.asarray(arm.plane.basis)
        jac = pin.computeFrameJacobian(model, data, q_zero, arm.handle_frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        signs = np.round(np.asarray(arm.plane.normal) @ jac[3:]).tolist()  # ±1 in the handle's chain, else 0
        self._chain = [(i, s) for i, s in enumerate(signs) if s]
        self._frot = np.zeros(2)
        self._f6 = np.zeros(6)
        self._fext = pin.StdVec_Force()
        for _ in range(arm.model.njoints):
            self._fext.append(pin.Force.Zero())
        self._fext_handle = self._fext[self._fjoint]  # a reference into the vector
        self._x = np.zeros(2 * n + 1)  # the state (q, v, 1); q and v below are views of it
        self._x[2 * n] = 1.0
        self._xq, self._xv = self._x[:n], self._x[n : 2 * n]
        self._stages = [np.zeros(2 * n + 1) for _ in range(4)]
        for st in self._stages:
            st[2 * n] = 1.0
        self._sq = [st[:n] for st in self._stages]
        self._sv = [st[n : 2 * n] for st in self._stages]
        self._tmpn = np.zeros(n)
        self._hvec = tuple(np.full(n, c * self._h) for c in (1.0, 0.5, 1.0 / 6.0, 1.0 / 3.0))
        # τ = T (q, v, 1) = −D v + S u: the last column holds S u, set every period
        self._T = np.zeros((n, 2 * n + 1))
        self._T[:, n : 2 * n] = np.diag(self._negD)
        su = self._T[:, 2 * n]  # a view: S u's entries, contiguous when the passive joint is first or last
        contiguous = list(act) == list(range(int(act[0]), int(act[0]) + len(act)))
        self._Su_act = su[int(act[0]) : int(act[0]) + len(act)] if contiguous else _Scatter(su, act)
        self.q = self._xq
        self.v = self._xv
        self.t = 0.0
        self._q0l = [0.0] * n
        self._actl = [int(i) for i in act]
        self.saturated = False
        self.applied_torque = np.zeros(len(act))
        self.applied_force = np.zeros(2)
        self._init_kinematics(n)
        self.backend = "python" if backend == "python" or _native is None else "native"
        self._nat = None
        if self.backend == "native":
            self._nat = _native_model(arm, self.dt, substeps, self._umax)
            self._nat.set_limits(self.limits.max_velocity, self.limits.max_excursion)
            self._nat.bind(self._snap[: 2 * n], self._snap[2 * n :], self.applied_torque, self.applied_force)
            self._zero_force = np.zeros(2)
            self.q, self.v = self._snap[:n], self._snap[n : 2 * n]  # the compiled step writes the state here
        self.reset(np.zeros(n))

    def reset(self, q: np.ndarray, v: np.ndarray | None = None, t: float = 0.0) -> None:
        """Set the state: angles ``q`` [rad], velocities ``v`` [rad/s] (default 0), time ``t`` [s]."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self._n,) or not np.all(np.isfinite(q)):
            raise InvalidParameter("q", q.tolist(), f"{self._n} finite joint angles [rad]")
        v = np.zeros(self._n) if v is None else np.asarray(v, dtype=float)
        if v.shape != (self._n,) or not np.all(np.isfinite(v)):
            raise InvalidParameter("v", v.tolist(), f"{self._n} finite joint velocities [rad/s]")
        self.q[:] = q
        self.v[:] = v
        self._q0l = q.tolist()
        self.t = float(t)
        if self._nat is not None:
            self._nat.reset(q, v)  # also the handle's kinematics there
        else:
            self._store_kinematics(self.arm)

    def _set_force(self, force: np.ndarray | None) -> None:
        f6 = self._f6
        if force is None:
            f6[:] = 0.0
            self._fext_handle.vector = f6
            self.applied_force[:] = 0.0
            return
        f0, f1 = float(force[0]), float(force[1])
        self.applied_force[:] = (f0, f1)
        # The handle frame turns about the plane's normal by ψ = Σ s_k q_k (all axes are parallel), so the
        # in-plane force seen in it is the force turned by −ψ; G maps that to the parent joint's spatial force.
        ql = self.q.tolist()
        psi = 0.0
        for i, sgn in self._chain:
            psi += sgn * ql[i]
        c, sn = math.cos(psi), math.sin(psi)
        self._frot[0] = c * f0 + sn * f1
        self._frot[1] = -sn * f0 + c * f1
        np.dot(self._G, self._frot, out=f6)
        self._fext_handle.vector = f6  # in place: the vector's element is a reference

    def step(self, u: np.ndarray, force: np.ndarray | None = None) -> None:
        """Advance one control period with active torques ``u`` [N·m] and the operator's in-plane force [N]."""
        nat = self._nat
        if nat is not None:
            if force is None:
                force = self._zero_force
            try:
                r = nat.step(u, force)
            except TypeError:  # not contiguous float64 vectors: lists, ints, strided views
                r = nat.step(np.ascontiguousarray(u, dtype=float).reshape(-1),
                             np.ascontiguousarray(force, dtype=float).reshape(-1))
            self.saturated = bool(r & 1)
            self.t += self.dt
            if r > 1:
                self.raise_divergence()
            return
        ul = u.tolist() if isinstance(u, np.ndarray) else [float(x) for x in u]
        if self._umaxl is not None:
            clipped = [min(max(x, -m), m) for x, m in zip(ul, self._umaxl)]
            self.saturated = clipped != ul
            ul = clipped
        else:
            self.saturated = False
        self.applied_torque[:] = ul
        self._Su_act[:] = ul  # the last column of T: τ = T (q, v, 1) = S u − D v
        self._set_force(force)
        model, data, fext, T, tau = self._model, self._data, self._fext, self._T, self._tau
        x, xq, xv, tmp = self._x, self._xq, self._xv, self._tmpn
        (s1, s2, s3, s4), (q1, q2, q3, q4), (v1, v2, v3, v4) = self._stages, self._sq, self._sv
        h, hh, h6, h3 = self._hvec  # step fractions as arrays: numpy converts a Python float on every call
        aba, dot, mul, add = pin.aba, np.dot, np.multiply, np.add
        for _ in range(self.substeps):
            # classic RK4 on (q, v); each stage state s_i = (q_i, v_i, 1) has its own buffer, so the stage
            # velocities need no copy, and T (q, v, 1) gives the stage torque in one product
            s1[:] = x
            dot(T, s1, out=tau)
            a1 = aba(model, data, q1, v1, tau, fext)
            mul(v1, hh, out=tmp)
            add(xq, tmp, out=q2)
            mul(a1, hh, out=tmp)
            add(xv, tmp, out=v2)
            dot(T, s2, out=tau)
            a2 = aba(model, data, q2, v2, tau, fext)
            mul(v2, hh, out=tmp)
            add(xq, tmp, out=q3)
            mul(a2, hh, out=tmp)
            add(xv, tmp, out=v3)
            dot(T, s3, out=tau)
            a3 = aba(model, data, q3, v3, tau, fext)
            mul(v3, h, out=tmp)
            add(xq, tmp, out=q4)
            mul(a3, h, out=tmp)
            add(xv, tmp, out=v4)
            dot(T, s4, out=tau)
            a4 = aba(model, data, q4, v4, tau, fext)
            # x += h/6 (k1 + k4) + h/3 (k2 + k3), on q and v
            add(v1, v4, out=tmp)
            mul(tmp, h6, out=tmp)
            add(xq, tmp, out=xq)
            add(v2, v3, out=tmp)
            mul(tmp, h3, out=tmp)
            add(xq, tmp, out=xq)
            add(a1, a4, out=tmp)
            mul(tmp, h6, out=tmp)
            add(xv, tmp, out=xv)
            add(a2, a3, out=tmp)
            mul(tmp, h3, out=tmp)
            add(xv, tmp, out=xv)
        self.t += self.dt
        self._check()
        self._store_kinematics(self.arm)

    @property
    def compiled(self) -> object | None:
        """The compiled plant (``comanip._native.Rk4Plant``) this plant's periods run on, or None (Python)."""
        return self._nat

    def raise_divergence(self) -> None:
        """Raise the :class:`~comanip.exceptions.DivergenceError` of a period the compiled plant reported as
        diverged (at :attr:`t`, its state in :attr:`q` and :attr:`v`): what diverged and what to do."""
        self._check()
        raise DivergenceError(self.t, self.snapshot[: 2 * self._n].tolist(), "the plant diverged")

    def _check(self) -> None:
        xl = self.q.tolist() + self.v.tolist()
        n, lim = self._n, self.limits
        if not all(map(math.isfinite, xl)):
            raise DivergenceError(
                self.t, xl,
                "the state is no longer finite: the integration blew up (raise plant substeps, or check the "
                "torques the controller sends)",
            )
        vl = xl[n:]
        vmax = max(map(abs, vl))
        if vmax > lim.max_velocity:
            j = max(range(n), key=lambda i: abs(vl[i]))
            raise DivergenceError(
                self.t, xl,
                f"joint {self.arm.joint_names[j]!r} turns at {vl[j]:.3g} rad/s (> {lim.max_velocity:g}): the "
                "closed loop is unstable — check the LQR weights, the gain schedule's range and the model "
                "mismatch; or raise plant.divergence.max_velocity if this speed is meant",
            )
        q0 = self._q0l
        for i in self._actl:
            if abs(xl[i] - q0[i]) > lim.max_excursion:
                raise DivergenceError(
                    self.t, xl,
                    f"joint {self.arm.joint_names[i]!r} moved {abs(xl[i] - q0[i]):.3g} rad from its start "
                    f"(> {lim.max_excursion:g}): the arm is running away — check the controller's sign "
                    "convention and gains",
                )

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
