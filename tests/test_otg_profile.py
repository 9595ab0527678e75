"""The speed profile alone (comanip.otg.profile), against references computed here.

References: the paper's eq. (4) written out with numpy; finite differences and quadrature of the
sampled speed; a brute-force search of the jerk's supremum over all switch states.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from comanip.otg import Phase, SpeedProfile, profile_bounds, quintic_speed, smoothstep, smoothstep_integral


def paper_quintic(t, t0, T, vi, vf):
    """Eq. (4) of the paper, written independently: V_i + (V_f − V_i)(10τ³ − 15τ⁴ + 6τ⁵)."""
    tau = np.clip((np.asarray(t) - t0) / T, 0.0, 1.0)
    return vi + (vf - vi) * (10 * tau**3 - 15 * tau**4 + 6 * tau**5)


def test_smoothstep_and_its_integral_match_the_closed_forms():
    x = np.linspace(0.0, 1.0, 1001)
    q = np.array([smoothstep(v) for v in x])
    assert np.allclose(q, 10 * x**3 - 15 * x**4 + 6 * x**5, atol=1e-14, rtol=0)  # cancellation near 1
    p = np.array([smoothstep_integral(v) for v in x])
    # P' = Q and P(0) = 0: compare with a fine trapezoid quadrature of Q
    xf = np.linspace(0.0, 1.0, 200001)
    qf = 10 * xf**3 - 15 * xf**4 + 6 * xf**5
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (qf[1:] + qf[:-1]) * np.diff(xf))])
    assert np.allclose(p, np.interp(x, xf, cum), atol=1e-10)
    assert smoothstep(1.0) == 1.0 and smoothstep_integral(1.0) == 0.5
    assert quintic_speed(0.3, 0.0, 0.6, 0.0, 0.2) == pytest.approx(float(paper_quintic(0.3, 0.0, 0.6, 0.0, 0.2)))


@pytest.mark.parametrize(("eps_r", "eps_f"), [(0.6, 0.3), (0.3, 0.6), (0.5, 0.5)])
def test_plain_transients_are_the_papers_quintic(eps_r, eps_f):
    v0, t_rise, t_fall = 0.2, 0.25, 2.0
    prof = SpeedProfile(v0, eps_r, eps_f)
    t = np.arange(0.0, 3.0, 1e-3)
    v = np.empty_like(t)
    for k, tk in enumerate(t):
        if abs(tk - t_rise) < 1e-12:
            prof.rise(tk)
        if abs(tk - t_fall) < 1e-12:
            prof.fall(tk)
        v[k] = prof.evaluate(tk)[1]
    ref = np.where(t < t_fall, paper_quintic(t, t_rise, eps_r, 0.0, v0), paper_quintic(t, t_fall, eps_f, v0, 0.0))
    assert np.max(np.abs(v - ref)) <= 1e-12
    assert prof.phase is Phase.STOP


def test_an_event_in_mid_transient_keeps_speed_and_acceleration_continuous():
    """The paper's restart from the current speed leaves an acceleration jump; this profile does not."""
    v0, eps_r, eps_f = 0.2, 0.6, 0.3
    prof = SpeedProfile(v0, eps_r, eps_f)
    prof.rise(0.0)
    t_ev = 0.3  # mid-rise: the acceleration is at its peak 1.875 V0 / eps_r
    before = prof.evaluate(t_ev)
    prof.fall(t_ev)
    after = prof.evaluate(t_ev)
    assert after == pytest.approx(before, abs=1e-15)
    h = 1e-7
    _s_m, v_m, _ = prof.evaluate(t_ev + h)
    _s_p, v_p, _a_p = prof.evaluate(t_ev + 2 * h)
    assert (v_p - v_m) / h == pytest.approx(before[2], rel=1e-4)  # acceleration from finite differences
    assert before[2] == pytest.approx(1.875 * v0 / eps_r, rel=1e-12)
    # the paper's restart would have had zero acceleration right after the event
    assert abs(before[2]) > 0.5


def _run(prof: SpeedProfile, commands, t_end: float, dt: float):
    """Sample the profile; commands are (t, 'rise'|'fall') at arbitrary (non-sample) times."""
    n = round(t_end / dt) + 1
    t = np.arange(n) * dt
    out = np.empty((n, 3))
    pending = sorted(commands)
    for k, tk in enumerate(t):
        while pending and pending[0][0] <= tk:
            tc, what = pending.pop(0)
            getattr(prof, what)(tc)
        out[k] = prof.evaluate(tk)
    return t, out


commands_st = st.lists(
    st.tuples(st.floats(0.0, 2.0, allow_nan=False), st.sampled_from(["rise", "fall"])), min_size=1, max_size=12
)


@settings(max_examples=150, deadline=None)
@given(
    commands=commands_st,
    eps_r=st.floats(0.05, 1.0),
    eps_f=st.floats(0.05, 1.0),
    v0=st.floats(0.01, 0.25),
    sw=st.one_of(st.none(), st.floats(0.01, 0.5)),
)
def test_random_commands_respect_the_stated_bounds(commands, eps_r, eps_f, v0, sw):
    dt = 1e-3
    prof = SpeedProfile(v0, eps_r, eps_f, eps_switch=sw)
    b = profile_bounds(v0, eps_r, eps_f, prof.eps_switch)
    _t, out = _run(prof, commands, 2.0 + max(eps_r, eps_f) + 0.1, dt)
    s, v, a = out.T
    assert np.all(np.isfinite(out))
    assert v.min() >= 0.0 and v.max() <= v0 + 1e-12
    assert np.max(np.abs(a)) <= b.accel * (1 + 1e-12)
    # continuity: bounded differences between samples (mean-value theorem with the stated bounds)
    assert np.max(np.abs(np.diff(v))) <= b.accel * dt * (1 + 1e-9)
    assert np.max(np.abs(np.diff(a))) <= b.jerk * dt * (1 + 1e-9) + 1e-12
    # acceleration is dv/dt: centred differences agree to O(jerk dt)
    fd = (v[2:] - v[:-2]) / (2 * dt)
    assert np.max(np.abs(fd - a[1:-1])) <= b.jerk * dt + 1e-9
    # position is the exact integral of the speed: trapezoid error ≤ jerk dt³ / 12 per step
    trap = 0.5 * (v[1:] + v[:-1]) * dt
    assert np.max(np.abs(np.diff(s) - trap)) <= b.jerk * dt**3 / 12 + 1e-15


@settings(max_examples=150, deadline=None)
@given(
    t_rise=st.floats(0.0, 1.0),
    t_fall=st.floats(0.0, 1.5),
    eps_r=st.floats(0.05, 1.0),
    eps_f=st.floats(0.05, 1.0),
    sw=st.one_of(st.none(), st.floats(0.01, 0.5)),
)
def test_an_uninterrupted_fall_stops_within_eps_f_from_any_state(t_rise, t_fall, eps_r, eps_f, sw):
    prof = SpeedProfile(0.2, eps_r, eps_f, eps_switch=sw)
    prof.rise(t_rise)
    t_fall = max(t_fall, t_rise)
    prof.fall(t_fall)
    assert prof.evaluate(t_fall + eps_f * (1 + 1e-12) + 1e-12)[1] == 0.0
    assert prof.phase is Phase.STOP
    # and a rise interrupted by nothing reaches V0 within eps_r
    prof.rise(t_fall + 0.5 * eps_f)
    assert prof.evaluate(t_fall + 0.5 * eps_f + eps_r * (1 + 1e-12) + 1e-12)[1] == 0.2


@pytest.mark.parametrize(("eps_r", "eps_f"), [(0.6, 0.3), (0.3, 0.6), (0.5, 0.5), (1.0, 0.1)])
def test_the_jerk_bound_covers_a_brute_force_search_of_all_switches(eps_r, eps_f):
    """Sup of V0 (Q''(z) w² + Q'(z) ẇ) over a grid of event states (z_e, w_e), both directions."""
    v0, sw = 1.0, min(eps_r, eps_f) / 2
    wr, wf = 1 / eps_r, 1 / eps_f
    bound = profile_bounds(v0, eps_r, eps_f, sw).jerk
    worst = 0.0
    for ze in np.linspace(0.0, 1.0, 121):
        for we in np.linspace(-wf, wr, 61):
            for up in (True, False):
                wt = wr if up else -wf
                dw = abs(wt - we)
                room = ze if up else 1.0 - ze
                tau = min(sw, 2 * room / dw) if dw > 0 else 0.0
                if tau <= 0:
                    continue
                wd = (wt - we) / tau
                u = np.linspace(0.0, tau, 101)
                z = np.clip(ze + we * u + 0.5 * wd * u * u, 0, 1)
                w = we + wd * u
                jerk = (60 * z - 180 * z**2 + 120 * z**3) * w * w + 30 * z**2 * (1 - z) ** 2 * wd
                worst = max(worst, float(np.max(np.abs(jerk))))
                # the switch never reaches the far boundary (speed 0 in a rise, V0 in a fall)
                if 0 < ze < 1:
                    assert (z.min() > 0) if up else (z.max() < 1)
    assert worst <= bound
    assert worst >= 0.5 * bound  # and the bound is not vacuous


def test_bounds_formulas():
    b = profile_bounds(0.2, 0.6, 0.3, 0.15, turn_rate=math.pi, turn_accel=4 * math.pi)
    assert b.accel == pytest.approx(1.875 * 0.2 / 0.3)
    assert b.accel_2d == pytest.approx(math.hypot(b.accel, 0.2 * math.pi))
    assert b.accel_2d <= b.accel + 0.2 * math.pi
    assert b.stop_time == 0.3 and b.rise_time == 0.6 and b.speed == 0.2
