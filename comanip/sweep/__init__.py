"""Parameter sweeps and Monte-Carlo robustness studies, on Dask (``pip install 'comanip[sweep]'``).

A sweep file (:mod:`comanip.sweep.spec`) names a base scenario and the values to vary: grid axes, random draws
with a seed, and a Monte-Carlo count. :func:`run_sweep` runs it serially, on a local Dask cluster (one process
per core) or on any Dask scheduler, with the same rows in every mode; each run within a wall-clock limit, in a
child process that is killed past it (:mod:`comanip.sweep.child`); results go to a journal as runs end and to
one Parquet table (:mod:`comanip.sweep.results`). Importing this package does not import Dask.
"""

from __future__ import annotations

from comanip.sweep.parse import load_sweep, parse_sweep
from comanip.sweep.results import plot_results, read_results, summary_table
from comanip.sweep.runner import SweepInterrupted, SweepResult, run_one, run_sweep
from comanip.sweep.spec import (
    GridAxis,
    PlotSpec,
    RandomDraw,
    Run,
    SweepError,
    SweepSpec,
    apply_values,
    default_run_timeout,
)

__all__ = [
    "GridAxis",
    "PlotSpec",
    "RandomDraw",
    "Run",
    "SweepError",
    "SweepInterrupted",
    "SweepResult",
    "SweepSpec",
    "apply_values",
    "default_run_timeout",
    "load_sweep",
    "parse_sweep",
    "plot_results",
    "read_results",
    "run_one",
    "run_sweep",
    "summary_table",
]
