"""Parameter sweeps and Monte-Carlo robustness studies (``pip install 'comanip[sweep]'``).

A sweep file (:mod:`comanip.sweep.spec`) names a base scenario and the values to vary: grid axes, random draws
with a seed, and a Monte-Carlo count. Importing this package does not import Dask.
"""

from __future__ import annotations

from comanip.sweep.spec import (
    GridAxis,
    PlotSpec,
    RandomDraw,
    Run,
    SweepError,
    SweepSpec,
    apply_values,
    load_sweep,
    parse_sweep,
)

__all__ = [
    "GridAxis",
    "PlotSpec",
    "RandomDraw",
    "Run",
    "SweepError",
    "SweepSpec",
    "apply_values",
    "load_sweep",
    "parse_sweep",
]
