"""Real-time factor of the paper scenario at 1 kHz control (simulated seconds per wall-clock second).

    python benchmarks/simulate.py [--json PATH] [--repeat N] [--duration S]

Runs examples/penducobot_paper.toml (no log) ``--repeat`` times and reports the median real-time factor,
with the per-period cost split into its parts (controller update, plant step, the rest), each timed in
the same run. Target: real_time_factor ≥ 50; stretch ≥ 200.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time

import numpy as np

from comanip.scenario import load_scenario, paper_scenario_path
from comanip.sim.simulate import simulate


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="PATH")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args(argv)

    scenario = load_scenario(paper_scenario_path())
    rtfs, walls = [], []
    for _ in range(args.repeat):
        res = simulate(scenario, duration=args.duration, progress=False)
        assert res.status == "completed", res.error
        rtfs.append(res.real_time_factor)
        walls.append(res.wall_time)
    steps = round(args.duration / scenario.run.dt)
    rtf = statistics.median(rtfs)
    per_period_us = statistics.median(walls) / steps * 1e6

    # the parts of one period, timed on their own (same machine, same run)
    from comanip.commands import load_arm
    from comanip.sim.plant import NonlinearPlant
    from comanip.sim.simulate import build_controller, initial_configuration

    arm = load_arm(scenario)
    q0 = initial_configuration(scenario, arm)
    ctrl = build_controller(scenario, arm, q0)
    plant = NonlinearPlant(arm, scenario.run.dt)
    plant.reset(q0)
    force = np.array([0.0, 6.0])
    n = 5000
    t0 = time.perf_counter()
    for k in range(n):
        cmd = ctrl.update(k * scenario.run.dt, plant.q, plant.v, force, True)
    ctrl_us = (time.perf_counter() - t0) / n * 1e6
    t0 = time.perf_counter()
    for _ in range(n):
        plant.step(cmd.tau, force)
    plant_us = (time.perf_counter() - t0) / n * 1e6

    print(f"{'quantity':<34} {'value':>10}")
    print(f"{'real-time factor (median)':<34} {rtf:>10.1f}")
    print(f"{'wall time per period [µs]':<34} {per_period_us:>10.1f}")
    print(f"{'  controller update [µs]':<34} {ctrl_us:>10.1f}")
    print(f"{'  plant step, RK4 [µs]':<34} {plant_us:>10.1f}")
    print(f"{'  the rest [µs]':<34} {per_period_us - ctrl_us - plant_us:>10.1f}")
    print(f"\nreal_time_factor = {rtf:.1f}  (target ≥ 50, stretch ≥ 200)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({
                "benchmark": "simulate",
                "scenario": scenario.name,
                "duration_s": args.duration,
                "repeat": args.repeat,
                "real_time_factor": rtf,
                "real_time_factors": rtfs,
                "per_period_us": per_period_us,
                "controller_update_us": ctrl_us,
                "plant_step_us": plant_us,
                "python": sys.version.split()[0],
                "machine": platform.machine(),
            }, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
