"""The trajectory generator in the motion plane (paper §3.3 c): the speed profile along a turning direction.

The thresholds apply to the magnitude |F| of the (filtered) force, with ``on_pos`` and ``off_pos``
(the negative levels are not used); exactly, F_x² + F_y² is compared with the squared levels (on:
≥ on_pos², off: < off_pos²), and F_x² + F_y² ≤ ``force_max``² is valid. The velocity is
V_p·(cos ψ, sin ψ); the direction ψ follows the force's direction θ_h = atan2(F_y, F_x) with
|ψ̇| ≤ Ω = ``turn_rate_max`` and |ψ̈| ≤ Ω̇ = ``turn_accel_max``, by Han's discrete time-optimal
tracker ("fhan"), which lands on a constant θ_h exactly and without chattering. A sudden change of
direction therefore cannot make the acceleration unbounded: |a| ≤ √(accel² + (V_0 Ω)²); and ψ̇
changes by at most Ω̇·dt per cycle (it resets to 0 at a standstill only), so
|a_{k+1} − a_k| ≤ ``bounds.jerk_2d``·dt.

- At STOP (zero speed) ψ = θ_h at once: a motion always starts along the force.
- θ_h follows the force while |F| ≥ ``off_pos``; below (e.g. in the FALL after a release) the last
  direction is kept.
- When, in motion, the force points more than ``reverse_angle`` away from ψ, the generator falls to
  STOP (a ``REVERSAL`` event) instead of turning at speed, and restarts along the force at the instant
  of standstill if the request is still on. A rising crossing during a FALL resumes the motion
  (FALL → RISE) only within ``reverse_angle``.
- Position: the path length s is exact; (x, y) = anchor + s·(cos ψ, sin ψ), exact while ψ is
  constant; on cycles where ψ turns, the fourth-order Hermite rule Δx = h(v₀ + v₁)/2 + h²(a₀ − a₁)/12
  of the analytic velocity and acceleration, and a new anchor.
"""

from __future__ import annotations

import math

import numpy as np

from comanip.cycle import TaskReference
from comanip.otg.base import OTGData, OTGModel
from comanip.otg.events import EventKind, Phase
from comanip.otg.params import OTGParams

__all__ = ["OTG2D", "OTG2DData"]

_PI = math.pi
_TWO_PI = 2.0 * math.pi
#: A force less than this across ψ [N] is collinear with it (the direction is kept as it is).
_COLLINEAR = 1e-12


def _along(c: float, s: float, fx: float, fy: float) -> bool:
    """The force (fx, fy) points along the direction (c, s) = (cos ψ, sin ψ): collinear, same sense.

    The sense is read on the larger component of (cos ψ, sin ψ).
    """
    cross = c * fy - s * fx
    if not -_COLLINEAR <= cross <= _COLLINEAR:
        return False
    if abs(c) >= abs(s):
        return (fx > 0.0) is (c > 0.0)
    return (fy > 0.0) is (s > 0.0)


def _position(data: OTG2DData, s: float) -> tuple[float, float]:
    """(x, y) = anchor + s·(cos ψ, sin ψ): the position at path length ``s`` while ψ is constant."""
    return data._anchor_x + s * data._cos, data._anchor_y + s * data._sin


def _anchor(data: OTG2DData, x: float, y: float, s: float) -> None:
    """Move the anchor so that (x, y) = anchor + s·(cos ψ, sin ψ) holds for the current ψ."""
    data._anchor_x = x - s * data._cos
    data._anchor_y = y - s * data._sin


def _sample(data: OTG2DData, s: float, vx: float, vy: float, ax: float, ay: float, speed: float,
            rate: float) -> None:
    """Keep this sample's motion: path length ``s`` [m], velocity (vx, vy) [m/s], acceleration (ax, ay) [m/s²],
    speed V_p [m/s] and its rate dV_p/dt [m/s²]."""
    data._path_length, data._speed, data._speed_rate = s, speed, rate
    data._vx, data._vy, data._ax, data._ay = vx, vy, ax, ay


class OTG2DData(OTGData):
    """Per-run state of :class:`OTG2D`: the reference, the direction and its turning.

    Attributes (read-only):
        force_xy: the filtered force (F_x, F_y) the thresholds and the direction use [N] (2,).
        heading: the direction ψ of the velocity [rad], in (−π, π].
        turn_rate: ψ̇ [rad/s].
        path_length: the path length s travelled since the last reset [m] (exact).
        speed_rate: dV_p/dt [m/s²].
    """

    __slots__ = (
        "_anchor_x",
        "_anchor_y",
        "_ax",
        "_ay",
        "_cos",
        "_direction",
        "_direction_rate",
        "_heading",
        "_path_length",
        "_sin",
        "_speed_rate",
        "_target",
        "_turn_rate",
        "_turned",
        "_vx",
        "_vy",
        "_x",
        "_y",
    )

    @property
    def force_xy(self) -> np.ndarray:
        """The filtered force (F_x, F_y) [N] (a read-only copy)."""
        f = np.array(self._filtered)
        f.flags.writeable = False
        return f

    @property
    def heading(self) -> float:
        """The direction ψ of the velocity [rad], in (−π, π]."""
        return self._heading

    @property
    def turn_rate(self) -> float:
        """ψ̇ [rad/s]."""
        return self._turn_rate

    @property
    def path_length(self) -> float:
        """The path length travelled since the last reset [m]."""
        return self._path_length

    @property
    def speed_rate(self) -> float:
        """dV_p/dt [m/s²]."""
        return self._speed_rate


class OTG2D(OTGModel):
    """Event-controlled OTG in the motion plane (two or more active joints).

    ``inp.force`` is ``(F_x, F_y)`` [N]; ``out.position``, ``out.velocity``, ``out.acceleration`` are
    ``(x, y)`` and its derivatives [m, m/s, m/s²] (the acceleration: dV_p/dt along ψ plus V_p·ψ̇ across).
    Built from validated :class:`OTGParams` (:class:`~comanip.otg.base.OTGModel`).
    """

    dim = 2
    _data_type = OTG2DData

    def __init__(self, params: OTGParams) -> None:
        super().__init__(params)
        th = params.thresholds
        self._on2 = th.on_pos * th.on_pos
        self._off2 = th.off_pos * th.off_pos
        # |F|² from which the force's direction is used: off_pos², and never a zero force
        self._direction_min2 = self._off2 if self._off2 > 0.0 else 5e-324
        self._force_max2 = params.force_max**2
        self._dt = params.dt
        self._turn_rate_max = params.turn_rate_max
        self._turn_accel_max = params.turn_accel_max
        self._cos_reverse = math.cos(params.reverse_angle)

    def reset(self, data: OTG2DData, position=None, heading: float | None = None) -> None:
        """Back to STOP at ``position`` = (x0, y0) [m] and ``heading`` [rad] (``None``: as they are now)."""
        x, y = (data._x, data._y) if position is None else self._start_position(position)
        psi = math.remainder(data._heading if heading is None else self._start_heading(heading), _TWO_PI)
        self._clear(data, 0.0)
        data._direction = data._target = psi
        data._direction_rate = 0.0
        data._cos = math.cos(psi)
        data._sin = math.sin(psi)
        data._turned = False
        _anchor(data, x, y, 0.0)  # position = anchor + s·(cos ψ, sin ψ) while ψ is constant
        data._x, data._y = x, y
        _sample(data, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        data._heading = psi
        data._turn_rate = 0.0

    # ------------------------------------------------------------------ per model
    def _in_range(self, sample: list[float]) -> bool:
        fx, fy = sample
        return fx * fx + fy * fy <= self._force_max2  # False for NaN and inf

    def _trigger(self, data: OTG2DData) -> int:
        fx, fy = data._filtered
        m2 = fx * fx + fy * fy
        if data._request:
            return 0 if m2 < self._off2 else 1
        return 1 if m2 >= self._on2 else 0

    def _aim(self, data: OTG2DData, request: int) -> None:
        fx, fy = data._filtered
        data._target = math.atan2(fy, fx)
        self._snap(data)

    def _restart(self, data: OTG2DData, request: int) -> None:
        self._snap(data)  # along the direction the force gave during the fall

    def _resumes(self, data: OTG2DData, request: int) -> bool:
        fx, fy = data._filtered
        data._target = math.atan2(fy, fx)
        return math.cos(data._target - data._direction) >= self._cos_reverse  # within reverse_angle

    def _step_automaton(self, data: OTG2DData, t: float, fault) -> None:
        super()._step_automaton(data, t, fault)
        if data.profile.phase is Phase.STOP:  # the state at rest: no speed, no turning
            s = data.profile.s_start
            data._x, data._y = _position(data, s)
            data._turned = False
            data._direction_rate = data._turn_rate = 0.0
            _sample(data, s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def _evaluate(self, data: OTG2DData, t: float) -> None:
        fx, fy = data._filtered
        m2 = fx * fx + fy * fy
        c = data._cos
        sn = data._sin
        profile = data.profile
        if profile.phase is Phase.STOP:
            # zero speed: the direction is free; align it with the force if it is meaningful
            if m2 >= self._direction_min2 and not _along(c, sn, fx, fy):
                data._target = math.atan2(fy, fx)
                self._snap(data)
            return
        omega = data._direction_rate
        if m2 >= self._direction_min2:  # the force gives the direction
            if omega or not _along(c, sn, fx, fy):
                data._target = math.atan2(fy, fx)
                turn = True
                if profile.phase is not Phase.FALL and c * fx + sn * fy < self._cos_reverse * math.sqrt(m2):
                    self._reverse(data, t)
            else:
                turn = False
                data._target = data._direction
        else:
            turn = omega != 0.0 or data._direction != data._target
        _, _, speed, rate, s = profile.state_at(t)
        vx = speed * c
        vy = speed * sn
        if omega:
            cross = speed * omega
            ax = rate * c - cross * sn
            ay = rate * sn + cross * c
        else:
            ax = rate * c
            ay = rate * sn
        if data._turned:  # ψ changed since the last sample: Hermite rule, new anchor
            h = t - data._t
            x = data._x = data._x + 0.5 * h * (data._vx + vx) + h * h * (data._ax - ax) / 12.0
            y = data._y = data._y + 0.5 * h * (data._vy + vy) + h * h * (data._ay - ay) / 12.0
            _anchor(data, x, y, s)
            data._turned = False
            data._heading = data._direction
            data._turn_rate = omega
        else:
            data._x, data._y = _position(data, s)
        _sample(data, s, vx, vy, ax, ay, speed, rate)
        if turn:
            self._turn(data)

    def _reverse(self, data: OTG2DData, t: float) -> None:
        """In motion, the force points back: fall to STOP (and restart along it at the standstill)."""
        phase = data.profile.phase
        self._record(data, t, EventKind.REVERSAL, phase)
        data.profile.plan(t, False)
        self._record(data, t, EventKind.PHASE, phase)

    def _snap(self, data: OTG2DData) -> None:
        """At STOP (zero speed): ψ = θ_h at once, ψ̇ = 0; the position anchor moves to the stop."""
        target = data._target
        s = data.profile.s_start  # at STOP, the REST segment's path length
        x, y = _position(data, s)
        data._turned = False
        data._direction = target
        data._direction_rate = 0.0
        data._cos = math.cos(target)
        data._sin = math.sin(target)
        _anchor(data, x, y, s)
        data._heading = target
        data._turn_rate = 0.0

    def _turn(self, data: OTG2DData) -> None:
        """ψ, ψ̇ for the next sample (published by the next update).

        x1 = ψ − θ_h, x2 = ψ̇, ψ̈ = fhan(x1, x2, Ω̇, dt), then |ψ̇| ≤ Ω.
        """
        h = self._dt
        r = self._turn_accel_max
        d = r * h
        psi = data._direction
        omega = data._direction_rate
        x1 = psi - data._target
        if x1 > _PI:
            x1 -= _TWO_PI
        elif x1 < -_PI:
            x1 += _TWO_PI
        y = x1 + h * omega
        if abs(y) > d * h:
            a = omega + 0.5 * (math.sqrt(d * d + 8.0 * r * abs(y)) - d) * (1.0 if y > 0.0 else -1.0)
        else:
            a = omega + y / h
        if a > d:
            accel = -r
        elif a < -d:
            accel = r
        else:
            accel = -r * a / d
        psi += h * omega
        omega += h * accel
        omega_max = self._turn_rate_max
        omega = omega_max if omega > omega_max else (-omega_max if omega < -omega_max else omega)
        if psi > _PI:
            psi -= _TWO_PI
        elif psi <= -_PI:
            psi += _TWO_PI
        e = data._target - psi
        if -1e-12 < e < 1e-12 and -1e-9 < omega < 1e-9 and -d <= data._direction_rate <= d:
            # landed: drop the rounding residue, unless ψ̇ → 0 would change ψ̇ by more than Ω̇·dt this
            # cycle (then the residue goes on the next one)
            psi = data._target
            omega = 0.0
        data._turned = True
        data._direction = psi
        data._direction_rate = omega
        data._cos = math.cos(psi)
        data._sin = math.sin(psi)
        # keep position = anchor + s·(cos ψ, sin ψ) valid for the new ψ from this sample on
        # (the next cycle uses the Hermite rule; a stop within it uses this first-order anchor)
        _anchor(data, data._x, data._y, data._path_length)

    def _write_motion(self, data: OTG2DData, out: TaskReference) -> None:
        out.position[0] = data._x
        out.position[1] = data._y
        out.velocity[0] = data._vx
        out.velocity[1] = data._vy
        out.acceleration[0] = data._ax
        out.acceleration[1] = data._ay

    def _publish(self, data: OTG2DData, out: TaskReference) -> None:
        fx, fy = data._filtered
        force = math.hypot(fx, fy)
        c = data._cos
        sn = data._sin
        omega = data._direction_rate
        events = data._events
        for i, (t, kind, phase, previous, speed, rate, s, _, _, fault) in enumerate(events):
            back = data._path_length - s  # from the cycle's final position along ψ (exact at t = now)
            cross = speed * omega
            # the record's fields in EVENT_DTYPE's order (2-D events carry no sense)
            out.events[i] = (t, kind, phase, previous, phase.state, 0, fault, speed, rate, force,
                             (data._x - back * c, data._y - back * sn), (speed * c, speed * sn),
                             (rate * c - cross * sn, rate * sn + cross * c))
        out.n_events = len(events)
