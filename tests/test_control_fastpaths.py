"""The per-cycle fast paths against plain formulas and the general code paths.

The controller's cycle is written for speed (index loops over lists, outputs written by ``struct.pack_into``,
steady-state paths of the feedforward, a cached flat view in the schedule). These tests recompute each
piece the plain way — numpy, the general code path — and ask for the same numbers.
"""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np
import pytest

from comanip.control import Controller, ControllerParams, GainSchedule, ScheduleSpec
from comanip.control.feedforward import Feedforward
from comanip.control.ik import IKParams, PlanarChain, RedundantIK
from comanip.data import penducobot_urdf
from comanip.exceptions import ComanipWarning
from comanip.model import PlanarArm
from comanip.model.chains import planar_chain_urdf
from comanip.otg import OTGParams
from comanip.sim.plant import NonlinearPlant

DT = 1e-3


def branch_arm() -> PlanarArm:
    """Two active joints with the load hanging from the first link: the passive joint is the model's second."""
    xml = planar_chain_urdf(2).replace(
        '<joint name="load_joint" type="revolute">\n    <parent link="link2"/>',
        '<joint name="a_load_joint" type="revolute">\n    <parent link="link1"/>',
    )
    arm = PlanarArm.from_xml(xml)
    assert arm.passive_index == 1
    return arm


def plain_ik_acceleration(ik: RedundantIK, target) -> tuple[np.ndarray, bool]:
    """q̈ of the redundant IK's docstring, in numpy, from the IK's current state."""
    x, y, vx, vy, ax, ay = target
    q, v = np.array(ik.q), np.array(ik.v)
    px, py, jx, jy, dx0, dy0 = ik.chain.evaluate(list(q), list(v))
    J = np.array([jx, jy])
    p = ik._kn * (np.array(ik.posture) - q) - ik._dn * v
    e = np.array([x - px, y - py])
    ev = np.array([vx, vy]) - J @ v
    emax = ik._emax
    if np.hypot(*e) > emax:
        e *= emax / np.hypot(*e)
    if np.hypot(*ev) > ik._kp_sqrt * emax:
        ev *= ik._kp_sqrt * emax / np.hypot(*ev)
    t = np.array([ax, ay]) - np.array([dx0, dy0]) + ik._kd * ev + ik._kp * e
    JJ = J @ J.T
    smin2 = np.linalg.eigvalsh(JJ)[0]
    s0 = ik._sig0
    singular = smin2 < s0 * s0
    lam2 = max(ik._lam_max**2 * (1.0 - smin2 / s0**2), 1e-12 * ik.reach**2) if singular else 0.0
    W = np.linalg.inv(JJ + lam2 * np.eye(2))
    return p + J.T @ W @ (t - J @ p), bool(singular)


def test_redundant_ik_is_the_plain_formula():
    arm = PlanarArm.from_xml(planar_chain_urdf(3, link_lengths=[0.8, 0.6, 0.5]))
    ik = RedundantIK(arm, [-0.3, -0.6, 0.4], DT, IKParams(posture=[-0.1, -1.0, 0.6]))
    x0, y0 = ik.position(ik.q)
    bx, by = ik.chain.base
    r0, a0 = math.hypot(x0 - bx, y0 - by), math.atan2(y0 - by, x0 - bx)
    flags = set()
    clamped = False
    for k in range(3000):
        t = k * DT
        # a spiral about the base out beyond the reach (1.9 m) and back: regular, damped and clamped cycles
        r = r0 + (2.0 - r0) * math.sin(math.pi * k / 3000) ** 2
        c, s = math.cos(a0 + t), math.sin(a0 + t)
        target = (bx + r * c, by + r * s, -r * s, r * c, -r * c, -r * s)
        expected, singular = plain_ik_acceleration(ik, target)
        q_prev, v_prev = list(ik.q), list(ik.v)
        q, v, a = ik.solve(*target)
        assert q == q_prev and v == v_prev  # the returned reference is the state at this sample
        np.testing.assert_allclose(a, expected, rtol=1e-9, atol=1e-9 * max(1.0, float(np.max(np.abs(expected)))))
        assert ik.singular == singular
        flags.add(singular)
        clamped |= ik.task_error > ik._emax
        np.testing.assert_array_equal(ik.q, np.array(q) + DT * np.array(v) + 0.5 * DT * DT * np.array(a))
        np.testing.assert_array_equal(ik.v, np.array(v) + DT * np.array(a))
    assert flags == {True, False} and clamped


def test_joint_torque_of_a_partial_chain_matches_pinocchio():
    """An active joint that does not carry the IP (the handle on the first link) has a zero column."""
    arm = PlanarArm.from_xml(planar_chain_urdf(2), handle="link1")
    chain = PlanarChain(arm)
    rng = np.random.default_rng(4)
    for _ in range(20):
        q = rng.uniform(-1.0, 1.0, arm.n)
        f = rng.normal(0.0, 5.0, 2)
        expected = (arm.handle_jacobian(q).T @ f)[list(arm.active_indices)]
        np.testing.assert_allclose(chain.joint_torque(list(q[list(arm.active_indices)]), *f), expected,
                                   rtol=1e-12, atol=1e-12)


def joint_reference(n_active: int, steps: int):
    t = np.arange(steps) * DT
    w = np.linspace(0.7, 1.3, n_active)
    q = -0.3 + 0.2 * np.sin(np.outer(t, w))
    return q, 0.2 * w * np.cos(np.outer(t, w)), -0.2 * w * w * np.sin(np.outer(t, w))


@pytest.mark.parametrize("make", [lambda: PlanarArm.from_urdf(penducobot_urdf()),
                                  lambda: PlanarArm.from_xml(planar_chain_urdf(3))])
def test_feedforward_steady_paths_equal_the_general_path(make):
    arm = make()
    na = arm.n - 1
    fast, plain = Feedforward(arm, DT), Feedforward(arm, DT)
    plain._last = False  # the general path, with index maps
    fast.reset(0.1)
    plain.reset(0.1)
    q, v, a = joint_reference(na, 800)
    for k in range(len(q)):
        u_fast = fast.update(list(q[k]), list(v[k]), list(a[k]))
        u_plain = plain.update(list(q[k]), list(v[k]), list(a[k]))
        assert u_fast == u_plain
        np.testing.assert_array_equal(fast.q_ref, plain.q_ref)
        np.testing.assert_array_equal(fast.v_ref, plain.v_ref)
        assert fast.ref_list == plain.ref_list
        assert fast.a_passive == plain.a_passive
    if na == 1:
        fast1, plain1 = Feedforward(arm, DT), Feedforward(arm, DT)
        plain1._last = False
        for k in range(len(q)):
            assert fast1.update1(q[k, 0], v[k, 0], a[k, 0]) == plain1.update1(q[k, 0], v[k, 0], a[k, 0])
            np.testing.assert_array_equal(fast1.q_ref, plain1.q_ref)
            np.testing.assert_array_equal(fast1.v_ref, plain1.v_ref)


def plain_multilinear(axes, gains, x):
    """Σ over the cell's corners of the product of the 1-D hat weights (clamped to the grid)."""
    idx, wts = [], []
    for br, xi in zip(axes, x):
        br = np.asarray(br)
        if len(br) == 1:
            idx.append([0])
            wts.append([1.0])
            continue
        xi = min(max(xi, br[0]), br[-1])
        i = min(int(np.searchsorted(br, xi, side="right")) - 1, len(br) - 2)
        w = (xi - br[i]) / (br[i + 1] - br[i])
        idx.append([i, i + 1])
        wts.append([1.0 - w, w])
    out = np.zeros(gains.shape[len(axes):])
    for corner in itertools.product(*[range(len(i)) for i in idx]):
        weight = math.prod(wts[b][c] for b, c in enumerate(corner))
        out += weight * gains[tuple(idx[b][c] for b, c in enumerate(corner))]
    return out


def test_gain_into_is_the_plain_multilinear_interpolation():
    axes = [[-1.0, -0.2, 0.5, 1.0], [0.3], [0.0, 0.1, 0.4], [-2.0, 2.0]]
    rng = np.random.default_rng(7)
    gains = rng.standard_normal((4, 1, 3, 2, 2, 5))
    sched = GainSchedule(axes, gains, state_names=tuple("abcde"), discrete=False, dt=None)
    out_a, out_b = np.zeros((2, 5)), np.zeros((2, 5))
    for k in range(200):
        x = rng.uniform([-1.3, 0.0, -0.1, -2.5], [1.3, 0.6, 0.5, 2.5])
        out = out_a if k % 3 else out_b  # the same array again (its flat view is kept) or another one
        got = sched.gain_into(list(x), out)
        assert got is out
        np.testing.assert_allclose(out, plain_multilinear(axes, gains, x), rtol=1e-13, atol=1e-13)
        inside = all(a[0] <= xi <= a[-1] for a, xi in zip(axes, x) if len(a) > 1)
        assert sched.clamped == (not inside)
    np.testing.assert_array_equal(sched.gain(x), out)


def wrap(x):
    return (x + np.pi) % (2.0 * np.pi) - np.pi


@pytest.mark.parametrize("make, q0", [(lambda: PlanarArm.from_xml(planar_chain_urdf(3)), [-0.6, -0.3, 0.3]),
                                      (branch_arm, [-0.6, 0.3])])
def test_several_joint_outputs_are_the_control_law(make, q0):
    """Every output of the cycle recomputed from the others, the schedule and Pinocchio, along a closed loop."""
    arm = make()
    n, na = arm.n, arm.n - 1
    act = list(arm.active_indices)
    order = [*act, arm.passive_index]
    Q, R = [1e4] * na + [1.0] + [10.0] * n, [1e-4] * na
    params = ControllerParams(otg=OTGParams(v0=0.25, dt=DT), Q=Q, R=R, schedule_hold=0.0,
                              schedule=ScheduleSpec(points=3, tol=None))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        ctrl = Controller(arm, params, q0=q0)
    plant = NonlinearPlant(arm, DT, substeps=2)
    plant.reset(ctrl.q0)
    lim = np.asarray(arm.effort_limit)[act]
    sat = 0
    for k in range(1500):
        t = k * DT
        f = np.array([8.0 * math.sin(2.0 * math.pi * t / 4.0), 6.0 * math.cos(2.0 * math.pi * t / 5.0)])
        q, v = plant.q.copy(), plant.v.copy()
        out = ctrl.update(t, q, v, f)
        np.testing.assert_allclose(out.error, wrap(q - out.q_ref), rtol=0, atol=1e-15)
        np.testing.assert_array_equal(out.v_error, v - out.v_ref)
        x_err = np.concatenate([out.error[order], out.v_error[order]])
        K = ctrl.schedule.gain(out.q_ref[act])
        np.testing.assert_allclose(out.u_fb, K @ x_err, rtol=1e-12, atol=1e-12 * float(np.max(np.abs(K @ x_err))))
        np.testing.assert_array_equal(out.u, out.u_ff + out.u_fb)
        np.testing.assert_allclose(out.operator_torque, (arm.handle_jacobian(q).T @ f)[act], rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_array_equal(out.tau, np.clip(out.u - out.operator_torque, -lim, lim))
        assert out.saturated == bool(np.any(np.abs(out.u - out.operator_torque) > lim))
        sat += out.saturated
        plant.step(out.tau, f)
    assert ctrl.saturation_count == sat
