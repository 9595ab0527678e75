"""Planar-chain kinematics of the interaction point (IP): the one place where FK, J, J̇q̇ and Jᵀ F are written.

With parallel axes, the IP is ``x = c₁ + Σ_k Rot(Φ_k) d_k`` over the active joints ``k`` that carry it (in model
order), with ``d_k`` the in-plane vector from joint ``k``'s axis to the next one's (the last: to the IP) at
``q = 0`` and ``Φ_k = Σ_{j ≤ k} σ_j q_j`` (``σ_j = ±1``: the axis along or against the plane's normal). Then

    ∂x/∂q_k = σ_k ⊥(x − c_k),  ⊥(a, b) = (−b, a),  x − c_k = Σ_{i ≥ k} Rot(Φ_i) d_i,
    J̇ q̇ = −Σ_k Ω_k² Rot(Φ_k) d_k,  Ω_k = Σ_{j ≤ k} σ_j q̇_j,

and an in-plane force ``F`` at the IP gives the joint torques ``Jᵀ F``. In-plane vectors are computed as complex
numbers (``Rot(Φ) d = e^{iΦ} d``). Active joints that do not carry the IP
have zero columns. With one active joint the IP moves on an arc of radius ``r = |d₁|`` and its unit tangent is
``J / r``. Positions are in the plane's coordinates ``(e1, e2)`` of :attr:`PlanarArm.plane` [m].

:func:`damped_pseudo_inverse` is the damped least-squares inverse ``J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹`` that the IKs and the
workspace guard share.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from comanip.exceptions import ComanipError
from comanip.model import PlanarArm

__all__ = ["PlanarChain", "UnsupportedKinematics", "chain_geometry", "damped_pseudo_inverse"]


class UnsupportedKinematics(ComanipError):
    """The interaction point cannot be moved the way this IK needs (e.g. it sits on the active axis)."""

    def __init__(self, what: str, fix: str) -> None:
        self.what = what
        super().__init__(f"{what}; {fix}")


def chain_geometry(arm: PlanarArm) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """In-plane axis points of the active joints (n_active, 2) and the IP (2,) at ``q = 0`` [m], and each axis'
    sign (n_active,): ±1 along the plane's normal, 0 for an active joint that does not carry the IP."""
    model = arm.model
    data = model.createData()
    q0 = np.zeros(arm.n)
    pin.framesForwardKinematics(model, data, q0)
    plane = arm.plane
    fid = arm.handle_frame_id
    ip = np.asarray(plane.to_plane(data.oMf[fid].translation), dtype=float)
    jac = pin.computeFrameJacobian(model, data, q0, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    axes, signs = [], []
    for i in arm.active_indices:
        jid = next(j for j in range(1, model.njoints) if model.joints[j].idx_v == i)
        axes.append(plane.to_plane(data.oMi[jid].translation))
        signs.append(float(np.sign(np.asarray(plane.normal) @ jac[3:, i])))
    return np.asarray(axes, dtype=float).reshape(-1, 2), ip, np.asarray(signs)


def damped_pseudo_inverse(J: np.ndarray, lam2: float) -> np.ndarray:
    """``Jᵀ (J Jᵀ + λ² I)⁻¹`` (n_active × 2) of a 2 × n_active Jacobian; the exact right inverse when ``λ² = 0``."""
    return np.linalg.solve(J @ J.T + lam2 * np.eye(2), J).T


class PlanarChain:
    """Forward kinematics, Jacobian, drift ``J̇ q̇`` and ``Jᵀ F`` of the IP (see the module docstring).

    Attributes:
        n_active: number of active joints.
        chain: indices (into the active joints) of those that carry the IP, in model order.
        sigma: their axis signs (±1). segments: their vectors ``d_k`` [m] (len(chain), 2).
        base: the first carrying axis' in-plane position [m] (2,). reach: ``Σ |d_k|`` [m].
    """

    def __init__(self, arm: PlanarArm) -> None:
        axes, ip, signs = chain_geometry(arm)
        self.n_active = len(signs)
        self.chain = np.flatnonzero(signs != 0.0)
        if self.chain.size == 0:
            raise UnsupportedKinematics("no active joint moves the interaction point", "check the handle frame")
        self.sigma = signs[self.chain]
        points = np.vstack([axes[self.chain], ip])
        self.base = points[0].copy()
        self.segments = np.diff(points, axis=0)
        self.reach = float(np.hypot(self.segments[:, 0], self.segments[:, 1]).sum())
        # the kinematics as constant matrices on complex in-plane vectors: Φ = L q with L (len(chain) × n_active)
        # summing the signed angles of the carrying joints up to each one; ∂x/∂q = W r with W mapping the rotated
        # segments r to i σ_k (x − c_k) = i σ_k Σ_{i ≥ k} r_i in the column of each carrying joint (0 elsewhere)
        nc = len(self.chain)
        placement = np.zeros((nc, self.n_active))
        placement[np.arange(nc), self.chain] = self.sigma
        self._angle_sums = np.tril(np.ones((nc, nc))) @ placement
        self._i_angle_sums = 1j * self._angle_sums  # i L: e^{iΦ} = exp(i L q)
        self._jacobian_map = 1j * placement.T @ np.triu(np.ones((nc, nc)))
        self._segments_c = self.segments[:, 0] + 1j * self.segments[:, 1]
        for a in (self.chain, self.sigma, self.base, self.segments):
            a.setflags(write=False)

    def _rotated_segments(self, q_active: np.ndarray) -> np.ndarray:
        """``Rot(Φ_k) d_k`` as complex numbers ``e^{iΦ_k} d_k`` (len(chain),), ``Φ = L q``."""
        return self._segments_c * np.exp(self._i_angle_sums @ q_active)

    def _jacobian(self, rotated: np.ndarray) -> np.ndarray:
        columns = self._jacobian_map @ rotated  # ∂x/∂q_k = i σ_k (x − c_k) as complex numbers (n_active,)
        return columns.view(np.float64).reshape(-1, 2).T  # rows: the real and imaginary parts

    def position(self, q_active: np.ndarray) -> np.ndarray:
        """The IP's in-plane position [m] (2,) at the active angles [rad]."""
        x = self._rotated_segments(np.asarray(q_active, dtype=float)).sum()
        return self.base + np.array((x.real, x.imag))

    def jacobian(self, q_active: np.ndarray) -> np.ndarray:
        """``∂x/∂q_active`` [m/rad] (2, n_active) at the active angles [rad] (an array)."""
        return self._jacobian(self._rotated_segments(q_active))

    def kinematics(self, q_active: np.ndarray, v_active: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x, J, J̇ q̇)``: position [m] (2,), Jacobian (2, n_active) and drift [m/s²] (2,), at the active angles
        [rad] and velocities [rad/s] (arrays)."""
        rotated = self._rotated_segments(q_active)
        omega = self._angle_sums @ v_active
        x, drift = rotated.sum(), -(omega * omega) @ rotated
        return self.base + np.array((x.real, x.imag)), self._jacobian(rotated), np.array([drift.real, drift.imag])

    def joint_torque(self, q_active: np.ndarray, force: np.ndarray) -> np.ndarray:
        """``Jᵀ F`` [N·m] (n_active,) of an in-plane force ``F`` [N] (2,) at the IP."""
        return self.jacobian(q_active).T @ force
