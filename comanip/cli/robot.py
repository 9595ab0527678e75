"""``comanip serve-plant`` and ``comanip run --robot``: the controller and the robot in two processes, over UDP.

``comanip serve-plant [SCENARIO | --urdf …] --port P [--host 127.0.0.1] [--duration S]`` runs
:class:`comanip.link.PlantServer`: the simulated robot of ``simulate`` (plant, sensor, operator) behind the link,
paced in real time. ``comanip run --robot udp://HOST:PORT [SCENARIO …] [--out run.mcap] [--duration S] [--json
M.json]`` runs :func:`comanip.link.run_robot`: the scenario's controller in the real-time loop against that robot,
logging the MCAP of a simulated run; its JSON has the metrics under the keys of ``simulate --json`` and the loop's
and the link's figures under ``loop`` (``loop.backend``: ``native``, the compiled loop and port, with the native
controller when it is built; ``python`` otherwise: ``--backend`` picks).

Importing this module imports neither Pinocchio nor numpy (``--help`` stays quick).
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import TYPE_CHECKING

from comanip.cli.args import add_backend_argument, add_simulate_arguments, check_output_file

if TYPE_CHECKING:
    from comanip.cli import CommandParser, Subcommands

__all__ = ["register"]


def _check_duration(args: argparse.Namespace) -> None:
    if args.duration is not None:
        from comanip.scenario import check_duration

        check_duration(args.duration, 1e-3, option="--duration")


def _serve_plant(args: argparse.Namespace) -> int:
    from comanip.cli.run import write_json
    from comanip.cli.urdf import scenario_from_args
    from comanip.link import PlantServer

    _check_duration(args)
    json_path = check_output_file(args.json, "--json") if args.json else None
    scenario = scenario_from_args(args)
    with PlantServer(scenario, host=args.host, port=args.port, watchdog_periods=args.watchdog,
                     grace=args.grace) as server:
        print(f"comanip serve-plant: {scenario.name} at {1 / scenario.run.dt:g} Hz, listening on "
              f"udp://{server.host}:{server.port}", file=sys.stderr, flush=True)
        stats = server.run(args.duration)
    print(f"robot side: {stats.status}; {stats.periods} periods stepped ({stats.periods * scenario.run.dt:.3f} s), "
          f"{stats.held_periods} holding; commands {stats.received} received, {stats.lost} lost, {stats.duplicate} "
          f"duplicated, {stats.late} late, {stats.invalid} invalid; watchdog {stats.watchdog_trips} times "
          f"({stats.watchdog_periods} periods at zero torque)")
    if stats.error:
        print(f"  {stats.error}", file=sys.stderr)
    if json_path is not None:
        write_json(json_path, {"scenario": scenario.name, **stats.to_dict()}, "--json")
    return 1 if stats.status in ("diverged", "waiting") else 0


def _run(args: argparse.Namespace) -> int:
    from comanip.cli.run import exit_code, write_json
    from comanip.cli.urdf import scenario_from_args
    from comanip.link import run_robot
    from comanip.log import finish_on_signals, ignore_signals_after_stop

    _check_duration(args)
    out = check_output_file(args.out, "--out") if args.out else None
    json_path = check_output_file(args.json, "--json") if args.json else None
    scenario = scenario_from_args(args)
    with ignore_signals_after_stop(until_exit=True), finish_on_signals(None) as stop:
        result = run_robot(scenario, args.robot, out=out, duration=args.duration, backend=args.backend,
                           spin=args.spin, priority=args.priority, timeout_periods=args.timeout_periods,
                           connect_timeout=args.connect_timeout,
                           stop_requested=lambda: stop.requested)
        s = result.loop
        print(f"{scenario.name} against {args.robot}: {result.status}, {s.sim_time:g} s in {s.wall_time:.2f} s "
              f"({s.backend} loop and link)")
        print(s.table())
        k = result.link
        print(f"link             {k.sent} commands sent, {k.received} measurements received: {k.lost} lost, "
              f"{k.duplicate} duplicated, {k.late} late, {k.invalid} invalid; RTT p50 {k.rtt_p50 * 1e6:.0f} us, "
              f"p99 {k.rtt_p99 * 1e6:.0f} us; sensor faults {k.faults} ({k.fault_periods} periods)")
        if result.metrics is not None:
            print(result.metrics.table())
        if out is not None:
            print(f"log: {out}")
        if json_path is not None:
            rtf = s.real_time_ratio
            write_json(json_path, {
                "scenario": scenario.name, "robot": args.robot, "status": result.status, "error": None,
                "real_time_factor": rtf if math.isfinite(rtf) else None, "wall_time_s": s.wall_time,
                "metrics": result.metrics.to_dict() if result.metrics else None,
                "loop": result.loop_figures(), "link": k.to_dict(),
            }, "--json")
        sys.stdout.flush()
    return exit_code(result.status)


def _scenario_arguments(p: CommandParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO", nargs="?", help="a scenario TOML file (default: the paper's)")
    p.add_argument("--duration", metavar="S", type=float, help="end after S seconds of wall clock")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                   help="set a scenario key (repeatable): --set controller.v0=0.15")


def register(sub: Subcommands) -> None:
    p = sub.add_parser(
        "serve-plant",
        help="serve the simulated robot over UDP, paced in real time (the robot side of comanip run --robot)",
        description="The simulated robot of a scenario (the nonlinear plant, force sensor and operator of "
        "comanip simulate) behind the UDP robot link, paced in real time: HOLDING until the first command, then "
        "the newest command applied each period, zero torque after --watchdog periods without one. Ends on the "
        "controller's HOLD, after the watchdog and --grace seconds, or after --duration. Exit code 0 when it "
        "ends so, 1 when the plant diverged or no controller came, 2 for a refused input or peer.",
    )
    _scenario_arguments(p)
    p.add_argument("--port", type=int, required=True, help="the UDP port to listen on (0: a free one, printed)")
    p.add_argument("--host", default="127.0.0.1", help="the address to listen on (default 127.0.0.1)")
    p.add_argument("--watchdog", metavar="N", type=int, default=100,
                   help="periods without a command before zero torque (default 100)")
    p.add_argument("--grace", metavar="S", type=float, default=1.0,
                   help="seconds of watchdog before the server ends (default 1)")
    p.add_argument("--json", metavar="FILE.json", help="write the robot side's counts as JSON at the end")
    p.set_defaults(func=_serve_plant, backend=None)
    p.allow_negative_values("--duration", "--set", "--json")
    add_simulate_arguments(p)

    p = sub.add_parser(
        "run",
        help="run the controller in real time against a robot over UDP (comanip run --robot udp://HOST:PORT)",
        description="Run a scenario's controller in the real-time loop against a robot behind the UDP robot link "
        "(comanip serve-plant, or a robot's driver), logging the MCAP of a simulated run. The JSON has the run's "
        "metrics under the keys of simulate --json and the loop's jitter, missed deadlines, packet counts and RTT "
        "under 'loop'. Exit code 0 when the run completes, 1 when it diverges, 2 for a refused input or robot.",
    )
    _scenario_arguments(p)
    p.add_argument("--robot", metavar="udp://HOST:PORT", required=True, help="the robot side's address")
    p.add_argument("--out", metavar="FILE.mcap", help="write the run's log (the log format of simulate)")
    p.add_argument("--json", metavar="METRICS.json", help="write the metrics and the loop's figures as JSON")
    p.add_argument("--spin", metavar="S", type=float,
                   help="busy-wait before each deadline [s] (default: the loop's, 6e-4 compiled, 1e-4 Python; "
                   "9e-4 at 1 kHz: p99 jitter of tens of microseconds, at the cost of a core)")
    p.add_argument("--priority", metavar="P", type=int,
                   help="the compiled loop thread's scheduling: 1..99 SCHED_FIFO, -20..-1 a nice value, 0 "
                   "unchanged (default 10; refused by the system: unchanged, logged)")
    p.add_argument("--timeout-periods", metavar="N", type=int, default=20,
                   help="periods without a measurement that make a sensor fault: the robot stops (default 20)")
    p.add_argument("--connect-timeout", metavar="S", type=float, default=5.0,
                   help="seconds to wait for the robot's first measurement (default 5)")
    add_backend_argument(p)  # the controller's, and with it the loop's and the link's: compiled with native
    p.set_defaults(func=_run)
    p.allow_negative_values("--duration", "--set", "--out", "--json", "--priority")
    add_simulate_arguments(p)
