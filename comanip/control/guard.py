"""Workspace guard for the 2-D task space: stop smoothly before a joint limit or a singularity.

The 2-D trajectory generator follows the operator's force anywhere in the plane; the IK then has to follow
in joint space. Pushed towards a joint limit, or out to the edge of the workspace (where the arm stretches
and the joint speeds of a fixed handle speed grow without bound), the joint reference would run into the
limit or through the singularity at high joint speed. The guard watches the active-joint reference
``(q_a, q̇_a)`` of the previous cycle and, before it can happen, hides the force from the generator, which
then makes its normal smooth stop (a fall, at most ε_f). Per active joint ``k`` the run is blocked when

* the reference would reach a joint limit within the stop: ``q_k + q̇_k · ε_f · c`` beyond
  ``[lower_k + m, upper_k − m]`` (``c = 0.75`` > ½, the fraction of ε_f·q̇ a fall travels, for margin;
  ``m`` a small angular margin), or
* the joint speed exceeds ``speed_fraction`` of its URDF velocity limit (the signature of a singularity).

A block is latched: while the generator stops and stays stopped, the force is passed again only when the
joint velocity it asks for, ``q̇ = Jᵀ (J Jᵀ + λ² I)⁻¹ V₀ F/|F|`` at the reference, moves every blocked joint
away from its limit and keeps every joint under its speed bound. The operator keeps authority: pushing the
other way moves the arm again at once.

Plain floats, O(n) per cycle; the Jacobian is evaluated only while a block is latched.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from comanip.control.ik import PlanarChain
from comanip.robot import PlanarArm

__all__ = ["WorkspaceGuard"]


class WorkspaceGuard:
    """See the module docstring.

    Args:
        arm: the arm; its URDF position and velocity limits of the active joints are used where they are
            finite and non-zero.
        v0: cruise speed of the handle [m/s]; eps_f: fall time [s].
        margin: [rad] kept from each joint limit.
        speed_fraction: fraction of the URDF velocity limit at which a joint's reference speed blocks.
    """

    def __init__(self, arm: PlanarArm, chain: PlanarChain, v0: float, eps_f: float, *, margin: float = 0.02,
                 speed_fraction: float = 0.9, damping: float = 0.05) -> None:
        act = list(arm.active_indices)
        lo = [float(arm.lower_limit[i]) for i in act]
        hi = [float(arm.upper_limit[i]) for i in act]
        self._lo = [a + margin if math.isfinite(a) and a > -1e9 and b > a else -math.inf for a, b in zip(lo, hi)]
        self._hi = [b - margin if math.isfinite(b) and b < 1e9 and b > a else math.inf for a, b in zip(lo, hi)]
        vl = [float(arm.velocity_limit[i]) for i in act]
        self._vmax = [speed_fraction * v if math.isfinite(v) and v > 0 else math.inf for v in vl]
        self._look = 0.75 * eps_f
        self._v0 = float(v0)
        self._chain = chain
        self._lam2 = (damping * chain.reach) ** 2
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
        return ""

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

    def filter(self, fx: float, fy: float, qa: Sequence[float], va: Sequence[float],
               stopped: bool) -> tuple[float, float]:
        """The force to give the generator this cycle, from the previous cycle's reference ``(qa, va)``.

        ``stopped``: the generator is at rest (STOP), so a latched block may be released.
        """
        if not self.blocked:
            # the cheap test first (every cycle: an index loop, cheaper than zip on a few joints)
            look, lo, hi, vmax = self._look, self._lo, self._hi, self._vmax
            for k in range(len(lo)):  # qa, va: one entry per active joint
                v = va[k]
                p = qa[k] + v * look
                vm = vmax[k]
                if p > hi[k] or p < lo[k] or v > vm or -v > vm:
                    why = self._violation(qa, va)
                    if why:
                        self.blocked, self.reason = True, why
                        return 0.0, 0.0
                    break
            return fx, fy
        if stopped and self._allowed(qa, fx, fy):
            self.blocked, self.reason = False, ""
            return fx, fy
        return 0.0, 0.0
