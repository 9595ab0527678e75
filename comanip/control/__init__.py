"""Tracking control of a planar arm with one passive joint (paper §3.4, §4.4, §4.5).

Pipeline of one control cycle (:class:`Controller`): OTG → IK → inverse-dynamics feedforward → scheduled LQR,
``U = U_d + K (x − x_d)`` with ``x = (q_active…, q_passive, q̇_active…, q̇_passive)``.
"""

from __future__ import annotations

from comanip.control.controller import Controller, ControllerOutput, ControllerParams
from comanip.control.feedforward import Feedforward
from comanip.control.ik import (
    ArcIK,
    IKParams,
    PlanarChain,
    PlanarIK2,
    RedundantIK,
    UnsupportedKinematics,
    make_ik,
)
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

__all__ = [
    "ArcIK",
    "Controllability",
    "Controller",
    "ControllerOutput",
    "ControllerParams",
    "Feedforward",
    "GainSchedule",
    "IKParams",
    "LQRDesignError",
    "LQRResult",
    "Linearization",
    "PlanarChain",
    "PlanarIK2",
    "RedundantIK",
    "ScheduleSpec",
    "UnsupportedKinematics",
    "check_controllability",
    "control_order",
    "linearize",
    "lqr",
    "make_ik",
    "state_names",
]
