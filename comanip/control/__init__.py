"""Tracking control of a planar arm with one passive joint (paper §3.4, §4.4, §4.5).

Pipeline of one control cycle (:class:`Controller`): OTG → IK → inverse-dynamics feedforward → scheduled LQR,
``U = U_d + K (x − x_d)`` with ``x = (q_active…, q_passive, q̇_active…, q̇_passive)``.
"""

from __future__ import annotations

import importlib
from typing import Any

# The names load on first use, so that importing one module of the package (the per-cycle contract
# comanip.control.cycle, which the trajectory generator imports) does not import the whole controller,
# and Pinocchio with it.
_LAZY = {
    "Controller": "comanip.control.controller",
    "ControllerOutput": "comanip.control.controller",
    "ControllerParams": "comanip.control.controller",
    "Feedforward": "comanip.control.feedforward",
    "ArcIK": "comanip.control.ik",
    "IKParams": "comanip.control.ik",
    "PlanarChain": "comanip.control.ik",
    "PlanarIK2": "comanip.control.ik",
    "RedundantIK": "comanip.control.ik",
    "UnsupportedKinematics": "comanip.control.ik",
    "make_ik": "comanip.control.ik",
    "Controllability": "comanip.control.linearize",
    "Linearization": "comanip.control.linearize",
    "check_controllability": "comanip.control.linearize",
    "control_order": "comanip.control.linearize",
    "linearize": "comanip.control.linearize",
    "state_names": "comanip.control.linearize",
    "LQRDesignError": "comanip.control.lqr",
    "LQRResult": "comanip.control.lqr",
    "lqr": "comanip.control.lqr",
    "GainSchedule": "comanip.control.schedule",
    "ScheduleSpec": "comanip.control.schedule",
}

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


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'comanip.control' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
