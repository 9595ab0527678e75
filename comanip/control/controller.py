"""The co-manipulation controller: OTG → IK → inverse-dynamics feedforward → scheduled LQR (paper Fig. 5).

One call of :meth:`Controller.update` per control period ``dt``:

1. the operator's measured in-plane force ``F`` drives the online trajectory generator: with one active
   joint, :class:`~comanip.otg.OTG1D` on the arc of the interaction point (IP) with the signed force
   ``⟨F, t̂(θ)⟩`` (``t̂`` the unit tangent at the measured angle: the sense of ``⟨F, V_θ⟩``, paper §4.3);
   with two or more, :class:`~comanip.otg.OTG2D` in the plane;
2. the IK (:mod:`comanip.control.ik`) turns the IP reference into the active joints' ``(q, q̇, q̈)``;
3. the feedforward (:mod:`comanip.control.feedforward`) integrates the passive joint's reference and
   gives ``U_d``;
4. the feedback, with the gain interpolated from the schedule at the active reference,

       U = U_d + K (x − x_d),   x = (q_active…, q_passive, q̇_active…, q̇_passive)

   (paper eq. 7; ``K = −K_lqr`` of python-control, ``A + B K`` Hurwitz; position errors wrapped to
   ``(−π, π]``); the gain is re-interpolated once the active reference has moved by more than
   ``schedule_hold`` (1 %) of a grid cell since the last interpolation;
5. with ``compensate_operator`` the motor supplies what the operator does not: the motor command is
   ``τ = U − (Jᵀ F)_active`` with ``J`` at the measured configuration (paper: ``τ = C_m + C_h``);
6. ``τ`` is clipped to the URDF's effort limits (``saturated`` says when).

The cycle calls Pinocchio twice (the feedforward's ``rnea`` and ``crba``), works on plain floats (one
active joint) or short lists (several: numpy's per-call overhead dominates on vectors this small; the
IK and ``Jᵀ F`` use :class:`~comanip.control.ik.PlanarChain`), and never solves a Riccati equation.

Its per-cycle code is written for the interpreter's costs on a handful of floats: index loops rather than
``zip``/``map``/comprehensions, the state error computed by numpy straight into the output buffer (where the
gain's product reads it), the other outputs written by one ``struct.pack_into`` call (a bit copy of the
floats, half the cost of ``array[:] = values``). The arithmetic, and the order of every sum, is that of the
formulas above: the outputs are those of the plain code bit for bit.
"""

from __future__ import annotations

import math
import struct
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

import comanip.otg  # OTG1D, OTG2D, events_of: a module import, as comanip.otg imports comanip.control.cycle
from comanip.control.cycle import TaskInput, TaskReference
from comanip.control.feedforward import Feedforward
from comanip.control.guard import WorkspaceGuard
from comanip.control.ik import ArcIK, IKParams, PlanarChain, PlanarIK2, make_ik
from comanip.control.linearize import control_order, state_names
from comanip.control.lqr import weight_matrix
from comanip.control.schedule import GainSchedule, ScheduleSpec, default_points
from comanip.exceptions import ComanipWarning, InvalidParameter
from comanip.model import PlanarArm
from comanip.otg.events import Fault, MotionState, Phase
from comanip.otg.params import OTGParams

__all__ = ["Controller", "ControllerOutput", "ControllerParams"]

_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI
_isfinite = math.isfinite
_PI = math.pi
_STOP = Phase.STOP
_subtract = np.subtract


def _wrap(x: float) -> float:
    """``x`` wrapped to (−π, π] (NaN and ±inf are returned as they are: the caller flags them)."""
    return x - _TWO_PI * round(x * _INV_TWO_PI) if _isfinite(x) else x


def _is_weight(value: object) -> bool:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return a.ndim <= 2 and a.size > 0 and bool(np.all(np.isfinite(a)))


@dataclass(frozen=True)
class ControllerParams:
    """Parameters of :class:`Controller`, validated at construction (sizes against the arm in the controller).

    Attributes:
        otg: the trajectory generator's parameters (its ``dt`` is the control period).
        Q: LQR state weight on ``(q_active…, q_passive, q̇_active…, q̇_passive)``: ``2n`` diagonal entries or
            a ``2n × 2n`` matrix (penducobot: the paper's ``(θ, φ, θ̇, φ̇)``).
        R: LQR input weight: a scalar, ``n_active`` diagonal entries, or a matrix.
        dt: control period [s]; ``None`` takes ``otg.dt`` (they must agree).
        schedule: the gain schedule: a :class:`ScheduleSpec` (default ``ScheduleSpec()``, a refined grid over
            the URDF limits; a single point at ``q0`` beyond four active joints), or a prebuilt
            :class:`GainSchedule`.
        discrete: design the gains on the zero-order-hold model at ``dt`` (default) instead of in continuous
            time as the paper.
        compensate_operator: subtract the operator's measured joint torque ``(Jᵀ F)_active`` from the motor
            command (paper: ``τ = C_m + C_h``).
        saturate: clip the command to the URDF effort limits.
        ik: settings of the inverse kinematics.
        exact_ik: with two active joints, use the exact 2-link IK (else the redundant, differential one).
        schedule_hold: the interpolated gain is kept until the active reference has moved, on some joint, by
            more than this fraction of the schedule's smallest cell width on that joint (then interpolated
            again): the held gain differs from the interpolant by at most this fraction of the largest jump of
            the gains across one cell. 0 interpolates every cycle.
    """

    otg: OTGParams
    Q: float | Sequence[float] | np.ndarray
    R: float | Sequence[float] | np.ndarray
    dt: float | None = None
    schedule: ScheduleSpec | GainSchedule | None = None
    discrete: bool = True
    compensate_operator: bool = True
    saturate: bool = True
    ik: IKParams = field(default_factory=IKParams)
    exact_ik: bool = True
    schedule_hold: float = 0.01

    def __post_init__(self) -> None:
        if not isinstance(self.otg, OTGParams):
            raise InvalidParameter("otg", self.otg, "an OTGParams(...) instance")
        if self.dt is not None:
            if not (isinstance(self.dt, (int, float)) and math.isfinite(self.dt) and self.dt > 0.0):
                raise InvalidParameter("dt", self.dt, "a control period > 0 [s], or None to take otg.dt")
            if abs(self.dt - self.otg.dt) > 1e-12 * self.otg.dt:
                raise InvalidParameter("dt", self.dt, f"the OTG's period otg.dt = {self.otg.dt!r} s (give one of them)")
        if not _is_weight(self.Q):
            raise InvalidParameter("Q", self.Q, "finite weights: 2n diagonal entries or a 2n × 2n matrix")
        if not _is_weight(self.R):
            raise InvalidParameter("R", self.R, "finite weights: a scalar, n_active diagonal entries or a matrix")
        if self.schedule is not None and not isinstance(self.schedule, (ScheduleSpec, GainSchedule)):
            raise InvalidParameter("schedule", self.schedule, "a ScheduleSpec, a GainSchedule, or None")
        if not isinstance(self.ik, IKParams):
            raise InvalidParameter("ik", self.ik, "an IKParams(...) instance")
        if not (isinstance(self.schedule_hold, (int, float)) and 0.0 <= self.schedule_hold <= 0.5):
            raise InvalidParameter("schedule_hold", self.schedule_hold, "a fraction of a grid cell in [0, 0.5]")
        for name in ("discrete", "compensate_operator", "saturate", "exact_ik"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidParameter(name, getattr(self, name), "True or False")

    @property
    def period(self) -> float:
        """The control period [s]."""
        return float(self.otg.dt if self.dt is None else self.dt)


class ControllerOutput:
    """What :meth:`Controller.update` returns; the same object is updated in place every cycle.

    Attributes:
        t: time of the cycle [s].
        tau: motor torques of the active joints [N·m] (n_active,), after compensation and saturation.
        u: the control law ``U = U_d + K (x − x_d)`` [N·m] (n_active,), before compensation and saturation.
        u_ff: feedforward ``U_d`` [N·m] (n_active,).
        u_fb: feedback ``K (x − x_d)`` [N·m] (n_active,).
        operator_torque: the operator's joint torque ``(Jᵀ F)_active`` [N·m] at the measured configuration.
        saturated: some torque was clipped to its effort limit this cycle.
        q_ref, v_ref: the full joint reference [rad, rad/s] (n,), model order.
        reference: ``(q_ref, v_ref)`` as one vector (2n,) (they are views of it); torques: ``(u_ff, tau)``
            (2 n_active,) likewise: a recorder copies each with one call.
        error, v_error: ``q − q_ref`` (wrapped to (−π, π]) and ``q̇ − q̇_ref`` (n,), model order.
        phase, state, events, fault: the trajectory generator's (see :mod:`comanip.otg`).
        otg: the trajectory generator's data (:class:`~comanip.otg.OTG1DData`: filtered ``force``, ``sense``;
            :class:`~comanip.otg.OTG2DData`: ``force_xy``, ``heading``, ...; both: ``speed``, ``phase``).
        ik_singular: the IK is near a singularity (damped least squares active) or the target is out of reach.
        schedule_clamped: the active reference is outside the gain schedule's grid (gains clamped to it).
        measurement_invalid: the measured state or force was not finite: the feedback and the compensation were
            dropped (``τ`` = ``U_d``; a non-finite force also makes the trajectory generator fault and stop).
    """

    __slots__ = (
        "error",
        "events",
        "fault",
        "ik_singular",
        "measurement_invalid",
        "operator_torque",
        "otg",
        "phase",
        "q_ref",
        "reference",
        "saturated",
        "schedule_clamped",
        "state",
        "t",
        "tau",
        "torques",
        "u",
        "u_fb",
        "u_ff",
        "v_error",
        "v_ref",
        "workspace_limited",
    )

    def __init__(self, n: int, n_active: int) -> None:
        self.t = 0.0
        # the five torque vectors and then the two error vectors are views into one buffer, so that the
        # controller can write them with one numpy call (numpy's per-call cost dominates on vectors this small)
        na = n_active
        buf = np.zeros(5 * na + 2 * n)
        self.u_ff, self.tau, self.u, self.u_fb, self.operator_torque = (buf[k * na : (k + 1) * na] for k in range(5))
        self.torques = buf[: 2 * na]  # (u_ff, tau): what a recorder copies, in one call
        self.saturated = False
        self.q_ref = np.zeros(n)
        self.v_ref = np.zeros(n)
        self.error, self.v_error = buf[5 * na : 5 * na + n], buf[5 * na + n :]
        self.phase = Phase.STOP
        self.state = MotionState.IMMOBILITY
        self.events: tuple = ()
        self.fault = Fault.NONE
        self.otg: object = None
        self.ik_singular = False
        self.schedule_clamped = False
        self.measurement_invalid = False
        self.workspace_limited = False

    def copy(self) -> ControllerOutput:
        """An independent copy (the controller overwrites this object every cycle)."""
        c = ControllerOutput.__new__(ControllerOutput)
        for name in ControllerOutput.__slots__:
            value = getattr(self, name)
            if isinstance(value, np.ndarray):
                value = value.copy()
            elif name == "otg" and value is not None:
                value = value.copy()  # the generator's state at this cycle
            setattr(c, name, value)
        return c

    def __repr__(self) -> str:
        return (
            f"ControllerOutput(t={self.t:.6g}, tau={np.array2string(self.tau, precision=4)}, "
            f"phase={self.phase.name}, saturated={self.saturated}, ik_singular={self.ik_singular})"
        )


class Controller:
    """The co-manipulation controller of one arm (see the module docstring).

    Args:
        arm: the arm's model.
        params: validated :class:`ControllerParams`.
        q0: initial configuration [rad]: the full ``(n,)`` configuration, or the active angles
            ``(n_active,)`` (the load then hangs still); ``None`` takes the active angles 0, clipped to the
            URDF limits, with the load hanging.

    Raises:
        InvalidParameter: weights of the wrong size, a bad ``q0``, a prebuilt schedule that does not fit.
        ControllabilityError, LQRDesignError: no stabilising gain at some grid point of the schedule.
    """

    def __init__(self, arm: PlanarArm, params: ControllerParams, q0: Sequence[float] | None = None) -> None:
        if not isinstance(params, ControllerParams):
            raise InvalidParameter("params", params, "a ControllerParams(...) instance")
        self.arm = arm
        self.params = params
        n, na = arm.n, arm.n - 1
        self.n, self.na = n, na
        self.dt = params.period
        # sizes are checked before anything expensive
        Qm = weight_matrix("Q", params.Q, 2 * n, definite=False)
        Rm = weight_matrix("R", params.R, na, definite=True)
        self._q0 = self._initial_configuration(q0)
        self._act = np.asarray(arm.active_indices, dtype=int)
        self._ia, self._ip = int(self._act[0]), arm.passive_index
        self._order = control_order(arm)
        self.state_names = state_names(arm)

        # gain schedule
        sched = params.schedule
        qa0 = self._q0[self._act]
        if isinstance(sched, GainSchedule):
            if sched.gains.shape[-2:] != (na, 2 * n) or sched.na != na:
                raise InvalidParameter("schedule", sched, f"a schedule of {na} × {2 * n} gains over {na} joints")
            if sched.discrete != params.discrete or (sched.discrete and abs(float(sched.dt) - self.dt) > 1e-12):
                kind = f"discrete (dt = {self.dt:g} s)" if params.discrete else "continuous"
                raise InvalidParameter("schedule", sched, f"a {kind} design, as params.discrete says")
            self.schedule = sched
        else:
            if sched is None:
                if default_points(na) == 1:
                    warnings.warn(
                        f"{na} active joints: even 3 grid points per joint would need 3**{na} = {3**na} Riccati "
                        "solves; the default schedule is the single design point at q0. Pass "
                        "schedule=ScheduleSpec(points=...) for a grid, or ScheduleSpec.single() to silence this.",
                        ComanipWarning, stacklevel=2,
                    )
                    sched = ScheduleSpec.single(qa0)
                else:
                    sched = ScheduleSpec()
            self.schedule = GainSchedule.build(arm, Qm, Rm, spec=sched, dt=self.dt, discrete=params.discrete,
                                               at=qa0)

        self.ik = make_ik(arm, qa0, self.dt, params.ik, exact=params.exact_ik)
        self.ff = Feedforward(arm, self.dt)
        self._one = na == 1
        if self._one:
            self.otg: comanip.otg.OTGModel = comanip.otg.OTG1D(params.otg)
        else:
            self.otg = comanip.otg.OTG2D(params.otg)
        self._otg_data = self.otg.create_data()  # placed at the start by reset()
        self._task_in = TaskInput(self.otg.dim)
        self._task = TaskReference(self.otg.dim)
        eff = np.asarray(arm.effort_limit, dtype=float)[self._act]
        self._eff = eff.copy()
        self._eff1 = float(eff[0])
        self._comp = params.compensate_operator
        self._sat = params.saturate
        self.saturation_count = 0
        self._clamped = False
        out = ControllerOutput(n, na)
        out.q_ref = self.ff.q_ref  # shared: the feedforward writes the reference in place
        out.reference = self.ff.reference  # (q_ref, v_ref), of which the two are views
        out.v_ref = self.ff.v_ref
        self._out = out
        self._obuf = out.tau.base  # (u_ff, tau, u, u_fb, operator_torque, error, v_error): one buffer
        self._ebuf = self._obuf[5 * na :]  # (error, v_error)
        self._obuf_l = [0.0] * (5 * na + 2 * n)  # scratch of the one-joint path (other layouts)
        self._std1 = (self._ia, self._ip) == (0, 1)  # one active joint, then the passive one
        # Writers of Python floats into the output buffer (contiguous float64) in one C call: struct.pack_into
        # copies the values' bits as `buf[:] = values` would, at half of numpy's per-call cost.
        self._write_out = struct.Struct(f"{5 * na + 2 * n}d").pack_into  # torques and errors
        self._write_tau = struct.Struct(f"{5 * na}d").pack_into  # the five torque vectors
        self._hold = self.schedule.hold_steps(params.schedule_hold) if params.schedule_hold > 0 else [0.0] * na
        self._hold1 = self._hold[0]
        self._k_at: list[float] | None = None  # where the held gain was interpolated
        self._k1: tuple[float, ...] = ()
        # per-cycle scratch for the general path
        self._K = np.zeros((na, 2 * n))
        self._order_l = [int(i) for i in self._order]
        self._order_identity = self._order_l == list(range(n))
        self._act_l = [int(i) for i in self._act]
        self._act_first = self._act_l == list(range(na))  # the active joints are the first na: q[:na]
        self._eff_l = eff.tolist()
        self._K_dot = self._K.dot  # K is interpolated in place: the bound method stays valid
        self._ik2 = isinstance(self.ik, PlanarIK2)
        if isinstance(self.ik, ArcIK):
            self._arc = self.ik.geometry()
        else:
            self._chain = PlanarChain(arm)
        sched_out = self.schedule if self.schedule.excluded else None  # points the reference must avoid
        self._guard = None if self._one else WorkspaceGuard(arm, self._chain, params.otg.v0, params.otg.eps_f,
                                                             schedule=sched_out)
        # one active joint: a guard only when the schedule left points out (the paper's loop has none)
        self._guard1 = (WorkspaceGuard(arm, None, params.otg.v0, params.otg.eps_f, schedule=sched_out,
                                       radius=self._arc[3]) if self._one and sched_out is not None else None)
        self._ref1 = (float(self._q0[self._ia]), 0.0)  # the previous cycle's (θ_ref, θ̇_ref), for the guard
        self._qa_prev: list[float] = []
        self._va_prev: list[float] = []
        self.reset(self._q0)

    # ------------------------------------------------------------------ setup
    def _initial_configuration(self, q0: Sequence[float] | None) -> np.ndarray:
        arm = self.arm
        n, na = arm.n, arm.n - 1
        act = list(arm.active_indices)
        if q0 is None:
            qa = np.array([min(max(0.0, lo), hi) if ok else 0.0  # 0, within the joint's usable range
                           for lo, hi, ok in (arm.usable_range(i) for i in act)])
            return np.array(arm.hanging_equilibrium(qa).q)
        q = np.atleast_1d(np.asarray(q0, dtype=float))
        if not np.all(np.isfinite(q)):
            raise InvalidParameter("q0", q0, "finite angles [rad]")
        if q.shape == (na,):
            return np.array(arm.hanging_equilibrium(q).q)
        if q.shape == (n,):
            return q.copy()
        raise InvalidParameter(
            "q0", q0, f"the full configuration ({n} angles, model order {list(arm.joint_names)}) or the "
            f"{na} active angles {list(arm.active_names)} [rad]",
        )

    def reset(self, q0: Sequence[float] | None = None) -> None:
        """Start again at rest at ``q0`` (as in the constructor; ``None``: the configuration given there).

        The trajectory generator restarts at STOP at the IP of ``q0``; the IK and the passive reference
        start at ``q0`` with zero velocity. The gain schedule is kept (a one-point schedule keeps its design
        point).
        """
        q = self._q0 if q0 is None else self._initial_configuration(q0)
        self._q0 = q
        qa = q[self._act]
        if self._one:
            self.ik.reset(float(qa[0]))  # type: ignore[union-attr]
            self.otg.reset(self._otg_data, (0.0,))
            self._ref1 = (float(qa[0]), 0.0)
            if self._guard1 is not None:
                self._guard1.reset()
        else:
            self.ik.reset(qa)  # type: ignore[union-attr]
            x0 = self.arm.handle_position(q)
            self.otg.reset(self._otg_data, (float(x0[0]), float(x0[1])))
            self._qa_prev = [float(x) for x in qa]
            self._va_prev = [0.0] * self.na
            if self._guard is not None:
                self._guard.reset()
        self.ff.reset(float(q[self._ip]))
        out = self._out
        for a in (out.tau, out.u, out.u_ff, out.u_fb, out.operator_torque, out.error, out.v_error):
            a[:] = 0.0
        out.q_ref[:] = q
        out.v_ref[:] = 0.0
        out.t = 0.0
        out.saturated = out.ik_singular = out.schedule_clamped = out.measurement_invalid = False
        out.workspace_limited = False
        out.phase, out.state, out.events, out.fault = Phase.STOP, MotionState.IMMOBILITY, (), Fault.NONE
        out.otg = self._otg_data  # the generator's state (filtered force, sense or heading, ...)
        self.saturation_count = 0
        self._k_at = None

    @property
    def output(self) -> ControllerOutput:
        """The output object that :meth:`update` fills."""
        return self._out

    @property
    def q0(self) -> np.ndarray:
        """The configuration of the last reset [rad]."""
        return self._q0.copy()

    # ------------------------------------------------------------------ cycle
    def update(self, t: float, q: np.ndarray, v: np.ndarray, force: np.ndarray | None = None,
               fresh: bool = True) -> ControllerOutput:
        """One control cycle.

        Args:
            t: time [s] (non-decreasing, one call per period ``dt``).
            q: measured joint angles [rad] (n,), model order.
            v: measured joint velocities [rad/s] (n,).
            force: measured operator force at the handle [N], in-plane components (2,) in the plane's basis
                ``(e1, e2)``, or ``None`` for no force.
            fresh: the force is a new sample; ``False`` tells the trajectory generator to hold the last one
                (and to fault once samples are stale); the operator torque is still compensated with ``force``.

        Returns:
            The preallocated :class:`ControllerOutput` (overwritten by the next call).
        """
        if self._one:
            return self._update1(t, q, v, force, fresh)
        return self._update_n(t, q, v, force, fresh)

    def _update1(self, t: float, q: np.ndarray, v: np.ndarray, force: np.ndarray | None,
                 fresh: bool) -> ControllerOutput:
        # Per-cycle code in plain floats (see _update_n); every output array is written by one numpy call.
        ia, ip = self._ia, self._ip
        if type(q) is np.ndarray and type(v) is np.ndarray:  # one conversion each instead of four scalars
            ql, vl = q.tolist(), v.tolist()
            th, ph, thd, phd = float(ql[ia]), float(ql[ip]), float(vl[ia]), float(vl[ip])
        else:
            th, ph, thd, phd = float(q[ia]), float(q[ip]), float(v[ia]), float(v[ip])
        if force is None:
            fx = fy = 0.0
        else:
            fx, fy = float(force[0]), float(force[1])
        # signed force along the IP's tangent at the measured angle
        sign, dx, dy, r = self._arc
        psi = sign * th
        if psi - psi == 0.0:
            c, s = math.cos(psi), math.sin(psi)
        else:  # a measured angle of ±inf or NaN: the force along the tangent is unknown (the OTG faults)
            c = s = math.nan
        f = sign * (fx * -(s * dx + c * dy) + fy * (c * dx - s * dy)) / r
        guard = self._guard1
        if guard is not None:  # the schedule left points out: keep the reference away from them
            ref = self._ref1
            fg = guard.filter1(f, ref[0], ref[1], self._otg_data.phase is _STOP)  # f itself is compensated below
        else:
            fg = f
        task_in, o = self._task_in, self._task
        task_in.t, task_in.fresh = t, fresh
        task_in.force[0] = fg
        self.otg.update(self._otg_data, task_in, o)
        thr = self.ik.theta0 + float(o.position[0]) / r  # type: ignore[union-attr]
        thdr, thddr = float(o.velocity[0]) / r, float(o.acceleration[0]) / r
        if guard is not None:
            self._ref1 = (thr, thdr)
        ff = self.ff
        phr, phdr = ff._qp, ff._vp  # the passive reference at this sample (before the feedforward's advance)
        ud = ff.update1(thr, thdr, thddr)
        at = self._k_at
        if at is None or abs(thr - at[0]) > self._hold1:
            self._k1 = self.schedule.gain1(thr)
            self._k_at = [thr]
            self._clamped = self.schedule.clamped
        k0, k1, k2, k3 = self._k1
        e0 = th - thr
        if not -_PI < e0 < _PI:
            e0 = _wrap(e0)
        e1 = ph - phr
        if not -_PI < e1 < _PI:
            e1 = _wrap(e1)
        e2, e3 = thd - thdr, phd - phdr
        ufb = k0 * e0 + k1 * e1 + k2 * e2 + k3 * e3
        out = self._out
        op = r * f  # (Jᵀ F)_θ = ⟨F, ∂x/∂θ⟩
        invalid = not (_isfinite(ufb) and _isfinite(op))
        if invalid:  # a measurement is not finite: feedforward only (the OTG faults on a non-finite force)
            ufb = op = 0.0
        u = ud + ufb
        cmd = u - op if self._comp else u
        sat = False
        if self._sat:
            m = self._eff1
            if cmd > m:
                cmd, sat = m, True
            elif cmd < -m:
                cmd, sat = -m, True
        if sat:
            self.saturation_count += 1
        out.t = t
        # (u_ff, tau, u, u_fb, operator_torque, error, v_error), errors in model order
        if self._std1:
            self._write_out(self._obuf, 0, ud, cmd, u, ufb, op, e0, e1, e2, e3)
        else:
            b = self._obuf_l
            b[0], b[1], b[2], b[3], b[4] = ud, cmd, u, ufb, op
            b[5 + ia] = e0
            b[5 + ip] = e1
            b[7 + ia] = e2
            b[7 + ip] = e3
            self._write_out(self._obuf, 0, *b)
        out.saturated = sat
        out.measurement_invalid = invalid
        out.schedule_clamped = self._clamped
        if guard is not None:
            out.workspace_limited = guard.blocked
        out.phase = Phase(o.phase)
        out.state = MotionState(o.state)
        out.events = comanip.otg.events_of(o) if o.n_events else ()
        out.fault = Fault(o.fault)
        return out

    def _update_n(self, t: float, q: np.ndarray, v: np.ndarray, force: np.ndarray | None,
                  fresh: bool) -> ControllerOutput:
        # Per-cycle code on a handful of floats: index loops over lists (cheaper than zip, map and
        # comprehensions here), numpy only where it writes the output arrays in one call, and no attribute
        # chains. The arithmetic is that of the plain formulas of the module docstring, in the same order.
        if force is None:
            fx = fy = 0.0
        else:
            fx, fy = float(force[0]), float(force[1])
        guard = self._guard
        gx, gy = guard.filter(fx, fy, self._qa_prev, self._va_prev, self._otg_data.phase is _STOP)  # type: ignore[union-attr]
        task_in, o = self._task_in, self._task
        task_in.t, task_in.fresh = t, fresh
        task_in.force[0], task_in.force[1] = gx, gy
        self.otg.update(self._otg_data, task_in, o)
        (px, py), (pvx, pvy), (pax, pay) = o.position.tolist(), o.velocity.tolist(), o.acceleration.tolist()
        ik = self.ik
        if self._ik2:
            q1, q2, v1, v2, a1, a2 = ik.solve(px, py, pvx, pvy, pax, pay)  # type: ignore[misc]
            qa, va, aa = [q1, q2], [v1, v2], [a1, a2]
        else:
            qa, va, aa = ik.solve(px, py, pvx, pvy, pax, pay)  # type: ignore[misc]
        self._qa_prev, self._va_prev = qa, va
        ff = self.ff
        out = self._out
        uff = ff.update(qa, va, aa)  # a list; writes the reference at this sample into out.q_ref, out.v_ref
        na = self.na
        # the held gain, interpolated again once the active reference has moved by more than the hold
        at = self._k_at
        stale = at is None
        if not stale:
            hold = self._hold
            for k in range(na):
                d = qa[k] - at[k]  # type: ignore[index]
                h = hold[k]
                if d > h or -d > h:
                    stale = True
                    break
        if stale:
            self.schedule.gain_into(qa, self._K)
            self._k_at = list(qa)
            self._clamped = self.schedule.clamped
        # errors x − x_d straight into the output buffer (model order), positions wrapped to (−π, π]
        _subtract(q, out.q_ref, out=out.error)
        _subtract(v, out.v_ref, out=out.v_error)
        eb = self._ebuf
        el = eb.tolist()
        # one test for the usual case, every error (velocities too) within (−π, π); min/max return NaN or
        # skip it, and a NaN error stays NaN in _wrap: the result is that of wrapping each position error
        if not (-_PI < min(el) and max(el) < _PI):
            for i in range(self.n):
                d = el[i]
                if not -_PI < d < _PI:
                    el[i] = eb[i] = _wrap(d)
        if self._order_identity:  # control order = model order: the buffer is the state error
            ufb = self._K_dot(eb).tolist()
        else:
            order, n = self._order_l, self.n
            ufb = np.dot(self._K, [el[i] for i in order] + [el[n + i] for i in order]).tolist()
        # operator torque (Jᵀ F)_active at the measured configuration
        ql = q.tolist() if isinstance(q, np.ndarray) else [float(x) for x in q]
        qsum = sum(ql)
        if qsum - qsum == 0.0:
            op = self._chain.joint_torque(ql if self._act_first else [ql[i] for i in self._act_l], fx, fy)
        else:  # a measured angle of ±inf or NaN: no compensation (the cycle is flagged invalid below)
            op = [math.nan] * na
        chk = sum(ufb) + sum(op)
        invalid = chk - chk != 0.0  # NaN or inf somewhere
        if invalid:  # a measurement is not finite: feedforward only (the OTG faults on a non-finite force)
            ufb = [0.0] * na
            op = [0.0] * na
        # U = U_d + K (x − x_d); τ = U − (Jᵀ F)_active if compensating; clipped to the effort limits
        u = [0.0] * na
        cmd = [0.0] * na
        comp, clip, lim = self._comp, self._sat, self._eff_l
        sat = False
        for k in range(na):
            uk = uff[k] + ufb[k]
            u[k] = uk
            c = uk - op[k] if comp else uk
            if clip:
                m = lim[k]
                if c > m:
                    c, sat = m, True
                elif c < -m:
                    c, sat = -m, True
            cmd[k] = c
        if sat:
            self.saturation_count += 1
        self._write_tau(self._obuf, 0, *uff, *cmd, *u, *ufb, *op)
        out.t = t
        out.saturated = sat
        out.measurement_invalid = invalid
        out.ik_singular = ik.singular
        out.workspace_limited = guard.blocked  # type: ignore[union-attr]
        out.schedule_clamped = self._clamped
        out.phase = Phase(o.phase)
        out.state = MotionState(o.state)
        out.events = comanip.otg.events_of(o) if o.n_events else ()
        out.fault = Fault(o.fault)
        return out
