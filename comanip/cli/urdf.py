"""Any planar URDF from the command line: what ``comanip check`` reports and ``comanip simulate --urdf`` runs.

``comanip check URDF [--passive NAME] [--handle FRAME] [--lock NAME[,NAME…]]`` prints
:func:`comanip.analysis.check_report` (with :func:`format_report`, or as JSON): the joints, the plane, the
interaction frame, the hanging equilibrium, the IK the controller would use, controllability over the workspace
(:func:`comanip.analysis.workspace_controllability`) and the defaults a run would take. An unsupported robot
raises the foundation's specific error, which the CLI prints in one line (exit code 2).

``comanip simulate --urdf URDF [--passive NAME] [--handle FRAME] [--handle-offset X,Y,Z] [--lock …]
[--operator sine|goal]`` runs :func:`comanip.scenario.defaults.default_scenario` on that robot
(:func:`simulate_urdf_scenario` builds it from the parsed arguments; :func:`add_simulate_arguments`, defined in
:mod:`comanip.cli.run` so that the parser is built without numpy, adds the options to the ``simulate`` parser).
"""

from __future__ import annotations

import argparse
import math
import warnings
from typing import Any

from comanip.cli.args import (
    SIMULATE_OPTIONS,
    add_simulate_arguments,
    parse_floats,
    parse_setting,
    urdf_options_given,
)
from comanip.exceptions import ComanipError, ComanipWarning, InvalidParameter
from comanip.scenario import Scenario
from comanip.scenario.defaults import default_scenario

__all__ = [
    "add_simulate_arguments",
    "format_report",
    "scenario_from_args",
    "simulate_urdf_scenario",
    "urdf_options_given",
]

_DEFAULT_DT = 1e-3  # [s] the control period of simulate --urdf's default scenario (--set run.dt=... changes it)


def format_report(report: dict[str, Any], summary: str | None = None) -> str:
    """The text of ``comanip check``: ``summary`` (:meth:`PlanarArm.summary`) and the report's other lines."""
    heq = report["hanging_equilibrium"]
    lines = [summary] if summary else [
        f"robot        {report['robot']}  (from {report['source']})",
        f"joints       active {', '.join(report['active_joints'])}; passive {report['passive_joint']}",
        f"handle       frame {report['handle_frame']!r}",
    ]
    if report["unlimited_effort"]:
        lines.append(f"unlimited    {', '.join(report['unlimited_effort'])}: URDF effort 0, taken as unlimited "
                     "(no torque saturation)")
    ws = "; ".join(f"{w['joint']} {w['lower_deg']:.1f}° … {w['upper_deg']:.1f}°"
                   + ("" if w["from"] == "urdf" else " (default: URDF limits zero or missing)")
                   for w in report["workspace"])
    lines.append(f"workspace    {ws}")
    qs = ", ".join(f"{n} {math.degrees(x):.2f}°" for n, x in zip(report["joint_names"], heq["q"]))
    lines.append(
        f"equilibrium  at {qs}: load hanging, {'stable' if heq['stable'] else 'UNSTABLE'} "
        f"(∂²V/∂q_p² = {heq['stiffness']:.4g} N·m/rad, swing {heq['swing_frequency']:.3g} rad/s), holding torque "
        + ", ".join(f"{t:.4g}" for t in heq["active_torque"]) + " N·m"
    )
    lines.append(f"IK           {report['ik']}")
    c = report["controllability"]
    where = ", ".join(f"{k} {v:.1f}°" for k, v in c["where"].items())
    verdict = ("controllable everywhere" if c["uncontrollable"] == 0
               else f"NOT controllable at {c['uncontrollable']} configurations"
               + ("" if c["not_stabilizable"] == 0 else f" ({c['not_stabilizable']} not stabilisable)"))
    lines.append(
        f"control      {verdict} over the workspace ({c['method']}); smallest PBH margin {c['min_margin']:.3g} "
        f"at {where} (median {c['median_margin']:.3g}"
        + (f"; {c['below_warning']} under {c['warn_below']:g}" if c["below_warning"] else "") + ")"
    )
    d = report["defaults"]
    lines.append(
        f"defaults     V0 {d['v0']:.3g} m/s, LQR bandwidth {d['bandwidth']:.3g} rad/s on effective inertias "
        + ", ".join(f"{j:.4g}" for j in d["effective_inertia"]) + " kg·m², "
        f"gain schedule {d['schedule_points']} points per active joint (multilinear interpolation)"
    )
    return "\n".join(lines)


def simulate_urdf_scenario(args: argparse.Namespace) -> Scenario:
    """The default scenario the ``simulate`` options describe (:func:`comanip.scenario.defaults.default_scenario`).

    Raises:
        ComanipError: ``--urdf`` together with a SCENARIO file, robot options without ``--urdf``, or whatever
            the robot's model refuses.
    """
    urdf = getattr(args, "urdf", None)
    robot_opts = [o for o, a in SIMULATE_OPTIONS[1:] if getattr(args, a, None)]
    if urdf is None:
        raise ComanipError(f"{', '.join(robot_opts) or 'these options'} need --urdf URDF (or put them in a "
                           "scenario file's [robot] section)")
    if getattr(args, "scenario", None):
        raise ComanipError(f"give either a scenario file ({args.scenario}) or --urdf {urdf}, not both; to run a "
                           "scenario on another robot, set [robot] urdf in the scenario file")
    offset = parse_floats(args.handle_offset, "--handle-offset") if getattr(args, "handle_offset", None) else None
    if offset is not None and len(offset) != 3:
        raise InvalidParameter("--handle-offset", args.handle_offset, "three numbers X,Y,Z [m]")
    lock = [n.strip() for n in (getattr(args, "lock", None) or "").split(",") if n.strip()]
    duration = getattr(args, "duration", None)
    if duration is not None:  # refused here by its own name, not as the default scenario's run.duration
        from comanip.scenario import check_duration

        check_duration(duration, _DEFAULT_DT, option="--duration")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        return default_scenario(
            urdf, passive=getattr(args, "passive", None), handle=getattr(args, "handle", None) or "handle",
            handle_offset=offset, lock=lock, operator=getattr(args, "operator", None) or "sine",
            duration=duration, dt=_DEFAULT_DT,
        )


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The scenario a run command's options describe (``simulate``, ``live``): the SCENARIO file, the paper's, or
    ``--urdf``'s default scenario, with ``--set`` and ``--backend`` applied."""
    from comanip.scenario import load_scenario, paper_scenario_path

    scenario = simulate_urdf_scenario(args) if urdf_options_given(args) else load_scenario(
        args.scenario or paper_scenario_path())
    values = dict(parse_setting(text) for text in args.set or ())
    if args.backend is not None:
        values["controller.backend"] = args.backend
    return scenario.with_values(values) if values else scenario
