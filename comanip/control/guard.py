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

With one active joint (:meth:`WorkspaceGuard.filter1`) the force is the signed force along the handle's
arc and a push of sense ``sign(f)`` moves the joint at ``sign(f) · V₀ / r`` (``r`` the handle's radius).

Plain floats, O(n) per cycle (plus one cell look-up in the schedule when it left points out); the Jacobian is
evaluated only while a block is latched.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

from comanip.control.ik import PlanarChain
from comanip.model import PlanarArm

if TYPE_CHECKING:
    from comanip.control.schedule import GainSchedule

__all__ = ["WorkspaceGuard"]


class WorkspaceGuard:
    """See the module docstring.

    Args:
        arm: the arm; its URDF position and velocity limits of the active joints are used where they are
            finite and non-zero.
        chain: the active chain's kinematics (for the release test of :meth:`filter`); ``None`` with one
            active joint (:meth:`filter1` only).
        v0: cruise speed of the handle [m/s]; eps_f: fall time [s].
        margin: [rad] kept from each joint limit.
        speed_fraction: fraction of the URDF velocity limit at which a joint's reference speed blocks.
        schedule: the gain schedule, if it left out points the reference must stay away from (``None``, or a
            schedule with nothing left out: no such test).
        radius: [m] the handle's distance from the joint, with one active joint.
    """

    def __init__(self, arm: PlanarArm, chain: PlanarChain | None, v0: float, eps_f: float, *,
                 margin: float = 0.02, speed_fraction: float = 0.9, damping: float = 0.05,
                 schedule: GainSchedule | None = None, radius: float | None = None) -> None:
        act = list(arm.active_indices)
        ranges = [arm.usable_range(i) for i in act]  # a joint without a usable range is not limited
        self._lo = [lo + margin if ok else -math.inf for lo, _, ok in ranges]
        self._hi = [hi - margin if ok else math.inf for _, hi, ok in ranges]
        vl = [float(arm.velocity_limit[i]) for i in act]
        self._vmax = [speed_fraction * v if math.isfinite(v) and v > 0 else math.inf for v in vl]
        self._look = 0.75 * eps_f
        self._v0 = float(v0)
        self._chain = chain
        self._lam2 = (damping * chain.reach) ** 2 if chain is not None else 0.0
        self._sched = schedule if schedule is not None and schedule.excluded else None
        self._rate = self._v0 / float(radius) if radius else math.inf  # joint speed of a push, one active joint
        self.blocked = False
        self.reason = ""

    def reset(self) -> None:
        self.blocked = False
        self.reason = ""

    def _violation(self, qa: Sequence[float], va: Sequence[float]) -> str:
        look = self._look
        for k, (q, v) in enumerate(zip(qa, va)):
            p = q + v * look
            if p > self._hi[k] and v > 0.0:
                return f"joint {k} near its upper limit"
            if p < self._lo[k] and v < 0.0:
                return f"joint {k} near its lower limit"
            if v > self._vmax[k] or -v > self._vmax[k]:
                return f"joint {k} at {abs(v):.3g} rad/s (near a singularity)"
        if self._sched is not None and self._toward_excluded(qa, va):
            return "near a configuration that is not controllable (left out of the gain schedule)"
        return ""

    def _toward_excluded(self, qa: Sequence[float], va: Sequence[float]) -> bool:
        """The predicted reference takes a positive share of its gain from left-out points, not less than now."""
        look = self._look
        ahead = [q + v * look for q, v in zip(qa, va)]
        w = self._sched.excluded_weight(ahead)  # type: ignore[union-attr]
        return w > 0.0 and w >= self._sched.excluded_weight(qa)  # type: ignore[union-attr]

    def _allowed(self, qa: Sequence[float], fx: float, fy: float) -> bool:
        """Would a motion along the force move every joint out of trouble?"""
        m = math.hypot(fx, fy)
        if m == 0.0:
            return False
        ux, uy = self._v0 * fx / m, self._v0 * fy / m
        _, _, jx, jy, _, _ = self._chain.evaluate(qa)
        a = sum(x * x for x in jx) + self._lam2
        b = sum(x * y for x, y in zip(jx, jy))
        d = sum(y * y for y in jy) + self._lam2
        det = a * d - b * b
        wx = (d * ux - b * uy) / det
        wy = (-b * ux + a * uy) / det
        va = [x * wx + y * wy for x, y in zip(jx, jy)]  # Jᵀ (J Jᵀ + λ²)⁻¹ u
        return not self._violation(qa, va)

    def _blocks(self, qa: Sequence[float], va: Sequence[float]) -> bool:
        """Latch a block if the previous reference ``(qa, va)`` calls for one (the test of every cycle)."""
        # the cheap test first (an index loop, cheaper than zip on a few joints)
        look, lo, hi, vmax = self._look, self._lo, self._hi, self._vmax
        suspect = self._sched is not None
        for k in range(len(lo)):  # qa, va: one entry per active joint
            v = va[k]
            p = qa[k] + v * look
            vm = vmax[k]
            if p > hi[k] or p < lo[k] or v > vm or -v > vm:
                suspect = True
                break
        if suspect:
            why = self._violation(qa, va)
            if why:
                self.blocked, self.reason = True, why
                return True
        return False

    def filter(self, fx: float, fy: float, qa: Sequence[float], va: Sequence[float],
               stopped: bool) -> tuple[float, float]:
        """The force to give the generator this cycle, from the previous cycle's reference ``(qa, va)``.

        ``stopped``: the generator is at rest (STOP), so a latched block may be released.
        """
        if not self.blocked:
            return (0.0, 0.0) if self._blocks(qa, va) else (fx, fy)
        if stopped and self._allowed(qa, fx, fy):
            self.blocked, self.reason = False, ""
            return fx, fy
        return 0.0, 0.0

    def filter1(self, f: float, q: float, v: float, stopped: bool) -> float:
        """One active joint: the signed force along the arc [N] to give the generator this cycle, from the
        previous cycle's reference angle ``q`` [rad] and speed ``v`` [rad/s] (as :meth:`filter`)."""
        if not self.blocked:
            return 0.0 if self._blocks([q], [v]) else f
        if stopped and f != 0.0 and not self._violation([q], [math.copysign(self._rate, f)]):
            self.blocked, self.reason = False, ""
            return f
        return 0.0
