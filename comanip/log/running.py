"""The running metrics of a log (``/comanip/metrics``, ``running: true``): the run's metrics over the rows written
so far, summed as :mod:`comanip.sim.metrics` sums them, at a fixed rate of simulated time."""

from __future__ import annotations

from typing import Any

import numpy as np

from comanip.log.texts import finite_numbers, json_text
from comanip.sim.metrics import RowTotals
from comanip.sim.recording import Recording

__all__ = ["RunningMetrics", "slot_starts"]


def slot_starts(t: np.ndarray, rate: float, last: int | None) -> tuple[np.ndarray, int]:
    """Which rows of the times ``t`` [s] are the first of a ``1/rate`` slot of simulated time (``last``: the slot
    of the row before ``t[0]``, None when there is none), and the slot of the last row."""
    slot = np.floor(t * rate + 1e-6).astype(np.int64)
    prev = np.empty_like(slot)
    prev[0] = last if last is not None else slot[0] - 1
    prev[1:] = slot[:-1]
    return slot != prev, int(slot[-1])


class RunningMetrics:
    """The running totals of one log and its metrics messages.

    Args:
        n, n_active: the arm's joints and active joints.
        rate: messages per second of simulated time [Hz].

    Attributes:
        totals: the sums over the rows so far (:class:`~comanip.sim.metrics.RowTotals`).
        events_written: the events written before the last segment's end.
    """

    def __init__(self, n: int, n_active: int, rate: float) -> None:
        self.rate = float(rate)
        self.totals = RowTotals(n, n_active)
        self.events_written = 0
        self._t0: float | None = None
        self._last_slot: int | None = None

    def segment(self, rec: Recording, a: int, b: int, err: np.ndarray, hv: np.ndarray, f: np.ndarray,
                finite: np.ndarray, events: dict[int, list[Any]]) -> dict[int, bytes]:
        """Add rows ``[a, b)`` to the running totals (:class:`~comanip.sim.metrics.RowTotals`, as the run's
        metrics sum them); return the ``/comanip/metrics`` messages of this segment by row (the first row of
        each ``1/metrics_rate`` slot of simulated time), each over the rows up to and including its own. Rows
        with a non-finite number are left out of the sums and maxima (not of the saturated time)."""
        tot, dt = self.totals, rec.dt
        t = rec.t[a:b]
        if self._t0 is None:
            self._t0 = float(t[0])
        speed = np.hypot(hv[:, 0], hv[:, 1])
        power = np.einsum("ij,ij->i", f, hv)
        tau, sat = rec.tau[a:b], rec.saturated[a:b]

        def feed(lo: int, hi: int) -> None:
            ok = finite[lo:hi]
            tot.add(err[lo:hi][ok], speed[lo:hi][ok], tau[lo:hi][ok], power[lo:hi][ok], np.count_nonzero(sat[lo:hi]))

        starts, self._last_slot = slot_starts(t, self.rate, self._last_slot)
        keys = sorted(events)
        counts = np.cumsum([len(events[k]) for k in keys]) if keys else np.zeros(0, dtype=np.int64)
        out: dict[int, bytes] = {}
        done = 0
        for i in np.flatnonzero(starts).tolist():
            feed(done, i + 1)
            done = i + 1
            j = int(np.searchsorted(keys, i, side="right"))  # this segment's events before row i + 1
            msg = {
                "running": True, "t": float(t[i]), "duration_s": float(t[i]) - self._t0 + dt,
                "tracking_rms_rad": list(tot.tracking_rms(max(tot.rows, 1))), "tracking_max_rad": tot.err_max.tolist(),
                "peak_speed": tot.speed_max, "peak_torque": tot.torque_max.tolist(),
                "saturation_time_s": tot.saturated * dt, "operator_work": tot.power.value * dt,
                "events": self.events_written + (int(counts[j - 1]) if j else 0),
            }
            out[i] = json_text(finite_numbers(msg)).encode()
        feed(done, len(t))
        self.events_written += int(counts[-1]) if keys else 0
        return out
