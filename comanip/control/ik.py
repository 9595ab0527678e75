"""Inverse kinematics of the interaction point (IP): task-space reference → active-joint reference.

The IP's position depends on the active joints only (paper eq. 1). Three cases, one class each, all with
preallocated state and a per-cycle ``solve`` that never returns NaN:

* :class:`ArcIK` — **one active joint.** The task space is the arc of the IP about the active axis:
  ``θ = θ₀ + s / r`` with ``s`` the arc length [m] and ``r`` the axis–IP distance; the unit tangent
  ``t̂ = (∂x/∂θ)/r`` gives the signed force ``⟨F, t̂⟩`` for the 1-D trajectory generator (the sense of
  ``⟨F, V_θ⟩``, paper §4.3), and ``Jᵀ F = r ⟨F, t̂⟩``.
* :class:`PlanarIK2` — **two active joints.** Exact two-link planar IK from the model's geometry (link
  lengths and offsets read from forward kinematics at ``q = 0``), on the branch (elbow sign) of the current
  configuration; ``q̇ = J⁻¹ ẋ``, ``q̈ = J⁻¹ (ẍ − J̇ q̇)``. Near the stretched or folded singularity
  (``|sin ψ₂| < threshold``) or out of reach, the inverse becomes damped least squares and ``singular`` is set.
* :class:`RedundantIK` — **three or more active joints.** Second-order closed-loop IK at the acceleration
  level with a posture task in the null space:
  ``q̈ = J⁺(ẍ_d − J̇q̇ + K_d(ẋ_d − J q̇) + K_p(x_d − x(q))) + (I − J⁺J)(K_n(q_post − q) − D_n q̇)``,
  ``J⁺ = Jᵀ(J Jᵀ + λ² I)⁻¹`` with ``λ`` non-zero only near singularities (then ``singular`` is set); the
  task errors are clamped (``IKParams.max_task_error``) so that an unreachable target cannot wind it up. Its
  state ``(q, q̇)`` is integrated with constant acceleration over each period, so the reference it
  returns is consistent (``q̈`` is the derivative of ``q̇``, ``q̇`` of ``q``).

Positions are in the plane's coordinates ``(e1, e2)`` of :attr:`PlanarArm.plane` [m].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from comanip.exceptions import ComanipError, InvalidParameter
from comanip.robot import PlanarArm

__all__ = ["ArcIK", "IKParams", "PlanarIK2", "RedundantIK", "UnsupportedKinematics", "make_ik"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_TWO_PI = 2.0 * math.pi


class UnsupportedKinematics(ComanipError):
    """The interaction point cannot be moved the way this IK needs (e.g. it sits on the active axis)."""

    def __init__(self, what: str, fix: str) -> None:
        self.what = what
        super().__init__(f"{what}; {fix}")


@dataclass(frozen=True)
class IKParams:
    """Settings of the inverse kinematics.

    Attributes:
        threshold: singularity threshold: :class:`PlanarIK2` damps when ``|sin ψ₂|`` (elbow) is below it;
            :class:`RedundantIK` when the Jacobian's smallest singular value is below ``threshold × reach``.
        damping: largest damping ``λ`` of the damped least squares, as a fraction of the reach [m].
        task_frequency: natural frequency [rad/s] of the redundant IK's task-error dynamics (critically
            damped); keep ``task_frequency × dt`` well below 1.
        posture_gain: stiffness [1/s²] of the null-space posture task (damping ``2√posture_gain``).
        posture: posture [rad] of the active joints for the null-space task (default: the initial one).
        max_task_error: the redundant IK clamps its position error to this fraction of the reach (and its
            velocity error to ``task_frequency`` times that), so that an unreachable target gives a bounded
            command instead of winding up.
    """

    threshold: float = 0.05
    damping: float = 0.05
    task_frequency: float = 30.0
    posture_gain: float = 4.0
    posture: Sequence[float] | None = None
    max_task_error: float = 0.01

    def __post_init__(self) -> None:
        for name in ("threshold", "damping", "task_frequency", "posture_gain", "max_task_error"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise InvalidParameter(f"ik.{name}", v, "a finite number > 0")
        if self.threshold >= 1.0:
            raise InvalidParameter("ik.threshold", self.threshold, "a fraction < 1")


def _wrap_near(angle: float, ref: float) -> float:
    """``angle + 2πk`` closest to ``ref``."""
    return angle + _TWO_PI * round((ref - angle) / _TWO_PI)


def _chain_geometry(arm: PlanarArm) -> tuple[list[np.ndarray], np.ndarray, list[float]]:
    """In-plane axis points of the active joints and the IP at ``q = 0``, and each axis' sign: ±1 along the
    plane's normal, 0 for an active joint that does not carry the IP (not an ancestor of the handle)."""
    model = arm.model
    data = model.createData()
    q0 = np.zeros(arm.n)
    pin.framesForwardKinematics(model, data, q0)
    plane = arm.plane
    fid = arm.handle_frame_id
    ip = plane.to_plane(data.oMf[fid].translation)
    axes = []
    signs = []
    jac = pin.computeFrameJacobian(model, data, q0, fid, _LWA)
    for i in arm.active_indices:
        jid = next(j for j in range(1, model.njoints) if model.joints[j].idx_v == i)
        axes.append(plane.to_plane(data.oMi[jid].translation))
        signs.append(float(np.sign(np.asarray(plane.normal) @ jac[3:, i])))
    return axes, ip, signs


class ArcIK:
    """IK of an arm with one active joint: arc length of the IP ↔ joint angle (see the module docstring).

    Args:
        arm: the arm (one active joint).
        theta0: the joint angle [rad] at arc length ``s = 0``.
    """

    singular = False  # the arc IK has no singularity (r > 0 is checked at construction)

    def __init__(self, arm: PlanarArm, theta0: float = 0.0) -> None:
        if arm.n - 1 != 1:
            raise InvalidParameter("arm", arm, "ArcIK needs exactly one active joint")
        (c,), ip, (sign,) = _chain_geometry(arm)
        d = ip - c
        self.r = float(np.hypot(d[0], d[1]))
        if self.r < 1e-9 or sign == 0.0:
            raise UnsupportedKinematics(
                f"the interaction frame {arm.handle_frame!r} is on the axis of {arm.active_names[0]!r} "
                f"(r = {self.r:.3g} m) and cannot be moved by it",
                "choose a frame away from the active joint's axis (handle=NAME, handle_offset=...)",
            )
        self.centre = (float(c[0]), float(c[1]))
        self._d0 = (float(d[0]), float(d[1]))  # IP − axis at θ = 0
        self._sign = sign
        self.theta0 = float(theta0)

    def reset(self, theta0: float) -> None:
        """Set the angle [rad] at arc length 0."""
        self.theta0 = float(theta0)

    def position(self, theta: float) -> tuple[float, float]:
        """In-plane position [m] of the IP at the joint angle ``theta``."""
        psi = self._sign * theta
        c, s = math.cos(psi), math.sin(psi)
        dx, dy = self._d0
        return (self.centre[0] + c * dx - s * dy, self.centre[1] + s * dx + c * dy)

    def tangent(self, theta: float) -> tuple[float, float]:
        """Unit tangent ``(∂x/∂θ)/r`` of the IP's arc at ``theta`` (the sense of increasing ``θ``)."""
        psi = self._sign * theta
        c, s = math.cos(psi), math.sin(psi)
        dx, dy = self._d0
        k = self._sign / self.r
        return (-(s * dx + c * dy) * k, (c * dx - s * dy) * k)

    def solve(self, s: float, ds: float, dds: float) -> tuple[float, float, float]:
        """``(θ, θ̇, θ̈)`` [rad, rad/s, rad/s²] from the arc length ``s`` [m] and its derivatives."""
        r = self.r
        return self.theta0 + s / r, ds / r, dds / r


class PlanarIK2:
    """Exact IK of a two-active-joint arm, continuous in the elbow branch (see the module docstring).

    Args:
        arm: the arm (two active joints, both carrying the IP).
        q_active0: the initial active angles [rad]; fixes the branch.
        params: thresholds and damping.
    """

    def __init__(self, arm: PlanarArm, q_active0: Sequence[float], params: IKParams | None = None) -> None:
        if arm.n - 1 != 2:
            raise InvalidParameter("arm", arm, "PlanarIK2 needs exactly two active joints")
        params = params or IKParams()
        (c1, c2), ip, (s1, s2) = _chain_geometry(arm)
        if s1 == 0.0 or s2 == 0.0:
            raise UnsupportedKinematics(
                "an active joint does not move the interaction point",
                "use RedundantIK (make_ik(..., exact=False)) or lock that joint",
            )
        u, w = c2 - c1, ip - c2
        self.L1 = float(np.hypot(*u))
        self.L2 = float(np.hypot(*w))
        if self.L1 < 1e-9 or self.L2 < 1e-9:
            raise UnsupportedKinematics(
                f"degenerate two-link geometry (L1 = {self.L1:.3g} m, L2 = {self.L2:.3g} m)",
                "the interaction point must be off both active axes, and the axes apart",
            )
        self.base = (float(c1[0]), float(c1[1]))
        self._bu = math.atan2(u[1], u[0])
        self._bw = math.atan2(w[1], w[0])
        self._s1, self._s2 = s1, s2
        self._thr = params.threshold
        self._lam_max = params.damping * (self.L1 + self.L2)
        self.singular = False
        self.reset(q_active0)

    def reset(self, q_active0: Sequence[float]) -> None:
        q = [float(x) for x in q_active0]
        self._q1, self._q2 = q
        psi2 = self._s2 * q[1] + self._bw - self._bu
        self._elbow = 1.0 if math.sin(psi2) >= 0.0 else -1.0
        self.singular = False

    def angles(self, q1: float, q2: float) -> tuple[float, float]:
        """The link angles ``(ψ₁, ψ₂)``: absolute angle of link 1, relative angle of link 2."""
        return self._s1 * q1 + self._bu, self._s2 * q2 + self._bw - self._bu

    def position(self, q1: float, q2: float) -> tuple[float, float]:
        p1, p2 = self.angles(q1, q2)
        return (self.base[0] + self.L1 * math.cos(p1) + self.L2 * math.cos(p1 + p2),
                self.base[1] + self.L1 * math.sin(p1) + self.L2 * math.sin(p1 + p2))

    def solve(self, x: float, y: float, vx: float, vy: float, ax: float, ay: float
              ) -> tuple[float, float, float, float, float, float]:
        """``(q1, q2, q̇1, q̇2, q̈1, q̈2)`` for the IP at ``(x, y)`` [m] with velocity and acceleration."""
        L1, L2 = self.L1, self.L2
        dx, dy = x - self.base[0], y - self.base[1]
        d2 = dx * dx + dy * dy
        c2 = (d2 - L1 * L1 - L2 * L2) / (2.0 * L1 * L2)
        out_of_reach = c2 > 1.0 or c2 < -1.0
        c2 = min(1.0, max(-1.0, c2))
        sn2 = self._elbow * math.sqrt(max(0.0, 1.0 - c2 * c2))
        psi2 = math.atan2(sn2, c2)
        psi1 = math.atan2(dy, dx) - math.atan2(L2 * sn2, L1 + L2 * c2)
        s1, s2 = self._s1, self._s2
        q1 = _wrap_near(s1 * (psi1 - self._bu), self._q1)
        q2 = _wrap_near(s2 * (psi2 - self._bw + self._bu), self._q2)
        self._q1, self._q2 = q1, q2
        # Jacobian in (ψ1, ψ2), then ∂ψ/∂q = diag(s1, s2)
        a12 = psi1 + psi2
        c1, sn1, c12, s12 = math.cos(psi1), math.sin(psi1), math.cos(a12), math.sin(a12)
        j11, j12 = -L1 * sn1 - L2 * s12, -L2 * s12
        j21, j22 = L1 * c1 + L2 * c12, L2 * c12
        w = abs(sn2)
        lam2 = 0.0
        if w < self._thr or out_of_reach:
            lam2 = self._lam_max * self._lam_max * (1.0 - (w / self._thr) ** 2 if w < self._thr else 0.0)
            lam2 = max(lam2, 1e-12 * (L1 + L2) ** 2)
            self.singular = True
        else:
            self.singular = False
        # J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹ (the exact inverse when λ = 0)
        a = j11 * j11 + j12 * j12 + lam2
        b = j11 * j21 + j12 * j22
        c = j21 * j21 + j22 * j22 + lam2
        det = a * c - b * b
        i11, i12, i22 = c / det, -b / det, a / det
        p11, p12 = j11 * i11 + j21 * i12, j11 * i12 + j21 * i22
        p21, p22 = j12 * i11 + j22 * i12, j12 * i12 + j22 * i22
        w1, w2 = p11 * vx + p12 * vy, p21 * vx + p22 * vy  # ψ̇
        w12 = w1 + w2
        # ẍ = J ψ̈ + drift, drift = −(L1 e(ψ1) ψ̇1² + L2 e(ψ1+ψ2) (ψ̇1+ψ̇2)²)
        rx = ax + L1 * c1 * w1 * w1 + L2 * c12 * w12 * w12
        ry = ay + L1 * sn1 * w1 * w1 + L2 * s12 * w12 * w12
        g1, g2 = p11 * rx + p12 * ry, p21 * rx + p22 * ry
        return q1, q2, s1 * w1, s2 * w2, s1 * g1, s2 * g2


class RedundantIK:
    """Acceleration-level closed-loop IK with a null-space posture task (see the module docstring).

    Args:
        arm: the arm (any number of active joints; meant for three or more).
        q_active0: initial active angles [rad] (the IK's state starts there at rest).
        dt: control period [s] over which the IK integrates its state.
        params: gains, thresholds, posture.
    """

    def __init__(self, arm: PlanarArm, q_active0: Sequence[float], dt: float,
                 params: IKParams | None = None) -> None:
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            raise InvalidParameter("dt", dt, "a control period > 0 [s]")
        params = params or IKParams()
        self.arm = arm
        self.dt = float(dt)
        self._model = arm.model
        self._data = arm.model.createData()
        self._fid = arm.handle_frame_id
        self._act = np.asarray(arm.active_indices, dtype=int)
        na = len(self._act)
        self.na = na
        axes, ip, signs = _chain_geometry(arm)
        pts = [*(a for a, sg in zip(axes, signs) if sg != 0.0), ip]  # the joints that carry the IP
        self.reach = float(sum(np.hypot(*(pts[i + 1] - pts[i])) for i in range(len(pts) - 1)))
        if self.reach < 1e-9:
            raise UnsupportedKinematics("the interaction point does not move", "check the handle frame")
        self._sig0 = params.threshold * self.reach
        self._lam_max = params.damping * self.reach
        wn = params.task_frequency
        self._kp, self._kd = wn * wn, 2.0 * wn
        self._kp_sqrt = wn
        self._emax = params.max_task_error * self.reach
        self._kn = params.posture_gain
        self._dn = 2.0 * math.sqrt(params.posture_gain)
        self._posture_param = params.posture
        self._basisT = np.ascontiguousarray(np.asarray(arm.plane.basis).T)
        self._origin = np.asarray(arm.plane.origin, dtype=float)
        n = arm.n
        self._qf = np.zeros(n)
        self._vf = np.zeros(n)
        self._zero = np.zeros(n)
        self.q = np.zeros(na)  # the IK's state, advanced by each solve
        self.v = np.zeros(na)
        self.q_ref = np.zeros(na)  # outputs of the last solve
        self.v_ref = np.zeros(na)
        self.a_ref = np.zeros(na)
        self.posture = np.zeros(na)
        self._J = np.zeros((2, na))
        self._Jp = np.zeros((na, 2))
        self._N = np.zeros((na, na))
        self._eye = np.eye(na)
        self._t2 = np.zeros(2)
        self._tn = np.zeros(na)
        self.singular = False
        self.task_error = 0.0
        self.reset(q_active0)

    def reset(self, q_active0: Sequence[float], v_active0: Sequence[float] | None = None) -> None:
        q = np.asarray(q_active0, dtype=float)
        if q.shape != (self.na,):
            raise InvalidParameter("q_active0", q_active0, f"{self.na} active angles [rad]")
        self.q[:] = q
        self.v[:] = 0.0 if v_active0 is None else np.asarray(v_active0, dtype=float)
        self.a_ref[:] = 0.0
        self.posture[:] = q if self._posture_param is None else np.asarray(self._posture_param, dtype=float)
        self.singular = False

    def position(self, q_active: np.ndarray) -> np.ndarray:
        """In-plane IP position [m] at the active angles ``q_active``."""
        self._qf[self._act] = q_active
        pin.framesForwardKinematics(self._model, self._data, self._qf)
        return self._basisT @ (self._data.oMf[self._fid].translation - self._origin)

    def solve(self, x: float, y: float, vx: float, vy: float, ax: float, ay: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The active reference ``(q, q̇, q̈)`` at this sample, then advance the IK's state by one period.

        Returns the preallocated :attr:`q_ref`, :attr:`v_ref`, :attr:`a_ref`, overwritten by the next call.
        """
        model, data, fid, act = self._model, self._data, self._fid, self._act
        qf, vf = self._qf, self._vf
        qf[act] = self.q
        vf[act] = self.v
        pin.forwardKinematics(model, data, qf, vf, self._zero)
        pin.computeJointJacobians(model, data)
        pin.updateFramePlacement(model, data, fid)
        bT = self._basisT
        pos = bT @ (data.oMf[fid].translation - self._origin)
        drift = bT @ pin.getFrameClassicalAcceleration(model, data, fid, _LWA).linear
        J6 = pin.getFrameJacobian(model, data, fid, _LWA)
        J = self._J
        np.matmul(bT, J6[:3][:, act], out=J)
        # task-space acceleration command
        jv = J @ self.v
        ex, ey = x - float(pos[0]), y - float(pos[1])
        evx, evy = vx - float(jv[0]), vy - float(jv[1])
        err = math.hypot(ex, ey)
        self.task_error = err
        # clamp the errors so that an unreachable target (or a jump) gives a bounded, smooth command
        emax = self._emax
        if err > emax:
            ex, ey = ex * (emax / err), ey * (emax / err)
        everr = math.hypot(evx, evy)
        vmax = self._kp_sqrt * emax
        if everr > vmax:
            evx, evy = evx * (vmax / everr), evy * (vmax / everr)
        kp, kd = self._kp, self._kd
        t2 = self._t2
        t2[0] = ax + kd * evx + kp * ex - float(drift[0])
        t2[1] = ay + kd * evy + kp * ey - float(drift[1])
        # damped pseudo-inverse from the 2×2 J Jᵀ
        g = J @ J.T
        a, b, c = float(g[0, 0]), float(g[0, 1]), float(g[1, 1])
        tr, dt2 = a + c, a * c - b * b
        smin2 = 0.5 * (tr - math.sqrt(max(0.0, tr * tr - 4.0 * dt2)))
        s0 = self._sig0
        if smin2 < s0 * s0:
            lam2 = self._lam_max * self._lam_max * (1.0 - smin2 / (s0 * s0))
            lam2 = max(lam2, 1e-12 * self.reach * self.reach)
            self.singular = True
        else:
            lam2 = 0.0
            self.singular = False
        a += lam2
        c += lam2
        det = a * c - b * b
        Jp = self._Jp
        np.multiply(J[0], c / det, out=Jp[:, 0])
        Jp[:, 0] -= (b / det) * J[1]
        np.multiply(J[1], a / det, out=Jp[:, 1])
        Jp[:, 1] -= (b / det) * J[0]
        # null-space posture task
        N = self._N
        np.matmul(Jp, J, out=N)
        np.subtract(self._eye, N, out=N)
        tn = self._tn
        np.subtract(self.posture, self.q, out=tn)
        tn *= self._kn
        tn -= self._dn * self.v
        acc = self.a_ref
        np.matmul(Jp, t2, out=acc)
        acc += N @ tn
        # outputs are the state at this sample; advance the state with constant acceleration
        self.q_ref[:] = self.q
        self.v_ref[:] = self.v
        h = self.dt
        np.multiply(acc, 0.5 * h, out=tn)
        tn += self.v
        tn *= h
        self.q += tn
        np.multiply(acc, h, out=tn)
        self.v += tn
        return self.q_ref, self.v_ref, acc


def make_ik(arm: PlanarArm, q_active0: Sequence[float], dt: float, params: IKParams | None = None,
            *, exact: bool = True) -> ArcIK | PlanarIK2 | RedundantIK:
    """The IK for this arm: :class:`ArcIK` (1 active joint), :class:`PlanarIK2` (2, when ``exact`` and both
    carry the IP) or :class:`RedundantIK` (3 or more, or ``exact=False``)."""
    na = arm.n - 1
    qa = [float(x) for x in np.atleast_1d(np.asarray(q_active0, dtype=float))]
    if na == 1:
        return ArcIK(arm, qa[0])
    if na == 2 and exact:
        try:
            return PlanarIK2(arm, qa, params)
        except UnsupportedKinematics:
            pass
    return RedundantIK(arm, qa, dt, params)
