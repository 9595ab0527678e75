"""What the 1-D and the 2-D trajectory generators share: the per-cycle contract and the automaton.

Both generators follow the per-cycle contract of :mod:`comanip.cycle`::

    model = OTG1D(params)                      # or OTG2D(params): immutable, validated once
    data = model.create_data(position=None)    # every per-run state (one data per run)
    inp, out = TaskInput(model.dim), TaskReference(model.dim)
    inp.t, inp.force[:], inp.fresh = t, f, True
    status = model.update(data, inp, out)      # Status.FAULT while a fault is latched, else Status.OK
    events = events_of(out)                    # this period's events as OTGEvent (rare consumers)

One cycle, in order (paper §3.3): (1) validate the sample (NaN/inf, range, staleness → fault);
(2) filter it (first order, exact discretisation); (3) compare it with the thresholds (rising and
falling crossings with hysteresis: the Schmitt trigger of each model); (4) advance the profile to t
(ends of transients at their exact times; a reversal pending at the end of a fall restarts at the
instant of standstill if the request is still on); (5) apply the new request at t (a new transient
from the current speed and acceleration, :meth:`ProgressProfile.plan`); (6) evaluate at t.

``t`` must not decrease. With ``inp.fresh = False`` the last fresh sample is held (zero-order
hold); once no fresh sample came for longer than ``stale_timeout`` that is a fault. Faults (NaN or
infinite force, a force above ``force_max``, stale input) are latched: the first reason stays in
``out.fault``, the force is ignored, the generator falls to STOP smoothly (within ε_f) and stays
there until :meth:`OTGModel.reset`. The output never holds NaN.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from comanip import _copy_slots
from comanip.cycle import MAX_EVENTS, Status, TaskInput, TaskReference
from comanip.exceptions import InvalidParameter
from comanip.otg.events import EventKind, Fault, OTGEvent, Phase
from comanip.otg.params import OTGParams
from comanip.otg.profile import ProgressProfile

__all__ = ["OTGData", "OTGModel", "events_of"]

_LARGEST_FLOAT = sys.float_info.max


def events_of(out: TaskReference) -> tuple[OTGEvent, ...]:
    """This period's events of ``out`` (records of ``EVENT_DTYPE``) as :class:`OTGEvent` objects."""
    dim = len(out.position)
    return tuple(
        OTGEvent(
            t=float(rec["t"]),
            kind=EventKind(int(rec["kind"])),
            phase=Phase(int(rec["phase"])),
            previous=Phase(int(rec["previous"])),
            speed=float(rec["speed"]),
            speed_rate=float(rec["speed_rate"]),
            position=tuple(rec["position"][:dim].tolist()),
            velocity=tuple(rec["velocity"][:dim].tolist()),
            acceleration=tuple(rec["acceleration"][:dim].tolist()),
            force=float(rec["force"]),
            sense=int(rec["sense"]),
            fault=Fault(int(rec["fault"])),
        )
        for rec in out.events[: out.n_events]
    )


class OTGData:
    """Per-run state of a generator (created by :meth:`OTGModel.create_data`; read-only from outside).

    Attributes:
        t: time of the last update [s] (−inf before the first one).
        fault: the latched :class:`Fault` (``Fault.NONE`` if none).
        phase: the profile's :class:`Phase`.
        speed: the speed V_p of the reference [m/s].
    """

    __slots__ = (
        "_events",
        "_fault",
        "_filtered",
        "_last_fresh",
        "_live",
        "_request",
        "_sample",
        "_speed",
        "_t",
        "profile",
    )

    def __init__(self, model: OTGModel) -> None:
        p = model.params
        #: The progress profile of the speed (:class:`ProgressProfile`).
        self.profile = ProgressProfile(p.v0, p.eps_r, p.eps_f, p.eps_switch)
        self._filtered = [0.0] * model.dim  # the filtered force, the one the thresholds see [N]
        self._sample = [0.0] * model.dim  # the last valid fresh sample (the filter's input while held) [N]
        self._events: list[tuple] = []  # this cycle's events, as recorded (published at the end of update)

    def copy(self) -> OTGData:
        """An independent copy of this run's state (``update`` on either leaves the other as it is)."""
        return _copy_slots(self)

    @property
    def t(self) -> float:
        """Time of the last update [s] (−inf before the first)."""
        return self._t

    @property
    def fault(self) -> Fault:
        """The latched fault (``Fault.NONE`` if none); cleared by ``reset``."""
        return self._fault

    @property
    def phase(self) -> Phase:
        """The phase of the speed profile."""
        return self.profile.phase

    @property
    def speed(self) -> float:
        """The speed V_p ≥ 0 of the reference [m/s]."""
        return self._speed


class ModelContract:
    """What every generator of the contract shares, Python or native: its validated parameters and the records
    that its ``update`` reads and writes (subclasses give ``dim`` and, if not plain, the record types)."""

    #: 1 (arc length) or 2 (the motion plane).
    dim: int
    _input_type: type[TaskInput] = TaskInput
    _output_type: type[TaskReference] = TaskReference

    def __init__(self, params: OTGParams) -> None:
        if not isinstance(params, OTGParams):
            raise InvalidParameter("params", params, "must be an OTGParams(...) instance")
        self._params = params

    @property
    def params(self) -> OTGParams:
        """The parameters (validated, immutable)."""
        return self._params

    def create_input(self) -> TaskInput:
        """An input record for :meth:`update` (on the native backend its arrays view the compiled buffers,
        which ``update`` reads without a copy)."""
        return self._input_type(self.dim)

    def create_output(self) -> TaskReference:
        """An output record for :meth:`update` (on the native backend, written without a copy)."""
        return self._output_type(self.dim)

    # what both backends accept, and how they refuse the rest
    def _start_position(self, position: object) -> list[float]:
        """The ``dim`` coordinates [m] of ``position`` that ``reset`` starts a run at.

        Raises:
            InvalidParameter: not ``dim`` finite numbers.
        """
        values = np.asarray(position, dtype=float).reshape(-1)
        if values.shape != (self.dim,) or not np.all(np.isfinite(values)):
            what = "(s0,): a finite arc length [m]" if self.dim == 1 else "(x0, y0): a finite point of the plane [m]"
            raise InvalidParameter("position", position, f"must be {what}")
        return values.tolist()

    @staticmethod
    def _start_heading(heading: object) -> float:
        """The direction ψ [rad] that ``reset`` starts a 2-D run along.

        Raises:
            InvalidParameter: not a finite angle.
        """
        psi = float(heading)  # type: ignore[arg-type]
        if not math.isfinite(psi):
            raise InvalidParameter("heading", heading, "must be a finite angle [rad]")
        return psi

    @staticmethod
    def _time_error(t: object, previous: float) -> InvalidParameter:
        """The error of an ``update`` at a time ``t`` that is not finite or goes back before ``previous``."""
        return InvalidParameter(
            "t", t, f"must be finite and ≥ the previous update's t = {previous!r} (call reset() to restart)"
        )


class OTGModel(ModelContract):
    """Base of :class:`~comanip.otg.OTG1D` and :class:`~comanip.otg.OTG2D`: parameters, filter, faults, events.

    A model is immutable after construction; every per-run state lives in its data
    (:meth:`create_data`), so that one model serves several runs. Subclasses give the dimension,
    the range test of a sample, the Schmitt trigger, what a motion does when it starts or resumes,
    the evaluation of the reference and the publication of the events.

    Args:
        params: Validated :class:`~comanip.otg.OTGParams`.
    """

    def __init__(self, params: OTGParams) -> None:
        super().__init__(params)
        tau = params.filter_tau
        self._filtering = tau > 0.0
        #: the filter's gain per period: y ← y + α (x − y), α = 1 − exp(−dt/τ) (exact for a held input)
        self._alpha = -math.expm1(-params.dt / tau) if tau > 0.0 else 1.0

    # ------------------------------------------------------------------ the contract
    #: the per-run state of this model (OTG1DData, OTG2DData)
    _data_type: type[OTGData]

    def create_data(self, position=None, heading: float = 0.0) -> OTGData:
        """A new run's state at STOP, at ``position`` ((s0,) in 1-D, (x0, y0) in 2-D; ``None``: 0), along
        ``heading`` ψ [rad] in 2-D (unused in 1-D)."""
        data = self._data_type(self)
        self.reset(data, (0.0,) * self.dim if position is None else position, heading)
        return data

    def reset(self, data: OTGData, position=None, heading: float | None = None) -> None:
        """Back to STOP at ``position`` (``None``: where the reference is now); clears faults and filters.

        A force still above an on level at the next ``update`` is a new rising crossing.
        """
        raise NotImplementedError

    def update(self, data: OTGData, inp: TaskInput, out: TaskReference) -> Status:
        """One control period: the sample ``inp`` at ``inp.t`` [s]; writes the reference into ``out``."""
        t = inp.t
        if not data._t <= t <= _LARGEST_FLOAT:  # time goes forward; refuses inf and NaN
            raise self._time_error(t, data._t)
        sample = inp.force.tolist()
        if len(sample) != self.dim or len(out.position) != self.dim:
            raise InvalidParameter(
                "(len(inp.force), len(out.position))", (len(sample), len(out.position)),
                f"must both be the model's dim = {self.dim}: pass TaskInput({self.dim}) and TaskReference({self.dim})",
            )
        data._events.clear()
        # (1) validate the sample, (2) filter it; (3)-(5) the automaton, when the trigger changes the request or
        # a transient ends (else nothing but the sample changes); a bad sample, staleness or a latched fault stop
        if inp.fresh and data._live and self._in_range(sample):
            data._last_fresh = t
            self._filter(data, sample)
            if self._trigger(data) != data._request or t >= data.profile.t_end:
                self._step_automaton(data, t, Fault.NONE)
        elif not data._live:  # after a fault: the force is ignored
            self._step_automaton(data, t, Fault.NONE)
        elif inp.fresh:
            finite = all(map(math.isfinite, sample))
            self._step_automaton(data, t, Fault.OUT_OF_RANGE if finite else Fault.NONFINITE)
        elif self._is_stale(data, t):
            self._step_automaton(data, t, Fault.STALE)
        else:  # no new sample: hold the last one
            self._filter(data, None)
            self._step_automaton(data, t, Fault.NONE)
        self._evaluate(data, t)  # (6)
        data._t = t
        self._write(data, out)
        if data._events:
            self._publish(data, out)
        else:
            out.n_events = 0
        return Status.FAULT if data._fault else Status.OK

    # ------------------------------------------------------------------ shared steps
    def _clear(self, data: OTGData, s: float) -> None:
        """The state of a new run at STOP at path length s: no request, no fault, filters at zero."""
        data.profile.reset(0.0, s)
        data._request = 0
        data._fault = Fault.NONE
        data._live = True
        data._last_fresh = None
        data._t = -math.inf
        data._speed = 0.0
        for i in range(self.dim):
            data._filtered[i] = 0.0
            data._sample[i] = 0.0
        data._events.clear()

    def _filter(self, data: OTGData, sample: list[float] | None) -> None:
        """One step of the first-order filter on a fresh sample, or on the held one (``None``)."""
        filtered = data._filtered
        if self._filtering:
            held = data._sample
            if sample is not None:
                held[:] = sample
            alpha = self._alpha
            for i in range(self.dim):
                filtered[i] = filtered[i] + alpha * (held[i] - filtered[i])
        elif sample is not None:
            filtered[:] = sample

    def _is_stale(self, data: OTGData, t: float) -> bool:
        if data._last_fresh is None:  # no sample yet: the timeout runs from the first cycle
            data._last_fresh = t
        return t - data._last_fresh > self._params.stale_timeout

    def _step_automaton(self, data: OTGData, t: float, fault: Fault) -> None:
        """Thresholds, ends of transients, new requests and their events (steps 3–5)."""
        request = data._request
        new_request = 0 if fault or not data._live else self._trigger(data)
        profile = data.profile
        while t >= profile.t_end:
            change = profile.end_segment()
            if change is None:
                continue
            t_end, old, new = change
            self._record(data, t_end, EventKind.PHASE, old)
            if new is Phase.STOP and request and new_request == request:
                # a reversal through STOP: restart at the instant of standstill
                self._restart(data, request)
                profile.plan(t_end, True)
                self._record(data, t_end, EventKind.PHASE, Phase.STOP)
        if new_request != request or fault:
            self._apply(data, t, request, new_request, fault)

    def _apply(self, data: OTGData, t: float, request: int, new_request: int, fault: Fault) -> None:
        """A new request (or a fault) at t: its events, then the transient it starts (paper Figure 3)."""
        profile = data.profile
        phase = profile.phase
        if fault:
            data._fault = fault
            data._live = False
            self._record(data, t, EventKind.FAULT, phase, fault=fault)
        elif request and new_request != request:
            self._record(data, t, EventKind.FALLING, phase, sense=request)
        if new_request and new_request != request:
            self._record(data, t, EventKind.RISING, phase, sense=new_request)
        data._request = new_request
        if phase is Phase.RISE or phase is Phase.CRUISE:
            if new_request != profile.sense:
                profile.plan(t, False)
                self._record(data, t, EventKind.PHASE, phase)
        elif phase is Phase.FALL:
            if new_request and self._resumes(data, new_request):  # FALL → RISE shortcut
                profile.plan(t, True)
                self._record(data, t, EventKind.PHASE, phase)
        elif new_request:  # STOP → RISE
            self._aim(data, new_request)
            profile.plan(t, True)
            self._record(data, t, EventKind.PHASE, phase)

    def _write(self, data: OTGData, out: TaskReference) -> None:
        """The reference of ``data`` into ``out``: the motion (per model), the speed, phase, state and fault."""
        self._write_motion(data, out)
        out.speed = data._speed
        phase = data.profile.phase
        out.phase = phase
        out.state = phase.state
        out.fault = data._fault

    def _record(self, data: OTGData, t: float, kind: EventKind, previous: Phase, sense: int = 0,
                fault: Fault = Fault.NONE) -> None:
        """Keep an event with the profile's state at t (its position and direction are added at publication)."""
        if len(data._events) < MAX_EVENTS:
            profile = data.profile
            _, _, speed, rate, s = profile.state_at(t)
            data._events.append((t, kind, profile.phase, previous, speed, rate, s, sense, profile.sense, fault))

    # ------------------------------------------------------------------ per model
    def _in_range(self, sample: list[float]) -> bool:
        """The sample is finite and within ``force_max``."""
        raise NotImplementedError

    def _trigger(self, data: OTGData) -> int:
        """The request the filtered force makes given the current one (the Schmitt trigger): +1, −1 or 0."""
        raise NotImplementedError

    def _aim(self, data: OTGData, request: int) -> None:
        """A motion starts from STOP at a rising crossing for ``request``: set its sense or direction."""
        raise NotImplementedError

    def _restart(self, data: OTGData, request: int) -> None:
        """A motion restarts at the end of a fall (a reversal through STOP): set its sense or direction."""
        raise NotImplementedError

    def _resumes(self, data: OTGData, request: int) -> bool:
        """A rising crossing during a FALL: does the motion resume (FALL → RISE)?"""
        raise NotImplementedError

    def _evaluate(self, data: OTGData, t: float) -> None:
        """The reference at t into ``data`` (step 6)."""
        raise NotImplementedError

    def _write_motion(self, data: OTGData, out: TaskReference) -> None:
        """The position, velocity and acceleration of ``data`` into ``out``."""
        raise NotImplementedError

    def _publish(self, data: OTGData, out: TaskReference) -> None:
        """This cycle's recorded events into ``out.events``; the phase, state and fault codes."""
        raise NotImplementedError
