"""Peak memory of ``comanip simulate --out`` for a short and a long run, and of ``comanip plot`` on the long log.

    python benchmarks/memory.py [--json PATH] [--short 60] [--long 1800] [--keep DIR]

Each command runs in its own process (the paper scenario, ``-q``), and its peak resident set size is the
``ru_maxrss`` that ``os.wait4`` reports for it alone. Targets: the long run within 1.2× of the short one (memory
does not grow with the duration: the rows stream to the log in blocks and the metrics are computed online) and
``plot`` of the long log at most 1 GB (one streaming pass with per-pixel decimation).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import run_measured, write_json  # benchmarks/ is on sys.path when a script runs

RATIO_TARGET = 1.2
PLOT_TARGET_MB = 1000.0
_CLI = "import sys; from comanip.cli import main; sys.exit(main(sys.argv[1:]))"


def peak_rss(args: list[str]) -> tuple[float, float, int]:
    """Run ``comanip ARGS`` in a child process: (peak RSS [MB], wall time [s], exit code)."""
    wall, peak, code = run_measured([sys.executable, "-c", _CLI, *args], stdout=subprocess.DEVNULL)
    return peak, wall, code


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    ap.add_argument("--short", type=float, default=60.0, help="simulated seconds of the short run (default 60)")
    ap.add_argument("--long", type=float, default=1800.0, help="simulated seconds of the long run (default 1800)")
    ap.add_argument("--keep", metavar="DIR", help="write the logs and the plot there (default: a temporary folder)")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        where = Path(args.keep) if args.keep else Path(tmp)
        where.mkdir(parents=True, exist_ok=True)
        rows = []
        logs = {}
        for label, duration in (("short", args.short), ("long", args.long)):
            log = where / f"run_{duration:g}s.mcap"
            mb, wall, code = peak_rss(["simulate", "--duration", repr(duration), "--out", str(log), "-q"])
            if code != 0:
                print(f"comanip simulate --duration {duration:g} failed (exit {code})", file=sys.stderr)
                return 1
            logs[label] = log
            rows.append({"command": f"simulate --duration {duration:g} --out", "simulated_s": duration,
                         "peak_rss_mb": mb, "wall_s": wall, "log_mb": log.stat().st_size / 1e6})
        png = where / "plot.png"
        mb, wall, code = peak_rss(["plot", str(logs["long"]), "-o", str(png)])
        if code != 0:
            print(f"comanip plot failed (exit {code})", file=sys.stderr)
            return 1
        rows.append({"command": f"plot ({args.long:g} s log)", "simulated_s": args.long, "peak_rss_mb": mb,
                     "wall_s": wall, "log_mb": logs["long"].stat().st_size / 1e6})

    ratio = rows[1]["peak_rss_mb"] / rows[0]["peak_rss_mb"]
    plot_mb = rows[2]["peak_rss_mb"]
    print(f"{'command':<34} {'peak RSS':>10} {'wall':>9} {'log':>9}")
    for r in rows:
        print(f"{r['command']:<34} {r['peak_rss_mb']:>7.0f} MB {r['wall_s']:>7.1f} s {r['log_mb']:>6.0f} MB")
    print(f"\nlong / short = {ratio:.2f} (target ≤ {RATIO_TARGET}); plot {plot_mb:.0f} MB (target ≤ "
          f"{PLOT_TARGET_MB:.0f} MB)")
    write_json(args.json, {
        "benchmark": "memory",
        "runs": rows,
        "long_over_short": ratio,
        "ratio_target": RATIO_TARGET,
        "plot_peak_rss_mb": plot_mb,
        "plot_target_mb": PLOT_TARGET_MB,
        "ok": ratio <= RATIO_TARGET and plot_mb <= PLOT_TARGET_MB,
    })
    return 0


if __name__ == "__main__":
    sys.exit(main())
