"""Real-time factor of the paper scenario at 1 kHz control (simulated seconds per wall-clock second).

    python benchmarks/simulate.py [--json PATH] [--repeat N] [--duration S]

Runs examples/penducobot_paper.toml (no log) ``--repeat`` times with the controller's ``auto`` backend (native
when built: the compiled loop, comanip/native/simulate.cpp) and as many times with its ``python`` backend (the
Python loop, comanip.sim.simulate.PeriodLoop), and reports the median real-time factor of each (``real_time_factor``,
``real_time_factor_python``), with the native period split into its parts, each timed in the same run: the
compiled loop alone (``NativeLoop.run`` on one block, no log), and within it the controller update and the
plant step as called from Python one period at a time (the binding's crossing included, so they bound the
compiled parts from above); ``simulate`` minus the compiled loop is its once-per-block work (signals, events,
metrics, progress). The plant step is timed for both of its backends (compiled and pure Python), so their
ratio comes from one run. Targets: real_time_factor ≥ 200 (native); real_time_factor_python ≥ a tenth of it.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np
from _common import write_json  # benchmarks/ is on sys.path when a script runs

from comanip.scenario import load_scenario, paper_scenario_path
from comanip.scenario.build import load_arm
from comanip.sim.native import NativeLoop
from comanip.sim.plant import NonlinearPlant
from comanip.sim.recording import Recording
from comanip.sim.simulate import build_controller, build_operator, build_sensor, initial_configuration, simulate


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="PATH")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--duration", type=float, default=20.0)
    args = ap.parse_args(argv)

    scenario = load_scenario(paper_scenario_path())
    steps = round(args.duration / scenario.run.dt)
    arm = load_arm(scenario)
    q0 = initial_configuration(scenario, arm)
    ctrl = build_controller(scenario, arm, q0)
    controller_backend = ctrl.backend
    compiled = NativeLoop.supports(build_operator(scenario, arm), ctrl, NonlinearPlant(arm, scenario.run.dt))

    def compiled_loop_us() -> float:
        """The compiled loop alone, in blocks, on a fresh run (no log, no metrics) [µs per period]."""
        plant = NonlinearPlant(arm, scenario.run.dt)
        plant.reset(q0)
        rec = Recording(scenario.run.dt, steps, arm.joint_names, arm.active_names)
        loop = NativeLoop(build_operator(scenario, arm), build_sensor(scenario), ctrl, plant, rec,
                          arm.active_indices[0])
        t0 = time.perf_counter()
        for k in range(0, steps, loop.block_rows):
            loop.run(k, k, min(loop.block_rows, steps - k))
        return (time.perf_counter() - t0) / steps * 1e6

    runs: dict[str, tuple[list[float], list[float]]] = {"auto": ([], []), "python": ([], [])}
    loop_samples = []
    for _ in range(args.repeat):  # interleaved, so that the machine's load weighs on each alike
        for backend, (rtfs, walls) in runs.items():
            res = simulate(scenario, duration=args.duration, progress=False, backend=backend)
            assert res.status == "completed", res.error
            rtfs.append(res.real_time_factor)
            walls.append(res.wall_time)
        if compiled:
            loop_samples.append(compiled_loop_us())
    rtfs, walls = runs["auto"]
    rtf = statistics.median(rtfs)
    rtf_python = statistics.median(runs["python"][0])
    per_period_us = statistics.median(walls) / steps * 1e6
    loop_us = statistics.median(loop_samples) if loop_samples else float("nan")

    # the controller update and the plant step from Python, one period at a time (same machine, same run)
    data = ctrl.create_data()
    inp, cmd = ctrl.create_input(data), ctrl.create_output(data)
    inp.force[:] = force = np.array([0.0, 6.0])
    plants = {b: NonlinearPlant(arm, scenario.run.dt, backend=b) for b in ("auto", "python")}
    backend = plants["auto"].backend
    n = 5000
    plant = plants["auto"]
    plant.reset(q0)
    t0 = time.perf_counter()
    for k in range(n):
        inp.t = k * scenario.run.dt
        inp.q[:] = plant.q
        inp.v[:] = plant.v
        ctrl.update(data, inp, cmd)
    ctrl_us = (time.perf_counter() - t0) / n * 1e6
    step_us = {}
    for name, p in plants.items():
        samples = []
        for _ in range(5):
            p.reset(q0)
            t0 = time.perf_counter()
            for _ in range(n // 5):
                p.step(cmd.tau, force)
            samples.append((time.perf_counter() - t0) / (n // 5) * 1e6)
        step_us[name] = statistics.median(samples)
    plant_us = step_us["auto"]

    rows = [
        (f"real-time factor (median), {controller_backend}", f"{rtf:.1f}"),
        ("real-time factor (median), python", f"{rtf_python:.1f}"),
        ("wall time per period [µs]", f"{per_period_us:.1f}"),
        ("  compiled loop alone [µs]", f"{loop_us:.2f}"),
        ("  simulate's per-block work [µs]", f"{per_period_us - loop_us:.2f}"),
        (f"controller update from Python, {controller_backend} [µs]", f"{ctrl_us:.1f}"),
        (f"plant step from Python, RK4, {backend} [µs]", f"{plant_us:.1f}"),
        ("plant step, pure Python [µs]", f"{step_us['python']:.1f}"),
        ("  python / " + backend, f"{step_us['python'] / plant_us:.1f}"),
    ]
    print(f"{'quantity':<48} {'value':>10}")
    for name, value in rows:
        print(f"{name:<48} {value:>10}")
    print(f"\nreal_time_factor = {rtf:.1f} (target ≥ 200), controller backend: {controller_backend}, plant backend: "
          f"{backend}; real_time_factor_python = {rtf_python:.1f} (target ≥ {rtf / 10:.1f}, a tenth)")
    write_json(args.json, {
        "benchmark": "simulate",
        "scenario": scenario.name,
        "duration_s": args.duration,
        "repeat": args.repeat,
        "real_time_factor": rtf,
        "real_time_factors": rtfs,
        "controller_backend": controller_backend,
        "real_time_factor_python": rtf_python,
        "real_time_factors_python": runs["python"][0],
        "per_period_us": per_period_us,
        "compiled_loop_us": loop_us,
        "per_block_work_us": per_period_us - loop_us,
        "controller_update_us": ctrl_us,
        "plant_backend": backend,
        "plant_step_us": plant_us,
        "plant_step_python_us": step_us["python"],
        "plant_python_over_backend": step_us["python"] / plant_us,
    })
    return 0


if __name__ == "__main__":
    sys.exit(main())
