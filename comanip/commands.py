"""Subcommands about robot models and runs: ``comanip check`` and ``comanip simulate``.

Also the robot options shared by every command that loads a URDF (``URDF``, ``--passive``, ``--handle``,
``--handle-offset``, ``--lock``), and the checks of output paths that every command runs before its work.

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
from typing import TYPE_CHECKING, Any

from comanip.data import penducobot_urdf, resolve_urdf, shipped_urdfs
from comanip.exceptions import ComanipWarning, InvalidParameter, OutputPathError
from comanip.scenario import Scenario, parse_angle

if TYPE_CHECKING:
    from comanip.cli import CommandParser
    from comanip.robot import PlanarArm

__all__ = [
    "OPERATORS",
    "SIMULATE_OPTIONS",
    "add_robot_arguments",
    "add_simulate_arguments",
    "arm_from_args",
    "check_output_dir",
    "check_output_file",
    "exit_code",
    "parse_angles",
    "parse_floats",
    "parse_start_time",
    "register",
    "urdf_options_given",
]

# the operators of a default scenario (comanip.defaults.OPERATORS; kept here so that --help imports no numpy)
OPERATORS = ("sine", "goal")

SIMULATE_OPTIONS = (("--urdf", "urdf"), ("--passive", "passive"), ("--handle", "handle"),
                     ("--handle-offset", "handle_offset"), ("--lock", "lock"), ("--operator", "operator"))


def parse_angles(text: str) -> list[float]:
    """Comma-separated angles in radians, or in degrees with a ``deg`` suffix: ``"-45deg,0.3"``."""
    return [parse_angle("angle", item) for item in text.split(",")]


def parse_floats(text: str, what: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise InvalidParameter(what, text, "comma-separated numbers, e.g. 0,0,0.1") from None


def _shipped_names() -> str:
    return ", ".join(shipped_urdfs())


# --------------------------------------------------------------------------- #
# output paths, checked before a run                                          #
# --------------------------------------------------------------------------- #
def _first_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_output_file(path: str | os.PathLike[str], option: str) -> Path:
    """Refuse, before any work, an output file that could not be written at the end.

    The file may exist (it is replaced); its directory must exist and be writable, and neither the file nor
    its temporary ``<path>.part`` may be a directory. ``option`` names where the path came from (``--out``,
    ``output.mcap (in my.toml)``).

    Raises:
        OutputPathError: what is wrong and what to do instead.
    """
    p = Path(path)
    if p.is_dir():
        raise OutputPathError(option, p, f"it is a directory; name a file, e.g. {str(p / 'run.mcap')!r}")
    parent = p.parent
    if not parent.is_dir():
        existing = _first_existing(parent)
        if existing.is_dir():
            raise OutputPathError(option, p, f"directory {str(parent)!r} does not exist; create it first "
                                  f"(mkdir -p {parent}) or choose another path")
        raise OutputPathError(option, p, f"{str(existing)!r} is a file, not a directory")
    if not os.access(parent, os.W_OK):
        raise OutputPathError(option, p, f"directory {str(parent)!r} is not writable")
    part = p.with_name(p.name + ".part")
    if part.is_dir():
        raise OutputPathError(option, p, f"its temporary file {str(part)!r} is a directory; remove it")
    return p


def check_output_dir(path: str | os.PathLike[str], option: str) -> Path:
    """Refuse, before any work, an output directory that could not be created (or is a file).

    Raises:
        OutputPathError: what is wrong.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputPathError(option, p, "it is a file, not a directory; name a directory (created if missing)")
    existing = _first_existing(p)
    if not existing.is_dir():
        raise OutputPathError(option, p, f"{str(existing)!r} is a file, not a directory")
    if not os.access(existing, os.W_OK):
        raise OutputPathError(option, p, f"directory {str(existing)!r} is not writable")
    return p


def _same_file(a: Path, b: Path) -> bool:
    return os.path.abspath(a) == os.path.abspath(b)


# --------------------------------------------------------------------------- #
# robots                                                                       #
# --------------------------------------------------------------------------- #
def add_robot_arguments(parser: CommandParser, *, urdf_required: bool = False) -> None:
    """The options that say which robot to load."""
    what = f"the robot's URDF file, or a shipped robot's name ({_shipped_names()})"
    if urdf_required:
        parser.add_argument("urdf", metavar="URDF", help=what)
    else:
        parser.add_argument("urdf", metavar="URDF", nargs="?", help=what + " (default: the penducobot)")
    parser.add_argument("--passive", metavar="NAME", help="the passive (load) joint (default: the one with effort 0)")
    parser.add_argument("--handle", metavar="FRAME", default="handle", help="the interaction frame (default: handle)")
    parser.add_argument(
        "--handle-offset", metavar="X,Y,Z", help="offset [m] of the interaction point in the handle frame"
    )
    parser.add_argument("--lock", metavar="NAME[,NAME…]", help="joints to lock at their neutral position")
    parser.allow_negative_values("--passive", "--handle", "--handle-offset", "--lock")  # --handle-offset -0.1,0,0


def arm_from_args(args: argparse.Namespace) -> PlanarArm:
    """Build the arm that the robot options describe (``URDF``: a path or a shipped robot's name)."""
    from comanip.robot import PlanarArm

    path = resolve_urdf(args.urdf) if args.urdf else penducobot_urdf()
    offset = parse_floats(args.handle_offset, "--handle-offset") if args.handle_offset else None
    lock = [n for n in (args.lock or "").split(",") if n]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ComanipWarning)
        arm = PlanarArm.from_urdf(path, passive=args.passive, handle=args.handle, handle_offset=offset, lock=lock)
    for w in caught:
        print(f"comanip: warning: {w.message}", file=sys.stderr)
    return arm


def path_of(args: argparse.Namespace) -> str:
    return str(resolve_urdf(args.urdf) if args.urdf else penducobot_urdf())


def _check(args: argparse.Namespace) -> int:
    from comanip.analysis import check_report
    from comanip.anyarm_commands import format_report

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


def _write_json(path: Path, payload: dict, option: str) -> None:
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
    if out_p is not None and js_p is not None and _same_file(out_p, js_p):
        raise OutputPathError(js_opt, js_p, f"it is also the log's path ({out_opt}); choose two files")
    return out_p, out_opt, js_p, js_opt


def parse_setting(text: str) -> tuple[str, Any]:
    """``--set section.key=VALUE``: the key and its value read as TOML (``0.3``, ``true``, ``[1, 2]``, ``"a"``),
    or as plain text when it is not TOML (``--set robot.urdf=crane_3dof``)."""
    from comanip.scenario import tomllib

    key, sep, value = text.partition("=")
    if not sep or "." not in key.strip():
        raise InvalidParameter("--set", text, "section.key=VALUE, e.g. --set controller.schedule_tol=0.3")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):  # not TOML, or nested too deep for the parser
        parsed = value.strip()
    return key.strip(), parsed


def _simulate(args: argparse.Namespace) -> int:
    from comanip.log import ignore_signals_after_stop

    # once a signal stopped the run, later ones cannot cut its log, the results printed or --json short
    with ignore_signals_after_stop():
        code = _run_simulate(args)
        sys.stdout.flush()
        return code


def _run_simulate(args: argparse.Namespace) -> int:
    from comanip.scenario import check_duration, load_scenario, paper_scenario_path

    if urdf_options_given(args):
        from comanip.anyarm_commands import simulate_urdf_scenario

        scenario = simulate_urdf_scenario(args)
    else:
        scenario = load_scenario(args.scenario or paper_scenario_path())
    if args.set:
        scenario = scenario.with_values(dict(parse_setting(text) for text in args.set))
    if args.backend is not None:
        scenario = scenario.with_values({"controller.backend": args.backend})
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
        _write_json(json_path, payload, json_opt)
    return exit_code(result.status, result.stop_signal)


def add_simulate_arguments(parser: CommandParser) -> None:
    """The ``simulate`` options for a default scenario on any URDF (``--urdf`` and the robot's names)."""
    g = parser.add_argument_group("default scenario on any URDF (instead of SCENARIO)")
    g.add_argument("--urdf", metavar="URDF", help=f"a URDF file or a shipped robot's name ({_shipped_names()})")
    g.add_argument("--passive", metavar="NAME", help="the passive (load) joint (default: the one with effort 0)")
    g.add_argument("--handle", metavar="FRAME", help="the interaction frame (default: handle)")
    g.add_argument("--handle-offset", metavar="X,Y,Z", help="offset [m] of the interaction point in that frame")
    g.add_argument("--lock", metavar="NAME[,NAME…]", help="joints to lock at their neutral position")
    g.add_argument("--operator", choices=OPERATORS, help="sine (default) or goal (a virtual operator)")
    # "--handle-offset -0.1,0,0" (and every other option of the parser that takes a value)
    parser.allow_negative_values("--urdf", "--passive", "--handle", "--handle-offset", "--lock", "--operator")


def add_backend_argument(parser: CommandParser) -> None:
    """``--backend``: the controller's implementation, over the scenario's ``controller.backend``."""
    parser.add_argument("--backend", choices=("auto", "python", "native"),
                        help="the controller's implementation: python (plain numpy), native (compiled) or auto "
                        "(native when built; default: the scenario's controller.backend, else auto)")


def urdf_options_given(args: argparse.Namespace) -> bool:
    """Some option of :func:`add_simulate_arguments` was given (then
    :func:`comanip.anyarm_commands.simulate_urdf_scenario` applies)."""
    return any(getattr(args, attr, None) for _, attr in SIMULATE_OPTIONS)


def register(sub: argparse._SubParsersAction) -> None:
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
