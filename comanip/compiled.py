"""comanip's compiled per-period code (``comanip._native``, built from ``comanip/native/`` at install).

It holds the per-cycle code's compiled backend, bound with nanobind (the bindings hold no logic):

- the control cycle (trajectory generator, IK, feedforward, gain schedule, LQR feedback, Jᵀ F, saturation,
  workspace guard): :class:`comanip.control.native_backend.NativeController`, the ``native`` backend of
  :class:`comanip.control.ControllerModel`, and the trajectory generator alone, :mod:`comanip.otg.native`;
- the nonlinear plant's control period (RK4 on Pinocchio's C++ ABA): :class:`comanip.sim.plant.NonlinearPlant`;
- the MCAP log's message texts (``format_rows``: printf's ``%.Ng`` by ``std::to_chars``):
  :class:`comanip.log.McapLogger`.

The controller and the plant rebuild the arm's Pinocchio model in C++ from the Python model's joints, placements and
inertias (comanip loads revolute joints only; a joint about -x, -y or -z, which Pinocchio's URDF parser makes
a general-axis joint, becomes the +x, +y or +z joint turned half a turn: the same joint-space dynamics, faster),
against the headers of the same PyPI Pinocchio, and call the
algorithms precompiled in its ``libpinocchio_default.so``. A module built against another Pinocchio version
than the one installed is not used (a warning says how to rebuild it). Without a
compiler at install (``SKBUILD_WHEEL_CMAKE=false pip install .``) the module is absent,
:data:`NATIVE_AVAILABLE` is False and each falls back to its Python backend (the specification): the same results
(to round-off for the dynamics and the control cycle, byte for byte for the log), slower.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pinocchio as pin  # first: it loads libpinocchio_default.so, whose algorithms _native calls

from comanip.exceptions import ComanipWarning

_REINSTALL = "reinstall comanip from its source folder to rebuild it (pip install --force-reinstall --no-deps .)"

try:
    from comanip import _native
except ModuleNotFoundError:  # pragma: no cover - installed without a compiler (SKBUILD_WHEEL_CMAKE=false)
    _native = None
except ImportError as exc:  # pragma: no cover - built, but does not load here
    warnings.warn(f"comanip's compiled module does not load ({exc}): the Python fallback runs (same results, "
                  f"slower); {_REINSTALL}", ComanipWarning, stacklevel=2)
    _native = None
if _native is not None and _native.pinocchio_version != pin.__version__:  # pragma: no cover
    warnings.warn(f"comanip's compiled module was built against Pinocchio {_native.pinocchio_version} but "
                  f"Pinocchio {pin.__version__} is installed: the Python fallback runs (same results, slower); "
                  f"{_REINSTALL}", ComanipWarning, stacklevel=2)
    _native = None

__all__ = ["NATIVE_AVAILABLE", "arm_model", "native_module"]

NATIVE_AVAILABLE = _native is not None
_JOINT_CODES = {"RX": 0, "RY": 1, "RZ": 2, "RevoluteUnaligned": 3}  # as comanip/native/plant.cpp numbers them


def native_module() -> Any:
    """The compiled module, or None when comanip was installed without it."""
    return _native


def arm_model(model: Any) -> Any:
    """The compiled copy of a Pinocchio model (``pinocchio.Model`` of revolute joints), for ``_native``."""
    joints = range(1, model.njoints)
    kinds, axes = [], np.zeros((model.njoints - 1, 3))
    for j in joints:
        short = model.joints[j].shortname().removeprefix("JointModel")
        if short not in _JOINT_CODES:  # PlanarArm admits these four kinds only
            raise ValueError(f"joint {model.names[j]!r} is a {short} joint; the compiled model takes revolute joints")
        kinds.append(_JOINT_CODES[short])
        if short == "RevoluteUnaligned":
            axes[j - 1] = model.joints[j].extract().axis
    return _native.ArmModel(
        parents=[int(model.parents[j]) for j in joints],
        kinds=kinds,
        axes=axes,
        placements=[model.jointPlacements[j].homogeneous for j in joints],
        masses=np.array([model.inertias[j].mass for j in joints]),
        levers=np.array([model.inertias[j].lever for j in joints]).reshape(-1, 3),
        rotational_inertias=[model.inertias[j].inertia for j in joints],
        armature=np.asarray(model.armature, dtype=float),
        gravity=np.asarray(model.gravity.linear, dtype=float),
    )
