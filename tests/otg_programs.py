"""Force programs for the trajectory generators and the invariants every run of them must keep.

Shared by ``tests/test_otg_properties.py`` (hypothesis draws the programs, derandomised in CI) and
``benchmarks/otg_fuzz.py`` (a numpy generator draws 10⁵ of them). A program is a parameter set and a list of
segments: constant levels, noise around the thresholds, ramps, sines, sign/direction flips, rotations,
NaN/inf/out-of-range bursts and missing samples, with random rise/fall times, speeds, hysteresis, filter and
switch durations.

Every cycle is checked against the stated bounds (``OTGParams.bounds``), and the events against an
independent reference written here: the documented filter, Schmitt trigger and fault rules.
:func:`violations_1d` and :func:`violations_2d` return the names of the invariants a run broke (empty: all
kept), with the first offending value.

Draws go through a small interface (``choice``, ``floats``, ``integers``) so that the same program
distribution comes from hypothesis or from numpy: :class:`NumpyDraw` here, the hypothesis one in the test.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np

from comanip.compiled import NATIVE_AVAILABLE
from comanip.cycle import Status, TaskReference
from comanip.otg import ALLOWED_TRANSITIONS, OTG1D, OTG2D, EventKind, Fault, OTGParams, Phase, Thresholds, events_of

__all__ = [
    "INVARIANTS_1D",
    "INVARIANTS_2D",
    "MAX_CYCLES",
    "OTG_BACKENDS",
    "Draw",
    "NumpyDraw",
    "OTGRun",
    "draw_params",
    "draw_program_1d",
    "draw_program_2d",
    "draw_segments",
    "expand_direction",
    "expand_magnitude",
    "reference_trigger",
    "violations_1d",
    "violations_2d",
]

MAX_CYCLES = 1500

#: The implementations of the OTG contract the properties run on: name -> (1-D model class, 2-D model class).
OTG_BACKENDS: dict[str, tuple[type, type]] = {"python": (OTG1D, OTG2D)}
if NATIVE_AVAILABLE:
    from comanip.otg.native import NativeOTG1D, NativeOTG2D

    OTG_BACKENDS["native"] = (NativeOTG1D, NativeOTG2D)
SEGMENT_KINDS = ["level", "level", "noise", "noise", "ramp", "flip", "sine", "stale"]

#: The invariants :func:`violations_1d` checks, by name.
INVARIANTS_1D = (
    "finite", "speed_bound", "accel_bound", "sense", "speed_step", "jerk", "position", "fault_flag",
    "phase_order", "events", "starts_stops", "fault_stop",
)
#: The invariants :func:`violations_2d` checks, by name.
INVARIANTS_2D = (
    "finite", "speed_bound", "accel_bound", "turn_rate", "turn_accel", "velocity_step", "jerk", "position",
    "phase_order", "events", "starts_stops", "fault_stop", "collinear",
)


class Draw(Protocol):
    def choice(self, options: Sequence): ...
    def floats(self, lo: float, hi: float) -> float: ...
    def integers(self, lo: int, hi: int) -> int: ...  # lo ≤ x ≤ hi


class NumpyDraw:
    """Draws from a seeded ``numpy.random.Generator``."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng

    def choice(self, options: Sequence):
        return options[int(self.rng.integers(len(options)))]

    def floats(self, lo: float, hi: float) -> float:
        return float(self.rng.uniform(lo, hi))

    def integers(self, lo: int, hi: int) -> int:
        return int(self.rng.integers(lo, hi + 1))


class OTGRun:
    """One run of a generator model: its data, input and output, one ``update(t, force, fresh)`` per period.

    ``force`` is the sample (a number in 1-D, (F_x, F_y) in 2-D); after each update ``out`` is the reference,
    ``events`` this period's events (:class:`~comanip.otg.OTGEvent`), ``status`` the returned status.
    """

    def __init__(self, model, position=None, heading: float = 0.0) -> None:
        self.model = model
        self.data = model.create_data(position, heading)
        self.inp = model.create_input()
        self.out = model.create_output()
        self.events: tuple = ()
        self.status = Status.OK

    def update(self, t: float, force, fresh: bool = True) -> TaskReference:
        self.inp.t = t
        self.inp.force[:] = force
        self.inp.fresh = fresh
        self.status = self.model.update(self.data, self.inp, self.out)
        self.events = events_of(self.out)
        return self.out

    def reset(self, position=None, heading=None) -> None:
        self.model.reset(self.data, position, heading)

    @property
    def phase(self) -> Phase:
        return Phase(self.out.phase)

    @property
    def fault(self) -> Fault:
        return Fault(self.out.fault)


# --------------------------------------------------------------------------- generation
def draw_params(d: Draw) -> OTGParams:
    on_pos = d.choice([4.475, 2.0, 6.0])
    on_neg = d.choice([-4.45, -2.5, -6.0])
    hyst = d.choice([0.0, 0.3, 1.0, 1.0])
    return OTGParams(
        v0=d.floats(0.02, 0.25),
        eps_r=d.floats(0.05, 0.8),
        eps_f=d.floats(0.05, 0.8),
        dt=d.choice([1e-3, 1e-3, 2e-3]),
        thresholds=Thresholds(on_pos=on_pos, on_neg=on_neg, hysteresis=hyst),
        filter_tau=d.choice([0.0, 0.0, 0.01, 0.04]),
        stale_timeout=d.choice([None, 0.0105]),
        eps_switch=None if d.integers(0, 1) == 0 else d.floats(0.005, 0.4),
        turn_rate_max=d.choice([math.pi, 1.0, 6.0]),
        turn_accel_max=d.choice([None, 3.0, 60.0]),
        reverse_angle=d.choice([math.pi / 2, 2.5, math.pi]),
    )


def draw_segments(d: Draw, dt: float) -> list[tuple[str, int, int]]:
    n = d.integers(1, 8)
    kinds = SEGMENT_KINDS + (["bad"] if d.integers(0, 9) < 3 else [])  # faults in ~30 %
    segs = []
    for _ in range(n):
        kind = d.choice(kinds)
        hi = 5 if kind == "bad" else 15 if kind == "stale" else int(0.6 / dt)
        segs.append((kind, d.integers(1, hi), d.integers(0, 2**32 - 1)))
    return segs


def expand_magnitude(segs, th: Thresholds, dt: float) -> tuple[list[float], list[bool]]:
    """Signed force values and fresh flags of a program (values only; no OTG logic)."""
    levels = [0.0, th.on_pos, th.off_pos, th.on_neg, th.off_neg, 10.0, -10.0]
    f, fresh = [], []
    for kind, n, seed in segs:
        rng = np.random.default_rng(seed)
        if kind == "level":
            v = rng.choice(levels) + rng.choice([0.0, 0.0, 1e-3, -1e-3, rng.uniform(-3, 3)])
            vals = np.full(n, v)
        elif kind == "noise":  # noise around a threshold (±0.3 N: the default band never chatters)
            amp = rng.choice([0.3, 0.3, 1.5])
            vals = rng.choice(levels[:5]) + rng.uniform(-amp, amp, n)
        elif kind == "ramp":
            vals = np.linspace(rng.uniform(-12, 12), rng.uniform(-12, 12), n)
        elif kind == "flip":  # sign flips every m cycles
            m = int(rng.integers(1, 30))
            vals = rng.uniform(5, 12) * np.where((np.arange(n) // m) % 2 == 0, 1.0, -1.0)
        elif kind == "sine":
            vals = rng.uniform(3, 12) * np.sin(2 * np.pi * np.arange(n) * dt / rng.uniform(0.2, 3) + rng.uniform(0, 6))
        elif kind == "bad":  # NaN/inf burst or an implausible magnitude
            vals = np.full(n, rng.choice([np.nan, np.inf, -np.inf, 1e4]))
        else:  # "stale": no new sample (the value passed is ignored)
            vals = np.full(n, 99.0)
        f.extend(vals.tolist())
        fresh.extend([kind != "stale"] * n)
    return f[:MAX_CYCLES], fresh[:MAX_CYCLES]


def expand_direction(segs, n_total: int, dt: float) -> list[float]:
    ang = []
    for _, n, seed in segs:
        rng = np.random.default_rng(seed + 1)
        mode = rng.integers(0, 4)
        a0 = rng.uniform(-math.pi, math.pi)
        if mode == 0:  # constant direction
            vals = np.full(n, a0)
        elif mode == 1:  # rotation at up to 6 rad/s
            vals = a0 + rng.uniform(-6, 6) * np.arange(n) * dt
        elif mode == 2:  # direction flips by π every m cycles
            m = int(rng.integers(1, 200))
            vals = a0 + math.pi * ((np.arange(n) // m) % 2)
        else:  # jittery direction
            vals = a0 + rng.normal(0, 0.3, n)
        ang.extend(vals.tolist())
    return ang[:n_total]


def draw_program_1d(d: Draw) -> tuple[OTGParams, list[float], list[bool]]:
    p = draw_params(d)
    f, fresh = expand_magnitude(draw_segments(d, p.dt), p.thresholds, p.dt)
    return p, f, fresh


def draw_program_2d(d: Draw) -> tuple[OTGParams, list[float], list[float], list[bool], list[float]]:
    p = draw_params(d)
    segs = draw_segments(d, p.dt)
    mag, fresh = expand_magnitude(segs, p.thresholds, p.dt)
    ang = expand_direction(segs, len(mag), p.dt)
    fx = [m * math.cos(q) if math.isfinite(m) else m for m, q in zip(mag, ang, strict=True)]
    fy = [m * math.sin(q) if math.isfinite(m) else 0.0 for m, q in zip(mag, ang, strict=True)]
    return p, fx, fy, fresh, ang


# --------------------------------------------------------------------------- references
def reference_trigger(p: OTGParams, values, fresh, magnitude=None):
    """Documented semantics, independently: filter, hysteresis, faults. Returns per-cycle request
    (+1/−1/0) and the index of the first fault (or None).

    ``values`` are scalar samples (1-D) or (fx, fy) pairs (2-D, then ``magnitude`` is True).
    """
    th = p.thresholds
    alpha = -math.expm1(-p.dt / p.filter_tau) if p.filter_tau > 0 else 1.0
    y = np.zeros(2) if magnitude else 0.0
    held = y
    req, t_last, fault = 0, None, None
    out = []
    for k, (v, fr) in enumerate(zip(values, fresh, strict=True)):
        t = k * p.dt
        if fault is None:
            if t_last is None:
                t_last = t
            if fr:
                ok = (v[0] * v[0] + v[1] * v[1] <= p.force_max**2) if magnitude else (abs(v) <= p.force_max)
                if not ok:  # NaN fails too
                    fault = k
                else:
                    t_last = t
                    held = np.array(v) if magnitude else v
            elif t - t_last > p.stale_timeout:
                fault = k
        if fault is not None:
            req = 0
        else:
            if alpha == 1.0:
                y = held
            else:
                y = y + alpha * (held - y)
            if magnitude:  # |F| against the levels, compared squared (documented, no rounding tie)
                m2 = float(y[0] * y[0] + y[1] * y[1])
                req = (0 if m2 < th.off_pos**2 else 1) if req else (1 if m2 >= th.on_pos**2 else 0)
            elif req == 1:
                req = (-1 if y <= th.on_neg else 0) if y < th.off_pos else 1
            elif req == -1:
                req = (1 if y >= th.on_pos else 0) if y > th.off_neg else -1
            else:
                req = 1 if y >= th.on_pos else (-1 if y <= th.on_neg else 0)
        out.append(req)
    return np.array(out), fault


class _Violations(list):
    """The invariants broken so far, as ``"name: detail"``."""

    def check(self, name: str, ok, detail: object = "") -> None:
        if not bool(np.all(ok)):
            self.append(f"{name}: {detail}" if detail != "" else name)

    def max_excess(self, name: str, value: np.ndarray, bound: np.ndarray | float) -> None:
        """``value ≤ bound`` everywhere; the detail is the worst relative excess."""
        value = np.asarray(value, dtype=float)
        bad = value > bound
        if np.any(bad):
            b = np.broadcast_to(np.asarray(bound, dtype=float), value.shape)
            k = int(np.argmax(np.where(bad, value - b, -np.inf)))
            self.append(f"{name}: {value[k]!r} > {b[k]!r} (relative excess {value[k] / b[k] - 1.0:.3g}) at {k}")


def _phase_events(v: _Violations, events, phases) -> None:
    """Allowed order, consistent chain, and the per-cycle phase equal to the last event's."""
    last = Phase.STOP
    for e in events:
        if e.kind is EventKind.PHASE:
            if e.previous is not last or (e.previous, e.phase) not in ALLOWED_TRANSITIONS:
                v.append(f"phase_order: {e} after {last.name}")
                return
            last = e.phase
        elif e.previous is not e.phase:
            v.append(f"phase_order: {e}")
            return
    v.check("phase_order", phases[-1] is last, f"last phase {phases[-1].name}, last event {last.name}")


def _requests(v: _Violations, events, req, fault, dt, sense_of) -> None:
    """RISING/FALLING/FAULT events happen exactly at the reference's transitions."""
    exp = []
    prev = 0
    for k, r in enumerate(req):
        if fault is not None and k == fault:
            exp.append((k, "FAULT", 0))
        if r != prev:
            if prev and not (fault is not None and k == fault):
                exp.append((k, "FALLING", prev))
            if r:
                exp.append((k, "RISING", r))
        prev = r
    got = [
        (round(e.t / dt), e.kind.name, 0 if e.kind is EventKind.FAULT else sense_of(e))
        for e in events
        if e.kind in (EventKind.RISING, EventKind.FALLING, EventKind.FAULT)
    ]
    if got != exp:
        first = next((i for i, (a, b) in enumerate(zip(got, exp)) if a != b), min(len(got), len(exp)))
        v.append(f"events: got {got[first:first + 2]}, expected {exp[first:first + 2]} (event {first})")


def _starts_and_stops(v: _Violations, events, cycles, req, speed, t, p: OTGParams, sense_of) -> None:
    """No motion before an on-crossing; an uninterrupted fall stands still within eps_f.

    ``cycles[i]`` is the index of the cycle that reported ``events[i]``.
    """
    dt = p.dt
    first_on = int(np.argmax(req != 0)) if np.any(req != 0) else len(req)
    ok = bool(np.all(speed[:first_on] == 0.0))
    phase_ev = [(e, k) for e, k in zip(events, cycles, strict=True) if e.kind is EventKind.PHASE]
    for i, (e, k) in enumerate(phase_ev):
        if e.previous is Phase.STOP:  # a motion starts: the request is on (and was, if between samples)
            ok &= bool(req[k] == sense_of(e) != 0)
            if e.t < k * dt - 1e-12:
                ok &= bool(req[k - 1] == sense_of(e))
        if e.phase is Phase.FALL:
            nxt = phase_ev[i + 1][0] if i + 1 < len(phase_ev) else None
            if nxt is not None and nxt.phase is Phase.STOP:
                ok &= nxt.t <= e.t + p.eps_f * (1 + 1e-12) + 1e-12
            if nxt is None or nxt.phase is Phase.STOP:
                end = nxt.t if nxt is not None else e.t + p.eps_f
                restart = phase_ev[i + 2][0].t if i + 2 < len(phase_ev) else np.inf
                after = (t > end + 1e-12) & (t >= e.t + p.eps_f * (1 + 1e-12) + 1e-12) & (t < restart)
                ok &= bool(np.all(speed[after] == 0.0))
        if not ok:
            v.append(f"starts_stops: at {e}")
            return
    v.check("starts_stops", ok, "moving before the first on-crossing")


# --------------------------------------------------------------------------- runs
def violations_1d(p: OTGParams, f: Sequence[float], fresh: Sequence[bool], model_class=OTG1D) -> list[str]:
    """Run a 1-D model (``model_class``) on the program; the invariants it broke (see :data:`INVARIANTS_1D`)."""
    dt = p.dt
    run = OTGRun(model_class(p))
    n = len(f)
    rows = np.empty((n, 6))
    phases, events, cycles = [], [], []
    v = _Violations()
    flag_ok = True
    for k in range(n):
        o = run.update(k * dt, f[k], fresh[k])
        rows[k] = (run.data.t, o.position[0], o.velocity[0], o.acceleration[0], o.speed, run.data.sense)
        phases.append(run.phase)
        events.extend(run.events)
        cycles.extend([k] * len(run.events))
        flag_ok &= bool(o.fault) == any(e.kind is EventKind.FAULT for e in events)
        flag_ok &= bool(run.status & Status.FAULT) == bool(o.fault)
    v.check("fault_flag", flag_ok, "the fault flag differs from the FAULT events")
    t, s, vel, a, speed, sense = rows.T
    b = p.bounds
    v.check("finite", np.isfinite(rows))  # never NaN, whatever the input
    v.max_excess("speed_bound", speed, p.v0 + 1e-12)
    v.check("speed_bound", speed == np.abs(vel), "speed != |v|")
    v.max_excess("accel_bound", np.abs(a), b.accel * (1 + 1e-12))
    v.check("sense", vel * sense >= 0.0)  # the sense of a motion never changes without a stop
    if n > 1:
        v.max_excess("speed_step", np.abs(np.diff(vel)), b.accel * dt * (1 + 1e-9))
        v.max_excess("jerk", np.abs(np.diff(a)), b.jerk * dt * (1 + 1e-9) + 1e-12)  # bounded jerk
        trap = 0.5 * (vel[1:] + vel[:-1]) * dt  # exact position: trapezoid error ≤ jerk dt³/12
        v.max_excess("position", np.abs(np.diff(s) - trap), b.jerk * dt**3 / 12 + 1e-15)
    req, fault = reference_trigger(p, f, fresh)
    _phase_events(v, events, phases)
    _requests(v, events, req, fault, dt, lambda e: e.sense)
    _starts_and_stops(v, events, cycles, req, speed, t, p, lambda e: e.sense)
    if fault is not None:  # a fault: smooth stop within eps_f, then at rest
        v.check("fault_stop", speed[t >= fault * dt + p.eps_f * (1 + 1e-12) + 1e-12] == 0.0)
    return list(v)


def violations_2d(p: OTGParams, fx: Sequence[float], fy: Sequence[float], fresh: Sequence[bool],
                  ang: Sequence[float], model_class=OTG2D) -> list[str]:
    """Run a 2-D model (``model_class``) on the program; the invariants it broke (see :data:`INVARIANTS_2D`)."""
    dt = p.dt
    run = OTGRun(model_class(p))
    data = run.data
    n = len(fx)
    rows = np.empty((n, 11))
    phases, events, cycles = [], [], []
    for k in range(n):
        o = run.update(k * dt, (fx[k], fy[k]), fresh[k])
        rows[k] = (data.t, *o.position, *o.velocity, *o.acceleration, o.speed, data.heading, data.turn_rate,
                   data.path_length)
        phases.append(run.phase)
        events.extend(run.events)
        cycles.extend([k] * len(run.events))
    t, x, y, vx, vy, ax, ay, speed, psi, om, s = rows.T
    b = p.bounds
    omega, omega_dot = p.turn_rate_max, p.turn_accel_max
    v = _Violations()
    v.check("finite", np.isfinite(rows))
    v.max_excess("speed_bound", speed, p.v0 + 1e-12)
    v.check("speed_bound", np.abs(np.hypot(vx, vy) - speed) <= 1e-15, "|(vx, vy)| != speed")
    acc = np.hypot(ax, ay)
    v.max_excess("accel_bound", acc, b.accel_2d * (1 + 1e-12))
    v.max_excess("accel_bound", acc, b.accel + p.v0 * omega + 1e-12)  # tangential bound plus the turning term
    v.max_excess("turn_rate", np.abs(om), omega * (1 + 1e-12))
    if n > 1:
        # ψ̇ is continuous while moving (at a standstill the direction is free and ψ̇ resets to 0)
        stopped = np.array([ph is Phase.STOP for ph in phases])
        stop_k = {k for e, k in zip(events, cycles, strict=True) if e.phase is Phase.STOP}
        moving_pair = ~stopped[1:] & ~stopped[:-1] & ~np.isin(np.arange(1, n), list(stop_k))
        v.max_excess("turn_accel", np.abs(np.diff(om))[moving_pair], omega_dot * dt * (1 + 1e-9))
        v.max_excess("velocity_step", np.hypot(np.diff(vx), np.diff(vy)), (b.accel + p.v0 * omega) * dt * (1 + 1e-9))
        v.max_excess("jerk", np.hypot(np.diff(ax), np.diff(ay)), b.jerk_2d * dt * (1 + 1e-9) + 1e-12)
        # position integrates the velocity: within the Hermite/trapezoid difference and its error
        tol = b.jerk_2d * dt**3 / 6 + 1e-14
        v.max_excess("position", np.abs(np.diff(x) - 0.5 * (vx[1:] + vx[:-1]) * dt), tol)
        v.max_excess("position", np.abs(np.diff(y) - 0.5 * (vy[1:] + vy[:-1]) * dt), tol)
        v.max_excess("position", np.abs(np.diff(s) - 0.5 * (speed[1:] + speed[:-1]) * dt), b.jerk * dt**3 / 12 + 1e-15)
    req, fault = reference_trigger(p, list(zip(fx, fy, strict=True)), fresh, magnitude=True)
    _phase_events(v, events, phases)
    _requests(v, events, req, fault, dt, lambda e: 1)
    _starts_and_stops(v, events, cycles, req, speed, t, p, lambda e: 1)
    if fault is not None:
        v.check("fault_stop", speed[t >= fault * dt + p.eps_f * (1 + 1e-12) + 1e-12] == 0.0)
    if p.filter_tau == 0.0:
        # collinear with the force once the turning has caught up: the direction of a valid push
        # unchanged for longer than the worst-case time to turn (stop ψ̇, turn ≤ π, land)
        catch = math.ceil((4 * omega / omega_dot + 2 * math.pi / omega) / dt) + 20
        a = np.array(ang)
        mag = np.hypot(np.nan_to_num(fx), np.nan_to_num(fy))
        valid = (mag >= p.thresholds.off_pos) & np.array(fresh) & (mag > 0)
        moving = np.array([ph in (Phase.RISE, Phase.CRUISE) for ph in phases])
        for k in range(catch, n):
            if moving[k] and (fault is None or k < fault):
                w = slice(k - catch, k + 1)
                if np.all(valid[w]) and np.all(a[w] == a[k]):
                    err = math.remainder(psi[k] - math.atan2(fy[k], fx[k]), 2 * math.pi)
                    if abs(err) > 1e-9:
                        v.append(f"collinear: heading {err:.3g} rad from the force at cycle {k}")
                        break
    return list(v)
