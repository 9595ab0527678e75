"""The co-manipulation controller: OTG → IK → inverse-dynamics feedforward → scheduled LQR (paper Fig. 5).

:meth:`ControllerModel.build` validates the parameters, designs the gain schedule and prepares the geometry,
once; then, on the per-cycle contract of :mod:`comanip.cycle`, one
``status = model.update(data, inp, out)`` per control period ``dt``:

1. the operator's measured in-plane force ``F`` drives the online trajectory generator: with one active
   joint, the 1-D generator on the arc of the interaction point (IP) with the signed force ``⟨F, t̂(θ)⟩``
   (``t̂`` the unit tangent at the measured angle: the sense of ``⟨F, V_θ⟩``, paper §4.3); with two or more,
   the 2-D generator in the plane. The workspace guard (:mod:`comanip.control.guard`) may withhold the force
   so that the reference stops before a joint limit, a singularity or a left-out cell of the schedule;
2. the IK (:mod:`comanip.control.ik`) turns the IP reference into the active joints' ``(q, q̇, q̈)``;
3. the feedforward (:mod:`comanip.control.feedforward`) integrates the passive joint's reference and
   gives ``U_d``;
4. the feedback, with the gain interpolated from the schedule at the active reference (held while the
   reference moves by less than ``schedule_hold`` of a grid cell),

       U = U_d + K (x − x_d),   x = (q_active…, q_passive, q̇_active…, q̇_passive)

   (paper eq. 7; ``K = −K_lqr`` of python-control, ``A + B K`` Hurwitz; position errors wrapped to
   ``(−π, π]``);
5. with ``compensate_operator`` the motor supplies what the operator does not: the motor command is
   ``τ = U − (Jᵀ F)_active`` with ``J`` at the measured configuration (paper: ``τ = C_m + C_h``);
6. ``τ`` is clipped to the URDF's effort limits (``Status.SATURATED`` says when).

A measured state or force that is not finite drops the feedback and the compensation (``τ = U_d``,
``Status.MEASUREMENT_INVALID``); a non-finite force also makes the generator fault and stop.

This module is the ``"python"`` backend: plain numpy, the specification. ``backend="native"`` runs the same cycle
compiled (:mod:`comanip.control.native_backend`), built from this model and tested against it.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from comanip.control.feedforward import Feedforward
from comanip.control.guard import WorkspaceGuard
from comanip.control.ik import IKParams, make_ik
from comanip.control.linearize import control_order, state_names
from comanip.control.lqr import Weight, weight_matrix
from comanip.control.schedule import GainSchedule, ScheduleSpec, default_points
from comanip.cycle import CycleInput, CycleOutput, FeedforwardOutput, JointReference, Status, TaskInput
from comanip.exceptions import ComanipError, ComanipWarning, InvalidParameter
from comanip.model import PlanarArm
from comanip.model.plane import positive_number
from comanip.otg import OTG1D, OTG2D, OTGParams, Phase

__all__ = ["BACKENDS", "BackendUnavailable", "Controller", "ControllerData", "ControllerModel", "ControllerParams"]

#: The controller's backends: ``"auto"`` takes ``"native"`` when it is built, else ``"python"``.
BACKENDS = ("auto", "python", "native")

_TWO_PI = 2.0 * math.pi


class BackendUnavailable(ComanipError):
    """The requested controller backend cannot run here."""

    def __init__(self, backend: str, why: str, fix: str) -> None:
        self.backend = backend
        super().__init__(f"the {backend!r} controller backend is not available: {why}; {fix}")


def _native_backend() -> tuple[type | None, str]:
    """The native backend's class, or None and why it is not available."""
    from comanip.compiled import NATIVE_AVAILABLE

    if not NATIVE_AVAILABLE:
        return None, "comanip's compiled module is not built or does not load"
    try:
        from comanip.control.native_backend import NativeController
    except ImportError as e:
        return None, f"comanip.control.native_backend cannot be imported ({e})"
    return NativeController, ""


def _all_finite(a: np.ndarray) -> bool:
    """Every entry of the vector ``a`` is finite (tested on its Python floats: for the few entries of a measured
    state, cheaper than a numpy reduction)."""
    return all(map(math.isfinite, a.tolist()))


def _is_weight(value: object) -> bool:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return a.ndim <= 2 and a.size > 0 and bool(np.all(np.isfinite(a)))


@dataclass(frozen=True)
class ControllerParams:
    """Parameters of :class:`ControllerModel`, validated at construction (sizes against the arm in its build).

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
    Q: Weight
    R: Weight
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
            positive_number("dt", self.dt, "a control period > 0 [s], or None to take otg.dt")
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




class ControllerData:
    """The state of one controller run: its components' data and the buffers between them.

    Attributes:
        q0: the configuration of the last reset [rad] (n,).
        otg, ik, ff, schedule, guard: the components' data (``guard`` None without a guard).
        K: the gain in use (n_active × 2n).
        task_input: the generator's input; ff_out: the feedforward's output.
        joint_ref: the IK's output: the active reference [rad, rad/s, rad/s²], the previous period's until the
            IK runs (the guard looks ahead from it).
        stopped: the generator was at rest (STOP) after the previous period.
        saturation_count: the periods whose command was clipped since the last reset.
    """

    __slots__ = ("K", "ff", "ff_out", "guard", "ik", "joint_ref", "otg", "q0", "saturation_count", "schedule",
                 "state_error", "stopped", "task_input")


class ControllerModel:
    """The co-manipulation controller of one arm, ``"python"`` backend (see the module docstring).

    Build it with :meth:`build`. Its components and constants are public, read by the native backend:

    Attributes:
        arm, params: the arm and the validated :class:`ControllerParams`; dt: the control period [s].
        n, na: joints and active joints; active, passive: their indices (model order).
        q0: the configuration given to :meth:`build` [rad] (n,) (read-only).
        schedule: the :class:`GainSchedule`; ik, ff, otg: the IK, feedforward and trajectory-generator models.
        guard: the :class:`WorkspaceGuard`, or None (one active joint and nothing left out of the schedule).
        effort_limit: the active joints' effort limits [N·m] (n_active,).
        hold: per active joint, the reference's move [rad] that makes the schedule interpolate again.
        order: the control order (model indices of ``(q_active…, q_passive)``).
        state_names: names of the control-order state.
    """

    backend = "python"

    @classmethod
    def build(cls, arm: PlanarArm, params: ControllerParams, q0: Sequence[float] | None = None,
              backend: str = "auto"):
        """The controller of ``arm``.

        Args:
            arm: the arm's model.
            params: validated :class:`ControllerParams`.
            q0: initial configuration [rad]: the full ``(n,)`` configuration, or the active angles
                ``(n_active,)`` (the load then hangs still); ``None`` takes the active angles 0, clipped to the
                URDF limits, with the load hanging.
            backend: ``"python"`` (this class), ``"native"`` (compiled, built from this one) or ``"auto"``
                (native when it is built, else python).

        Raises:
            InvalidParameter: weights of the wrong size, a bad ``q0``, a prebuilt schedule that does not fit,
                an unknown backend.
            BackendUnavailable: ``backend="native"`` where the native backend is not built.
            ControllabilityError, LQRDesignError: no stabilising gain at some grid point of the schedule.
        """
        if backend not in BACKENDS:
            raise InvalidParameter("backend", backend, " or ".join(repr(b) for b in BACKENDS))
        native = None
        if backend != "python":
            native, why = _native_backend()
            if native is None and backend == "native":
                raise BackendUnavailable(
                    "native", why, "use backend='python' (scenario key controller.backend = \"python\"; comanip "
                    "simulate --backend python), or reinstall comanip with its compiled module (pip install .)",
                )
        model = cls(arm, params, q0)
        return model if native is None else native(model)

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
        self.active = np.asarray(arm.active_indices, dtype=int)
        self.passive = arm.passive_index
        self.q0 = self.initial_configuration(q0)
        self.q0.setflags(write=False)
        self.order = np.asarray(control_order(arm), dtype=int)
        self.state_names = state_names(arm)
        qa0 = self.q0[self.active]
        self.schedule = self._schedule(params, Qm, Rm, qa0)
        self.hold = self.schedule.hold_steps(params.schedule_hold)
        self.ik = make_ik(arm, qa0, self.dt, params.ik, exact=params.exact_ik)
        self.ff = Feedforward(arm, self.dt)
        self.otg = OTG1D(params.otg) if na == 1 else OTG2D(params.otg)
        self.effort_limit = np.asarray(arm.effort_limit, dtype=float)[self.active]
        # the guard: always with two or more active joints; with one, when the schedule left points out
        excluded = self.schedule if self.schedule.excluded else None
        self.guard = (WorkspaceGuard(arm, self.ik.chain, params.otg.v0, params.otg.eps_f, schedule=excluded,
                                     dim=self.otg.dim) if na > 1 or excluded is not None else None)
        for a in (self.active, self.order, self.hold, self.effort_limit):
            a.setflags(write=False)

    def _schedule(self, params: ControllerParams, Qm: np.ndarray, Rm: np.ndarray, qa0: np.ndarray) -> GainSchedule:
        n, na = self.n, self.na
        sched = params.schedule
        if isinstance(sched, GainSchedule):
            if sched.gains.shape[-2:] != (na, 2 * n) or sched.na != na:
                raise InvalidParameter("schedule", sched, f"a schedule of {na} × {2 * n} gains over {na} joints")
            if sched.discrete != params.discrete or (sched.discrete and abs(float(sched.dt) - self.dt) > 1e-12):
                kind = f"discrete (dt = {self.dt:g} s)" if params.discrete else "continuous"
                raise InvalidParameter("schedule", sched, f"a {kind} design, as params.discrete says")
            return sched
        if sched is None:
            if default_points(na) == 1:
                warnings.warn(
                    f"{na} active joints: even 3 grid points per joint would need 3**{na} = {3**na} Riccati "
                    "solves; the default schedule is the single design point at q0. Pass "
                    "schedule=ScheduleSpec(points=...) for a grid, or ScheduleSpec.single() to silence this.",
                    ComanipWarning, stacklevel=4,
                )
                sched = ScheduleSpec.single(qa0)
            else:
                sched = ScheduleSpec()
        return GainSchedule.build(self.arm, Qm, Rm, spec=sched, dt=self.dt, discrete=params.discrete, at=qa0)

    def initial_configuration(self, q0: Sequence[float] | None) -> np.ndarray:
        """The full configuration [rad] (n,) that ``q0`` describes (see :meth:`build`)."""
        arm = self.arm
        n, na = self.n, self.na
        if q0 is None:
            qa = np.array([min(max(0.0, lo), hi) if ok else 0.0  # 0, within the joint's usable range
                           for lo, hi, ok in (arm.usable_range(i) for i in arm.active_indices)])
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

    # ------------------------------------------------------------------ contract
    def create_data(self) -> ControllerData:
        """A new run's state, reset to :attr:`q0`."""
        d = ControllerData()
        qa0 = self.q0[self.active]
        d.ik = self.ik.create_data(qa0)
        d.ff = self.ff.create_data()
        d.otg = self.otg.create_data()
        d.schedule = self.schedule.create_data(self.hold)
        d.guard = self.guard.create_data() if self.guard is not None else None
        d.K = np.zeros((self.na, 2 * self.n))
        d.task_input = TaskInput(self.otg.dim)
        d.joint_ref = JointReference(self.na)
        d.ff_out = FeedforwardOutput(self.n)
        d.state_error = np.zeros(2 * self.n)
        self.reset(d)
        return d

    def create_input(self, data: ControllerData) -> CycleInput:
        """The input record of the run ``data`` (the same call on both backends: the native one's records view
        its data's storage; this backend's are plain records)."""
        return CycleInput(self.n)

    def create_output(self, data: ControllerData) -> CycleOutput:
        """The output record of the run ``data`` (see :meth:`create_input`)."""
        return CycleOutput(self.n, self.na, self.otg.dim)

    def reset(self, data: ControllerData, q0: Sequence[float] | None = None) -> None:
        """Start again at rest at ``q0`` (as in :meth:`build`; ``None``: :attr:`q0`).

        The trajectory generator restarts at STOP at the IP of ``q0`` (arc length 0 in 1-D, heading 0 in 2-D); the
        IK and the passive reference start at ``q0`` with zero velocity; the held gain is dropped.
        """
        q = self.q0.copy() if q0 is None else self.initial_configuration(q0)
        data.q0 = q
        qa = q[self.active]
        self.ik.reset(data.ik, qa)
        start = np.zeros(1) if self.otg.dim == 1 else self.arm.handle_position(q)
        self.otg.reset(data.otg, start, 0.0)
        self.ff.reset(data.ff, float(q[self.passive]))
        self.schedule.reset(data.schedule)
        if self.guard is not None:
            self.guard.reset(data.guard)
        data.joint_ref.q[:] = qa
        data.joint_ref.v[:] = 0.0
        data.joint_ref.a[:] = 0.0
        data.stopped = True
        data.saturation_count = 0

    def update(self, data: ControllerData, inp: CycleInput, out: CycleOutput) -> Status:
        """One control period (steps 1–6 of the module docstring): reads ``inp``, writes ``out``."""
        q, v, force = inp.q, inp.v, inp.force
        qa = q[self.active]
        q_finite = _all_finite(q)
        valid = q_finite and _all_finite(v) and _all_finite(force)
        # the handle's Jacobian at the measured configuration (unknown at a non-finite angle)
        J = self.ik.chain.jacobian(qa) if q_finite else np.full((2, self.na), math.nan)
        # 1. the generator's force (the signed force along the arc ⟨F, t̂⟩ in 1-D, t̂ = J / r), possibly withheld
        # by the guard
        task_in = data.task_input
        task_in.t, task_in.fresh = inp.t, inp.fresh
        if self.otg.dim == 1:
            task_in.force[0] = force @ J[:, 0] / self.ik.r
        else:
            task_in.force[:] = force
        status = Status.OK
        if self.guard is not None:
            status |= self.guard.update(data.guard, task_in.force, data.joint_ref.q, data.joint_ref.v, data.stopped)
            if status & Status.WORKSPACE_LIMITED:
                task_in.force[:] = 0.0
        status |= self.otg.update(data.otg, task_in, out.task)
        data.stopped = out.task.phase == Phase.STOP
        # 2.-3. the active reference, the passive one and U_d
        ref = data.joint_ref
        status |= self.ik.update(data.ik, out.task, ref)
        ff = data.ff_out
        self.ff.update(data.ff, ref, ff)
        out.q_ref[:] = ff.q_ref
        out.v_ref[:] = ff.v_ref
        out.u_ff[:] = ff.u
        # 4. U = U_d + K (x − x_d), the state error in control order, positions wrapped to (−π, π]
        status |= self.schedule.update(data.schedule, ref.q, data.K)
        np.subtract(q, out.q_ref, out=out.error)
        if q_finite:
            out.error -= _TWO_PI * (out.error / _TWO_PI).round()
        np.subtract(v, out.v_ref, out=out.v_error)
        if valid:
            x = data.state_error
            x[: self.n] = out.error[self.order]
            x[self.n :] = out.v_error[self.order]
            np.dot(data.K, x, out=out.u_fb)
            np.dot(force, J, out=out.operator_torque)  # (Jᵀ F)_active
        else:  # feedforward only
            out.u_fb[:] = 0.0
            out.operator_torque[:] = 0.0
            status |= Status.MEASUREMENT_INVALID
        np.add(out.u_ff, out.u_fb, out=out.u)
        # 5.-6. the motor command, compensated and clipped
        if self.params.compensate_operator:
            np.subtract(out.u, out.operator_torque, out=out.tau)
        else:
            out.tau[:] = out.u
        if self.params.saturate and (np.abs(out.tau) > self.effort_limit).any():
            np.clip(out.tau, -self.effort_limit, self.effort_limit, out=out.tau)
            status |= Status.SATURATED
            data.saturation_count += 1
        out.t = inp.t
        out.status = status
        return status


#: The name ``comanip`` exports (``from comanip import Controller``).
Controller = ControllerModel
