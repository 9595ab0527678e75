"""The shipped paper example is the paper's loop: plain comparators, one continuous LQR design at θ0 = −45°.

The switch times of a run of ``examples/penducobot_paper.toml`` (what ``comanip simulate`` runs with no
scenario) are compared with the paper's plain comparator on the paper's sine, computed here in closed form
(``A sin(2π t / T) = f_th``) and by a numpy comparison of the sampled sine with the thresholds.
``examples/penducobot_recommended.toml`` is the same run with comanip's recommended settings.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from comanip.control.schedule import exact_gain
from comanip.scenario import load_scenario, paper_scenario_path
from comanip.scenario.build import load_arm
from comanip.sim.simulate import build_controller, initial_configuration, simulate

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
RECOMMENDED = EXAMPLES / "penducobot_recommended.toml"


@pytest.fixture(scope="module")
def paper():
    return load_scenario(paper_scenario_path())


@pytest.fixture(scope="module")
def paper_run(paper):
    return simulate(paper, progress=False)


def switch_times(result):
    """(t, kind) of the run's OTG force events: ``otg.rising`` / ``otg.falling``."""
    return [(e.t, e.name.removeprefix("otg.")) for e in result.recording.events
            if e.name in ("otg.rising", "otg.falling")]


def closed_form_switches(amplitude, period, on_pos, off_pos, on_neg, off_neg, duration):
    """Crossings of ``A sin(2π t / T)`` with the levels, in closed form: (t, kind), in time order."""
    w = period / (2.0 * math.pi)
    out = []
    for k in range(math.ceil(duration / period)):
        t0 = k * period
        out += [
            (t0 + w * math.asin(on_pos / amplitude), "rising"),  # up through f_th+
            (t0 + period / 2 - w * math.asin(off_pos / amplitude), "falling"),  # down through the off level
            (t0 + period / 2 + w * math.asin(-on_neg / amplitude), "rising"),  # down through f_th−
            (t0 + period - w * math.asin(-off_neg / amplitude), "falling"),  # back up through the off level
        ]
    return [(t, kind) for t, kind in out if t < duration]


def sampled_comparator_switches(amplitude, period, on_pos, on_neg, dt, duration):
    """The paper's plain comparator on the sampled sine: the request is +1 while f ≥ f_th+, −1 while
    f ≤ f_th−, else 0; a switch is a sample where it changes (a reversal would be a fall and a rise)."""
    t = np.arange(round(duration / dt)) * dt
    f = amplitude * np.sin(2.0 * math.pi * t / period)
    req = np.where(f >= on_pos, 1, np.where(f <= on_neg, -1, 0))
    out = []
    for k in np.flatnonzero(np.diff(req)) + 1:
        if req[k - 1] != 0:
            out.append((t[k], "falling"))
        if req[k] != 0:
            out.append((t[k], "rising"))
    return out


def test_the_example_sets_the_papers_loop_explicitly():
    raw = tomllib.loads(paper_scenario_path().read_text(encoding="utf-8"))
    c = raw["controller"]
    # set in the file, not taken from a default that may change
    assert c["hysteresis"] == 0.0 and c["filter_tau"] == 0.0
    assert c["schedule_points"] == 1 and c["discrete"] is False
    assert c["Q"] == [1.0, 1e-11, 1e-8, 1e-1] and c["R"] == [1e-9]
    assert (c["threshold_pos"], c["threshold_neg"], c["eps_r"], c["eps_f"]) == (4.475, -4.45, 0.6, 0.3)
    assert raw["robot"]["q_active"] == ["-45deg"]


def test_the_example_is_one_continuous_lqr_design_at_minus_45_degrees(paper):
    arm = load_arm(paper)
    q0 = initial_configuration(paper, arm)
    assert q0[0] == pytest.approx(math.radians(-45.0), abs=1e-15)
    ctrl = build_controller(paper, arm, q0)
    sched = ctrl.schedule
    assert sched.size == 1 and not sched.discrete and sched.dt is None
    assert sched.axes[0].tolist() == [pytest.approx(math.radians(-45.0), abs=1e-15)]
    K = exact_gain(arm, [math.radians(-45.0)], paper.controller.Q, paper.controller.R)  # continuous Riccati
    # the same gain wherever the arm is: no schedule
    for theta in (-1.2, -0.785, 0.0, 0.4):
        assert np.allclose(sched.gain([theta]), K, rtol=1e-12, atol=0.0)
    assert ctrl.params.otg.thresholds.off_pos == ctrl.params.otg.thresholds.on_pos == 4.475
    assert ctrl.params.otg.thresholds.off_neg == ctrl.params.otg.thresholds.on_neg == -4.45


def test_switch_times_are_the_papers_plain_comparator(paper, paper_run):
    c, op, dt = paper.controller, paper.operator, paper.run.dt
    assert paper_run.status == "completed"
    got = switch_times(paper_run)
    closed = closed_form_switches(op.amplitude, op.period, c.threshold_pos, c.threshold_pos,
                                  c.threshold_neg, c.threshold_neg, paper.run.duration)
    sampled = sampled_comparator_switches(op.amplitude, op.period, c.threshold_pos, c.threshold_neg, dt,
                                          paper.run.duration)
    assert len(closed) == 8  # two periods: push, release, pull, release, twice
    assert [k for _, k in got] == [k for _, k in closed] == [k for _, k in sampled]
    for (tg, _), (tc, _), (ts, _) in zip(got, closed, sampled, strict=True):
        assert abs(tg - tc) <= dt  # the first sample at or after the crossing
        assert abs(tg - ts) <= dt  # (the OTG reads the force along the measured tangent: rounding)


def test_recommended_example_is_the_paper_run_with_hysteresis_and_a_schedule(paper):
    rec = load_scenario(RECOMMENDED)
    for section in ("robot", "plant", "sensor", "operator", "run"):
        assert getattr(rec, section) == getattr(paper, section), section
    c = rec.controller
    assert c.hysteresis == 1.0 and c.schedule_points > 1 and c.discrete
    assert (c.Q, c.R, c.threshold_pos, c.threshold_neg) == (paper.controller.Q, paper.controller.R, 4.475, -4.45)
    res = simulate(rec, duration=10.0, progress=False)
    assert res.status == "completed"
    op, dt = rec.operator, rec.run.dt
    closed = closed_form_switches(op.amplitude, op.period, c.threshold_pos, c.threshold_pos - c.hysteresis,
                                  c.threshold_neg, c.threshold_neg + c.hysteresis, 10.0)
    got = switch_times(res)
    assert [k for _, k in got] == [k for _, k in closed]
    assert all(abs(tg - tc) <= dt for (tg, _), (tc, _) in zip(got, closed, strict=True))
    # each fall 0.17 s after the paper's: the off level is 1 N closer to zero
    w = op.period / (2 * math.pi)
    delay = w * (math.asin(c.threshold_pos / op.amplitude) - math.asin((c.threshold_pos - 1.0) / op.amplitude))
    assert delay == pytest.approx(0.173, abs=1e-3)
