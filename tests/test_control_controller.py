"""The controller: one update per period, closed loop with the simulator's plant, outputs and limits."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from comanip.control import ControllerModel, ControllerParams, GainSchedule, ScheduleSpec, Status
from comanip.control.ik import PlanarIK2, RedundantIK
from comanip.data import penducobot_urdf
from comanip.exceptions import ComanipWarning, InvalidParameter
from comanip.model import PlanarArm
from comanip.model.chains import planar_chain_urdf
from comanip.otg import OTGParams, Phase
from comanip.sim.plant import NonlinearPlant

DT = 1e-3
THETA0 = math.radians(-45.0)
Q1, R1 = (1.0, 1e-11, 1e-8, 1e-1), 1e-9
Q2, R2 = (1e4, 1e-6, 1e-3, 1e-3), 1e-9

# a 2-active-joint arm whose passive joint sits in the middle of the model's joint order (j1, a_swing, z2)
MID_URDF = """<?xml version="1.0"?>
<robot name="middle_passive">
  <link name="base"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/><origin xyz="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-1.5" upper="1.5" effort="400" velocity="2"/><dynamics damping="0.3"/>
  </joint>
  <link name="l1"><inertial><origin xyz="0.5 0 0"/><mass value="3"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.25" iyz="0" izz="0.25"/></inertial></link>
  <joint name="a_swing" type="revolute">
    <parent link="l1"/><child link="a_bar"/><origin xyz="0.6 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-3.14" upper="3.14" effort="0" velocity="10"/><dynamics damping="0.5"/>
  </joint>
  <link name="a_bar"><inertial><origin xyz="0 0 -0.4"/><mass value="2"/>
    <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
  <joint name="z2" type="revolute">
    <parent link="l1"/><child link="z_l2"/><origin xyz="1 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-1.5" upper="1.5" effort="200" velocity="2"/><dynamics damping="0.3"/>
  </joint>
  <link name="z_l2"><inertial><origin xyz="0.4 0 0"/><mass value="2"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
  <joint name="hj" type="fixed"><parent link="z_l2"/><child link="handle"/><origin xyz="0.8 0 0"/></joint>
  <link name="handle"/>
</robot>
"""


@pytest.fixture(scope="module")
def pend():
    return PlanarArm.from_urdf(penducobot_urdf())


@pytest.fixture(scope="module")
def pend_schedule(pend):
    return GainSchedule.build(pend, Q1, R1, dt=DT, discrete=True)


def tangent_force(theta: float, f: float) -> np.ndarray:
    """A push of signed magnitude f along the penducobot's tangent at θ (the sense of increasing θ)."""
    return np.array([-math.sin(theta) * f, math.cos(theta) * f])


class Loop:
    """One run of a controller model: its data, input and output, and a period with the old call's arguments."""

    def __init__(self, model):
        self.model = model
        self.data = model.create_data()
        self.inp, self.out = model.create_input(self.data), model.create_output(self.data)

    def update(self, t, q, v, force=None, fresh=True):
        self.inp.t, self.inp.fresh = t, fresh
        self.inp.q[:], self.inp.v[:] = q, v
        self.inp.force[:] = 0.0 if force is None else force
        self.model.update(self.data, self.inp, self.out)
        return self.out


def build(arm, params, q0=None):
    return Loop(ControllerModel.build(arm, params, q0=q0, backend="python"))


def run(ctrl, plant, seconds, force_fn):
    outs = []
    for k in range(round(seconds / DT)):
        t = k * DT
        f = force_fn(t, plant)
        out = ctrl.update(t, plant.q, plant.v, f)
        snap = out.copy()  # the task record inside is copied too
        outs.append((plant.q.copy(), snap))
        plant.step(out.tau, f)
    return outs


def test_penducobot_closed_loop_tracks_the_paper_scenario(pend, pend_schedule):
    ctrl = build(pend, ControllerParams(otg=OTGParams(v0=0.25), Q=Q1, R=R1, schedule=pend_schedule), q0=[THETA0])
    np.testing.assert_allclose(ctrl.model.q0, [THETA0, -THETA0], atol=1e-12)  # the load hangs still
    plant = NonlinearPlant(pend, DT, substeps=2)
    plant.reset(ctrl.model.q0 + np.array([0.01, -0.02]))  # start off the reference: the feedback must bring it back
    forces = []

    def push(t, p):
        forces.append(ctrl.data.otg.force)  # the generator's filtered force of the previous period
        return tangent_force(p.q[0], 8.0 * math.sin(2 * math.pi * t / 4.0))

    outs = run(ctrl, plant, 10.0, push)
    forces = [*forces[1:], ctrl.data.otg.force]  # each period's own
    phases = {Phase(o.task.phase) for _, o in outs}
    assert phases == {Phase.STOP, Phase.RISE, Phase.CRUISE, Phase.FALL}
    err = np.array([o.error for _, o in outs])
    assert np.abs(err[0]).max() >= 0.01
    assert np.abs(err[-2000:]).max() < 1e-4  # rad, over the last 2 s (the arm and the load moving)
    ref = np.array([o.q_ref for _, o in outs])
    assert np.ptp(ref[:, 0]) > 0.04 and np.ptp(ref[:, 1]) > 0.02
    assert not any(o.status for _, o in outs)  # no saturation, singularity, clamping or invalid measurement
    # the arm moves the way it is pushed: the reference velocity has the sense of the force while in motion
    for (_, o), f in zip(outs, forces):
        if o.task.phase == Phase.CRUISE:
            assert np.sign(o.v_ref[0]) == np.sign(f)


def test_output_is_the_control_law(pend, pend_schedule):
    """U = U_d + K (x − x_d), τ = U − (Jᵀ F)_a: recomputed here from the schedule and the model."""
    ctrl = build(pend, ControllerParams(otg=OTGParams(), Q=Q1, R=R1, schedule=pend_schedule), q0=[THETA0])
    q = np.array([THETA0 + 0.003, -THETA0 - 0.01])
    v = np.array([0.02, -0.05])
    F = np.array([1.5, -2.0])  # below the thresholds: the reference stays put
    out = ctrl.update(0.0, q, v, F)
    x_err = np.concatenate([q - out.q_ref, v - out.v_ref])  # control order = model order here
    K = pend_schedule.gain([out.q_ref[0]])
    np.testing.assert_allclose(out.error, q - out.q_ref, atol=1e-15)
    np.testing.assert_allclose(out.u_fb, K @ x_err, rtol=1e-12)
    np.testing.assert_allclose(out.u, out.u_ff + out.u_fb, rtol=1e-15)
    jtf = (pend.handle_jacobian(q).T @ F)[0]
    np.testing.assert_allclose(out.operator_torque, [jtf], rtol=1e-12)
    np.testing.assert_allclose(out.tau, out.u - jtf, rtol=1e-15)
    # at rest at the reference, U_d is the holding torque
    np.testing.assert_allclose(out.u_ff, pend.hanging_equilibrium([THETA0]).active_torque, rtol=1e-9)
    # without compensation the operator's torque is left in the command
    ctrl2 = build(pend, ControllerParams(otg=OTGParams(), Q=Q1, R=R1, schedule=pend_schedule,
                                         compensate_operator=False), q0=[THETA0])
    np.testing.assert_allclose(ctrl2.update(0.0, q, v, F).tau, out.u, rtol=1e-15)


def test_saturation_to_the_urdf_effort_limit(pend_schedule):
    xml = penducobot_urdf().read_text().replace('effort="1000"', 'effort="150"')  # holding needs ~229 N·m
    arm = PlanarArm.from_xml(xml)
    ctrl = build(arm, ControllerParams(otg=OTGParams(), Q=Q1, R=R1, schedule=pend_schedule), q0=[THETA0])
    out = ctrl.update(0.0, np.array(ctrl.model.q0), np.zeros(2), None)
    assert out.status & Status.SATURATED and out.tau[0] == pytest.approx(150.0)
    assert abs(out.u[0]) > 150.0
    assert ctrl.data.saturation_count == 1
    ctrl_free = build(arm, ControllerParams(otg=OTGParams(), Q=Q1, R=R1, schedule=pend_schedule,
                                            saturate=False), q0=[THETA0])
    out = ctrl_free.update(0.0, np.array(ctrl.model.q0), np.zeros(2), None)
    assert not out.status & Status.SATURATED and out.tau[0] == pytest.approx(out.u[0])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_invalid_measurement_drops_the_feedback(pend, pend_schedule, bad):
    ctrl = build(pend, ControllerParams(otg=OTGParams(), Q=Q1, R=R1, schedule=pend_schedule), q0=[THETA0])
    out = ctrl.update(0.0, np.array([bad, 0.0]), np.zeros(2), np.zeros(2))
    assert out.status & Status.MEASUREMENT_INVALID
    assert np.all(np.isfinite(out.tau)) and out.u_fb[0] == 0.0
    assert out.tau[0] == pytest.approx(out.u_ff[0])


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_invalid_measured_angle_of_a_chain_drops_the_feedback(bad):
    arm = PlanarArm.from_xml(planar_chain_urdf(3))
    q0 = np.array([-0.4, -0.6, 0.9])
    params = ControllerParams(otg=OTGParams(v0=0.2), Q=[1e4] * 3 + [1.0] + [10.0] * 4, R=[1e-4] * 3,
                              schedule=ScheduleSpec.single(q0))
    ctrl = build(arm, params, q0=q0)
    q = np.array(ctrl.model.q0)
    q[1] = bad
    out = ctrl.update(0.0, q, np.zeros(arm.n), np.array([6.0, 3.0]))
    assert out.status & Status.MEASUREMENT_INVALID
    assert np.all(np.isfinite(out.tau)) and np.all(out.u_fb == 0.0)
    np.testing.assert_allclose(out.tau, out.u_ff, rtol=1e-12)


def test_reset_starts_again(pend, pend_schedule):
    ctrl = build(pend, ControllerParams(otg=OTGParams(), Q=Q1, R=R1, schedule=pend_schedule), q0=[THETA0])
    q = np.array(ctrl.model.q0)
    for k in range(1500):
        ctrl.update(k * DT, q, np.zeros(2), tangent_force(q[0], 10.0))
    assert ctrl.out.q_ref[0] > THETA0 + 1e-3 and ctrl.out.task.phase != Phase.STOP
    ctrl.model.reset(ctrl.data, [-0.3])
    np.testing.assert_allclose(ctrl.data.q0, pend.hanging_equilibrium([-0.3]).q, atol=1e-12)
    out = ctrl.update(0.0, np.array(ctrl.data.q0), np.zeros(2), None)
    assert out.task.phase == Phase.STOP
    np.testing.assert_allclose(out.q_ref, pend.hanging_equilibrium([-0.3]).q, atol=1e-12)
    snap = out.copy()
    ctrl.update(DT, np.array(ctrl.data.q0), np.zeros(2), None)
    assert snap.tau is not out.tau
    assert snap.task is not out.task and snap.task.position is not out.task.position  # nested records copied


@pytest.mark.parametrize("n_active", [3])
def test_three_joint_arm_moves_along_the_push(n_active):
    arm = PlanarArm.from_xml(planar_chain_urdf(n_active))
    q0 = np.array([-0.4, -0.6, 0.9])  # bent: the Jacobian's smallest singular value is ~0.5 m
    params = ControllerParams(
        otg=OTGParams(v0=0.2), Q=[1e4] * 3 + [1.0] + [10.0] * 4, R=[1e-4] * 3,
        schedule=ScheduleSpec(points=3, lower=q0 - 0.5, upper=q0 + 0.5, tol=None),
    )
    ctrl = build(arm, params, q0=q0)
    assert isinstance(ctrl.model.ik, RedundantIK)
    plant = NonlinearPlant(arm, DT, substeps=2)
    plant.reset(ctrl.model.q0)
    push = np.array([6.0, 3.0])  # a constant push, above the 4.475 N threshold, down-right
    outs = run(ctrl, plant, 2.5, lambda t, p: push if t < 1.5 else np.zeros(2))
    x0 = arm.handle_position(ctrl.model.q0)
    x1 = arm.handle_position(plant.q)
    moved = x1 - x0
    # transparency: the IP moved along the force (collinear, same sense), and stopped after release
    assert np.linalg.norm(moved) > 0.2
    cos = moved @ push / (np.linalg.norm(moved) * np.linalg.norm(push))
    assert cos > 0.999
    assert outs[-1][1].task.phase == Phase.STOP
    assert np.abs(np.array([o.error for _, o in outs[500:]])).max() < 1e-3
    assert not any(o.status & Status.IK_SINGULAR for _, o in outs)


def test_passive_joint_in_the_middle_of_the_model():
    arm = PlanarArm.from_xml(MID_URDF)
    assert arm.passive_index == 1
    q0 = np.array([-0.5, 0.4])
    ctrl = build(arm, ControllerParams(otg=OTGParams(v0=0.15), Q=[1e4, 1e4, 1e3, 10.0, 10.0, 100.0],
                                       R=[1e-3, 1e-3], schedule=ScheduleSpec.single(q0)), q0=q0)
    assert isinstance(ctrl.model.ik, PlanarIK2)
    assert ctrl.model.state_names == ("j1", "z2", "a_swing", "j1_dot", "z2_dot", "a_swing_dot")
    plant = NonlinearPlant(arm, DT, substeps=2)
    plant.reset(ctrl.model.q0 + np.array([0.01, 0.02, -0.01]))
    outs = run(ctrl, plant, 3.0, lambda t, p: np.array([0.0, 6.0]) if t < 1.0 else np.zeros(2))
    err = np.abs(np.array([o.error for _, o in outs]))
    # the active joints track; the load's swing error, excited by the start off the reference and the push,
    # decays (the arm is stiffly weighted, so it damps the swing slowly)
    assert err[-500:, [0, 2]].max() < 2e-3
    assert err[-500:, 1].max() < 0.5 * err[1000:1500, 1].max() and err[-500:, 1].max() < 5e-3
    assert not any(o.status & Status.IK_SINGULAR for _, o in outs)
    assert np.ptp(np.array([o.q_ref for _, o in outs])[:, 1]) > 1e-3  # the load swung


def test_two_joint_arm_out_of_reach_is_flagged_and_finite():
    arm = PlanarArm.from_xml(planar_chain_urdf(2, link_lengths=[0.5, 0.4]))
    ctrl = build(arm, ControllerParams(otg=OTGParams(v0=0.25), Q=[1e3, 1e3, 1.0, 1.0, 1.0, 1.0],
                                       R=[1e-3, 1e-3], schedule=ScheduleSpec.single([-0.3, 0.6])), q0=[-0.3, 0.6])
    q = np.array(ctrl.model.q0)
    flagged = False
    for k in range(4000):  # 4 s at 0.25 m/s: the reference leaves the 0.9 m reach
        out = ctrl.update(k * DT, q, np.zeros(3), np.array([8.0, 0.0]))
        assert np.all(np.isfinite(out.tau)) and np.all(np.isfinite(out.q_ref))
        flagged |= bool(out.status & Status.IK_SINGULAR)
    assert flagged


def test_parameters_are_validated(pend, pend_schedule):
    otg = OTGParams()
    with pytest.raises(InvalidParameter, match="otg"):
        ControllerParams(otg=None, Q=Q1, R=R1)  # type: ignore[arg-type]
    with pytest.raises(InvalidParameter, match="dt"):
        ControllerParams(otg=otg, Q=Q1, R=R1, dt=2e-3)
    with pytest.raises(InvalidParameter, match="Q"):
        ControllerParams(otg=otg, Q=[1.0, math.nan, 1.0, 1.0], R=R1)
    with pytest.raises(InvalidParameter, match="schedule"):
        ControllerParams(otg=otg, Q=Q1, R=R1, schedule="grid")  # type: ignore[arg-type]
    with pytest.raises(InvalidParameter, match="discrete"):
        ControllerParams(otg=otg, Q=Q1, R=R1, discrete=1)  # type: ignore[arg-type]
    with pytest.raises(InvalidParameter, match="Q"):
        ControllerModel.build(pend, ControllerParams(otg=otg, Q=[1.0, 1.0], R=R1))
    with pytest.raises(InvalidParameter, match="q0"):
        ControllerModel.build(pend, ControllerParams(otg=otg, Q=Q1, R=R1, schedule=pend_schedule), q0=[0.0, 0.0, 0.0])
    with pytest.raises(InvalidParameter, match="schedule"):  # continuous params, discrete schedule
        ControllerModel.build(pend, ControllerParams(otg=otg, Q=Q1, R=R1, schedule=pend_schedule, discrete=False))
    with pytest.raises(InvalidParameter, match="backend"):
        ControllerModel.build(pend, ControllerParams(otg=otg, Q=Q1, R=R1, schedule=pend_schedule), backend="fast")


def test_many_active_joints_default_to_a_single_design_point():
    arm = PlanarArm.from_xml(planar_chain_urdf(5))
    with pytest.warns(ComanipWarning, match="single design point"):
        ctrl = ControllerModel.build(arm, ControllerParams(otg=OTGParams(), Q=1.0, R=1e-3), q0=[-0.3] * 5)
    assert ctrl.schedule.size == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", ComanipWarning)
        ControllerModel.build(arm, ControllerParams(otg=OTGParams(), Q=1.0, R=1e-3, schedule=ScheduleSpec.single()),
                              q0=[-0.3] * 5)


def test_backend_choice(pend, pend_schedule):
    import importlib.util

    from comanip.control import BackendUnavailable

    params = ControllerParams(otg=OTGParams(), Q=Q1, R=R1, schedule=pend_schedule)
    assert ControllerModel.build(pend, params, q0=[THETA0], backend="python").backend == "python"
    if importlib.util.find_spec("comanip.control.native_backend") is None:  # until the compiled backend exists
        assert ControllerModel.build(pend, params, q0=[THETA0]).backend == "python"  # auto
        with pytest.raises(BackendUnavailable, match="backend='python'"):
            ControllerModel.build(pend, params, q0=[THETA0], backend="native")


def test_the_held_gain_is_the_interpolant_within_the_hold(pend, pend_schedule):
    """The gain is interpolated again once the active reference moves by more than the hold; between, it is the
    one interpolated last, and differs from the interpolant at the reference by at most the hold's share."""
    ctrl = build(pend, ControllerParams(otg=OTGParams(v0=0.25), Q=Q1, R=R1, schedule=pend_schedule), q0=[THETA0])
    hold = ctrl.model.hold
    assert hold[0] == pytest.approx(0.01 * np.min(np.diff(pend_schedule.axes[0])))
    q = np.array(ctrl.model.q0)
    jump = np.max(np.abs(np.diff(pend_schedule.gains, axis=0)))
    for k in range(3000):
        out = ctrl.update(k * DT, q, np.zeros(2), tangent_force(q[0], 10.0))
        K_exact = pend_schedule.gain(out.q_ref[:1])
        assert abs(ctrl.data.schedule.at[0] - out.q_ref[0]) <= hold[0]
        assert np.max(np.abs(ctrl.data.K - K_exact)) <= 0.01 * jump * (1 + 1e-9)
