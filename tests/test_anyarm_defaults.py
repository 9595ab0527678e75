"""Defaults derived from the model (comanip.scenario.defaults): the user gives a URDF and two names, comanip
the rest."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from comanip.control.linearize import linear_matrices
from comanip.control.schedule import DEFAULT_RANGE, exact_gain
from comanip.data import example_robot_data_urdf, shipped_urdf
from comanip.exceptions import ComanipWarning, InvalidParameter
from comanip.model import PlanarArm
from comanip.model.chains import planar_chain_urdf
from comanip.scenario import ControllerSection
from comanip.scenario.defaults import (
    default_bandwidth,
    default_goal,
    default_q_active,
    default_scenario,
    default_speed,
    default_weights,
    effective_inertia,
    schedule_range,
    swing_frequency,
)


def pendubot_path():
    return example_robot_data_urdf("double_pendulum_description", "double_pendulum_simple.urdf")


def pendubot():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        return PlanarArm.from_urdf(pendubot_path(), passive="joint2", handle="link1", handle_offset=(0, 0, 0.1))


def closed_loop_poles(arm, q_active):
    q0 = np.asarray(arm.hanging_equilibrium(q_active).q)
    Q, R = default_weights(arm, q0)
    K = exact_gain(arm, q_active, Q, R)
    A, B, _ = linear_matrices(arm, q0)
    return np.sort_complex(np.linalg.eigvals(A + B @ K))


def test_zero_effort_active_joint_is_unlimited_with_a_warning():
    with pytest.warns(ComanipWarning, match=r"'joint1' has effort limit 0.*treated as unlimited"):
        arm = PlanarArm.from_urdf(pendubot_path(), passive="joint2", handle="link1", handle_offset=(0, 0, 0.1))
    assert math.isinf(arm.effort_limit[0]) and arm.effort_limit[1] == 0.0


def test_zero_limits_take_the_stated_default_range_and_start_at_zero():
    arm = pendubot()
    lower, upper, from_urdf = schedule_range(arm)
    assert (lower, upper, from_urdf) == ([DEFAULT_RANGE[0]], [DEFAULT_RANGE[1]], [False])
    assert default_q_active(arm).tolist() == [0.0]
    # link1 upright (COMs at +z), link2 hanging down: joint2 = π
    assert arm.hanging_equilibrium([0.0]).q_passive == pytest.approx(math.pi)


def test_urdf_limits_give_the_range_and_the_middle():
    arm = PlanarArm.from_urdf(shipped_urdf("crane_2dof"))
    lower, upper, from_urdf = schedule_range(arm)
    assert from_urdf == [True, True]
    assert lower == pytest.approx([math.radians(-20), math.radians(-150)])
    assert upper == pytest.approx([math.radians(75), math.radians(-20)])
    assert default_q_active(arm) == pytest.approx([math.radians(27.5), math.radians(-85.0)])


def test_a_stretched_chain_starts_off_its_singularity():
    arm = PlanarArm.from_xml(planar_chain_urdf(3))  # limits ±90°: the middle is the chain stretched straight
    qa = default_q_active(arm)
    assert qa[0] == 0.0 and np.all(qa[1:] < 0.0) and abs(float(np.sum(qa))) <= 1.2 + 1e-12
    jac = arm.handle_jacobian(arm.configuration(qa, 0.0))[:, list(arm.active_indices)]
    assert np.linalg.svd(jac, compute_uv=False)[-1] > 0.05 * 3.0


def test_effective_inertia_is_the_schur_complement_with_the_load_free():
    arm = PlanarArm.from_urdf(shipped_urdf("crane_3dof"))
    q0 = np.asarray(arm.hanging_equilibrium(default_q_active(arm)).q)
    m = arm.mass_matrix(q0)
    p = arm.passive_index
    j = effective_inertia(arm, q0)
    for k, i in enumerate(arm.active_indices):
        assert j[k] == pytest.approx(m[i, i] - m[i, p] ** 2 / m[p, p], rel=1e-12)
        assert 0.0 < j[k] < m[i, i]


def test_weights_scale_with_the_inertia_so_the_closed_loop_does_not_change():
    # every mass and damping ×10, same geometry: A is the same, B is /10, so the default R is /100 and the
    # closed-loop poles are the same (bandwidth independent of the robot's size)
    light = PlanarArm.from_xml(planar_chain_urdf(2, masses=5.0, load_mass=2.0, damping=0.8))
    heavy = PlanarArm.from_xml(planar_chain_urdf(2, masses=50.0, load_mass=20.0, damping=8.0))
    qa = [0.3, -0.8]
    Ql, Rl = default_weights(light, qa)
    Qh, Rh = default_weights(heavy, qa)
    assert Qh == pytest.approx(Ql, rel=1e-12)
    assert np.array(Rh) == pytest.approx(np.array(Rl) / 100.0, rel=1e-9)
    pl, ph = closed_loop_poles(light, qa), closed_loop_poles(heavy, qa)
    assert ph == pytest.approx(pl, rel=1e-6, abs=1e-9)
    assert np.all(pl.real < 0.0)


@pytest.mark.parametrize("robot", ["crane_2dof", "crane_3dof", "penducobot", "pendubot"])
def test_default_gains_stabilise_and_stay_well_below_the_control_rate(robot):
    arm = pendubot() if robot == "pendubot" else PlanarArm.from_urdf(shipped_urdf(robot))
    qa = default_q_active(arm)
    poles = closed_loop_poles(arm, qa)
    assert np.all(poles.real < 0.0)
    assert np.max(np.abs(poles)) * 1e-3 < 0.5  # a continuous design still valid at 1 kHz
    w = default_bandwidth(arm, qa)
    assert 2 * math.pi * 1.0 <= w <= 2 * math.pi * 4.0
    assert w == pytest.approx(min(max(3.0 * swing_frequency(arm, qa), 2 * math.pi), 8 * math.pi))


def test_weights_reject_a_bad_bandwidth_and_a_bad_configuration():
    arm = PlanarArm.from_urdf(shipped_urdf("crane_2dof"))
    with pytest.raises(InvalidParameter, match="bandwidth"):
        default_weights(arm, bandwidth=-1.0)
    with pytest.raises(InvalidParameter, match="q0"):
        default_weights(arm, [0.1, 0.2, 0.3, 0.4])


def test_speed_is_the_scenario_default_capped_for_small_or_slow_robots():
    crane = PlanarArm.from_urdf(shipped_urdf("crane_2dof"))
    assert default_speed(crane) == ControllerSection.v0
    assert default_speed(pendubot()) == pytest.approx(0.5 * 0.1)  # 0.5 rad/s × 0.1 m
    slow = PlanarArm.from_xml(planar_chain_urdf(2, velocity=0.02))
    assert default_speed(slow, [0.3, -0.8]) < 0.5 * 0.02 * 2.0 + 1e-12


def test_goal_is_reachable_and_pushed_at_twice_the_saturation():
    arm = PlanarArm.from_urdf(shipped_urdf("crane_2dof"))
    qa = default_q_active(arm)
    goal, stiffness, damping = default_goal(arm, qa)
    lower, upper, _ = schedule_range(arm)
    assert all(lo <= g <= hi for g, lo, hi in zip(goal, lower, upper))
    d = np.hypot(*(arm.handle_position(arm.configuration(goal, 0.0)) - arm.handle_position(arm.configuration(qa, 0))))
    assert stiffness * d == pytest.approx(30.0) and damping == pytest.approx(0.1 * stiffness)


def test_default_scenario_on_each_robot():
    crane = default_scenario("crane_2dof")
    assert crane.robot.passive == "hook_joint" and crane.robot.urdf.endswith("crane_2dof.urdf")
    assert crane.operator.kind == "sine" and crane.operator.direction == "rotating"
    assert crane.controller.discrete and crane.controller.schedule_points == 9
    assert len(crane.controller.Q) == 6 and len(crane.controller.R) == 2
    # thresholds, rise and fall times from the scenario defaults
    for key in ("threshold_pos", "threshold_neg", "eps_r", "eps_f", "v_max"):
        assert getattr(crane.controller, key) == getattr(ControllerSection, key)
    pend = default_scenario(pendubot_path(), passive="joint2", handle="link1", handle_offset=(0, 0, 0.1))
    assert pend.operator.direction == "tangent" and pend.robot.handle_offset == (0.0, 0.0, 0.1)
    assert pend.controller.schedule_points == 33
    goal = default_scenario("crane_3dof", operator="goal", duration=4.0)
    assert goal.operator.kind == "goal" and len(goal.operator.goal_active) == 3 and goal.run.duration == 4.0
    assert goal.operator.release_distance < goal.operator.regrab_distance


def test_default_scenario_rejects_unknown_operators_and_propagates_model_errors():
    with pytest.raises(InvalidParameter, match="operator"):
        default_scenario("crane_2dof", operator="dance")
    from comanip.exceptions import SeveralPassiveJoints

    with pytest.raises(SeveralPassiveJoints):
        default_scenario(pendubot_path(), handle="link1")
