"""The compiled plant (comanip._native) against the Python plant and Pinocchio's Python ``aba``.

The compiled period rebuilds the model from the Python model's joints, placements and inertias (a joint about
-x, -y or -z as the +x, +y or +z joint turned half a turn), so every shipped robot, a pendubot from
example-robot-data, and arms about -x, -z and both -y and +y are checked: the forward dynamics at random
states, whole trajectories under random torques and forces, the handle's kinematics, saturation and
divergence.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from comanip.data import example_robot_data_urdf, penducobot_urdf, shipped_urdf
from comanip.exceptions import DivergenceError, InvalidParameter
from comanip.model import PlanarArm
from comanip.sim import NonlinearPlant
from comanip.sim import plant as plant_module

pytestmark = pytest.mark.skipif(not plant_module.NATIVE_AVAILABLE, reason="comanip was installed without C++")


def _penducobot_ry() -> PlanarArm:
    """The penducobot with its axes written as +y, which Pinocchio builds as RY joints (the shipped robots
    are RevoluteUnaligned, the pendubot RX; RZ takes the same code path in plant.cpp)."""
    return PlanarArm.from_xml(penducobot_urdf().read_text().replace('<axis xyz="0 -1 0"/>', '<axis xyz="0 1 0"/>'))


def _turned(model: pin.Model, rotation: np.ndarray) -> pin.Model:
    """The same arm turned rigidly by ``rotation`` (an exact signed permutation): its axes, placements,
    inertias, frames and gravity; the joint-space dynamics are the same."""
    turn = pin.SE3(rotation, np.zeros(3))
    out = pin.Model()
    out.name = model.name
    for j in range(1, model.njoints):
        s = slice(j - 1, j)
        jid = out.addJoint(model.parents[j], pin.JointModelRevoluteUnaligned(rotation @ model.joints[j].extract().axis),
                           turn * model.jointPlacements[j] * turn.inverse(), model.names[j], model.effortLimit[s],
                           model.velocityLimit[s], model.lowerPositionLimit[s], model.upperPositionLimit[s])
        out.appendBodyToJoint(jid, model.inertias[j].se3Action(turn), pin.SE3.Identity())
    for f in list(model.frames)[1:]:
        out.addFrame(pin.Frame(f.name, f.parentJoint, f.parentFrame, turn * f.placement * turn.inverse(), f.type))
    out.armature, out.damping = model.armature.copy(), model.damping.copy()
    out.gravity = pin.Motion(rotation @ model.gravity.linear, np.zeros(3))
    return out


_PENDUBOT = example_robot_data_urdf("double_pendulum_description", "double_pendulum_simple.urdf")
_PENDUBOT_KW = dict(passive="joint2", handle="link1", handle_offset=(0, 0, 0.1))
_X_TO_Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # a quarter turn about x: -y to -z

# the shipped robots turn about -y (Pinocchio's RevoluteUnaligned, which the compiled model makes an RY joint
# turned half a turn); the pendubot about +x (RX); the variants cover -x, -z and a chain mixing -y and +y (its
# hook: an RY joint on a turned body)
ROBOTS = {
    "penducobot": lambda: PlanarArm.from_urdf(penducobot_urdf()),
    "crane_2dof": lambda: PlanarArm.from_urdf(shipped_urdf("crane_2dof")),
    "crane_3dof": lambda: PlanarArm.from_urdf(shipped_urdf("crane_3dof")),
    "crane_3dof_about_-z": lambda: PlanarArm(
        _turned(PlanarArm.from_urdf(shipped_urdf("crane_3dof")).model, _X_TO_Y_TO_Z)),
    "crane_3dof_+y_hook": lambda: PlanarArm.from_xml(
        '<axis xyz="0 1 0"/>'.join(shipped_urdf("crane_3dof").read_text().rsplit('<axis xyz="0 -1 0"/>', 1))),
    "pendubot": lambda: PlanarArm.from_urdf(_PENDUBOT, **_PENDUBOT_KW),
    "pendubot_about_-x": lambda: PlanarArm.from_xml(
        _PENDUBOT.read_text().replace('xyz="1 0 0"', 'xyz="-1 0 0"'), **_PENDUBOT_KW),
}


@pytest.fixture(scope="module", params=sorted(ROBOTS))
def arm(request):
    return ROBOTS[request.param]()


def _start(arm: PlanarArm) -> np.ndarray:
    act = list(arm.active_indices)
    lo, hi = arm.lower_limit[act], arm.upper_limit[act]
    qa = np.where(np.isfinite(lo) & np.isfinite(hi) & (hi - lo < 1e9), 0.5 * (lo + hi), -0.6)
    return np.asarray(arm.hanging_equilibrium(qa).q) + 0.05


def test_native_forward_dynamics_is_pinocchios(arm):
    """The rebuilt model's ABA (damping, torque, the force held in the handle frame) against the arm's
    forward dynamics on Pinocchio's Python ``aba``, at 50 random states: relative 1e-10."""
    rng = np.random.default_rng(1)
    plant = NonlinearPlant(arm, 1e-3, saturate=False, backend="native")
    for _ in range(50):
        q, v = rng.uniform(-np.pi, np.pi, arm.n), rng.normal(size=arm.n)
        u, force = rng.normal(size=len(arm.active_indices)) * 20, rng.normal(size=2) * 10
        plant.reset(q, v)
        plant.step(u, force)  # holds u and the force, turned into the handle frame at q, for the period
        expected = arm.forward_dynamics(q, v, u, force)
        got = plant.compiled.acceleration(q, v)
        assert np.allclose(got, expected, rtol=1e-10, atol=1e-10 * (1 + np.max(np.abs(expected))))


@pytest.mark.parametrize("substeps", [1, 3])
def test_native_and_python_plants_give_the_same_trajectory(arm, substeps):
    """600 periods of random torques (some beyond the effort limits) and forces: the state within 1e-9,
    the handle's kinematics within 1e-9 of the arm's own, saturation flagged identically."""
    rng = np.random.default_rng(7)
    nat = NonlinearPlant(arm, 1e-3, substeps=substeps, backend="native")
    py = NonlinearPlant(arm, 1e-3, substeps=substeps, backend="python")
    assert (nat.backend, py.backend) == ("native", "python")
    q0 = _start(arm)
    nat.reset(q0)
    py.reset(q0)
    hold = np.asarray(arm.hanging_equilibrium(q0[list(arm.active_indices)]).active_torque)
    umax = arm.effort_limit[list(arm.active_indices)]
    limited = bool(np.all(np.isfinite(umax)))
    scale = np.where(np.isfinite(umax), umax, 5.0 * np.abs(hold) + 1.0)
    flags = []
    for k in range(600):
        u = hold + rng.normal(size=hold.size) * 0.3 * scale * (3.0 if k % 100 == 50 else 0.2)
        force = rng.normal(size=2) * 20
        nat.step(u, force)
        py.step(u, force)
        flags.append(nat.saturated)
        assert nat.saturated == py.saturated
        np.testing.assert_allclose(nat.applied_torque, py.applied_torque, rtol=0, atol=1e-12)
    if limited:
        assert any(flags) and not all(flags)  # both cases were exercised
    else:
        assert not any(flags)  # an unlimited actuator never saturates
    np.testing.assert_allclose(nat.q, py.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(nat.v, py.v, rtol=0, atol=1e-8)
    assert np.max(np.abs(nat.q - q0)) > 1e-3  # it moved
    pos, vel, jac = arm.handle_kinematics(np.array(nat.q), np.array(nat.v))
    np.testing.assert_allclose(nat.handle_pos, pos, atol=1e-12)
    np.testing.assert_allclose(nat.handle_vel, vel, atol=1e-12)
    np.testing.assert_allclose(nat.handle_jac, jac, atol=1e-12)
    np.testing.assert_allclose(py.handle_pos, nat.handle_pos, atol=1e-9)


def test_native_plant_takes_lists_and_other_dtypes():
    arm = ROBOTS["penducobot"]()
    a = NonlinearPlant(arm, 1e-3, backend="native")
    b = NonlinearPlant(arm, 1e-3, backend="native")
    q0 = np.array([-0.7, 0.2])
    a.reset(q0)
    b.reset(q0)
    a.step([250], [1, 2])
    b.step(np.array([250.0]), np.array([1.0, 2.0]))
    assert np.array_equal(a.q, b.q) and np.array_equal(a.applied_force, [1.0, 2.0])
    a.step(np.array([[250.0]])[:, 0], None)  # a strided view, no force
    assert np.all(np.isfinite(a.q)) and np.array_equal(a.applied_force, [0.0, 0.0])


def test_native_divergence_reports_like_the_python_plant():
    xml = penducobot_urdf().read_text().replace('damping="0.8"', 'damping="0"')
    arm = PlanarArm.from_xml(xml)
    messages = []
    for backend in ("native", "python"):
        plant = NonlinearPlant(arm, 1e-3, saturate=False, backend=backend)
        plant.reset(np.array([0.0, 0.0]))
        with pytest.raises(DivergenceError) as info:
            for _ in range(20_000):
                plant.step(np.array([1e5]))
        messages.append((round(info.value.time, 9), str(info.value).split(":")[0]))
        assert "joint 'theta'" in str(info.value) or "joint 'phi'" in str(info.value)
    assert messages[0] == messages[1]


def test_ry_joints_agree():
    arm = _penducobot_ry()
    assert {arm.model.joints[j].shortname() for j in (1, 2)} == {"JointModelRY"}
    nat = NonlinearPlant(arm, 1e-3, backend="native")
    py = NonlinearPlant(arm, 1e-3, backend="python")
    q0 = np.asarray(arm.hanging_equilibrium(-0.5).q)
    for p in (nat, py):
        p.reset(q0)
        for k in range(300):
            p.step(np.array([180.0 + 20 * np.sin(0.02 * k)]), np.array([3.0, -2.0]))
    np.testing.assert_allclose(nat.q, py.q, atol=1e-9)


def test_a_turned_arm_moves_as_the_arm():
    """The 3-joint crane turned a quarter turn (its joints about -z, gravity along -y) is the same machine: its
    compiled plant (joints turned half a turn inside, as about -y) gives the crane's trajectory within 1e-10."""
    arm = ROBOTS["crane_3dof"]()
    turned = ROBOTS["crane_3dof_about_-z"]()
    plants = [NonlinearPlant(a, 1e-3, backend="native") for a in (arm, turned)]
    q0 = _start(arm)
    hold = np.asarray(arm.hanging_equilibrium(q0[list(arm.active_indices)]).active_torque)
    for p in plants:
        p.reset(q0)
        for k in range(400):
            p.step(hold * (1.0 + 0.3 * np.sin(0.01 * k)), np.array([4.0 * np.cos(0.02 * k), 2.0]))
    np.testing.assert_allclose(plants[1].q, plants[0].q, rtol=0, atol=1e-10)
    assert np.max(np.abs(plants[0].q - q0)) > 1e-3  # it moved


def test_backend_choice_is_checked(monkeypatch):
    arm = ROBOTS["penducobot"]()
    with pytest.raises(InvalidParameter, match="'auto', 'native' or 'python'"):
        NonlinearPlant(arm, 1e-3, backend="cuda")
    monkeypatch.setattr(plant_module, "_native", None)
    with pytest.raises(InvalidParameter, match="reinstall with a C\\+\\+ compiler, or use 'python'"):
        NonlinearPlant(arm, 1e-3, backend="native")
    assert NonlinearPlant(arm, 1e-3).backend == "python"  # auto falls back


@pytest.mark.parametrize("backend", ["native", "python"])
def test_plant_model_on_the_cycle_contract(backend):
    """PlantModel.build / create_data / update: the status flags SATURATED and DIVERGED, the output records
    as views of the data, and the divergence's message as NonlinearPlant raises it."""
    from comanip.cycle import PlantOutput, Status

    arm = ROBOTS["penducobot"]()
    model = plant_module.PlantModel.build(arm, 1e-3, limits=plant_module.DivergenceLimits(max_velocity=2.0),
                                         backend=backend)
    data = model.create_data()
    inp, out = model.create_input(data), model.create_output(data)
    model.reset(data, np.asarray(arm.hanging_equilibrium(-0.5).q))
    inp.torque[:] = 5000.0  # beyond the effort limit
    status = model.update(data, inp, out)
    assert status == Status.SATURATED and out.saturated and out.applied_torque[0] == arm.effort_limit[0]
    pos, _, jac = arm.handle_kinematics(np.array(out.q), np.array(out.v))
    np.testing.assert_allclose(out.handle_position, pos, atol=1e-12)
    np.testing.assert_allclose(out.handle_jacobian, jac, atol=1e-12)
    for k in range(2000):  # noqa: B007 (k is the last period, read after the loop)
        status = model.update(data, inp, out)
        if status & Status.DIVERGED:
            break
    assert status & Status.DIVERGED and np.max(np.abs(out.v)) > 2.0
    assert "turns at" in str(model.divergence(data)) and data.t == pytest.approx((k + 2) * 1e-3)
    with pytest.raises(InvalidParameter, match="create_output"):
        model.update(data, inp, PlantOutput(arm.n, 1))
