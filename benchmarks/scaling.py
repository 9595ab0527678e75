"""Per-cycle controller cost and simulation real-time factor against the number of joints of a planar chain.

    python benchmarks/scaling.py [--json PATH] [--seconds S] [--batch B] [--sizes 1,2,4,8,16,31,32]

Each chain is ``comanip.model.chains.planar_chain_urdf(n)``: ``n`` active links (1 m, 5 kg uniform rods, limits
±90°) and the passive load joint (a 2 kg load on a 0.5 m bar), so the model has ``n + 1`` joints. For each,
the default co-manipulation scenario of :func:`comanip.scenario.defaults.default_scenario` (the sine operator: along
the tangent for one active joint, along a rotating direction for more) runs for ``--seconds`` with
:func:`comanip.sim.simulate.simulate`; its real-time factor is the run's own (loop only, the gain schedule's
build excluded and reported apart). The controller is then built again from the same scenario and *replayed*
on the run's recorded measurements (``q``, ``q̇``, measured force, freshness), timing batches of ``--batch``
consecutive updates; the figure is the median over batches [µs]. A bare ``pin.aba`` on the same model is
timed the same way, for scale.

What the controller does per cycle for ``n`` active joints: the 2-D OTG (constant cost); the IK
(``ArcIK`` for 1, exact ``PlanarIK2`` for 2, the O(n) plain-float ``RedundantIK`` beyond); the feedforward
(one ``rnea`` and the passive column of the mass matrix, O(n)); the gain (multilinear interpolation of the schedule's ``2^n`` corner
gains for n ≤ 4, a single design point beyond, as :func:`~comanip.control.schedule.default_points` sizes
it); the feedback ``K (x − x_d)`` (n × 2(n+1)).

Key figures: ``ratio_32_to_2`` = update cost of 32 active joints over 2 active joints (target ≤ 4);
``ratio_32_to_2_total_joints`` = the same with the chains counted by their total number of joints (31 + 1
over 1 + 1: the second is the one-active-joint fast path, a different algorithm).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np
from _common import write_json  # benchmarks/ is on sys.path when a script runs

TARGET_RATIO = 4.0


def measure(n_active: int, workdir: Path, seconds: float, batch: int) -> dict:
    import pinocchio as pin

    from comanip.model.chains import planar_chain_urdf
    from comanip.scenario.build import load_arm
    from comanip.scenario.defaults import default_scenario
    from comanip.sim.plant import NonlinearPlant
    from comanip.sim.simulate import build_controller, initial_configuration, simulate

    path = workdir / f"chain_{n_active}.urdf"
    path.write_text(planar_chain_urdf(n_active), encoding="utf-8")
    scenario = default_scenario(path, duration=seconds)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the single-design-point notice beyond four active joints
        t0 = time.perf_counter()
        res = simulate(scenario, progress=False)
        total = time.perf_counter() - t0
        arm = load_arm(scenario)
        q0 = initial_configuration(scenario, arm)
        ctrl = build_controller(scenario, arm, q0)
    if res.status != "completed":
        raise RuntimeError(f"chain of {n_active} active joints: {res.status}: {res.error}")
    rec = res.recording
    rows = [(float(rec.t[k]), rec.q[k].copy(), rec.v[k].copy(), rec.force_meas[k].copy(), bool(rec.fresh[k]))
            for k in range(rec.count)]
    data = ctrl.create_data()
    inp, out = ctrl.create_input(data), ctrl.create_output(data)
    update = ctrl.update
    per_update = []
    for s in range(0, len(rows) - batch + 1, batch):
        chunk = rows[s : s + batch]
        t1 = time.perf_counter()
        for t, q, v, f, fresh in chunk:  # the measured inputs written into the input record, one period
            inp.t, inp.fresh = t, fresh
            inp.q[:], inp.v[:], inp.force[:] = q, v, f
            update(data, inp, out)
        per_update.append((time.perf_counter() - t1) / batch * 1e6)
    # bare aba and one plant step on the same model, at a state of the run
    model, data = arm.model, arm.model.createData()
    q, v = rows[len(rows) // 2][1], rows[len(rows) // 2][2]
    tau = np.zeros(arm.n)
    per_aba = []
    for _ in range(len(per_update)):
        t1 = time.perf_counter()
        for _ in range(batch):
            pin.aba(model, data, q, v, tau)
        per_aba.append((time.perf_counter() - t1) / batch * 1e6)
    plant = NonlinearPlant(arm, scenario.run.dt, substeps=scenario.plant.substeps)
    plant.reset(q)
    u = np.array(rec.tau[len(rows) // 2])
    f = np.array(rec.force[len(rows) // 2])
    t1 = time.perf_counter()
    steps = 500
    for _ in range(steps):
        plant.step(u, f)
    plant_us = (time.perf_counter() - t1) / steps * 1e6
    m = res.metrics
    return {
        "active_joints": n_active,
        "joints": arm.n,
        "ik": type(getattr(ctrl, "python", ctrl).ik).__name__,  # the native model compiles a Python one
        "schedule_shape": list(ctrl.schedule.shape),
        "schedule_points": ctrl.schedule.size,
        "build_s": total - res.wall_time,
        "cycles": len(rows),
        "update_median_us": statistics.median(per_update),
        "update_p90_us": sorted(per_update)[int(0.9 * (len(per_update) - 1))],
        "aba_median_us": statistics.median(per_aba),
        "plant_step_us": plant_us,
        "real_time_factor": res.real_time_factor,
        "collinearity_cruise_max_deg": m.collinearity_cruise_max_deg if m else None,
        "tracking_rms_max_rad": max(m.tracking_rms_rad) if m else None,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    ap.add_argument("--seconds", type=float, default=5.0, help="simulated time per chain [s] (default 5)")
    ap.add_argument("--batch", type=int, default=100, help="updates per timed batch (default 100)")
    ap.add_argument("--sizes", default="1,2,4,8,16,31,32", help="active joints of the chains (comma-separated)")
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    if args.seconds * 1000 < 2 * args.batch:
        ap.error("--seconds too short for two batches")

    with tempfile.TemporaryDirectory() as tmp:
        results = []
        for n in sizes:
            r = measure(n, Path(tmp), args.seconds, args.batch)
            results.append(r)
            print(f"  chain of {n} active joints: {r['update_median_us']:.1f} µs per update, "
                  f"real-time factor {r['real_time_factor']:.1f}", file=sys.stderr)
    by_n = {r["active_joints"]: r for r in results}
    print(f"{'active':>6}{'joints':>7}{'IK':>13}{'schedule':>10}{'build s':>9}{'update µs':>11}{'p90 µs':>9}"
          f"{'aba µs':>8}{'plant µs':>10}{'RTF':>7}{'coll. max°':>11}")
    for r in results:
        coll = r["collinearity_cruise_max_deg"]
        print(f"{r['active_joints']:>6}{r['joints']:>7}{r['ik']:>13}{r['schedule_points']:>10}{r['build_s']:>9.1f}"
              f"{r['update_median_us']:>11.1f}{r['update_p90_us']:>9.1f}{r['aba_median_us']:>8.2f}"
              f"{r['plant_step_us']:>10.1f}{r['real_time_factor']:>7.1f}"
              f"{(f'{coll:.2f}' if coll is not None and coll == coll else 'n/a'):>11}")

    def ratio(a: int, b: int) -> float | None:
        if a in by_n and b in by_n:
            return by_n[a]["update_median_us"] / by_n[b]["update_median_us"]
        return None

    r32 = ratio(32, 2)
    r32t = ratio(31, 1)
    if r32 is not None:
        print(f"\nratio_32_to_2 = {r32:.2f}  (update cost, 32 over 2 active joints; target ≤ {TARGET_RATIO:g})")
    if r32t is not None:
        print(f"ratio_32_to_2_total_joints = {r32t:.2f}  (32 over 2 joints in all: 31 + 1 over 1 + 1)")
    report = {
        "benchmark": "scaling",
        "seconds": args.seconds,
        "batch": args.batch,
        "results": results,
        "ratio_32_to_2": r32,
        "ratio_32_to_2_total_joints": r32t,
        "target_ratio": TARGET_RATIO,
        "meets_target": None if r32 is None else r32 <= TARGET_RATIO,
    }
    write_json(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
