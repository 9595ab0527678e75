"""Linear-quadratic regulators at an equilibrium, continuous or discrete time (python-control).

**Sign convention (paper eq. 7).** The feedback is

    U = U_d + K (x − x_d),

with ``x = (q_active…, q_passive, q̇_active…, q̇_passive)`` in control order (see
:mod:`comanip.control.linearize`). So ``K = −K_lqr`` where ``K_lqr`` is python-control's gain for
``u = −K_lqr x``; the closed loop is ``A + B K`` (Hurwitz) in continuous time and ``Ad + Bd K`` (Schur) in
discrete time. ``K`` minimises ``∫ xᵀ Q x + uᵀ R u dt`` (or ``Σ xᵀ Q x + uᵀ R u``).

For the penducobot at θ0 = −45° with the paper's (Q2, R2) the θ entry of ``K`` is ≈ −√(Q_θθ / R) =
−3.162e6: the paper's K2 = [3162100, …] is written in python-control's sign (u = −K x).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np

from comanip.control.linearize import Linearization
from comanip.exceptions import ComanipError, ControllabilityError, InvalidParameter
from comanip.model.plane import freeze_arrays

__all__ = ["LQRDesignError", "LQRResult", "Weight", "lqr", "lqr_gain", "weight_matrix"]

#: An LQR weight as it is given: a scalar (times I), a diagonal, or a symmetric matrix (see :func:`weight_matrix`).
Weight = float | Sequence[float] | np.ndarray


class LQRDesignError(ComanipError):
    """The Riccati equation has no stabilising solution for these weights (or python-control failed)."""

    def __init__(self, where: str, reason: str) -> None:
        self.where = where
        self.reason = reason
        super().__init__(
            f"LQR design failed at {where}: {reason}. Check that Q weights the unstable modes (Q ≥ 0 with every "
            "unstable mode seen by Q), that R > 0, and that the weights are not so far apart that the problem is "
            "numerically singular (ratios beyond ~1e16)."
        )


def weight_matrix(name: str, value: Weight, size: int, *,
                  definite: bool) -> np.ndarray:
    """A weight as a symmetric matrix: a scalar (times I), a diagonal (``size`` numbers) or a matrix.

    Raises:
        InvalidParameter: wrong shape, not finite, not symmetric, or not positive (semi-)definite.
    """
    a = np.asarray(value, dtype=float)
    if a.ndim == 0:
        a = np.full(size, float(a))
    if a.ndim == 1:
        if a.shape != (size,):
            raise InvalidParameter(name, value, f"{size} diagonal weights, or a {size}×{size} matrix")
        a = np.diag(a)
    if a.shape != (size, size):
        raise InvalidParameter(name, value, f"{size} diagonal weights, or a {size}×{size} matrix")
    if not np.all(np.isfinite(a)):
        raise InvalidParameter(name, value, "finite numbers")
    if not np.allclose(a, a.T, rtol=1e-12, atol=0.0):
        raise InvalidParameter(name, value, "a symmetric matrix")
    a = 0.5 * (a + a.T)
    ev = np.linalg.eigvalsh(a)
    scale = max(float(np.max(np.abs(ev))), 1e-300)
    if definite and ev[0] <= 0.0:
        raise InvalidParameter(name, value, "a positive-definite weight (every input weighted, R > 0)")
    if not definite and ev[0] < -1e-12 * scale:
        raise InvalidParameter(name, value, "a positive semi-definite weight (Q ≥ 0)")
    return a


@dataclass(frozen=True)
class LQRResult:
    """An LQR design at one equilibrium.

    Sign convention: ``U = U_d + K (x − x_d)`` (paper eq. 7), ``K = −K_lqr`` of python-control's
    ``u = −K_lqr x``; ``poles`` are the eigenvalues of ``A + B K`` (continuous, Re < 0) or ``Ad + Bd K``
    (discrete, |z| < 1).

    Attributes:
        K: feedback gain (n_active × 2n) on the control-order state error ``x − x_d``.
        P: the Riccati solution (2n × 2n), cost-to-go ``xᵀ P x``.
        poles: closed-loop eigenvalues.
        Q, R: the weights (matrices).
        discrete: designed on the zero-order-hold model at ``dt``.
        dt: control period [s] of a discrete design, else ``None``.
        state_names: names of the state's components, in order.
        linearization: the model it was designed on.
    """

    K: np.ndarray
    P: np.ndarray
    poles: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    discrete: bool
    dt: float | None
    state_names: tuple[str, ...]
    linearization: Linearization

    def __post_init__(self) -> None:
        freeze_arrays(self, "K", "P", "poles", "Q", "R")

    @property
    def K_lqr(self) -> np.ndarray:
        """python-control's gain, ``−K`` (for ``u = −K_lqr x``)."""
        return -self.K

    @property
    def A_closed(self) -> np.ndarray:
        lin = self.linearization
        if self.discrete:
            return lin.Ad + lin.Bd @ self.K
        return lin.A + lin.B @ self.K

    def is_stabilizing(self, margin: float = 0.0) -> bool:
        """Every closed-loop pole has Re < −margin (continuous) or |z| < 1 − margin (discrete)."""
        if self.discrete:
            return bool(np.all(np.abs(self.poles) < 1.0 - margin))
        return bool(np.all(self.poles.real < -margin))

    def riccati_residual(self) -> float:
        """Relative residual of the algebraic Riccati equation the design solved (≈ 1e-12 when all went well)."""
        lin, P, Q, R = self.linearization, self.P, self.Q, self.R
        if self.discrete:
            A, B = lin.Ad, lin.Bd
            G = R + B.T @ P @ B
            res = A.T @ P @ A - P - A.T @ P @ B @ np.linalg.solve(G, B.T @ P @ A) + Q
            scale = np.linalg.norm(A.T @ P @ A) + np.linalg.norm(P) + np.linalg.norm(Q)
        else:
            A, B = lin.A, lin.B
            res = A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T @ P) + Q
            scale = 2 * np.linalg.norm(A.T @ P) + np.linalg.norm(Q)
        return float(np.linalg.norm(res) / max(scale, 1e-300))


def lqr_gain(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, *, discrete: bool,
             where: str = "the operating point") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(K, P, poles)`` with ``K = −K_lqr`` (see the module docstring); no controllability check.

    Raises:
        LQRDesignError: python-control found no stabilising solution.
    """
    try:
        if discrete:
            k_lqr, P, poles = control.dlqr(A, B, Q, R)
        else:
            k_lqr, P, poles = control.lqr(A, B, Q, R)
    except (ValueError, np.linalg.LinAlgError, control.ControlArgument) as e:
        raise LQRDesignError(where, f"python-control: {e}") from e
    K = -np.asarray(k_lqr, dtype=float)
    P = np.asarray(P, dtype=float)
    poles = np.asarray(poles)
    if not np.all(np.isfinite(K)):
        raise LQRDesignError(where, "the gain is not finite")
    return K, P, poles


def lqr(
    lin: Linearization,
    Q: Weight,
    R: Weight,
    *,
    discrete: bool = False,
) -> LQRResult:
    """LQR gain for the linear model ``lin`` with weights on the control-order state.

    Args:
        lin: the linearisation (with ``dt`` set, via ``linearize(..., dt=)``, for a discrete design).
        Q: state weight on ``(q_active…, q_passive, q̇_active…, q̇_passive)``: ``2n`` diagonal entries or a
            ``2n × 2n`` matrix (for the penducobot the paper's ``(θ, φ, θ̇, φ̇)``).
        R: input weight: a scalar, ``n_active`` diagonal entries, or a matrix.
        discrete: design on the zero-order-hold model ``(Ad, Bd)`` at ``lin.dt``.

    Raises:
        InvalidParameter: bad weights, or a discrete design on a model without ``dt``.
        ControllabilityError: the model is not stabilisable (some uncontrollable mode is not stable).
        LQRDesignError: the Riccati equation has no stabilising solution for these weights.
    """
    nx, nu = lin.B.shape
    Qm = weight_matrix("Q", Q, nx, definite=False)
    Rm = weight_matrix("R", R, nu, definite=True)
    if discrete and lin.Ad is None:
        raise InvalidParameter("discrete", discrete, "a discrete design needs linearize(..., dt=PERIOD)")
    ctrb = lin.controllability
    if not ctrb.stabilizable:
        raise ControllabilityError(
            lin.where, ctrb.rank, ctrb.n,
            f"Its mode λ = {ctrb.weakest_mode.real:.4g}{ctrb.weakest_mode.imag:+.4g}j is neither controllable nor "
            "stable, so no gain stabilises it (paper Remark 4.2: a frictionless passive joint with the arm "
            "horizontal). Move the operating point, or add damping at the passive joint.",
        )
    A, B = (lin.Ad, lin.Bd) if discrete else (lin.A, lin.B)
    K, P, poles = lqr_gain(A, B, Qm, Rm, discrete=discrete, where=lin.where)
    res = LQRResult(K=K, P=P, poles=poles, Q=Qm, R=Rm, discrete=bool(discrete), dt=lin.dt if discrete else None,
                    state_names=lin.state_names, linearization=lin)
    if not res.is_stabilizing():
        raise LQRDesignError(lin.where, f"the closed loop is not stable (poles {np.round(poles, 6)})")
    return res

