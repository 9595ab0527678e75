"""LQR designs: sign convention, closed-loop stability for the paper's weights, optimality, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from comanip.control import LQRDesignError, linearize, lqr
from comanip.data import penducobot_urdf
from comanip.exceptions import ControllabilityError, InvalidParameter
from comanip.model import PlanarArm
from comanip.model.chains import planar_chain_urdf

Q1, R1 = (1.0, 1e-11, 1e-8, 1e-1), 1e-9
Q2, R2 = (1e4, 1e-6, 1e-3, 1e-3), 1e-9
THETA0 = math.radians(-45.0)


@pytest.fixture(scope="module")
def pendulum_lin():
    return linearize(PlanarArm.from_urdf(penducobot_urdf()), [THETA0], dt=1e-3)


@pytest.mark.parametrize("Q, R", [(Q1, R1), (Q2, R2)], ids=["Q1R1", "Q2R2"])
@pytest.mark.parametrize("discrete", [False, True], ids=["continuous", "discrete"])
def test_paper_weights_give_a_stable_closed_loop(pendulum_lin, Q, R, discrete):
    res = lqr(pendulum_lin, Q, R, discrete=discrete)
    assert res.K.shape == (1, 4)
    assert res.state_names == ("theta", "phi", "theta_dot", "phi_dot")
    np.testing.assert_array_equal(res.K_lqr, -res.K)
    # the sign convention: U = U_d + K (x − x_d) makes A + B K Hurwitz (Ad + Bd K Schur)
    lin = pendulum_lin
    closed = lin.Ad + lin.Bd @ res.K if discrete else lin.A + lin.B @ res.K
    eig = np.linalg.eigvals(closed)
    if discrete:
        assert np.all(np.abs(eig) < 1.0)
    else:
        assert np.all(eig.real < 0.0)
    np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(res.poles), rtol=1e-6, atol=1e-9)
    assert res.is_stabilizing()
    assert res.riccati_residual() < 1e-8


def test_gain_is_minus_r_inverse_bt_p_from_an_independent_riccati_solve(pendulum_lin):
    """K = −R⁻¹ Bᵀ P with P from scipy's CARE solved here on a rescaled problem (same optimum)."""
    lin = pendulum_lin
    res = lqr(lin, Q2, R2)
    # the cost scales: (Q, R) → (Q/R, 1) gives the same gain and P/R
    P = scipy.linalg.solve_continuous_are(lin.A, lin.B, np.diag(Q2) / R2, np.eye(1))
    K_ref = -(lin.B.T @ P)
    np.testing.assert_allclose(res.K, K_ref, rtol=1e-6)
    np.testing.assert_allclose(res.P / R2, P, rtol=1e-6)


def lyapunov_cost(A, B, K, Q, R):
    """P_K of the cost ∫ xᵀ(Q + Kᵀ R K)x dt of the stable closed loop A + B K (Lyapunov equation)."""
    Acl = A + B @ K
    return scipy.linalg.solve_continuous_lyapunov(Acl.T, -(Q + K.T @ R @ K))


def test_the_gain_is_optimal_among_perturbed_gains():
    lin = linearize(PlanarArm.from_urdf(penducobot_urdf()), [THETA0])
    Q, R = np.diag([10.0, 5.0, 1.0, 1.0]), np.array([[0.01]])
    res = lqr(lin, Q, R)
    base = np.trace(lyapunov_cost(lin.A, lin.B, res.K, Q, R))
    np.testing.assert_allclose(lyapunov_cost(lin.A, lin.B, res.K, Q, R), res.P, rtol=1e-8, atol=1e-10)
    rng = np.random.default_rng(0)
    for _ in range(20):
        K = res.K * (1.0 + 0.05 * rng.standard_normal(res.K.shape))
        if np.all(np.linalg.eigvals(lin.A + lin.B @ K).real < 0):
            assert np.trace(lyapunov_cost(lin.A, lin.B, K, Q, R)) > base


def test_paper_k2_theta_entry(pendulum_lin):
    """The θ entry is the one the paper's coordinates (φ or α) and ordering cannot change; with R tiny it is
    ≈ √(Q_θθ/R) = 3.1623e6. The paper prints K2 = [3162100, ...] in python-control's sign (u = −K x)."""
    res = lqr(pendulum_lin, Q2, R2)
    assert res.K_lqr[0, 0] == pytest.approx(3162100.0, rel=1e-4)


def test_multi_input_design_on_a_three_joint_arm():
    arm = PlanarArm.from_xml(planar_chain_urdf(3))
    lin = linearize(arm, [0.3, -0.4, 0.5], dt=2e-3)
    for discrete in (False, True):
        res = lqr(lin, [1, 1, 1, 1, 0.1, 0.1, 0.1, 0.1], [1e-3, 1e-3, 1e-3], discrete=discrete)
        assert res.K.shape == (3, 8)
        assert res.is_stabilizing()
        assert res.dt == (2e-3 if discrete else None)


def test_uncontrollable_and_failed_designs_raise():
    xml = penducobot_urdf().read_text().replace('damping="0.8"', 'damping="0"')
    arm = PlanarArm.from_xml(xml)
    with pytest.warns(UserWarning):
        lin = linearize(arm, [0.0])
    with pytest.raises(ControllabilityError, match=r"Remark 4\.2"):
        lqr(lin, Q1, R1)
    # frictionless at −45°: controllable, but Q = 0 cannot see the undamped swing
    with pytest.raises(LQRDesignError):
        lqr(linearize(arm, [THETA0]), 0.0, 1.0)


def test_weights_are_validated(pendulum_lin):
    with pytest.raises(InvalidParameter, match="Q"):
        lqr(pendulum_lin, [1, 2, 3], 1.0)
    with pytest.raises(InvalidParameter, match="Q"):
        lqr(pendulum_lin, [1, -2, 3, 4], 1.0)
    with pytest.raises(InvalidParameter, match="R"):
        lqr(pendulum_lin, Q1, 0.0)
    with pytest.raises(InvalidParameter, match="Q"):
        lqr(pendulum_lin, np.array([[1, 1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]), 1.0)
    with pytest.raises(InvalidParameter, match="discrete"):
        lqr(linearize(PlanarArm.from_urdf(penducobot_urdf()), [THETA0]), Q1, R1, discrete=True)
