"""Randomised run of the trajectory generators' invariants: 10⁵ force programs (the property tests draw 2000).

    python benchmarks/otg_fuzz.py [--sequences N] [--seed S] [--only I] [--backend NAME] [--json PATH]

The programs and the invariants are those of the property tests (``tests/otg_programs.py``): random
parameters (speeds, rise/fall/switch times, thresholds and hysteresis, filter, stale timeout, turning
limits) and force programs of up to 1500 cycles built from levels, noise around the thresholds, ramps,
sines, sign and direction flips, rotations, NaN/inf/out-of-range bursts and missing samples. Three in
five programs drive :class:`~comanip.otg.OTG1D`, two in five :class:`~comanip.otg.OTG2D` (the tests'
proportion), of the backend ``--backend`` (a key of ``OTG_BACKENDS``; default ``python``). Program ``i`` is
drawn from ``numpy.random.default_rng([S, i])``, so ``--only I`` replays one.

Every cycle is checked against the bounds the README states (speed in [0, V₀], |a|, jerk, turning rate and
turning acceleration, exact position), the events against the documented trigger and fault rules, the
phases against the allowed transitions. Reported: sequences and cycles run, the violations of each
invariant (0 expected), the first few failing programs, and the run time.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
from _common import write_json  # benchmarks/ is on sys.path when a script runs

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from otg_programs import (
    INVARIANTS_1D,
    INVARIANTS_2D,
    OTG_BACKENDS,
    NumpyDraw,
    draw_program_1d,
    draw_program_2d,
    violations_1d,
    violations_2d,
)

DEFAULT_SEQUENCES = 100_000


def run_one(seed: int, i: int, backend: str = "python") -> tuple[str, int, list[str]]:
    """Program ``i`` on ``backend``: ``(kind, cycles, violations)``."""
    d = NumpyDraw(np.random.default_rng([seed, i]))
    model_1d, model_2d = OTG_BACKENDS[backend]
    if i % 5 < 3:
        p, f, fresh = draw_program_1d(d)
        return "1d", len(f), violations_1d(p, f, fresh, model_class=model_1d)
    p, fx, fy, fresh, ang = draw_program_2d(d)
    return "2d", len(fx), violations_2d(p, fx, fy, fresh, ang, model_class=model_2d)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=DEFAULT_SEQUENCES, help="programs to run (default 10^5)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", type=int, default=None, metavar="I", help="replay program I and print its violations")
    ap.add_argument("--backend", choices=sorted(OTG_BACKENDS), default="python", help="the OTG implementation")
    ap.add_argument("--json", metavar="PATH")
    args = ap.parse_args(argv)
    if args.only is not None:
        kind, cycles, bad = run_one(args.seed, args.only, args.backend)
        print(f"program {args.only} (seed {args.seed}): {kind}, {cycles} cycles")
        for b in bad:
            print(f"  {b}")
        return 1 if bad else 0

    counts = {"1d": Counter(), "2d": Counter()}
    sequences = Counter()
    cycles = Counter()
    failures: list[dict] = []
    t0 = time.perf_counter()
    last = t0
    for i in range(args.sequences):
        kind, n, bad = run_one(args.seed, i, args.backend)
        sequences[kind] += 1
        cycles[kind] += n
        for b in bad:
            counts[kind][b.split(":")[0]] += 1
        if bad and len(failures) < 20:
            failures.append({"program": i, "kind": kind, "violations": bad})
        now = time.perf_counter()
        if sys.stderr.isatty() and now - last > 1.0:
            last = now
            print(f"\r{i + 1}/{args.sequences} programs, {now - t0:.0f} s", end="", file=sys.stderr)
    wall = time.perf_counter() - t0
    if sys.stderr.isatty():
        print(file=sys.stderr)

    total_violations = sum(sum(c.values()) for c in counts.values())
    print(f"OTG invariants ({args.backend}) on {args.sequences} random force programs (seed {args.seed}), {wall:.0f} s")
    print(f"{'generator':<10} {'sequences':>10} {'cycles':>12} {'violations':>11}")
    for kind in ("1d", "2d"):
        print(f"{kind:<10} {sequences[kind]:>10} {cycles[kind]:>12} {sum(counts[kind].values()):>11}")
    for kind, names in (("1d", INVARIANTS_1D), ("2d", INVARIANTS_2D)):
        line = ", ".join(f"{name} {counts[kind][name]}" for name in names)
        print(f"  {kind} by invariant: {line}")
    for f in failures[:5]:
        print(f"  program {f['program']} ({f['kind']}; replay with --only {f['program']}): {f['violations'][0]}")
    write_json(args.json, {
        "benchmark": "otg_fuzz",
        "seed": args.seed,
        "backend": args.backend,
        "sequences": dict(sequences, total=args.sequences),
        "cycles": dict(cycles, total=sum(cycles.values())),
        "violations": {kind: {name: counts[kind][name] for name in names}
                       for kind, names in (("1d", INVARIANTS_1D), ("2d", INVARIANTS_2D))},
        "violations_total": total_violations,
        "failures": failures,
        "wall_time_s": wall,
        "sequences_per_s": args.sequences / wall if wall > 0 else None,
        "target": "0 violations",
    })
    return 1 if total_violations else 0


if __name__ == "__main__":
    sys.exit(main())
