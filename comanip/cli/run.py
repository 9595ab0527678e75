"""Subcommands about robot models and runs: ``comanip check`` and ``comanip simulate`` (the options they share
with other commands are in :mod:`comanip.cli.args`).

Importing this module imports neither Pinocchio nor numpy: ``comanip --help`` and ``comanip check --help`` stay
quick; the robot's model is loaded when a command runs.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import sys
import warnings
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING

from comanip.cli.args import (
    add_backend_argument,
    add_robot_arguments,
    add_simulate_arguments,
    arm_from_args,
    check_output_file,
    path_of,
    same_file,
)
from comanip.exceptions import ComanipWarning, InvalidParameter, OutputPathError
from comanip.scenario import Scenario

if TYPE_CHECKING:
    from comanip.cli import Subcommands

__all__ = ["exit_code", "parse_start_time", "register", "write_json"]
def _check(args: argparse.Namespace) -> int:
    from comanip.analysis import check_report
    from comanip.cli.urdf import format_report

    arm = arm_from_args(args)
    report = check_report(arm, source=path_of(args))
    print(json.dumps(report, indent=2, allow_nan=False) if args.json else format_report(report, arm.summary()))
    return 0


# --------------------------------------------------------------------------- #
# simulate                                                                     #
# --------------------------------------------------------------------------- #
def parse_start_time(text: str) -> int:
    """``--start-time``: an ISO 8601 date and time (``2024-05-01T14:30:00+02:00``; without a time zone, local
    time) or seconds since the Unix epoch (``1714566600.5``), as nanoseconds since the epoch.

    Raises:
        InvalidParameter: neither form, or before 1970.
    """
    expected = ("an ISO 8601 date and time (e.g. 2024-05-01T14:30:00Z; local time without a zone) or seconds "
                "since the Unix epoch (e.g. 1714566600)")
    s = text.strip()
    try:
        seconds = float(s)
    except ValueError:
        try:
            when = datetime.fromisoformat(s[:-1] + "+00:00" if s.endswith(("Z", "z")) else s)
        except ValueError:
            raise InvalidParameter("--start-time", text, expected) from None
        seconds = when.timestamp()
    if not math.isfinite(seconds):
        raise InvalidParameter("--start-time", text, expected)
    if not 0.0 <= seconds < 2**62 / 1e9:
        raise InvalidParameter("--start-time", text, "a time after 1970-01-01T00:00:00Z (and before 2116)")
    return round(seconds * 1e9)


def exit_code(status: str, signum: int | None = None) -> int:
    """The exit code of a run: 0 completed, 1 diverged (or failed), ``128 + signum`` when a signal stopped it
    (130 for SIGINT, 143 for SIGTERM)."""
    if status == "completed":
        return 0
    if status == "interrupted":
        return 128 + int(signum if signum is not None else signal.SIGINT)
    return 1


def write_json(path: Path, payload: dict, option: str) -> None:
    """Write ``payload`` to ``path`` through ``<path>.part`` (an existing file is replaced
    only by a complete one)."""
    tmp = path.with_name(path.name + ".part")
    try:
        try:
            with open(tmp, "w", encoding="utf-8") as f:
                json.dump(payload, f, indent=2, allow_nan=False)
                f.write("\n")
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            raise
    except OSError as e:
        raise OutputPathError(option, path, f"{e.strerror or e} (the run itself finished)") from e


def _outputs(args: argparse.Namespace, scenario: Scenario) -> tuple[Path | None, str, Path | None, str]:
    """The log and metrics paths of a run, checked: from the options, else from the scenario's ``[output]``."""
    where = f" (in {scenario.source})"
    out, out_opt = (args.out, "--out") if args.out else (scenario.output.mcap, "output.mcap" + where)
    js, js_opt = (args.json, "--json") if args.json else (scenario.output.json, "output.json" + where)
    out_p = check_output_file(out, out_opt) if out else None
    js_p = check_output_file(js, js_opt) if js else None
    if out_p is not None and js_p is not None and same_file(out_p, js_p):
        raise OutputPathError(js_opt, js_p, f"it is also the log's path ({out_opt}); choose two files")
    return out_p, out_opt, js_p, js_opt


def _simulate(args: argparse.Namespace) -> int:
    from comanip.log import ignore_signals_after_stop

    # once a signal stopped the run, later ones cannot cut its log, the results printed or --json short
    with ignore_signals_after_stop(until_exit=True):
        code = _run_simulate(args)
        sys.stdout.flush()
        return code


def _run_simulate(args: argparse.Namespace) -> int:
    from comanip.cli.urdf import scenario_from_args
    from comanip.scenario import check_duration

    scenario = scenario_from_args(args)
    if args.duration is not None:  # as run.duration: at most a day, at least one control period
        check_duration(args.duration, scenario.run.dt, option="--duration")
    out, _, json_path, json_opt = _outputs(args, scenario)
    start_ns = parse_start_time(args.start_time) if args.start_time is not None else None

    from comanip.sim.simulate import simulate

    kwargs = {} if start_ns is None else {"start_time_ns": start_ns}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ComanipWarning)
        result = simulate(scenario, out=out, duration=args.duration, progress=None if not args.quiet else False,
                          keep_recording=False, **kwargs)
    for w in caught:
        print(f"comanip: warning: {w.message}", file=sys.stderr)
    rtf = result.real_time_factor
    print(f"{scenario.name}: {result.status}, {result.rows * scenario.run.dt:g} s simulated in "
          f"{result.wall_time:.2f} s ({rtf:.1f}× real time)")
    if result.error:
        print(f"  {result.error}", file=sys.stderr)
    if result.metrics is not None:
        print(result.metrics.table())
    if result.log_path is not None:
        print(f"log: {result.log_path}")
    if json_path is not None:
        payload = {
            "scenario": scenario.name,
            "status": result.status,
            "error": result.error,
            "real_time_factor": rtf if math.isfinite(rtf) else None,
            "wall_time_s": result.wall_time,
            "metrics": result.metrics.to_dict() if result.metrics else None,
        }
        write_json(json_path, payload, json_opt)
    return exit_code(result.status, result.stop_signal)


def register(sub: Subcommands) -> None:
    p = sub.add_parser(
        "check",
        help="describe a robot model, or say why it is refused",
        description="Load a planar URDF with one passive joint and print what comanip makes of it: active "
        "and passive joints, motion plane, interaction frame, hanging equilibrium, controllability over the "
        "workspace and the defaults a run would take.",
    )
    add_robot_arguments(p)
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=_check)

    p = sub.add_parser(
        "simulate",
        help="run a co-manipulation scenario (default: the paper's)",
        description="Simulate a co-manipulation run: operator, force sensor, controller (OTG, IK, "
        "feedforward, LQR) and plant. With no scenario, runs the paper's section 4.5 scenario on the "
        "penducobot. Output paths are checked before the run starts. Exit code 0 when the run completes, "
        "1 when it diverges, 2 for a refused input, 130 / 143 when SIGINT / SIGTERM stops it (its log is "
        "finished all the same).",
    )
    p.add_argument("scenario", metavar="SCENARIO", nargs="?", help="a scenario TOML file")
    p.add_argument("--out", metavar="FILE.mcap",
                   help="write the run's log (MCAP, for Foxglove/Lichtblick); written as FILE.mcap.part and "
                   "renamed when the run ends: an existing FILE.mcap is overwritten then, and kept if the run "
                   "is refused before it starts (default: the scenario's output.mcap)")
    p.add_argument("--duration", metavar="S", type=float, help="simulated time [s] (overrides run.duration)")
    p.add_argument("--json", metavar="METRICS.json",
                   help="write the metrics as JSON when the run ends (an existing file is overwritten; "
                   "default: the scenario's output.json)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                   help="set a scenario key (repeatable), over the scenario file or the --urdf defaults: "
                   "--set controller.schedule_tol=0.3 --set run.dt=0.002")
    p.add_argument("--start-time", metavar="TIME",
                   help="the log's time of simulated t = 0: an ISO 8601 date and time (2024-05-01T14:30:00Z; "
                   "local time without a zone) or seconds since the Unix epoch (default: the wall clock when "
                   "the run starts)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    add_backend_argument(p)
    p.allow_negative_values("--out", "--duration", "--json", "--set", "--start-time")  # --duration -1: refused
    add_simulate_arguments(p)
    p.set_defaults(func=_simulate)
