"""Cost of PlanarArm's per-cycle methods next to the bare Pinocchio calls they wrap, measured in one run.

    python benchmarks/model_calls.py [--json PATH] [--repeat N]

Each figure is the median over ``--repeat`` batches of the per-call time of a batch of calls (µs).
The ratio compares the wrapper with its bare call measured in the same run, so machine noise largely
cancels. Target: the wrapper's forward dynamics costs ≤ 3× the bare ``pin.aba`` call.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time
import warnings
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from comanip.data import example_robot_data_urdf, penducobot_urdf
from comanip.model import PlanarArm

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def per_call_us(fn: Callable[[], object], repeat: int, number: int) -> float:
    samples = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        samples.append((time.perf_counter() - t0) / number * 1e6)
    return statistics.median(samples)


def bench_robot(name: str, arm: PlanarArm, repeat: int, number: int) -> list[dict]:
    model, data = arm.model, arm.model.createData()
    rng = np.random.default_rng(0)
    q = rng.uniform(-1, 1, arm.n)
    v = rng.uniform(-1, 1, arm.n)
    u = rng.uniform(-5, 5, len(arm.active_indices))
    force = np.array([1.0, -2.0])
    tau = arm.joint_torque(u) - arm.damping * v
    fid = arm.handle_frame_id

    def bare_fd_force():
        j = pin.computeFrameJacobian(model, data, q, fid, LWA)
        return pin.aba(model, data, q, v, tau + j[:3].T @ arm.plane.basis @ force)

    pairs = [
        ("forward_dynamics (no force)", lambda: arm.forward_dynamics(q, v, u), lambda: pin.aba(model, data, q, v, tau)),
        ("forward_dynamics (with force)", lambda: arm.forward_dynamics(q, v, u, force), bare_fd_force),
        ("mass_matrix", lambda: arm.mass_matrix(q), lambda: pin.crba(model, data, q)),
        ("nonlinear_effects", lambda: arm.nonlinear_effects(q, v), lambda: pin.nonLinearEffects(model, data, q, v)),
        ("gravity", lambda: arm.gravity(q), lambda: pin.computeGeneralizedGravity(model, data, q)),
        ("handle_position", lambda: arm.handle_position(q), lambda: pin.framesForwardKinematics(model, data, q)),
        (
            "handle_jacobian",
            lambda: arm.handle_jacobian(q),
            lambda: pin.computeFrameJacobian(model, data, q, fid, LWA),
        ),
    ]
    rows = []
    for label, wrapped, bare in pairs:
        for fn in (wrapped, bare):  # warm up
            fn()
        # interleave to share the machine's state between the two
        w, b = [], []
        for _ in range(repeat):
            w.append(per_call_us(wrapped, 1, number))
            b.append(per_call_us(bare, 1, number))
        wm, bm = statistics.median(w), statistics.median(b)
        rows.append({"robot": name, "method": label, "wrapper_us": wm, "bare_us": bm, "ratio": wm / bm})
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="PATH", help="write the results as JSON")
    ap.add_argument("--repeat", type=int, default=15, help="batches per figure (median reported)")
    ap.add_argument("--number", type=int, default=2000, help="calls per batch")
    args = ap.parse_args(argv)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        robots = {
            "penducobot": PlanarArm.from_urdf(penducobot_urdf()),
            "pendubot": PlanarArm.from_urdf(
                example_robot_data_urdf("double_pendulum_description", "double_pendulum_simple.urdf"),
                passive="joint2", handle="link1", handle_offset=(0, 0, 0.1),
            ),
        }
    rows = []
    for name, arm in robots.items():
        rows += bench_robot(name, arm, args.repeat, args.number)

    print(f"{'robot':<11} {'method':<30} {'wrapper µs':>10} {'bare µs':>8} {'ratio':>6}")
    for r in rows:
        print(f"{r['robot']:<11} {r['method']:<30} {r['wrapper_us']:>10.2f} {r['bare_us']:>8.2f} {r['ratio']:>6.2f}")
    fd = [r for r in rows if r["method"] == "forward_dynamics (no force)"]
    worst = max(r["ratio"] for r in fd)
    print(f"\nforward dynamics / bare aba (worst robot): {worst:.2f}  (target ≤ 3)")
    if args.json:
        result = {
            "benchmark": "model_calls",
            "python": sys.version.split()[0],
            "pinocchio": pin.__version__,
            "machine": platform.machine(),
            "repeat": args.repeat,
            "number": args.number,
            "rows": rows,
            "ratio": worst,
            "target_ratio": 3.0,
        }
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
