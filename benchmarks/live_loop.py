"""The live loop's timing: jitter, missed deadlines and the controller's share of the period at 1 kHz.

    python benchmarks/live_loop.py [--seconds 60] [--robot crane_2dof] [--backend both] [--setup both]
                                   [--spin S] [--priority P] [--json PATH]

Runs :class:`comanip.live.LiveSession` on the default scenario of ``--robot`` for ``--seconds`` of wall clock,
pushed from Python as a viewer would (a 9 N force along e1, on for 3 s and off for 2 s, sent at 100 Hz), for
each loop (``--backend``: ``native``, the compiled loop; ``python``, the specification; ``both``) and each
set-up (``--setup``: ``bare``, the loop alone; ``full``, with the WebSocket server and the session's MCAP log;
``both``), one run after the other. ``--spin`` sets the busy-wait before each deadline (default: each loop's), ``--priority`` the native loop
thread's scheduling (a nice value, or SCHED_FIFO; default: unchanged).

Reported (from the loop's :class:`~comanip.live.LoopStats`): jitter (how late periods start after their
deadlines) p50 / p99 / max, missed deadlines (work that ended after the next deadline), skipped periods
(stalls beyond 20 ms), watchdog stops, rows lost to a log overrun, the controller's mean time and its share of
the period, simulated time over wall time. Targets on an idle machine: p99 jitter ≤ 200 µs and missed ≤ 0.1 %.
The load average is printed and in the JSON: on a loaded machine the scheduler preempts the loop and the
figures say so.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time
import warnings
from pathlib import Path

from _common import write_json  # benchmarks/ is on sys.path when a script runs

from comanip.exceptions import ComanipWarning
from comanip.live import LiveSession
from comanip.scenario.defaults import default_scenario

TARGET_P99 = 200e-6  # [s]
TARGET_MISSED = 1e-3  # fraction of the periods


def _operator(session: LiveSession, stop: threading.Event) -> None:
    """9 N along e1 for 3 s, then nothing for 2 s, again and again, sent at 100 Hz."""
    t0 = time.monotonic()
    while not stop.is_set():
        if (time.monotonic() - t0) % 5.0 < 3.0:
            session.push(9.0, 0.0)
        time.sleep(0.01)


def _run(scenario, backend: str, full: bool, seconds: float, options: dict):  # type: ignore[no-untyped-def]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "live.mcap" if full else None
        session = LiveSession(scenario, port=0, serve=full, out=out, loop=backend,
                              loop_options={k: v for k, v in options.items() if backend == "native" or k == "spin"})
        stop = threading.Event()
        pusher = threading.Thread(target=_operator, args=(session, stop), daemon=True)
        load = os.getloadavg()[0]
        pusher.start()
        stats = session.run(duration=seconds)
        stop.set()
        pusher.join()
    return stats, load, session.loop.spin


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--robot", default="crane_2dof")
    ap.add_argument("--backend", choices=("native", "python", "both"), default="both")
    ap.add_argument("--setup", choices=("bare", "full", "both"), default="both")
    ap.add_argument("--spin", type=float, help="[s] busy-wait before each deadline (default: the loop's)")
    ap.add_argument("--priority", type=int,
                    help="the native loop thread's scheduling: a nice value -20..-1 or a SCHED_FIFO priority 1..99")
    ap.add_argument("--json", metavar="PATH")
    args = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        scenario = default_scenario(args.robot).with_values({"controller.schedule_tol": 0.05})
    backends = ("native", "python") if args.backend == "both" else (args.backend,)
    setups = (False, True) if args.setup == "both" else (args.setup == "full",)
    us = 1e6
    print(f"live loop: {args.robot}, {args.seconds:g} s at {1 / scenario.run.dt:g} Hz per run; targets p99 jitter "
          f"<= {TARGET_P99 * us:g} us, missed <= {100 * TARGET_MISSED:g} %")
    print(f"{'loop':<8}{'setup':<13}{'spin us':>8}{'load':>6}{'p50 us':>8}{'p99 us':>8}{'max us':>9}"
          f"{'missed %':>10}{'skipped':>8}{'wdog':>5}{'overrun':>8}{'ctl us':>7}{'ctl %':>6}{'sim/wall':>9}")
    results = []
    for backend in backends:
        for full in setups:
            options = {k: v for k, v in (("spin", args.spin), ("priority", args.priority)) if v is not None}
            stats, load, spin = _run(scenario, backend, full, args.seconds, options)
            setup = "server+log" if full else "bare"
            print(f"{backend:<8}{setup:<13}{spin * us:>8.0f}{load:>6.2f}{stats.jitter_p50 * us:>8.0f}"
                  f"{stats.jitter_p99 * us:>8.0f}{stats.jitter_max * us:>9.0f}{100 * stats.missed_fraction:>10.3f}"
                  f"{stats.skipped:>8}{stats.watchdog_stops:>5}{stats.log_overrun:>8}"
                  f"{stats.controller_mean * us:>7.1f}{100 * stats.controller_share:>6.2f}"
                  f"{stats.real_time_ratio:>9.4f}", flush=True)
            results.append({"loop": backend, "setup": setup, "spin": spin, "load_average_before": load,
                            **stats.to_dict(), "meets_targets": stats.jitter_p99 <= TARGET_P99
                            and stats.missed_fraction <= TARGET_MISSED})
    write_json(args.json, {"benchmark": "live_loop", "robot": args.robot, "seconds": args.seconds,
                           "runs": results})


if __name__ == "__main__":
    main()
