"""An industrial arm from example-robot-data, reduced to a vertical plane, runs with comanip's defaults.

The UR5: the joints that leave the plane locked (shoulder pan, wrist 2, wrist 3), the wrist 1 joint declared
passive (the wrist and tool hang from it as the load), the handle at the wrist axis on the forearm. Its
default schedule over (−π, π)² contains configurations where the load's swing cannot be controlled (the arm
stretched horizontal, or folded); they are left out with one warning and the run goes on.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from comanip.cli import main
from comanip.control.linearize import linear_matrices
from comanip.data import example_robot_data_urdf
from comanip.exceptions import ComanipWarning
from comanip.scenario.defaults import default_scenario

LOCK = ["shoulder_pan_joint", "wrist_2_joint", "wrist_3_joint"]
ROBOT = ["--passive", "wrist_1_joint", "--handle", "forearm_link", "--handle-offset", "0,0,0.39225",
         "--lock", ",".join(LOCK)]


def ur5() -> str:
    return str(example_robot_data_urdf("ur_description", "ur5_robot.urdf"))


def uncontrollable(A: np.ndarray, B: np.ndarray) -> bool:
    """PBH test written out: some eigenvalue λ of A with Re λ ≥ 0 has rank [A − λI, B] < 2n."""
    n = A.shape[0]
    scale = max(np.linalg.norm(A), 1.0)
    for lam in np.linalg.eigvals(A):
        if lam.real < -1e-9:
            continue
        M = np.hstack([(A - lam * np.eye(n)) / scale, B / max(np.linalg.norm(B), 1e-300)])
        if np.linalg.svd(M, compute_uv=False)[-1] < 1e-9:
            return True
    return False


def test_check_accepts_the_reduced_ur5(capsys):
    assert main(["check", ur5(), *ROBOT]) == 0
    out = capsys.readouterr().out
    assert "passive wrist_1_joint" in out and "NOT controllable" in out  # reported, not refused


def test_simulate_urdf_runs_the_ur5_with_defaults(tmp_path, capsys):
    metrics = tmp_path / "m.json"
    assert main(["simulate", "--urdf", ur5(), *ROBOT, "--duration", "3", "-q", "--json", str(metrics)]) == 0
    captured = capsys.readouterr()
    assert "completed" in captured.out and "Traceback" not in captured.err
    # one warning says which grid points were left out
    assert captured.err.count("leaves out") == 1 and "shoulder_lift_joint" in captured.err
    payload = json.loads(metrics.read_text())
    assert payload["status"] == "completed"
    assert payload["metrics"]["peak_speed"] <= 0.2 * 1.01


def ur5_scenario(duration=None):
    return default_scenario(ur5(), passive="wrist_1_joint", handle="forearm_link", handle_offset=(0, 0, 0.39225),
                            lock=LOCK, duration=duration)


@pytest.fixture(scope="module")
def ur5_controller():
    from comanip.scenario.build import load_arm
    from comanip.sim.simulate import build_controller, initial_configuration

    s = ur5_scenario()
    arm = load_arm(s)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        return arm, build_controller(s, arm, initial_configuration(s, arm))


def test_the_points_left_out_are_the_uncontrollable_ones(ur5_controller):
    arm, ctrl = ur5_controller
    sched = ctrl.schedule
    assert 0 < len(sched.excluded) < sched.size // 10
    # the arm stretched horizontal (shoulder lift 0, elbow 0) is one of them
    assert any(np.allclose(qa, (0.0, 0.0), atol=1e-9) for qa in sched.excluded)
    for index in np.ndindex(*sched.shape):
        qa = [float(sched.axes[j][i]) for j, i in enumerate(index)]
        A, B, _ = linear_matrices(arm, np.asarray(arm.hanging_equilibrium(qa).q))
        assert uncontrollable(A, B) == (not sched.valid[index]), qa


def test_the_default_start_is_outside_the_left_out_cells(ur5_controller):
    arm, ctrl = ur5_controller
    qa0 = ctrl.q0[list(arm.active_indices)]
    assert ctrl.schedule.excluded_weight(qa0) == 0.0  # no gain there comes from a left-out point


def test_the_reference_stays_out_of_the_left_out_cells(ur5_controller):
    """The default sine, turning a quarter per period, for two periods: the guard stops the reference once,
    while the operator still pushes, before a cell with a left-out corner; no gain comes from one."""
    from comanip.sim.simulate import simulate

    arm, ctrl = ur5_controller
    s = ur5_scenario(duration=20.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        res = simulate(s, progress=False)
    assert res.status == "completed", res.error
    rec = res.recording
    act = list(arm.active_indices)
    assert max(ctrl.schedule.excluded_weight(qa) for qa in rec.q_ref[::5, act]) == 0.0
    on = s.controller.threshold_pos
    off = on - 1.0  # the default hysteresis
    falls = [e.t for e in rec.events if e.name == "otg.falling"]
    k = np.searchsorted(rec.t, falls)
    pushed = np.hypot(rec.force[k, 0], rec.force[k, 1]) > off + 0.5  # a fall the operator did not ask for
    assert pushed.sum() >= 1
