"""A run of the controller against a robot behind the link: what ``comanip run --robot udp://HOST:PORT`` does.

:func:`run_robot` builds the scenario's controller (gains precomputed), connects the robot (HOLD until its first
measurement, then in phase with it), runs the real-time loop for the duration, then sends HOLD. Two backends, the
same rules: the compiled loop (:class:`~comanip.live.native.NativeRealTimeLoop`) with the compiled port
(:class:`~comanip.link.native.NativeUdpRobot`), or the Python ones (:class:`~comanip.live.loop.RealTimeLoop`,
:class:`~comanip.link.udp.UdpRobot`, the specification). The loop hands its blocks of rows to
:class:`~comanip.live.measure.MeasuredRows`, which passes them to the MCAP log (the log format of a simulated run)
and measures them while the run goes on (the metrics of ``comanip simulate``), as :mod:`comanip.live.session`
does.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from comanip.compiled import native_module
from comanip.exceptions import InvalidParameter
from comanip.link.native import NativeUdpRobot
from comanip.link.udp import LinkStats, UdpRobot
from comanip.live.loop import LoopStats, RealTimeLoop
from comanip.live.measure import MeasuredRows
from comanip.live.native import DEFAULT_PRIORITY, DEFAULT_SPIN, NativeRealTimeLoop
from comanip.scenario import Scenario
from comanip.sim.metrics import Metrics

__all__ = ["RobotRun", "run_robot"]

_SWITCH_INTERVAL = 2e-4  # [s] the interpreter's thread switch interval while the loop runs (the log's thread)
PYTHON_SPIN = 1e-4  # [s] the Python loop's busy-wait before each deadline


@dataclass(frozen=True)
class RobotRun:
    """What a run against a robot produced: ``status`` (``"completed"``, ``"diverged"``), the run's ``metrics``
    (None if fewer than two periods ran), the loop's and the link's figures, the log written (if any)."""

    status: str
    metrics: Metrics | None
    loop: LoopStats
    link: LinkStats
    log_path: Path | None

    def loop_figures(self) -> dict[str, float | int]:
        """The ``loop`` section of ``comanip run --json``: jitter [µs], missed deadlines, packet counts, RTT [µs]."""
        s, k = self.loop, self.link
        return {
            "jitter_p50_us": s.jitter_p50 * 1e6, "jitter_p99_us": s.jitter_p99 * 1e6,
            "jitter_max_us": s.jitter_max * 1e6, "missed_deadlines": s.missed,
            "packets_lost": k.lost, "packets_late": k.late, "packets_invalid": k.invalid,
            "packets_duplicate": k.duplicate, "rtt_p50_us": k.rtt_p50 * 1e6, "rtt_p99_us": k.rtt_p99 * 1e6,
            "sensor_fault_periods": k.fault_periods, "periods": s.periods, "skipped": s.skipped,
            "real_time_ratio": s.real_time_ratio, "backend": s.backend,
        }


def run_robot(scenario: Scenario, url: str, *, out: str | Path | None = None, duration: float | None = None,
              backend: str | None = None, spin: float | None = None, priority: int | None = None,
              timeout_periods: int = 20, connect_timeout: float = 5.0, stop_requested: Any = None) -> RobotRun:
    """Run ``scenario``'s controller in real time against the robot at ``url`` (``udp://HOST:PORT``).

    Args:
        duration: [s] of wall clock (default ``run.duration``), then the loop stops smoothly.
        out: the MCAP log to write.
        backend: the controller's, the loop's and the port's implementation: ``"native"`` (compiled),
            ``"python"``, or ``"auto"`` / None (the scenario's controller backend, else auto: the compiled loop
            and port when the controller is native, the Python ones otherwise).
        spin: the loop's busy-wait before each deadline [s] (default: the backend's, ``DEFAULT_SPIN`` of the
            compiled loop, :data:`PYTHON_SPIN`); priority: the compiled loop thread's scheduling (default
            ``DEFAULT_PRIORITY``; the Python loop has none).
        timeout_periods: periods without a measurement that make a sensor fault; connect_timeout: [s] to wait
            for the robot's first measurement.
        stop_requested: a callable the loop polls (a signal's stop request).

    Raises:
        LinkTimeout, LinkVersionMismatch, LinkJointMismatch: the robot did not answer, or was refused.
    """
    from comanip.scenario.build import load_arm
    from comanip.sim.simulate import build_controller, initial_configuration

    dt = scenario.run.dt
    duration = scenario.run.duration if duration is None else float(duration)
    arm = load_arm(scenario)
    if backend not in (None, "auto", "native", "python"):
        raise InvalidParameter("backend", backend, "\"native\", \"python\" or \"auto\"")
    controller = build_controller(scenario, arm, initial_configuration(scenario, arm), backend)
    native = getattr(controller, "backend", None) == "native" and native_module() is not None
    if priority is not None and not native:
        raise InvalidParameter("--priority", priority, "no priority: the Python loop has none (--backend native)")
    link = dict(timeout_periods=timeout_periods, connect_timeout=connect_timeout)
    sink = MeasuredRows(None, arm, v0=scenario.controller.v0, rows=round(duration / dt))
    robot: UdpRobot | NativeUdpRobot
    loop: RealTimeLoop | NativeRealTimeLoop
    if native:
        robot = NativeUdpRobot.from_url(url, arm, dt, **link)
        loop = NativeRealTimeLoop(controller, robot, logger=sink, flush_every=scenario.run.flush_every,
                                  spin=DEFAULT_SPIN if spin is None else spin,
                                  priority=DEFAULT_PRIORITY if priority is None else priority)
    else:
        robot = UdpRobot.from_url(url, arm, dt, **link)
        loop = RealTimeLoop(controller, robot, logger=sink, flush_every=scenario.run.flush_every,
                            spin=PYTHON_SPIN if spin is None else spin)
    logger = None
    if out is not None:
        from comanip.log import McapLogger

        logger = McapLogger(out, arm, tf_rate=scenario.run.tf_rate, scenario=scenario.to_dict(),
                            metadata={"mode": "robot", "robot": url}, flush_every=scenario.run.flush_every,
                            start_time_ns=time.time_ns())
        logger.start()
        sink.logger = logger
    try:
        robot.start()  # returns just after a measurement: the loop's periods start in phase with the robot's
    except BaseException:
        sink.close()
        if logger is not None:
            logger.discard()  # the run never began: no log written
        raise
    previous = sys.getswitchinterval()
    try:
        sys.setswitchinterval(_SWITCH_INTERVAL)
        try:
            stats = loop.run(duration, stop_requested)
        finally:
            sys.setswitchinterval(previous)
            robot.stop()  # HOLD: the robot's brakes on
        metrics = sink.metrics()
    except BaseException as e:
        sink.close()
        if logger is not None:
            logger.abort(f"run stopped by {type(e).__name__}: {e}")
        raise
    if logger is not None:
        logger.finish(metrics.to_dict() if metrics else None, status=stats.status)
    return RobotRun(status=stats.status, metrics=metrics, loop=stats, link=robot.stats(),
                    log_path=Path(out) if out is not None else None)
