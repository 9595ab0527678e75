"""Sweep throughput: runs per minute on a local Dask cluster with 1 and 2 worker processes, in the same run.

    python benchmarks/sweep_throughput.py [--json PATH] [--runs N] [--duration S] [--repeat K]

Each measurement runs the same sweep (the paper scenario, ``--duration`` simulated seconds per run, the plant's
load mass over ``--runs`` values) through :func:`comanip.sweep.run_sweep` on the LocalCluster that
``comanip sweep`` uses (:func:`comanip.sweep.runner.local_cluster`), started and warmed up (imports and one run
per worker) beforehand, so the figure is the engine's steady throughput; the cluster's start-up time is reported
on its own. Serial runs in this process, and the same runs on 1 and 2 plain processes without Dask (what the
machine itself allows at that moment), are timed too, for reference. The median of ``--repeat`` repetitions is
kept for each count. ``speedup_2_workers`` is runs/min with 2 workers over runs/min with 1; target ≥ 1.7 on a
2-core machine. The CPU time of each part per run (the runs' processes; the engine: this process with the
scheduler, and the Dask workers) is reported too: with both cores running simulations, the engine's CPU is
taken from them, and unlike wall time it does not depend on what else loads the machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path


def _sweep(runs: int, duration: float):  # type: ignore[no-untyped-def]
    from comanip.sweep import parse_sweep

    return parse_sweep({
        "name": "throughput",
        "scenario": "paper",
        "set": {"run.duration": duration},
        "grid": [{"key": "plant.mass_scale.load", "linspace": [0.5, 2.0, runs]}],
    })


def _warm_up(client, spec) -> None:  # type: ignore[no-untyped-def]
    """A short run like the sweep's on every worker, outside the timed window, the way the sweep runs it: with
    a wall-clock limit, so in the worker's child process (its start and imports, the perturbed plant's URDF
    path, first Pinocchio calls)."""
    from comanip.sweep.runner import run_one

    base = spec.scenario.with_values({"run.duration": 0.1})
    run = spec.runs()[0]
    limit = spec.run_limit(run)
    workers = list(client.nthreads())
    futures = [client.submit(run_one, base, run.params, f"warm-{w}", timeout=limit, key=f"warm-up-{w}",
                             workers=[w], pure=False) for w in workers]
    client.gather(futures)


def _cpu_seconds() -> dict[str, float]:
    """CPU time [s] used so far by this process (the driver, with the local scheduler and the nannies), by its
    Dask worker processes and by the workers' run processes (:mod:`comanip.sweep.child`). Unlike wall time,
    what each part costs does not depend on what else the machine runs."""
    import psutil  # a dependency of distributed

    def used(p: psutil.Process) -> float:
        t = p.cpu_times()
        return t.user + t.system

    me = psutil.Process()
    out = {"driver": used(me), "workers": 0.0, "runs": 0.0}
    for child in me.children(recursive=True):
        try:
            part = "runs" if "comanip.sweep.child" in " ".join(child.cmdline()) else "workers"
            out[part] += used(child)
        except psutil.Error:  # ended meanwhile
            pass
    return out


def _measure(spec, n_workers: int, tmp: Path, repeat: int) -> dict:  # type: ignore[no-untyped-def]
    import distributed

    from comanip.sweep import run_sweep
    from comanip.sweep.runner import local_cluster

    t0 = time.perf_counter()
    with local_cluster(n_workers) as cluster, distributed.Client(cluster) as client:
        client.wait_for_workers(n_workers)
        start = time.perf_counter() - t0
        _warm_up(client, spec)
        walls, cpu = [], []
        for k in range(repeat):
            out = tmp / f"w{n_workers}-{k}"
            c0, t1 = _cpu_seconds(), time.perf_counter()
            res = run_sweep(spec, out, scheduler=client, progress=False)
            walls.append(time.perf_counter() - t1)
            c1 = _cpu_seconds()
            cpu.append({part: (c1[part] - c0[part]) / len(spec) * 1e3 for part in c0})
            assert res.ran == len(spec) and all(r["status"] == "completed" for r in res.rows), res.counts
    wall = statistics.median(walls)
    per_run = {part: statistics.median(c[part] for c in cpu) for part in cpu[0]}
    return {"workers": n_workers, "runs": len(spec), "wall_s": wall, "walls_s": walls,
            "runs_per_min": len(spec) / wall * 60, "cluster_start_s": start,
            "cpu_ms_per_run": per_run, "engine_cpu_ms_per_run": per_run["driver"] + per_run["workers"]}


def _plain_processes(spec, n: int, repeat: int) -> dict:  # type: ignore[no-untyped-def]
    """The same runs on ``n`` plain processes (no Dask): what the machine allows at this moment (on a shared or
    SMT machine, less than ``n``×)."""
    from concurrent.futures import ProcessPoolExecutor

    from comanip.sweep.runner import run_one

    runs = spec.runs()
    walls = []
    with ProcessPoolExecutor(n) as pool:
        list(pool.map(run_one, [spec.scenario.with_values({"run.duration": 0.1})] * n, [runs[0].params] * n))
        for _ in range(repeat):
            t0 = time.perf_counter()
            records = list(pool.map(run_one, [spec.scenario] * len(runs), [r.params for r in runs]))
            walls.append(time.perf_counter() - t0)
            assert all(r["status"] == "completed" for r in records)
    wall = statistics.median(walls)
    return {"processes": n, "wall_s": wall, "walls_s": walls, "runs_per_min": len(runs) / wall * 60}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="PATH")
    ap.add_argument("--runs", type=int, default=16, help="runs per measurement (default 16)")
    ap.add_argument("--duration", type=float, default=5.0, help="simulated seconds per run (default 5)")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions per worker count (default 3); the median "
                    "is kept")
    args = ap.parse_args(argv)

    from comanip.sweep import run_sweep

    spec = _sweep(args.runs, args.duration)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        run_sweep(_sweep(2, 0.1), tmp / "warm", workers=0, progress=False)  # imports, in this process
        t0 = time.perf_counter()
        serial = run_sweep(spec, tmp / "serial", workers=0, progress=False)
        serial_wall = time.perf_counter() - t0
        assert serial.ran == len(spec)
        load = os.getloadavg()[0]
        one = _measure(spec, 1, tmp, args.repeat)
        two = _measure(spec, 2, tmp, args.repeat)
        plain = [_plain_processes(spec, n, args.repeat) for n in (1, 2)]
    speedup = two["runs_per_min"] / one["runs_per_min"]
    ceiling = plain[1]["runs_per_min"] / plain[0]["runs_per_min"]
    serial_rpm = len(spec) / serial_wall * 60

    print(f"sweep: {len(spec)} runs of the paper scenario, {args.duration:g} s simulated each "
          f"({os.cpu_count()} cores)")
    print(f"{'mode':<28} {'wall [s]':>9} {'runs/min':>9} {'cluster start [s]':>18}")
    print(f"{'serial, in this process':<28} {serial_wall:>9.2f} {serial_rpm:>9.1f} {'':>18}")
    for m in (one, two):
        print(f"{'LocalCluster, ' + str(m['workers']) + ' worker(s)':<28} {m['wall_s']:>9.2f} "
              f"{m['runs_per_min']:>9.1f} {m['cluster_start_s']:>18.2f}")
    for m in plain:
        print(f"{'plain processes, ' + str(m['processes']):<28} {m['wall_s']:>9.2f} {m['runs_per_min']:>9.1f} "
              f"{'(no Dask)':>18}")
    print("\nCPU per run [ms]: the run itself (its process) and the engine around it (driver with scheduler, "
          "Dask workers)")
    for m in (one, two):
        c = m["cpu_ms_per_run"]
        print(f"  {m['workers']} worker(s): run {c['runs']:.1f}, engine {m['engine_cpu_ms_per_run']:.1f} "
              f"(driver {c['driver']:.1f}, workers {c['workers']:.1f})")
    print(f"\nspeedup_2_workers = {speedup:.2f}  (target ≥ 1.7 on a 2-core machine)")
    print(f"the machine's own 2-process speedup, measured alongside: {ceiling:.2f} (load average before: "
          f"{load:.2f}; another busy process on the machine lowers both)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({
                "benchmark": "sweep_throughput",
                "runs": len(spec),
                "duration_s": args.duration,
                "repeat": args.repeat,
                "serial_runs_per_min": serial_rpm,
                "runs_per_min_1_worker": one["runs_per_min"],
                "runs_per_min_2_workers": two["runs_per_min"],
                "speedup_2_workers": speedup,
                "engine_cpu_ms_per_run_2_workers": two["engine_cpu_ms_per_run"],
                "run_cpu_ms_per_run_2_workers": two["cpu_ms_per_run"]["runs"],
                "plain_processes_speedup_2": ceiling,
                "load_average_before": load,
                "measurements": [one, two],
                "plain_processes": plain,
                "cpu_count": os.cpu_count(),
                "python": sys.version.split()[0],
                "machine": platform.machine(),
            }, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
