"""Cost of one OTG cycle, 1-D and 2-D, against Ruckig's velocity interface doing the same job.

    python benchmarks/otg_cycle.py [--backend NAME] [--json PATH] [--repeat N] [--seconds S]

The job is the paper's Figure 7: a sine force (10 N, 10 s) at 1 kHz with the paper's thresholds
and the default hysteresis; V_0 = 0.2 m/s, ε_r = 0.6 s, ε_f = 0.3 s. For 2-D the same sine acts
along a fixed direction of the plane (each half-period moves the other way, through a stop).

Ruckig (``Ruckig(dofs, dt)``, ``ControlInterface.Velocity``) gets the same target velocity, switched
at the same cycles as the OTG's motion state (V_0 along the force in MOTION, 0 in IMMOBILITY), with
max_acceleration = the OTG's bound 1.875·V_0/min(ε_r, ε_f) and max_jerk = the plain quintic's peak
10/√3·V_0/min(ε_r, ε_f)². Both loops run over precomputed inputs, interleaved run by run; each time is
the mean µs per cycle over the whole scenario, and the reported value the median over ``--repeat`` runs.
An extra row (not in ``ratio``) turns the force at 0.5 rad/s, so Ruckig's target changes every cycle.
Both are driven through their per-cycle contract: the OTG's ``model.update(data, inp, out)`` with the
sample written into ``inp`` (``inp.t``, ``inp.force``), Ruckig's ``update(inp, out)`` and
``pass_to_input``. Secondary figures (``*_read_us``, ``ratio_read``, not in ``ratio``): the same loops
when the caller also reads the reference (position, velocity, acceleration), as a controller must:
``out.position[0]`` etc. (1-D), ``out.position.tolist()`` etc. (2-D) for the OTG,
``new_position``/``new_velocity``/``new_acceleration`` (lists built on access) for Ruckig.

Target: ``ratio`` = OTG / Ruckig ≤ 1.0 (both 1-D and 2-D: the larger is reported), native backend.
Ruckig is optional: ``pip install 'comanip[bench]'``.
"""

from __future__ import annotations

import argparse
import itertools
import math
import statistics
import sys
import time

from _common import write_json  # benchmarks/ is on sys.path when a script runs

from comanip.compiled import NATIVE_AVAILABLE
from comanip.cycle import TaskInput, TaskReference
from comanip.otg import OTG1D, OTG2D, MotionState, OTGParams

TARGET_RATIO = 1.0  # the native backend's update against Ruckig's
#: The implementations of the OTG contract, by name: (1-D model class, 2-D model class).
BACKENDS: dict[str, tuple[type, type]] = {"python": (OTG1D, OTG2D)}
if NATIVE_AVAILABLE:
    from comanip.otg.native import NativeOTG1D, NativeOTG2D

    BACKENDS["native"] = (NativeOTG1D, NativeOTG2D)
AMPLITUDE, PERIOD, DIRECTION = 10.0, 10.0, math.radians(30.0)


def _ruckig():
    try:
        import ruckig
    except ImportError:
        print("this benchmark compares with Ruckig: pip install 'comanip[bench]'", file=sys.stderr)
        raise SystemExit(2) from None
    return ruckig


def make_model(backend: str, case: str, params: OTGParams):
    model_1d, model_2d = BACKENDS[backend]
    return model_1d(params) if case == "1d" else model_2d(params)


def scenario(case: str, params: OTGParams, seconds: float):
    """Inputs of every cycle and the target velocity Ruckig gets (None: unchanged this cycle)."""
    dt = params.dt
    n = round(seconds / dt)
    ts = [k * dt for k in range(n)]
    mag = [AMPLITUDE * math.sin(2 * math.pi * t / PERIOD) for t in ts]
    if case == "1d":
        inputs = [(t, (f,)) for t, f in zip(ts, mag, strict=True)]
    else:
        rate = 0.5 if case == "2d_rotating" else 0.0
        ang = [DIRECTION + rate * t for t in ts]
        inputs = [(t, (m * math.cos(a), m * math.sin(a))) for t, m, a in zip(ts, mag, ang, strict=True)]
    model = make_model("python", case, params)  # the reference implementation decides Ruckig's targets
    data, inp, out = model.create_data(), TaskInput(model.dim), TaskReference(model.dim)
    target, events = [], 0
    for t, force in inputs:
        inp.t = t
        inp.force[:] = force
        model.update(data, inp, out)
        events += out.n_events
        if out.state != MotionState.MOTION:
            target.append([0.0] * model.dim)
        elif case == "1d":
            target.append([data.sense * params.v0])
        else:
            target.append([params.v0 * math.cos(data.heading), params.v0 * math.sin(data.heading)])
    schedule = [target[0]] + [b if b != a else None for a, b in itertools.pairwise(target)]
    return inputs, schedule, events


def time_ours(backend: str, case: str, params: OTGParams, inputs, read: bool = False) -> float:
    model = make_model(backend, case, params)
    data, inp, out = model.create_data(), model.create_input(), model.create_output()
    upd = model.update
    force = inp.force
    t0 = time.perf_counter()
    if model.dim == 1:
        for t, (f,) in inputs:
            inp.t = t
            force[0] = f
            upd(data, inp, out)
            if read:
                _ = (out.position[0], out.velocity[0], out.acceleration[0])
    else:
        for t, (fx, fy) in inputs:
            inp.t = t
            force[0] = fx
            force[1] = fy
            upd(data, inp, out)
            if read:
                _ = (out.position.tolist(), out.velocity.tolist(), out.acceleration.tolist())
    return (time.perf_counter() - t0) / len(inputs) * 1e6


def time_ruckig(ruckig, dofs: int, params: OTGParams, schedule, read: bool = False) -> float:
    b = params.bounds
    w = 1.0 / min(params.eps_r, params.eps_f)
    otg = ruckig.Ruckig(dofs, params.dt)
    inp = ruckig.InputParameter(dofs)
    out = ruckig.OutputParameter(dofs)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.current_position = [0.0] * dofs
    inp.current_velocity = [0.0] * dofs
    inp.current_acceleration = [0.0] * dofs
    inp.target_velocity = [0.0] * dofs
    inp.target_acceleration = [0.0] * dofs
    inp.max_velocity = [params.v_max] * dofs  # ignored by the velocity interface
    inp.max_acceleration = [b.accel] * dofs
    inp.max_jerk = [10.0 / math.sqrt(3.0) * params.v0 * w * w] * dofs
    upd = otg.update
    pass_to_input = out.pass_to_input
    t0 = time.perf_counter()
    if read:
        for target in schedule:
            if target is not None:
                inp.target_velocity = target
            upd(inp, out)
            pass_to_input(inp)
            _ = (out.new_position, out.new_velocity, out.new_acceleration)
    else:
        for target in schedule:
            if target is not None:
                inp.target_velocity = target
            upd(inp, out)
            pass_to_input(inp)
    return (time.perf_counter() - t0) / len(schedule) * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", choices=sorted(BACKENDS), default="native" if NATIVE_AVAILABLE else "python",
                    help="the OTG implementation timed (default: native where it is built)")
    ap.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    ap.add_argument("--repeat", type=int, default=15, help="interleaved runs per case (default 15)")
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated time per run [s] (default 20)")
    args = ap.parse_args(argv)
    ruckig = _ruckig()
    params = OTGParams()  # the paper's scenario; defaults documented in comanip.otg.params
    results = []
    for case, dofs in (("1d", 1), ("2d", 2), ("2d_rotating", 2)):
        inputs, schedule, events = scenario(case, params, args.seconds)
        ours, theirs, ours_rd, theirs_rd = [], [], [], []
        for _ in range(args.repeat):
            ours.append(time_ours(args.backend, case, params, inputs))
            theirs.append(time_ruckig(ruckig, dofs, params, schedule))
            ours_rd.append(time_ours(args.backend, case, params, inputs, read=True))
            theirs_rd.append(time_ruckig(ruckig, dofs, params, schedule, read=True))
        mo, mr = statistics.median(ours), statistics.median(theirs)
        mo_rd, mr_rd = statistics.median(ours_rd), statistics.median(theirs_rd)
        results.append(
            {
                "case": case,
                "dofs": dofs,
                "cycles": len(inputs),
                "events": events,
                "target_changes": sum(s is not None for s in schedule),
                "otg_median_us": mo,
                "otg_min_us": min(ours),
                "ruckig_median_us": mr,
                "ruckig_min_us": min(theirs),
                "ratio": mo / mr,
                "otg_read_us": mo_rd,
                "ruckig_read_us": mr_rd,
                "ratio_read": mo_rd / mr_rd,
            }
        )
    main_cases = [r for r in results if r["case"] in ("1d", "2d")]
    ratio = max(r["ratio"] for r in main_cases)
    print(f"{'':29}{'update only':^28}{'update + read the reference':^30}")
    print(
        f"{'case':<13}{'cycles':>8}{'events':>8}{'OTG µs':>9}{'Ruckig µs':>11}{'ratio':>8}"
        f"{'OTG µs':>10}{'Ruckig µs':>11}{'ratio':>8}"
    )
    for r in results:
        extra = "" if r in main_cases else "   (extra: target changes every cycle)"
        print(
            f"{r['case']:<13}{r['cycles']:>8}{r['events']:>8}{r['otg_median_us']:>9.3f}"
            f"{r['ruckig_median_us']:>11.3f}{r['ratio']:>8.2f}{r['otg_read_us']:>10.3f}"
            f"{r['ruckig_read_us']:>11.3f}{r['ratio_read']:>8.2f}{extra}"
        )
    verdict = "meets the target" if ratio <= TARGET_RATIO else "over the target"
    print(f"ratio ({args.backend}, worst of 1d, 2d) = {ratio:.2f}, target ≤ {TARGET_RATIO:g}: {verdict}")
    report = {
        "benchmark": "otg_cycle",
        "backend": args.backend,
        "dt": params.dt,
        "seconds": args.seconds,
        "repeat": args.repeat,
        "results": results,
        "otg_us": {r["case"]: r["otg_median_us"] for r in results},
        "ruckig_us": {r["case"]: r["ruckig_median_us"] for r in results},
        "ratio": ratio,
        "ratio_read": max(r["ratio_read"] for r in main_cases),
        "target_ratio": TARGET_RATIO,
        "meets_target": ratio <= TARGET_RATIO,
        "ruckig": getattr(ruckig, "__version__", "unknown"),
    }
    write_json(args.json, report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
