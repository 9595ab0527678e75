"""Tracking control of a planar arm with one passive joint (paper §3.4, §4.4, §4.5).

Pipeline of one control cycle (:class:`ControllerModel`): OTG → IK → inverse-dynamics feedforward → scheduled
LQR, ``U = U_d + K (x − x_d)`` with ``x = (q_active…, q_passive, q̇_active…, q̇_passive)``. Every per-cycle
component is on the contract of :mod:`comanip.cycle` (model, data, ``update(data, inp, out) -> Status``).
"""

from __future__ import annotations

from comanip.control.controller import BACKENDS, BackendUnavailable, Controller, ControllerModel, ControllerParams
from comanip.control.feedforward import Feedforward
from comanip.control.ik import (
    ArcIK,
    IKParams,
    PlanarIK2,
    RedundantIK,
    UnsupportedKinematics,
    make_ik,
)
from comanip.control.kinematics import PlanarChain, damped_pseudo_inverse
from comanip.control.linearize import (
    Controllability,
    Linearization,
    check_controllability,
    control_order,
    linearize,
    state_names,
)
from comanip.control.lqr import LQRDesignError, LQRResult, lqr
from comanip.control.schedule import GainSchedule, ScheduleSpec
from comanip.cycle import (
    CycleInput,
    CycleOutput,
    FeedforwardOutput,
    JointReference,
    Status,
    TaskInput,
    TaskReference,
)

__all__ = [
    "BACKENDS",
    "ArcIK",
    "BackendUnavailable",
    "Controllability",
    "Controller",
    "ControllerModel",
    "ControllerParams",
    "CycleInput",
    "CycleOutput",
    "Feedforward",
    "FeedforwardOutput",
    "GainSchedule",
    "IKParams",
    "JointReference",
    "LQRDesignError",
    "LQRResult",
    "Linearization",
    "PlanarChain",
    "PlanarIK2",
    "RedundantIK",
    "ScheduleSpec",
    "Status",
    "TaskInput",
    "TaskReference",
    "UnsupportedKinematics",
    "check_controllability",
    "control_order",
    "damped_pseudo_inverse",
    "linearize",
    "lqr",
    "make_ik",
    "state_names",
]
