"""The trajectory generator along one coordinate: the arc length s of the interaction point (paper §4.3).

The input is the *signed* projection of the operator's force on the arm's tangent
(:func:`tangential_force`). A rising crossing of ``on_pos`` (``on_neg``) requests motion in the
positive (negative) sense, a falling crossing of ``off_pos`` (``off_neg``) requests immobility. A
reversal of sense only happens through STOP: the request for the opposite sense waits for the end of
the fall, and the new rise starts at the instant of standstill if that request is still on.

Position: the exact integral of the analytic speed (no Euler step); acceleration: analytic.
"""

from __future__ import annotations

import math

from comanip.cycle import TaskReference
from comanip.otg.base import OTGData, OTGModel
from comanip.otg.params import OTGParams

__all__ = ["OTG1D", "OTG1DData", "tangential_force"]


def tangential_force(fx: float, fy: float, theta: float) -> float:
    """⟨F, V_θ⟩: the force's projection on the tangent of a one-joint arm at angle θ [N].

    V_θ = (−sin θ, cos θ) is the unit tangent of the IP's circle in the direction of
    increasing θ (paper 4.3), in the coordinates of the motion plane (x to the right, y up for
    the plane's own axes, e.g. the penducobot's x–z plane). Its sign is the sense of motion.
    """
    return -fx * math.sin(theta) + fy * math.cos(theta)


class OTG1DData(OTGData):
    """Per-run state of :class:`OTG1D`; the reference (s, v, a) and what the thresholds see.

    Attributes (read-only):
        force: the filtered force the thresholds compare [N].
        sense: +1 / −1: the sense of the current or last motion.
    """

    __slots__ = ("_a", "_s", "_v")

    @property
    def force(self) -> float:
        """The filtered force the thresholds compare [N]."""
        return self._filtered[0]

    @property
    def sense(self) -> int:
        """+1 / −1: the sense of the current or last motion."""
        return self.profile.sense


class OTG1D(OTGModel):
    """Event-controlled OTG along the arc of the interaction point (one active joint).

    ``inp.force`` is ``(f,)``, the signed tangential force [N]; ``out.position``, ``out.velocity``
    and ``out.acceleration`` are ``(s,)``, ``(ṡ,)``, ``(s̈,)`` [m, m/s, m/s²], signed by the sense.
    Built from validated :class:`OTGParams` (:class:`~comanip.otg.base.OTGModel`).
    """

    dim = 1
    _data_type = OTG1DData

    def __init__(self, params: OTGParams) -> None:
        super().__init__(params)
        th = params.thresholds
        self._on_pos = th.on_pos
        self._off_pos = th.off_pos
        self._on_neg = th.on_neg
        self._off_neg = th.off_neg
        self._force_max = params.force_max

    def reset(self, data: OTG1DData, position=None, heading: float | None = None) -> None:
        """Back to STOP at ``position`` = (s0,) [m] (``None``: where the reference is now); clears faults."""
        s = data._s if position is None else self._start_position(position)[0]
        self._clear(data, s)
        data._s = s
        data._v = data._a = 0.0

    # ------------------------------------------------------------------ per model
    def _in_range(self, sample: list[float]) -> bool:
        return -self._force_max <= sample[0] <= self._force_max  # False for NaN and ±inf

    def _trigger(self, data: OTG1DData) -> int:
        y = data._filtered[0]
        request = data._request
        if request == 1:
            if y < self._off_pos:
                return -1 if y <= self._on_neg else 0
            return 1
        if request == -1:
            if y > self._off_neg:
                return 1 if y >= self._on_pos else 0
            return -1
        if y >= self._on_pos:
            return 1
        if y <= self._on_neg:
            return -1
        return 0

    def _aim(self, data: OTG1DData, request: int) -> None:
        data.profile.sense = request

    _restart = _aim

    def _resumes(self, data: OTG1DData, request: int) -> bool:
        return request == data.profile.sense  # same sense only; a reversal goes through STOP

    def _evaluate(self, data: OTG1DData, t: float) -> None:
        _, _, speed, rate, s = data.profile.state_at(t)
        sense = data.profile.sense
        data._s = s
        data._speed = speed
        data._v = sense * speed
        data._a = sense * rate

    def _write_motion(self, data: OTG1DData, out: TaskReference) -> None:
        out.position[0] = data._s
        out.velocity[0] = data._v
        out.acceleration[0] = data._a

    def _publish(self, data: OTG1DData, out: TaskReference) -> None:
        force = data._filtered[0]
        events = data._events
        for i, (t, kind, phase, previous, speed, rate, s, sense, sign, fault) in enumerate(events):
            # the record's fields in EVENT_DTYPE's order
            out.events[i] = (t, kind, phase, previous, phase.state, sense or sign, fault, speed, rate, force,
                             (s, 0.0), (sign * speed, 0.0), (sign * rate, 0.0))
        out.n_events = len(events)
