"""The planar cranes of urdf/ end to end: a force that rotates in the plane is followed (collinearity in cruise),
the redundant three-joint crane runs, and the virtual operator brings the handle to its goal."""

from __future__ import annotations

import math
import warnings
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from comanip.control.ik import PlanarChain, PlanarIK2, RedundantIK
from comanip.data import shipped_urdf, shipped_urdfs
from comanip.model import PlanarArm
from comanip.scenario.defaults import default_scenario
from comanip.sim.metrics import CRUISE
from comanip.sim.simulate import simulate

CRANES = {"crane_2dof": 2, "crane_3dof": 3}


@pytest.mark.parametrize("name", CRANES)
def test_crane_urdf_is_realistic_and_primitive(name):
    assert name in shipped_urdfs()
    root = ET.parse(shipped_urdf(name)).getroot()
    assert not list(root.iter("mesh"))  # viewers need no mesh files
    for link in root.iter("link"):
        for geo in link.iter("geometry"):
            assert len(geo) == 1 and geo[0].tag in ("box", "cylinder", "sphere")
    moving = [j for j in root.iter("joint") if j.get("type") != "fixed"]
    for j in moving:
        damping = j.find("dynamics")
        assert damping is not None and float(damping.get("damping")) > 0.0, j.get("name")
    arm = PlanarArm.from_urdf(shipped_urdf(name))  # the passive joint is the one with effort 0
    assert arm.passive_name == "hook_joint" and len(arm.active_indices) == CRANES[name]
    for i in arm.active_indices:
        assert 100.0 <= arm.effort_limit[i] <= 5000.0 and 0.5 <= arm.velocity_limit[i] <= 2.0
        assert arm.upper_limit[i] > arm.lower_limit[i]
    masses = {f.name: float(arm.model.inertias[f.parentJoint].mass) for f in arm.model.frames
              if f.type.name == "BODY"}
    total = sum(float(i.mass) for i in arm.model.inertias)
    assert 50.0 <= total <= 150.0
    load = [float(i.mass) for i in arm.model.inertias][arm.model.getJointId("hook_joint")]
    assert 20.0 <= load <= 50.0, masses
    # the rope: a massless bar, the load at 0.5–1 m from the hook
    rope = float(arm.model.inertias[arm.model.getJointId("hook_joint")].lever[2])
    assert 0.5 <= -rope <= 1.0
    assert 2.0 <= PlanarChain(arm).reach <= 3.0
    # the workspace's middle holds statically within the effort limits, with margin
    eq = arm.hanging_equilibrium([0.5 * (arm.lower_limit[i] + arm.upper_limit[i]) for i in arm.active_indices])
    assert np.all(np.abs(eq.active_torque) < 0.7 * arm.effort_limit[list(arm.active_indices)])


@pytest.fixture(scope="module")
def rotating_run():
    # a 12 N push whose direction turns at 0.5 rad/s for 8.5 s: the handle should draw a circle of
    # radius V0/0.5 = 0.4 m, its velocity always along the force
    sc = default_scenario("crane_2dof").with_values({
        "operator.kind": "step", "operator.level": 12.0, "operator.t_on": 0.5, "operator.t_off": 9.0,
        "operator.direction": "rotating", "operator.direction_angle": math.pi / 2, "operator.direction_rate": 0.5,
        "run.duration": 10.0,
    })
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return simulate(sc, progress=False)


def test_handle_velocity_follows_a_rotating_force_within_5_degrees_in_cruise(rotating_run):
    res = rotating_run
    assert res.status == "completed", res.error
    m = res.metrics
    rec = res.recording
    cruise = rec.phase == CRUISE
    assert np.count_nonzero(cruise) * rec.dt > 6.0  # most of the push is cruise, while the force turns
    turned = np.unwrap(np.arctan2(rec.force[cruise, 1], rec.force[cruise, 0]))
    assert turned[-1] - turned[0] > 3.0  # the force turned by more than 170° during the cruise
    assert m.collinearity_cruise_max_deg <= 5.0
    # the same figure recomputed from the recording, independently of the metrics module
    v, f = rec.handle_vel[cruise], rec.force[cruise]
    ang = np.degrees(np.abs(np.arctan2(v[:, 0] * f[:, 1] - v[:, 1] * f[:, 0], np.einsum("ij,ij->i", v, f))))
    assert float(np.max(ang)) == pytest.approx(m.collinearity_cruise_max_deg, abs=1e-9)
    # an arc of radius V0 / rate (least-squares circle x² + y² = 2ax + 2by + c)
    x, y = rec.handle_pos[cruise].T
    (a, b, c), *_ = np.linalg.lstsq(np.column_stack([2 * x, 2 * y, np.ones_like(x)]), x * x + y * y, rcond=None)
    radius = math.sqrt(c + a * a + b * b)
    assert radius == pytest.approx(0.2 / 0.5, rel=0.02)
    assert np.abs(np.hypot(x - a, y - b) - radius).max() < 0.01


def test_rotating_run_reports_sway_and_tracking(rotating_run):
    m = rotating_run.metrics
    d = m.to_dict()
    for key in ("sway_max_deg", "sway_residual_deg", "tracking_rms_rad", "tracking_max_rad",
                "collinearity_cruise_mean_deg", "collinearity_moving_max_deg"):
        assert d[key] is not None
    assert 0.0 < m.sway_max_deg < 15.0
    assert max(m.tracking_rms_rad) < 1e-3 and max(m.tracking_max_rad) < 1e-2
    assert m.saturation_time_s == 0.0 and m.peak_speed <= 0.2 + 1e-6
    assert "collinearity in cruise" in m.table() and "sway max" in m.table()


def test_three_joint_crane_runs_the_default_scenario_with_redundancy_resolution():
    sc = default_scenario("crane_3dof", duration=7.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = simulate(sc, progress=False)
    assert res.status == "completed", res.error
    m = res.metrics
    assert m.collinearity_cruise_max_deg <= 5.0
    assert max(m.tracking_rms_rad) < 1e-3 and m.saturation_time_s == 0.0
    assert m.peak_speed == pytest.approx(sc.controller.v0, rel=1e-3)
    from comanip.control.ik import make_ik

    assert isinstance(make_ik(res.arm, sc.robot.q_active, sc.run.dt), RedundantIK)  # what the controller builds
    # the joints stayed within their URDF limits (the IK does not enforce them: the run is short enough)
    arm = res.arm
    qa = res.recording.q[:, list(arm.active_indices)]
    assert np.all(qa >= arm.lower_limit[list(arm.active_indices)]) and np.all(
        qa <= arm.upper_limit[list(arm.active_indices)])


def test_two_joint_crane_uses_the_exact_ik():
    from comanip.control.ik import make_ik

    arm = PlanarArm.from_urdf(shipped_urdf("crane_2dof"))
    assert isinstance(make_ik(arm, [0.48, -1.48], 1e-3), PlanarIK2)


def test_virtual_operator_brings_the_crane_to_its_goal():
    sc = default_scenario("crane_2dof", operator="goal", duration=10.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = simulate(sc, progress=False)
    assert res.status == "completed", res.error
    arm, rec = res.arm, res.recording
    goal = arm.handle_position(arm.configuration(sc.operator.goal_active, 0.0))
    start = rec.handle_pos[0]
    end = rec.handle_pos[-1]
    # stopped where the operator's push fell under the threshold: within threshold / stiffness of the goal
    assert rec.phase[-1] == 0
    assert np.hypot(*(end - goal)) <= sc.controller.threshold_pos / sc.operator.stiffness
    assert np.hypot(*(end - goal)) < 0.25 * np.hypot(*(start - goal))
    assert res.metrics.collinearity_cruise_max_deg <= 5.0
