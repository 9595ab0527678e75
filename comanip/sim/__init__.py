"""Closed-loop co-manipulation simulation: plants, sensor, operators, metrics."""

from comanip.sim.plant import DivergenceLimits, LinearPlant, NonlinearPlant, PlantModel

__all__ = ["DivergenceLimits", "LinearPlant", "NonlinearPlant", "PlantModel"]
