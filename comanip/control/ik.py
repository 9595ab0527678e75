"""Inverse kinematics of the interaction point (IP): task-space reference → active-joint reference.

The IP's position depends on the active joints only (paper eq. 1). Three models on the per-cycle contract of
:mod:`comanip.cycle`, with one interface and one output shape::

    data = ik.create_data(q_active0)
    ik.reset(data, q_active0)
    status = ik.update(data, ref, out)    # ref: TaskReference (1-D for the arc, else 2-D); out: JointReference

``status`` is ``Status.IK_SINGULAR`` near a singularity or out of reach (damped least squares active), else
``Status.OK``; the output is never NaN for a finite reference. The kinematics are those of
:class:`~comanip.control.kinematics.PlanarChain`.

* :class:`ArcIK` — **one active joint.** The task space is the arc of the IP about the active axis:
  ``θ = θ₀ + s / r`` with ``s`` the arc length [m] and ``r`` the axis–IP distance; the unit tangent
  ``t̂ = (∂x/∂θ)/r`` gives the signed force ``⟨F, t̂⟩`` for the 1-D trajectory generator (the sense of
  ``⟨F, V_θ⟩``, paper §4.3).
* :class:`PlanarIK2` — **two active joints.** Exact two-link planar IK (link lengths and offsets from the
  chain's geometry), on the branch (elbow sign) of the current configuration; ``q̇ = J⁺ ẋ``,
  ``q̈ = J⁺ (ẍ − J̇ q̇)``. Near the stretched or folded singularity (``|sin ψ₂| < threshold``) or out of reach,
  ``J⁺`` is damped.
* :class:`RedundantIK` — **three or more active joints.** Second-order closed-loop IK at the acceleration level
  with a posture task in the null space:
  ``q̈ = p + J⁺(t − J p)``, ``t = ẍ_d − J̇q̇ + K_d(ẋ_d − J q̇) + K_p(x_d − x(q))``, ``p = K_n(q_post − q) − D_n q̇``,
  ``J⁺ = Jᵀ(J Jᵀ + λ² I)⁻¹`` with ``λ`` non-zero only near singularities; the task errors are clamped
  (``IKParams.max_task_error``) so that an unreachable target cannot wind it up. Its state ``(q, q̇)`` is
  integrated with constant acceleration over each period, so the reference it returns is consistent.

Positions are in the plane's coordinates ``(e1, e2)`` of :attr:`PlanarArm.plane` [m].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from comanip.control.kinematics import PlanarChain, UnsupportedKinematics, chain_geometry, damped_pseudo_inverse
from comanip.cycle import JointReference, Status, TaskReference
from comanip.exceptions import InvalidParameter
from comanip.model import PlanarArm
from comanip.model.plane import positive_number

__all__ = ["ArcIK", "IKData", "IKParams", "PlanarChain", "PlanarIK2", "RedundantIK", "UnsupportedKinematics",
           "make_ik"]

_TWO_PI = 2.0 * math.pi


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
            positive_number(f"ik.{name}", getattr(self, name))
        if self.threshold >= 1.0:
            raise InvalidParameter("ik.threshold", self.threshold, "a fraction < 1")


class IKData:
    """The state of one IK run.

    Attributes:
        q, v: the active angles [rad] and velocities [rad/s] (n_active,): the last solution (arc, two-link:
            the branch and turn to stay on), or the integrated state (redundant).
        posture: the null-space posture [rad] (redundant IK).
        elbow: the two-link IK's branch, ±1.
        task_error: the redundant IK's last task position error [m].
    """

    __slots__ = ("elbow", "posture", "q", "task_error", "v")

    def __init__(self, n_active: int) -> None:
        self.q = np.zeros(n_active)
        self.v = np.zeros(n_active)
        self.posture = np.zeros(n_active)
        self.elbow = 1.0
        self.task_error = 0.0


class _IK:
    """What the three models share: the chain, the size checks, ``create_data``."""

    dim = 2  # the task reference's dimension

    def __init__(self, arm: PlanarArm) -> None:
        self.arm = arm
        self.na = arm.n - 1
        self.chain = PlanarChain(arm)

    def _active(self, q_active0: Sequence[float] | float) -> np.ndarray:
        q = np.atleast_1d(np.asarray(q_active0, dtype=float))
        if q.shape != (self.na,) or not np.all(np.isfinite(q)):
            raise InvalidParameter("q_active0", q_active0, f"{self.na} finite active angles [rad]")
        return q

    def create_data(self, q_active0: Sequence[float] | float) -> IKData:
        """A new run's state, at rest at the active angles ``q_active0`` [rad]."""
        data = IKData(self.na)
        self.reset(data, q_active0)
        return data

    def reset(self, data: IKData, q_active0: Sequence[float] | float) -> None:
        """Start again at rest at ``q_active0`` [rad]."""
        data.q[:] = self._active(q_active0)
        data.v[:] = 0.0
        data.task_error = 0.0

    def position(self, q_active: Sequence[float] | float) -> np.ndarray:
        """In-plane IP position [m] at the active angles ``q_active``."""
        return self.chain.position(np.atleast_1d(np.asarray(q_active, dtype=float)))


class ArcIK(_IK):
    """IK of an arm with one active joint: arc length of the IP ↔ joint angle (see the module docstring).

    The data's ``q`` is the angle ``θ₀`` [rad] at arc length ``s = 0`` (the initial one).
    """

    dim = 1

    def __init__(self, arm: PlanarArm) -> None:
        if arm.n - 1 != 1:
            raise InvalidParameter("arm", arm, "ArcIK needs exactly one active joint")
        (c,), ip, (sign,) = chain_geometry(arm)
        r = float(np.hypot(*(ip - c)))
        if r < 1e-9 or sign == 0.0:
            raise UnsupportedKinematics(
                f"the interaction frame {arm.handle_frame!r} is on the axis of {arm.active_names[0]!r} "
                f"(r = {r:.3g} m) and cannot be moved by it",
                "choose a frame away from the active joint's axis (handle=NAME, handle_offset=...)",
            )
        super().__init__(arm)
        self.r = r

    def tangent(self, theta: float) -> np.ndarray:
        """Unit tangent ``(∂x/∂θ)/r`` (2,) of the IP's arc at ``theta`` [rad] (the sense of increasing ``θ``)."""
        return self.chain.jacobian(np.array([theta]))[:, 0] / self.r

    def update(self, data: IKData, ref: TaskReference, out: JointReference) -> Status:
        """``(θ, θ̇, θ̈) = (θ₀ + s/r, ṡ/r, s̈/r)``."""
        r = self.r
        out.q[0] = data.q[0] + ref.position[0] / r
        out.v[0] = ref.velocity[0] / r
        out.a[0] = ref.acceleration[0] / r
        return Status.OK


class PlanarIK2(_IK):
    """Exact IK of a two-active-joint arm, continuous in the elbow branch (see the module docstring)."""

    def __init__(self, arm: PlanarArm, params: IKParams | None = None) -> None:
        if arm.n - 1 != 2:
            raise InvalidParameter("arm", arm, "PlanarIK2 needs exactly two active joints")
        params = params or IKParams()
        super().__init__(arm)
        if self.chain.chain.size != 2:
            raise UnsupportedKinematics(
                "an active joint does not move the interaction point",
                "use RedundantIK (make_ik(..., exact=False)) or lock that joint",
            )
        u, w = self.chain.segments
        self.L1, self.L2 = float(np.hypot(*u)), float(np.hypot(*w))
        if self.L1 < 1e-9 or self.L2 < 1e-9:
            raise UnsupportedKinematics(
                f"degenerate two-link geometry (L1 = {self.L1:.3g} m, L2 = {self.L2:.3g} m)",
                "the interaction point must be off both active axes, and the axes apart",
            )
        self.base = self.chain.base
        self.sigma = self.chain.sigma
        self._bu = math.atan2(u[1], u[0])  # link 1's angle, link 2's relative angle at q = 0
        self._bw = math.atan2(w[1], w[0]) - self._bu
        self.threshold = params.threshold
        self.lam_max = params.damping * (self.L1 + self.L2)

    def reset(self, data: IKData, q_active0: Sequence[float] | float) -> None:
        super().reset(data, q_active0)
        data.elbow = 1.0 if math.sin(self.sigma[1] * data.q[1] + self._bw) >= 0.0 else -1.0

    def update(self, data: IKData, ref: TaskReference, out: JointReference) -> Status:
        L1, L2 = self.L1, self.L2
        d = ref.position - self.base
        c2 = (d @ d - L1 * L1 - L2 * L2) / (2.0 * L1 * L2)
        out_of_reach = abs(c2) > 1.0
        c2 = min(1.0, max(-1.0, c2))
        s2 = data.elbow * math.sqrt(1.0 - c2 * c2)
        psi2 = math.atan2(s2, c2)
        psi1 = math.atan2(d[1], d[0]) - math.atan2(L2 * s2, L1 + L2 * c2)
        # the joint angles of the link angles, on the turn of the last solution
        q = self.sigma * np.array([psi1 - self._bu, psi2 - self._bw])
        q += _TWO_PI * np.round((data.q - q) / _TWO_PI)
        data.q[:] = q
        singular = abs(s2) < self.threshold or out_of_reach
        lam2 = 0.0
        if singular:
            w = abs(s2) / self.threshold
            lam2 = max(self.lam_max ** 2 * (1.0 - w * w if w < 1.0 else 0.0), 1e-12 * (L1 + L2) ** 2)
        J = self.chain.jacobian(q)
        pinv = damped_pseudo_inverse(J, lam2)
        v = pinv @ ref.velocity
        _, _, drift = self.chain.kinematics(q, v)
        out.q[:] = q
        out.v[:] = v
        out.a[:] = pinv @ (ref.acceleration - drift)
        return Status.IK_SINGULAR if singular else Status.OK


class RedundantIK(_IK):
    """Acceleration-level closed-loop IK with a null-space posture task (see the module docstring).

    Args:
        arm: the arm (any number of active joints; meant for three or more).
        dt: control period [s] over which the IK integrates its state.
        params: gains, thresholds, posture.
    """

    def __init__(self, arm: PlanarArm, dt: float, params: IKParams | None = None) -> None:
        positive_number("dt", dt, "a control period > 0 [s]")
        params = params or IKParams()
        super().__init__(arm)
        self.dt = float(dt)
        self.reach = self.chain.reach
        if self.reach < 1e-9:
            raise UnsupportedKinematics("the interaction point does not move", "check the handle frame")
        self.sigma_min = params.threshold * self.reach
        self.lam_max = params.damping * self.reach
        wn = params.task_frequency
        self.kp, self.kd = wn * wn, 2.0 * wn
        self.max_error = params.max_task_error * self.reach
        self.max_velocity_error = wn * self.max_error
        self.kn = params.posture_gain
        self.dn = 2.0 * math.sqrt(params.posture_gain)
        self.posture = None if params.posture is None else np.asarray(params.posture, dtype=float)

    def reset(self, data: IKData, q_active0: Sequence[float] | float,
              v_active0: Sequence[float] | None = None) -> None:
        """Start again at ``q_active0`` [rad] with the velocity ``v_active0`` [rad/s] (default: at rest)."""
        super().reset(data, q_active0)
        if v_active0 is not None:
            data.v[:] = np.asarray(v_active0, dtype=float)
        post = data.q if self.posture is None else self.posture
        if post.shape != (self.na,):
            raise InvalidParameter("ik.posture", self.posture, f"{self.na} active angles [rad]")
        data.posture[:] = post

    def update(self, data: IKData, ref: TaskReference, out: JointReference) -> Status:
        """The active reference ``(q, q̇, q̈)`` at this sample; then the IK's state advances by a period."""
        q, v = data.q, data.v
        x, J, drift = self.chain.kinematics(q, v)
        posture = self.kn * (data.posture - q) - self.dn * v
        # task errors, clamped so that an unreachable target or a jump gives a bounded, smooth command
        e = ref.position - x
        ev = ref.velocity - J @ v
        data.task_error = err = float(np.hypot(*e))
        if err > self.max_error:
            e *= self.max_error / err
        verr = float(np.hypot(*ev))
        if verr > self.max_velocity_error:
            ev *= self.max_velocity_error / verr
        task = ref.acceleration + self.kd * ev + self.kp * e - drift
        # damping from the smallest singular value of J: its square is the smaller eigenvalue of the 2 × 2 J Jᵀ
        G = J @ J.T
        tr, det = G[0, 0] + G[1, 1], G[0, 0] * G[1, 1] - G[0, 1] * G[1, 0]
        smin2 = 0.5 * (tr - math.sqrt(max(0.0, tr * tr - 4.0 * det)))
        s02 = self.sigma_min ** 2
        singular = smin2 < s02
        lam2 = max(self.lam_max ** 2 * (1.0 - smin2 / s02), 1e-12 * self.reach ** 2) if singular else 0.0
        acc = posture + damped_pseudo_inverse(J, lam2) @ (task - J @ posture)
        out.q[:] = q
        out.v[:] = v
        out.a[:] = acc
        dt = self.dt
        q += dt * v + 0.5 * dt * dt * acc
        v += dt * acc
        return Status.IK_SINGULAR if singular else Status.OK


def make_ik(arm: PlanarArm, q_active0: Sequence[float], dt: float, params: IKParams | None = None,
            *, exact: bool = True) -> ArcIK | PlanarIK2 | RedundantIK:
    """The IK for this arm: :class:`ArcIK` (1 active joint), :class:`PlanarIK2` (2, when ``exact`` and both
    carry the IP) or :class:`RedundantIK` (3 or more, or ``exact=False``); ``q_active0`` [rad] is checked (it
    must be a start that ``create_data`` accepts)."""
    na = arm.n - 1
    ik: ArcIK | PlanarIK2 | RedundantIK
    if na == 1:
        ik = ArcIK(arm)
    elif na == 2 and exact:
        try:
            ik = PlanarIK2(arm, params)
        except UnsupportedKinematics:
            ik = RedundantIK(arm, dt, params)
    else:
        ik = RedundantIK(arm, dt, params)
    ik.create_data(q_active0)
    return ik
