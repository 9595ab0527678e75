"""The robot link's timing over loopback: round-trip time and the controller loop's jitter at 1 kHz.

    python benchmarks/robot_link.py [--seconds 30] [--backend native,python] [--spin default,9e-4] [--json PATH]

For each backend of the controller's side (``native``: the compiled loop, port and controller; ``python``: the
Python ones) and each busy-wait ``spin`` of its loop (``default``: the backend's own), runs ``comanip serve-plant``
and ``comanip run --robot`` as two processes on 127.0.0.1 (the paper scenario, ``--seconds`` of wall clock) and
reports from ``run --json``: the round-trip time p50 / p99 (a command's sending to the controller's reading of
the measurement that echoes it, less the robot's hold), the loop's jitter p50 / p99 / max, missed deadlines and
skipped periods, the packet counts, and the tracking RMS. Targets on an idle machine: p99 jitter <= 300 us and
no missed deadline. The loop sleeps until ``spin`` before each deadline and busy-waits the rest: the sleep's
wake-up tail sets the jitter of a small spin, a spin of most of the period costs a core. The load average is in
the JSON: on a loaded machine the scheduler preempts either end and the figures say so.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import write_json  # benchmarks/ is on sys.path when a script runs

ROOT = Path(__file__).resolve().parent.parent
CLI = [sys.executable, "-m", "comanip.cli"]


def _server() -> tuple[subprocess.Popen, int]:
    proc = subprocess.Popen([*CLI, "serve-plant", "--port", "0", "--duration", "600"], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)
    for line in proc.stderr:  # type: ignore[union-attr]
        if "listening on udp://" in line:
            return proc, int(line.rsplit(":", 1)[1])
    raise SystemExit(f"serve-plant did not start (exit code {proc.wait()})")


def measure(seconds: float, backend: str, spin: float | None) -> dict:
    server, port = _server()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.json"
        load0 = os.getloadavg()[0]
        spin_args = [] if spin is None else ["--spin", str(spin)]
        run = subprocess.run([*CLI, "run", "--robot", f"udp://127.0.0.1:{port}", "--duration", str(seconds),
                              "--backend", backend, *spin_args, "--json", str(out)], capture_output=True, text=True,
                             cwd=ROOT)
        server.wait(60)
        if run.returncode != 0:
            raise SystemExit(f"comanip run failed ({run.returncode}): {run.stderr}")
        res = json.loads(out.read_text())
    return {"spin_s": spin, "seconds": seconds, "load_average_1min": [load0, os.getloadavg()[0]], **res["loop"],
            "tracking_rms_rad": res["metrics"]["tracking_rms_rad"]}


def _spin(row: dict) -> str:
    return "default" if row["spin_s"] is None else f"{row['spin_s'] * 1e6:.0f} us"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="wall clock per configuration [s] (default 30)")
    ap.add_argument("--backend", default="native,python", help="the backends to compare (default native,python)")
    ap.add_argument("--spin", default="default", help="the loop's busy-waits to compare [s], 'default': the "
                    "backend's (default: default)")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args()
    spins = [None if s == "default" else float(s) for s in args.spin.split(",")]
    rows = [measure(args.seconds, b, s) for b in args.backend.split(",") for s in spins]
    print(f"{'backend':>7} {'spin':>8} {'RTT p50':>8} {'RTT p99':>8} {'jit p50':>8} {'jit p99':>8} {'jit max':>9} "
          f"{'missed':>7} {'skipped':>7} {'lost':>5} {'late':>5} {'inval':>5} {'load':>10}   (us; 1 kHz, loopback)")
    for r in rows:
        print(f"{r['backend']:>7} {_spin(r):>8} {r['rtt_p50_us']:8.0f} {r['rtt_p99_us']:8.0f} "
              f"{r['jitter_p50_us']:8.0f} {r['jitter_p99_us']:8.0f} {r['jitter_max_us']:9.0f} "
              f"{r['missed_deadlines']:7d} {r['skipped']:7d} {r['packets_lost']:5d} {r['packets_late']:5d} "
              f"{r['packets_invalid']:5d} "
              f"{r['load_average_1min'][0]:4.2f}-{r['load_average_1min'][1]:4.2f}")
    targets = {"jitter_p99_us_max": 300, "missed_deadlines_max": 0}
    met = [r["jitter_p99_us"] <= 300 and r["missed_deadlines"] == 0 for r in rows]
    print("targets (p99 jitter <= 300 us, no missed deadline):", ", ".join(
        f"{r['backend']} spin {_spin(r)} {'met' if m else 'NOT met'}" for r, m in zip(rows, met, strict=True)))
    write_json(args.json, {"benchmark": "robot_link", "targets": targets, "runs": rows})


if __name__ == "__main__":
    main()
