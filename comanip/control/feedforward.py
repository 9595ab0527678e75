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
instead the **midpoint ZOH scheme**, second order, with *one* evaluation of the dynamics per period:

1. the active reference is extrapolated to the middle of the period, ``t_k + dt/2``, by its Taylor
   expansion with the jerk ``(q̈_a[k] − q̈_a[k−1]) / dt`` (taken as 0 at the first cycle and after
   ``restart=True``, for a reference whose acceleration jumps there; the OTG's acceleration is continuous
   at its events, so the controller only restarts on reset);
2. the passive state is extrapolated to the middle with the previous period's passive acceleration (at
   the first cycle, with the result of a first evaluation: two evaluations, once);
3. ``q̈_p`` and ``U_d`` are computed there (the hold then supplies the period's mean torque to second order);
   both need of the mass matrix only its passive column ``M[:, p]`` (``M_ap`` and ``M_pp``);
4. the passive reference is advanced over the period with that constant acceleration:
   ``q_p += dt q̇_p + dt²/2 q̈_p``, ``q̇_p += dt q̈_p``.

Measured (``tests/test_control_feedforward.py``): the nonlinear penducobot, integrated by the simulator's
RK4 plant (:class:`comanip.sim.plant.NonlinearPlant`, 4 substeps) with the command held over each 1 ms
period, driven by ``U_d`` alone from the reference's initial state, follows a 10 s reference of the 1-D OTG
(V_0 = 0.25 m/s, a ±8 N sine of period 4 s: every phase, the load swinging by 0.08 rad) to 2.6e-7 rad on
the arm and 3.0e-7 rad on the load. The sample-point (Euler) variant misses by 2.7e-5 / 1.4e-4 rad; with a
harder synthetic profile (0.5 m/s), a one-step RK4 prediction of the passive joint gets 7e-8 rad instead of
6e-7 rad but costs four more ``aba`` calls per period. The error is O(dt²): four times larger at 2 ms.

**The evaluation, in O(n).** The inverse dynamics is affine in the acceleration,
``rnea(q, q̇, q̈ + a e_p) = rnea(q, q̇, q̈) + a M[:, p]`` with ``e_p`` the passive joint's unit vector, and the
column itself is the inverse dynamics of a gravity-free copy of the arm at rest with the unit acceleration
``e_p``: ``M[:, p] = rnea_0(q, 0, e_p)``. So with ``τ = rnea(q_m, q̇_m, q̈_m) + D q̇_m`` at the midpoint (the
passive entry of ``q̈_m`` zero):

    q̈_p = −τ_p / M_pp,    U_d = (τ + M[:, p] q̈_p)_active,

two ``rnea`` calls per period, each O(n) in the number of joints (a full ``crba`` would be O(n²)). The native
backend computes the same column by the second call's recursion on the joint placements of the first: at rest
and without gravity, only the passive joint's subtree accelerates, and its forces are carried to the root.

The scheme is written once, in numpy, with Pinocchio's ``rnea``.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from comanip.cycle import FeedforwardOutput, JointReference, Status
from comanip.exceptions import InvalidParameter
from comanip.model import PlanarArm

__all__ = ["Feedforward", "FeedforwardData"]


class FeedforwardData:
    """The state of one feedforward run: the passive reference, the history of the midpoint scheme, Pinocchio's
    data (of the arm and of its gravity-free copy) and the midpoint's buffers.

    Attributes:
        q_passive, v_passive: the passive reference [rad, rad/s] at the next sample.
        a_passive: the passive acceleration at the last period's midpoint [rad/s²].
        sample: the active reference at the last sample, rows ``(q, q̇, q̈, Δq̈)`` (4, n_active), ``Δq̈`` the
            change of ``q̈`` from the sample before (``jerk · dt``).
        mid: ``(q, q̇, q̈)`` at the period's midpoint (3, n), model order; q_mid, v_mid, a_mid: its rows.
        first: no previous sample (no jerk estimate, no previous passive acceleration).
    """

    __slots__ = ("a_mid", "a_passive", "first", "mid", "pin_data", "pin_data_0", "q_mid", "q_passive", "sample",
                 "v_mid", "v_passive")

    def __init__(self, arm: PlanarArm, model_0: pin.Model) -> None:
        n = arm.n
        self.pin_data = arm.model.createData()
        self.pin_data_0 = model_0.createData()
        self.mid = np.zeros((3, n))  # the passive q̈ stays 0 (rnea's input)
        self.q_mid, self.v_mid, self.a_mid = self.mid
        self.sample = np.zeros((4, n - 1))
        self.q_passive = self.v_passive = self.a_passive = 0.0
        self.first = True


class Feedforward:
    """Passive-joint reference and feedforward torque ``U_d`` along an active-joint reference (module docstring).

    Args:
        arm: the arm's model.
        dt: control period [s] (the period over which ``U_d`` is held).
    """

    def __init__(self, arm: PlanarArm, dt: float) -> None:
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0.0):
            raise InvalidParameter("dt", dt, "a control period > 0 [s]")
        self.arm = arm
        self.model = arm.model  # Pinocchio's model of the arm
        self.dt = float(dt)
        self.n = arm.n
        self.passive = arm.passive_index
        self.active = np.asarray(arm.active_indices, dtype=int)
        self.damping = np.array(arm.damping, dtype=float)
        # the arm without gravity, at rest with a unit passive acceleration: rnea gives the column M[:, p]
        self.model_0 = pin.Model(arm.model)
        self.model_0.gravity = pin.Motion.Zero()
        self.rest = np.zeros(self.n)
        self.unit_passive = np.zeros(self.n)
        self.unit_passive[self.passive] = 1.0
        h = 0.5 * self.dt
        # (q, q̇, q̈) at t + h from (q, q̇, q̈, Δq̈) at t, Δq̈ = jerk · dt: the Taylor expansion of step 1
        dt = self.dt
        self.taylor = np.array([[1.0, h, 0.5 * h * h, 0.0], [0.0, 1.0, h, 0.5 * h * h / dt], [0.0, 0.0, 1.0, h / dt]])

    def create_data(self, q_passive: float = 0.0, v_passive: float = 0.0) -> FeedforwardData:
        """A new run's state, the passive reference starting at ``q_passive`` [rad], ``v_passive`` [rad/s]."""
        data = FeedforwardData(self.arm, self.model_0)
        self.reset(data, q_passive, v_passive)
        return data

    def create_output(self) -> FeedforwardOutput:
        return FeedforwardOutput(self.n)

    def reset(self, data: FeedforwardData, q_passive: float, v_passive: float = 0.0) -> None:
        """Start the passive reference at ``q_passive`` [rad], ``v_passive`` [rad/s]; forget the jerk history."""
        data.q_passive, data.v_passive = float(q_passive), float(v_passive)
        data.a_passive = 0.0
        data.sample[:] = 0.0
        data.first = True

    def update(self, data: FeedforwardData, ref: JointReference, out: FeedforwardOutput) -> Status:
        """One period of the midpoint scheme along the active reference ``ref`` (steps 1–4 of the module
        docstring); ``out`` gets the reference at this sample and ``U_d``."""
        dt, h = self.dt, 0.5 * self.dt
        act, p = self.active, self.passive
        model, pdata, model_0, pdata_0 = self.model, data.pin_data, self.model_0, data.pin_data_0
        # 1. the active reference at the midpoint by its Taylor expansion, the jerk from the previous sample's
        # acceleration (none without a previous sample)
        x = data.sample  # rows (q, q̇, q̈, Δq̈)
        if data.first:
            x[3] = 0.0
        else:
            np.subtract(ref.a, x[2], out=x[3])
        x[0], x[1], x[2] = ref.q, ref.v, ref.a
        data.mid[:, act] = self.taylor @ x
        qm, vm, am = data.q_mid, data.v_mid, data.a_mid
        # 2.-3. the passive state at the midpoint, its acceleration from its zero-torque row; the first time
        # without a previous passive acceleration: estimated by a first evaluation
        qp, vp = data.q_passive, data.v_passive
        for _ in range(2 if data.first else 1):
            qm[p] = qp + h * vp + 0.5 * h * h * data.a_passive
            vm[p] = vp + h * data.a_passive
            tau = pin.rnea(model, pdata, qm, vm, am) + self.damping * vm
            m_p = pin.rnea(model_0, pdata_0, qm, self.rest, self.unit_passive)  # M[:, p]
            data.a_passive = ap = float(-tau[p] / m_p[p])
        data.first = False
        out.u[:] = (tau + m_p * ap)[act]
        out.q_ref[act] = ref.q
        out.v_ref[act] = ref.v
        out.q_ref[p] = qp
        out.v_ref[p] = vp
        # 4. the passive reference over the period, with the midpoint acceleration
        data.q_passive = qp + dt * (vp + 0.5 * dt * ap)
        data.v_passive = vp + dt * ap
        return Status.OK
