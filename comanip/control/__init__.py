"""Tracking control of a planar arm with one passive joint (paper §3.4, §4.4, §4.5)."""

from __future__ import annotations

from comanip.control.linearize import (
    Controllability,
    Linearization,
    check_controllability,
    control_order,
    linearize,
    state_names,
)
from comanip.control.lqr import LQRDesignError, LQRResult, lqr

__all__ = [
    "Controllability",
    "LQRDesignError",
    "LQRResult",
    "Linearization",
    "check_controllability",
    "control_order",
    "linearize",
    "lqr",
    "state_names",
]
