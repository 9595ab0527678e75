"""``comanip gains``: the linearisation, LQR gain and closed-loop poles at one equilibrium, for inspection.

Importing this module imports no numpy (the parser is built for ``comanip --help``); the work happens in
:func:`run_gains`.

    comanip gains URDF [--passive NAME] [--handle FRAME] --at ANGLES --Q DIAG --R DIAG [--discrete DT] [--json]

``ANGLES`` are the active joints' angles, comma-separated, in radians or with a ``deg`` suffix
(``--at -45deg``); ``DIAG`` the diagonal weights, comma-separated, on the control-order state
``(q_active…, q_passive, q̇_active…, q̇_passive)`` for ``--Q`` and on the active torques for ``--R``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from typing import TYPE_CHECKING, Any

from comanip.exceptions import ComanipWarning, InvalidParameter

if TYPE_CHECKING:
    from comanip.cli import Subcommands

__all__ = ["SIGN_CONVENTION", "gains_report", "register", "run_gains"]

SIGN_CONVENTION = (
    "U = U_d + K (x - x_d), x = (q_active..., q_passive, qdot_active..., qdot_passive); K = -K_lqr where "
    "python-control's K_lqr is for u = -K_lqr x; A + B K is Hurwitz (Ad + Bd K Schur when discrete)"
)


def register(subparsers: Subcommands) -> argparse.ArgumentParser:
    """Add the ``gains`` subcommand (``set_defaults(func=run_gains)``)."""
    from comanip.cli.args import add_robot_arguments

    p = subparsers.add_parser(
        "gains",
        help="linearise at an equilibrium and print A, B, the LQR gain K and the closed-loop poles",
        description="Linearise the robot at one equilibrium (the load hanging still at the given active "
        "angles) and print the linear model A, B, the LQR gain K and the open- and closed-loop poles, for "
        "inspection. ANGLES are the active joints' angles, comma-separated, in radians or with a deg suffix "
        "(--at -45deg); --Q and --R take the diagonal weights, comma-separated, on the state (q_active..., "
        "q_passive, qdot_active..., qdot_passive) and on the active torques.",
        epilog=(
            "Sign convention: " + SIGN_CONVENTION + ". The equilibrium is the load hanging still below the arm "
            "at the given active angles; the holding torque is the active rows of g(q)."
        ),
    )
    add_robot_arguments(p, urdf_required=True)
    p.add_argument("--at", required=True, metavar="ANGLES",
                   help="active joints' angles, comma-separated, rad or with a deg suffix (e.g. --at -45deg)")
    p.add_argument("--Q", required=True, metavar="DIAG",
                   help="diagonal state weights on (q_active..., q_passive, qdot_active..., qdot_passive)")
    p.add_argument("--R", required=True, metavar="DIAG", help="diagonal input weights, one per active joint")
    p.add_argument("--discrete", type=float, metavar="DT", default=None,
                   help="design on the zero-order-hold model at this control period [s] (default: continuous)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    # argparse takes "-45deg" for an option; let values that start like a number through (--at -45deg)
    p.allow_negative_values("--at", "--Q", "--R", "--discrete")
    p.set_defaults(func=run_gains)
    return p


def _matrix(a: Any) -> list[list[float]]:
    import numpy as np

    return [[float(x) for x in row] for row in np.atleast_2d(a)]


def _poles(p: Any) -> list[list[float]]:
    import numpy as np

    return [[float(z.real), float(z.imag)] for z in np.asarray(p, dtype=complex)]


def gains_report(arm: Any, q_active: list[float], Q: list[float], R: list[float],
                 dt: float | None = None) -> tuple[dict[str, Any], list[str]]:
    """The ``gains`` report as a JSON-ready dict, and the warnings raised on the way."""
    import numpy as np

    from comanip.control.linearize import linearize
    from comanip.control.lqr import lqr

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ComanipWarning)
        lin = linearize(arm, q_active, dt=dt)
        res = lqr(lin, Q, R, discrete=dt is not None)
    msgs = [str(w.message) for w in caught if issubclass(w.category, ComanipWarning)]
    ctrb = lin.controllability
    report: dict[str, Any] = {
        "robot": arm.model.name,
        "state": list(lin.state_names),
        "inputs": list(arm.active_names),
        "sign_convention": SIGN_CONVENTION,
        "equilibrium": {
            "q": {name: float(lin.q0[i]) for i, name in enumerate(arm.joint_names)},
            "q_deg": {name: math.degrees(float(lin.q0[i])) for i, name in enumerate(arm.joint_names)},
            "holding_torque": [float(x) for x in lin.u0],
            "stable": lin.stable_equilibrium,
        },
        "A": _matrix(lin.A),
        "B": _matrix(lin.B),
        "discrete": None if dt is None else {"dt": float(dt), "Ad": _matrix(lin.Ad), "Bd": _matrix(lin.Bd)},
        "Q": [float(x) for x in np.diag(res.Q)],
        "R": [float(x) for x in np.diag(res.R)],
        "K": _matrix(res.K),
        "K_lqr": _matrix(res.K_lqr),
        "riccati_solution": _matrix(res.P),
        "open_loop_poles": _poles(lin.open_loop_poles),
        "closed_loop_poles": _poles(res.poles),
        "controllability": {"margin": ctrb.margin, "rank": ctrb.rank, "n": ctrb.n,
                            "stabilizable": ctrb.stabilizable},
        "riccati_residual": res.riccati_residual(),
        "warnings": msgs,
    }
    return report, msgs


def _fmt_row(values: Any, width: int = 12) -> str:
    return "".join(f"{float(v):>{width}.5g}" for v in values)


def run_gains(args: argparse.Namespace) -> int:
    """Run ``comanip gains``; returns the exit code (a :class:`ComanipError` propagates to the CLI)."""
    from comanip.cli.args import arm_from_args, parse_angles, parse_floats

    arm = arm_from_args(args)
    angles = parse_angles(args.at)
    Q = parse_floats(args.Q, "--Q", "1,1e-11,1e-8,0.1")
    R = parse_floats(args.R, "--R", "1,1e-11,1e-8,0.1")
    dt = args.discrete
    if dt is not None and not (math.isfinite(dt) and dt > 0.0):
        raise InvalidParameter("--discrete", dt, "a control period > 0 [s]")
    report, msgs = gains_report(arm, angles, Q, R, dt)
    for m in msgs:
        print(f"comanip: warning: {m}", file=sys.stderr)
    if args.json:
        print(json.dumps(report, indent=2, allow_nan=False))
        return 0
    names = report["state"]
    eq = report["equilibrium"]
    print(f"robot        {report['robot']}")
    print("equilibrium  " + ", ".join(f"{n} = {d:.6g}°" for n, d in eq["q_deg"].items())
          + f"  ({'stable' if eq['stable'] else 'UNSTABLE'}; holding torque "
          + ", ".join(f"{t:.6g}" for t in eq["holding_torque"]) + " N·m)")
    print("state        (" + ", ".join(names) + ")")
    print("A =")
    for row in report["A"]:
        print("  " + _fmt_row(row))
    print("B =")
    for row in report["B"]:
        print("  " + _fmt_row(row))
    if report["discrete"] is not None:
        print(f"discrete     zero-order hold at dt = {dt:g} s (gains designed on Ad, Bd)")
    print("K =" + ("  (rows: " + ", ".join(report["inputs"]) + ")"))
    for row in report["K"]:
        print("  " + _fmt_row(row))
    print("sign         " + SIGN_CONVENTION)
    print("open loop    " + ", ".join(f"{re_:.5g}{im:+.5g}j" for re_, im in report["open_loop_poles"]))
    label = "closed loop  (z) " if report["discrete"] is not None else "closed loop  "
    print(label + ", ".join(f"{re_:.5g}{im:+.5g}j" for re_, im in report["closed_loop_poles"]))
    c = report["controllability"]
    print(f"controllable rank {c['rank']}/{c['n']}, margin {c['margin']:.3g}")
    return 0
