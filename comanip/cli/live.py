"""``comanip live``: push the simulated robot yourself from Foxglove or Lichtblick, in real time.

``comanip live [SCENARIO] [--urdf URDF --passive … --handle … --lock …] [--port 8765] [--host 127.0.0.1]
[--duration S] [--out run.mcap] [--layout live.json]`` runs :class:`comanip.live.LiveSession`: the scenario's
controller at its control rate against the simulated robot, served over a Foxglove WebSocket. The server binds
to localhost by default; ``--host 0.0.0.0`` opens it to the network (anyone who reaches the port can push the
robot). Ctrl-C (or SIGTERM) stops the robot smoothly, finishes the log and exits 0.

Importing this module imports neither Pinocchio nor numpy (``--help`` stays quick).
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from comanip.cli.args import add_backend_argument, add_simulate_arguments, check_output_file

if TYPE_CHECKING:
    from comanip.cli import Subcommands

__all__ = ["register"]

_CONNECT = """\
  1. open Foxglove or Lichtblick: Open connection -> Foxglove WebSocket -> {url}
  2. import the live layout (Layouts -> Import from file){layout}
  3. push: the Teleop panel (arrows: {gain:g} N along e1 / e2 per press), or publish {{"x": N, "y": N}} [N] on
     /comanip/operator_force; above {threshold:g} N the robot follows, release and it stops
  parameters (v0, thresholds, hysteresis, eps_r, eps_f) in the Parameters panel: taken at the next stop
  Ctrl-C stops the robot smoothly{log}"""


def _live(args: argparse.Namespace) -> int:
    from comanip.cli.urdf import scenario_from_args
    from comanip.live import LiveSession
    from comanip.log import finish_on_signals, ignore_signals_after_stop
    from comanip.log.layout import layout_text, live_layout

    out = check_output_file(args.out, "--out") if args.out else None
    if args.duration is not None:
        from comanip.scenario import check_duration

        check_duration(args.duration, 1e-3, option="--duration")
    layout = check_output_file(args.layout, "--layout") if args.layout else None
    scenario = scenario_from_args(args)
    # --backend picks the controller (through the scenario) and the real-time loop: the compiled loop with the
    # native controller
    session = LiveSession(scenario, host=args.host, port=args.port, out=out, state_rate=args.state_rate,
                          loop=args.backend or "auto")
    if layout is not None:
        arm = session.arm
        layout.write_text(layout_text(live_layout(arm.joint_names, arm.active_names, arm.passive_name,
                                                  teleop_gain=session.operator.teleop_gain)), encoding="utf-8")
    def started(live: LiveSession) -> None:
        print(f"comanip live: {scenario.name} at {1 / scenario.run.dt:g} Hz, serving {live.url}", file=sys.stderr)
        print(_CONNECT.format(url=live.url, gain=live.operator.teleop_gain,
                              threshold=scenario.controller.threshold_pos,
                              layout=f": {layout}" if layout else " (comanip live --layout FILE.json writes it)",
                              log=f"; the session is recorded to {out}" if out else ""), file=sys.stderr)
        if args.host in ("127.0.0.1", "localhost", "::1"):
            print("  (this machine only: --host 0.0.0.0 opens it to the network)", file=sys.stderr)
        else:
            print(f"comanip live: warning: listening on {args.host}: anyone who reaches port {live.port} can push "
                  "the robot", file=sys.stderr)

    with ignore_signals_after_stop(until_exit=True), finish_on_signals(None) as stop:
        # the log is opened by the session's run; the handlers are this block's, so Ctrl-C is a smooth stop
        stats = session.run(args.duration, stop_requested=lambda: stop.requested, on_start=started)
    print(stats.table())
    dropped = session.operator.dropped_total
    print(f"operator         {session.operator.accepted} force samples taken, {dropped} messages dropped"
          + (f" ({dict(session.operator.dropped)})" if dropped else ""))
    if out is not None:
        print(f"log: {out}")
    return 0 if stats.status == "completed" else 1


def register(sub: Subcommands) -> None:
    p = sub.add_parser(
        "live",
        help="push the simulated robot yourself from Foxglove or Lichtblick, in real time",
        description="Run the controller in real time against the simulated robot and serve it over a Foxglove "
        "WebSocket (foxglove-sdk): the viewer's user is the operator (client topic /comanip/operator_force, "
        "JSON {\"x\": N, \"y\": N}, or the Teleop panel), the parameters panel sets v0, the thresholds, the "
        "hysteresis, eps_r and eps_f (taken at the next stop). --backend native runs the compiled controller "
        "and the compiled real-time loop (a C++ thread; auto: when the controller is native), python both in "
        "Python. Binds to localhost unless --host says otherwise. "
        "Ctrl-C stops the robot smoothly, finishes the log and exits 0.",
    )
    p.add_argument("scenario", metavar="SCENARIO", nargs="?", help="a scenario TOML file (default: the paper's)")
    p.add_argument("--port", type=int, default=8765, help="the WebSocket port (default 8765)")
    p.add_argument("--host", default="127.0.0.1",
                   help="the address to listen on (default 127.0.0.1: this machine only; 0.0.0.0 opens it to the "
                   "network)")
    p.add_argument("--duration", metavar="S", type=float, help="end after S seconds (default: until Ctrl-C)")
    p.add_argument("--out", metavar="FILE.mcap", help="record the session (the log format of simulate)")
    p.add_argument("--layout", metavar="FILE.json", help="write the live layout for this robot (to import)")
    p.add_argument("--state-rate", metavar="HZ", type=float, default=50.0,
                   help="rate of /comanip/state to the viewer (default 50 Hz)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                   help="set a scenario key (repeatable): --set controller.v0=0.15")
    add_backend_argument(p)
    p.allow_negative_values("--out", "--duration", "--set", "--layout")
    add_simulate_arguments(p)
    p.set_defaults(func=_live)
