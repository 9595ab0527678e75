"""Inverse-dynamics feedforward for an arm with one passive joint (paper §3.4 a).

Given the active joints' reference ``(q_a, q̇_a, q̈_a)(t)``, the passive joint follows its own row of the
dynamics, which has zero torque:

    M_pa q̈_a + M_pp q̈_p + h_p(q, q̇) + d_p q̇_p = 0,

so ``q̈_p = −(M_pa q̈_a + h_p + d_p q̇_p) / M_pp``. Integrating it along the active reference gives the
passive reference ``q_p,d``, and the active rows give the torque consistent with the whole reference:

    U_d = M_aa q̈_a + M_ap q̈_p + h_a + D_a q̇_a.

**Discretisation (the command is held over each control period).** The controller runs at period ``dt``
and the plant applies ``U_d`` with a zero-order hold. Evaluating the inverse dynamics at the sample
``t_k`` and holding it over ``[t_k, t_k + dt]`` lags the reference by half a period: the plant then drifts
from the reference by ``~ q̇ dt / 2`` (5e-5 rad for the penducobot at 0.1 rad/s, 1 ms). This module uses
instead the **midpoint ZOH scheme**, second order, with *one* evaluation of the dynamics per period (one
``rnea`` and one ``crba``):

1. the active reference is extrapolated to the middle of the period, ``t_k + dt/2``, by its Taylor
   expansion with the jerk ``(q̈_a[k] − q̈_a[k−1]) / dt`` (taken as 0 at the first cycle and after
   ``restart=True``, for a reference whose acceleration jumps there; the OTG's acceleration is continuous
   at its events, so the controller only restarts on reset);
2. the passive state is extrapolated to the middle with the previous period's passive acceleration (at
   the first cycle, with the result of a first evaluation: two evaluations, once);
3. ``q̈_p`` and ``U_d`` are computed there (the hold then supplies the period's mean torque to second order);
4. the passive reference is advanced over the period with that constant acceleration:
   ``q_p += dt q̇_p + dt²/2 q̈_p``, ``q̇_p += dt q̈_p``.

Measured (``tests/test_control_feedforward.py``): the nonlinear penducobot, integrated by the simulator's
RK4 plant with the command held over each 1 ms period, driven by ``U_d`` alone from the reference's initial
state, follows a 10 s trajectory-generator reference to ~2e-7 rad (active) and ~6e-7 rad (passive); the
sample-point (Euler) variant misses by 5e-5 / 4e-4 rad; a one-step RK4 prediction of the passive joint gets
7e-8 rad but costs four more ``aba`` calls per period. The error is O(dt²): at 2 ms it is four times larger.

All per-cycle state is preallocated; ``update`` allocates nothing but Pinocchio's return values.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from comanip.exceptions import InvalidParameter
from comanip.robot import PlanarArm

__all__ = ["Feedforward"]


class Feedforward:
    """Passive-joint reference and feedforward torque ``U_d`` along an active-joint reference.

    Args:
        arm: the arm's model.
        dt: control period [s] (the period over which ``U_d`` is held).

    After :meth:`update` (or :meth:`update1`), the attributes hold the reference at the current sample:

    Attributes:
        q_ref, v_ref: full reference angles [rad] and velocities [rad/s] (n,), model order.
        u: feedforward torques ``U_d`` [N·m] (n_active,) to hold over the coming period.
        a_passive: the passive joint's reference acceleration at the period's midpoint [rad/s²].
    """

    def __init__(self, arm: PlanarArm, dt: float) -> None:
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            raise InvalidParameter("dt", dt, "a control period > 0 [s]")
        self.arm = arm
        self.dt = float(dt)
        self._model = arm.model
        self._data = arm.model.createData()
        n = arm.n
        self.n = n
        self._p = arm.passive_index
        self._act = np.asarray(arm.active_indices, dtype=int)
        self._a1 = int(self._act[0])
        self._D = np.asarray(arm.damping, dtype=float).copy()
        self._dp = float(self._D[self._p])
        self._da1 = float(self._D[self._a1])
        na = n - 1
        self.q_ref = np.zeros(n)
        self.v_ref = np.zeros(n)
        self.u = np.zeros(na)
        self.a_passive = 0.0
        # midpoint state
        self._qm = np.zeros(n)
        self._vm = np.zeros(n)
        self._am = np.zeros(n)
        self._aa_prev = np.zeros(na)
        self._jerk = np.zeros(na)
        self._tmp = np.zeros(na)
        self._tau0 = np.zeros(n)
        self._aa_prev1 = 0.0
        self._qp = 0.0
        self._vp = 0.0
        self._ap_prev = 0.0
        self._first = True

    def reset(self, q_passive: float, v_passive: float = 0.0) -> None:
        """Start the passive reference at ``q_passive`` [rad], ``v_passive`` [rad/s]; forget the jerk history."""
        self._qp = float(q_passive)
        self._vp = float(v_passive)
        self._ap_prev = 0.0
        self._first = True
        self.a_passive = 0.0

    @property
    def q_passive(self) -> float:
        """The passive reference angle [rad] at the next sample (after the last update's advance)."""
        return self._qp

    def update1(self, qa: float, va: float, aa: float, restart: bool = False) -> float:
        """One cycle for an arm with one active joint, in plain floats; returns ``U_d`` [N·m].

        Args:
            qa, va, aa: the active joint's reference angle [rad], velocity [rad/s], acceleration [rad/s²].
            restart: the trajectory generator started a new profile at this sample (no jerk estimate).
        """
        dt = self.dt
        h = 0.5 * dt
        passes = 1
        if self._first or restart:
            jerk = 0.0
            passes = 2  # no previous passive acceleration: estimate it by one more evaluation
            self._first = False
        else:
            jerk = (aa - self._aa_prev1) / dt
        self._aa_prev1 = aa
        qp, vp = self._qp, self._vp
        a1, p = self._a1, self._p
        qm, vm, am = self._qm, self._vm, self._am
        qm[a1] = qa + h * (va + 0.5 * h * aa)
        vmid_a = va + h * (aa + 0.5 * h * jerk)
        vm[a1] = vmid_a
        am[a1] = aa + h * jerk
        model, data = self._model, self._data
        for _ in range(passes):
            ap0 = self._ap_prev
            qm[p] = qp + h * (vp + 0.5 * h * ap0)
            vmid_p = vp + h * ap0
            vm[p] = vmid_p
            tau = pin.rnea(model, data, qm, vm, am)
            tp = float(tau[p]) + self._dp * vmid_p
            ta = float(tau[a1]) + self._da1 * vmid_a
            M = pin.crba(model, data, qm)
            ap = -tp / float(M[p, p])
            self._ap_prev = ap
        u = ta + float(M[a1, p]) * ap
        # outputs at this sample
        self.q_ref[a1] = qa
        self.q_ref[p] = qp
        self.v_ref[a1] = va
        self.v_ref[p] = vp
        self.u[0] = u
        self.a_passive = ap
        # advance the passive reference over the period with the midpoint acceleration
        self._qp = qp + dt * (vp + 0.5 * dt * ap)
        self._vp = vp + dt * ap
        return u

    def update(self, qa: np.ndarray, va: np.ndarray, aa: np.ndarray, restart: bool = False) -> np.ndarray:
        """One cycle for any number of active joints; returns ``U_d`` (the preallocated :attr:`u`).

        Args:
            qa, va, aa: the active joints' reference (n_active,) [rad, rad/s, rad/s²].
            restart: the trajectory generator started a new profile at this sample (no jerk estimate).
        """
        dt = self.dt
        h = 0.5 * dt
        jerk, tmp = self._jerk, self._tmp
        passes = 1
        if self._first or restart:
            jerk[:] = 0.0
            passes = 2  # no previous passive acceleration: estimate it by one more evaluation
            self._first = False
        else:
            np.subtract(aa, self._aa_prev, out=jerk)
            jerk *= 1.0 / dt
        self._aa_prev[:] = aa
        act, p = self._act, self._p
        qp, vp = self._qp, self._vp
        qm, vm, am = self._qm, self._vm, self._am
        # q_m = qa + h (va + h/2 aa)
        np.multiply(aa, 0.5 * h, out=tmp)
        tmp += va
        tmp *= h
        tmp += qa
        qm[act] = tmp
        # v_m = va + h (aa + h/2 jerk)
        np.multiply(jerk, 0.5 * h, out=tmp)
        tmp += aa
        tmp *= h
        tmp += va
        vm[act] = tmp
        np.multiply(jerk, h, out=tmp)
        tmp += aa
        am[act] = tmp
        am[p] = 0.0
        model, data = self._model, self._data
        tau0 = self._tau0
        for _ in range(passes):
            ap0 = self._ap_prev
            qm[p] = qp + h * (vp + 0.5 * h * ap0)
            vm[p] = vp + h * ap0
            np.multiply(self._D, vm, out=tau0)
            tau0 += pin.rnea(model, data, qm, vm, am)
            M = pin.crba(model, data, qm)
            ap = -float(tau0[p]) / float(M[p, p])
            self._ap_prev = ap
        np.multiply(M[act, p], ap, out=self.u)
        self.u += tau0[act]
        self.q_ref[act] = qa
        self.q_ref[p] = qp
        self.v_ref[act] = va
        self.v_ref[p] = vp
        self.a_passive = ap
        self._qp = qp + dt * (vp + 0.5 * dt * ap)
        self._vp = vp + dt * ap
        return self.u
