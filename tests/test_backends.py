"""The controller's two backends give the same cycle (crocoddyl's pattern: the Python model is the specification).

The Python :class:`~comanip.control.ControllerModel` (``backend="python"``) runs in closed loop with the nonlinear
plant under a force program that crosses the thresholds both ways; at every period the native cycle gets the same
measured state and force (and, for ``update_with_reference``, the Python generator's output of that period), and
every output must agree. Tolerance: 1e-9 of each output's largest magnitude over the run (at least 1e-9
absolute). The two evaluate the same formulas on the same Pinocchio; what differs is the order of a few sums (the
gain's interpolation and product, the Jacobian's sums), which moves results by a few ulps, and the states they
integrate (the passive reference, the redundant IK) carry such differences from one period to the next without
amplifying them (each period starts from the same measured state). 1e-9 leaves room for that while still failing
on any wrong formula, whose error is of the order of the output itself.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

from comanip.compiled import NATIVE_AVAILABLE
from comanip.cycle import Status
from comanip.data import example_robot_data_urdf
from comanip.exceptions import ComanipWarning, InvalidParameter
from comanip.model.chains import planar_chain_urdf
from comanip.scenario import load_scenario, paper_scenario_path
from comanip.scenario.build import load_arm
from comanip.scenario.defaults import default_scenario
from comanip.sim.plant import NonlinearPlant
from comanip.sim.simulate import build_controller, initial_configuration, plant_arm

pytestmark = pytest.mark.skipif(not NATIVE_AVAILABLE, reason="comanip was installed without C++")

if NATIVE_AVAILABLE:
    from comanip.control.native_backend import NativeController

OUTPUTS = ("tau", "u", "u_ff", "u_fb", "operator_torque", "q_ref", "v_ref", "error", "v_error")
TOL = 1e-9


def _chain_file(tmp_path_factory, n_active: int, **kw) -> Path:
    path = tmp_path_factory.mktemp("chains") / f"chain{n_active}.urdf"
    path.write_text(planar_chain_urdf(n_active, **kw))
    return path


def _branch_file(tmp_path_factory) -> Path:
    """Two active joints with the load hanging from the first link: the passive joint is the model's second
    (the control order is not the model order)."""
    xml = planar_chain_urdf(2).replace(
        '<joint name="load_joint" type="revolute">\n    <parent link="link2"/>',
        '<joint name="a_load_joint" type="revolute">\n    <parent link="link1"/>',
    )
    assert "a_load_joint" in xml
    path = tmp_path_factory.mktemp("chains") / "branch.urdf"
    path.write_text(xml)
    return path


def _coarse(scenario):
    """The scenario with a coarse gain schedule (3 points per joint, no refinement): built in well under a second
    (the cycle's code is the same on any grid)."""
    c = dataclasses.replace(scenario.controller, schedule_points=3, schedule_tol=None)
    return dataclasses.replace(scenario, controller=c)


def _scenarios(tmp_path_factory):
    erd = example_robot_data_urdf
    return {
        "paper": lambda: load_scenario(paper_scenario_path()),
        "penducobot": lambda: default_scenario("penducobot"),
        "crane_2dof": lambda: default_scenario("crane_2dof"),
        "crane_3dof": lambda: default_scenario("crane_3dof"),
        "pendubot": lambda: default_scenario(erd("double_pendulum_description", "double_pendulum_simple.urdf"),
                                             passive="joint2", handle="link1", handle_offset=(0, 0, 0.1)),
        "ur5_reduced": lambda: default_scenario(erd("ur_description", "ur5_robot.urdf"), passive="wrist_1_joint",
                                                handle="forearm_link", handle_offset=(0, 0, 0.39225),
                                                lock=["shoulder_pan_joint", "wrist_2_joint", "wrist_3_joint"]),
        "chain1": lambda: default_scenario(_chain_file(tmp_path_factory, 1)),
        "chain2": lambda: default_scenario(_chain_file(tmp_path_factory, 2)),
        "chain3": lambda: default_scenario(_chain_file(tmp_path_factory, 3)),
        "branch": lambda: default_scenario(_branch_file(tmp_path_factory), passive="a_load_joint"),
        "chain8": lambda: default_scenario(_chain_file(tmp_path_factory, 8, link_lengths=0.25, masses=1.0)),
    }


CASES = ("paper", "penducobot", "crane_2dof", "crane_3dof", "pendubot", "ur5_reduced", "chain1", "chain2",
         "chain3", "chain8", "branch")


@pytest.fixture(scope="module", params=CASES)
def case(request, tmp_path_factory):
    """(name, scenario, controller arm, plant arm, Python controller) of one robot."""
    scenario = _scenarios(tmp_path_factory)[request.param]()
    if request.param not in ("paper", "ur5_reduced", "chain8"):  # (their default grids: refined; one point)
        scenario = _coarse(scenario)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        arm = load_arm(scenario)
        ctrl = build_controller(scenario, arm, initial_configuration(scenario, arm), backend="python")
        plant = plant_arm(scenario, arm)
    return request.param, scenario, arm, plant, ctrl


def force_program(t: float, level: float) -> np.ndarray:
    """A push whose magnitude swings between ±2.2 × the threshold (crossing it both ways, twice a second) while
    its direction turns (1-D: the sense of the tangential force reverses through STOP)."""
    m = 2.2 * level * math.sin(2.0 * math.pi * t / 0.8)
    phi = 0.9 + 1.7 * t
    return m * np.array([math.cos(phi), math.sin(phi)])


def run_both(ctrl, plant_model, level: float, steps: int, *, whole: bool = False, nan_at: int = -1,
             program=force_program):
    """Closed loop on the Python controller; the native cycle fed the same inputs. Returns the two histories
    (per output: a (steps, size) array) and the statuses."""
    native = NativeController(ctrl)
    data = native.create_data()
    inp, out = native.create_input(data), native.create_output(data)
    pdata = ctrl.create_data()
    pin_, pout = ctrl.create_input(pdata), ctrl.create_output(pdata)
    dt = ctrl.dt
    plant = NonlinearPlant(plant_model, dt, substeps=2)
    plant.reset(ctrl.q0)
    py = {k: [] for k in OUTPUTS}
    nat = {k: [] for k in OUTPUTS}
    py_status, nat_status, tasks = [], [], []
    for k in range(steps):
        t = k * dt
        f = program(t, level)
        q, v = plant.q.copy(), plant.v.copy()
        if k == nan_at:
            q[0] = math.nan
        for record in (pin_, inp):
            record.t, record.fresh = t, True
            record.q[:], record.v[:], record.force[:] = q, v, f
        pst = ctrl.update(pdata, pin_, pout)
        if whole:
            st = native.update(data, inp, out)
            tasks.append((np.array(out.task.position), out.task.phase, out.task.n_events))
        else:
            st = native.update_with_reference(data, inp, pout.task, out)
        assert st is out.status and out.t == t
        for name in OUTPUTS:
            py[name].append(np.array(getattr(pout, name)))
            nat[name].append(np.array(getattr(out, name)))
        py_status.append(int(pst))
        nat_status.append(int(st))
        if k != nan_at:
            plant.step(pout.tau, f)
    return ({k: np.array(v) for k, v in py.items()}, {k: np.array(v) for k, v in nat.items()},
            np.array(py_status), np.array(nat_status), tasks)


def assert_same(py, nat, py_status, nat_status):
    for name in OUTPUTS:
        a, b = py[name], nat[name]
        scale = max(1.0, float(np.max(np.abs(a))))
        err = np.abs(a - b)
        k = int(np.argmax(np.max(err, axis=1)))
        assert float(err.max()) <= TOL * scale, (
            f"{name}: native differs by {float(err.max()):.3g} (scale {scale:.3g}) at period {k}: "
            f"python {a[k]}, native {b[k]}")
    bad = np.flatnonzero(py_status != nat_status)
    assert bad.size == 0, (f"status differs at periods {bad[:5]}: python {py_status[bad[:5]]}, "
                           f"native {nat_status[bad[:5]]}")


def test_native_cycle_equals_python(case):
    """Every output and flag of the native cycle, given the Python generator's output, equals the Python
    controller's along 1.5 s of closed loop."""
    _, scenario, _, plant, ctrl = case
    py, nat, py_status, nat_status, _ = run_both(ctrl, plant, scenario.controller.threshold_pos, 1500)
    assert_same(py, nat, py_status, nat_status)
    # the run exercised motion both ways (the reference moved) and the usual flags where the arm has them
    assert np.ptp(py["q_ref"], axis=0).max() > 1e-3


def test_whole_native_cycle_equals_python(case):
    """The whole native cycle (its own generator, comanip/native/otg.*) equals the Python controller."""
    _, scenario, _, plant, ctrl = case
    py, nat, py_status, nat_status, _ = run_both(ctrl, plant, scenario.controller.threshold_pos, 1500, whole=True)
    assert_same(py, nat, py_status, nat_status)


@pytest.fixture(scope="module")
def limited(tmp_path_factory):
    """A 2-joint chain started near its first joint's upper limit: the guard stops the reference there."""
    path = _chain_file(tmp_path_factory, 2, limit=(-0.6, 0.6))
    scenario = _coarse(default_scenario(path))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        arm = load_arm(scenario)
        ctrl = build_controller(scenario, arm, np.asarray(arm.hanging_equilibrium([0.565, -0.3]).q),
                                backend="python")
    return scenario, arm, ctrl


def test_guard_flags_agree_near_a_joint_limit(limited):
    scenario, arm, ctrl = limited
    # a push along the handle's motion for the first joint's increase, then back
    jac = np.asarray(arm.handle_jacobian(ctrl.q0))[:, arm.active_indices[0]]
    along = jac / np.linalg.norm(jac)

    def program(t, level):
        return (2.5 if t < 1.5 else -2.5) * level * along

    py, nat, py_status, nat_status, _ = run_both(ctrl, arm, scenario.controller.threshold_pos, 2500,
                                                 program=program)
    assert_same(py, nat, py_status, nat_status)
    blocked = (py_status & Status.WORKSPACE_LIMITED) != 0
    assert blocked.any() and not blocked[-1], "the guard neither blocked nor released"


def test_armature_is_in_the_feedforward_alike(tmp_path_factory):
    """Rotor inertias (Pinocchio's ``armature``, which its ``rnea`` adds to each joint's own acceleration term and
    so to ``M_pp``) enter both backends' feedforward the same way: a 3-joint chain with one on every joint."""
    scenario = _coarse(default_scenario(_chain_file(tmp_path_factory, 3)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        arm = load_arm(scenario)
        arm.model.armature = np.array([0.05, 0.02, 0.03, 0.01])  # before the controller copies the model
        ctrl = build_controller(scenario, arm, initial_configuration(scenario, arm), backend="python")
    py, nat, py_status, nat_status, _ = run_both(ctrl, arm, scenario.controller.threshold_pos, 1500)
    assert_same(py, nat, py_status, nat_status)
    assert np.ptp(py["q_ref"], axis=0).max() > 1e-3


def test_non_finite_measurement_is_flagged_alike(case):
    """A NaN measured angle: feedforward only, MEASUREMENT_INVALID, in both."""
    _, scenario, _, plant, ctrl = case
    py, nat, py_status, nat_status, _ = run_both(ctrl, plant, scenario.controller.threshold_pos, 300, nan_at=150)
    assert nat_status[150] & Status.MEASUREMENT_INVALID
    assert np.all(np.isfinite(nat["tau"][150]))
    for name_ in ("tau", "u", "u_ff", "u_fb", "operator_torque", "q_ref", "v_ref"):
        np.testing.assert_allclose(nat[name_], py[name_], rtol=TOL, atol=TOL)
    assert np.array_equal(py_status, nat_status)


def test_reset_starts_the_same_run_again(case):
    _, scenario, _, _, ctrl = case
    native = NativeController(ctrl)
    data = native.create_data()
    inp, out = native.create_input(data), native.create_output(data)
    level = scenario.controller.threshold_pos
    runs = []
    for _ in range(2):
        native.reset(data)
        taus = []
        for k in range(400):
            t = k * ctrl.dt
            inp.t = t
            inp.q[:], inp.v[:], inp.force[:] = ctrl.q0, 0.0, force_program(t, level)
            native.update(data, inp, out)
            taus.append(out.tau.copy())
        runs.append(np.array(taus))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_foreign_records_and_backward_time_are_refused(case):
    _, _, arm, _, ctrl = case
    native = NativeController(ctrl)
    data, other = native.create_data(), native.create_data()
    inp, out = native.create_input(data), native.create_output(data)
    with pytest.raises(InvalidParameter, match="create_input"):
        native.update(data, native.create_input(other), out)
    with pytest.raises(InvalidParameter, match="create_output"):
        native.update(data, inp, native.create_output(other))
    with pytest.raises(InvalidParameter, match="create_data"):
        NativeController(ctrl).update(data, inp, out)
    inp.t = 1.0
    native.update(data, inp, out)
    inp.t = 0.5
    with pytest.raises(InvalidParameter, match="time"):
        native.update(data, inp, out)
    inp.t, inp.fresh = np.float64(1.001), np.bool_(False)  # numpy scalars are taken as the Python ones
    assert native.update(data, inp, out) == out.status and out.t == 1.001
    inp.t = "soon"
    with pytest.raises(InvalidParameter, match=r"inp\.t"):
        native.update(data, inp, out)
    with pytest.raises(InvalidParameter, match="q0"):
        native.reset(data, [0.0] * (arm.n + 1))


@pytest.mark.parametrize("n_active, q0", [(2, [-0.3, 0.01]), (3, [-0.3, 0.0, 0.005])])
def test_saturation_singularity_and_clamping_agree(n_active, q0):
    """An arm started next to its stretched singularity, with effort limits below the holding torque and a gain
    schedule over a narrow range: the IK damps, the torques clip and the gains clamp, alike in both."""
    from comanip.control import ControllerModel, ControllerParams, ScheduleSpec
    from comanip.model import PlanarArm
    from comanip.otg import OTGParams

    arm = PlanarArm.from_xml(planar_chain_urdf(n_active, effort=40.0))
    n = arm.n
    qa = np.asarray(q0)
    params = ControllerParams(otg=OTGParams(v0=0.25, dt=1e-3), Q=[1e4] * n_active + [1.0] + [10.0] * n,
                              R=[1e-4] * n_active, schedule_hold=0.0,
                              schedule=ScheduleSpec(points=2, lower=qa - 5e-4, upper=qa + 5e-4, tol=None))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        ctrl = ControllerModel.build(arm, params, q0=q0, backend="python")
    py, nat, py_status, nat_status, _ = run_both(ctrl, arm, 4.475, 600)
    assert_same(py, nat, py_status, nat_status)
    seen = Status(int(np.bitwise_or.reduce(py_status)))
    for flag in (Status.SATURATED, Status.IK_SINGULAR, Status.SCHEDULE_CLAMPED):
        assert flag in seen, f"{flag.name} never raised ({seen!r})"
