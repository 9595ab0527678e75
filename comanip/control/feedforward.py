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
RK4 plant (:class:`comanip.sim.plant.NonlinearPlant`, 4 substeps) with the command held over each 1 ms
period, driven by ``U_d`` alone from the reference's initial state, follows a 10 s reference of the 1-D OTG
(V_0 = 0.25 m/s, a ±8 N sine of period 4 s: every phase, the load swinging by 0.08 rad) to 2.6e-7 rad on
the arm and 3.0e-7 rad on the load. The sample-point (Euler) variant misses by 2.7e-5 / 1.4e-4 rad; with a
harder synthetic profile (0.5 m/s), a one-step RK4 prediction of the passive joint gets 7e-8 rad instead of
6e-7 rad but costs four more ``aba`` calls per period. The error is O(dt²): four times larger at 2 ms.

All per-cycle state is preallocated; the cycle works on plain floats (lists for several active joints),
with two Pinocchio calls.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from comanip.compiled import NATIVE_AVAILABLE, arm_model, native_module
from comanip.exceptions import InvalidParameter
from comanip.model import PlanarArm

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
        self._ref = np.zeros(2 * n)  # (q_ref, v_ref): one buffer, written at once
        self.q_ref = self._ref[:n]
        self.v_ref = self._ref[n:]
        self.reference = self._ref  # (q_ref, v_ref) as one vector
        self._u_l = [0.0] * na
        self.a_passive = 0.0
        # midpoint state
        self._mid = np.zeros(3 * n)  # midpoint (q, v, a): one buffer, written at once
        self._qm = self._mid[:n]
        self._vm = self._mid[n : 2 * n]
        self._am = self._mid[2 * n :]
        self._aa_prev1 = 0.0
        self._qp = 0.0
        self._vp = 0.0
        self._ap_prev = 0.0
        self._first = True
        # plain-float scratch of the general path
        self._act_l = [int(i) for i in self._act]
        self._D_l = self._D.tolist()
        self._mid_l = [0.0] * (3 * n)
        self._last = self._act_l == list(range(n - 1)) and self._p == n - 1
        self.ref_list = [0.0] * (2 * n)  # (q_ref, v_ref) of the last update as one list
        self._aa_prev_l = [0.0] * na
        # constants of the midpoint scheme (the same expressions as in update)
        self._h = 0.5 * self.dt
        self._hh = 0.5 * self._h * self._h
        self._inv_dt = 1.0 / self.dt
        # Writers of Python floats into the (contiguous, float64) midpoint and reference buffers in one C call:
        # struct.pack_into copies the values' bits as `a[:] = values` would, at half of numpy's per-call cost.
        self._write_mid = struct.Struct(f"{3 * n}d").pack_into
        self._write_ref = struct.Struct(f"{2 * n}d").pack_into
        # RNEA and the passive row of CRBA at the midpoint: one call of the compiled module when it is built
        # (the two Python bindings' calls cost most of a cycle on an arm this small), else Pinocchio's Python
        self._nid = (native_module().InverseDynamics(arm_model(arm.model), self._p) if NATIVE_AVAILABLE
                     else None)
        self._id_out = np.zeros(2 * n)  # (rnea(q_m, v_m, a_m), M(q_m)[p, :])
        self._write_id = self._nid.passive_row if self._nid is not None else None

    def _passive_row(self) -> tuple[list[float], list[float]]:
        """``(rnea(q_m, v_m, a_m), M(q_m)[p, :])`` as lists, at the midpoint held in the ``_mid`` buffer."""
        n = self.n
        if self._write_id is not None:
            self._write_id(self._mid, self._id_out)
            both = self._id_out.tolist()
            return both[:n], both[n:]
        model, data = self._model, self._data
        tau = pin.rnea(model, data, self._qm, self._vm, self._am).tolist()
        return tau, pin.crba(model, data, self._qm)[self._p].tolist()  # row p = column p (symmetric)

    @property
    def u(self) -> np.ndarray:
        """The feedforward torques ``U_d`` [N·m] (n_active,) of the last update."""
        return np.array(self._u_l)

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
        if not (self._first or restart) and self._last:
            return self._update1_steady(qa, va, aa)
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
        for _ in range(passes):
            ap0 = self._ap_prev
            qm[p] = qp + h * (vp + 0.5 * h * ap0)
            vmid_p = vp + h * ap0
            vm[p] = vmid_p
            tau, mrow = self._passive_row()
            tp = tau[p] + self._dp * vmid_p
            ta = tau[a1] + self._da1 * vmid_a
            ap = -tp / mrow[p]
            self._ap_prev = ap
        u = ta + mrow[a1] * ap  # M[a1, p] = M[p, a1]
        # outputs at this sample
        self.q_ref[a1] = qa
        self.q_ref[p] = qp
        self.v_ref[a1] = va
        self.v_ref[p] = vp
        self._u_l[0] = u
        self.a_passive = ap
        # advance the passive reference over the period with the midpoint acceleration
        self._qp = qp + dt * (vp + 0.5 * dt * ap)
        self._vp = vp + dt * ap
        return u

    def _update1_steady(self, qa: float, va: float, aa: float) -> float:
        """:meth:`update1` in the steady state (one evaluation) for the active joint 0 and the passive joint 1:
        the controller's every cycle but the first. The same arithmetic, with one conversion per Pinocchio
        result instead of one per element (numpy's per-element cost dominates here)."""
        dt = self.dt
        h = self._h
        jerk = (aa - self._aa_prev1) / dt
        self._aa_prev1 = aa
        qp, vp, ap0 = self._qp, self._vp, self._ap_prev
        vmid_a = va + h * (aa + 0.5 * h * jerk)
        vmid_p = vp + h * ap0
        # (q_m, v_m, a_m), the passive joint's acceleration 0
        self._write_mid(self._mid, 0, qa + h * (va + 0.5 * h * aa), qp + h * (vp + 0.5 * h * ap0), vmid_a, vmid_p,
                        aa + h * jerk, 0.0)
        if self._write_id is not None:
            self._write_id(self._mid, self._id_out)
            t0, t1, m10, m11 = self._id_out.tolist()
        else:
            model, data = self._model, self._data
            t0, t1 = pin.rnea(model, data, self._qm, self._vm, self._am).tolist()
            M = pin.crba(model, data, self._qm)
            m10, m11 = M.item(0, 1), M.item(1, 1)  # M[1, 0] = M[0, 1]
        tp = t1 + self._dp * vmid_p
        ta = t0 + self._da1 * vmid_a
        ap = -tp / m11
        self._ap_prev = ap
        u = ta + m10 * ap
        # outputs at this sample
        self._write_ref(self._ref, 0, qa, qp, va, vp)
        self._u_l[0] = u
        self.a_passive = ap
        # advance the passive reference over the period with the midpoint acceleration
        self._qp = qp + dt * (vp + 0.5 * dt * ap)
        self._vp = vp + dt * ap
        return u

    def update(self, qa: Sequence[float], va: Sequence[float], aa: Sequence[float],
               restart: bool = False) -> list[float]:
        """One cycle for any number of active joints; returns ``U_d`` [N·m] as a list (also :attr:`u`).

        Plain-float arithmetic on lists (numpy's per-call overhead dominates on vectors this small); the
        reference is written into :attr:`q_ref`, :attr:`v_ref`.

        Args:
            qa, va, aa: the active joints' reference (n_active,) [rad, rad/s, rad/s²], lists or arrays.
            restart: the trajectory generator started a new profile at this sample (no jerk estimate).
        """
        if isinstance(qa, np.ndarray):
            qa = qa.tolist()
        if isinstance(va, np.ndarray):
            va = va.tolist()
        if isinstance(aa, np.ndarray):
            aa = aa.tolist()
        if self._last and not (self._first or restart):
            return self._update_steady(qa, va, aa)
        dt = self.dt
        h = 0.5 * dt
        hh = 0.5 * h * h
        passes = 1
        if self._first or restart:
            jerk = [0.0] * len(aa)
            passes = 2  # no previous passive acceleration: estimate it by one more evaluation
            self._first = False
        else:
            inv = 1.0 / dt
            jerk = [(a - b) * inv for a, b in zip(aa, self._aa_prev_l)]
        self._aa_prev_l = list(aa)
        act, p, n = self._act_l, self._p, self.n
        qp, vp = self._qp, self._vp
        D = self._D_l
        if self._last:
            # the usual layout (active joints first, the passive one last): whole-list arithmetic
            qm_a: list[float] = []
            vm_a: list[float] = []
            am_a: list[float] = []
            pq, pv, pa = qm_a.append, vm_a.append, am_a.append
            for q, v, a, j in zip(qa, va, aa, jerk):
                pq(q + h * v + hh * a)
                pv(v + h * a + hh * j)
                pa(a + h * j)
            pa(0.0)
            for _ in range(passes):
                ap0 = self._ap_prev
                vpm = vp + h * ap0
                self._mid[:] = [*qm_a, qp + h * vp + hh * ap0, *vm_a, vpm, *am_a]
                tau, mcol = self._passive_row()
                ap = -(tau[p] + D[p] * vpm) / mcol[p]
                self._ap_prev = ap
            u = [t + d * w + m * ap for t, d, w, m in zip(tau, D, vm_a, mcol)]
            ref = [*qa, qp, *va, vp]
            self.ref_list = ref
            self._ref[:] = ref
        else:
            mid = self._mid_l  # (q_m, v_m, a_m) as one list
            for k, i in enumerate(act):
                a, j = aa[k], jerk[k]
                mid[i] = qa[k] + h * va[k] + hh * a
                mid[n + i] = va[k] + h * a + hh * j
                mid[2 * n + i] = a + h * j
            mid[2 * n + p] = 0.0
            for _ in range(passes):
                ap0 = self._ap_prev
                mid[p] = qp + h * vp + hh * ap0
                mid[n + p] = vp + h * ap0
                self._mid[:] = mid
                tau, mcol = self._passive_row()
                ap = -(tau[p] + D[p] * mid[n + p]) / mcol[p]
                self._ap_prev = ap
            u = [tau[i] + D[i] * mid[n + i] + mcol[i] * ap for i in act]
            ref = self.ref_list  # (q_ref, v_ref)
            for k, i in enumerate(act):
                ref[i] = qa[k]
                ref[n + i] = va[k]
            ref[p] = qp
            ref[n + p] = vp
            self._ref[:] = ref
        self._u_l = u
        self.a_passive = ap
        self._qp = qp + dt * (vp + 0.5 * dt * ap)
        self._vp = vp + dt * ap
        return u

    def _update_steady(self, qa: list[float], va: list[float], aa: list[float]) -> list[float]:
        """:meth:`update` for the usual layout (active joints first, the passive one last) in the steady
        state (a previous acceleration for the jerk, one evaluation): the controller's every cycle but the
        first. Same arithmetic as the general path, with index loops over preallocated lists and constants
        computed once (zip, comprehensions and list unpacking cost more than indexing on a few elements)."""
        h, hh, inv = self._h, self._hh, self._inv_dt
        n = self.n
        na = n - 1
        n2 = 2 * n
        prev = self._aa_prev_l
        mid = self._mid_l  # (q_m, v_m, a_m) as one list; a_m of the passive joint stays 0
        for k in range(na):
            v = va[k]
            a = aa[k]
            j = (a - prev[k]) * inv
            mid[k] = qa[k] + h * v + hh * a
            mid[n + k] = v + h * a + hh * j
            mid[n2 + k] = a + h * j
        self._aa_prev_l = list(aa)
        qp, vp, ap0 = self._qp, self._vp, self._ap_prev
        vpm = vp + h * ap0
        mid[na] = qp + h * vp + hh * ap0
        mid[n + na] = vpm
        self._write_mid(self._mid, 0, *mid)
        tau, mcol = self._passive_row()  # p = na here
        D = self._D_l
        ap = -(tau[na] + D[na] * vpm) / mcol[na]
        self._ap_prev = ap
        u = [0.0] * na
        for k in range(na):
            u[k] = tau[k] + D[k] * mid[n + k] + mcol[k] * ap
        ref = [*qa, qp, *va, vp]
        self.ref_list = ref
        self._write_ref(self._ref, 0, *ref)
        self._u_l = u
        self.a_passive = ap
        dt = self.dt
        self._qp = qp + dt * (vp + 0.5 * dt * ap)
        self._vp = vp + dt * ap
        return u
