"""The arm's model: a planar arm with one passive joint on Pinocchio (:class:`PlanarArm`), its value types
(:mod:`comanip.model.plane`), how a URDF becomes one and what is refused (:mod:`comanip.model.urdf`,
:mod:`comanip.model.checks`), and the planar test chains (:mod:`comanip.model.chains`)."""

from __future__ import annotations

from comanip.model.arm import PlanarArm
from comanip.model.plane import DEFAULT_RANGE, MAX_RANGE_WIDTH, Equilibrium, Plane, as_vector, usable_range

__all__ = ["DEFAULT_RANGE", "MAX_RANGE_WIDTH", "Equilibrium", "PlanarArm", "Plane", "as_vector", "usable_range"]
