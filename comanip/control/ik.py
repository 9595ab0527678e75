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
  returns is consistent (``q̈`` is the derivative of ``q̇``, ``q̇`` of ``q``). The kinematics come from
  :class:`PlanarChain`, plain-float planar forward kinematics of the model's geometry (no Pinocchio call).

Positions are in the plane's coordinates ``(e1, e2)`` of :attr:`PlanarArm.plane` [m].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from comanip.exceptions import ComanipError, InvalidParameter
from comanip.model import PlanarArm

__all__ = ["ArcIK", "IKParams", "PlanarChain", "PlanarIK2", "RedundantIK", "UnsupportedKinematics", "make_ik"]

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

    threshold: float = 0.02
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

    def geometry(self) -> tuple[float, float, float, float]:
        """``(σ, dx, dy, r)``: the axis' sign along the plane's normal, the IP's offset from the axis at θ = 0
        [m] and the radius [m]; the IP is at ``centre + Rot(σθ) (dx, dy)``."""
        return self._sign, self._d0[0], self._d0[1], self.r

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


class PlanarChain:
    """Forward kinematics of the IP in plain floats, from the model's geometry.

    With parallel axes, the IP is ``x = c₁ + Σ_k Rot(Φ_k) d_k`` over the active joints ``k`` that carry it
    (in model order), with ``d_k`` the in-plane vector from joint ``k``'s axis to the next one's (the last:
    to the IP) at ``q = 0`` and ``Φ_k = Σ_{j ≤ k} σ_j q_j`` (``σ_j = ±1``: the axis along or against the
    plane's normal). Then ``∂x/∂q_k = σ_k ⊥(x − c_k)`` (``⊥(a, b) = (−b, a)``) and, with
    ``Ω_k = Σ_{j ≤ k} σ_j q̇_j``, ``J̇ q̇ = −Σ_k Ω_k² Rot(Φ_k) d_k``. Active joints that do not carry the IP
    have zero columns. No Pinocchio call, O(n) work; checked against Pinocchio in the tests.
    """

    def __init__(self, arm: PlanarArm) -> None:
        axes, ip, signs = _chain_geometry(arm)
        self.n_active = len(signs)
        self.chain = [k for k, sg in enumerate(signs) if sg != 0.0]
        if not self.chain:
            raise UnsupportedKinematics("no active joint moves the interaction point", "check the handle frame")
        self.sigma = [signs[k] for k in self.chain]
        pts = [axes[k] for k in self.chain] + [ip]
        self.base = (float(pts[0][0]), float(pts[0][1]))
        self.segments = [(float(pts[i + 1][0] - pts[i][0]), float(pts[i + 1][1] - pts[i][1]))
                         for i in range(len(self.chain))]
        self.reach = float(sum(math.hypot(dx, dy) for dx, dy in self.segments))
        self._full = self.chain == list(range(self.n_active))  # every active joint carries the IP
        # the same as flat lists for joint_torque (per cycle)
        self._sig = list(self.sigma)
        self._segx = [dx for dx, _ in self.segments]
        self._segy = [dy for _, dy in self.segments]

    def evaluate(self, qa: Sequence[float], va: Sequence[float] | None = None
                 ) -> tuple[float, float, list[float], list[float], float, float]:
        """``(x, y, Jx, Jy, ax0, ay0)``: the IP's position [m], the two rows of its Jacobian (one entry per
        active joint) and, with velocities ``va``, the drift ``J̇ q̇`` [m/s²] (0 without)."""
        phi = om = 0.0
        x, y = self.base
        ax0 = ay0 = 0.0
        px: list[float] = []
        py: list[float] = []
        cos, sin = math.cos, math.sin
        if va is None:
            for sg, k, (dx, dy) in zip(self.sigma, self.chain, self.segments):
                phi += sg * qa[k]
                c, s = cos(phi), sin(phi)
                px.append(x)
                py.append(y)
                x += c * dx - s * dy
                y += s * dx + c * dy
        else:
            for sg, k, (dx, dy) in zip(self.sigma, self.chain, self.segments):
                phi += sg * qa[k]
                om += sg * va[k]
                c, s = cos(phi), sin(phi)
                rx, ry = c * dx - s * dy, s * dx + c * dy
                px.append(x)
                py.append(y)
                x += rx
                y += ry
                w2 = om * om
                ax0 -= w2 * rx
                ay0 -= w2 * ry
        if self._full:
            jx = [sg * (b - y) for sg, b in zip(self.sigma, py)]
            jy = [sg * (x - a) for sg, a in zip(self.sigma, px)]
        else:
            jx = [0.0] * self.n_active
            jy = [0.0] * self.n_active
            for j, k in enumerate(self.chain):
                sg = self.sigma[j]
                jx[k] = sg * (py[j] - y)
                jy[k] = sg * (x - px[j])
        return x, y, jx, jy, ax0, ay0

    def joint_torque(self, qa: Sequence[float], fx: float, fy: float) -> list[float]:
        """``Jᵀ F`` [N·m] of an in-plane force ``(fx, fy)`` [N] at the IP, one entry per active joint.

        ``τ_k = σ_k ⊥(x − c_k)·F = σ_k Σ_{i ≥ k} (r_i × F)`` with ``r_i`` the rotated segments.
        """
        # called every cycle by the controller: index loops over lists prepared in __init__
        sig, segx, segy, chn = self._sig, self._segx, self._segy, self.chain
        nc = len(chn)
        moments = [0.0] * nc  # r_i × F
        cos, sin = math.cos, math.sin
        phi = 0.0
        for j in range(nc):
            phi += sig[j] * qa[chn[j]]
            c = cos(phi)
            s = sin(phi)
            dx = segx[j]
            dy = segy[j]
            moments[j] = (c * dx - s * dy) * fy - (s * dx + c * dy) * fx
        out = [0.0] * self.n_active
        acc = 0.0
        for j in range(nc - 1, -1, -1):
            acc += moments[j]
            out[chn[j]] = sig[j] * acc
        return out


class RedundantIK:
    """Acceleration-level closed-loop IK with a null-space posture task (see the module docstring).

    Plain-float arithmetic on :class:`PlanarChain` (O(n) per cycle, no Pinocchio call):
    ``q̈ = J⁺ t + (I − J⁺J) p = p + J⁺(t − J p)`` with ``J⁺ = Jᵀ W``, ``W = (J Jᵀ + λ² I)⁻¹`` (2 × 2), the
    task term ``t = ẍ_d − J̇q̇ + K_d(ẋ_d − J q̇) + K_p(x_d − x)`` and the posture term
    ``p = K_n(q_post − q) − D_n q̇``.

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
        self.chain = PlanarChain(arm)
        self.na = arm.n - 1
        self.reach = self.chain.reach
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
        self.q: list[float] = [0.0] * self.na  # the IK's state, advanced by each solve
        self.v: list[float] = [0.0] * self.na
        self.posture: list[float] = [0.0] * self.na
        self.singular = False
        self.task_error = 0.0
        self._jx = [0.0] * self.na  # scratch: the Jacobian's rows and the posture term
        self._jy = [0.0] * self.na
        self._pt = [0.0] * self.na
        # the chain and the constants of solve() as plain locals-to-be (no attribute chains in the cycle)
        ch = self.chain
        self._sig = list(ch.sigma)
        self._chn = list(ch.chain)
        self._segx = [sx for sx, _ in ch.segments]
        self._segy = [sy for _, sy in ch.segments]
        self._rx = [0.0] * len(self._chn)  # scratch: the rotated segments
        self._ry = [0.0] * len(self._chn)
        self._bx, self._by = ch.base
        self._vmax = self._kp_sqrt * self._emax  # bound of the clamped velocity error
        self._sig02 = self._sig0 * self._sig0
        self._lam_max2 = self._lam_max * self._lam_max
        self._lam_min2 = 1e-12 * self.reach * self.reach
        self._hh = 0.5 * self.dt * self.dt
        self.reset(q_active0)

    def reset(self, q_active0: Sequence[float], v_active0: Sequence[float] | None = None) -> None:
        q = np.asarray(q_active0, dtype=float)
        if q.shape != (self.na,) or not np.all(np.isfinite(q)):
            raise InvalidParameter("q_active0", q_active0, f"{self.na} finite active angles [rad]")
        self.q = q.tolist()
        self.v = [0.0] * self.na if v_active0 is None else [float(x) for x in v_active0]
        post = q if self._posture_param is None else np.asarray(self._posture_param, dtype=float)
        if post.shape != (self.na,):
            raise InvalidParameter("ik.posture", self._posture_param, f"{self.na} active angles [rad]")
        self.posture = post.tolist()
        self.singular = False

    def position(self, q_active: Sequence[float]) -> tuple[float, float]:
        """In-plane IP position [m] at the active angles ``q_active``."""
        x, y, _, _, _, _ = self.chain.evaluate(q_active)
        return x, y

    def solve(self, x: float, y: float, vx: float, vy: float, ax: float, ay: float
              ) -> tuple[list[float], list[float], list[float]]:
        """The active reference ``(q, q̇, q̈)`` (lists) at this sample, then advance the IK's state by a period."""
        # Per-cycle code: index loops over preallocated lists, constants precomputed in __init__ (with this
        # interpreter, zip and comprehensions cost more than indexing on three or four elements). The
        # arithmetic, and the order of every sum, is that of the plain formulas in the class docstring.
        q, v = self.q, self.v
        cos, sin = math.cos, math.sin
        sig, segx, segy, chn = self._sig, self._segx, self._segy, self._chn
        rxs, rys = self._rx, self._ry
        nc = len(sig)
        # forward kinematics along the chain (PlanarChain.evaluate, inlined): rotated segments, drift J̇q̇
        phi = om = dx0 = dy0 = 0.0
        for j in range(nc):
            sg = sig[j]
            k = chn[j]
            phi += sg * q[k]
            om += sg * v[k]
            c = cos(phi)
            s = sin(phi)
            sx = segx[j]
            sy = segy[j]
            rx = c * sx - s * sy
            ry = s * sx + c * sy
            rxs[j] = rx
            rys[j] = ry
            w2 = om * om
            dx0 -= w2 * rx
            dy0 -= w2 * ry
        # Jacobian from the suffix sums x − c_k = Σ_{i ≥ k} r_i, with in the same pass the sums J q̇ and J Jᵀ
        jx, jy, pt = self._jx, self._jy, self._pt
        sx = sy = jvx = jvy = a = b = c = ptx = pty = 0.0
        for j in range(nc - 1, -1, -1):
            sx += rxs[j]
            sy += rys[j]
            sg = sig[j]
            k = chn[j]
            gx = -sg * sy
            gy = sg * sx
            jx[k] = gx
            jy[k] = gy
            vk = v[k]
            jvx += gx * vk
            jvy += gy * vk
            a += gx * gx
            b += gx * gy
            c += gy * gy
        # the posture term p_k = K_n (q_post − q) − D_n q̇ and J p
        kn, dn, post = self._kn, self._dn, self.posture
        na = self.na
        for k in range(na):
            pk = kn * (post[k] - q[k]) - dn * v[k]
            pt[k] = pk
            ptx += jx[k] * pk
            pty += jy[k] * pk
        px, py = self._bx + sx, self._by + sy
        # task errors (clamped so that an unreachable target or a jump gives a bounded, smooth command)
        ex, ey = x - px, y - py
        evx, evy = vx - jvx, vy - jvy
        err = math.hypot(ex, ey)
        self.task_error = err
        emax = self._emax
        if err > emax:
            ex, ey = ex * (emax / err), ey * (emax / err)
        everr = math.hypot(evx, evy)
        vmax = self._vmax
        if everr > vmax:
            evx, evy = evx * (vmax / everr), evy * (vmax / everr)
        kp, kd = self._kp, self._kd
        # r = t − J p, with the task term t
        rx = ax + kd * evx + kp * ex - dx0 - ptx
        ry = ay + kd * evy + kp * ey - dy0 - pty
        # damped inverse of J Jᵀ (2 × 2)
        tr, det0 = a + c, a * c - b * b
        smin2 = 0.5 * (tr - math.sqrt(max(0.0, tr * tr - 4.0 * det0)))
        s02 = self._sig02
        if smin2 < s02:
            lam2 = self._lam_max2 * (1.0 - smin2 / s02)
            if lam2 < self._lam_min2:
                lam2 = self._lam_min2
            self.singular = True
        else:
            lam2 = 0.0
            self.singular = False
        a += lam2
        c += lam2
        det = a * c - b * b
        wx = (c * rx - b * ry) / det
        wy = (a * ry - b * rx) / det
        # q̈ = p + Jᵀ W r; outputs are the state at this sample; advance it with constant acceleration
        h = self.dt
        hh = self._hh
        acc = [0.0] * na
        nq = [0.0] * na
        nv = [0.0] * na
        for k in range(na):
            ak = pt[k] + jx[k] * wx + jy[k] * wy
            acc[k] = ak
            vk = v[k]
            nq[k] = q[k] + h * vk + hh * ak
            nv[k] = vk + h * ak
        self.q, self.v = nq, nv
        return q, v, acc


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
