"""The run's metrics measured while a real-time loop runs, in bounded memory.

A real-time loop (:class:`~comanip.live.loop.RealTimeLoop`, :class:`~comanip.live.native.NativeRealTimeLoop`)
hands its blocks of rows to whatever it takes as its ``logger``. :class:`MeasuredRows` takes them, passes them on
to the MCAP log (if there is one) and measures them with :class:`~comanip.sim.metrics.MetricsAccumulator` (the
metrics of ``comanip simulate``) in a thread of its own: measuring a block of 250 rows takes about a third of a
millisecond, which the loop's thread must not spend, and a block is dropped once measured, so that a run of any
length keeps at most ``depth`` blocks of rows.
"""

from __future__ import annotations

from typing import Any

from comanip.log.background import WriterThread
from comanip.model import PlanarArm
from comanip.sim.metrics import Metrics, MetricsAccumulator

__all__ = ["MeasuredRows"]

# the planned rows of an open-ended run: the metrics' samples at their longest spacing (0.1 s and 40 ms)
_OPEN_ENDED = 2**62


class MeasuredRows:
    """A loop's ``logger``: every block of rows goes to ``logger`` (an open McapLogger, or None) and is measured.

    Args:
        logger: the run's log, or None (it can be set later, before the loop runs).
        arm: the controller's arm. v0: the OTG's cruise speed [m/s].
        rows: the run's planned number of rows (it sets the metrics' sampling, as for ``simulate``), or None for
            an open-ended run.
        depth: how many blocks may wait for the measurement (a hand-over waits while they do).
    """

    def __init__(self, logger: Any, arm: PlanarArm, *, v0: float, rows: int | None, depth: int = 4) -> None:
        self.logger = logger
        planned = _OPEN_ENDED if rows is None else max(int(rows), 2)
        self._accumulator = MetricsAccumulator(arm, v0=v0, rows=planned)
        self._thread = WriterThread(self._measure, depth=depth, name="comanip-metrics")

    def _measure(self, block: Any) -> None:
        self._accumulator.add_recording(block, 0, block.count)

    def write_rows(self, rec: Any, start: int, stop: int, *, wait: bool = True) -> None:
        """Measure rows ``[start, stop)`` of ``rec`` (a copy, in the measuring thread) and hand them to the log."""
        if stop > start:
            self._thread.put(rec.copy_rows(start, stop, []))
        if self.logger is not None:
            self.logger.write_rows(rec, start, stop, wait=wait)
        if wait:
            self._thread.wait()

    def close(self) -> None:
        """End the measuring thread once it has measured what it was given (a second call does nothing)."""
        self._thread.close()

    def metrics(self) -> Metrics | None:
        """The metrics of every row handed over (None below two rows); ends the measuring thread first, and
        raises the error that stopped the measurement, if any."""
        self.close()
        self._thread.check()
        if self._accumulator.count < 2:
            return None
        return self._accumulator.result()
