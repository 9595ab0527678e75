"""The workspace guard: pushed to the edge of its workspace (2-D), or towards a configuration left out of the gain
schedule as not controllable (1-D and 2-D), the arm stops smoothly, and moves back."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from comanip.data import shipped_urdf
from comanip.exceptions import ComanipWarning
from comanip.scenario.defaults import default_scenario
from comanip.sim.simulate import simulate


@pytest.fixture(scope="module")
def run():
    """The 2-joint crane pushed along +e1 (outwards, to the jib's limit) for 7.5 s, then pulled back."""
    s = default_scenario(str(shipped_urdf("crane_2dof")), duration=14.0)
    s = s.with_values({
        "operator.kind": "table", "operator.direction": "fixed", "operator.direction_angle": 0.0,
        "operator.times": [0.0, 0.5, 0.51, 8.0, 8.01, 14.0], "operator.values": [0, 0, 10, 10, -10, -10],
        "controller.schedule_tol": 1e-2,
    })
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        return s, simulate(s, progress=False)


def test_the_reference_stops_before_the_joint_limits(run):
    s, res = run
    assert res.status == "completed"
    rec, arm = res.recording, res.arm
    act = list(arm.active_indices)
    lo, hi = arm.lower_limit[act], arm.upper_limit[act]
    assert np.all(rec.q_ref[:, act] >= lo) and np.all(rec.q_ref[:, act] <= hi)
    speed = np.hypot(rec.handle_vel[:, 0], rec.handle_vel[:, 1])
    assert speed.max() <= s.controller.v0 * 1.01  # bounded, as everywhere else
    assert not rec.saturated.any()
    pushing_out = (rec.t > 6.0) & (rec.t < 8.0)
    assert np.all(rec.ref_speed[pushing_out] == 0.0)  # stopped while the operator still pushes outwards
    acc = np.diff(rec.v_ref[:, act], axis=0) / s.run.dt
    vmax = np.asarray(arm.velocity_limit)[act]
    assert np.all(np.abs(rec.v_ref[:, act]) <= vmax)  # no joint runs away near the stretched arm
    assert np.all(np.isfinite(acc))


def test_pulling_back_moves_again(run):
    s, res = run
    rec = res.recording
    back = rec.t > 9.5
    assert np.any(rec.ref_speed[back] > 0.9 * s.controller.v0)
    assert rec.handle_vel[back, 0].min() < -0.9 * s.controller.v0  # towards −e1, as the force says


# --------------------------------------------------------------------------- left-out schedule points
@pytest.fixture(scope="module")
def frictionless_run(tmp_path_factory):
    """The penducobot without friction (paper Remark 4.2: not controllable with the arm horizontal) on a
    15-point schedule over ±90°, pushed up from −25° for 9 s, then pulled back down."""
    from comanip.data import penducobot_urdf
    from comanip.scenario import load_scenario, paper_scenario_path

    urdf = tmp_path_factory.mktemp("frictionless") / "penducobot_frictionless.urdf"
    urdf.write_text(penducobot_urdf().read_text().replace('damping="0.8"', 'damping="0"'))
    s = load_scenario(paper_scenario_path()).with_values({
        "robot.urdf": str(urdf), "robot.q_active": ["-25deg"], "controller.v0": 0.25,
        "controller.schedule_points": 15, "controller.discrete": True,
        "operator.kind": "table", "operator.times": [0.0, 0.5, 0.51, 9.0, 9.01, 14.0],
        "operator.values": [0, 0, 10, 10, -10, -10], "run.duration": 14.0,
    })
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = simulate(s, progress=False)
    from comanip.scenario.build import load_arm
    from comanip.sim.simulate import build_controller, initial_configuration

    arm = load_arm(s)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        sched = build_controller(s, arm, initial_configuration(s, arm)).schedule
    return s, res, sched, [str(w.message) for w in caught]


def test_one_joint_reference_stops_before_a_left_out_point(frictionless_run):
    _, res, sched, messages = frictionless_run
    assert res.status == "completed", res.error
    assert sum("leaves out" in m for m in messages) == 1
    assert [tuple(round(x, 12) for x in qa) for qa in sched.excluded] == [(0.0,)]  # the horizontal arm
    rec = res.recording
    theta_ref = rec.q_ref[:, 0]
    below = sched.axes[0][sched.axes[0] < 0.0].max()  # the grid point under the horizontal
    assert theta_ref.max() <= below  # never into the cell whose corner is left out
    assert all(sched.excluded_weight([th]) == 0.0 for th in theta_ref[::10])
    pushing = (rec.t > 7.0) & (rec.t < 9.0)
    assert np.all(rec.ref_speed[pushing] == 0.0)  # stopped while the operator still pushes up
    assert theta_ref[pushing].min() > math.radians(-25.0) + 0.1  # after moving up by more than 0.1 rad
    assert np.max(np.abs(rec.q[:, 0] - theta_ref)) < 0.01  # and tracked


def test_one_joint_pulling_back_moves_again(frictionless_run):
    s, res, _, _ = frictionless_run
    rec = res.recording
    back = rec.t > 10.5
    assert np.any(rec.ref_speed[back] > 0.9 * s.controller.v0)
    assert np.all(np.diff(rec.q_ref[back, 0]) <= 1e-15)  # down, as the force says
