"""Cost of the MCAP log: the paper scenario simulated with and without logging, in the same run.

    python benchmarks/logging_overhead.py [--json PATH] [--repeat N] [--duration S]

Each repeat runs ``simulate(scenario, out=None)`` and ``simulate(scenario, out=path)`` back to back (so that
machine noise is shared); the figures are medians over the repeats of the whole ``simulate`` call. Also
reported: the logger alone writing the same run's Recording again (µs per row, wall and CPU time: state message,
/tf and arrows at ``run.tf_rate``, events, flushes), and the file size per simulated minute.

Target: ``ratio`` (with log / without) ≤ 1.5.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

TARGET_RATIO = 1.5


def logger_alone(result, path: Path, tf_rate: float, flush_every: float) -> tuple[float, float]:
    """µs per row of McapLogger writing ``result.recording`` again, one simulated second per call: wall time,
    and the process's CPU time (the writer thread's, as this thread only waits for it)."""
    from comanip.log import McapLogger

    rec = result.recording
    step = max(1, round(flush_every / rec.dt))
    t0, c0 = time.perf_counter(), time.process_time()
    with McapLogger(path, result.arm, tf_rate=tf_rate, scenario=result.scenario.to_dict()) as log:
        for s in range(0, rec.count, step):
            log.write_rows(rec, s, min(s + step, rec.count))
        log.finish(result.metrics.to_dict() if result.metrics else None)
    return (time.perf_counter() - t0) / rec.count * 1e6, (time.process_time() - c0) / rec.count * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    ap.add_argument("--repeat", type=int, default=3, help="runs with and without the log (default: 3)")
    ap.add_argument("--duration", type=float, default=None, help="simulated time [s] (default: the scenario's)")
    args = ap.parse_args(argv)

    try:
        from comanip.sim.simulate import simulate
    except ImportError as e:
        print(f"the simulator is not available ({e}); nothing to measure", file=sys.stderr)
        return 2
    from comanip.scenario import load_scenario, paper_scenario_path

    scenario = load_scenario(paper_scenario_path())
    duration = float(args.duration if args.duration is not None else scenario.run.duration)
    simulate(scenario, out=None, duration=min(1.0, duration), progress=False)  # warm-up (imports, caches)
    without, with_log, sizes, rows = [], [], [], 0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "run.mcap"
        result = None
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            simulate(scenario, out=None, duration=duration, progress=False)
            without.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            result = simulate(scenario, out=path, duration=duration, progress=False)
            with_log.append(time.perf_counter() - t0)
            sizes.append(path.stat().st_size)
            rows = result.recording.count
        alone = [logger_alone(result, Path(tmp) / "again.mcap", scenario.run.tf_rate, scenario.run.flush_every)
                 for _ in range(args.repeat)]
    t_off, t_on = statistics.median(without), statistics.median(with_log)
    simulated = rows * scenario.run.dt
    out = {
        "benchmark": "logging_overhead",
        "scenario": scenario.name,
        "simulated_s": simulated,
        "rows": rows,
        "tf_rate_hz": scenario.run.tf_rate,
        "repeat": args.repeat,
        "without_log_s": t_off,
        "with_log_s": t_on,
        "ratio": t_on / t_off,
        "target_ratio": TARGET_RATIO,
        "cycle_us_without_log": t_off / rows * 1e6,
        "overhead_us_per_row": (t_on - t_off) / rows * 1e6,
        "logger_alone_us_per_row": statistics.median(a for a, _ in alone),
        "logger_alone_cpu_us_per_row": statistics.median(c for _, c in alone),
        "file_bytes": sizes[-1],
        "mb_per_simulated_minute": sizes[-1] / simulated * 60 / 1e6,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    print(f"paper scenario, {simulated:g} s simulated ({rows} control periods), median of {args.repeat}")
    print(f"  without log        {t_off:8.3f} s   ({out['cycle_us_without_log']:.1f} µs per period)")
    print(f"  with log           {t_on:8.3f} s   (+{out['overhead_us_per_row']:.1f} µs per period)")
    print(f"  ratio              {out['ratio']:8.3f}     (target ≤ {TARGET_RATIO})")
    print(f"  logger alone       {out['logger_alone_us_per_row']:8.1f} µs per row "
          f"({out['logger_alone_cpu_us_per_row']:.1f} µs of CPU)")
    print(f"  file size          {out['mb_per_simulated_minute']:8.2f} MB per simulated minute "
          f"({sizes[-1] / 1e6:.2f} MB for {simulated:g} s)")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
