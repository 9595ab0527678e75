"""``comanip sweep SWEEP [--out DIR] [--workers N] [--scheduler ADDRESS] [--run-timeout S] [--retry-failed]``.

Importing this module imports neither Dask nor pyarrow (the CLI works without the ``sweep`` extra, and the
command says how to install it when it is needed).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, TypeVar

from comanip.cli.args import add_backend_argument
from comanip.exceptions import ComanipError

if TYPE_CHECKING:
    from comanip.cli import Subcommands
    from comanip.sweep.spec import SweepSpec

__all__ = ["main", "register"]

T = TypeVar("T", int, float)


def _number(text: str, convert: Callable[[str], T], what: str, ok: Callable[[T], bool], rule: str) -> T:
    """An argparse type: ``text`` as ``convert`` reads it ("not {what}" else), and ``ok`` of it (``rule`` else)."""
    try:
        x = convert(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not {what}: {text!r}") from None
    if not ok(x):
        raise argparse.ArgumentTypeError(rule)
    return x


def _non_negative(text: str) -> int:
    return _number(text, int, "an integer", lambda n: n >= 0, "must be ≥ 0 (0: serially, in this process)")


def _seconds(text: str) -> float:
    return _number(text, float, "a number of seconds", lambda x: x >= 0 and math.isfinite(x),
                   "must be a finite number of seconds ≥ 0 (0: no limit)")


def register(sub: Subcommands) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a parameter sweep or a Monte-Carlo study (on Dask)",
        description="Run every run of a sweep file (grid axes, random draws, Monte-Carlo samples over a base "
        "scenario) on a local Dask cluster, or on an existing Dask scheduler. Results go to DIR as each run ends "
        "(runs.jsonl), then to DIR/results.parquet (one row per run), DIR/summary.txt and DIR/plot.png. Running "
        "the same command again resumes: only the runs missing from DIR are run (and, with --retry-failed, those "
        "that failed or timed out). Each run may use at most --run-timeout seconds of wall time (default: the "
        "sweep file's run_timeout, else max(60 s, 20 × the run's run.duration)); past it the run is cancelled "
        "and recorded as timeout. Needs pip install 'comanip[sweep]'.",
    )
    p.add_argument("sweep", metavar="SWEEP", help="a sweep file (TOML), e.g. examples/sweep_load_mass.toml")
    p.add_argument("--out", metavar="DIR", help="results directory (default: ./NAME-results, NAME the sweep's name)")
    p.add_argument("--workers", metavar="N", type=_non_negative,
                   help="worker processes of the local cluster (default: one per core; 0: serially, without Dask)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on this Dask scheduler (tcp://host:8786) instead")
    p.add_argument("--restart", action="store_true", help="forget the results already in DIR and run everything")
    p.add_argument("--run-timeout", metavar="SECONDS", type=_seconds,
                   help="wall-clock limit of each run, set-up included (default: the sweep file's run_timeout, else "
                   "max(60, 20 × run.duration)); 0: no limit")
    p.add_argument("--retry-failed", action="store_true",
                   help="on resume, run again the runs DIR has as failed or timeout (default: keep them)")
    p.add_argument("--dry-run", action="store_true", help="list the runs and exit")
    p.add_argument("--no-plot", action="store_true", help="do not draw DIR/plot.png")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    add_backend_argument(p)
    p.set_defaults(func=_sweep)


def _dry_run(spec: SweepSpec, run_timeout: float | None = None, limit: int = 50) -> int:
    runs = spec.runs()
    print(f"{spec.name}: {len(runs)} runs ({spec.points} grid points × {spec.samples} samples), seed {spec.seed}, "
          f"base scenario {spec.scenario.name!r}; {spec.limit_text(run_timeout)}")
    for r in runs[:limit]:
        labels = "".join(f"{k} = {v}, " for k, v in r.labels.items())
        params = ", ".join(f"{k} = {json.dumps(v)}" for k, v in r.params.items() if k not in _labelled(spec))
        print(f"  {r.index:>4}  {r.run_id}  {labels}{params}")
    if len(runs) > limit:
        print(f"  … {len(runs) - limit} more")
    return 0


def _labelled(spec: SweepSpec) -> set[str]:
    return {k for a in spec.grid if a.labels is not None for k in a.keys}


def _sweep(args: argparse.Namespace) -> int:
    from comanip.sweep.parse import load_sweep

    spec = load_sweep(args.sweep)
    if args.backend is not None:  # not part of the run ids: both backends give the same results
        spec = dataclasses.replace(spec, scenario=spec.scenario.with_values({"controller.backend": args.backend}))
    if args.dry_run:
        return _dry_run(spec, args.run_timeout)
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        raise ComanipError("comanip sweep needs the sweep extra (Dask and pyarrow): pip install 'comanip[sweep]'") \
            from None
    from comanip.cli.args import check_output_dir
    from comanip.sweep.results import plot_results, summary_table
    from comanip.sweep.runner import SweepInterrupted, run_sweep

    out = check_output_dir(args.out or f"{spec.name}-results", "--out" if args.out else "the results directory")

    def started(mode: str, todo: int, reused: int) -> None:
        already = f"; {reused} already in {out}" if reused else ""
        if todo:
            print(f"{spec.name}: running {todo} of {len(spec)} runs, {mode}{already}; "
                  f"{spec.limit_text(args.run_timeout)}", file=sys.stderr)
        else:
            print(f"{spec.name}: all {len(spec)} runs already in {out}", file=sys.stderr)

    try:
        result = run_sweep(spec, out, workers=args.workers, scheduler=args.scheduler, restart=args.restart,
                           progress=False if args.quiet else None, on_start=started, run_timeout=args.run_timeout,
                           retry_failed=args.retry_failed)
    except SweepInterrupted as e:
        print(f"comanip: {e}", file=sys.stderr)
        return 130
    summary = summary_table(spec, result.rows, total=len(spec))
    print(summary)
    (out / "summary.txt").write_text(summary + "\n", encoding="utf-8")
    print(f"\nresults: {result.table} ({len(result.rows)} rows; {result.ran} run now, {result.reused} reused, "
          f"{result.wall_time:.1f} s)")
    from comanip.sweep.results import RETRY_FAILED

    again = sum(r["status"] in RETRY_FAILED for r in result.rows)
    if again:
        print(f"{again} run{'s' if again > 1 else ''} failed or timed out: once fixed (e.g. a larger --run-timeout), "
              "the same command with --retry-failed runs only them again", file=sys.stderr)
    if not args.no_plot:
        try:
            print(f"plot:    {plot_results(spec, result.rows, out / 'plot.png')}")
        except ComanipError as e:  # matplotlib missing: the results are there all the same
            print(f"comanip: no plot: {e}", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m comanip.sweep``: the ``sweep`` subcommand on its own (same options and exit codes)."""
    from comanip.cli import main as cli_main

    return cli_main(["sweep", *(sys.argv[1:] if argv is None else argv)])


