"""comanip: human-robot co-manipulation of heavy, swinging loads.

An event-controlled online trajectory generator turns the operator's force into
a smooth, bounded reference for the interaction point; an inverse-dynamics
feedforward and a scheduled LQR make a planar arm with one passive (load) joint
track it. Dynamics come from Pinocchio.

The main objects are importable from here; they load on first use, so that
``import comanip`` (and ``comanip --version``) stays quick::

    from comanip import PlanarArm, Controller, ControllerParams, OTGParams, load_scenario, simulate
"""

from __future__ import annotations

import importlib
from typing import Any, TypeVar

from comanip.exceptions import ComanipError

__version__ = "0.1.0"

_LAZY = {
    "PlanarArm": "comanip.model",
    "OTG1D": "comanip.otg",
    "OTG2D": "comanip.otg",
    "OTGParams": "comanip.otg",
    "Thresholds": "comanip.otg",
    "Controller": "comanip.control.controller",
    "ControllerParams": "comanip.control.controller",
    "Scenario": "comanip.scenario",
    "load_scenario": "comanip.scenario",
    "paper_scenario_path": "comanip.scenario",
    "simulate": "comanip.sim.simulate",
    "default_scenario": "comanip.scenario.defaults",
}

__all__ = ["ComanipError", "__version__", *sorted(_LAZY)]

_T = TypeVar("_T")


def _copy_slots(obj: _T) -> _T:
    """An independent copy of the slotted ``obj``: a new object of its type whose slots (those of every class of
    its MRO) hold ``obj``'s values, each one copied when it has a ``copy()`` (arrays, lists, records, profiles),
    so that an update of one leaves the other as it is."""
    c = object.__new__(type(obj))
    for cls in type(obj).__mro__:
        for name in getattr(cls, "__slots__", ()):
            value = getattr(obj, name)
            object.__setattr__(c, name, value.copy() if hasattr(value, "copy") else value)
    return c


def _lazy_attributes(package: str, table: dict[str, str], namespace: dict[str, Any]):
    """The module ``__getattr__`` and ``__dir__`` of a package whose names in ``table`` (name → module) load
    on first use; a loaded name is kept in ``namespace`` (the package's ``globals()``)."""

    def __getattr__(name: str) -> Any:
        module = table.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(table))

    return __getattr__, __dir__


__getattr__, __dir__ = _lazy_attributes(__name__, _LAZY, globals())
