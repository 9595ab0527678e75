"""Event-controlled online trajectory generators (paper 3.3 and 4.3).

Per control cycle, ``update`` turns one force sample into the reference of the interaction
point (IP): position, velocity and acceleration (analytic, from the profile of
:mod:`comanip.otg.profile`), the phase, the motion state, the events of this cycle and a fault
flag. All state is preallocated; ``update`` does plain-float arithmetic and returns the *same*
output object every cycle (copy it with ``out.copy()`` to keep a record).

Cycle contract::

    gen = OTG1D(params, s0=0.0)              # parameters were validated in OTGParams
    for k in range(n):
        out = gen.update(k * dt, f_k)        # fresh sample f_k taken at t = k·dt
        out = gen.update(k * dt, f_k, fresh=False)   # or: no new sample this cycle (f ignored)

``t`` must not decrease. Call ``update`` once per control period ``dt``: ``t`` times the
events and the analytic profile, and drives stale-sample detection (a fault once no fresh
sample came for longer than ``stale_timeout``); the force filter and the 2-D turning advance by
``dt`` per call. With ``fresh=False`` the last fresh sample is held (zero-order hold).

One cycle, in order: (1) validate the sample (NaN/inf, range, staleness → fault); (2) filter;
(3) compare with the thresholds (rising/falling crossings, hysteresis); (4) advance the profile
to t (ends of transients at their exact times; a reversal pending at the end of a fall
restarts at the instant of standstill if the request is still on); (5) apply the new request
at t (new transient from the current speed and acceleration); (6) evaluate at t.

Faults (NaN or infinite force, ``|F| > force_max``, stale input) are latched: ``out.fault``
holds the first reason, the force is ignored, the generator falls to STOP smoothly (within
ε_f) and stays there until :meth:`reset`. The output never holds NaN.

Position: 1-D, exact integration of the analytic speed (no Euler step); 2-D, exact path length
and exact position while the direction is constant, fourth-order Hermite rule on cycles where
it turns. The acceleration is analytic in both (no numerical differentiation).

Implementation: the rare work (crossings, ends of segments, planning, events) is in ``_slow``
and friends; the per-cycle path is inlined plain-float code. OTG2D also arms a "fast" mode
after a cycle of straight motion with the request on, which the next cycles keep while the
force stays collinear (any event, turn, fault or segment end falls back to the general path).
"""

from __future__ import annotations

import math

from comanip.exceptions import InvalidParameter
from comanip.otg.events import EventKind, Fault, MotionState, OTGEvent, Phase
from comanip.otg.params import OTGParams
from comanip.otg.profile import _INF, _REST, _ProfileCore

__all__ = ["OTG1D", "OTG2D", "OTGOutput", "OTGOutput2D", "tangential_force"]

_STOP = Phase.STOP
_RISE = Phase.RISE
_CRUISE = Phase.CRUISE
_FALL = Phase.FALL
_MOTION = MotionState.MOTION
_IMMOBILITY = MotionState.IMMOBILITY
_NOEVENTS: tuple[OTGEvent, ...] = ()
_PI = math.pi
_TWO_PI = 2.0 * math.pi
_sqrt = math.sqrt
_cos = math.cos
_sin = math.sin
_atan2 = math.atan2


def tangential_force(fx: float, fy: float, theta: float) -> float:
    """⟨F, V_θ⟩: the force's projection on the tangent of a one-joint arm at angle θ [N].

    V_θ = (−sin θ, cos θ) is the unit tangent of the IP's circle in the direction of
    increasing θ (paper 4.3), in the coordinates of the motion plane (x to the right, y up for
    the plane's own axes, e.g. the penducobot's x–z plane). Its sign is the sense of motion.
    """
    return -fx * math.sin(theta) + fy * math.cos(theta)


def _fault_of(*values: float) -> Fault:
    return Fault.NONFINITE if not all(math.isfinite(v) for v in values) else Fault.OUT_OF_RANGE


class OTGOutput:
    """Output of :meth:`OTG1D.update`; the same object is updated in place every cycle.

    Attributes:
        t: Time of the cycle [s] (−inf before the first update).
        s: Reference arc length of the IP along its circle [m].
        v: Signed velocity ds/dt [m/s] (sign = sense of motion).
        a: Signed acceleration d²s/dt² [m/s²] (analytic).
        speed: |v| = V_p [m/s].
        phase: :class:`Phase`.
        state: :class:`MotionState`.
        events: Events of this cycle (a tuple, empty on most cycles).
        fault: :class:`Fault` (falsy when there is none).
        force: Filtered force used for the event detection [N].
        sense: +1 / −1: sense of the current or last motion.
    """

    __slots__ = ("a", "events", "fault", "force", "phase", "s", "sense", "speed", "state", "t", "v")

    def __init__(self, s: float = 0.0) -> None:
        self.t = 0.0
        self.s = s
        self.v = 0.0
        self.a = 0.0
        self.speed = 0.0
        self.phase = _STOP
        self.state = _IMMOBILITY
        self.events: tuple[OTGEvent, ...] = _NOEVENTS
        self.fault = Fault.NONE
        self.force = 0.0
        self.sense = 1

    def copy(self) -> OTGOutput:
        """An independent copy (the generator overwrites this object every cycle)."""
        c = OTGOutput.__new__(OTGOutput)
        for name in OTGOutput.__slots__:
            setattr(c, name, getattr(self, name))
        return c

    def __repr__(self) -> str:
        return (
            f"OTGOutput(t={self.t:.6g}, s={self.s:.6g}, v={self.v:.6g}, a={self.a:.6g}, "
            f"phase={self.phase.name}, state={self.state.name}, events={len(self.events)}, "
            f"fault={self.fault.name})"
        )


class _Generator(_ProfileCore):
    """What both generators share: parameters, filter, stale detection, faults, rare paths."""

    __slots__ = (
        "_alpha",
        "_fault",
        "_filt",
        "_live",
        "_out",
        "_params",
        "_req",
        "_stale",
        "_tfresh",
    )
    _alpha: float
    _fault: Fault
    _filt: bool
    _live: bool
    _out: OTGOutput | OTGOutput2D
    _params: OTGParams
    _req: int
    _stale: float
    _tfresh: float | None

    def _setup(self, params: OTGParams) -> None:
        if not isinstance(params, OTGParams):
            raise InvalidParameter("params", params, "must be an OTGParams(...) instance")
        self._params = params
        self._core_init(params.v0, params.eps_r, params.eps_f, params.eps_switch)
        self._stale = params.stale_timeout
        tau = params.filter_tau
        self._filt = tau > 0.0
        self._alpha = -math.expm1(-params.dt / tau) if tau > 0.0 else 1.0

    def _clear(self, s: float) -> None:
        self._core_reset(0.0, s)
        self._req = 0
        self._fault = Fault.NONE
        self._live = True
        self._tfresh = None
        self._out.t = -_INF  # the time of the last update: none yet

    @property
    def params(self) -> OTGParams:
        """The parameters (validated, immutable)."""
        return self._params

    @property
    def fault(self) -> Fault:
        """The latched fault (``Fault.NONE`` if none); cleared by ``reset``."""
        return self._fault

    def _bad_time(self, t: float) -> None:
        raise InvalidParameter(
            "t", t, f"must be finite and ≥ the previous update's t = {self._out.t!r} (call reset() to restart)"
        )

    def _is_stale(self, t: float) -> bool:
        tf = self._tfresh
        if tf is None:  # no sample yet: the timeout runs from the first cycle
            self._tfresh = tf = t
        return t - tf > self._stale

    def _latch(self, fault: Fault) -> None:
        self._fault = fault
        self._live = False
        self._out.fault = fault
        self._close()

    def _close(self) -> None:
        """After a fault no sample passes the per-cycle range test (reset() reopens it)."""
        raise NotImplementedError


class OTG1D(_Generator):
    """Event-controlled OTG along one coordinate: the arc length s of the IP (one active joint).

    The input ``f`` is the *signed* projection of the operator's force on the arm's tangent
    (:func:`tangential_force`, paper 4.3). A rising crossing of ``on_pos`` (``on_neg``)
    requests motion in the positive (negative) sense, a falling crossing of ``off_pos``
    (``off_neg``) requests immobility. A reversal of sense only happens through STOP: the
    request for the opposite sense waits for the end of the fall, and the new rise starts at
    the instant of standstill if that request is still on.

    Position: exact integration of the analytic speed profile (no Euler step).

    Args:
        params: Validated :class:`OTGParams`.
        s0: Initial arc length [m].
    """

    __slots__ = ("_fin", "_fmax", "_fmin", "_offn", "_offp", "_onn", "_onp")
    _out: OTGOutput
    _fin: float
    _fmax: float
    _fmin: float
    _offn: float
    _offp: float
    _onn: float
    _onp: float

    def __init__(self, params: OTGParams, s0: float = 0.0) -> None:
        self._setup(params)
        th = params.thresholds
        self._onp = th.on_pos
        self._offp = th.off_pos
        self._onn = th.on_neg
        self._offn = th.off_neg
        self._out = OTGOutput()
        self.reset(s0)

    @property
    def output(self) -> OTGOutput:
        """The output object that ``update`` fills."""
        return self._out

    def reset(self, s0: float | None = None) -> None:
        """Back to STOP (immobility), at ``s0`` [m] or where the reference is now; clears faults.

        The filter and the thresholds' memory are cleared as well: a force still above an on
        level at the next ``update`` is a new rising crossing.
        """
        out = self._out
        s = out.s if s0 is None else float(s0)
        if not math.isfinite(s):
            raise InvalidParameter("s0", s0, "must be a finite arc length [m]")
        self._clear(s)
        self._fin = 0.0
        self._fmax = self._params.force_max
        self._fmin = -self._params.force_max
        out.s = s
        out.v = out.a = out.speed = out.force = 0.0
        out.phase = _STOP
        out.state = _IMMOBILITY
        out.events = _NOEVENTS
        out.fault = Fault.NONE
        out.sense = 1

    def update(self, t: float, f: float, fresh: bool = True) -> OTGOutput:
        """One control cycle at time t [s] with the force sample f [N] (ignored if not ``fresh``)."""
        out = self._out
        if not out.t <= t <= 1.7976931348623157e308:  # time goes forward; refuses inf and NaN
            self._bad_time(t)
        if fresh and self._fmin <= f <= self._fmax:  # False for NaN, ±inf, out of range, and after a fault
            self._tfresh = t
            if self._filt:  # first-order filter; its state is out.force
                self._fin = f
                f = out.force + self._alpha * (f - out.force)
            out.force = f
            req = self._req
            if req == 1:  # hysteresis: one comparison on most cycles
                chg = f < self._offp
            elif req:
                chg = f > self._offn
            else:
                chg = f >= self._onp or f <= self._onn
            if chg or t >= self._t1:
                self._slow(t, Fault.NONE)
            elif out.events:
                out.events = _NOEVENTS
        else:
            self._irregular(t, f, fresh)
        # evaluate the current segment at t (same arithmetic as _ProfileCore._core_eval)
        seg = self._seg
        if seg == 1:  # _LIN: constant progress rate
            z = self._z0 + self._w0 * (t - self._t0)
            z = 0.0 if z < 0.0 else (1.0 if z > 1.0 else z)
            zz = z * z
            zy = z - zz
            out.s = self._sA + zz * zz * (self._s2 + z * (self._s3 + self._cs * z))
            a = self._ka * zy * zy
        elif seg:  # _RAMP: the rate moves linearly (switch at an event in mid-transient)
            u = t - self._t0
            z = self._z0 + u * (self._w0 + self._hk * u)
            z = 0.0 if z < 0.0 else (1.0 if z > 1.0 else z)
            zz = z * z
            zy = z - zz
            acc = 0.0
            for c in reversed(self._sp):
                acc = acc * u + c
            out.s = self._s0 + u * acc
            a = self._q30 * (self._w0 + 2.0 * self._hk * u) * zy * zy
        else:  # _REST: nothing changes at STOP; s advances at V_0 in CRUISE
            if self._z0:
                out.s = self._s0 + self._cs * (t - self._t0)
            out.t = t
            return out
        speed = zz * z * (self._qa + z * (self._qb + self._qc * z))
        out.speed = speed
        if self._sg > 0:
            out.v = speed
            out.a = a
        else:
            out.v = -speed
            out.a = -a
        out.t = t
        return out

    # ---------------------------------------------------------------- rare paths ------------ #
    def _close(self) -> None:
        self._fmax = -1.0
        self._fmin = 1.0

    def _irregular(self, t: float, f: float, fresh: bool) -> None:
        """Cycles without a valid fresh sample, and every cycle after a fault."""
        if not self._live:
            self._slow(t, Fault.NONE)
        elif fresh:
            self._slow(t, _fault_of(f))
        elif self._is_stale(t):
            self._slow(t, Fault.STALE)
        else:  # zero-order hold of the last sample
            if self._filt:
                out = self._out
                out.force += self._alpha * (self._fin - out.force)
            self._slow(t, Fault.NONE)

    def _slow(self, t: float, nfault: Fault) -> None:
        """Thresholds, ends of transients, new requests, events: everything but the evaluation."""
        out = self._out
        y = out.force
        req = self._req
        nreq = req
        if nfault or not self._live:
            nreq = 0
        elif req == 1:
            if y < self._offp:
                nreq = -1 if y <= self._onn else 0
        elif req == -1:
            if y > self._offn:
                nreq = 1 if y >= self._onp else 0
        elif y >= self._onp:
            nreq = 1
        elif y <= self._onn:
            nreq = -1
        evs: list[OTGEvent] = []
        if t >= self._t1:
            self._advance(t, req, nreq, evs)
        if nreq != req or nfault:
            self._apply(t, req, nreq, nfault, evs)
        out.events = tuple(evs) if evs else _NOEVENTS
        ph = self._phase
        out.phase = ph
        out.state = _MOTION if (ph is _RISE or ph is _CRUISE) else _IMMOBILITY
        out.sense = self._sg
        if self._seg == _REST:
            out.s = self._s0 + self._cs * (t - self._t0)
            out.v = self._cs
            out.a = 0.0
            out.speed = self._V0 * self._z0

    def _event(self, t: float, kind: EventKind, prev: Phase, sense: int = 0, fault: Fault = Fault.NONE) -> OTGEvent:
        _, _, speed, rate, s = self._core_eval(t)
        sg = self._sg
        return OTGEvent(
            t=t,
            kind=kind,
            phase=self._phase,
            previous=prev,
            speed=speed,
            speed_rate=rate,
            position=(s,),
            velocity=(sg * speed,),
            acceleration=(sg * rate,),
            force=self._out.force,
            sense=sense if sense else sg,
            fault=fault,
        )

    def _advance(self, t: float, req: int, nreq: int, evs: list[OTGEvent]) -> None:
        while t >= self._t1:
            ch = self._core_step()
            if ch is None:
                continue
            te, old, new = ch
            evs.append(self._event(te, EventKind.PHASE, old))
            if new is _STOP and req and nreq == req:
                # reversal of sense through STOP: restart at the instant of standstill
                self._sg = req
                self._core_plan(te, True)
                evs.append(self._event(te, EventKind.PHASE, _STOP))

    def _apply(self, t: float, req: int, nreq: int, nfault: Fault, evs: list[OTGEvent]) -> None:
        ph = self._phase
        if nfault:
            self._latch(nfault)
            evs.append(self._event(t, EventKind.FAULT, ph, fault=nfault))
        if req and nreq != req and not nfault:
            evs.append(self._event(t, EventKind.FALLING, ph, sense=req))
        if nreq and nreq != req:
            evs.append(self._event(t, EventKind.RISING, ph, sense=nreq))
        self._req = nreq
        if ph is _RISE or ph is _CRUISE:
            if nreq != self._sg:
                self._core_plan(t, False)
                evs.append(self._event(t, EventKind.PHASE, ph))
        elif ph is _FALL:
            if nreq == self._sg:  # FALL → RISE shortcut, same sense
                self._core_plan(t, True)
                evs.append(self._event(t, EventKind.PHASE, ph))
        elif nreq:  # STOP → RISE
            self._sg = nreq
            self._core_plan(t, True)
            evs.append(self._event(t, EventKind.PHASE, ph))


class OTGOutput2D:
    """Output of :meth:`OTG2D.update`; the same object is updated in place every cycle.

    Attributes:
        t: Time of the cycle [s] (−inf before the first update).
        x, y: Reference position of the IP in the motion plane [m].
        vx, vy: Reference velocity V_p·(cos ψ, sin ψ) [m/s].
        ax, ay: Reference acceleration (analytic: dV_p/dt along ψ plus V_p·ψ̇ across) [m/s²].
        speed: V_p [m/s].
        speed_rate: dV_p/dt [m/s²].
        s: Path length travelled [m] (exact).
        heading: Direction ψ of the velocity [rad], in (−π, π].
        turn_rate: ψ̇ [rad/s].
        phase, state, events, fault: As in :class:`OTGOutput`.
        fx, fy: Components of the filtered force used for events and direction [N].
        force: Its magnitude (a property) [N].
    """

    __slots__ = (
        "ax",
        "ay",
        "events",
        "fault",
        "fx",
        "fy",
        "heading",
        "phase",
        "s",
        "speed",
        "speed_rate",
        "state",
        "t",
        "turn_rate",
        "vx",
        "vy",
        "x",
        "y",
    )

    def __init__(self, x: float = 0.0, y: float = 0.0) -> None:
        self.t = 0.0
        self.x = x
        self.y = y
        self.vx = self.vy = self.ax = self.ay = 0.0
        self.speed = self.speed_rate = self.s = 0.0
        self.heading = self.turn_rate = 0.0
        self.phase = _STOP
        self.state = _IMMOBILITY
        self.events: tuple[OTGEvent, ...] = _NOEVENTS
        self.fault = Fault.NONE
        self.fx = self.fy = 0.0

    @property
    def force(self) -> float:
        """Magnitude of the filtered force |F| [N]."""
        return math.hypot(self.fx, self.fy)

    def copy(self) -> OTGOutput2D:
        """An independent copy (the generator overwrites this object every cycle)."""
        c = OTGOutput2D.__new__(OTGOutput2D)
        for name in OTGOutput2D.__slots__:
            setattr(c, name, getattr(self, name))
        return c

    def __repr__(self) -> str:
        return (
            f"OTGOutput2D(t={self.t:.6g}, x={self.x:.6g}, y={self.y:.6g}, vx={self.vx:.6g}, "
            f"vy={self.vy:.6g}, phase={self.phase.name}, state={self.state.name}, "
            f"events={len(self.events)}, fault={self.fault.name})"
        )


class OTG2D(_Generator):
    """Event-controlled OTG in a 2-D task space (the motion plane), paper 3.3 c.

    The thresholds apply to the magnitude |F| of the (filtered) force, with ``on_pos`` and
    ``off_pos`` (the negative levels are not used); exactly, F_x² + F_y² is compared with the
    squared levels (on: ≥ on_pos², off: < off_pos²), and F_x² + F_y² ≤ ``force_max``² is valid.
    The velocity is V_p·(cos ψ, sin ψ); the direction ψ follows the force's direction
    θ_h = atan2(F_y, F_x) with |ψ̇| ≤ Ω = ``turn_rate_max`` and |ψ̈| ≤ Ω̇ = ``turn_accel_max``,
    by Han's discrete time-optimal tracker ("fhan"), which lands on a constant θ_h exactly and
    without chattering. A sudden change of direction therefore cannot make the acceleration
    unbounded: |a| ≤ √(accel² + (V_0 Ω)²); and ψ̇ changes by at most Ω̇·dt per cycle (it resets
    to 0 at a standstill only), so |a_{k+1} − a_k| ≤ ``bounds.jerk_2d``·dt.

    - At STOP (zero speed) ψ = θ_h at once: a motion always starts along the force.
    - θ_h follows the force while |F| ≥ ``off_pos``; below (e.g. in the FALL after a release)
      the last direction is kept.
    - When, in motion, the force points more than ``reverse_angle`` away from ψ, the generator
      falls to STOP (a ``REVERSAL`` event) instead of turning at speed, and restarts along the
      force at the instant of standstill if the request is still on. A rising crossing during a
      FALL resumes the motion (FALL → RISE) only within ``reverse_angle``.
    - Position: the path length s is exact; (x, y) = anchor + (s − s_anchor)·(cos ψ, sin ψ),
      exact while ψ is constant; on cycles where ψ turns, the fourth-order Hermite rule
      Δx = h(v₀ + v₁)/2 + h²(a₀ − a₁)/12 of the analytic velocity and acceleration.

    Args:
        params: Validated :class:`OTGParams`.
        x0, y0: Initial position [m].
        heading0: Initial direction ψ [rad] (irrelevant until the first motion).
    """

    __slots__ = (
        "_c",
        "_ckp",
        "_cosrev",
        "_cru",
        "_d",
        "_d0",
        "_dir2",
        "_dt",
        "_fast",
        "_finx",
        "_finy",
        "_fmax2",
        "_kx",
        "_lin",
        "_offp2",
        "_om",
        "_omax",
        "_onp2",
        "_pend",
        "_psi",
        "_r",
        "_sn",
        "_stp",
        "_tgt",
        "_turned",
        "_xb",
        "_yb",
    )
    _out: OTGOutput2D
    _c: float
    _ckp: bool
    _cru: tuple | None
    _stp: tuple | None
    _cosrev: float
    _d: float
    _d0: float
    _dir2: float
    _dt: float
    _fast: int
    _finx: float
    _finy: float
    _fmax2: float
    _kx: bool
    _lin: tuple[float, ...]
    _offp2: float
    _om: float
    _omax: float
    _onp2: float
    _pend: list[tuple] | None
    _psi: float
    _r: float
    _sn: float
    _tgt: float
    _turned: bool
    _xb: float
    _yb: float

    def __init__(self, params: OTGParams, x0: float = 0.0, y0: float = 0.0, heading0: float = 0.0) -> None:
        self._setup(params)
        th = params.thresholds
        self._onp2 = th.on_pos * th.on_pos
        self._offp2 = th.off_pos * th.off_pos
        # |F|² from which the force's direction is used: off_pos², and never a zero force
        self._dir2 = self._offp2 if self._offp2 > 0.0 else 5e-324
        self._dt = params.dt
        self._omax = params.turn_rate_max
        self._r = params.turn_accel_max
        self._d = self._r * self._dt
        self._d0 = self._d * self._dt
        self._cosrev = math.cos(params.reverse_angle)
        self._out = OTGOutput2D()
        self.reset(x0, y0, heading0)

    @property
    def output(self) -> OTGOutput2D:
        """The output object that ``update`` fills."""
        return self._out

    def reset(self, x0: float | None = None, y0: float | None = None, heading0: float | None = None) -> None:
        """Back to STOP at (x0, y0) [m] (default: where the reference is now); clears faults."""
        out = self._out
        x = out.x if x0 is None else float(x0)
        y = out.y if y0 is None else float(y0)
        psi = out.heading if heading0 is None else float(heading0)
        for name, val in (("x0", x), ("y0", y), ("heading0", psi)):
            if not math.isfinite(val):
                raise InvalidParameter(name, val, "must be finite")
        psi = math.remainder(psi, _TWO_PI)
        self._clear(0.0)
        self._fmax2 = self._params.force_max**2
        self._finx = self._finy = 0.0
        self._pend = None
        self._psi = self._tgt = psi
        self._om = 0.0
        self._c = _cos(psi)
        self._sn = _sin(psi)
        self._turned = False
        self._fast = 0
        self._cru = None
        self._stp = None
        self._lin = (x, y, 0.0, 0.0, 0.0, 0.0)
        self._xb = x  # position = (xb, yb) + s·(cos ψ, sin ψ) while ψ is constant
        self._yb = y
        self._set_sign()
        out.x = x
        out.y = y
        out.vx = out.vy = out.ax = out.ay = 0.0
        out.speed = out.speed_rate = out.s = 0.0
        out.heading = psi
        out.turn_rate = 0.0
        out.phase = _STOP
        out.state = _IMMOBILITY
        out.events = _NOEVENTS
        out.fault = Fault.NONE
        out.fx = out.fy = 0.0

    def update(self, t: float, fx: float, fy: float, fresh: bool = True) -> OTGOutput2D:
        """One control cycle at time t [s] with the force sample (fx, fy) [N] (ignored if not ``fresh``)."""
        out = self._out
        cru = self._cru
        if cru is not None and fresh:
            # straight CRUISE, no filter, armed by the previous cycle: the same checks as the fast path below
            # (request still on, force in range and collinear, same sense), read from one tuple
            offp2, c, sn, kx, ckp, x0, y0, s0, vx, vy, v = cru
            m2 = fx * fx + fy * fy
            if offp2 <= m2 <= self._fmax2 and out.t <= t <= 1.7976931348623157e308:  # a fault closes _fmax2
                cr = c * fy - sn * fx
                if -1e-12 <= cr <= 1e-12 and ((fx if kx else fy) > 0.0) is ckp:
                    self._tfresh = t
                    out.fx = fx
                    out.fy = fy
                    if out.events:
                        out.events = _NOEVENTS
                    out.x = x0 + vx * t
                    out.y = y0 + vy * t
                    out.s = s0 + v * t
                    out.t = t
                    return out
        stp = self._stp
        if stp is not None and fresh:
            # at STOP with no request, armed by the previous cycle: a force under the on-level that leaves the
            # direction as it is changes nothing but the sample (the checks of the general path, in order)
            onp2, dir2, c, sn, kx, ckp = stp
            m2 = fx * fx + fy * fy
            if (
                m2 < onp2
                and m2 <= self._fmax2
                and out.t <= t <= 1.7976931348623157e308
                and t < self._t1
                and self._pend is None
                and (m2 < dir2 or (-1e-12 <= c * fy - sn * fx <= 1e-12 and ((fx if kx else fy) > 0.0) is ckp))
            ):
                self._tfresh = t
                out.fx = fx
                out.fy = fy
                if out.events:
                    out.events = _NOEVENTS
                out.t = t
                return out
        if not out.t <= t <= 1.7976931348623157e308:  # time goes forward; refuses inf and NaN
            self._bad_time(t)
        m2 = fx * fx + fy * fy
        if fresh and m2 <= self._fmax2:  # False for NaN, inf, out of range, and after a fault
            self._tfresh = t
            if self._filt:  # first-order filter; its state is (out.fx, out.fy)
                self._finx = fx
                self._finy = fy
                a = self._alpha
                fx = out.fx + a * (fx - out.fx)
                fy = out.fy + a * (fy - out.fy)
                m2 = fx * fx + fy * fy
            out.fx = fx
            out.fy = fy
            fast = self._fast
            if fast and m2 >= self._offp2:
                # straight motion with the request on, armed by the previous cycle (any slow path,
                # turn or stop disarms it): the request stays on; check the direction only
                c = self._c
                sn = self._sn
                cr = c * fy - sn * fx
                if -1e-12 <= cr <= 1e-12 and ((fx if self._kx else fy) > 0.0) is self._ckp:
                    if fast == 1:  # CRUISE: a REST segment has no end
                        if out.events:
                            out.events = _NOEVENTS
                        x0, y0, s0, vx, vy, v = self._lin
                        out.x = x0 + vx * t
                        out.y = y0 + vy * t
                        out.s = s0 + v * t
                        out.t = t
                        return out
                    z0, w0, t0, t1, sa, s2, s3, cs, qa, qb, qc, ka, xb, yb = self._lin
                    if t < t1:  # a _LIN segment (RISE, or a FALL with the request on)
                        if out.events:
                            out.events = _NOEVENTS
                        z = z0 + w0 * (t - t0)
                        z = 0.0 if z < 0.0 else (1.0 if z > 1.0 else z)
                        zz = z * z
                        zy = z - zz
                        s = sa + zz * zz * (s2 + z * (s3 + cs * z))
                        speed = zz * z * (qa + z * (qb + qc * z))
                        rate = ka * zy * zy
                        out.x = xb + s * c
                        out.y = yb + s * sn
                        out.s = s
                        out.vx = speed * c
                        out.vy = speed * sn
                        out.ax = rate * c
                        out.ay = rate * sn
                        out.speed = speed
                        out.speed_rate = rate
                        out.t = t
                        return out
                self._fast = 0
                self._cru = None
                self._stp = None  # the force turned or the segment ended: general path
            if (m2 < self._offp2) if self._req else (m2 >= self._onp2):
                self._slow(t, Fault.NONE)
            elif t >= self._t1:
                self._slow(t, Fault.NONE)
            elif out.events:
                out.events = _NOEVENTS
        else:
            self._irregular(t, fx, fy, fresh)
            fx = out.fx
            fy = out.fy
            m2 = fx * fx + fy * fy
        c = self._c
        sn = self._sn
        if self._phase is _STOP:
            # zero speed: the direction is free; align it with the force if it is meaningful
            if m2 >= self._dir2:
                cr = c * fy - sn * fx
                if cr > 1e-12 or cr < -1e-12 or ((fx if self._kx else fy) > 0.0) is not self._ckp:
                    self._tgt = _atan2(fy, fx)
                    self._snap()
            if not self._req and not self._filt and self._live:  # arm the STOP shortcut at the top
                self._stp = (self._onp2, self._dir2, self._c, self._sn, self._kx, self._ckp)
        else:
            om = self._om
            if m2 >= self._dir2:  # the force gives the direction
                cr = c * fy - sn * fx
                if om or cr > 1e-12 or cr < -1e-12 or ((fx if self._kx else fy) > 0.0) is not self._ckp:
                    self._tgt = _atan2(fy, fx)
                    turn = True
                    if self._phase is not _FALL and c * fx + sn * fy < self._cosrev * _sqrt(m2):
                        self._reverse(t)
                else:  # collinear, same sense: less than 1e-12 N across ψ
                    turn = False
                    self._tgt = self._psi
            else:
                turn = om != 0.0 or self._psi != self._tgt
            # speed profile at t (same arithmetic as _ProfileCore._core_eval)
            seg = self._seg
            u = t - self._t0
            if not (seg or turn or self._turned):
                # straight CRUISE: only the position moves (velocity written at the segment's start);
                # arm the fast path with position = (x0, y0, s0) + t·(vx, vy, v)
                v = self._cs
                s = self._s0 + v * u
                out.x = self._xb + s * c
                out.y = self._yb + s * sn
                out.s = s
                out.t = t
                s0 = self._s0 - v * self._t0
                self._lin = (self._xb + s0 * c, self._yb + s0 * sn, s0, v * c, v * sn, v)
                self._fast = 1
                # the shortcut at the top of update(): everything a straight cruise cycle needs, in one tuple
                self._cru = None if self._filt else (self._offp2, c, sn, self._kx, self._ckp, *self._lin)
                self._stp = None
                if self._pend is not None:
                    self._publish()
                return out
            if seg == 1:  # _LIN
                z = self._z0 + self._w0 * u
                z = 0.0 if z < 0.0 else (1.0 if z > 1.0 else z)
                zz = z * z
                zy = z - zz
                s = self._sA + zz * zz * (self._s2 + z * (self._s3 + self._cs * z))
                speed = zz * z * (self._qa + z * (self._qb + self._qc * z))
                rate = self._ka * zy * zy
            elif seg:  # _RAMP
                z = self._z0 + u * (self._w0 + self._hk * u)
                z = 0.0 if z < 0.0 else (1.0 if z > 1.0 else z)
                zz = z * z
                zy = z - zz
                acc = 0.0
                for cf in reversed(self._sp):
                    acc = acc * u + cf
                s = self._s0 + u * acc
                speed = zz * z * (self._qa + z * (self._qb + self._qc * z))
                rate = self._q30 * (self._w0 + 2.0 * self._hk * u) * zy * zy
            else:  # _REST in CRUISE
                speed = self._cs
                s = self._s0 + speed * u
                rate = 0.0
            vx = speed * c
            vy = speed * sn
            if om:
                cross = speed * om
                ax = rate * c - cross * sn
                ay = rate * sn + cross * c
            else:
                ax = rate * c
                ay = rate * sn
            if self._turned:  # ψ changed since the last sample: Hermite rule, new anchor
                h = t - out.t
                x = out.x = out.x + 0.5 * h * (out.vx + vx) + h * h * (out.ax - ax) / 12.0
                y = out.y = out.y + 0.5 * h * (out.vy + vy) + h * h * (out.ay - ay) / 12.0
                self._xb = x - s * c
                self._yb = y - s * sn
                self._turned = False
                out.heading = self._psi
                out.turn_rate = om
            else:
                out.x = self._xb + s * c
                out.y = self._yb + s * sn
            out.s = s
            out.vx = vx
            out.vy = vy
            out.ax = ax
            out.ay = ay
            out.speed = speed
            out.speed_rate = rate
            if turn:
                self._turn()
            elif seg == 1 and self._req:  # straight transient with the request on: arm the fast path
                self._lin = (
                    self._z0,
                    self._w0,
                    self._t0,
                    self._t1,
                    self._sA,
                    self._s2,
                    self._s3,
                    self._cs,
                    self._qa,
                    self._qb,
                    self._qc,
                    self._ka,
                    self._xb,
                    self._yb,
                )
                self._fast = 2
                self._cru = None
                self._stp = None
        out.t = t
        if self._pend is not None:
            self._publish()
        return out

    # ---------------------------------------------------------------- rare paths ------------ #
    def _close(self) -> None:
        self._fmax2 = -1.0

    def _irregular(self, t: float, fx: float, fy: float, fresh: bool) -> None:
        if not self._live:
            self._slow(t, Fault.NONE)
        elif fresh:
            self._slow(t, _fault_of(fx, fy))
        elif self._is_stale(t):
            self._slow(t, Fault.STALE)
        else:
            if self._filt:
                out = self._out
                a = self._alpha
                out.fx += a * (self._finx - out.fx)
                out.fy += a * (self._finy - out.fy)
            self._slow(t, Fault.NONE)

    def _snap(self) -> None:
        """At STOP (zero speed): ψ = θ_h at once, ψ̇ = 0; the position anchor moves to the stop."""
        tgt = self._tgt
        s = self._s0  # at STOP, the REST segment's path length
        x = self._xb + s * self._c
        y = self._yb + s * self._sn
        self._turned = False
        self._fast = 0
        self._cru = None
        self._stp = None
        self._psi = tgt
        self._om = 0.0
        c = self._c = _cos(tgt)
        sn = self._sn = _sin(tgt)
        self._xb = x - s * c
        self._yb = y - s * sn
        self._set_sign()
        out = self._out
        out.heading = tgt
        out.turn_rate = 0.0

    def _turn(self) -> None:
        """ψ, ψ̇ for the next sample (published by the next update).

        x1 = ψ − θ_h, x2 = ψ̇, ψ̈ = fhan(x1, x2, Ω̇, dt), then |ψ̇| ≤ Ω.
        """
        h = self._dt
        r = self._r
        d = self._d
        psi = self._psi
        om = self._om
        x1 = psi - self._tgt
        if x1 > _PI:
            x1 -= _TWO_PI
        elif x1 < -_PI:
            x1 += _TWO_PI
        y = x1 + h * om
        ay = y if y >= 0.0 else -y
        if ay > self._d0:
            a = om + 0.5 * (_sqrt(d * d + 8.0 * r * ay) - d) * (1.0 if y > 0.0 else -1.0)
        else:
            a = om + y / h
        if a > d:
            acc = -r
        elif a < -d:
            acc = r
        else:
            acc = -r * a / d
        psi += h * om
        om += h * acc
        omax = self._omax
        om = omax if om > omax else (-omax if om < -omax else om)
        if psi > _PI:
            psi -= _TWO_PI
        elif psi <= -_PI:
            psi += _TWO_PI
        e = self._tgt - psi
        if -1e-12 < e < 1e-12 and -1e-9 < om < 1e-9 and -d <= self._om <= d:
            # landed: drop the rounding residue, unless ψ̇ → 0 would change ψ̇ by more than Ω̇·dt this
            # cycle (then the residue goes on the next one)
            psi = self._tgt
            om = 0.0
        self._turned = True
        self._fast = 0
        self._cru = None
        self._stp = None
        self._psi = psi
        self._om = om
        c = self._c = _cos(psi)
        sn = self._sn = _sin(psi)
        self._set_sign()
        out = self._out
        # keep position = (xb, yb) + s·(cos ψ, sin ψ) valid for the new ψ from this sample on
        # (the next cycle uses the Hermite rule; a stop within it uses this first-order anchor)
        self._xb = out.x - out.s * c
        self._yb = out.y - out.s * sn

    def _set_sign(self) -> None:
        """For the collinearity test: the larger component of (cos ψ, sin ψ) gives the sense."""
        c = self._c
        sn = self._sn
        self._kx = abs(c) >= abs(sn)
        self._ckp = (c if self._kx else sn) > 0.0

    def _slow(self, t: float, nfault: Fault) -> None:
        self._fast = 0
        self._cru = None
        self._stp = None
        out = self._out
        fx = out.fx
        fy = out.fy
        m2 = fx * fx + fy * fy
        req = self._req
        if nfault or not self._live:
            nreq = 0
        elif req:
            nreq = 0 if m2 < self._offp2 else 1
        else:
            nreq = 1 if m2 >= self._onp2 else 0
        evs = self._pend if self._pend is not None else []
        if t >= self._t1:
            self._advance(t, req, nreq, evs)
        if nreq != req or nfault:
            self._apply(t, req, nreq, nfault, evs)
        self._pend = evs
        if self._seg == _REST:
            if self._z0 == 0.0:  # STOP: the state at rest, once
                s = self._s0
                out.x = self._xb + s * self._c
                out.y = self._yb + s * self._sn
                self._turned = False
                self._om = 0.0  # no turning at a standstill
                out.s = s
                out.vx = out.vy = out.ax = out.ay = out.speed = out.speed_rate = out.turn_rate = 0.0
            elif not self._turned:  # CRUISE: velocity for the straight fast path (a turning cycle
                # computes it in update, and its Hermite rule still needs the previous sample's)
                v = self._cs
                cross = v * self._om
                out.vx = v * self._c
                out.vy = v * self._sn
                out.ax = -cross * self._sn
                out.ay = cross * self._c
                out.speed = v
                out.speed_rate = 0.0

    def _raw(self, t: float, kind: EventKind, prev: Phase, fault: Fault = Fault.NONE) -> tuple:
        _, _, speed, rate, s = self._core_eval(t)
        return (t, kind, self._phase, prev, speed, rate, s, fault)

    def _advance(self, t: float, req: int, nreq: int, evs: list) -> None:
        while t >= self._t1:
            ch = self._core_step()
            if ch is None:
                continue
            te, old, new = ch
            evs.append(self._raw(te, EventKind.PHASE, old))
            if new is _STOP and req and nreq:  # reversal through STOP: restart along the force
                self._snap()
                self._core_plan(te, True)
                evs.append(self._raw(te, EventKind.PHASE, _STOP))

    def _apply(self, t: float, req: int, nreq: int, nfault: Fault, evs: list) -> None:
        ph = self._phase
        if nfault:
            self._latch(nfault)
            evs.append(self._raw(t, EventKind.FAULT, ph, nfault))
        elif req and not nreq:
            evs.append(self._raw(t, EventKind.FALLING, ph))
        if nreq and not req:
            evs.append(self._raw(t, EventKind.RISING, ph))
        self._req = nreq
        if ph is _RISE or ph is _CRUISE:
            if not nreq:
                self._core_plan(t, False)
                evs.append(self._raw(t, EventKind.PHASE, ph))
        elif nreq:
            out = self._out
            self._tgt = _atan2(out.fy, out.fx)
            if ph is _STOP:
                self._snap()
                self._core_plan(t, True)
                evs.append(self._raw(t, EventKind.PHASE, ph))
            elif math.cos(self._tgt - self._psi) >= self._cosrev:  # FALL → RISE within reverse_angle
                self._core_plan(t, True)
                evs.append(self._raw(t, EventKind.PHASE, ph))

    def _reverse(self, t: float) -> None:
        self._fast = 0
        self._cru = None
        self._stp = None
        evs = self._pend if self._pend is not None else []
        ph = self._phase
        evs.append(self._raw(t, EventKind.REVERSAL, ph))
        self._core_plan(t, False)
        evs.append(self._raw(t, EventKind.PHASE, ph))
        self._pend = evs

    def _publish(self) -> None:
        out = self._out
        evs = self._pend
        self._pend = None
        c = self._c
        sn = self._sn
        om = self._om
        built = []
        for te, kind, phase, prev, speed, rate, s, fault in evs or ():
            back = out.s - s  # from the cycle's final position along ψ (exact at te = t)
            cross = speed * om
            built.append(
                OTGEvent(
                    t=te,
                    kind=kind,
                    phase=phase,
                    previous=prev,
                    speed=speed,
                    speed_rate=rate,
                    position=(out.x - back * c, out.y - back * sn),
                    velocity=(speed * c, speed * sn),
                    acceleration=(rate * c - cross * sn, rate * sn + cross * c),
                    force=out.force,
                    fault=fault,
                )
            )
        out.events = tuple(built)
        ph = self._phase
        out.phase = ph
        out.state = _MOTION if (ph is _RISE or ph is _CRUISE) else _IMMOBILITY
