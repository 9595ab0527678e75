"""Run metrics on signals whose answers are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from comanip.data import penducobot_urdf
from comanip.model import PlanarArm
from comanip.sim.metrics import CRUISE, MOTION, STOP, compute_metrics

mu, h, g0 = 2.0, 0.5, 9.81


@pytest.fixture(scope="module")
def arm():
    return PlanarArm.from_urdf(penducobot_urdf())


def test_sway_amplitude_and_settling_of_a_decaying_swing(arm):
    """Arm held at θ0, load swinging φ = φ_eq + A e^{−σt} cos(ωt) with ω = √(g/h): the amplitude
    √(sway² + (rate/ω)²) lies within A e^{−σt} (1 ± σ/ω), so it settles below tol at ln(A/tol)/σ, give or
    take ln(1 + σ/ω)/σ."""
    dt, T = 1e-3, 12.0
    t = np.arange(0.0, T, dt)
    th0 = math.radians(-45.0)
    w = math.sqrt(mu * g0 * h / (mu * h * h))  # √(stiffness / M_pp) = √(g/h)
    A, sigma = math.radians(3.0), 0.5
    phi = -th0 + A * np.exp(-sigma * t) * np.cos(w * t)
    dphi = A * np.exp(-sigma * t) * (-sigma * np.cos(w * t) - w * np.sin(w * t))
    q = np.column_stack([np.full_like(t, th0), phi])
    v = np.column_stack([np.zeros_like(t), dphi])
    n = len(t)
    phase = np.full(n, STOP, dtype=np.int8)
    phase[:10] = CRUISE  # so that the run "enters STOP" at t = 10 dt
    m = compute_metrics(
        arm, t=t, q=q, v=v, q_ref=q, torque=np.zeros((n, 1)), saturated=np.zeros(n, bool),
        force=np.zeros((n, 2)), handle_velocity=np.zeros((n, 2)), phase=phase,
        state=np.zeros(n, np.int8), v0=0.2, settle_tolerance_deg=0.5,
    )
    assert m.sway_max_deg == pytest.approx(3.0, rel=1e-3)
    settle = math.log(3.0 / 0.5) / sigma - 10 * dt
    slack = math.log(1 + sigma / w) / sigma
    assert m.sway_settling_time_s == pytest.approx(settle, abs=slack)
    assert m.sway_residual_deg == pytest.approx(3.0 * math.exp(-sigma * (T - 1.0 - dt)), rel=sigma / w)
    assert m.tracking_max_rad == (0.0, 0.0)


def test_collinearity_angle_and_operator_work(arm):
    dt = 1e-3
    t = np.arange(0.0, 2.0, dt)
    n = len(t)
    ang = math.radians(7.0)
    force = np.column_stack([np.full(n, 10.0), np.zeros(n)])
    vel = 0.2 * np.column_stack([np.full(n, math.cos(ang)), np.full(n, math.sin(ang))])
    q = np.tile([math.radians(-45.0), math.radians(45.0)], (n, 1))
    m = compute_metrics(
        arm, t=t, q=q, v=np.zeros((n, 2)), q_ref=q, torque=np.full((n, 1), 5.0),
        saturated=t > 1.5, force=force, handle_velocity=vel, phase=np.full(n, CRUISE, np.int8),
        state=np.full(n, MOTION, np.int8), v0=0.2,
    )
    assert m.collinearity_cruise_mean_deg == pytest.approx(7.0)
    assert m.collinearity_cruise_max_deg == pytest.approx(7.0)
    assert m.operator_work == pytest.approx(10.0 * 0.2 * math.cos(ang) * 2.0, rel=1e-9)
    assert m.saturation_time_s == pytest.approx(0.5, abs=2 * dt)
    assert m.peak_speed == pytest.approx(0.2)
    assert m.peak_torque == (5.0,)


def test_sampling_is_2000_and_5000_per_run_and_at_least_every_100_and_40_ms():
    from comanip.sim.metrics import sample_strides

    assert sample_strides(20_000, 1e-3) == (10, 4)  # the paper's 20 s: 2000 and 5000 samples
    assert sample_strides(1_800_000, 1e-3) == (100, 40)  # 30 min: every 0.1 s and 0.04 s
    assert sample_strides(1_800_000, 1e-2) == (10, 4)
    assert sample_strides(1500, 1e-3) == (1, 1) and sample_strides(1, 0.0) == (1, 1)


def test_the_accumulator_needs_rows_and_ends_once(arm):
    from comanip.sim.metrics import MetricsAccumulator

    acc = MetricsAccumulator(arm, v0=0.2, rows=10)
    with pytest.raises(ValueError, match="no rows"):
        acc.result()
    n = 3
    q = np.tile([math.radians(-45.0), math.radians(45.0)], (n, 1))
    kw = dict(t=np.arange(n) * 1e-3, q=q, v=np.zeros((n, 2)), q_ref=q, torque=np.ones((n, 1)),
              saturated=np.zeros(n, bool), force=np.zeros((n, 2)), handle_velocity=np.zeros((n, 2)),
              phase=np.zeros(n, np.int8), state=np.zeros(n, np.int8))
    acc = MetricsAccumulator(arm, v0=0.2, rows=10)
    acc.add(**kw)
    m = acc.result()
    assert m.duration_s == pytest.approx(3e-3) and m.peak_torque == (1.0,)
    assert m == compute_metrics(arm, v0=0.2, rows=10, **kw)
    with pytest.raises(RuntimeError, match="result"):
        acc.add(**kw)


@pytest.mark.parametrize("robot", ["penducobot", "chain3"])
def test_hanging_equilibria_equal_the_per_row_equilibrium(arm, robot):
    """The batch the metrics sample with gives, row by row, what hanging_equilibrium gives (angle continued from
    the row before, stiffness) and the passive inertia of mass_matrix there, to 1e-12; bad shapes are refused."""
    from comanip.exceptions import InvalidParameter
    from comanip.model.chains import planar_chain_urdf

    a = arm if robot == "penducobot" else PlanarArm.from_xml(planar_chain_urdf(3, load_mass=1.5, pivot=0.5))
    na, p = len(a.active_indices), a.passive_index
    rng = np.random.default_rng(7)
    qa = np.cumsum(rng.uniform(-0.4, 0.4, (40, na)), axis=0)  # a wandering path: the angles wrap past ±π
    near = 2.5
    angles, stiffness, inertia = a.hanging_equilibria(qa, near=near)
    for i in range(len(qa)):
        eq = a.hanging_equilibrium(qa[i], near=near)
        near = eq.q_passive
        assert angles[i] == pytest.approx(eq.q_passive, abs=1e-12)
        assert stiffness[i] == pytest.approx(eq.stiffness, rel=1e-12)
        assert inertia[i] == pytest.approx(a.mass_matrix(eq.q)[p, p], rel=1e-12)
    assert np.all(np.abs(np.diff(angles)) < math.pi)
    assert a.hanging_equilibria(qa[:0])[0].shape == (0,)
    with pytest.raises(InvalidParameter, match="q_active"):
        a.hanging_equilibria(qa[:, :1] if na > 1 else np.zeros((3, 2)))


def test_peak_kinetic_energy_is_the_largest_half_vt_m_v(arm):
    """The sampled kinetic energies (every row of a short run), computed in one batch, peak where ½ vᵀ M(q) v does,
    in compute_metrics and in the accumulator fed in uneven blocks."""
    from comanip.sim.metrics import MetricsAccumulator

    rng = np.random.default_rng(3)
    n = 25
    q, v = rng.uniform(-2, 2, (n, 2)), rng.uniform(-1, 1, (n, 2))
    kw = dict(t=np.arange(n) * 1e-3, q=q, v=v, q_ref=q, torque=np.zeros((n, 1)), saturated=np.zeros(n, bool),
              force=np.zeros((n, 2)), handle_velocity=np.zeros((n, 2)), phase=np.zeros(n, np.int8),
              state=np.zeros(n, np.int8))
    peak = max(0.5 * v[i] @ arm.mass_matrix(q[i]) @ v[i] for i in range(n))
    assert compute_metrics(arm, v0=0.2, **kw).peak_kinetic_energy == pytest.approx(peak, rel=1e-12)
    acc = MetricsAccumulator(arm, v0=0.2, rows=n)
    for a, b in ((0, 1), (1, 9), (9, 25)):
        acc.add(**{k: x[a:b] for k, x in kw.items()})
    assert acc.result().peak_kinetic_energy == pytest.approx(peak, rel=1e-12)
