"""PlanarArm against independent references: the paper's closed-form penducobot, finite differences."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pinocchio as pin
import pytest

from comanip.data import example_robot_data_urdf, penducobot_urdf
from comanip.exceptions import ComanipWarning
from comanip.model import PlanarArm

# Penducobot parameters (paper §4.5) and the closed form of §4.2, written from the paper.
m, mu, l, L, h, g0 = 10.0, 2.0, 4.0, 5.0, 0.5, 9.81  # noqa: E741 (the paper's notation)
f_O = f_A = 0.8
J_th = m * L**2 / 3 + mu * l**2
J_at = mu * l * h
J_a = mu * h**2
gam_th = m * L / 2 + mu * l
gam_a = mu * h
# (θ̇, α̇) = P (θ̇, φ̇) since α = θ + φ + 3π/2
P = np.array([[1.0, 0.0], [1.0, 1.0]])


def paper_model(q, v):
    """M, C q̇, g and W_f of the paper in (θ, α) coordinates, mapped to (θ, φ) by P."""
    th, phi = q
    al = th + phi + 1.5 * np.pi
    dth, dphi = v
    dal = dth + dphi
    xi, eta = np.cos(th - al), np.sin(th - al)
    M_a = np.array([[J_th, J_at * xi], [J_at * xi, J_a]])
    C_a = np.array([[0.0, J_at * dal * eta], [-J_at * dth * eta, 0.0]])
    g_a = np.array([gam_th * g0 * np.cos(th), gam_a * g0 * np.cos(al)])
    # friction: C_fO = −f_O θ̇ acts on the arm at O; C_fA = f_A φ̇ is the bar's reaction on the arm at A
    C_fO, C_fA = -f_O * dth, f_A * dphi
    W_a = np.array([C_fA + C_fO, -C_fA])
    cqd_a = C_a @ np.array([dth, dal])
    return P.T @ M_a @ P, P.T @ cqd_a, P.T @ g_a, P.T @ W_a


@pytest.fixture(scope="module")
def penducobot() -> PlanarArm:
    return PlanarArm.from_urdf(penducobot_urdf())


@pytest.fixture(scope="module")
def pendubot() -> PlanarArm:
    path = example_robot_data_urdf("double_pendulum_description", "double_pendulum_simple.urdf")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        return PlanarArm.from_urdf(path, passive="joint2", handle="link1", handle_offset=(0.0, 0.0, 0.1))


def random_states(n_states: int, n: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(n_states):
        yield rng.uniform(-np.pi, np.pi, n), rng.uniform(-2.0, 2.0, n)


def rel_err(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b)))


def test_penducobot_structure(penducobot):
    assert penducobot.active_names == ("theta",)
    assert penducobot.passive_name == "phi"
    assert penducobot.handle_frame == "handle"
    np.testing.assert_allclose(np.abs(penducobot.plane.normal), [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(penducobot.plane.e2, [0, 0, 1], atol=1e-15)  # up, against gravity
    np.testing.assert_allclose(penducobot.damping, [f_O, f_A])


def test_penducobot_matches_paper_closed_form(penducobot):
    """M, C q̇, g and friction at 200 seeded random states, relative 1e-9."""
    worst = 0.0
    for q, v in random_states(200, 2, seed=1):
        M_ref, cqd_ref, g_ref, W_ref = paper_model(q, v)
        M = penducobot.mass_matrix(q)
        g = penducobot.gravity(q)
        cqd = penducobot.nonlinear_effects(q, v) - g
        W = -penducobot.damping_torque(v)
        worst = max(worst, rel_err(M, M_ref), rel_err(cqd, cqd_ref), rel_err(g, g_ref), rel_err(W, W_ref))
    assert worst < 1e-9, worst


def test_penducobot_angle_convention(penducobot):
    """θ = 0 is horizontal along +x, positive θ lifts the handle; φ = 0 puts the bar on the arm's right."""
    np.testing.assert_allclose(penducobot.handle_position([0.0, 0.0]), [L, 0.0], atol=1e-12)
    p = penducobot.handle_position([0.3, 0.0])
    np.testing.assert_allclose(p, [L * np.cos(0.3), L * np.sin(0.3)], atol=1e-12)
    model, data = penducobot.model, penducobot.data
    pin.framesForwardKinematics(model, data, np.array([-np.pi / 4, np.pi / 4]))
    load = data.oMf[model.getFrameId("load")].translation
    # load straight below A
    np.testing.assert_allclose(load, [l * np.cos(np.pi / 4), 0.0, -l * np.sin(np.pi / 4) - h], atol=1e-12)


def central_jacobian(fun, x, eps):
    cols = []
    for i in range(len(x)):
        dx = np.zeros_like(x)
        dx[i] = eps
        cols.append((fun(x + dx) - fun(x - dx)) / (2 * eps))
    return np.column_stack(cols)


@pytest.mark.parametrize("robot", ["penducobot", "pendubot"])
def test_handle_jacobian_and_acceleration_finite_differences(robot, request):
    arm = request.getfixturevalue(robot)
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, arm.n)
        v = rng.uniform(-1.5, 1.5, arm.n)
        a = rng.uniform(-3.0, 3.0, arm.n)
        J = arm.handle_jacobian(q)
        J_fd = central_jacobian(arm.handle_position, q, 1e-6)
        np.testing.assert_allclose(J, J_fd, atol=1e-8)  # central differences: O(eps²) + roundoff
        assert np.all(J[:, arm.passive_index] == 0.0)
        np.testing.assert_allclose(arm.handle_velocity(q, v), J @ v, atol=1e-12)
        pos, vel, jac = arm.handle_kinematics(q, v)
        np.testing.assert_allclose(pos, arm.handle_position(q), atol=1e-12)
        np.testing.assert_allclose(vel, J @ v, atol=1e-12)
        np.testing.assert_allclose(jac, J, atol=1e-12)

        # classical acceleration = d/dt (J q̇) along q(t) = q + v t + a t²/2
        def vel_at(t, q=q, v=v, a=a):
            return arm.handle_velocity(q + v * t + 0.5 * a * t * t, v + a * t)

        eps = 1e-5
        acc_fd = (vel_at(eps) - vel_at(-eps)) / (2 * eps)
        np.testing.assert_allclose(arm.handle_acceleration(q, v, a), acc_fd, atol=1e-7)


@pytest.mark.parametrize("robot", ["penducobot", "pendubot"])
def test_forward_dynamics_matches_separate_computation(robot, request):
    arm = request.getfixturevalue(robot)
    for q, v in random_states(50, arm.n, seed=3):
        rng = np.random.default_rng(int(1000 * abs(q[0])))
        u = rng.uniform(-50, 50, len(arm.active_indices))
        F = rng.uniform(-20, 20, 2)
        M = arm.mass_matrix(q)
        hq = arm.nonlinear_effects(q, v)
        tau = arm.joint_torque(u) - arm.damping * v + arm.handle_jacobian(q).T @ F
        ref = np.linalg.solve(M, tau - hq)
        assert rel_err(arm.forward_dynamics(q, v, u, F), ref) < 1e-9
        ref0 = np.linalg.solve(M, arm.joint_torque(u) - arm.damping * v - hq)
        assert rel_err(arm.forward_dynamics(q, v, u), ref0) < 1e-9
        assert rel_err(arm.forward_dynamics_tau(q, v, arm.joint_torque(u)), ref0) < 1e-9


def test_penducobot_forward_dynamics_matches_paper(penducobot):
    for q, v in random_states(100, 2, seed=11):
        u = np.array([150.0 * np.sin(q[0])])
        F = np.array([3.0, -4.0])
        M_ref, cqd_ref, g_ref, W_ref = paper_model(q, v)
        th = q[0]
        # handle at L (cos θ, sin θ): J = L (−sin θ, cos θ; 0 0)ᵀ, torque on θ only
        tau_h = np.array([L * (-np.sin(th) * F[0] + np.cos(th) * F[1]), 0.0])
        ref = np.linalg.solve(M_ref, np.array([u[0], 0.0]) + W_ref + tau_h - cqd_ref - g_ref)
        assert rel_err(penducobot.forward_dynamics(q, v, u, F), ref) < 1e-9


@pytest.mark.parametrize("theta_deg", [-80.0, -45.0, 0.0, 30.0, 75.0])
def test_hanging_equilibrium_is_a_potential_minimum(penducobot, theta_deg):
    th = np.radians(theta_deg)
    eq = penducobot.hanging_equilibrium(th)
    # paper §4.4: stable when α = 3π/2 (the bar hangs straight down), i.e. φ = −θ
    np.testing.assert_allclose(eq.q_passive, -th, atol=1e-12)
    assert eq.stable and eq.stiffness > 0
    np.testing.assert_allclose(eq.stiffness, gam_a * g0, rtol=1e-9)  # ∂²V/∂φ² = μ h g at the bottom
    np.testing.assert_allclose(eq.active_torque, [gam_th * g0 * np.cos(th)], rtol=1e-9)
    V0 = penducobot.potential_energy(eq.q)
    for dphi in np.linspace(-np.pi, np.pi, 37):
        if dphi == 0.0:
            continue
        q = eq.q.copy()
        q[1] += dphi
        assert penducobot.potential_energy(q) > V0
    assert abs(penducobot.gravity(eq.q)[1]) < 1e-12


def test_pendubot_from_example_robot_data(pendubot):
    assert pendubot.active_names == ("joint1",)
    assert pendubot.passive_name == "joint2"
    # interaction point at the tip of link 1 (0.1 m along its z axis), which joint2 does not move
    np.testing.assert_allclose(pendubot.handle_position(np.zeros(2)), [0.0, 0.1], atol=1e-12)
    np.testing.assert_allclose(pendubot.handle_position([0.0, 1.0]), [0.0, 0.1], atol=1e-12)
    # joint1's effort limit of 0 is taken as unlimited once the passive joint is named
    assert np.isinf(pendubot.effort_limit[0])
    eq = pendubot.hanging_equilibrium(0.3)
    assert eq.stable
    # link 2's COM is on its +z axis: hanging means its absolute angle is π
    np.testing.assert_allclose((0.3 + eq.q_passive) % (2 * np.pi), np.pi, atol=1e-12)


def test_pendubot_warns_about_zero_effort():
    path = example_robot_data_urdf("double_pendulum_description", "double_pendulum_simple.urdf")
    with pytest.warns(ComanipWarning, match=r"joint1.*effort limit 0.*unlimited"):
        PlanarArm.from_urdf(path, passive="joint2", handle="link1")


def test_exposed_state_is_read_only(penducobot):
    for arr in (penducobot.damping, penducobot.effort_limit, penducobot.plane.normal, penducobot.selection,
                penducobot.lower_limit, penducobot.upper_limit, penducobot.velocity_limit):
        with pytest.raises(ValueError, match="read-only"):
            arr[0] = 1.0
    eq = penducobot.hanging_equilibrium(0.0)
    with pytest.raises(ValueError, match="read-only"):
        eq.q[0] = 1.0
    with pytest.raises(AttributeError):
        penducobot.plane = None  # type: ignore[misc]


def test_results_do_not_alias_internal_buffers(penducobot):
    q, v = np.array([0.1, 0.2]), np.array([0.3, -0.4])
    a1 = penducobot.forward_dynamics(q, v, np.array([10.0]))
    a1_copy = a1.copy()
    penducobot.forward_dynamics(q, -v, np.array([-10.0]))
    np.testing.assert_array_equal(a1, a1_copy)
    M1 = penducobot.mass_matrix(q)
    M1_copy = M1.copy()
    penducobot.mass_matrix(-q)
    np.testing.assert_array_equal(M1, M1_copy)


# --------------------------------------------------------------------------- #
# vectors: numpy arrays, lists and tuples alike; a wrong length is refused by name                         #
# --------------------------------------------------------------------------- #
Q0, V0, A0, U0, F0 = [0.1, -0.3], [0.2, 0.5], [-1.0, 0.7], [12.0], [3.0, -4.0]


def _bare(arm):
    """The same quantities from Pinocchio directly, on numpy arrays (the reference for the wrappers)."""
    model, data = arm.model, arm.model.createData()
    q, v, a = np.array(Q0), np.array(V0), np.array(A0)
    basis, origin = arm.plane.basis, arm.plane.origin
    fid = arm.handle_frame_id
    lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    j = basis.T @ pin.computeFrameJacobian(model, data, q, fid, lwa)[:3]
    tau = np.array([U0[0], 0.0]) - arm.damping * v + j.T @ np.array(F0)
    kin = model.createData()  # kinematics to q̈ = a, apart from the dynamics calls below (aba writes data.a)
    pin.forwardKinematics(model, kin, q, v, a)
    return {
        "mass_matrix": pin.crba(model, data, q),
        "nonlinear_effects": pin.nonLinearEffects(model, data, q, v),
        "gravity": pin.computeGeneralizedGravity(model, data, q),
        "forward_dynamics": pin.aba(model, data, q, v, tau),
        "handle_position": basis.T @ (pin.updateFramePlacement(model, kin, fid).translation - origin),
        "handle_jacobian": j,
        "handle_velocity": j @ v,
        "handle_acceleration": basis.T @ pin.getFrameClassicalAcceleration(model, kin, fid, lwa).linear,
    }


CALLS = {  # method: arguments (a function of the container type)
    "mass_matrix": lambda c: (c(Q0),),
    "nonlinear_effects": lambda c: (c(Q0), c(V0)),
    "gravity": lambda c: (c(Q0),),
    "forward_dynamics": lambda c: (c(Q0), c(V0), c(U0), c(F0)),
    "handle_position": lambda c: (c(Q0),),
    "handle_jacobian": lambda c: (c(Q0),),
    "handle_velocity": lambda c: (c(Q0), c(V0)),
    "handle_acceleration": lambda c: (c(Q0), c(V0), c(A0)),
}


@pytest.mark.parametrize("container", [np.array, list, tuple], ids=["array", "list", "tuple"])
@pytest.mark.parametrize("method", list(CALLS))
def test_vectors_may_be_lists_or_tuples(penducobot, method, container):
    got = getattr(penducobot, method)(*CALLS[method](container))
    np.testing.assert_allclose(got, _bare(penducobot)[method], rtol=1e-12, atol=1e-12)


def test_other_vector_methods_take_lists(penducobot):
    arm = penducobot
    np.testing.assert_allclose(arm.damping_torque(V0), [0.8 * V0[0], 0.8 * V0[1]], rtol=1e-15)
    np.testing.assert_array_equal(arm.joint_torque(U0), [U0[0], 0.0])
    np.testing.assert_array_equal(arm.joint_torque(U0[0]), [U0[0], 0.0])  # one active joint: a number will do
    M = pin.crba(arm.model, arm.model.createData(), np.array(Q0))
    assert arm.kinetic_energy(Q0, tuple(V0)) == pytest.approx(0.5 * np.array(V0) @ M @ np.array(V0), rel=1e-12)
    tau = [5.0, -1.0]
    np.testing.assert_allclose(arm.forward_dynamics_tau(Q0, V0, tau),
                               np.linalg.solve(M, np.array(tau) - arm.damping * V0
                                               - pin.nonLinearEffects(arm.model, arm.model.createData(),
                                                                      np.array(Q0), np.array(V0))), rtol=1e-10)
    np.testing.assert_allclose(arm.force_to_world(F0), 3.0 * arm.plane.e1 - 4.0 * arm.plane.e2, rtol=1e-15)
    p = arm.plane.origin + 2.0 * arm.plane.e1 + 0.5 * arm.plane.e2
    np.testing.assert_allclose(arm.plane.to_plane(list(p)), [2.0, 0.5], atol=1e-12)
    np.testing.assert_allclose(arm.plane.vector_to_world((1.0, 0.0)), arm.plane.e1, atol=0)
    arm.potential_energy(tuple(Q0))


WRONG = [  # (method, arguments, the argument the message names, its expected length)
    ("mass_matrix", ([0.1, 0.2, 0.3],), "q", 2),
    ("gravity", ([0.1],), "q", 2),
    ("nonlinear_effects", (Q0, [1.0]), "v", 2),
    ("forward_dynamics", (Q0, V0, [1.0, 2.0]), "u", 1),
    ("forward_dynamics", (Q0, [0.0, 0.0, 0.0], U0), "v", 2),
    ("forward_dynamics", ([0.0], V0, U0), "q", 2),
    ("forward_dynamics", (Q0, V0, U0, [1.0, 2.0, 3.0]), "force", 2),
    ("forward_dynamics", (np.zeros(3), np.zeros(2), np.zeros(1)), "q", 2),  # arrays are checked as well
    ("forward_dynamics_tau", (Q0, V0, [1.0]), "tau", 2),
    ("handle_kinematics", (Q0, [[0.0, 0.0]]), "v", 2),
    ("handle_acceleration", (Q0, V0, [0.0]), "a", 2),
    ("joint_torque", ([1.0, 2.0],), "u", 1),
    ("force_to_world", ([1.0],), "force", 2),
    ("hanging_equilibrium", ([0.1, 0.2],), "q_active", 1),
    ("handle_position", ("theta",), "q", 2),
]


@pytest.mark.parametrize(("method", "args", "name", "n"), WRONG, ids=[f"{w[0]}-{w[2]}" for w in WRONG])
def test_wrong_vectors_are_refused_by_name(penducobot, method, args, name, n):
    from comanip.exceptions import InvalidParameter

    with pytest.raises(InvalidParameter, match=rf"^invalid {name} = .*: needs {n} values?: ") as info:
        getattr(penducobot, method)(*args)
    assert info.value.name == name
    assert "C++" not in str(info.value) and "Boost" not in str(info.value)


# --------------------------------------------------------------------------- #
# one rule for a joint's usable range                                          #
# --------------------------------------------------------------------------- #
def _range_arm(shoulder_type, limit):
    def link(name, mass, com):
        return (f'<link name="{name}"><inertial><origin xyz="{com}"/><mass value="{mass}"/>'
                f'<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.8" iyz="0" izz="0.8"/></inertial></link>')
    return ('<?xml version="1.0"?><robot name="t"><link name="base"/>'
            f'<joint name="shoulder" type="{shoulder_type}"><parent link="base"/><child link="arm"/>'
            f'<axis xyz="0 -1 0"/>{limit}</joint>' + link("arm", 10.0, "0.5 0 0")
            + '<joint name="swing" type="revolute"><parent link="arm"/><child link="load"/><origin xyz="1 0 0"/>'
            '<axis xyz="0 -1 0"/><limit lower="-1" upper="1" effort="0" velocity="2"/></joint>'
            + link("load", 2.0, "0 0 -0.5")
            + '<joint name="hj" type="fixed"><parent link="arm"/><child link="handle"/><origin xyz="1 0 0"/></joint>'
            '<link name="handle"/></robot>')


PI = math.pi
RANGE_CASES = {  # shoulder joint → its usable range (lower, upper, from_urdf)
    "finite limits": ("revolute", '<limit lower="-0.5" upper="1.5" effort="100" velocity="2"/>', (-0.5, 1.5, True)),
    "zero limits": ("revolute", '<limit lower="0" upper="0" effort="100" velocity="2"/>', (-PI, PI, False)),
    "missing limits": ("revolute", '<limit effort="100" velocity="2"/>', (-PI, PI, False)),
    "continuous": ("continuous", '<limit effort="100" velocity="2"/>', (-PI, PI, False)),
    "wider than 4π": ("revolute", '<limit lower="-10" upper="10" effort="100" velocity="2"/>', (-PI, PI, False)),
}


@pytest.mark.parametrize("case", RANGE_CASES)
def test_usable_range_of_a_joint(case):
    from comanip.model import usable_range
    from comanip.scenario import parse_scenario
    from comanip.scenario.defaults import schedule_range
    from comanip.sim.simulate import initial_configuration

    kind, limit, expected = RANGE_CASES[case]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        arm = PlanarArm.from_xml(_range_arm(kind, limit), source=case)
    assert arm.usable_range(0) == pytest.approx(expected)
    assert arm.usable_range(0) == usable_range(arm.lower_limit[0], arm.upper_limit[0])
    # the users of the rule agree: the schedule's (and comanip check's) range, the default start (its middle)
    lower, upper, from_urdf = schedule_range(arm)
    assert (lower[0], upper[0], from_urdf[0]) == pytest.approx(expected)
    q = initial_configuration(parse_scenario({}), arm)
    assert q[0] == pytest.approx(0.5 if expected[2] else 0.0, abs=1e-15)


def test_usable_range_edges():
    from comanip.model import usable_range

    assert usable_range(-2 * PI, 2 * PI) == (-2 * PI, 2 * PI, True)  # exactly 4π: still a range
    assert usable_range(1.0, -1.0) == (-PI, PI, False)  # upper below lower
    assert usable_range(-math.inf, 1.0) == (-PI, PI, False)
    assert usable_range(math.nan, 1.0) == (-PI, PI, False)
