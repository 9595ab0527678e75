"""One run of a sweep in this process: the base scenario with the run's values, simulated, as a journal record.

:func:`run_here` is what :func:`comanip.sweep.runner.run_one` runs without a time limit, and what a sweep's child
process (:mod:`comanip.sweep.child`) runs for each request.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
import warnings
from collections.abc import Iterator
from typing import Any

import comanip
from comanip.exceptions import ComanipError
from comanip.scenario import Scenario
from comanip.sweep.spec import apply_values

__all__ = ["new_record", "run_here"]

_log = logging.getLogger("comanip")


class _ThisThread(logging.Filter):
    """Drops the log records of one thread (a run's own divergence message: its record says it already)."""

    def __init__(self) -> None:
        super().__init__()
        self.ident = threading.get_ident()

    def filter(self, record: logging.LogRecord) -> bool:
        return record.thread != self.ident


@contextlib.contextmanager
def _quiet_run(limit_threads: bool) -> Iterator[list[str]]:
    """The run's warnings collected, its log records kept off the console, and with ``limit_threads`` the
    process's BLAS and OpenMP pools held to one thread for the run."""
    from threadpoolctl import threadpool_limits

    flt = _ThisThread()
    _log.addFilter(flt)
    try:
        limits = threadpool_limits(limits=1) if limit_threads else contextlib.nullcontext()
        with limits, warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            messages: list[str] = []
            yield messages
            messages.extend(dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught))
    finally:
        _log.removeFilter(flt)


def _flat_metrics(result: Any) -> dict[str, float | None]:
    """The run's metrics with each per-joint list as one column per joint: ``tracking_rms_rad[phi]``."""
    if result.metrics is None:
        return {}
    arm = result.arm
    names = {len(arm.joint_names): list(arm.joint_names), len(arm.active_names): list(arm.active_names)}
    out: dict[str, float | None] = {}
    for key, value in result.metrics.to_dict().items():
        if isinstance(value, list):
            labels = names.get(len(value), [str(i) for i in range(len(value))])
            for label, v in zip(labels, value):
                out[f"{key}[{label}]"] = v
        else:
            out[key] = value
    return out


def new_record(run_id: str, params: dict[str, Any]) -> dict[str, Any]:
    """A run's journal record before it ran (status ``failed`` until it ends otherwise)."""
    return {"run_id": run_id, "params": params, "status": "failed", "error": None, "warnings": None,
            "wall_time_s": None, "real_time_factor": None, "metrics": None, "version": comanip.__version__}


def run_here(base: Scenario, params: dict[str, Any], run_id: str = "", *,
             limit_threads: bool = True) -> dict[str, Any]:
    """Run the base scenario with ``params`` set, in this process and thread; never raises (but on
    KeyboardInterrupt). Returns the journal record (see :func:`comanip.sweep.runner.run_one`).

    ``limit_threads``: hold BLAS and OpenMP to one thread during the run (the simulation's small matrices run
    slower on more, and a sweep's processes already use every core). False where the process was started with
    one thread per pool already (a sweep's child process: :mod:`comanip.sweep.child`), which saves inspecting
    the loaded libraries on every run.
    """
    from comanip.sim.simulate import simulate

    t0 = time.perf_counter()
    record = new_record(run_id, params)
    with _quiet_run(limit_threads) as messages:
        try:
            scenario = apply_values(base, params)
            result = simulate(scenario, progress=False, keep_recording=False)  # metrics online, no rows kept
            record["status"], record["error"] = result.status, result.error
            rtf = result.real_time_factor
            record["real_time_factor"] = rtf if math.isfinite(rtf) else None
            record["metrics"] = _flat_metrics(result)
        except ComanipError as e:
            record["error"] = str(e)
        except Exception as e:  # a bug: still one failed row, not the end of the sweep
            record["error"] = f"{type(e).__name__}: {e}"
    record["warnings"] = "\n".join(messages) or None
    record["wall_time_s"] = time.perf_counter() - t0
    return record
