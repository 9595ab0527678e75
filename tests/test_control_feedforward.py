"""Feedforward consistency: the plant driven by U_d alone follows the whole reference.

The plant is the simulator's :class:`comanip.sim.plant.NonlinearPlant` — an independent RK4 integration of
the damped arm (4 substeps per period, far below 1e-9 rad of integration error here) that holds each command
over the control period, exactly as it will be driven by the controller. It starts at the reference's
initial state and receives U_d only (no feedback), so any inconsistency between U_d and the reference
shows up as drift.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pinocchio as pin
import pytest

from comanip.compiled import NATIVE_AVAILABLE
from comanip.control.feedforward import Feedforward
from comanip.control.linearize import linearize
from comanip.cycle import FeedforwardOutput, JointReference, TaskInput, TaskReference
from comanip.data import penducobot_urdf
from comanip.exceptions import ComanipWarning, InvalidParameter
from comanip.model import PlanarArm
from comanip.model.chains import planar_chain_urdf
from comanip.otg import OTG1D, OTGParams, Phase
from comanip.sim.plant import NonlinearPlant

DT = 1e-3
THETA0 = math.radians(-45.0)


def operator_force(t: float) -> float:
    """A sine like the paper's Fig. 7 (amplitude and period are not given there: 8 N, 4 s)."""
    return 8.0 * math.sin(2.0 * math.pi * t / 4.0)


def otg_reference(T: float = 10.0, v0: float = 0.25):
    """θ_d, θ̇_d, θ̈_d of the penducobot from the 1-D OTG (arc of the IP, r = 5 m) over T seconds."""
    arm = PlanarArm.from_urdf(penducobot_urdf())
    otg = OTG1D(OTGParams(v0=v0, dt=DT))
    data, inp, out = otg.create_data(), TaskInput(1), TaskReference(1)
    r = 5.0  # the arc's radius (checked in tests/test_control_ik.py)
    n = round(T / DT)
    ref = np.zeros((n + 1, 3))
    phases = set()
    for k in range(n + 1):
        inp.t, inp.force[0] = k * DT, operator_force(k * DT)
        otg.update(data, inp, out)
        ref[k] = THETA0 + out.position[0] / r, out.velocity[0] / r, out.acceleration[0] / r
        phases.add(Phase(out.phase).name)
    return arm, ref, phases


def feedforward(arm, q_passive, reference):
    """U_d (len, n_active) and the reference (len, n) of the feedforward along rows of (q_a, q̇_a, q̈_a)."""
    ff = Feedforward(arm, DT)
    data = ff.create_data(q_passive)
    na = arm.n - 1
    joint, out = JointReference(na), FeedforwardOutput(arm.n)
    u, q_ref = np.zeros((len(reference), na)), np.zeros((len(reference), arm.n))
    for k, row in enumerate(reference):
        joint.q[:], joint.v[:], joint.a[:] = row[:na], row[na : 2 * na], row[2 * na :]
        ff.update(data, joint, out)
        u[k], q_ref[k] = out.u, out.q_ref
    return u, q_ref


def drive(arm, q0, v0, commands):
    plant = NonlinearPlant(arm, DT, substeps=4, saturate=False)
    plant.reset(q0, v0)
    traj = [plant.q.copy()]
    for u in commands[:-1]:
        plant.step(np.atleast_1d(u))
        traj.append(plant.q.copy())
    return np.array(traj)


def test_penducobot_follows_a_10s_otg_reference_on_feedforward_alone():
    arm, ref, phases = otg_reference()
    assert phases == {"STOP", "RISE", "CRUISE", "FALL"}
    u, q_ref = feedforward(arm, -THETA0, ref)  # the load hangs straight down at φ = 45°
    qp = q_ref[:, 1]
    assert np.ptp(qp) > 0.05  # the load does swing (rad)
    assert np.ptp(ref[:, 0]) > 0.04  # and the arm moves (rad): 0.2 m of arc each way
    q = drive(arm, np.array([THETA0, -THETA0]), np.zeros(2), u)
    err_active = np.max(np.abs(q[:, 0] - ref[:, 0]))
    err_passive = np.max(np.abs(q[:, 1] - qp))
    assert err_active <= 1e-6, err_active
    assert err_passive <= 1e-6, err_passive


def test_holding_the_sample_point_torque_is_not_enough():
    """Why the midpoint scheme: the inverse dynamics at the sample, held over the period (Euler for the
    passive row), written here independently, lags the reference by half a period."""
    arm, ref, _ = otg_reference()
    model, data = arm.model, arm.data
    D = np.asarray(arm.damping)
    qp, vp = -THETA0, 0.0
    u, qps = np.zeros(len(ref)), np.zeros(len(ref))
    for k, (th, dth, ddth) in enumerate(ref):
        q, v = np.array([th, qp]), np.array([dth, vp])
        tau0 = pin.rnea(model, data, q, v, np.array([ddth, 0.0])) + D * v
        M = pin.crba(model, data, q)
        ap = -tau0[1] / M[1, 1]
        u[k], qps[k] = tau0[0] + M[0, 1] * ap, qp
        vp += DT * ap
        qp += DT * vp
    q = drive(arm, np.array([THETA0, -THETA0]), np.zeros(2), u)
    assert np.max(np.abs(q[:, 0] - ref[:, 0])) > 1e-5
    assert np.max(np.abs(q[:, 1] - qps)) > 1e-5


def test_three_joint_arm_follows_a_joint_space_reference_on_feedforward_alone():
    """Feedforward alone can only be checked where the open loop is stable (links below the horizontal):
    above it, with the torque held, any rounding error grows exponentially and only feedback helps."""
    arm = PlanarArm.from_xml(planar_chain_urdf(3, link_lengths=[1.0, 0.8, 0.6], masses=[6.0, 4.0, 2.0]))
    q0 = np.array([-1.0, -0.3, -0.2])
    for qa in (q0, q0 + 2 * np.array([0.3, -0.2, 0.25])):
        assert np.all(linearize(arm, qa).open_loop_poles.real < 0)
    amp, w = np.array([0.3, -0.2, 0.25]), np.array([0.8, 1.3, 1.1])
    n = 5000
    eq = arm.hanging_equilibrium(q0)
    t = np.arange(n + 1)[:, None] * DT
    # q = q0 + amp (1 − cos ωt): starts at rest, smooth
    reference = np.hstack([q0 + amp * (1 - np.cos(w * t)), amp * w * np.sin(w * t), amp * w * w * np.cos(w * t)])
    u, qref = feedforward(arm, eq.q_passive, reference)
    q = drive(arm, np.array(eq.q), np.zeros(4), u)
    err = np.max(np.abs(q - qref), axis=0)
    assert np.ptp(qref[:, 3]) > 0.05
    assert np.all(err <= 1e-6), err


def test_holding_torque_at_rest():
    """At rest at a hanging equilibrium the feedforward is the holding torque and nothing moves."""
    arm = PlanarArm.from_urdf(penducobot_urdf())
    ff = Feedforward(arm, DT)
    eq = arm.hanging_equilibrium([THETA0])
    data = ff.create_data(eq.q_passive)
    joint, out = JointReference(1), FeedforwardOutput(2)
    joint.q[0] = THETA0
    for _ in range(100):
        ff.update(data, joint, out)
    assert out.u[0] == pytest.approx(float(eq.active_torque[0]), rel=1e-12)
    assert out.q_ref[1] == pytest.approx(eq.q_passive, abs=1e-12)
    assert out.v_ref[1] == pytest.approx(0.0, abs=1e-12)


def test_invalid_period():
    with pytest.raises(InvalidParameter):
        Feedforward(PlanarArm.from_urdf(penducobot_urdf()), 0.0)


def _arm_passive_mid_chain() -> PlanarArm:
    """Three active links and the load, with the *third* link's joint passive and the handle on the second link:
    the passive joint carries an active one (the load's joint), so the passive column of M has entries below
    the passive joint as well as above it."""
    xml = planar_chain_urdf(3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)  # the load joint, now active, has no effort limit
        return PlanarArm.from_xml(xml, passive="joint3", handle="link2")


@pytest.mark.parametrize("which", ["penducobot", "chain3", "passive_mid_chain"])
def test_each_period_satisfies_the_inverse_dynamics_at_its_midpoint(which):
    """Against the whole mass matrix (crba) and the nonlinear effects: at the period's midpoint, with the passive
    acceleration the feedforward chose, the passive row of the damped dynamics has zero torque and the active
    rows are U_d (relative 1e-10)."""
    arm = {
        "penducobot": lambda: PlanarArm.from_urdf(penducobot_urdf()),
        "chain3": lambda: PlanarArm.from_xml(planar_chain_urdf(3)),
        "passive_mid_chain": _arm_passive_mid_chain,
    }[which]()
    model, pdata = arm.model, arm.model.createData()
    act, p, D = list(arm.active_indices), arm.passive_index, np.asarray(arm.damping)
    na, h = arm.n - 1, 0.5 * DT
    ff = Feedforward(arm, DT)
    data = ff.create_data(0.2, -0.1)
    joint, out = JointReference(na), FeedforwardOutput(arm.n)
    rng = np.random.default_rng(7)
    amp, w, q0 = rng.uniform(0.1, 0.4, na), rng.uniform(0.5, 2.0, na), rng.uniform(-1.0, 1.0, na)
    a_prev_active = None
    for k in range(300):
        t = k * DT
        joint.q[:] = q0 + amp * np.sin(w * t)
        joint.v[:] = amp * w * np.cos(w * t)
        joint.a[:] = -amp * w * w * np.sin(w * t)
        qp, vp, ap_prev, first = data.q_passive, data.v_passive, data.a_passive, data.first
        ff.update(data, joint, out)
        ap = data.a_passive
        jerk = np.zeros(na) if first else (joint.a - a_prev_active) / DT
        a_prev_active = joint.a.copy()
        qm, vm, am = np.zeros(arm.n), np.zeros(arm.n), np.zeros(arm.n)
        qm[act] = joint.q + h * joint.v + 0.5 * h * h * joint.a
        vm[act] = joint.v + h * joint.a + 0.5 * h * h * jerk
        am[act] = joint.a + h * jerk
        if not first:  # the first period's midpoint passive state comes from its own first evaluation
            qm[p], vm[p] = qp + h * vp + 0.5 * h * h * ap_prev, vp + h * ap_prev
            am[p] = ap
            M = pin.crba(model, pdata, qm)
            M = np.triu(M) + np.triu(M, 1).T
            tau = M @ am + pin.nonLinearEffects(model, pdata, qm, vm) + D * vm
            scale = np.max(np.abs(tau)) + 1.0
            assert abs(tau[p]) <= 1e-10 * scale
            np.testing.assert_allclose(out.u, tau[act], rtol=0, atol=1e-10 * scale)
        assert out.q_ref[p] == qp and out.v_ref[p] == vp


@pytest.mark.skipif(not NATIVE_AVAILABLE, reason="comanip was installed without C++")
def test_native_feedforward_agrees_where_the_passive_joint_carries_an_active_one():
    """The native backend's passive column of M (rnea's recursion on the passive joint's subtree) against the
    Python backend's (the gravity-free rnea), on an arm whose passive joint carries an active one: the same U_d,
    references and torques to 1e-9 of their magnitude over 500 periods."""
    from comanip.control import ControllerModel, ControllerParams, ScheduleSpec
    from comanip.otg import OTGParams

    arm = _arm_passive_mid_chain()
    q = np.array([-0.3, 0.2, 0.1, 0.3])
    params = ControllerParams(otg=OTGParams(v0=0.2), Q=[1.0] * 8, R=[1.0] * 3, schedule=ScheduleSpec.single())
    runs = {}
    for backend in ("python", "native"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ComanipWarning)
            ctrl = ControllerModel.build(arm, params, q0=q, backend=backend)
        data = ctrl.create_data()
        inp, out = ctrl.create_input(data), ctrl.create_output(data)
        rows = []
        for k in range(500):
            inp.t, inp.fresh = k * DT, True
            inp.q[:], inp.v[:], inp.force[:] = q + 0.01 * math.sin(k * DT), 0.0, (0.0, 8.0)
            ctrl.update(data, inp, out)
            rows.append(np.concatenate([out.u_ff, out.q_ref, out.v_ref, out.tau]))
        runs[backend] = np.array(rows)
    py, nat = runs["python"], runs["native"]
    assert np.ptp(py[:, 3 + 2]) > 1e-3  # the passive reference moves (rad)
    np.testing.assert_allclose(nat, py, rtol=0, atol=1e-9 * (np.max(np.abs(py)) + 1.0))
