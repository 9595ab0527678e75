"""The live loop's timing: jitter, missed deadlines and the controller's share of the period at 1 kHz.

    python benchmarks/live_loop.py [--seconds 60] [--robot crane_2dof] [--serve] [--log] [--json PATH]

Runs :class:`comanip.live.LiveSession` on the default scenario of ``--robot`` for ``--seconds`` of wall clock,
pushed from Python as a viewer would (a 9 N force along e1, on for 3 s and off for 2 s, sent at 100 Hz), with
the WebSocket server (``--serve``) and the session's MCAP log (``--log``) if asked: the whole live path.

Reported (from the loop's :class:`~comanip.live.LoopStats`): jitter (how late periods start after their
deadlines) p50 / p99 / max, missed deadlines (work that ended after the next deadline), skipped periods
(stalls beyond 20 ms), watchdog stops, the controller's mean and worst time and its share of the period, the
whole period's work, simulated time over wall time. Targets on an idle machine: p99 jitter ≤ 200 µs and
missed ≤ 0.1 %. The load average is in the JSON: on a loaded machine the scheduler preempts the loop and the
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--robot", default="crane_2dof")
    ap.add_argument("--serve", action="store_true", help="with the WebSocket server (port 0: a free one)")
    ap.add_argument("--log", action="store_true", help="with the session's MCAP log")
    ap.add_argument("--json", metavar="PATH")
    args = ap.parse_args()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        scenario = default_scenario(args.robot).with_values({"controller.schedule_tol": 0.05})
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "live.mcap" if args.log else None
        session = LiveSession(scenario, port=0, serve=args.serve, out=out)
        stop = threading.Event()
        pusher = threading.Thread(target=_operator, args=(session, stop), daemon=True)
        load_before = os.getloadavg()
        pusher.start()
        stats = session.run(duration=args.seconds)
        stop.set()
        pusher.join()
    us = 1e6
    rows = [
        ("jitter p50 [us]", stats.jitter_p50 * us, None),
        ("jitter p99 [us]", stats.jitter_p99 * us, TARGET_P99 * us),
        ("jitter max [us]", stats.jitter_max * us, None),
        ("missed [%]", 100 * stats.missed_fraction, 100 * TARGET_MISSED),
        ("skipped periods", stats.skipped, None),
        ("watchdog stops", stats.watchdog_stops, None),
        ("controller mean [us]", stats.controller_mean * us, None),
        ("controller max [us]", stats.controller_max * us, None),
        ("controller share [%]", 100 * stats.controller_share, None),
        ("period's work mean [us]", stats.work_mean * us, None),
        ("sim / wall time", stats.real_time_ratio, None),
    ]
    print(f"live loop: {args.robot}, {stats.periods} periods at {1 / stats.dt:g} Hz ({args.seconds:g} s), server "
          f"{'on' if args.serve else 'off'}, log {'on' if args.log else 'off'}; load average {load_before[0]:.2f}")
    print(f"{'figure':<26}{'value':>12}{'target':>10}")
    for name, value, target in rows:
        print(f"{name:<26}{value:>12.4g}{'' if target is None else f'{target:>10g}'}")
    write_json(args.json, {
        "benchmark": "live_loop", "robot": args.robot, "seconds": args.seconds, "serve": args.serve,
        "log": args.log, "load_average_before": load_before, **stats.to_dict(),
        "meets_targets": stats.jitter_p99 <= TARGET_P99 and stats.missed_fraction <= TARGET_MISSED,
    })


if __name__ == "__main__":
    main()
