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

from comanip.otg.events import Phase

__all__ = [
    "ProfileBounds",
    "SpeedProfile",
    "profile_bounds",
    "quintic_speed",
    "smoothstep",
    "smoothstep_integral",
]

_INF = math.inf
_REST, _LIN, _RAMP = 0, 1, 2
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


class _ProfileCore:
    """State and rare-path logic of the progress profile, shared by the generators.

    Segments: ``_REST`` (z ∈ {0, 1}, w = 0), ``_LIN`` (w constant), ``_RAMP`` (switch, w linear).
    Per segment, polynomial coefficients are precomputed so that one evaluation is ~20 float
    operations: with ζ = z − z², speed = z²·z·(10V_0 − 15V_0 z + 6V_0 z²), rate = 30V_0 w ζ²,
    and in ``_LIN`` s = s_A + z⁴(2.5c − 3c z + c z²) with c = σV_0/w (``_cs``); in ``_REST``
    ``_cs`` is the signed velocity; in ``_RAMP`` ``_sp`` holds σV_0·(coefficients of ∫Q(z(u))du).
    The hot path (evaluating the current segment at t) is inlined in the generators' ``update``.
    """

    __slots__ = (
        "_V0",
        "_cs",
        "_epsf",
        "_epsr",
        "_hk",
        "_ka",
        "_phase",
        "_q30",
        "_qa",
        "_qb",
        "_qc",
        "_rterm",
        "_s0",
        "_s2",
        "_s3",
        "_sA",
        "_seg",
        "_sg",
        "_sp",
        "_t0",
        "_t1",
        "_tsw",
        "_up",
        "_w0",
        "_wf",
        "_wr",
        "_wt",
        "_z0",
    )
    _V0: float
    _cs: float
    _epsf: float
    _epsr: float
    _hk: float
    _ka: float
    _phase: Phase
    _q30: float
    _qa: float
    _qb: float
    _qc: float
    _rterm: bool
    _s0: float
    _s2: float
    _s3: float
    _sA: float
    _seg: int
    _sg: int
    _sp: tuple[float, ...]
    _t0: float
    _t1: float
    _tsw: float
    _up: bool
    _w0: float
    _wf: float
    _wr: float
    _wt: float
    _z0: float

    def _core_init(self, v0: float, eps_r: float, eps_f: float, eps_switch: float) -> None:
        self._V0 = v0
        self._epsr = eps_r
        self._epsf = eps_f
        self._wr = 1.0 / eps_r
        self._wf = 1.0 / eps_f
        self._tsw = eps_switch
        self._qa = 10.0 * v0
        self._qb = -15.0 * v0
        self._qc = 6.0 * v0
        self._q30 = 30.0 * v0
        self._core_reset(0.0, 0.0)

    def _core_reset(self, t: float, s: float) -> None:
        self._seg = _REST
        self._t0 = t
        self._t1 = _INF
        self._z0 = 0.0
        self._w0 = 0.0
        self._hk = 0.0
        self._rterm = False
        self._ka = 0.0
        self._wt = 0.0
        self._s0 = s
        self._sA = s
        self._cs = 0.0
        self._s2 = self._s3 = 0.0
        self._sp = ()
        self._sg = 1
        self._up = False
        self._phase = Phase.STOP

    # -- evaluation (reference implementation; the generators inline the same arithmetic) --
    def _core_eval(self, t: float) -> tuple[float, float, float, float, float]:
        """(z, w, speed, speed_rate, s) at t, which must lie in the current segment."""
        u = t - self._t0
        seg = self._seg
        if seg == _REST:
            z = self._z0
            return z, 0.0, self._V0 * z, 0.0, self._s0 + self._cs * u
        if seg == _LIN:
            w = self._w0
            z = self._z0 + w * u
            z = 0.0 if z < 0.0 else (1.0 if z > 1.0 else z)
            zz = z * z
            zy = z - zz
            speed = zz * z * (self._qa + z * (self._qb + self._qc * z))
            s = self._sA + zz * zz * (self._s2 + z * (self._s3 + self._cs * z))
            return z, w, speed, self._ka * zy * zy, s
        w = self._w0 + 2.0 * self._hk * u
        z = self._z0 + u * (self._w0 + self._hk * u)
        z = 0.0 if z < 0.0 else (1.0 if z > 1.0 else z)
        zz = z * z
        zy = z - zz
        acc = 0.0
        for c in reversed(self._sp):
            acc = acc * u + c
        speed = zz * z * (self._qa + z * (self._qb + self._qc * z))
        return z, w, speed, self._q30 * w * zy * zy, self._s0 + u * acc

    # -- rare path ---------------------------------------------------------------------------
    def _core_step(self) -> tuple[float, Phase, Phase] | None:
        """End the current segment at its end time ``_t1``; return (t, old, new) if the phase changed."""
        t1 = self._t1
        _, _, _, _, s = self._core_eval(t1)
        if self._seg == _RAMP and not self._rterm:
            z = self._z0 + (t1 - self._t0) * (self._w0 + self._hk * (t1 - self._t0))
            self._start_lin(t1, 0.0 if z < 0.0 else (1.0 if z > 1.0 else z), s)
            return None
        # _LIN (or a switch that reached its boundary) → _REST at the boundary
        zb = 1.0 if self._up else 0.0
        self._seg = _REST
        self._t0 = t1
        self._t1 = _INF
        self._z0 = zb
        self._w0 = 0.0
        self._s0 = s
        self._cs = self._sg * self._V0 * zb  # REST: the (signed) velocity
        old = self._phase
        self._phase = Phase.CRUISE if self._up else Phase.STOP
        return t1, old, self._phase

    def _start_lin(self, t: float, z: float, s: float) -> None:
        if self._up:
            w = self._wr
            dur = (1.0 - z) * self._epsr
        else:
            w = -self._wf
            dur = z * self._epsf
        self._seg = _LIN
        self._t0 = t
        self._t1 = t + (dur if dur > 0.0 else 0.0)
        self._z0 = z
        self._w0 = w
        self._s0 = s
        self._ka = self._q30 * w
        c = self._sg * self._V0 / w
        self._cs = c
        self._s2 = 2.5 * c
        self._s3 = -3.0 * c
        self._sA = s - c * smoothstep_integral(z)

    def _core_plan(self, t: float, up: bool) -> Phase:
        """Start a RISE (``up``) or a FALL at t from the current state; return the previous phase."""
        z, w, _, _, s = self._core_eval(t)
        old = self._phase
        self._up = up
        self._phase = Phase.RISE if up else Phase.FALL
        if up:
            wt = self._wr
            dw = wt - w
            lim = 2.0 * z / dw if dw > 0.0 else 0.0
        else:
            wt = -self._wf
            dw = w - wt
            lim = 2.0 * (1.0 - z) / dw if dw > 0.0 else 0.0
        self._wt = wt
        tau = self._tsw if self._tsw < lim else lim
        if tau > _MIN_SWITCH:
            k = (wt - w) / tau
            hk = 0.5 * k
            # does the switch reach its own boundary (z = 1 rising, z = 0 falling) before it ends?
            # distance to it: c0 + c1 u − |hk| u² (c0 ≥ 0); its positive root, in a stable form
            c0, c1 = (1.0 - z, -w) if up else (z, w)
            sq = math.sqrt(c1 * c1 + 4.0 * abs(hk) * c0)
            root = (c1 + sq) / (2.0 * abs(hk)) if c1 > 0.0 else 2.0 * c0 / (sq - c1) if sq > c1 else 0.0
            self._rterm = root < tau
            self._seg = _RAMP
            self._t0 = t
            self._t1 = t + (root if self._rterm else tau)
            self._z0 = z
            self._w0 = w
            self._hk = hk
            self._s0 = s
            sv = self._sg * self._V0
            self._sp = tuple(sv * c for c in _switch_integral(z, w, k))
        else:
            self._start_lin(t, z, s)
        return old


class SpeedProfile(_ProfileCore):
    """The speed profile alone, driven by explicit rise/fall commands (no force processing).

    Useful to study the profile and its bounds; the generators embed the same machinery.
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
        self._core_init(float(v0), float(eps_r), float(eps_f), float(sw))
        self._sg = 1 if sense >= 0 else -1

    @property
    def phase(self) -> Phase:
        """Phase after the last ``advance``/``rise``/``fall``."""
        return self._phase

    def advance(self, t: float) -> list[tuple[float, Phase, Phase]]:
        """Process the ends of transients up to t; return the phase changes (time, old, new)."""
        changes = []
        while t >= self._t1:
            ch = self._core_step()
            if ch is not None:
                changes.append(ch)
        return changes

    def rise(self, t: float) -> None:
        """Start (or resume) a RISE at t, from the current state."""
        self.advance(t)
        if self._phase in (Phase.STOP, Phase.FALL):
            self._core_plan(t, True)

    def fall(self, t: float) -> None:
        """Start a FALL at t, from the current state."""
        self.advance(t)
        if self._phase in (Phase.RISE, Phase.CRUISE):
            self._core_plan(t, False)

    def evaluate(self, t: float) -> tuple[float, float, float]:
        """(position s [m], signed velocity [m/s], signed acceleration [m/s²]) at t."""
        self.advance(t)
        _, _, speed, rate, s = self._core_eval(t)
        return s, self._sg * speed, self._sg * rate

    @property
    def progress(self) -> float:
        """Progress z ∈ [0, 1] at the start of the current segment."""
        return self._z0
