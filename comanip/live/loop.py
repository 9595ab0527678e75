"""The real-time loop: one control period every ``dt`` of the wall clock, against a robot (:class:`RobotIO`).

This is the loop's specification, in Python; :class:`~comanip.live.native.NativeRealTimeLoop` runs the same
period compiled, on a thread that never takes the GIL (tests/test_realtime.py holds them equal).

Each period ``k`` has the deadline ``t0 + (k + skipped)·dt`` on a monotonic clock (:func:`time.perf_counter`):
the loop sleeps until ``spin`` (100 µs) before it and busy-waits the rest, then reads the robot, runs the
controller (``status = model.update(data, inp, out)``), records the row and writes the torques. Its simulated
time is ``k·dt``: it never drifts from the wall clock and never slows down.

- **Jitter** is how late a period starts after its deadline; a period is **missed** when its work ends after
  the next deadline. A late loop catches up (periods run back to back, each counted) while it is at most
  ``max_catchup`` behind; beyond that it **skips** the periods it lost (counted, with a warning event): the
  simulated time then lags the wall clock by the time skipped.
- **Watchdog**: a stall of more than ``watchdog`` seconds of wall clock (the loop did not run) stops the robot
  through the generator's fault stop: the next period's force sample is marked invalid (NaN), the generator
  latches a fault and falls to STOP within ε_f. Once stopped, the controller is restarted at its reference
  and takes the operator's force again.
- **Controller swap**: :meth:`RealTimeLoop.replace_controller` (called from another thread, where the new model
  is built and its data created) hands over a controller that the loop takes at the next STOP, never in
  motion; it restarts at the old reference's configuration.
- **Stop**: :meth:`RealTimeLoop.request_stop` (or the ``stop_requested`` callable, or the duration) ends the
  operator's push (the measured force is zero, and ``on_stop`` tells the robot's operator to let go) and the
  loop runs until the generator is at STOP (at most ε_f + 0.5 s), then returns its :class:`LoopStats`.

Per period nothing is allocated beyond Python's floats: the rows go into a preallocated block of ``flush_every``
seconds, handed to the log once full (:meth:`McapLogger.write_rows` with ``wait=False``: the log's own thread
formats and writes it) and reused; the viewer's snapshot (one row) is copied every ``publish_every`` periods
under a lock, for the server's thread (:mod:`comanip.live.server`) and :meth:`RealTimeLoop.snapshot`.
"""

from __future__ import annotations

import collections
import gc
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from comanip.cycle import Status
from comanip.exceptions import DivergenceError, InvalidParameter
from comanip.live.robot import RobotIO
from comanip.otg import events_of
from comanip.otg.events import Phase
from comanip.sim.recording import Event, Recording, otg_event

__all__ = ["LoopStats", "RealTimeLoop", "check_loop_arguments", "loop_stats"]

_log = logging.getLogger("comanip")

_BINS = 50_000  # the jitter histogram: 1 µs bins up to 50 ms, the last one for anything later
_STOP = int(Phase.STOP)
_STOP_MARGIN = 0.5  # [s] beyond ε_f that a stop may take before the loop ends anyway


@dataclass(frozen=True)
class LoopStats:
    """What a real-time run measured (times in seconds).

    Attributes:
        dt: the period; periods: periods run; sim_time: ``periods·dt``; wall_time: from the first deadline to
            the end.
        jitter_p50, jitter_p99, jitter_max: how late periods started after their deadlines (1 µs resolution;
            the maximum includes stalls, the quantiles count a stalled period as late as it ran after the skip).
        missed: periods whose work ended after the next deadline; skipped: periods dropped after stalls.
        controller_mean, controller_max: time of ``model.update``; work_mean: a period's whole work (read,
            controller, record, write).
        watchdog_stops: fault stops after a stall; swaps: controllers taken at a STOP; status: ``"completed"``,
            ``"diverged"``.
        log_overrun: rows lost because the log's side had not taken a block when the loop needed it again
            (the native loop; the Python loop hands its block over instead); backend: ``"python"``,
            ``"native"``.
    """

    dt: float
    periods: int
    sim_time: float
    wall_time: float
    jitter_p50: float
    jitter_p99: float
    jitter_max: float
    missed: int
    skipped: int
    controller_mean: float
    controller_max: float
    work_mean: float
    watchdog_stops: int
    swaps: int
    status: str = "completed"
    log_overrun: int = 0
    backend: str = "python"

    @property
    def real_time_ratio(self) -> float:
        """Simulated time over wall time (1 for a loop that keeps its rate)."""
        return self.sim_time / self.wall_time if self.wall_time > 0 else math.nan

    @property
    def missed_fraction(self) -> float:
        return self.missed / self.periods if self.periods else 0.0

    @property
    def controller_share(self) -> float:
        """The controller's mean time as a fraction of the period."""
        return self.controller_mean / self.dt

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "real_time_ratio": self.real_time_ratio, "missed_fraction": self.missed_fraction,
                "controller_share": self.controller_share}

    def table(self) -> str:
        us = 1e6
        return "\n".join([
            f"periods          {self.periods} at {1 / self.dt:g} Hz ({self.sim_time:.3f} s simulated in "
            f"{self.wall_time:.3f} s wall: ratio {self.real_time_ratio:.4f})",
            f"jitter           p50 {self.jitter_p50 * us:.0f} us, p99 {self.jitter_p99 * us:.0f} us, "
            f"max {self.jitter_max * us:.0f} us",
            f"missed           {self.missed} ({100 * self.missed_fraction:.3f} %), skipped {self.skipped}",
            f"controller       mean {self.controller_mean * us:.1f} us ({100 * self.controller_share:.2f} % of "
            f"the period), max {self.controller_max * us:.0f} us; whole period's work {self.work_mean * us:.1f} us",
            f"watchdog stops   {self.watchdog_stops}; controllers swapped at STOP {self.swaps}",
            f"loop             {self.backend}; rows lost to a log overrun {self.log_overrun}",
        ])


def histogram_quantile(hist: Any, p: float) -> float:
    """The ``p`` quantile [s] of a histogram of 1 µs bins (upper edges; the last bin holds anything later); 0
    when it is empty."""
    counts = np.cumsum(hist)
    if len(counts) == 0 or counts[-1] == 0:
        return 0.0
    return (int(np.searchsorted(counts, p * counts[-1])) + 1) * 1e-6


def wait_until(deadline: float, spin: float) -> None:
    """Sleep until ``spin`` [s] before ``deadline`` (a :func:`time.perf_counter` time), then busy-wait to it."""
    wait = deadline - time.perf_counter()
    if wait > spin:
        time.sleep(wait - spin)
    while time.perf_counter() < deadline:
        pass


def loop_stats(dt: float, periods: int, wall: float, hist: Any, jitter_max: float, controller_sum: float,
               work_sum: float, **counts: Any) -> LoopStats:
    """The :class:`LoopStats` of a run from its jitter histogram (1 µs bins) and sums; ``counts``: the other
    fields (missed, skipped, controller_max, watchdog_stops, swaps, status, ...)."""
    return LoopStats(dt=dt, periods=periods, sim_time=periods * dt, wall_time=max(wall, 0.0),
                     jitter_p50=histogram_quantile(hist, 0.5), jitter_p99=histogram_quantile(hist, 0.99),
                     jitter_max=jitter_max, controller_mean=controller_sum / max(periods, 1),
                     work_mean=work_sum / max(periods, 1), **counts)


def check_loop_arguments(controller: Any, robot: Any, publish_every: int, flush_every: float, watchdog: float,
                         max_catchup: float, spin: float) -> float:
    """Validate a loop's arguments (:class:`RealTimeLoop`'s); returns the period [s]."""
    dt = float(robot.dt)
    if abs(float(controller.dt) - dt) > 1e-12 * dt:
        raise InvalidParameter("controller", controller.dt, f"a controller of the robot's period {dt:g} s")
    for name, value in (("flush_every", flush_every), ("watchdog", watchdog), ("max_catchup", max_catchup)):
        if not (isinstance(value, int | float) and math.isfinite(value) and value >= dt):
            raise InvalidParameter(name, value, f"a time [s] of at least one period ({dt:g} s)")
    if not (isinstance(spin, int | float) and 0.0 <= spin < dt):
        raise InvalidParameter("spin", spin, f"a busy-wait [s] in [0, dt = {dt:g})")
    if not (isinstance(publish_every, int) and publish_every >= 1):
        raise InvalidParameter("publish_every", publish_every, "a number of periods >= 1")
    return dt


def skipped_event(t: float, late: float, lost: int, skipped: int) -> Event:
    """The event (and the warning) of a late period whose lost periods were skipped."""
    _log.warning("live loop %.1f ms late: %d periods skipped (%d in all)", late * 1e3, lost, skipped)
    return Event(t, "live.skipped", f"the loop was {late * 1e3:.1f} ms late: {lost} periods skipped", 3)


def watchdog_event(t: float, late: float) -> Event:
    return Event(t, "live.watchdog", f"the loop stalled {late * 1e3:.0f} ms: fault stop", 4)


def swap_event(t: float) -> Event:
    return Event(t, "live.parameters", "new parameters taken at STOP", 2)


def restart_event(t: float) -> Event:
    return Event(t, "live.restart", "stopped after the fault: the controller restarts", 2)


class LoopView:
    """What both loops (Python, native) show other threads: the viewer's snapshot row under
    :attr:`snapshot_lock` (with :attr:`display_seq` and the :attr:`published` event), the recent events,
    the statistics of the run."""

    def _init_view(self, dt: float, arm: Any) -> None:
        # the viewer's snapshot: one row, copied under the lock; `published` tells the server a new one is there
        self.snapshot_lock = threading.Lock()
        self.published = threading.Event()
        self.display = Recording(dt, 1, arm.joint_names, arm.active_names, count=1)
        self.display_seq = 0
        self.events: collections.deque[Event] = collections.deque(maxlen=1000)  # recent events, for the viewer
        self.stats: LoopStats | None = None

    def snapshot(self) -> dict[str, Any]:
        """The latest snapshot row (the viewer's) as plain numbers: t, q, v, handle_pos, handle_vel, force,
        ref_speed, phase (name), fault."""
        with self.snapshot_lock:
            d = self.display
            return {"t": float(d.t[0]), "q": d.q[0].tolist(), "v": d.v[0].tolist(),
                    "handle_pos": d.handle_pos[0].tolist(), "handle_vel": d.handle_vel[0].tolist(),
                    "force": d.force[0].tolist(), "ref_speed": float(d.ref_speed[0]),
                    "phase": Phase(int(d.phase[0])).name, "fault": bool(d.fault[0])}


class _Controller:
    """A controller model with its run's data and records (built off the loop's thread)."""

    __slots__ = ("cmd", "data", "inp", "model")

    def __init__(self, model: Any) -> None:
        self.model = model
        self.data = model.create_data()
        self.inp, self.cmd = model.create_input(self.data), model.create_output(self.data)


class RealTimeLoop(LoopView):
    """The fixed-rate loop of a controller against a robot (see the module documentation).

    Args:
        controller: a built controller model (:class:`~comanip.control.ControllerModel`, either backend),
            whose period is the robot's.
        robot: the robot (:class:`~comanip.live.robot.RobotIO`), at its initial configuration.
        logger: an open :class:`~comanip.log.McapLogger` to hand the rows to (None: no log).
        publish_every: periods between two snapshots for the viewer (≥ 1).
        flush_every: [s] the rows' block (handed to the log when full).
        watchdog: [s] a stall longer than this stops the robot (fault stop); max_catchup: [s] how far behind
            the loop runs periods back to back before it skips them; spin: [s] busy-wait before a deadline.
        event_sink: called with each :class:`Event` (OTG events, stalls, swaps) from the loop's thread
            (it must only queue it).
        on_stop: called once when the loop starts to stop (a simulated operator lets go of the handle).
    """

    def __init__(self, controller: Any, robot: RobotIO, *, logger: Any = None, publish_every: int = 20,
                 flush_every: float = 1.0, watchdog: float = 0.1, max_catchup: float = 0.02, spin: float = 1e-4,
                 event_sink: Callable[[Event], None] | None = None,
                 on_stop: Callable[[], None] | None = None) -> None:
        dt = check_loop_arguments(controller, robot, publish_every, flush_every, watchdog, max_catchup, spin)
        self.robot, self.dt, self.arm = robot, dt, robot.arm
        self.logger = logger
        self.publish_every, self.watchdog, self.max_catchup, self.spin = publish_every, watchdog, max_catchup, spin
        self.eps_f = float(controller.params.otg.eps_f)
        self._ctl = _Controller(controller)
        self._pending: _Controller | None = None
        self._stop = threading.Event()
        self._event_sink, self._on_stop = event_sink, on_stop
        arm = robot.arm
        rows = max(1, round(flush_every / dt))
        self.rec = Recording(dt, rows, arm.joint_names, arm.active_names)
        self._init_view(dt, arm)
        self.k = 0  # periods run

    @property
    def controller(self) -> Any:
        """The controller model running now."""
        return self._ctl.model

    @property
    def pending(self) -> Any:
        """The controller model waiting for the next STOP, or None."""
        p = self._pending
        return None if p is None else p.model

    # ------------------------------------------------------------------ from other threads
    def replace_controller(self, model: Any) -> None:
        """Run ``model`` from the next STOP on (its data is created here, in the caller's thread)."""
        if abs(float(model.dt) - self.dt) > 1e-12 * self.dt:
            raise InvalidParameter("controller", model.dt, f"a controller of the loop's period {self.dt:g} s")
        self._pending = _Controller(model)

    def request_stop(self) -> None:
        """End the run: the operator's force is ignored, the robot stops smoothly, then :meth:`run` returns."""
        self._stop.set()

    # ------------------------------------------------------------------ the loop
    def _event(self, ev: Event) -> None:
        self.rec.events.append(ev)
        self.events.append(ev)
        if self._event_sink is not None:
            self._event_sink(ev)

    def _hand_block(self) -> None:
        """The block's rows to the log (its thread writes them), then the block starts over."""
        rec = self.rec
        rec.fill_time(0, rec.count)
        if self.logger is not None and rec.count:
            self.logger.write_rows(rec, 0, rec.count, wait=False)
        rec.recycle()

    def run(self, duration: float | None = None, stop_requested: Callable[[], bool] | None = None) -> LoopStats:
        """Run until ``duration`` [s] of wall clock (None: until stopped), then stop smoothly; returns the
        statistics (also in :attr:`stats`)."""
        dt, robot, rec = self.dt, self.robot, self.rec
        reading = robot.create_reading()
        r_plant, r_forces = rec.plant_state, rec.forces
        applied = robot.applied_torque
        clock = time.perf_counter
        hist = [0] * _BINS
        last_bin = _BINS - 1
        jmax = csum = cmax = wsum = 0.0
        missed = skipped = watchdog_stops = swaps = 0
        spin, max_catchup, watchdog, publish_every = self.spin, self.max_catchup, self.watchdog, self.publish_every
        end_k = math.inf if duration is None else round(duration / dt)
        stop_by = math.inf  # the period by which a requested stop must have ended
        stopping = fault_next = False
        status = "completed"
        ctl = self._ctl
        d_pairs = [(getattr(self.display, a), getattr(rec, a)) for a in Recording.ARRAYS if a != "t"]
        # a full collection now, then the objects alive are frozen until the end: the collector's passes during
        # the run scan only what the run allocates, not every object of the interpreter (in a large process a
        # full pass holds the GIL for up to hundreds of milliseconds: as many periods lost)
        gc.collect()
        gc.freeze()
        t0 = clock() + 2 * dt  # the first deadline
        k = 0
        try:
            while True:
                if not stopping and (k >= end_k or self._stop.is_set()
                                     or (stop_requested is not None and stop_requested())):
                    stopping = True
                    stop_by = k + round((self.eps_f + _STOP_MARGIN) / dt)
                    if self._on_stop is not None:
                        self._on_stop()
                deadline = t0 + (k + skipped) * dt
                wait_until(deadline, spin)
                start = clock()
                late = start - deadline
                if late > jmax:  # the worst lateness, stalls included
                    jmax = late
                if late > max_catchup:  # a stall: drop the periods it took
                    lost = int(late / dt)
                    skipped += lost
                    deadline += lost * dt
                    self._event(skipped_event(k * dt, late, lost, skipped))
                    if late > watchdog:
                        fault_next = True
                        watchdog_stops += 1
                        self._event(watchdog_event(k * dt, late))
                    late -= lost * dt
                b = int(late * 1e6)  # after a stall: how late the period runs after the skip
                hist[b if b < last_bin else last_bin] += 1
                # one control period
                t = k * dt
                i = rec.count
                robot.read(reading)
                cin, cmd = ctl.inp, ctl.cmd
                cin.t, cin.fresh = t, reading.fresh
                cin.q[:] = reading.q
                cin.v[:] = reading.v
                if stopping:
                    reading.force[:] = 0.0
                if fault_next:  # the watchdog: an invalid sample makes the generator latch a fault and stop
                    cin.force[:] = math.nan
                    fault_next = False
                else:
                    cin.force[:] = reading.force
                c0 = clock()
                cstatus = ctl.model.update(ctl.data, cin, cmd)
                c1 = clock()
                task = cmd.task
                r_plant[i] = reading.state  # q, v, the handle's position and velocity
                rec.record_command(i, cmd)
                r_forces[i, :2] = reading.force
                r_forces[i, 2:] = cin.force
                rec.fresh[i] = reading.fresh
                if task.n_events:
                    for ev in events_of(task):
                        self._event(otg_event(ev))
                robot.write(cmd.tau)
                rec.tau[i] = applied
                rec.saturated[i] = robot.saturated or bool(cstatus & Status.SATURATED)
                rec.count = i + 1
                if k % publish_every == 0:
                    with self.snapshot_lock:
                        self.display.t[0] = t
                        for dst, src in d_pairs:
                            dst[0] = src[i]
                        self.display_seq += 1
                    self.published.set()
                k += 1
                self.k = k
                if rec.count == rec.rows:
                    self._hand_block()
                at_stop = task.phase == _STOP
                if at_stop and (self._pending is not None or task.fault):
                    # a new controller, or a restart after a fault stop: at the reference, never in motion
                    q_ref = cmd.q_ref.copy()
                    if self._pending is not None:
                        ctl, self._pending = self._pending, None
                        self._ctl = ctl
                        self.eps_f = float(ctl.model.params.otg.eps_f)
                        swaps += 1
                        self._event(swap_event(t))
                    else:
                        self._event(restart_event(t))
                    ctl.model.reset(ctl.data, q_ref)
                if stopping and (at_stop or k >= stop_by):
                    break
                end = clock()
                ctime = c1 - c0
                csum += ctime
                if ctime > cmax:
                    cmax = ctime
                wsum += end - start
                if end > deadline + dt:
                    missed += 1
        except DivergenceError as e:
            status = "diverged"
            self._event(Event(e.time, "divergence", str(e), 5))
            _log.error("%s", e)
        finally:
            gc.unfreeze()
        wall = clock() - t0
        self._hand_block()
        self.stats = loop_stats(dt, k, wall, hist, jmax, csum, wsum, missed=missed, skipped=skipped,
                                controller_max=cmax, watchdog_stops=watchdog_stops, swaps=swaps, status=status)
        return self.stats
