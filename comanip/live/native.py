"""The live loop compiled (``comanip/native/realtime.cpp``): :class:`NativeRealTimeLoop`.

The same period as :class:`~comanip.live.loop.RealTimeLoop` (the specification), run by a C++ thread that never
takes the GIL: the native controller's ``update`` called directly, the simulated robot's compiled plant behind a
C++ robot port, pacing on ``CLOCK_MONOTONIC`` (sleep until ``spin`` before the deadline, busy-wait the rest).
The thread that calls :meth:`NativeRealTimeLoop.run` only drains what the C++ thread hands over, every
``drain_every`` seconds: the full blocks of rows (to the log, :meth:`McapLogger.write_rows` with ``wait=False``),
the events (to :attr:`events`, the block's events and ``event_sink``) and the viewer's snapshot row (to
:attr:`display`, under :attr:`snapshot_lock`). The operator's accepted samples reach the C++ side through a
force mailbox (:class:`~comanip.live.operator.OperatorInput`'s ``forward``), stamped with its monotonic clock
and zero once older than the operator's timeout.

**Spin and priority.** On a virtual CPU the wake-up from a sleep has a long tail (hundreds of µs at the 99th
percentile), and a thread that busy-waits under the default scheduler is preempted for whole time slices by
the machine's other work (stalls of tens of ms on a loaded machine). So the loop thread asks for ``SCHED_FIFO``
(priority 10: it preempts ordinary threads at once) and busy-waits the last 0.6 ms of each 1 ms period: that
meets a p99 jitter of 200 µs on an idle machine and stays near it on a loaded one, for 60 % of one core while it
runs (a thread that never sleeps would be throttled by the kernel's real-time limit). Without the privilege
(``CAP_SYS_NICE``) the thread keeps the default scheduler (logged; ``LoopStats`` still reports the timing); there,
``spin=9e-4`` is what meets the target on an idle machine. ``benchmarks/live_loop.py --spin --priority`` measures
both.

**CPU latency.** An idle virtual CPU halts, and the host takes its time to run it again: the longest wake-ups
of the loop thread come from there. While the loop runs it holds a request for zero exit latency on
``/dev/cpu_dma_latency`` (the kernel's PM QoS interface, what ``cyclictest`` does), which keeps the CPUs out of
their idle states; the request ends when the file is closed. Without the permission to open it (root, or a udev
rule for the lab's user) the loop runs without it (logged); ``cpu_latency=False`` leaves the CPUs alone.
"""

from __future__ import annotations

import contextlib
import logging
import os
import struct
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from comanip.compiled import native_module
from comanip.cycle import EVENT_DTYPE, TaskReference
from comanip.exceptions import DivergenceError, InvalidParameter
from comanip.live.loop import (
    _STOP_MARGIN,
    LoopStats,
    LoopView,
    check_loop_arguments,
    loop_stats,
    restart_event,
    skipped_event,
    swap_event,
    watchdog_event,
)
from comanip.live.robot import SimulatedRobot
from comanip.otg import events_of
from comanip.sim.recording import Event, Recording, otg_event

__all__ = ["DEFAULT_PRIORITY", "DEFAULT_SPIN", "NativeRealTimeLoop"]

_log = logging.getLogger("comanip")

DEFAULT_SPIN = 6e-4  # [s] busy-wait before each deadline (see the module documentation)
DEFAULT_PRIORITY = 10  # the loop thread's SCHED_FIFO priority (see the module documentation)
_EV_OTG, _EV_SKIPPED, _EV_WATCHDOG, _EV_SWAP, _EV_RESTART = range(5)  # comanip::LoopEventCode
_LOOP_EVENT = np.dtype([("otg", EVENT_DTYPE), ("code", "<i4"), ("count", "<i4"), ("t", "<f8"), ("value", "<f8")])


_CPU_LATENCY = "/dev/cpu_dma_latency"


@contextlib.contextmanager
def cpu_latency_request(path: str = _CPU_LATENCY) -> Any:
    """Hold a request for zero CPU exit latency (PM QoS) while the block runs; yields whether it was granted."""
    try:
        fd = os.open(path, os.O_WRONLY)
    except OSError as e:
        _log.info("live loop: no CPU latency request (%s: %s): idle CPUs may wake up late", path, e.strerror or e)
        yield False
        return
    try:
        os.write(fd, struct.pack("=i", 0))  # [µs] the largest exit latency allowed
        yield True
    finally:
        os.close(fd)


class NativeRealTimeLoop(LoopView):
    """:class:`~comanip.live.loop.RealTimeLoop` compiled (the same arguments, and the same public surface).

    Args:
        controller: a native controller model (``backend == "native"``) of the robot's period.
        robot: the simulated robot, on the compiled plant (its operator's samples are forwarded to the loop), or
            a robot with a compiled port of its own (``robot.port``: :class:`comanip.link.native.NativeUdpRobot`).
        port: the native robot port to drive (``comanip._native.RobotPort``; default: ``robot.port``, else a
            simulated port of the robot's compiled plant, pushed through ``mailbox``); mailbox: the operator's
            force mailbox (``comanip._native.ForceMailbox``; default: a new one with the operator's timeout).
        blocks: how many blocks of ``flush_every`` seconds the C++ thread fills before it needs the first
            again (a block not taken by then: its rows are lost, counted in ``LoopStats.log_overrun``).
        drain_every: [s] between two drains of the calling thread.
        priority: the loop thread's scheduling: 1..99 ``SCHED_FIFO`` at that priority, -20..-1 a nice value,
            0 unchanged (refused by the system: unchanged, logged).
        cpu_latency: hold a zero CPU-latency request while the loop runs (see the module documentation).
        The other arguments are :class:`~comanip.live.loop.RealTimeLoop`'s.
    """

    def __init__(self, controller: Any, robot: SimulatedRobot | Any, *, logger: Any = None, publish_every: int = 20,
                 flush_every: float = 1.0, watchdog: float = 0.1, max_catchup: float = 0.02,
                 spin: float = DEFAULT_SPIN, event_sink: Callable[[Event], None] | None = None,
                 on_stop: Callable[[], None] | None = None, port: Any = None, mailbox: Any = None,
                 blocks: int = 4, drain_every: float = 0.005, priority: int = DEFAULT_PRIORITY,
                 cpu_latency: bool = True) -> None:
        dt = check_loop_arguments(controller, robot, publish_every, flush_every, watchdog, max_catchup, spin)
        nat = native_module()
        if nat is None or getattr(controller, "backend", None) != "native":
            raise InvalidParameter("controller", getattr(controller, "backend", controller),
                                   "a native controller (backend = \"native\") for the native loop; use the "
                                   "Python loop (--backend python) otherwise")
        if port is None:
            port = getattr(robot, "port", None)
        operator = getattr(robot, "operator", None)
        if port is None and (operator is None or getattr(robot.plant, "compiled", None) is None):
            raise InvalidParameter("robot", robot, "a simulated robot on the compiled plant for the native loop, "
                                   "or a robot with a compiled port")
        if not (isinstance(blocks, int) and blocks >= 2):
            raise InvalidParameter("blocks", blocks, "a number of blocks >= 2")
        self.robot, self.dt, self.arm = robot, dt, robot.arm
        self.logger = logger
        self.publish_every, self.watchdog, self.max_catchup, self.spin = publish_every, watchdog, max_catchup, spin
        self.drain_every = float(drain_every)
        self.cpu_latency = bool(cpu_latency)
        self._event_sink, self._on_stop = event_sink, on_stop
        self.mailbox = None
        if operator is not None:
            self.mailbox = mailbox if mailbox is not None else nat.ForceMailbox(operator.timeout)
            operator.forward = self.mailbox
        self.port = port if port is not None else nat.SimulatedPort(robot.plant.compiled, self.mailbox)
        # the controller's arm's handle, for the reset at a restart (the plant's arm may be another)
        from comanip.sim.plant import PlantModel

        self._kinematics = PlantModel.build(controller.arm, dt, backend="native").compiled_plant()
        self._model = controller
        self._data = controller.create_data()
        self._pending: list[Any] = []  # controllers handed over (kept alive while the C++ side may use them)
        self._pending_lock = threading.Lock()
        s = nat.LoopSettings()
        s.dt, s.spin, s.watchdog, s.max_catchup = dt, float(spin), float(watchdog), float(max_catchup)
        s.eps_f, s.stop_margin, s.publish_every = float(controller.params.otg.eps_f), _STOP_MARGIN, publish_every
        if not (isinstance(priority, int) and -20 <= priority <= 99):
            raise InvalidParameter("priority", priority, "0 (unchanged), a nice value -20..-1, or a SCHED_FIFO "
                                   "priority 1..99")
        s.priority = self.priority = priority
        rows = max(1, round(flush_every / dt))
        self._nat = nat.RealTimeLoop(self._data.native, self.port, self._kinematics, s, blocks, rows, 1024)
        arm = robot.arm
        self.blocks = [Recording(dt, rows, arm.joint_names, arm.active_names) for _ in range(blocks)]
        for b, block in enumerate(self.blocks):
            self._nat.bind_block(b, block)
        self.rec = self.blocks[0]  # the block last handed to the log
        self._init_view(dt, arm)
        self._nat.bind_display(self.display)
        if nat.LOOP_EVENT_SIZE != _LOOP_EVENT.itemsize:
            raise RuntimeError("comanip's compiled module does not match comanip/live/native.py: reinstall it")
        self._ev_buf = np.zeros(256 * _LOOP_EVENT.itemsize, dtype=np.uint8)
        self._ev_view = self._ev_buf.view(_LOOP_EVENT)
        self._task = TaskReference(controller.dim)  # holds one event for events_of
        self._block_events: list[Event] = []  # events drained, not yet handed with a block
        self._events_shipped = 0
        self._seen_seq = 0
        self._skipped = 0

    @property
    def controller(self) -> Any:
        """The controller model running now."""
        return self._model

    @property
    def pending(self) -> Any:
        """The controller model waiting for the next STOP, or None."""
        with self._pending_lock:
            return self._pending[-1][0] if self._pending and self._nat.pending else None

    @property
    def k(self) -> int:
        """Periods run so far."""
        return int(self._nat.periods)

    # ------------------------------------------------------------------ from other threads
    def replace_controller(self, model: Any) -> None:
        """Run ``model`` (a native controller) from the next STOP on (its data is created here)."""
        if abs(float(model.dt) - self.dt) > 1e-12 * self.dt or getattr(model, "backend", None) != "native":
            raise InvalidParameter("controller", model, f"a native controller of the loop's period {self.dt:g} s")
        data = model.create_data()
        with self._pending_lock:
            self._pending.append((model, data))
            if self._nat.replace_controller(data.native, float(model.params.otg.eps_f)):
                del self._pending[-2]  # the one it replaced was never taken

    def request_stop(self) -> None:
        """End the run: the operator's force is ignored, the robot stops smoothly, then :meth:`run` returns."""
        self._nat.request_stop()

    # ------------------------------------------------------------------ the calling thread: drains
    def _event(self, ev: Event) -> None:
        self._block_events.append(ev)
        self.events.append(ev)
        if self._event_sink is not None:
            self._event_sink(ev)

    def _drain(self) -> None:
        """Take the events, the full blocks and the newest snapshot the C++ thread handed over."""
        m = self._nat.drain_events(self._ev_buf)
        view = self._ev_view
        for j in range(m):
            rec = view[j]
            code, t = int(rec["code"]), float(rec["t"])
            if code == _EV_OTG:
                self._task.events, self._task.n_events = view["otg"][j : j + 1], 1
                for ev in events_of(self._task):
                    self._event(otg_event(ev))
            elif code == _EV_SKIPPED:
                self._skipped += int(rec["count"])
                self._event(skipped_event(t, float(rec["value"]), int(rec["count"]), self._skipped))
            elif code == _EV_WATCHDOG:
                self._event(watchdog_event(t, float(rec["value"])))
            elif code == _EV_SWAP:
                with self._pending_lock:
                    self._model, self._data = self._pending.pop(0)  # taken in the order handed over
                self._event(swap_event(t))
            else:
                self._event(restart_event(t))
        while True:
            b, first_k, count = self._nat.full_block()
            if b < 0:
                break
            block = self.blocks[b]
            block.first_row, block.count = first_k, count
            block.fill_time(0, count)
            block.events, block.first_event = self._block_events, self._events_shipped
            self._block_events = []
            if self.logger is not None:
                self.logger.write_rows(block, 0, count, wait=False)  # copies the rows: the block is free again
            self._events_shipped += len(block.events)
            self.rec = block
            self._nat.release_block(b)
        with self.snapshot_lock:
            seq, t = self._nat.copy_display()
            new = seq != self._seen_seq
            if new:
                self._seen_seq = seq
                self.display.t[0] = t
                self.display_seq += 1
        if new:
            self.published.set()

    def run(self, duration: float | None = None, stop_requested: Callable[[], bool] | None = None) -> LoopStats:
        """Run until ``duration`` [s] of wall clock (None: until stopped), then stop smoothly; returns the
        statistics (also in :attr:`stats`)."""
        with cpu_latency_request() if self.cpu_latency else contextlib.nullcontext(False):
            return self._run(duration, stop_requested)

    def _run(self, duration: float | None, stop_requested: Callable[[], bool] | None) -> LoopStats:
        nat = self._nat
        nat.start(-1 if duration is None else round(duration / self.dt))
        stopped = False
        try:
            while not nat.done:
                if stop_requested is not None and stop_requested():
                    nat.request_stop()
                if not stopped and nat.stopping:
                    stopped = True
                    if self._on_stop is not None:
                        self._on_stop()
                self._drain()
                time.sleep(self.drain_every)
        except BaseException:
            nat.request_stop()
            nat.join()
            raise
        nat.join()
        if not stopped and self._on_stop is not None:
            self._on_stop()
        self._drain()
        c = nat.counters
        if not c["priority_set"]:
            _log.info("live loop: the system refused the loop thread's priority %d (needs CAP_SYS_NICE): it ran "
                      "at the default scheduling", self.priority)
        status = "completed"
        if c["diverged"] and isinstance(self.robot, SimulatedRobot):
            status = "diverged"
            try:
                self.robot.plant.raise_divergence()
            except DivergenceError as e:
                self._event(Event(e.time, "divergence", str(e), 5))
                _log.error("%s", e)
        if c["overrun_rows"]:
            _log.warning("live loop: %d rows not logged (the log did not take its blocks in time)",
                         c["overrun_rows"])
        self.stats = loop_stats(self.dt, c["periods"], c["wall"], nat.histogram, c["jitter_max"],
                                c["controller_sum"], c["work_sum"], missed=c["missed"], skipped=c["skipped"],
                                controller_max=c["controller_max"], watchdog_stops=c["watchdog_stops"],
                                swaps=c["swaps"], status=status, log_overrun=c["overrun_rows"], backend="native")
        return self.stats
