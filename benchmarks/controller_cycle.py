"""Cost of one controller update (OTG → IK → feedforward → scheduled LQR) against one bare ``pin.aba`` call.

    python benchmarks/controller_cycle.py [--json PATH] [--seconds S] [--batch B] [--backend B ...]

For each robot (the penducobot, a 3-joint arm from ``comanip.model.chains``) and each controller backend (``python``,
and ``native`` where it is built), the controller first runs in closed loop with the simulator's RK4 plant and a
sinusoidal operator force, so that the trajectory generator goes through all its phases and the arm and the
load move; the measured states and forces are recorded. The controller is then reset and *replayed* on the
recorded inputs, timing batches of ``B`` consecutive updates (the plant is not in the timed loop); a bare
``pin.aba`` call on the same model is timed the same way in the same run. Figures are medians over batches, in
µs per call.

Target: ``ratio`` = controller update / aba ≤ 4 for the native backend (the worst robot); the python
backend's ratios are reported (``ratio_python``).
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
import warnings

import numpy as np
from _common import write_json  # benchmarks/ is on sys.path when a script runs

TARGET_RATIO = 4.0


def robots():
    from comanip.control import ScheduleSpec
    from comanip.data import penducobot_urdf
    from comanip.model import PlanarArm
    from comanip.model.chains import planar_chain_urdf

    pend = PlanarArm.from_urdf(penducobot_urdf())
    arm3 = PlanarArm.from_xml(planar_chain_urdf(3))
    return [
        # the paper's (Q1, R1) and its initial configuration; the default refined schedule over ±90°
        ("penducobot", pend, (1.0, 1e-11, 1e-8, 1e-1), 1e-9, [math.radians(-45.0)], None),
        # 3 active joints: a 5 × 5 × 5 grid over the URDF limits (the interpolation costs the same on any grid)
        ("3-joint arm", arm3, [1e4, 1e4, 1e4, 1.0, 10.0, 10.0, 10.0, 10.0], [1e-4, 1e-4, 1e-4],
         [-0.6, -0.3, 0.3], ScheduleSpec(points=5, tol=None)),
    ]


def native_built() -> bool:
    """The native controller backend can be built here."""
    import importlib.util

    return importlib.util.find_spec("comanip.control.native_backend") is not None


def force(t: float, n_active: int, theta: float) -> np.ndarray:
    """An operator's push: a sine along the arm's tangent (1 joint) or a slowly turning push (several)."""
    if n_active == 1:
        f = 8.0 * math.sin(2.0 * math.pi * t / 4.0)
        return np.array([-math.sin(theta) * f, math.cos(theta) * f])
    return np.array([8.0 * math.sin(2.0 * math.pi * t / 4.0), 6.0 * math.cos(2.0 * math.pi * t / 5.0)])


def measure(name, arm, Q, R, q0, spec, seconds: float, batch: int, backend: str) -> dict:
    import pinocchio as pin

    from comanip.control.controller import ControllerModel, ControllerParams
    from comanip.otg import OTGParams, Phase
    from comanip.sim.plant import NonlinearPlant

    dt = 1e-3
    params = ControllerParams(otg=OTGParams(v0=0.25, dt=dt), Q=Q, R=R, schedule=spec)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctrl = ControllerModel.build(arm, params, q0=q0, backend=backend)
    data = ctrl.create_data()
    inp, out = ctrl.create_input(data), ctrl.create_output(data)
    plant = NonlinearPlant(arm, dt, substeps=2)
    plant.reset(ctrl.q0)
    steps = round(seconds / dt)
    ia = arm.active_indices[0]
    inputs = []
    phases = set()
    for k in range(steps):
        t = k * dt
        f = force(t, arm.n - 1, float(plant.q[ia]))
        q, v = plant.q.copy(), plant.v.copy()
        inputs.append((t, q, v, f))
        inp.t, inp.q[:], inp.v[:], inp.force[:] = t, q, v, f
        ctrl.update(data, inp, out)
        phases.add(Phase(out.task.phase).name)
        plant.step(out.tau, f)
    # replay, timed in batches: the inputs are copied in as a caller does
    ctrl.reset(data)
    update = ctrl.update
    per_update = []
    for s in range(0, steps - batch + 1, batch):
        chunk = inputs[s : s + batch]
        t0 = time.perf_counter()
        for t, q, v, f in chunk:
            inp.t = t
            inp.q[:] = q
            inp.v[:] = v
            inp.force[:] = f
            update(data, inp, out)
        per_update.append((time.perf_counter() - t0) / batch * 1e6)
    # bare aba on the same model, same state kind
    model, data = arm.model, arm.model.createData()
    q, v, tau = inputs[steps // 2][1], inputs[steps // 2][2], np.zeros(arm.n)
    aba = pin.aba
    per_aba = []
    for _ in range(len(per_update)):
        t0 = time.perf_counter()
        for _ in range(batch):
            aba(model, data, q, v, tau)
        per_aba.append((time.perf_counter() - t0) / batch * 1e6)
    med_u = statistics.median(per_update)
    med_a = statistics.median(per_aba)
    return {
        "robot": name,
        "backend": ctrl.backend,
        "joints": arm.n,
        "active": arm.n - 1,
        "ik": type(getattr(ctrl, "python", ctrl).ik).__name__,  # the native model compiles a Python one
        "schedule_points": ctrl.schedule.size,
        "cycles": steps,
        "phases": sorted(phases),
        "update_median_us": med_u,
        "update_mean_us": statistics.fmean(per_update),
        "update_p90_us": sorted(per_update)[int(0.9 * (len(per_update) - 1))],
        "aba_median_us": med_a,
        "ratio": med_u / med_a,
        "target_ratio": TARGET_RATIO,
        "meets_target": med_u / med_a <= TARGET_RATIO,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    ap.add_argument("--seconds", type=float, default=10.0, help="simulated time per robot [s] (default 10)")
    ap.add_argument("--batch", type=int, default=100, help="updates per timed batch (default 100)")
    ap.add_argument("--backend", action="append", choices=("python", "native"),
                    help="a controller backend to time (repeatable; default: python, and native where it is built)")
    args = ap.parse_args(argv)
    if args.seconds * 1000 < 2 * args.batch:
        ap.error("--seconds too short for two batches")
    backends = args.backend or ["python"] + (["native"] if native_built() else [])

    results = [measure(*r, seconds=args.seconds, batch=args.batch, backend=b) for b in backends for r in robots()]
    target = f"≤ {TARGET_RATIO:g}"
    print(f"{'robot':<14}{'backend':>8}{'joints':>7}{'IK':>13}{'update µs':>11}{'p90 µs':>9}{'aba µs':>9}"
          f"{'ratio':>8}{'target':>8}")
    for r in results:
        print(f"{r['robot']:<14}{r['backend']:>8}{r['joints']:>7}{r['ik']:>13}{r['update_median_us']:>11.2f}"
              f"{r['update_p90_us']:>9.2f}{r['aba_median_us']:>9.3f}{r['ratio']:>8.1f}"
              f"{target:>8}{'' if r['meets_target'] or r['backend'] == 'python' else '  (over)'}")
    worst = {b: max(r["ratio"] for r in results if r["backend"] == b) for b in backends}
    report = {
        "benchmark": "controller_cycle",
        "results": results,
        "ratio": worst.get("native"),  # the target's figure: the native backend's worst robot
        "ratio_python": worst.get("python"),
        "target_ratio": TARGET_RATIO,
    }
    write_json(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
