"""OTG1D / OTG2D: contract, the paper's Figure 7 timeline, hysteresis, faults, direction.

The models are driven through ``otg_programs.OTGRun`` (one data, input and output per run).

Every expected value is computed here independently: crossing times of the sine analytically,
the paper's quintic written out with numpy, the filter's step response in closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from otg_programs import OTGRun

from comanip.cycle import Status, TaskInput, TaskReference
from comanip.exceptions import ComanipError, InvalidParameter
from comanip.otg import (
    ALLOWED_TRANSITIONS,
    OTG1D,
    OTG2D,
    EventKind,
    Fault,
    MotionState,
    OTGEvent,
    OTGParams,
    Phase,
    Thresholds,
    events_of,
    tangential_force,
)

DT = 1e-3
ON_POS, ON_NEG = 4.475, -4.45  # the paper's thresholds (4.5)


def quintic(tau):
    tau = np.clip(tau, 0.0, 1.0)
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def run1(gen, forces, t0=0.0, fresh=None):
    """Drive ``gen`` (a model or an :class:`OTGRun`) with the forces; rows (t, s, v, a, speed) and the events."""
    run = gen if isinstance(gen, OTGRun) else OTGRun(gen)
    rows, events = [], []
    for k, f in enumerate(forces):
        out = run.update(t0 + k * DT, f, True if fresh is None else fresh[k])
        rows.append((run.data.t, out.position[0], out.velocity[0], out.acceleration[0], out.speed))
        events.extend(run.events)
    return np.array(rows), events


# --------------------------------------------------------------------------- parameters
@pytest.mark.parametrize(
    ("kwargs", "name", "fragment"),
    [
        ({"eps_r": 0.0}, "eps_r", "> 0 s"),
        ({"eps_f": -1.0}, "eps_f", "> 0 s"),
        ({"v0": 0.0}, "v0", "> 0 m/s"),
        ({"v0": 0.3}, "v0", "raise v_max explicitly"),
        ({"dt": 0.0}, "dt", "> 0 s"),
        ({"dt": 0.5}, "dt", "min(eps_r, eps_f)"),
        ({"filter_tau": -0.1}, "filter_tau", "≥ 0 s"),
        ({"stale_timeout": 1e-4}, "stale_timeout", "≥ dt"),
        ({"force_max": 4.0}, "force_max", "largest on level"),
        ({"turn_rate_max": 0.0}, "turn_rate_max", "> 0"),
        ({"turn_accel_max": -1.0}, "turn_accel_max", "> 0"),
        ({"reverse_angle": 4.0}, "reverse_angle", "(0, π]"),
        ({"eps_switch": 0.0}, "eps_switch", "> 0"),
        ({"v0": float("nan")}, "v0", "finite"),
        ({"thresholds": 4.0}, "thresholds", "Thresholds("),
    ],
)
def test_invalid_parameters_are_refused_with_the_fix(kwargs, name, fragment):
    with pytest.raises(InvalidParameter) as exc:
        OTGParams(**kwargs)
    assert exc.value.name == name
    assert fragment in str(exc.value)
    assert isinstance(exc.value, ComanipError) and isinstance(exc.value, ValueError)


def test_v0_above_iso_speed_names_the_norm_and_can_be_allowed_explicitly():
    with pytest.raises(InvalidParameter, match=r"ISO 10218-1"):
        OTGParams(v0=0.26)
    assert OTGParams(v0=0.5, v_max=0.6).v0 == 0.5


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"on_pos": 0.0}, "on_pos"),
        ({"on_neg": 1.0}, "on_neg"),
        ({"hysteresis": -0.1}, "hysteresis"),
        ({"hysteresis": 5.0}, "off_pos"),
        ({"off_pos": 5.0}, "off_pos"),
        ({"off_neg": 0.5}, "off_neg"),
        ({"off_neg": -5.0}, "off_neg"),
    ],
)
def test_inconsistent_hysteresis_levels_are_refused(kwargs, name):
    with pytest.raises(InvalidParameter) as exc:
        Thresholds(**kwargs)
    assert exc.value.name == name


def test_defaults_are_documented_values():
    p = OTGParams()
    th = p.thresholds
    assert (p.v0, p.eps_r, p.eps_f, p.v_max) == (0.2, 0.6, 0.3, 0.25)
    assert (th.on_pos, th.on_neg, th.off_pos, th.off_neg) == (4.475, -4.45, 4.475 - 1.0, -4.45 + 1.0)
    assert p.stale_timeout == 0.05 and p.eps_switch == 0.15 and p.turn_accel_max == 4 * math.pi
    assert Thresholds.symmetric(5.0, 0.5).off_neg == -4.5
    with pytest.raises(TypeError):
        OTGParams(bogus=1.0)  # unknown keywords are refused
    with pytest.raises(InvalidParameter):
        OTG1D("params")  # type: ignore[arg-type]


# --------------------------------------------------------------------------- Figure 7
def sine_crossings(amp, period, level, rising, t_end):
    """Times where amp·sin(2πt/T) crosses ``level`` in the given direction (analytic)."""
    a = math.asin(abs(level) / amp) * period / (2 * math.pi)
    if level > 0:
        first = a if rising else period / 2 - a
    else:
        first = period - a if rising else period / 2 + a
    times = []
    k = 0
    while first + k * period <= t_end:
        times.append(first + k * period)
        k += 1
    return np.array(times)


def first_sample_at_or_after(tc, strict=False):
    k = np.ceil(tc / DT - 1e-9)
    k = np.where(strict & np.isclose(k * DT, tc, atol=1e-12), k + 1, k)
    return k * DT


@pytest.mark.parametrize("hysteresis", [0.0, 1.0])
def test_figure7_sine_gives_the_phase_timeline_of_its_crossings(hysteresis):
    amp, period, t_end = 10.0, 10.0, 20.0
    th = Thresholds(on_pos=ON_POS, on_neg=ON_NEG, hysteresis=hysteresis)
    p = OTGParams(v0=0.2, eps_r=0.6, eps_f=0.3, dt=DT, thresholds=th)
    n = round(t_end / DT)
    t = np.arange(n) * DT
    f = amp * np.sin(2 * np.pi * t / period)
    rows, events = run1(OTG1D(p), f)
    phases = []
    gen = OTGRun(OTG1D(p))
    for k in range(n):
        gen.update(t[k], f[k])
        phases.append(gen.phase)

    # independent timeline: motion starts at the on-level crossings, stops at the off-level ones.
    # The f < off test is strict, the f ≥ on test inclusive: first sample at/after the crossing.
    up_p = first_sample_at_or_after(sine_crossings(amp, period, th.on_pos, True, t_end))
    dn_p = first_sample_at_or_after(sine_crossings(amp, period, th.off_pos, False, t_end), strict=True)
    up_n = first_sample_at_or_after(sine_crossings(amp, period, th.on_neg, False, t_end))
    dn_n = first_sample_at_or_after(sine_crossings(amp, period, th.off_neg, True, t_end), strict=True)
    rising = [e for e in events if e.kind is EventKind.RISING]
    falling = [e for e in events if e.kind is EventKind.FALLING]
    exp_rising = sorted([(x, 1) for x in up_p] + [(x, -1) for x in up_n])
    exp_falling = sorted([(x, 1) for x in dn_p] + [(x, -1) for x in dn_n])
    assert [(round(e.t, 9), e.sense) for e in rising] == [(round(x, 9), s) for x, s in exp_rising]
    assert [(round(e.t, 9), e.sense) for e in falling] == [(round(x, 9), s) for x, s in exp_falling]

    # expected phase and signed speed at every sample
    exp_phase = np.full(n, None, dtype=object)
    exp_v = np.zeros(n)
    ambiguous = np.zeros(n, dtype=bool)
    for (tr, sense), (tf, sense_f) in zip(exp_rising, exp_falling, strict=True):
        assert sense == sense_f and tr < tf - 0.6
        rise = (t >= tr) & (t < tr + 0.6)
        cruise = (t >= tr + 0.6) & (t < tf)
        fall = (t >= tf) & (t < tf + 0.3)
        exp_phase[rise] = Phase.RISE
        exp_phase[cruise] = Phase.CRUISE
        exp_phase[fall] = Phase.FALL
        exp_v[rise] = sense * 0.2 * quintic((t[rise] - tr) / 0.6)
        exp_v[cruise] = sense * 0.2
        exp_v[fall] = sense * 0.2 * (1 - quintic((t[fall] - tf) / 0.3))
        for edge in (tr + 0.6, tf + 0.3):  # a sample on an analytic boundary may fall either side
            ambiguous |= np.abs(t - edge) < 1e-9
    exp_phase[exp_phase == None] = Phase.STOP  # noqa: E711
    got = np.array(phases, dtype=object)
    assert np.all((got == exp_phase) | ambiguous)
    assert np.max(np.abs(rows[:, 2] - exp_v)) <= 1e-12  # the paper's quintic, to rounding
    # the cycle of phases, in order, twice per period
    changes = [(e.previous, e.phase) for e in events if e.kind is EventKind.PHASE]
    assert changes == [
        (Phase.STOP, Phase.RISE),
        (Phase.RISE, Phase.CRUISE),
        (Phase.CRUISE, Phase.FALL),
        (Phase.FALL, Phase.STOP),
    ] * (2 * int(t_end / period))


# --------------------------------------------------------------------------- hysteresis
@pytest.mark.parametrize("center", ["on_pos", "off_pos", "on_neg", "off_neg", "zero"])
def test_noise_of_03N_around_a_level_never_chatters_with_the_default_hysteresis(center):
    p = OTGParams()
    th = p.thresholds
    rng = np.random.default_rng(7)
    level = 0.0 if center == "zero" else getattr(th, center)
    noise = rng.uniform(-0.3, 0.3, 5000)
    # reach the side of the band where the level matters (push for an off level), then hover
    pre = np.full(800, 10.0 if center == "off_pos" else (-10.0 if center == "off_neg" else 0.0))
    _, events = run1(OTG1D(p), np.concatenate([pre, level + noise]))
    crossings = [e for e in events if e.kind in (EventKind.RISING, EventKind.FALLING) and e.t >= 0.8]
    assert len(crossings) <= 1  # one crossing at most when the hover starts, then nothing
    # the same noise around the same-named level without hysteresis does chatter (the test can fail)
    bare = OTGParams(thresholds=Thresholds(hysteresis=0.0))
    level0 = 0.0 if center == "zero" else getattr(bare.thresholds, center)
    _, ev0 = run1(OTG1D(bare), np.concatenate([pre, level0 + noise]))
    if center != "zero":
        assert len([e for e in ev0 if e.kind is EventKind.RISING and e.t >= 0.8]) > 50


def test_rise_fall_and_fall_rise_shortcuts_continue_from_the_current_state():
    p = OTGParams()
    forces = np.concatenate([np.full(300, 8.0), np.zeros(100), np.full(700, 8.0), np.zeros(400)])
    rows, events = run1(OTG1D(p), forces)
    changes = [(e.previous, e.phase) for e in events if e.kind is EventKind.PHASE]
    assert changes[:4] == [
        (Phase.STOP, Phase.RISE),
        (Phase.RISE, Phase.FALL),  # released mid-rise
        (Phase.FALL, Phase.RISE),  # pushed again mid-fall
        (Phase.RISE, Phase.CRUISE),
    ]
    assert set(changes) <= ALLOWED_TRANSITIONS
    b = p.bounds
    assert np.max(np.abs(np.diff(rows[:, 2]))) <= b.accel * DT * (1 + 1e-9)
    assert np.max(np.abs(np.diff(rows[:, 3]))) <= b.jerk * DT * (1 + 1e-9)
    for e in events:  # the state carried by events is the profile's at that time
        assert isinstance(e, OTGEvent) and e.state is e.phase.state


def test_a_reversal_of_sense_goes_through_stop():
    p = OTGParams()
    forces = np.concatenate([np.full(1000, 8.0), np.full(1500, -8.0)])  # flips in one sample
    rows, events = run1(OTG1D(p), forces)
    flip = [e for e in events if e.t >= 0.999]
    kinds = [(e.kind, e.previous, e.phase, e.sense) for e in flip]
    assert kinds[:3] == [
        (EventKind.FALLING, Phase.CRUISE, Phase.CRUISE, 1),
        (EventKind.RISING, Phase.CRUISE, Phase.CRUISE, -1),
        (EventKind.PHASE, Phase.CRUISE, Phase.FALL, 1),
    ]
    stop = next(e for e in flip if e.phase is Phase.STOP)
    restart = next(e for e in flip if e.previous is Phase.STOP)
    assert stop.t == restart.t == pytest.approx(1.0 + 0.3, abs=1e-12)  # restart at the standstill
    assert restart.sense == -1 and stop.speed == 0.0
    v = rows[:, 2]
    assert v[1299] >= 0.0 and v[1301] <= 0.0 and v[-1] == pytest.approx(-0.2)


# --------------------------------------------------------------------------- faults
@pytest.mark.parametrize(
    ("bad", "fault"),
    [
        (float("nan"), Fault.NONFINITE),
        (float("inf"), Fault.NONFINITE),
        (-float("inf"), Fault.NONFINITE),
        (1e3, Fault.OUT_OF_RANGE),
    ],
)
def test_a_bad_sample_starts_a_smooth_stop_and_latches_a_fault(bad, fault):
    p = OTGParams()
    forces = np.concatenate([np.full(1000, 8.0), [bad], np.full(1000, 8.0)])
    gen = OTGRun(OTG1D(p))
    rows, events = run1(gen, forces)
    assert np.all(np.isfinite(rows))
    assert gen.fault is fault and gen.data.fault is fault and bool(gen.out.fault)
    assert gen.status == Status.FAULT
    fe = [e for e in events if e.kind is EventKind.FAULT]
    assert len(fe) == 1 and fe[0].fault is fault and fe[0].t == pytest.approx(1.0)
    v = rows[:, 2]
    assert np.all(v[1000 + 300 + 1 :] == 0.0)  # stopped within eps_f and stays stopped
    assert np.max(np.abs(np.diff(rows[:, 3]))) <= p.bounds.jerk * DT * (1 + 1e-9)  # smoothly
    gen.reset()
    assert not gen.data.fault and gen.data.phase is Phase.STOP
    out = gen.update(0.0, 8.0)
    assert out.position[0] == pytest.approx(rows[-1, 1])  # reset() keeps the position by default
    assert gen.phase is Phase.RISE and gen.status == Status.OK  # a new rising crossing after the reset


def test_missing_samples_are_held_then_stale_after_the_timeout():
    p = OTGParams(stale_timeout=0.0205)  # not on a multiple of dt: no rounding ambiguity
    gen = OTG1D(p)
    fresh = [True] * 1000 + [False] * 15 + [True] * 10 + [False] * 30 + [True] * 500
    rows, events = run1(gen, np.full(len(fresh), 8.0), fresh=fresh)
    fault = [e for e in events if e.kind is EventKind.FAULT]
    assert len(fault) == 1 and fault[0].fault is Fault.STALE
    # 15 missing cycles (15 ms < 20.5 ms) are held; the 21st cycle without a sample is stale
    assert fault[0].t == pytest.approx((1000 + 15 + 10 + 20) * DT)
    assert np.all(rows[-100:, 4] == 0.0)


def test_time_must_not_go_backwards():
    gen = OTGRun(OTG1D(OTGParams()))
    gen.update(1.0, 0.0)
    with pytest.raises(InvalidParameter, match="previous update"):
        gen.update(0.5, 0.0)
    with pytest.raises(InvalidParameter):
        gen.update(float("nan"), 0.0)


def test_the_filter_is_an_exact_first_order_lag():
    tau = 0.05
    p = OTGParams(filter_tau=tau)
    gen = OTGRun(OTG1D(p))
    n = 400
    forces = np.full(n, 8.0)
    got = []
    for k, f in enumerate(forces):
        gen.update(k * DT, f)
        got.append(gen.data.force)
    got = np.array(got)
    k = np.arange(n)
    ref = 8.0 * (1 - np.exp(-(k + 1) * DT / tau))  # the discretised lag, exact for a held input
    assert np.max(np.abs(got - ref)) <= 1e-12
    rising = np.argmax(got >= ON_POS)
    assert gen.phase in (Phase.RISE, Phase.CRUISE)
    assert rising == np.argmax(ref >= ON_POS)  # events are detected on the filtered force


def test_output_is_written_in_place_and_copyable():
    model = OTG1D(OTGParams())
    data, inp, out = model.create_data(), TaskInput(1), TaskReference(1)
    position = out.position  # update writes into the arrays, never rebinds them
    inp.force[0] = 8.0
    assert model.update(data, inp, out) == Status.OK
    snap = out.copy()
    inp.t = DT
    model.update(data, inp, out)
    assert out.position is position and snap.n_events and not out.n_events
    assert data.t == DT and snap.speed == 0.0 < out.speed
    assert "TaskReference(" in repr(out)
    wrong = TaskInput(2)
    wrong.t = 2 * DT
    with pytest.raises(InvalidParameter, match=r"TaskInput\(1\) and TaskReference\(1\)"):
        model.update(data, wrong, out)  # the dimensions of the contract are checked


def test_one_model_serves_independent_runs():
    """A model holds no per-run state: two datas on one model give what two models give."""
    p = OTGParams(filter_tau=0.01)
    forces = np.concatenate([np.full(700, 8.0), np.full(300, -8.0), np.zeros(400)])
    model = OTG1D(p)
    a, b = OTGRun(model), OTGRun(model, position=(0.5,))
    ref_a, ref_b = OTGRun(OTG1D(p)), OTGRun(OTG1D(p), position=(0.5,))
    for k, f in enumerate(forces):
        a.update(k * DT, f)
        b.update(k * DT, 0.5 * f)
        ref_a.update(k * DT, f)
        ref_b.update(k * DT, 0.5 * f)
        for run, ref in ((a, ref_a), (b, ref_b)):
            assert run.out.position[0] == ref.out.position[0] and run.out.speed == ref.out.speed
            assert run.events == ref.events
    assert a.out.position[0] != b.out.position[0]
    snap = a.data.copy()  # a copy of a run's state goes on as the run itself
    run = OTGRun(model)
    run.data = snap
    for k in range(len(forces), len(forces) + 200):
        a.update(k * DT, 6.0)
        run.update(k * DT, 6.0)
        assert a.out.position[0] == run.out.position[0] and a.events == run.events


def test_events_of_reads_the_event_records():
    model = OTG1D(OTGParams())
    data, inp, out = model.create_data(), TaskInput(1), TaskReference(1)
    inp.force[0] = -8.0
    model.update(data, inp, out)
    assert out.n_events == 2
    rec = out.events[0]
    assert (rec["kind"], rec["phase"], rec["previous"], rec["sense"]) == (EventKind.RISING, Phase.STOP, Phase.STOP, -1)
    rising, phase = events_of(out)
    assert rising.kind is EventKind.RISING and rising.sense == -1 and rising.position == (0.0,)
    assert phase.kind is EventKind.PHASE and phase.phase is Phase.RISE and phase.state is MotionState.MOTION
    inp.t = DT
    model.update(data, inp, out)
    assert events_of(out) == ()


def test_tangential_projection_is_the_sense_of_motion():
    theta = math.radians(-45.0)
    # a push along the tangent V_θ = (−sin θ, cos θ) is positive; the radial part does not count
    vt = (-math.sin(theta), math.cos(theta))
    er = (math.cos(theta), math.sin(theta))
    assert tangential_force(6 * vt[0] + 3 * er[0], 6 * vt[1] + 3 * er[1], theta) == pytest.approx(6.0)


# --------------------------------------------------------------------------- 2-D
def run2(gen, fx, fy):
    """Drive ``gen`` (a model or an :class:`OTGRun`); rows (t, x, y, vx, vy, ax, ay, speed, ψ, ψ̇, s), events."""
    run = gen if isinstance(gen, OTGRun) else OTGRun(gen)
    d = run.data
    rows, events = [], []
    for k in range(len(fx)):
        o = run.update(k * DT, (fx[k], fy[k]))
        rows.append((d.t, *o.position, *o.velocity, *o.acceleration, o.speed, d.heading, d.turn_rate,
                     d.path_length))
        events.extend(run.events)
    return np.array(rows), events


def test_2d_motion_starts_along_the_force_and_follows_a_turn_with_bounded_rate():
    p = OTGParams()
    n = 4000
    ang = np.where(np.arange(n) < 1500, 0.3, 0.3 + 1.2)  # a sudden 1.2 rad change while cruising
    fx, fy = 8 * np.cos(ang), 8 * np.sin(ang)
    rows, events = run2(OTG2D(p), fx, fy)
    _t, x, _y, vx, vy, ax, ay, speed, psi, om, s = rows.T
    assert psi[10] == pytest.approx(0.3, abs=1e-15)
    assert np.max(np.abs(om)) <= p.turn_rate_max * (1 + 1e-12)
    assert np.max(np.abs(np.diff(om))) <= p.turn_accel_max * DT * (1 + 1e-9)
    b = p.bounds
    assert np.max(np.hypot(ax, ay)) <= b.accel_2d * (1 + 1e-9)
    assert np.max(np.hypot(np.diff(ax), np.diff(ay))) <= b.jerk_2d * DT * (1 + 1e-9)
    # caught up: collinear with the force again, exactly (to rounding)
    assert np.all(np.abs(psi[2500:] - 1.5) <= 1e-12)
    assert np.allclose(np.arctan2(vy[2500:], vx[2500:]), 1.5, atol=1e-12)
    assert np.allclose(np.hypot(vx, vy), speed, atol=1e-15)
    # the position integrates the velocity (trapezoid within the jerk bound), exactly when straight
    assert np.max(np.abs(np.diff(x) - 0.5 * (vx[1:] + vx[:-1]) * DT)) <= b.jerk_2d * DT**3 / 6
    assert x[1400] == pytest.approx(s[1400] * math.cos(0.3), abs=1e-14)
    assert not [e for e in events if e.kind is EventKind.REVERSAL]


def test_2d_force_reversed_stops_then_restarts_along_it():
    p = OTGParams()
    n = 3000
    sign = np.where(np.arange(n) < 1200, 1.0, -1.0)  # the force flips by π in one sample
    rows, events = run2(OTG2D(p), 8 * sign * math.cos(0.7), 8 * sign * math.sin(0.7))
    kinds = [(e.kind, e.previous, e.phase) for e in events if e.t > 1.1]
    assert kinds[0] == (EventKind.REVERSAL, Phase.CRUISE, Phase.CRUISE)
    assert kinds[1] == (EventKind.PHASE, Phase.CRUISE, Phase.FALL)
    stop = next(e for e in events if e.phase is Phase.STOP and e.t > 1.1)
    assert stop.t <= 1.2 + 0.3 + 1e-9
    assert rows[-1, 8] == pytest.approx(0.7 - math.pi)  # now moving along the reversed force
    assert rows[-1, 7] == pytest.approx(0.2)
    v = np.hypot(rows[:, 3], rows[:, 4])
    assert np.max(v) <= 0.2 + 1e-12


def test_2d_filtered_force_direction_is_followed_once_it_settles():
    p = OTGParams(filter_tau=0.02)
    n = 3000
    ang = np.where(np.arange(n) < 1000, -1.0, -0.2)
    rows, _ = run2(OTG2D(p), 9 * np.cos(ang), 9 * np.sin(ang))
    psi = rows[:, 8]
    assert np.all(np.abs(psi[2200:] + 0.2) <= 1e-9)


def test_2d_nan_burst_stops_and_never_outputs_nan():
    p = OTGParams()
    fx = np.full(2000, 6.0)
    fy = np.full(2000, 2.0)
    fy[900:905] = np.nan
    gen = OTGRun(OTG2D(p))
    rows, _events = run2(gen, fx, fy)
    assert np.all(np.isfinite(rows))
    assert gen.fault is Fault.NONFINITE and gen.status == Status.FAULT
    assert np.all(rows[900 + 301 :, 7] == 0.0)
    assert gen.out.state == MotionState.IMMOBILITY
    assert np.hypot(*gen.data.force_xy) == pytest.approx(math.hypot(6.0, 2.0))
    with pytest.raises(ValueError):
        gen.data.force_xy[0] = 1.0  # read-only


# programs of benchmarks/otg_fuzz.py (numpy seed [7, i]) on which the landing of a turn once set ψ̇ to 0 from
# just over Ω̇·dt (up to 1e-11 relative over the bound; up to 5e-9 seen in a full property-test run)
LANDING_PROGRAMS = (775, 1186, 1495, 2115)


@pytest.mark.parametrize("index", LANDING_PROGRAMS)
def test_2d_turning_acceleration_keeps_its_bound_when_a_turn_lands(index):
    from otg_programs import NumpyDraw, draw_program_2d

    p, fx, fy, fresh, _ = draw_program_2d(NumpyDraw(np.random.default_rng([7, index])))
    gen = OTGRun(OTG2D(p))
    om, stop = [], []
    for k in range(len(fx)):
        gen.update(k * p.dt, (fx[k], fy[k]), fresh[k])
        om.append(gen.data.turn_rate)
        stop.append(gen.phase is Phase.STOP or any(e.phase is Phase.STOP for e in gen.events))
    moving = ~np.array(stop[1:]) & ~np.array(stop[:-1])  # at a standstill ψ̇ resets to 0 (allowed)
    d = p.turn_accel_max * p.dt
    # one rounding of ψ̇ + dt·ψ̈ and one of the difference, both on numbers of at most Ω + Ω̇·dt
    tol = d + 4 * np.finfo(float).eps * (p.turn_rate_max + d)
    assert np.max(np.abs(np.diff(om))[moving]) <= tol


def test_the_arc_length_is_the_integral_of_the_papers_quintic():
    """From STOP, s = s0 ∓ V_0 ε_r P(t/ε_r) in the rise, then ∓ V_0 (t − ε_r): P = ∫Q in closed form (eq. 4)."""
    p = OTGParams(v0=0.2, eps_r=0.6, eps_f=0.3, dt=DT, thresholds=Thresholds(hysteresis=0.0))
    rows, _ = run1(OTGRun(OTG1D(p), position=(0.25,)), np.full(1500, -8.0))
    t, s = rows[:, 0], rows[:, 1]
    x = np.clip(t / 0.6, 0.0, 1.0)
    ref = 0.25 - 0.2 * 0.6 * (2.5 * x**4 - 3 * x**5 + x**6) - 0.2 * np.maximum(t - 0.6, 0.0)
    assert np.max(np.abs(s - ref)) <= 1e-13


def test_2d_straight_push_moves_along_the_force_by_the_closed_form_arc_length():
    """A constant push: (x, y) = (x0, y0) + s(t)·(cos ψ, sin ψ), s the closed-form integral of eq. (4)."""
    p = OTGParams(v0=0.2, eps_r=0.6, eps_f=0.3, dt=DT)
    psi = 0.7
    n = 1500
    rows, _ = run2(OTGRun(OTG2D(p), position=(1.0, -2.0)), np.full(n, 8 * math.cos(psi)), np.full(n, 8 * math.sin(psi)))
    t, x, y, vx, vy = rows[:, :5].T
    u = np.clip(t / 0.6, 0.0, 1.0)
    s = 0.2 * 0.6 * (2.5 * u**4 - 3 * u**5 + u**6) + 0.2 * np.maximum(t - 0.6, 0.0)
    v = 0.2 * (10 * u**3 - 15 * u**4 + 6 * u**5)
    assert np.max(np.abs(x - (1.0 + s * math.cos(psi)))) <= 1e-13
    assert np.max(np.abs(y - (-2.0 + s * math.sin(psi)))) <= 1e-13
    assert np.max(np.abs(vx - v * math.cos(psi))) <= 1e-13 and np.max(np.abs(vy - v * math.sin(psi))) <= 1e-13
    assert np.max(np.abs(rows[:, 10] - s)) <= 1e-13  # the path length
