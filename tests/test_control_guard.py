"""The 2-D workspace guard: pushed to the edge of its workspace the arm stops smoothly, and moves back."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from comanip.data import shipped_urdf
from comanip.defaults import default_scenario
from comanip.exceptions import ComanipWarning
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
