"""Running a sweep: serially in this process, on a local Dask cluster, or on any Dask scheduler.

Every run goes through :func:`run_one`, which never raises: a scenario value refused, a controller that cannot
be designed, a divergence or a bug in a run all give a record with a status and the error text. With a
wall-clock limit (the default: :meth:`~comanip.sweep.spec.SweepSpec.run_limit`) the run goes to a child process
of this process or of the Dask worker (:mod:`comanip.sweep.child`), killed when the limit passes: the record
then has status ``timeout`` and the wall time used, and the sweep goes on with the next run. The driver
(this process) is the only writer of the journal: it appends each record as the run ends, so the workers need
no shared file system, and a killed sweep loses only the runs in flight. On Dask, short runs go several to a
task (about :data:`TASK_SECONDS` of them, fewer towards the end of the sweep: :func:`run_batch`), so that
scheduling them costs little next to running them; each still has its own limit and its own record. A resumed
sweep skips every run whose id is in the journal, but those that were interrupted (and, with ``retry_failed``,
those that failed or timed out: :data:`RETRY_FAILED`).

Workers are processes with one thread each (the simulation is pure Python on Pinocchio: threads would share
one GIL), and each run holds BLAS to one thread, in whichever process it runs. With a wall-clock limit each
worker thread hands its runs to one child process of its own, which does the work while the worker waits
(a comanip process per worker thread in memory, ≈ 0.2 GB; its start, ≈ 1–2 s, paid once per worker). The
local cluster turns off Dask's stack profiler and slows its housekeeping (see :data:`WORKER_CONFIG`); on a
cluster of your own, start the workers the same way and with the same comanip (checked before the first run)::

    dask scheduler                                  # prints tcp://HOST:8786
    DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL=1s \
        dask worker tcp://HOST:8786 --nworkers 8 --nthreads 1
    comanip sweep SWEEP --scheduler tcp://HOST:8786

A script that calls :func:`run_sweep` with a local cluster must do so under ``if __name__ == "__main__":``
(the workers are started with multiprocessing's *spawn*, which imports the main module again).
"""

from __future__ import annotations

import collections
import contextlib
import logging
import math
import os
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import comanip
from comanip.exceptions import ComanipError
from comanip.scenario import Scenario
from comanip.sweep.child import ONE_THREAD_ENV
from comanip.sweep.results import RETRY, RETRY_FAILED, TABLE, Journal, build_rows, write_parquet
from comanip.sweep.single import new_record, run_here
from comanip.sweep.spec import Run, SweepSpec

__all__ = [
    "TASK_SECONDS",
    "WORKER_CONFIG",
    "SweepInterrupted",
    "SweepResult",
    "batch_size",
    "default_workers",
    "local_cluster",
    "run_batch",
    "run_one",
    "run_sweep",
]

_log = logging.getLogger("comanip")


class SweepInterrupted(ComanipError):
    """The sweep was stopped (Ctrl-C, SIGTERM): what finished is in the journal; run it again to resume."""

    def __init__(self, done: int, total: int, directory: Path) -> None:
        self.done, self.total, self.directory = done, total, directory
        super().__init__(f"sweep interrupted with {done} of {total} runs done (in {directory}); run the same "
                         "command again to run only the missing ones")


@dataclass(frozen=True)
class SweepResult:
    """What a sweep produced.

    Attributes:
        rows: one dict per run, in run order (the Parquet table's rows).
        directory, table: the results directory and its ``results.parquet``.
        ran: runs executed by this call; reused: runs found in the results already.
        wall_time: [s] of this call.
    """

    spec: SweepSpec = field(repr=False)
    rows: list[dict[str, Any]] = field(repr=False)
    directory: Path
    table: Path
    ran: int
    reused: int
    wall_time: float
    mode: str

    @property
    def counts(self) -> dict[str, int]:
        """Runs by status."""
        out: dict[str, int] = {}
        for r in self.rows:
            out[r["status"]] = out.get(r["status"], 0) + 1
        return out

    @property
    def complete(self) -> bool:
        """Whether every run of the sweep has a row."""
        return len(self.rows) == len(self.spec)


# --------------------------------------------------------------------------- #
# one run                                                                      #
# --------------------------------------------------------------------------- #
def run_one(base: Scenario, params: dict[str, Any], run_id: str = "", *,
            timeout: float | None = None) -> dict[str, Any]:
    """Run the base scenario with ``params`` set; never raises (but on KeyboardInterrupt).

    Args:
        base, params, run_id: the run.
        timeout: a wall-clock limit [s]: the run goes to this thread's child process
            (:func:`comanip.sweep.child.thread_process`), killed past the limit. None: in this process, no limit.

    Returns the journal record: ``run_id``, ``params``, ``status`` (``completed``, ``diverged``, ``interrupted``,
    ``timeout`` or ``failed``), ``error`` (text or None), ``warnings``, ``wall_time_s`` (the whole run, set-up
    included; for a timeout, until it was cancelled), ``real_time_factor`` (simulated / wall seconds of the
    loop) and ``metrics`` (flat: one column per joint).
    """
    if timeout is not None:
        from comanip.sweep.child import thread_process

        return thread_process().run(base, params, run_id, timeout)
    return run_here(base, params, run_id)


def worker_version() -> str:
    """comanip's version where this runs (checked on every worker before a distributed sweep)."""
    return comanip.__version__


# --------------------------------------------------------------------------- #
# progress                                                                     #
# --------------------------------------------------------------------------- #
class _Progress:
    """``[#####     ] 12/20 runs (1 not completed)  41.2 runs/min  ETA 0:00:11`` on stderr, when enabled."""

    def __init__(self, total: int, done: int, enabled: bool, stream: Any = None) -> None:
        self.total, self.done, self.enabled = total, done, enabled
        self.stream = stream or sys.stderr
        self.failed = 0
        self.ran = 0
        self.t0 = time.perf_counter()
        self.draw()

    def update(self, status: str) -> None:
        self.done += 1
        self.ran += 1
        self.failed += status != "completed"
        self.draw()

    def draw(self) -> None:
        if not self.enabled:
            return
        frac = self.done / self.total if self.total else 1.0
        elapsed = time.perf_counter() - self.t0
        rate = self.ran / elapsed * 60 if elapsed > 0 and self.ran else 0.0
        eta = (self.total - self.done) / (rate / 60) if rate > 0 else math.nan
        eta_s = ""
        if math.isfinite(eta):
            eta_s = f"  ETA {int(eta // 3600)}:{int(eta % 3600 // 60):02d}:{int(eta % 60):02d}"
        bad = f" ({self.failed} not completed)" if self.failed else ""
        self.stream.write(f"\r[{'#' * int(30 * frac):<30}] {self.done}/{self.total} runs{bad}  {rate:.1f} runs/min"
                          f"{eta_s}   ")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


# --------------------------------------------------------------------------- #
# execution modes                                                              #
# --------------------------------------------------------------------------- #
def default_workers() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover (not Linux)
        return os.cpu_count() or 1


def _need_dask() -> Any:
    try:
        import distributed
    except ImportError as e:
        raise ComanipError("running a sweep on Dask needs the sweep extra: pip install 'comanip[sweep]' (or run it "
                           "serially in this process with --workers 0)") from e
    return distributed


def _serial(base: Scenario, todo: list[Run], limits: dict[str, float | None],
            on_record: Callable[[Run, dict[str, Any]], None]) -> None:
    from comanip.sweep.child import RunProcess

    with RunProcess() as child:  # runs with a limit, one after the other in one child process
        for run in todo:
            limit = limits[run.run_id]
            if limit is None:
                record = run_one(base, run.params, run.run_id)
            else:
                record = child.run(base, run.params, run.run_id, limit)
            if record["status"] == "interrupted":  # SIGINT/SIGTERM during the run (the simulator caught it)
                raise KeyboardInterrupt
            on_record(run, record)


def run_batch(base: Scenario, batch: list[tuple[dict[str, Any], str, float | None]]) -> list[dict[str, Any]]:
    """Runs ``(params, run_id, timeout)`` one after the other, each as :func:`run_one` runs it: one Dask task
    for several short runs. Stops after a run that was interrupted (a signal to the worker): the runs after it
    have no record, so a resumed sweep runs them."""
    records = []
    for params, run_id, timeout in batch:
        records.append(run_one(base, params, run_id, timeout=timeout))
        if records[-1]["status"] == "interrupted":
            break
    return records


# [s] of runs that one Dask task carries once the runs' wall time is known: long next to what a task costs the
# scheduler, the client and the worker (≈ 10–20 ms of CPU in all, on the cores that run the simulations)
TASK_SECONDS = 1.0


def batch_size(walls: Sequence[float], left: int, threads: int) -> int:
    """Runs in the next task: about :data:`TASK_SECONDS` of them at the median wall time of the last runs done
    (one while none is done), and at most half a thread's share of the runs left, so that the tasks shrink
    towards the end of the sweep and every worker ends at about the same time."""
    if not walls:
        return 1
    per_run = max(sorted(walls)[len(walls) // 2], 1e-3)
    return max(1, min(int(TASK_SECONDS / per_run), left // (2 * threads)))


def _distributed(client: Any, base: Scenario, todo: list[Run], limits: dict[str, float | None],
                 on_record: Callable[[Run, dict[str, Any]], None]) -> None:
    distributed = _need_dask()
    versions = client.run(worker_version)
    wrong = {w: v for w, v in versions.items() if v != comanip.__version__}
    if wrong:
        raise ComanipError(f"workers run another comanip than this one ({comanip.__version__}): "
                           + ", ".join(f"{w}: {v}" for w, v in sorted(wrong.items()))
                           + "; install the same version on every worker")
    base_future = client.scatter(base, broadcast=True, hash=False)
    threads = max(1, sum(client.nthreads().values()))
    walls: collections.deque[float] = collections.deque(maxlen=32)  # of the last runs done: the next task's size
    queued = 0  # runs of ``todo`` submitted so far
    tasks: dict[str, list[Run]] = {}
    done = distributed.as_completed(with_results=True, raise_errors=False)  # results fetched by Dask's own loop

    def submit() -> bool:
        nonlocal queued
        batch = todo[queued:queued + batch_size(walls, len(todo) - queued, threads)]
        if not batch:
            return False
        queued += len(batch)
        fut = client.submit(run_batch, base_future, [(r.params, r.run_id, limits[r.run_id]) for r in batch],
                            key=f"comanip-runs-{batch[0].run_id}-{len(batch)}", retries=0)
        tasks[fut.key] = batch
        done.add(fut)
        return True

    # two tasks per worker thread in flight: one running, the next one already on the worker
    for _ in range(2 * threads):
        if not submit():
            break
    for fut, result in done:  # on an interruption, closing the client cancels what is still queued
        batch = tasks.pop(fut.key)
        if fut.status == "finished":
            records = result
        else:  # the worker died (KilledWorker) or the task could not run there: ``result`` is the exception
            records = [new_record(run.run_id, run.params) for run in batch]
            for record in records:
                record["error"] = f"{type(result).__name__} on the Dask cluster: {result}"
        fut.release()
        for run, record in zip(batch, records):
            if record["status"] != "interrupted":  # a worker stopped by a signal: run it again on resume
                on_record(run, record)
                if record["wall_time_s"] is not None:
                    walls.append(record["wall_time_s"])
        submit()


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM stops the sweep as Ctrl-C does (finished runs are kept, the cluster closed)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def _quiet_dask() -> Iterator[None]:
    """Dask's own INFO chatter (workers and scheduler starting, closing) off the console; its errors stay."""
    logger = logging.getLogger("distributed")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=r"Port \d+ is already in use")  # it takes another one
            yield
    finally:
        logger.setLevel(level)


# Dask's periodic housekeeping, set for a cluster of a few long tasks. By default its workers sample every
# thread's stack 100 times a second (the profiler, off here), every event loop checks that it is responsive
# every 20 ms (the tick), each worker's memory is polled every 100 ms and the host's every 500 ms (and the GIL
# every 1 ms where gilknocker is installed). On a 2-core machine whose cores both run simulations, that CPU is
# taken from the runs (benchmarks/sweep_throughput.py measures it); a sweep needs none of it at that rate. The
# workers start with one thread per BLAS/OpenMP pool, as their run processes do (Dask's default, made explicit).
WORKER_CONFIG = {
    "distributed.nanny.pre-spawn-environ": {"MALLOC_TRIM_THRESHOLD_": 65536, **ONE_THREAD_ENV},
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.admin.system-monitor.gil.enabled": False,
}


@contextlib.contextmanager
def local_cluster(n_workers: int) -> Iterator[Any]:
    """A Dask ``LocalCluster`` as sweeps use it: ``n_workers`` processes of one thread, no dashboard, no stack
    profiler, quiet logs (BLAS is held to one thread by each run, and by Dask's own worker environment)."""
    distributed = _need_dask()
    import dask

    with _quiet_dask(), dask.config.set(WORKER_CONFIG):
        cluster = distributed.LocalCluster(n_workers=n_workers, threads_per_worker=1, processes=True,
                                           dashboard_address=None, silence_logs=logging.ERROR)
        try:
            yield cluster
        finally:
            cluster.close()


@contextlib.contextmanager
def _client(workers: int, scheduler: Any) -> Iterator[tuple[Any, str]]:
    distributed = _need_dask()
    if scheduler is not None and not isinstance(scheduler, str):  # a Client given by the caller
        with _quiet_dask():
            yield scheduler, f"Dask client {scheduler}"
        return
    if scheduler is not None:
        with _quiet_dask():
            try:
                client = distributed.Client(scheduler, timeout="10s")
            except (OSError, TimeoutError) as e:
                raise ComanipError(f"cannot reach the Dask scheduler at {scheduler!r}: {e}; start it with "
                                   "`dask scheduler` (and workers with `dask worker ADDRESS`), or omit --scheduler "
                                   "to run on this machine") from e
            try:
                yield client, f"Dask scheduler {scheduler} ({len(client.nthreads())} workers)"
            finally:
                client.close()
        return
    with local_cluster(workers) as cluster, _quiet_dask():
        client = distributed.Client(cluster)
        try:
            yield client, f"local Dask cluster ({workers} worker processes)"
        finally:
            client.close()


def run_sweep(spec: SweepSpec, out: str | os.PathLike[str], *, workers: int | None = None, scheduler: Any = None,
              restart: bool = False, progress: bool | None = None,
              on_start: Callable[[str, int, int], None] | None = None, run_timeout: float | None = None,
              retry_failed: bool = False) -> SweepResult:
    """Run every run of ``spec`` that ``out`` has no result for, and write ``out/results.parquet``.

    Args:
        spec: the sweep.
        out: the results directory (created; it may hold the results of an earlier, interrupted call).
        workers: processes of the local Dask cluster (default: the cores of this machine); 0 runs serially in
            this process, without Dask.
        scheduler: an address (``tcp://host:8786``) or a ``distributed.Client``: run on that cluster instead.
        restart: forget the results in ``out`` first.
        run_timeout: the wall-clock limit of each run [s], over the sweep file's ``run_timeout`` (default:
            :func:`~comanip.sweep.spec.default_run_timeout` of each run's duration); 0: no limit (each run in this
            process or its Dask worker, as it is, with nothing to cancel it).
        retry_failed: run again the runs that ``out`` has as ``failed`` or ``timeout`` (for instance with a
            larger ``run_timeout``); without it a resumed sweep keeps them.
        progress: a progress bar on stderr (default: when stderr is a terminal).
        on_start: called with (mode description, runs to do, runs already done) before the first run.

    Raises:
        SweepInterrupted: on Ctrl-C or SIGTERM (the finished runs are in ``out``; call again to resume).
    """
    t0 = time.perf_counter()
    directory = Path(out)
    if scheduler is not None and workers is not None:
        raise ComanipError("give either workers (a local cluster) or a scheduler (its own workers), not both")
    if run_timeout is not None and not (run_timeout >= 0 and math.isfinite(run_timeout)):
        raise ComanipError(f"invalid run_timeout = {run_timeout!r}: seconds of wall time per run, ≥ 0 (0: no limit)")
    if scheduler is not None or workers != 0:
        _need_dask()  # before touching the directory
    journal = Journal(directory)
    runs = spec.runs()
    with journal.lock():
        if restart:
            journal.clear()
        if spec.text:
            (directory / "sweep.toml").write_text(spec.text, encoding="utf-8")
        records = journal.read()
        retry = RETRY | RETRY_FAILED if retry_failed else RETRY
        records = {k: v for k, v in records.items() if v.get("status") not in retry}
        older = {v.get("version") for r in runs if (v := records.get(r.run_id))} - {comanip.__version__}
        if older:
            _log.warning("some results in %s were computed by comanip %s (this is %s); run with --restart to "
                         "compute them again", directory, ", ".join(sorted(map(str, older))), comanip.__version__)
        todo, queued = [], set()
        for r in runs:  # each distinct run once (a grid may repeat a value)
            if r.run_id not in records and r.run_id not in queued:
                todo.append(r)
                queued.add(r.run_id)
        limits = {r.run_id: spec.run_limit(r, run_timeout) for r in todo}
        reused = sum(r.run_id in records for r in runs)
        distinct = len({r.run_id for r in runs})
        n_workers = default_workers() if workers is None else workers
        bar: _Progress | None = None
        ran = 0

        def on_record(run: Run, record: dict[str, Any]) -> None:
            nonlocal ran
            journal.append(record)
            records[run.run_id] = record
            ran += 1
            if bar is not None:
                bar.update(record["status"])

        journal.open()
        try:
            with _sigterm_as_interrupt():
                try:
                    if not todo:
                        mode = "nothing to run"
                        if on_start:
                            on_start(mode, 0, reused)
                    elif scheduler is None and n_workers == 0:
                        limited = any(v is not None for v in limits.values())
                        mode = "serial, one run at a time in a child process" if limited else \
                            "serial, in this process"
                        if on_start:
                            on_start(mode, len(todo), reused)
                        bar = _Progress(distinct, distinct - len(todo), _tty(progress))
                        _serial(spec.scenario, todo, limits, on_record)
                    else:
                        with _client(max(1, n_workers), scheduler) as (client, mode):
                            if on_start:
                                on_start(mode, len(todo), reused)
                            bar = _Progress(distinct, distinct - len(todo), _tty(progress))
                            _distributed(client, spec.scenario, todo, limits, on_record)
                except KeyboardInterrupt:
                    if bar is not None:
                        bar.close()
                        bar = None
                    # the journal is the record of what finished: a signal between its append and the
                    # in-memory update (fast runs make that likelier) must not drop the run from the table
                    journal.flush()
                    records.update(journal.read())
                    done = sum(r.run_id in records for r in runs)
                    _write_table(spec, runs, records, directory)
                    raise SweepInterrupted(done, len(runs), directory) from None
                finally:
                    if bar is not None:
                        bar.close()
        finally:
            journal.close()
        rows = _write_table(spec, runs, records, directory)
    return SweepResult(spec=spec, rows=rows, directory=directory, table=directory / TABLE, ran=ran, reused=reused,
                       wall_time=time.perf_counter() - t0, mode=mode)


def _tty(progress: bool | None) -> bool:
    return sys.stderr.isatty() if progress is None else progress


def _write_table(spec: SweepSpec, runs: list[Run], records: dict[str, dict[str, Any]],
                 directory: Path) -> list[dict[str, Any]]:
    rows = build_rows(spec, runs, records)
    try:
        write_parquet(rows, directory / TABLE)
    except ImportError as e:
        raise ComanipError("writing the results needs pyarrow: pip install 'comanip[sweep]'") from e
    return rows
