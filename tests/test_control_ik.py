"""Inverse kinematics: arc (1 active joint), exact 2-link, redundant with a null-space posture task."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from comanip.control.ik import ArcIK, IKParams, PlanarChain, PlanarIK2, RedundantIK, UnsupportedKinematics, make_ik
from comanip.cycle import JointReference, Status, TaskReference
from comanip.data import example_robot_data_urdf, penducobot_urdf
from comanip.exceptions import ComanipWarning, InvalidParameter
from comanip.model import PlanarArm
from comanip.model.chains import planar_chain_urdf


def pendubot() -> PlanarArm:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        return PlanarArm.from_urdf(
            example_robot_data_urdf("double_pendulum_description", "double_pendulum_simple.urdf"),
            passive="joint2", handle="link1", handle_offset=(0, 0, 0.1),
        )


def two_link(offset=None) -> PlanarArm:
    xml = planar_chain_urdf(2, link_lengths=[0.9, 0.6])
    return PlanarArm.from_xml(xml, handle_offset=offset) if offset is not None else PlanarArm.from_xml(xml)


def full_q(arm: PlanarArm, qa) -> np.ndarray:
    return arm.configuration(np.atleast_1d(qa), 0.3)


def solve(ik, data, *task):
    """One IK period for the task reference (position, velocity, acceleration, each of ik.dim entries):
    ``(q, q̇, q̈)`` concatenated, and the status."""
    d = ik.dim
    ref, out = TaskReference(d), JointReference(ik.na)
    ref.position[:], ref.velocity[:], ref.acceleration[:] = task[:d], task[d : 2 * d], task[2 * d :]
    status = ik.update(data, ref, out)
    return np.concatenate([out.q, out.v, out.a]), status


@pytest.mark.parametrize("make", [lambda: PlanarArm.from_urdf(penducobot_urdf()), pendubot],
                         ids=["penducobot", "pendubot"])
def test_arc_ik_geometry_matches_the_model(make):
    arm = make()
    ik = ArcIK(arm)
    data = ik.create_data([0.2])
    rng = np.random.default_rng(0)
    for th in rng.uniform(-3, 3, 10):
        q = full_q(arm, th)
        np.testing.assert_allclose(ik.position(th), arm.handle_position(q), atol=1e-12)
        col = arm.handle_jacobian(q)[:, arm.active_indices[0]]
        np.testing.assert_allclose(np.array(ik.tangent(th)) * ik.r, col, atol=1e-12)
        assert math.hypot(*ik.tangent(th)) == pytest.approx(1.0, abs=1e-14)
    # θ = θ0 + s/r: moving along the arc by s turns the joint by s/r
    (th, dth, ddth), status = solve(ik, data, 0.5, 0.2, -0.1)
    assert status == Status.OK
    assert (th, dth, ddth) == pytest.approx((0.2 + 0.5 / ik.r, 0.2 / ik.r, -0.1 / ik.r), rel=1e-15)
    # chord between the two positions equals 2 r sin(Δθ/2)
    chord = np.subtract(ik.position(th), ik.position(0.2))
    assert np.linalg.norm(chord) == pytest.approx(2 * ik.r * math.sin(0.25 / ik.r), rel=1e-12)


def test_penducobot_arc_radius_is_L():
    ik = ArcIK(PlanarArm.from_urdf(penducobot_urdf()))
    assert ik.r == pytest.approx(5.0, rel=1e-14)  # paper: ‖Ẋ‖ = L |θ̇|
    # at θ = −45° the tangent (sense of increasing θ) is (sin 45°, cos 45°)
    np.testing.assert_allclose(ik.tangent(-math.pi / 4), [math.sqrt(0.5), math.sqrt(0.5)], atol=1e-15)


def test_arc_ik_refuses_a_handle_on_the_axis():
    xml = planar_chain_urdf(1)
    with pytest.raises(UnsupportedKinematics, match="axis"):
        ArcIK(PlanarArm.from_xml(xml, handle="link1"))


@pytest.mark.parametrize("offset", [None, (0.0, 0.0, 0.15)], ids=["tip", "offset"])
def test_two_link_ik_is_exact(offset):
    arm = two_link(offset)
    # the elbow angle is q2 plus the offset's angle seen from joint2 (0.6 m along the link, offset along +z)
    elbow0 = 0.0 if offset is None else math.atan2(offset[2], 0.6)
    rng = np.random.default_rng(1)
    for _ in range(20):
        qa = rng.uniform(-1.4, 1.4, 2)
        if abs(math.sin(qa[1] + elbow0)) < 0.2:
            continue  # keep away from the singularity (and the branch switch) for the exactness check
        q = full_q(arm, qa)
        va, aa = rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)
        v, a = np.zeros(3), np.zeros(3)
        v[:2], a[:2] = va, aa
        x, xd, xdd = arm.handle_position(q), arm.handle_velocity(q, v), arm.handle_acceleration(q, v, a)
        # start the IK near the solution: it returns the branch of the current configuration
        ik = PlanarIK2(arm)
        sol, status = solve(ik, ik.create_data(qa + rng.uniform(-0.1, 0.1, 2)), *x, *xd, *xdd)
        np.testing.assert_allclose(sol[:2], qa, atol=1e-10)
        np.testing.assert_allclose(sol[2:4], va, atol=1e-9)
        np.testing.assert_allclose(sol[4:], aa, atol=1e-8)
        assert status == Status.OK


def test_two_link_ik_keeps_its_branch_and_its_turns():
    arm = two_link()
    for elbow in (0.6, -0.6):
        ik = PlanarIK2(arm)
        data = ik.create_data([2 * math.pi + 0.1, elbow])  # one full turn on joint1: kept
        for t in np.linspace(0, 1, 50):
            qa = np.array([2 * math.pi + 0.1 + 0.5 * t, elbow * (1 - 0.5 * t)])
            x = arm.handle_position(full_q(arm, qa))
            sol, _ = solve(ik, data, *x, 0, 0, 0, 0)
            np.testing.assert_allclose(sol[:2], qa, atol=1e-9)


def test_two_link_ik_near_and_beyond_singularities_is_finite_and_flagged():
    arm = two_link()
    ik = PlanarIK2(arm)
    data = ik.create_data([0.1, 0.3])
    for target in [(1.5, 0.0), (3.0, 1.0), (0.0, 0.0), (0.3, 0.0), (1.49999, 0.001)]:
        sol, status = solve(ik, data, *target, 0.2, -0.3, 1.0, 2.0)
        assert np.all(np.isfinite(sol)), target
        assert status == Status.IK_SINGULAR, target
    # out of reach: the arm points at the target, stretched
    sol, _ = solve(ik, data, 3.0, 3.0, 0, 0, 0, 0)
    np.testing.assert_allclose(arm.handle_position(full_q(arm, sol[:2])), np.array([3.0, 3.0]) / math.hypot(3, 3)
                               * 1.5, atol=1e-9)
    # velocity commands through the singular direction stay bounded
    assert max(abs(s) for s in sol) < 1e3


@pytest.mark.parametrize("make", [
    lambda: PlanarArm.from_xml(planar_chain_urdf(3, link_lengths=[0.8, 0.6, 0.5])),
    lambda: two_link((0.0, 0.0, 0.15)),
    lambda: PlanarArm.from_urdf(penducobot_urdf()),
    pendubot,
], ids=["3-joint", "2-joint offset", "penducobot", "pendubot"])
def test_planar_chain_kinematics_match_pinocchio(make):
    arm = make()
    chain = PlanarChain(arm)
    act = list(arm.active_indices)
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = rng.uniform(-2, 2, arm.n)
        v = rng.uniform(-1, 1, arm.n)
        v[arm.passive_index] = 0.0
        x, J, drift = chain.kinematics(q[act], v[act])
        np.testing.assert_allclose(x, arm.handle_position(q), atol=1e-12)
        np.testing.assert_allclose(chain.position(q[act]), x, atol=1e-15)
        np.testing.assert_allclose(J, arm.handle_jacobian(q)[:, act], atol=1e-12)
        np.testing.assert_allclose(chain.jacobian(q[act]), J, atol=1e-15)
        np.testing.assert_allclose(drift, arm.handle_acceleration(q, v, np.zeros(arm.n)), atol=1e-12)
        f = rng.uniform(-5, 5, 2)
        np.testing.assert_allclose(chain.joint_torque(q[act], f), (arm.handle_jacobian(q).T @ f)[act],
                                   atol=1e-12)


def circle(t, c=(0.9, -0.6), rad=0.25, w=1.0):
    x = c[0] + rad * math.cos(w * t)
    y = c[1] + rad * math.sin(w * t)
    return x, y, -rad * w * math.sin(w * t), rad * w * math.cos(w * t), -rad * w * w * math.cos(w * t), \
        -rad * w * w * math.sin(w * t)


def test_redundant_ik_tracks_a_circle_and_holds_the_posture():
    arm = PlanarArm.from_xml(planar_chain_urdf(3, link_lengths=[0.8, 0.6, 0.5]))
    dt = 1e-3
    q0 = np.array([-0.3, -0.6, 0.4])
    x0 = arm.handle_position(full_q(arm, q0))
    # start the circle at the arm's IP (centre shifted so that circle(0) = x0), with the IK's state at the
    # circle's initial velocity (minimum-norm joint velocity from numpy's pseudo-inverse)
    c = (x0[0] - 0.25, x0[1])
    v0 = np.linalg.pinv(arm.handle_jacobian(full_q(arm, q0))[:, :3]) @ np.array(circle(0.0, c)[2:4])
    ik = RedundantIK(arm, dt)
    data = ik.create_data(q0)
    ik.reset(data, q0, v0)
    errs = []
    for k in range(4000):
        t = k * dt
        target = circle(t, c)
        sol, status = solve(ik, data, *target)
        q, v, a = sol[:3], sol[3:6], sol[6:]
        assert np.all(np.isfinite(q)) and np.all(np.isfinite(a))
        x = arm.handle_position(full_q(arm, q))
        errs.append(math.hypot(x[0] - target[0], x[1] - target[1]))
        assert status == Status.OK
    assert max(errs) < 1e-5  # m, second-order CLIK at 1 kHz with ω = 30 rad/s
    # the triple is consistent: the state advances with the returned acceleration
    np.testing.assert_allclose(data.q, q + dt * v + 0.5 * dt * dt * a, atol=1e-15)
    np.testing.assert_allclose(data.v, v + dt * a, atol=1e-15)


def test_redundant_ik_null_space_posture_converges_without_moving_the_ip():
    arm = PlanarArm.from_xml(planar_chain_urdf(3, link_lengths=[0.8, 0.6, 0.5]))
    q0 = np.array([-0.3, -0.6, 0.4])
    x0 = arm.handle_position(full_q(arm, q0))
    posture = np.array([-0.1, -1.0, 0.6])
    ik = RedundantIK(arm, 1e-3, IKParams(posture=posture))
    data = ik.create_data(q0)
    for _ in range(8000):
        sol, _ = solve(ik, data, *x0, 0, 0, 0, 0)
    q = sol[:3]
    x = arm.handle_position(full_q(arm, q))
    assert np.linalg.norm(x - x0) < 1e-6
    # the posture error has no component left in the Jacobian's null space
    J = arm.handle_jacobian(full_q(arm, q))[:, :3]
    nvec = np.linalg.svd(J)[2][-1]
    assert abs(nvec @ (posture - q)) < 1e-4
    nvec0 = np.linalg.svd(arm.handle_jacobian(full_q(arm, q0))[:, :3])[2][-1]
    assert abs(nvec0 @ (posture - q0)) > 0.03  # it started away from the posture, in the null space


def test_redundant_ik_out_of_reach_is_finite_and_flagged():
    arm = PlanarArm.from_xml(planar_chain_urdf(3))
    ik = RedundantIK(arm, 1e-3)
    data = ik.create_data([0.2, 0.3, -0.2])
    flagged = False
    for _ in range(3000):
        sol, status = solve(ik, data, 5.0, 1.0, 0.3, 0.0, 0.0, 0.0)
        q, v = sol[:3], sol[3:6]
        assert np.all(np.isfinite(sol))
        flagged |= status == Status.IK_SINGULAR
    assert flagged
    x = arm.handle_position(full_q(arm, q))
    # stretched out (reach 3 m), roughly towards the target
    assert np.linalg.norm(x) == pytest.approx(3.0, abs=0.01)
    assert math.atan2(x[1], x[0]) == pytest.approx(math.atan2(1.0, 5.0), abs=0.05)
    assert np.max(np.abs(v)) < 0.1  # and it came to rest instead of winding up


def test_make_ik_picks_the_case():
    assert isinstance(make_ik(PlanarArm.from_urdf(penducobot_urdf()), [0.0], 1e-3), ArcIK)
    assert isinstance(make_ik(two_link(), [0.1, 0.2], 1e-3), PlanarIK2)
    assert isinstance(make_ik(two_link(), [0.1, 0.2], 1e-3, exact=False), RedundantIK)
    assert isinstance(make_ik(PlanarArm.from_xml(planar_chain_urdf(3)), [0, 0, 0], 1e-3), RedundantIK)
    with pytest.raises(InvalidParameter):
        IKParams(threshold=0.0)
    with pytest.raises(InvalidParameter):
        RedundantIK(PlanarArm.from_xml(planar_chain_urdf(3)), 1e-3).create_data([0, 0])
    with pytest.raises(InvalidParameter):
        make_ik(PlanarArm.from_xml(planar_chain_urdf(3)), [0, 0], 1e-3)


def test_damped_pseudo_inverse_against_numpy():
    """``Jᵀ (J Jᵀ + λ² I)⁻¹``: numpy's pseudo-inverse at λ = 0 (full rank), the equivalent
    ``(Jᵀ J + λ² I)⁻¹ Jᵀ`` otherwise (to 1e-12, these matrices being well conditioned)."""
    from comanip.control.kinematics import damped_pseudo_inverse

    rng = np.random.default_rng(5)
    for na in (1, 2, 3, 8):
        J = rng.uniform(-1, 1, (2, na))
        if na >= 2:
            np.testing.assert_allclose(damped_pseudo_inverse(J, 0.0), np.linalg.pinv(J), atol=1e-12)
        lam2 = 0.3
        np.testing.assert_allclose(damped_pseudo_inverse(J, lam2),
                                   np.linalg.solve(J.T @ J + lam2 * np.eye(na), J.T), atol=1e-12)


def test_arc_tangent_is_the_chain_jacobian_over_the_radius():
    arm = PlanarArm.from_urdf(penducobot_urdf())
    ik = ArcIK(arm)
    for th in (-1.0, 0.0, 0.4):
        np.testing.assert_allclose(ik.tangent(th) * ik.r, ik.chain.jacobian(np.array([th]))[:, 0], atol=1e-15)
