"""The generated planar chains: structure, closed-form dynamics, and parameter validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from comanip.data import penducobot_urdf
from comanip.exceptions import InvalidParameter
from comanip.model import PlanarArm
from comanip.model.chains import planar_chain_urdf

G = 9.81


@pytest.mark.parametrize("n", [1, 2, 3, 8, 32])
def test_structure(n):
    arm = PlanarArm.from_xml(planar_chain_urdf(n))
    assert arm.n == n + 1
    assert arm.passive_index == n
    assert arm.passive_name == "load_joint"
    assert arm.active_names == tuple(f"joint{i + 1}" for i in range(n))
    assert arm.handle_frame == "handle"
    np.testing.assert_allclose(arm.plane.normal, [0.0, -1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(arm.plane.e2, [0.0, 0.0, 1.0], atol=1e-15)
    assert np.all(np.isfinite(arm.effort_limit[:n])) and np.all(arm.effort_limit[:n] > 0)


def test_one_link_chain_is_the_penducobot():
    """With the penducobot's numbers the generated chain has the same dynamics as urdf/penducobot.urdf."""
    chain = PlanarArm.from_xml(planar_chain_urdf(1, link_lengths=5.0, masses=10.0, load_mass=2.0,
                                                 bar_length=0.5, pivot=0.8, damping=0.8))
    pend = PlanarArm.from_urdf(penducobot_urdf())
    rng = np.random.default_rng(1)
    for _ in range(5):
        q, v = rng.uniform(-2, 2, 2), rng.uniform(-1, 1, 2)
        np.testing.assert_allclose(chain.mass_matrix(q), pend.mass_matrix(q), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(chain.nonlinear_effects(q, v), pend.nonlinear_effects(q, v), rtol=1e-12,
                                   atol=1e-10)
        np.testing.assert_allclose(chain.handle_position(q), pend.handle_position(q), atol=1e-12)
    np.testing.assert_array_equal(chain.damping, pend.damping)


def _closed_form_potential(q, lengths, masses, load, bar, pivot):
    """V = g Σ m_i z_i: rods of absolute angle Σ_{k≤i} q_k, load at −bar along the bar's normal."""
    z, ang, V = 0.0, 0.0, 0.0
    for i, (L, m) in enumerate(zip(lengths, masses)):
        ang += q[i]
        V += m * G * (z + 0.5 * L * math.sin(ang))
        if i < len(lengths) - 1:
            z += L * math.sin(ang)
    zp = z + pivot * lengths[-1] * math.sin(ang)
    bar_angle = ang + q[-1] - 0.5 * math.pi  # the bar points to the last link's right-hand side
    return V + load * G * (zp + bar * math.sin(bar_angle))


def test_potential_energy_and_hanging_equilibrium_closed_form():
    lengths, masses = [1.2, 0.7, 0.9], [4.0, 3.0, 2.0]
    arm = PlanarArm.from_xml(planar_chain_urdf(3, link_lengths=lengths, masses=masses, load_mass=1.5,
                                               bar_length=0.4, pivot=0.5))
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = rng.uniform(-1.5, 1.5, 4)
        assert arm.potential_energy(q) == pytest.approx(
            _closed_form_potential(q, lengths, masses, 1.5, 0.4, 0.5), rel=1e-12, abs=1e-9)
        eq = arm.hanging_equilibrium(q[:3])
        # the load hangs straight down when the bar's absolute angle is −π/2: φ = −Σ θ
        assert eq.q_passive == pytest.approx(-float(np.sum(q[:3])), abs=1e-12)
        assert eq.stable


def test_default_effort_covers_static_torque():
    n = 4
    arm = PlanarArm.from_xml(planar_chain_urdf(n))
    rng = np.random.default_rng(3)
    worst = np.zeros(n)
    for _ in range(200):
        worst = np.maximum(worst, np.abs(arm.gravity(rng.uniform(-math.pi, math.pi, n + 1))[:n]))
    # the default effort is 3× the stretched-out holding torque, which bounds |g| everywhere
    assert np.all(worst <= arm.effort_limit[:n] / 3.0 + 1e-9)
    assert np.all(worst >= 0.5 * arm.effort_limit[:n] / 3.0 - 10.0)


def test_per_joint_parameters_land_in_the_model():
    arm = PlanarArm.from_xml(planar_chain_urdf(2, damping=[0.1, 0.2, 0.3], effort=[11.0, 22.0], limit=(-1.0, 2.0),
                                               velocity=3.0))
    np.testing.assert_array_equal(arm.damping, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(arm.effort_limit[:2], [11.0, 22.0])
    np.testing.assert_array_equal(arm.lower_limit[:2], [-1.0, -1.0])
    np.testing.assert_array_equal(arm.upper_limit[:2], [2.0, 2.0])
    np.testing.assert_array_equal(arm.velocity_limit[:2], [3.0, 3.0])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"n_active": 0},
        {"n_active": 2.0},
        {"n_active": 2, "link_lengths": [1.0]},
        {"n_active": 2, "link_lengths": -1.0},
        {"n_active": 2, "masses": 0.0},
        {"n_active": 2, "damping": [0.1, 0.2]},
        {"n_active": 2, "damping": -0.1},
        {"n_active": 2, "load_mass": 0.0},
        {"n_active": 2, "bar_length": math.nan},
        {"n_active": 2, "pivot": 0.0},
        {"n_active": 2, "limit": (1.0, -1.0)},
        {"n_active": 2, "effort": [1.0, 0.0]},
    ],
)
def test_invalid_parameters_are_refused(kwargs):
    with pytest.raises(InvalidParameter):
        planar_chain_urdf(**kwargs)
