r"""Speed profile of the OTG: the paper's quintic, made recursive with C¹ continuity.

The paper (eq. 4, Table 1) uses the minimum-jerk quintic ("smoothstep")

.. math::  Q(\sigma) = 10\sigma^3 - 15\sigma^4 + 6\sigma^5,\qquad
           V_p(t) = V_i + (V_f - V_i)\,Q\big((t - t_0)/T\big),

rising with T = ε_r from 0 to V_0 and falling with T = ε_f from V_0 to 0. Restarting that
quintic from the current speed at an event in mid-transient keeps the speed continuous but
makes the acceleration jump (Q'(0) = 0 whereas the speed was changing).

Profile used here: a progress variable
-------------------------------------
The speed is the quintic evaluated along a *progress* z ∈ [0, 1]::

    V_p(t) = V_0 · Q(z(t)),        ż = w(t),        dV_p/dt = V_0 · Q'(z) · w.

- RISE: w = W_r = 1/ε_r until z = 1 (CRUISE, w = 0).
- FALL: w = −W_f = −1/ε_f until z = 0 (STOP, w = 0).
- From rest (z = 0 or 1) the rate w switches at once: Q'(z) = Q''(z) = 0 there, so speed,
  acceleration and jerk are continuous, and the transient *is* the paper's quintic
  (rise from STOP: V_0·Q((t−t_0)/ε_r); fall from CRUISE: V_0·(1 − Q((t−t_0)/ε_f))).
- At an event in mid-transient (z strictly inside (0, 1)) the state (z, w) is kept (the
  "recursive algorithm" of 3.3 d) and w moves *linearly in time* from its current value w_e
  to the new target rate during a switch of duration

  .. math::  τ = \min\Big(ε_{sw},\; \frac{2(1 - z_e)}{Δw}\Big)\ \text{(towards FALL)},\qquad
             τ = \min\Big(ε_{sw},\; \frac{2 z_e}{Δw}\Big)\ \text{(towards RISE)},

  with Δw = |w_target − w_e| and ε_sw = ``eps_switch`` (default min(ε_r, ε_f)/2); then w stays
  at the target rate until z reaches 0 or 1. A switch that reaches its own boundary (z = 0 in a
  FALL, z = 1 in a RISE; Q' = Q'' = 0 there) ends at rest at that instant. Speed and
  acceleration are continuous at every event, the jerk is bounded (it may jump at an event).

Guarantees (V_0, ε_r, ε_f, ε_sw as above; W_r = 1/ε_r, W_f = 1/ε_f, W = max(W_r, W_f))
-------------------------------------------------------------------------------------
1. **Speed**: 0 ≤ V_p ≤ V_0. z stays in [0, 1] and Q maps [0, 1] monotonically onto [0, 1].
   (During a switch z never even reaches 0 or 1: towards FALL, z_max = z_e + w_e²/(2ρ) with
   ρ = Δw/τ ≥ Δw²/(2(1 − z_e)) and w_e ≤ Δw, so z_max ≤ 1; symmetrically towards RISE.)
2. **Acceleration**: |dV_p/dt| = V_0 |Q'(z)| |w| ≤ 1.875·V_0·W = 1.875 V_0 / min(ε_r, ε_f), since
   max Q' = Q'(1/2) = 15/8 and w always lies between −W_f and W_r (it moves linearly between
   two such values). This is the plain quintic's bound, attained by the plain transients.
3. **Fall time**: a FALL that is not interrupted reaches standstill within ε_f of its event
   (exactly ε_f from CRUISE). With ρτ = Δw, z(τ) = z_e + τ(w_e − W_f)/2, and the stop time is
   τ + ε_f z(τ) = ε_f (z_e + τΔw/2) ≤ ε_f by the choice of τ. Symmetrically an uninterrupted
   RISE reaches V_0 within ε_r.
4. **Jerk**: d²V_p/dt² = V_0 (Q''(z) w² + Q'(z) ẇ), and

   .. math::  |J| \le V_0\Big[\tfrac{10}{\sqrt3} W^2
              + \max\Big(\tfrac{15}{8}\tfrac{W_r + W_f}{ε_{sw}},\; \tfrac{40}{9} W (W_r + W_f)\Big)\Big].

   First term: max |Q''| = 10/√3. Second term, during a switch of duration ε_sw:
   Q' ≤ 15/8 and |ẇ| = Δw/ε_sw ≤ (W_r + W_f)/ε_sw. During a shorter switch towards FALL
   (ρ = Δw²/(2ζ_e), ζ = 1 − z): for constant ẇ = −ρ, ζ = ζ_e B/Δw² with
   B = Δw² − w_e² + w² ≤ max(2 W_f Δw, Δw²), so Q'(z)ρ = 30 z²ζ²ρ = 15 ζ(1 − ζ)² B
   ≤ (20/9) max(2 W_f Δw, Δw²) ≤ (40/9) W (W_r + W_f); symmetrically towards RISE.
   Between two samples |a_{k+1} − a_k| ≤ |J|·dt.

Position (arc length)
---------------------
Integrated exactly, not by Euler: at rest s grows by ±V_0(t − t_0) or not at all; at constant
rate, ∫V_0 Q(z) dt = V_0 (P(z) − P(z_0))/w with P(z) = ∫Q = 5z⁴/2 − 3z⁵ + z⁶; during a switch
z(t) is quadratic, Q(z(t)) a degree-10 polynomial whose antiderivative's coefficients are
computed once at the event. Each cycle costs a few Horner evaluations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from comanip import _copy_slots
from comanip.otg.events import Phase

__all__ = [
    "ProfileBounds",
    "ProgressProfile",
    "Segment",
    "SpeedProfile",
    "profile_bounds",
    "quintic_speed",
    "smoothstep",
    "smoothstep_integral",
]

_INF = math.inf
#: A switch shorter than this [s] is done at once: it only happens within ~1e-12 of rest,
#: where Q' ≈ 30(1 − z)² makes the resulting jump in acceleration negligible.
_MIN_SWITCH = 1e-12


def smoothstep(x: float) -> float:
    """The paper's quintic Q(x) = 10x³ − 15x⁴ + 6x⁵ (eq. 4), for x in [0, 1]."""
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def smoothstep_integral(x: float) -> float:
    """P(x) = ∫₀ˣ Q = 5x⁴/2 − 3x⁵ + x⁶."""
    x2 = x * x
    return x2 * x2 * (2.5 + x * (-3.0 + x))


def quintic_speed(t: float, t0: float, T: float, v_i: float, v_f: float) -> float:
    """Eq. (4) of the paper: V_i + (V_f − V_i) Q((t − t0)/T), held constant outside [t0, t0 + T]."""
    x = min(max((t - t0) / T, 0.0), 1.0)
    return v_i + (v_f - v_i) * smoothstep(x)


@dataclass(frozen=True)
class ProfileBounds:
    """Bounds that the generated reference satisfies (derivation in :mod:`comanip.otg.profile`).

    Attributes:
        speed: V_0 [m/s]: 0 ≤ speed ≤ V_0.
        accel: 1.875·V_0 / min(ε_r, ε_f) [m/s²]: bound on dV_p/dt (1-D: on |a|).
        jerk: Bound on d²V_p/dt² [m/s³]; also bounds |a_{k+1} − a_k| / dt in 1-D.
        accel_2d: √(accel² + (V_0 Ω)²) [m/s²]: bound on |(ax, ay)| in 2-D (tangential plus
            turning term); ≤ accel + V_0 Ω.
        jerk_2d: jerk + 2·accel·Ω + V_0 (Ω̇ + Ω²) [m/s³]: bounds |Δ(ax, ay)| / dt in 2-D.
        stop_time: ε_f [s]: an uninterrupted fall reaches standstill within it.
        rise_time: ε_r [s]: an uninterrupted rise reaches V_0 within it.
    """

    speed: float
    accel: float
    jerk: float
    accel_2d: float
    jerk_2d: float
    stop_time: float
    rise_time: float


def profile_bounds(
    v0: float, eps_r: float, eps_f: float, eps_switch: float, turn_rate: float = 0.0, turn_accel: float = 0.0
) -> ProfileBounds:
    """Bounds of the profile for these parameters (see the module docstring for the proofs)."""
    wr, wf = 1.0 / eps_r, 1.0 / eps_f
    w = max(wr, wf)
    accel = 1.875 * v0 * w
    jerk = v0 * (10.0 / math.sqrt(3.0) * w * w + max(1.875 * (wr + wf) / eps_switch, 40.0 / 9.0 * w * (wr + wf)))
    return ProfileBounds(
        speed=v0,
        accel=accel,
        jerk=jerk,
        accel_2d=math.hypot(accel, v0 * turn_rate),
        jerk_2d=jerk + 2.0 * accel * turn_rate + v0 * (turn_accel + turn_rate * turn_rate),
        stop_time=eps_f,
        rise_time=eps_r,
    )


def _pmul(p: list[float], q: list[float]) -> list[float]:
    r = [0.0] * (len(p) + len(q) - 1)
    for i, a in enumerate(p):
        for j, b in enumerate(q):
            r[i + j] += a * b
    return r


def _switch_integral(z0: float, w0: float, k: float) -> tuple[float, ...]:
    """Coefficients c with ∫₀ᵘ Q(z0 + w0 v + k v²/2) dv = u·(c0 + c1 u + … + c10 u¹⁰)."""
    z = [z0, w0, 0.5 * k]
    z2 = _pmul(z, z)
    z3 = _pmul(z2, z)
    z4 = _pmul(z3, z)
    z5 = _pmul(z4, z)
    q = [0.0] * 11
    for i, c in enumerate(z3):
        q[i] += 10.0 * c
    for i, c in enumerate(z4):
        q[i] -= 15.0 * c
    for i, c in enumerate(z5):
        q[i] += 6.0 * c
    return tuple(c / (i + 1) for i, c in enumerate(q))


class Segment(IntEnum):
    """The kind of the current piece of the progress profile."""

    #: z ∈ {0, 1}, w = 0: STOP or CRUISE.
    REST = 0
    #: w constant (±1/ε): the plain quintic.
    LINEAR = 1
    #: w moving linearly in time (a switch at an event in mid-transient).
    SWITCH = 2


class ProgressProfile:
    """The state of the progress profile of one run: the current segment and its start.

    ``state_at(t)`` evaluates the current segment (the only evaluation of the profile);
    ``end_segment()`` moves on at the segment's end time ``t_end``; ``plan(t, rising)`` starts a
    RISE or a FALL at an event from the current (z, w). With ζ = z − z²: speed = V_0 Q(z) =
    z³ (10V_0 − 15V_0 z + 6V_0 z²) and rate = 30V_0 w ζ²; the path length is, in LINEAR,
    s = s_anchor + c z⁴ (2.5 − 3z + z²) with c = σV_0/w (``scale``), in SWITCH
    s = s_start + u·(``switch_poly`` in u), and at REST s = s_start + ``velocity``·u.
    """

    __slots__ = (
        "eps_f",
        "eps_r",
        "eps_switch",
        "phase",
        "rate_coeff",
        "rising",
        "s_anchor",
        "s_start",
        "scale",
        "segment",
        "sense",
        "speed_coeffs",
        "switch_ends_at_rest",
        "switch_poly",
        "t_end",
        "t_start",
        "v0",
        "velocity",
        "w_fall",
        "w_half_slope",
        "w_rise",
        "w_start",
        "z_start",
    )

    def __init__(self, v0: float, eps_r: float, eps_f: float, eps_switch: float) -> None:
        self.v0 = v0
        self.eps_r = eps_r
        self.eps_f = eps_f
        self.w_rise = 1.0 / eps_r
        self.w_fall = 1.0 / eps_f
        self.eps_switch = eps_switch
        self.speed_coeffs = (10.0 * v0, -15.0 * v0, 6.0 * v0)
        self.rate_coeff = 30.0 * v0
        self.reset(0.0, 0.0)

    def reset(self, t: float, s: float) -> None:
        """At STOP from t, at path length s, sense +1."""
        self.segment = Segment.REST
        self.t_start = t  # start of the current segment [s]
        self.t_end = _INF  # its end [s]
        self.z_start = 0.0  # progress z at t_start
        self.w_start = 0.0  # progress rate w = dz/dt at t_start [1/s]
        self.w_half_slope = 0.0  # SWITCH: ẇ/2 [1/s²]
        self.switch_ends_at_rest = False  # SWITCH: it reaches z = 0 (FALL) or z = 1 (RISE) before it ends
        self.s_start = s  # path length at t_start [m]
        self.velocity = 0.0  # REST: the signed velocity σ V_0 z [m/s]
        self.scale = 0.0  # LINEAR: σ V_0 / w [m]
        self.s_anchor = s  # LINEAR: s − c P(z) at t_start [m]
        self.switch_poly: tuple[float, ...] = ()  # SWITCH: σ V_0 · coefficients of ∫Q(z(u)) du / u
        self.sense = 1  # σ: the sign of the velocity
        self.rising = False  # the target of the current transient is z = 1
        self.phase = Phase.STOP

    def copy(self) -> ProgressProfile:
        """An independent copy of this state."""
        return _copy_slots(self)

    def state_at(self, t: float) -> tuple[float, float, float, float, float]:
        """(z, w, speed V_p [m/s], speed rate dV_p/dt [m/s²], path length s [m]) at t in the current segment."""
        u = t - self.t_start
        segment = self.segment
        if segment is Segment.REST:
            z = self.z_start
            return z, 0.0, self.v0 * z, 0.0, self.s_start + self.velocity * u
        if segment is Segment.LINEAR:
            w = self.w_start
            z = self.z_start + w * u
        else:
            w = self.w_start + 2.0 * self.w_half_slope * u
            z = self.z_start + u * (self.w_start + self.w_half_slope * u)
        z = 0.0 if z < 0.0 else (1.0 if z > 1.0 else z)
        zz = z * z
        zeta = z - zz
        q10, q15, q6 = self.speed_coeffs
        speed = zz * z * (q10 + z * (q15 + q6 * z))
        rate = self.rate_coeff * w * zeta * zeta
        if segment is Segment.LINEAR:
            c = self.scale
            s = self.s_anchor + zz * zz * (2.5 * c + z * (-3.0 * c + c * z))
        else:
            acc = 0.0
            for coeff in reversed(self.switch_poly):
                acc = acc * u + coeff
            s = self.s_start + u * acc
        return z, w, speed, rate, s

    def end_segment(self) -> tuple[float, Phase, Phase] | None:
        """End the current segment at ``t_end``; return (t_end, old phase, new phase) if the phase changed."""
        t1 = self.t_end
        z, _, _, _, s = self.state_at(t1)
        if self.segment is Segment.SWITCH and not self.switch_ends_at_rest:
            self._start_linear(t1, z, s)  # the switch is over: constant rate to the boundary
            return None
        # LINEAR (or a switch that reached its boundary) → REST at the boundary
        z_rest = 1.0 if self.rising else 0.0
        self._start(Segment.REST, t1, _INF, z_rest, 0.0, s)
        self.velocity = self.sense * self.v0 * z_rest
        old = self.phase
        self.phase = Phase.CRUISE if self.rising else Phase.STOP
        return t1, old, self.phase

    def _start(self, segment: Segment, t: float, t_end: float, z: float, w: float, s: float) -> None:
        """Begin ``segment`` at ``t`` from progress ``z``, progress rate ``w`` and path length ``s``; it ends at
        ``t_end``. Each segment then sets its own coefficients."""
        self.segment, self.t_start, self.t_end = segment, t, t_end
        self.z_start, self.w_start, self.s_start = z, w, s

    def _start_linear(self, t: float, z: float, s: float) -> None:
        if self.rising:
            w = self.w_rise
            duration = (1.0 - z) * self.eps_r
        else:
            w = -self.w_fall
            duration = z * self.eps_f
        self._start(Segment.LINEAR, t, t + (duration if duration > 0.0 else 0.0), z, w, s)
        c = self.sense * self.v0 / w
        self.scale = c
        self.s_anchor = s - c * smoothstep_integral(z)

    def plan(self, t: float, rising: bool) -> Phase:
        """Start a RISE (``rising``) or a FALL at t from the current (z, w); return the previous phase."""
        z, w, _, _, s = self.state_at(t)
        old = self.phase
        self.rising = rising
        self.phase = Phase.RISE if rising else Phase.FALL
        if rising:
            w_target = self.w_rise
            dw = w_target - w
            limit = 2.0 * z / dw if dw > 0.0 else 0.0
        else:
            w_target = -self.w_fall
            dw = w - w_target
            limit = 2.0 * (1.0 - z) / dw if dw > 0.0 else 0.0
        tau = self.eps_switch if self.eps_switch < limit else limit
        if tau > _MIN_SWITCH:
            k = (w_target - w) / tau
            hk = 0.5 * k
            # does the switch reach its own boundary (z = 1 rising, z = 0 falling) before it ends?
            # distance to it: c0 + c1 u − |hk| u² (c0 ≥ 0); its positive root, in a stable form
            c0, c1 = (1.0 - z, -w) if rising else (z, w)
            sq = math.sqrt(c1 * c1 + 4.0 * abs(hk) * c0)
            root = (c1 + sq) / (2.0 * abs(hk)) if c1 > 0.0 else 2.0 * c0 / (sq - c1) if sq > c1 else 0.0
            self.switch_ends_at_rest = root < tau
            self._start(Segment.SWITCH, t, t + (root if self.switch_ends_at_rest else tau), z, w, s)
            self.w_half_slope = hk
            sv = self.sense * self.v0
            self.switch_poly = tuple(sv * c for c in _switch_integral(z, w, k))
        else:
            self._start_linear(t, z, s)
        return old


class SpeedProfile(ProgressProfile):
    """The speed profile alone, driven by explicit rise/fall commands (no force processing).

    Useful to study the profile and its bounds; the generators run the same :class:`ProgressProfile`.
    Times are absolute [s] and must not decrease between calls.

    Args:
        v0: Cruise speed V_0 [m/s].
        eps_r: Rise time ε_r [s].
        eps_f: Fall time ε_f [s].
        eps_switch: Longest switch of the progress rate at an event [s] (default min(ε_r, ε_f)/2).
        sense: +1 or −1: sign of the velocity (``evaluate`` returns the signed velocity).
    """

    __slots__ = ()

    def __init__(self, v0: float, eps_r: float, eps_f: float, eps_switch: float | None = None, sense: int = 1) -> None:
        sw = min(eps_r, eps_f) / 2.0 if eps_switch is None else eps_switch
        super().__init__(float(v0), float(eps_r), float(eps_f), float(sw))
        self.sense = 1 if sense >= 0 else -1

    def advance(self, t: float) -> list[tuple[float, Phase, Phase]]:
        """Process the ends of transients up to t; return the phase changes (time, old, new)."""
        changes = []
        while t >= self.t_end:
            change = self.end_segment()
            if change is not None:
                changes.append(change)
        return changes

    def rise(self, t: float) -> None:
        """Start (or resume) a RISE at t, from the current state."""
        self.advance(t)
        if self.phase in (Phase.STOP, Phase.FALL):
            self.plan(t, True)

    def fall(self, t: float) -> None:
        """Start a FALL at t, from the current state."""
        self.advance(t)
        if self.phase in (Phase.RISE, Phase.CRUISE):
            self.plan(t, False)

    def evaluate(self, t: float) -> tuple[float, float, float]:
        """(position s [m], signed velocity [m/s], signed acceleration [m/s²]) at t."""
        self.advance(t)
        _, _, speed, rate, s = self.state_at(t)
        return s, self.sense * speed, self.sense * rate

    @property
    def progress(self) -> float:
        """Progress z ∈ [0, 1] at the start of the current segment."""
        return self.z_start
