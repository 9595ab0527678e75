"""Workspace guard: stop the reference smoothly before a joint limit, a singularity, or a gain-schedule cell
that is not controllable.

The 2-D trajectory generator follows the operator's force anywhere in the plane; the IK then has to follow
in joint space. Pushed towards a joint limit, or out to the edge of the workspace (where the arm stretches
and the joint speeds of a fixed handle speed grow without bound), the joint reference would run into the
limit or through the singularity at high joint speed. The guard watches the active-joint reference
``(q_a, q̇_a)`` of the previous cycle and, before it can happen, hides the force from the generator, which
then makes its normal smooth stop (a fall, at most ε_f). Per active joint ``k`` the run is blocked when

* the reference would reach a joint limit within the stop: ``q_k + q̇_k · ε_f · c`` beyond
  ``[lower_k + m, upper_k − m]`` (``c = 0.75`` > ½, the fraction of ε_f·q̇ a fall travels, for margin;
  ``m`` a small angular margin), or
* the joint speed exceeds ``speed_fraction`` of its URDF velocity limit (the signature of a singularity);

and, when the gain schedule left out grid points where the model is not stabilisable
(:mod:`comanip.control.schedule`), the run is blocked when the share of the interpolated gain that comes from
them, :meth:`~comanip.control.schedule.GainSchedule.excluded_weight`, would be positive at ``q + q̇ · ε_f · c``
and not smaller than it is now: the reference stops before such a cell, and a reference that starts in one
may only leave it.

A block is latched: while the generator stops and stays stopped, the force is passed again only when the
joint velocity it asks for, ``q̇ = Jᵀ (J Jᵀ + λ² I)⁻¹ V₀ F/|F|`` at the reference, moves every blocked joint
away from its limit and keeps every joint under its speed bound. The operator keeps authority: pushing the
other way moves the arm again at once.

With one active joint the force is the signed force along the handle's arc and a push of sense ``sign(f)``
moves the joint at ``sign(f) · V₀ / r`` (``r`` the handle's radius).

The guard is on the per-cycle contract (:mod:`comanip.cycle`): its latch lives in a
:class:`GuardData`, and :meth:`WorkspaceGuard.update` returns ``Status.WORKSPACE_LIMITED`` while it withholds
the force.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from comanip.control.kinematics import PlanarChain, damped_pseudo_inverse
from comanip.cycle import Status
from comanip.model import PlanarArm

if TYPE_CHECKING:
    from comanip.control.schedule import GainSchedule

__all__ = ["GuardData", "WorkspaceGuard"]


class GuardData:
    """The guard's latch: ``blocked`` (the force is withheld) and why (``reason``)."""

    __slots__ = ("blocked", "reason")

    def __init__(self) -> None:
        self.blocked = False
        self.reason = ""


class WorkspaceGuard:
    """See the module docstring.

    Args:
        arm: the arm; its URDF position and velocity limits of the active joints are used where they are
            finite and non-zero.
        chain: the active chain's kinematics (for the release test).
        v0: cruise speed of the handle [m/s]; eps_f: fall time [s].
        margin: [rad] kept from each joint limit.
        speed_fraction: fraction of the URDF velocity limit at which a joint's reference speed blocks.
        damping: of the release test's damped least squares, as a fraction of the reach [m].
        schedule: the gain schedule, if it left out points the reference must stay away from (``None``, or a
            schedule with nothing left out: no such test).
        dim: 1: the force is the signed force along the arc of a one-active-joint arm; 2: in-plane components.
    """

    def __init__(self, arm: PlanarArm, chain: PlanarChain, v0: float, eps_f: float, *,
                 margin: float = 0.02, speed_fraction: float = 0.9, damping: float = 0.05,
                 schedule: GainSchedule | None = None, dim: int = 2) -> None:
        ranges = [arm.usable_range(i) for i in arm.active_indices]  # a joint without a usable range: no limit
        self.lower = np.array([lo + margin if ok else -math.inf for lo, _, ok in ranges])
        self.upper = np.array([hi - margin if ok else math.inf for _, hi, ok in ranges])
        vl = np.asarray(arm.velocity_limit, dtype=float)[list(arm.active_indices)]
        self.max_speed = np.where(np.isfinite(vl) & (vl > 0.0), speed_fraction * vl, math.inf)
        self.look_ahead = 0.75 * eps_f
        self.v0 = float(v0)
        self.chain = chain
        self.dim = dim
        self.lam2 = (damping * chain.reach) ** 2
        self.schedule = schedule if schedule is not None and schedule.excluded else None

    def create_data(self) -> GuardData:
        return GuardData()

    def reset(self, data: GuardData) -> None:
        data.blocked = False
        data.reason = ""

    def _violation(self, qa: np.ndarray, va: np.ndarray) -> str:
        """Why the reference ``(qa, va)`` must stop (``""``: it need not)."""
        ahead = qa + va * self.look_ahead
        upper = (ahead > self.upper) & (va > 0.0)
        lower = (ahead < self.lower) & (va < 0.0)
        fast = np.abs(va) > self.max_speed
        for k in np.flatnonzero(upper | lower | fast):
            if upper[k]:
                return f"joint {k} near its upper limit"
            if lower[k]:
                return f"joint {k} near its lower limit"
            return f"joint {k} at {abs(va[k]):.3g} rad/s (near a singularity)"
        if self.schedule is not None:
            w = self.schedule.excluded_weight(ahead)
            if w > 0.0 and w >= self.schedule.excluded_weight(qa):
                return "near a configuration that is not controllable (left out of the gain schedule)"
        return ""

    def _requested_velocity(self, qa: np.ndarray, force: np.ndarray) -> np.ndarray | None:
        """The joint velocity a motion along ``force`` asks for (``None`` for no force)."""
        if self.dim == 1:
            f = float(force[0])
            return None if f == 0.0 else np.array([math.copysign(self.v0 / self.chain.reach, f)])
        m = float(np.hypot(*force))
        if m == 0.0:
            return None
        return damped_pseudo_inverse(self.chain.jacobian(qa), self.lam2) @ (self.v0 * force / m)

    def update(self, data: GuardData, force: np.ndarray, qa: np.ndarray, va: np.ndarray, stopped: bool) -> Status:
        """Whether to give the generator ``force`` this period, from the previous period's active reference
        ``(qa, va)``: ``Status.WORKSPACE_LIMITED`` to withhold it. ``stopped``: the generator is at rest (STOP),
        so a latched block may be released."""
        if not data.blocked:
            why = self._violation(qa, va)
            if why:
                data.blocked, data.reason = True, why
        elif stopped:
            request = self._requested_velocity(qa, force)
            if request is not None and not self._violation(qa, request):
                data.blocked, data.reason = False, ""
        return Status.WORKSPACE_LIMITED if data.blocked else Status.OK
