"""Linearisation at hanging equilibria: finite differences, the penducobot's closed form, controllability."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from comanip.control import check_controllability, linearize
from comanip.data import example_robot_data_urdf, penducobot_urdf
from comanip.exceptions import ComanipWarning, InvalidParameter
from comanip.model import PlanarArm
from comanip.model.chains import planar_chain_urdf

# penducobot parameters (paper §4.5)
m, mu, ell, L, h, g, fO, fA = 10.0, 2.0, 4.0, 5.0, 0.5, 9.81, 0.8, 0.8  # ell: the paper's l


def penducobot(damping: float | None = None) -> PlanarArm:
    xml = penducobot_urdf().read_text()
    if damping is not None:
        xml = xml.replace('damping="0.8"', f'damping="{damping}"')
    return PlanarArm.from_xml(xml)


def double_pendulum() -> PlanarArm:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)  # joint1's effort 0 taken as unlimited
        return PlanarArm.from_urdf(
            example_robot_data_urdf("double_pendulum_description", "double_pendulum_simple.urdf"),
            passive="joint2", handle="link1", handle_offset=(0, 0, 0.1),
        )


def three_joint_arm() -> PlanarArm:
    return PlanarArm.from_xml(planar_chain_urdf(3, link_lengths=[1.0, 0.8, 0.6], masses=[6.0, 4.0, 2.0],
                                                damping=[0.5, 0.4, 0.3, 0.2]))


def finite_difference_ab(arm: PlanarArm, q0: np.ndarray, u0: np.ndarray, eps: float = 1e-6):
    """Central differences of x ↦ (q̇, forward_dynamics(q, q̇, u)) in control order (independent of the code)."""
    order = [*arm.active_indices, arm.passive_index]
    n, na = arm.n, arm.n - 1

    def f(x, u):
        q = np.empty(n)
        v = np.empty(n)
        q[order] = x[:n]
        v[order] = x[n:]
        a = arm.forward_dynamics(q, v, u)
        return np.concatenate([v[order], a[order]])

    x0 = np.concatenate([q0[order], np.zeros(n)])
    A = np.zeros((2 * n, 2 * n))
    for j in range(2 * n):
        e = np.zeros(2 * n)
        e[j] = eps
        A[:, j] = (f(x0 + e, u0) - f(x0 - e, u0)) / (2 * eps)
    B = np.zeros((2 * n, na))
    for j in range(na):
        du = np.zeros(na)
        du[j] = eps * max(1.0, abs(u0[j]))
        B[:, j] = (f(x0, u0 + du) - f(x0, u0 - du)) / (2 * du[j])
    return A, B


def rel(a, b):
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300)


CASES = [
    ("penducobot", penducobot, [[-math.pi / 4], [0.0], [0.6], [-1.3]]),
    ("double_pendulum", double_pendulum, [[0.0], [0.4], [-2.0], [2.9]]),
    ("3-joint arm", three_joint_arm, [[0.0, 0.0, 0.0], [0.3, -0.5, 0.8], [-1.2, 0.9, 0.2], [1.4, 1.1, -0.7]]),
]


@pytest.mark.parametrize("name, make, points", CASES, ids=[c[0] for c in CASES])
def test_analytic_ab_equal_central_finite_differences(name, make, points):
    arm = make()
    for qa in points:
        with warnings.catch_warnings():
            # the stretched-out 3-joint arm is close to losing control of the swing (see the linearize docs)
            warnings.simplefilter("ignore", ComanipWarning)
            lin = linearize(arm, qa)
        assert np.linalg.norm(arm.gravity(lin.q0)[arm.passive_index]) < 1e-9  # an equilibrium
        np.testing.assert_allclose(lin.u0, arm.gravity(lin.q0)[list(arm.active_indices)], rtol=1e-12, atol=1e-9)
        # at (q0, 0, u0) the forward dynamics vanish
        assert np.max(np.abs(arm.forward_dynamics(lin.q0, np.zeros(arm.n), lin.u0))) < 1e-9
        A_fd, B_fd = finite_difference_ab(arm, np.array(lin.q0), np.array(lin.u0))
        assert rel(lin.A, A_fd) < 1e-6, (name, qa, rel(lin.A, A_fd))
        assert rel(lin.B, B_fd) < 1e-6, (name, qa, rel(lin.B, B_fd))


def test_unstable_upright_equilibrium_is_linearised_too():
    arm = penducobot()
    lin = linearize(arm, [-math.pi / 4], q_passive=math.pi / 4 + math.pi)  # load straight up
    assert not lin.stable_equilibrium
    A_fd, B_fd = finite_difference_ab(arm, np.array(lin.q0), np.array(lin.u0))
    assert rel(lin.A, A_fd) < 1e-6 and rel(lin.B, B_fd) < 1e-6
    assert np.max(lin.open_loop_poles.real) > 1.0  # an inverted pendulum
    with pytest.raises(InvalidParameter, match="not an equilibrium"):
        linearize(arm, [-math.pi / 4], q_passive=0.3)


def closed_form_penducobot(theta0: float):
    """A, B on (θ, φ, θ̇, φ̇) from the Lagrangian written by hand (independent of Pinocchio).

    Load at A + h (sin(θ+φ), −cos(θ+φ)) with A = l (cos θ, sin θ):
      M11 = mL²/3 + μ(l² + h² + 2 l h sin φ),  M12 = μ(h² + l h sin φ),  M22 = μ h²,
      V = (mL/2 + μl) g sin θ − μ g h cos(θ + φ),  friction −f_O θ̇, −f_A φ̇.
    The hanging equilibrium is φ0 = −θ0; there ∂²V/∂q² = [[−γθ g sin θ0 + μgh, μgh], [μgh, μgh]].
    """
    phi0 = -theta0
    m12 = mu * (h**2 + ell * h * math.sin(phi0))
    M = np.array([[m * L**2 / 3 + mu * (ell**2 + h**2 + 2 * ell * h * math.sin(phi0)), m12], [m12, mu * h**2]])
    gam = m * L / 2 + mu * ell
    K = np.array([[-gam * g * math.sin(theta0) + mu * g * h, mu * g * h], [mu * g * h, mu * g * h]])
    D = np.diag([fO, fA])
    Mi = np.linalg.inv(M)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ K, -Mi @ D]])
    B = np.vstack([np.zeros((2, 1)), Mi[:, [0]]])
    return A, B, np.array([theta0, phi0]), gam * g * math.cos(theta0)


@pytest.mark.parametrize("theta0_deg", [-45.0, -80.0, 0.0, 30.0, 85.0])
def test_penducobot_closed_form(theta0_deg):
    theta0 = math.radians(theta0_deg)
    A, B, q0, u0 = closed_form_penducobot(theta0)
    lin = linearize(penducobot(), [theta0])
    np.testing.assert_allclose(lin.q0, q0, atol=1e-12)
    assert lin.u0[0] == pytest.approx(u0, rel=1e-12)
    np.testing.assert_allclose(lin.A, A, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(lin.B, B, rtol=1e-10, atol=1e-12)
    assert lin.state_names == ("theta", "phi", "theta_dot", "phi_dot")


def test_penducobot_b_matches_paper_eq8():
    """Paper eq. (8): in (θ, α) coordinates B = Δ (0, 0, J_α, J_αθ sin θ0), Δ = 1/det M(x0)."""
    theta0 = math.radians(-45.0)
    lin = linearize(penducobot(), [theta0])
    J_t, J_at, J_a = m * L**2 / 3 + mu * ell**2, mu * ell * h, mu * h**2
    xi = math.cos(theta0 - 1.5 * math.pi)  # cos(θ − α) at α0 = 3π/2
    delta = 1.0 / (J_a * J_t - (J_at * xi) ** 2)
    # α̇ = θ̇ + φ̇, so the α-row of B is the sum of the θ and φ rows
    b_alpha = np.array([lin.B[2, 0], lin.B[2, 0] + lin.B[3, 0]])
    np.testing.assert_allclose(b_alpha, delta * np.array([J_a, J_at * math.sin(theta0)]), rtol=1e-12)


def test_penducobot_open_loop_at_minus_45_is_stable_with_two_oscillating_modes():
    """Paper §4.5: 'The linearized system is stable in open loop and has two oscillating modes.'"""
    poles = linearize(penducobot(), [math.radians(-45.0)]).open_loop_poles
    assert np.all(poles.real < 0)
    assert np.count_nonzero(poles.imag > 1e-6) == 2  # two complex-conjugate pairs
    assert np.count_nonzero(np.abs(poles.imag) > 1e-6) == 4


def test_discrete_model_is_the_zero_order_hold_response():
    """Ad, Bd against an independent integration of the linear ODE over one period with a held input."""
    lin = linearize(penducobot(), [math.radians(-45.0)], dt=0.01)
    assert lin.dt == 0.01
    x0 = np.array([0.01, -0.02, 0.03, 0.04])
    u = np.array([0.5])
    sol = solve_ivp(lambda t, x: lin.A @ x + lin.B @ u, (0.0, 0.01), x0, rtol=1e-12, atol=1e-14, method="DOP853")
    np.testing.assert_allclose(lin.Ad @ x0 + lin.Bd @ u, sol.y[:, -1], rtol=1e-9, atol=1e-13)
    with pytest.raises(InvalidParameter):
        lin.discretize(0.0)


def test_control_order_when_the_passive_joint_is_not_last():
    """A chain whose passive joint comes first in the model: the state is still (active…, passive, …)."""
    lin = linearize(three_joint_arm(), [0.1, 0.2, 0.3])
    assert lin.state_names[:4] == ("joint1", "joint2", "joint3", "load_joint")
    x = np.arange(8.0)
    np.testing.assert_array_equal(lin.to_control(lin.to_model(x)), x)


def test_frictionless_horizontal_arm_loses_controllability_remark_4_2():
    arm = penducobot(damping=0.0)
    with pytest.warns(ComanipWarning, match=r"Remark 4\.2"):
        lin = linearize(arm, [0.0])
    assert not lin.controllability.controllable
    assert not lin.controllability.stabilizable  # the load's undamped swing cannot be reached
    assert abs(lin.controllability.weakest_mode.imag) == pytest.approx(math.sqrt(g / h), rel=0.05)
    with pytest.warns(ComanipWarning, match="close to losing"):
        near = linearize(arm, [math.radians(0.1)])
    assert near.controllability.controllable
    with warnings.catch_warnings():
        warnings.simplefilter("error", ComanipWarning)
        linearize(arm, [math.radians(-45.0)])  # far from horizontal: no warning
        linearize(penducobot(), [0.0])  # with the paper's friction: controllable at horizontal, no warning


def test_paper_determinant_formula_sign_of_controllability():
    """Kalman's rank and the PBH test agree on the penducobot at a few angles (with friction: full rank)."""
    for th in (-1.2, -0.5, 0.0, 0.7):
        lin = linearize(penducobot(), [th])
        A, B = lin.A, lin.B
        C = np.hstack([np.linalg.matrix_power(A, k) @ B for k in range(4)])
        assert np.linalg.matrix_rank(C, tol=1e-12 * np.linalg.norm(C)) == 4
        assert lin.controllability.controllable
    c = check_controllability(np.diag([-1.0, 2.0]), np.array([[1.0], [0.0]]))
    assert c.rank == 1 and not c.stabilizable
    c = check_controllability(np.diag([-1.0, 2.0]), np.array([[0.0], [1.0]]))
    assert c.rank == 1 and c.stabilizable


def test_linear_matrices_take_lists_and_refuse_wrong_lengths_by_name():
    from comanip.control.linearize import linear_matrices
    from comanip.exceptions import InvalidParameter

    arm = PlanarArm.from_urdf(penducobot_urdf())
    q0 = arm.hanging_equilibrium([-math.pi / 4]).q
    A, B, _ = linear_matrices(arm, np.array(q0))
    A2, B2, _ = linear_matrices(arm, [float(x) for x in q0])
    np.testing.assert_array_equal(A, A2)
    np.testing.assert_array_equal(B, B2)
    with pytest.raises(InvalidParameter, match=r"q0.*needs 2 values"):
        linear_matrices(arm, [0.1, 0.2, 0.3])
