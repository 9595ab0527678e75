"""The controller's ``native`` backend: the whole control cycle in C++ (``comanip/native/controller.*``).

:class:`NativeController` takes the Python controller model (the specification: the same formulas, the same
schedule, the same geometry) and hands what it computed to the compiled cycle once; then each period is one
call of the compiled module::

    native = NativeController(python_model)
    data = native.create_data()                 # every buffer, in the compiled data
    inp, out = native.create_input(data), native.create_output(data)   # numpy views of those buffers
    inp.t, inp.q[:], inp.v[:], inp.force[:] = t, q, v, force
    status = native.update(data, inp, out)      # comanip.cycle.Status

The arrays of ``inp`` and ``out`` are views of the compiled data's own storage, so ``update`` passes no
array; an input or output that does not view ``data`` is refused (make them with ``create_input(data)`` and
``create_output(data)``). :meth:`NativeController.update_with_reference` runs everything but the trajectory
generator, given its output of the period (the equivalence tests feed it the Python generator's).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from types import SimpleNamespace
from typing import Any

import numpy as np

from comanip.compiled import NATIVE_AVAILABLE, arm_model, native_module
from comanip.control.ik import ArcIK, PlanarIK2
from comanip.control.kinematics import PlanarChain, chain_geometry
from comanip.cycle import EVENT_DTYPE, CycleInput, CycleOutput, Status, TaskReference
from comanip.exceptions import ComanipError, InvalidParameter

__all__ = ["NativeController", "NativeControllerData", "NativeUnavailable"]

#: Every union of the Status flags, by value (one look-up per period instead of an IntFlag construction).
_STATUS = tuple(Status(k) for k in range(2 * max(Status)))
#: The compiled generator's code for a time that goes backwards or is not finite (comanip/native/otg.hpp).
_INVALID_TIME = 1 << 31


class NativeUnavailable(ComanipError):
    """The compiled module is not built (comanip installed without a C++ compiler)."""

    def __init__(self) -> None:
        super().__init__(
            "the native controller needs comanip's compiled module, which this installation does not have; "
            "reinstall comanip with a C++17 compiler (pip install --force-reinstall --no-deps .) or use "
            "backend='python'"
        )


def _python_model_parts(model: Any) -> SimpleNamespace:
    """What the native cycle needs from the Python controller model (:class:`comanip.control.ControllerModel`),
    read in this one place: its public attributes and those of its IK and workspace guard."""
    guard, ik = model.guard, model.ik
    kind = "arc" if isinstance(ik, ArcIK) else "two_link" if isinstance(ik, PlanarIK2) else "redundant"
    parts = SimpleNamespace(
        arm=model.arm, params=model.params, dt=model.dt, n=model.n, na=model.na, q0=model.q0,
        schedule=model.schedule, ik=ik, ik_kind=kind, effort_limit=model.effort_limit, hold=model.hold,
        order=model.order, guard=guard is not None,
    )
    if kind == "arc":  # the IP at centre + Rot(σθ) (dx, dy), radius r
        (centre,), ip, (sign,) = chain_geometry(model.arm)
        parts.arc = (float(sign), float(ip[0] - centre[0]), float(ip[1] - centre[1]), float(ik.r))
    if guard is not None:
        parts.guard_schedule = guard.schedule is not None
        parts.guard_lo, parts.guard_hi, parts.guard_vmax = guard.lower, guard.upper, guard.max_speed
        parts.guard_look, parts.guard_v0 = guard.look_ahead, guard.v0
        # 2-D: the release test's damped least squares; 1-D: the joint speed of a push at V0
        parts.guard_lam2 = guard.lam2 if guard.dim == 2 else 0.0
        parts.guard_rate = guard.v0 / guard.chain.reach if guard.dim == 1 else math.inf
    return parts


def _otg_settings(otg_params: Any) -> dict[str, float]:
    """The generator's resolved parameters under the names of ``comanip::OTGSettings``."""
    th = otg_params.thresholds
    names = ("v0", "eps_r", "eps_f", "dt", "filter_tau", "stale_timeout", "force_max", "turn_rate_max",
             "turn_accel_max", "reverse_angle", "eps_switch")
    out = {name: float(getattr(otg_params, name)) for name in names}
    out.update(on_pos=float(th.on_pos), on_neg=float(th.on_neg), off_pos=float(th.off_pos),
               off_neg=float(th.off_neg))
    return out


def _settings(parts: SimpleNamespace) -> Any:
    """``comanip::ControllerSettings`` from the Python model's parts."""
    arm, params, ik = parts.arm, parts.params, parts.ik
    s = native_module().ControllerSettings()
    s.dt = float(parts.dt)
    s.active = [int(i) for i in arm.active_indices]
    s.passive = int(arm.passive_index)
    s.order = [int(i) for i in parts.order]
    s.damping = [float(x) for x in arm.damping]
    s.effort_limit = [float(x) for x in parts.effort_limit]
    s.compensate = bool(params.compensate_operator)
    s.saturate = bool(params.saturate)
    ikp = params.ik
    if parts.ik_kind == "arc":
        s.ik = 0
        s.arc_sign, s.arc_dx, s.arc_dy, s.arc_r = parts.arc
    else:
        chain = PlanarChain(arm)
        s.chain = list(chain.chain)
        s.sigma = [float(x) for x in chain.sigma]
        s.seg_x = [float(dx) for dx, _ in chain.segments]
        s.seg_y = [float(dy) for _, dy in chain.segments]
        s.base_x, s.base_y = chain.base
        s.reach = float(chain.reach)
        s.threshold = float(ikp.threshold)
        if parts.ik_kind == "two_link":
            # the two links from the chain's geometry, as PlanarIK2 reads them
            (ux, uy), (wx, wy) = chain.segments
            s.ik = 1
            s.L1, s.L2 = float(ik.L1), float(ik.L2)
            s.link_base_x, s.link_base_y = ik.base
            s.bu, s.bw = math.atan2(uy, ux), math.atan2(wy, wx)
            s.s1, s.s2 = (float(x) for x in chain.sigma)
            s.lam_max = float(ikp.damping) * (s.L1 + s.L2)
        else:
            s.ik = 2
            wn = float(ikp.task_frequency)
            s.sig0 = float(ikp.threshold) * s.reach
            s.lam_max = float(ikp.damping) * s.reach
            s.kp, s.kd = wn * wn, 2.0 * wn
            s.emax = float(ikp.max_task_error) * s.reach
            s.vmax_task = wn * s.emax
            s.kn = float(ikp.posture_gain)
            s.dn = 2.0 * math.sqrt(float(ikp.posture_gain))
            s.posture = [] if ikp.posture is None else [float(x) for x in ikp.posture]
    sched = parts.schedule
    s.axes = [[float(x) for x in a] for a in sched.axes]
    s.gains = np.asarray(sched.gains, dtype=float).reshape(-1).tolist()
    s.valid = [int(x) for x in np.asarray(sched.valid).reshape(-1)]
    s.hold = [float(x) for x in parts.hold]
    s.guard = parts.guard
    if parts.guard:
        s.guard_schedule = bool(parts.guard_schedule)
        for name in ("guard_lo", "guard_hi", "guard_vmax"):  # per active joint
            setattr(s, name, [float(x) for x in getattr(parts, name)])
        s.guard_look, s.guard_v0, s.guard_lam2, s.guard_rate = (
            float(parts.guard_look), float(parts.guard_v0), float(parts.guard_lam2), float(parts.guard_rate))
    return s


class NativeControllerData:
    """The compiled data of one run (every buffer and state) and numpy views of its input and output."""

    __slots__ = (
        "acceleration",
        "dim",
        "error",
        "events",
        "force",
        "native",
        "operator_torque",
        "owner",
        "position",
        "q",
        "q_ref",
        "tau",
        "u",
        "u_fb",
        "u_ff",
        "v",
        "v_error",
        "v_ref",
        "velocity",
    )

    def __init__(self, owner: NativeController, native_model: Any) -> None:
        d = native_module().ControllerData(native_model)
        self.owner = owner  # the NativeController whose model this data belongs to
        self.native = d
        self.dim = int(native_model.dim)
        # views of the compiled storage, taken once (each property access makes a new array object)
        for name in ("q", "v", "force", "tau", "u", "u_ff", "u_fb", "operator_torque", "q_ref", "v_ref", "error",
                     "v_error"):
            setattr(self, name, getattr(d, name))
        self.position = d.task_position[: self.dim]
        self.velocity = d.task_velocity[: self.dim]
        self.acceleration = d.task_acceleration[: self.dim]
        self.events = d.events.view(EVENT_DTYPE)


class NativeController:
    """The controller contract on the compiled cycle (see the module docstring).

    Args:
        python_model: the Python controller model whose schedule, geometry and settings the cycle uses.

    Raises:
        NativeUnavailable: comanip was installed without its compiled module.
    """

    def __init__(self, python_model: Any) -> None:
        if not NATIVE_AVAILABLE:
            raise NativeUnavailable()
        parts = _python_model_parts(python_model)
        #: the Python model this one compiles: its description (gains, geometry, settings) is this model's
        self.python = python_model
        self.backend = "native"
        self.params, self.schedule = parts.params, parts.schedule
        self.state_names = tuple(python_model.state_names)
        self.active, self.passive, self.order = python_model.active, python_model.passive, parts.order
        self.arm = parts.arm
        self.n, self.na = int(parts.n), int(parts.na)
        self.dim = 1 if self.na == 1 else 2
        self.dt = float(parts.dt)
        self._q0 = np.array(parts.q0, dtype=float)
        self._native = native_module().ControllerModel(arm_model(self.arm.model), _settings(parts),
                                                       _otg_settings(parts.params.otg))

    @property
    def q0(self) -> np.ndarray:
        """The default initial configuration [rad] (n,), model order."""
        return self._q0.copy()

    def create_data(self) -> NativeControllerData:
        """A new run's data, reset to rest at :attr:`q0`."""
        data = NativeControllerData(self, self._native)
        self.reset(data)
        return data

    def create_input(self, data: NativeControllerData) -> CycleInput:
        """A :class:`CycleInput` whose arrays are views of ``data``'s input."""
        inp = CycleInput(self.n)
        inp.q, inp.v, inp.force = data.q, data.v, data.force
        return inp

    def create_output(self, data: NativeControllerData) -> CycleOutput:
        """A :class:`CycleOutput` whose arrays are views of ``data``'s output."""
        out = CycleOutput(self.n, self.na, self.dim)
        for name in ("tau", "u", "u_ff", "u_fb", "operator_torque", "q_ref", "v_ref", "error", "v_error"):
            setattr(out, name, getattr(data, name))
        task = out.task
        task.position, task.velocity, task.acceleration = data.position, data.velocity, data.acceleration
        task.events = data.events
        return out

    def reset(self, data: NativeControllerData, q0: Sequence[float] | None = None) -> None:
        """Start again at rest at ``q0`` (``None``: :attr:`q0`): the generator at STOP at the handle, the IK
        and the passive reference at ``q0`` with zero velocity."""
        if data.owner is not self:
            raise InvalidParameter("data", data, "the data of this controller: make it with create_data()")
        q = self._q0.copy() if q0 is None else self.python.initial_configuration(q0)  # the Python model's rule
        handle = np.asarray(self.arm.handle_position(q), dtype=float)
        self._native.reset(data.native, q, handle)

    def _check(self, data: NativeControllerData, inp: CycleInput, out: CycleOutput) -> None:
        if data.owner is not self:
            raise InvalidParameter("data", data, "the data of this controller: make it with create_data()")
        if inp.q is not data.q or out.tau is not data.tau or out.task.events is not data.events:
            raise InvalidParameter(
                "inp/out", (type(inp).__name__, type(out).__name__),
                "the input and output of this data: make them with create_input(data) and create_output(data)",
            )

    def _finish(self, inp: CycleInput, out: CycleOutput, scalars: tuple) -> Status:
        status, speed, phase, state, fault, n_events = scalars
        if status & _INVALID_TIME:
            raise InvalidParameter("t", inp.t, "a finite time, not before the previous period's [s]")
        task = out.task
        task.speed, task.phase, task.state, task.fault, task.n_events = speed, phase, state, fault, n_events
        out.t = inp.t
        out.status = st = _STATUS[status]
        return st

    def update(self, data: NativeControllerData, inp: CycleInput, out: CycleOutput) -> Status:
        """One period: ``inp`` (views of ``data``) in, ``out`` written in place; returns the :class:`Status`."""
        if inp.q is not data.q or out.tau is not data.tau or data.owner is not self:
            self._check(data, inp, out)
        try:
            scalars = self._native.update(data.native, inp.t, inp.fresh)
        except TypeError:  # a time or flag of another type (numpy scalars): converted, on this slower path
            t, fresh = self._scalars(inp)
            scalars = self._native.update(data.native, t, fresh)
        return self._finish(inp, out, scalars)

    @staticmethod
    def _scalars(inp: CycleInput) -> tuple[float, bool]:
        try:
            return float(inp.t), bool(inp.fresh)
        except (TypeError, ValueError) as exc:
            raise InvalidParameter("inp.t/inp.fresh", (inp.t, inp.fresh), "a time [s] and True or False") from exc

    def update_with_reference(self, data: NativeControllerData, inp: CycleInput, task: TaskReference,
                              out: CycleOutput) -> Status:
        """One period given the trajectory generator's output ``task`` of this period (everything but the
        generator; the workspace guard's latch is kept as in :meth:`update`)."""
        self._check(data, inp, out)
        t, fresh = self._scalars(inp)
        scalars = self._native.update_with_reference(
            data.native, t, fresh, np.ascontiguousarray(task.position, dtype=float),
            np.ascontiguousarray(task.velocity, dtype=float), np.ascontiguousarray(task.acceleration, dtype=float),
            float(task.speed), int(task.phase), int(task.state), int(task.fault))
        status = self._finish(inp, out, scalars)
        n = int(task.n_events)
        out.task.events[:n] = task.events[:n]
        out.task.n_events = n
        return status
