"""Subcommands about robot models: ``comanip check``.

Also the robot options shared by every command that loads a URDF (``URDF``, ``--passive``, ``--handle``,
``--handle-offset``, ``--lock``).
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings

from comanip.data import penducobot_urdf, shipped_urdfs
from comanip.exceptions import ComanipWarning, InvalidParameter
from comanip.robot import PlanarArm
from comanip.scenario import Scenario, parse_angle

__all__ = ["add_robot_arguments", "arm_from_args", "load_arm", "parse_angles", "register"]

def parse_angles(text: str) -> list[float]:
    """Comma-separated angles in radians, or in degrees with a ``deg`` suffix: ``"-45deg,0.3"``."""
    return [parse_angle("angle", item) for item in text.split(",")]


def _floats(text: str, what: str) -> list[float]:
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise InvalidParameter(what, text, "comma-separated numbers, e.g. 0,0,0.1") from None


def add_robot_arguments(parser: argparse.ArgumentParser, *, urdf_required: bool = False) -> None:
    """The options that say which robot to load."""
    if urdf_required:
        parser.add_argument("urdf", metavar="URDF", help="the robot's URDF file")
    else:
        parser.add_argument("urdf", metavar="URDF", nargs="?", help="the robot's URDF file (default: the penducobot)")
    parser.add_argument("--passive", metavar="NAME", help="the passive (load) joint (default: the one with effort 0)")
    parser.add_argument("--handle", metavar="FRAME", default="handle", help="the interaction frame (default: handle)")
    parser.add_argument(
        "--handle-offset", metavar="X,Y,Z", help="offset [m] of the interaction point in the handle frame"
    )
    parser.add_argument("--lock", metavar="NAME[,NAME…]", help="joints to lock at their neutral position")


def arm_from_args(args: argparse.Namespace) -> PlanarArm:
    """Build the arm that the robot options describe."""
    path = args.urdf or penducobot_urdf()
    offset = _floats(args.handle_offset, "--handle-offset") if args.handle_offset else None
    lock = [n for n in (args.lock or "").split(",") if n]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ComanipWarning)
        arm = PlanarArm.from_urdf(path, passive=args.passive, handle=args.handle, handle_offset=offset, lock=lock)
    for w in caught:
        print(f"comanip: warning: {w.message}", file=sys.stderr)
    return arm


def load_arm(scenario: Scenario, *, urdf: str | None = None, xml: str | None = None,
             source: str | None = None) -> PlanarArm:
    """The arm a scenario's ``[robot]`` names (or ``urdf``/``xml`` with the same passive/handle/lock options).

    ``urdf`` is a shipped robot's name (``penducobot``) or a path, relative to the scenario's folder.
    """
    r = scenario.robot
    kwargs = dict(passive=r.passive, handle=r.handle, handle_offset=r.handle_offset, lock=list(r.lock))
    if xml is not None:
        return PlanarArm.from_xml(xml, source=source or "<xml>", **kwargs)
    name = urdf or r.urdf
    shipped = shipped_urdfs()
    path = shipped[name] if name in shipped else scenario.resolve(name)
    return PlanarArm.from_urdf(path, **kwargs)


def _check(args: argparse.Namespace) -> int:
    from comanip.anyarm_commands import check_report, format_report

    arm = arm_from_args(args)
    report = check_report(arm, source=path_of(args))
    print(json.dumps(report, indent=2, allow_nan=False) if args.json else format_report(report, arm.summary()))
    return 0


def path_of(args: argparse.Namespace) -> str:
    return str(args.urdf or penducobot_urdf())


def _simulate(args: argparse.Namespace) -> int:
    from comanip.anyarm_commands import simulate_urdf_scenario, urdf_options_given
    from comanip.scenario import load_scenario, paper_scenario_path
    from comanip.sim.simulate import simulate

    if urdf_options_given(args):
        scenario = simulate_urdf_scenario(args)
    else:
        scenario = load_scenario(args.scenario or paper_scenario_path())
    if args.out is None and scenario.output.mcap:
        args.out = scenario.output.mcap
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ComanipWarning)
        result = simulate(scenario, out=args.out, duration=args.duration, progress=None if not args.quiet else False)
    for w in caught:
        print(f"comanip: warning: {w.message}", file=sys.stderr)
    rtf = result.real_time_factor
    print(f"{scenario.name}: {result.status}, {result.recording.count * scenario.run.dt:g} s simulated in "
          f"{result.wall_time:.2f} s ({rtf:.1f}× real time)")
    if result.error:
        print(f"  {result.error}", file=sys.stderr)
    if result.metrics is not None:
        print(result.metrics.table())
    if result.log_path is not None:
        print(f"log: {result.log_path}")
    json_path = args.json or scenario.output.json
    if json_path:
        payload = {
            "scenario": scenario.name,
            "status": result.status,
            "error": result.error,
            "real_time_factor": rtf,
            "wall_time_s": result.wall_time,
            "metrics": result.metrics.to_dict() if result.metrics else None,
        }
        with open(json_path, "w") as f:
            json.dump(payload, f, indent=2, allow_nan=False)
    return {"completed": 0, "interrupted": 130}.get(result.status, 1)


def register(sub: argparse._SubParsersAction) -> None:
    from comanip.anyarm_commands import add_simulate_arguments

    p = sub.add_parser(
        "check",
        help="describe a robot model, or say why it is refused",
        description="Load a planar URDF with one passive joint and print what comanip makes of it: active "
        "and passive joints, motion plane, interaction frame, hanging equilibrium.",
    )
    add_robot_arguments(p)
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=_check)

    p = sub.add_parser(
        "simulate",
        help="run a co-manipulation scenario (default: the paper's)",
        description="Simulate a co-manipulation run: operator, force sensor, controller (OTG, IK, "
        "feedforward, LQR) and plant. With no scenario, runs the paper's section 4.5 scenario on the "
        "penducobot.",
    )
    p.add_argument("scenario", metavar="SCENARIO", nargs="?", help="a scenario TOML file")
    p.add_argument("--out", metavar="FILE.mcap", help="write the run's log (MCAP, for Foxglove/Lichtblick)")
    p.add_argument("--duration", metavar="S", type=float, help="simulated time [s] (overrides run.duration)")
    p.add_argument("--json", metavar="METRICS.json", help="write the metrics as JSON")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    add_simulate_arguments(p)
    p.set_defaults(func=_simulate)
