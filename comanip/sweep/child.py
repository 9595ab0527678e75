"""Runs in a child process that can be killed: the per-run wall-clock limit of a sweep.

A run cannot be stopped cleanly from outside the process that runs it: a Dask task that has started cannot be
cancelled, and a run can be stuck where no loop polls anything (``plant.substeps = 1000000`` spends seconds in
one compiled call per control period; a huge gain schedule is designed before the loop starts). So a sweep
with a limit hands each run to a child Python process of the process that drives it (this one for a serial
sweep, each Dask worker otherwise) and waits for the record at most the run's limit; past it, the child is
killed (SIGKILL: a sweep's runs write no log, so nothing is left half-written) and the run is recorded as
``timeout`` with the wall time it had used. The child stays up from run to run (its imports, ≈ 1 s, are paid
once, before the first run's clock starts); a run that kills it (a limit, a crash) gets a new one for the next
run.

The child is ``python -c "from comanip.sweep.child import main; main()"`` with the same interpreter and
comanip. It reads requests on stdin and writes records on its own copy of stdout, as frames of an 8-byte
big-endian length and a pickle (stdout itself is redirected to stderr, so that nothing a run prints can
corrupt a frame). It ignores SIGINT (the driver decides what a Ctrl-C does, and kills it) and exits when its
stdin closes or its parent process is gone (checked twice a second).
"""

from __future__ import annotations

import atexit
import contextlib
import importlib
import os
import pickle
import queue
import signal
import struct
import subprocess
import sys
import threading
import time
import weakref
from pathlib import Path
from typing import Any, BinaryIO

from comanip.exceptions import ComanipError

__all__ = ["ONE_THREAD_ENV", "START_LIMIT", "RunProcess", "main", "thread_process"]

START_LIMIT = 120.0  # [s] for a child to start and import comanip (≈ 1 s on the 2-core machine)
_HEADER = struct.Struct(">Q")
_PARENT = "COMANIP_SWEEP_PARENT_PID"
# what a run imports on first use (python-control pulls in matplotlib): loaded before the child says it is ready
_WARM = ("comanip.sim.simulate", "comanip.scenario.build", "comanip.control.lqr", "comanip.log", "threadpoolctl")
# a process's thread pools, fixed when its libraries load: one thread each, as every run wants (the simulation's
# small matrices run slower on more, and a sweep's processes already use every core). A child starts with it,
# so its runs need not limit them again; the local cluster's workers too (comanip.sweep.runner.WORKER_CONFIG).
ONE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _write_frame(stream: BinaryIO, obj: Any) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)) + data)
    stream.flush()


def _read_exact(stream: BinaryIO, n: int) -> bytes | None:
    chunks, left = [], n
    while left:
        chunk = stream.read(left)
        if not chunk:
            return None
        chunks.append(chunk)
        left -= len(chunk)
    return b"".join(chunks)


def _read_frame(stream: BinaryIO) -> Any:
    """The next object, or ``_EOF`` when the other side closed the pipe."""
    head = _read_exact(stream, _HEADER.size)
    if head is None:
        return _EOF
    body = _read_exact(stream, _HEADER.unpack(head)[0])
    return _EOF if body is None else pickle.loads(body)


class _Eof:
    def __repr__(self) -> str:
        return "<EOF>"


_EOF = _Eof()
_TIMEOUT = object()


# --------------------------------------------------------------------------- #
# the child                                                                    #
# --------------------------------------------------------------------------- #
def _watch_parent(ppid: int) -> None:
    while True:
        time.sleep(0.5)
        if os.getppid() != ppid:  # the driver is gone (killed): nobody will read the result
            os._exit(3)


def main() -> None:
    """The child's loop: ``ready``, then one record per request, until stdin closes."""
    out = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # a run's prints go to stderr, never into a frame
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    ppid = int(os.environ.get(_PARENT, os.getppid()))  # the driver's pid as it was at the start
    threading.Thread(target=_watch_parent, args=(ppid,), daemon=True, name="parent-watch").start()
    import comanip
    from comanip.sweep.single import run_here

    for name in _WARM:
        with contextlib.suppress(ImportError):
            importlib.import_module(name)
    inp = sys.stdin.buffer
    try:
        _write_frame(out, ("ready", comanip.__version__, os.getpid()))
        while True:
            request = _read_frame(inp)
            if request is _EOF:
                break
            base, params, run_id = request
            _write_frame(out, run_here(base, params, run_id, limit_threads=False))  # ONE_THREAD_ENV
    except (BrokenPipeError, KeyboardInterrupt):  # the driver went away
        code = 0
    except BaseException:  # a bug here (not in a run: run_here never raises): say what, end with an error
        import traceback

        traceback.print_exc()
        code = 1
    else:
        code = 0
    finally:
        with contextlib.suppress(OSError):
            out.close()
        sys.stdout.flush()
    os._exit(code)  # no interpreter teardown: the next child may be starting already


# --------------------------------------------------------------------------- #
# the driver's side                                                            #
# --------------------------------------------------------------------------- #
def _signal_text(returncode: int | None) -> str:
    if returncode is None:
        return "still running"
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:  # pragma: no cover
            return f"killed by signal {-returncode}"
    return f"exit code {returncode}"


class RunProcess:
    """One child process that runs sweep runs one at a time, each within a wall-clock limit.

    :meth:`run` returns the run's record (that of :func:`comanip.sweep.runner.run_one`), a ``timeout`` record
    when the limit passed (the child is killed), or a ``failed`` record when the child died during the run
    (a crash, a kill by the system). Not thread-safe: one per thread (:func:`thread_process`).
    """

    def __init__(self) -> None:
        self._proc: subprocess.Popen[bytes] | None = None
        self._frames: queue.SimpleQueue[Any] | None = None
        self.pid: int | None = None

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def _start(self) -> None:
        import comanip

        env = dict(os.environ)
        root = str(Path(comanip.__file__).resolve().parents[1])  # the same comanip, installed or not
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        env[_PARENT] = str(os.getpid())
        env.update(ONE_THREAD_ENV)
        proc = subprocess.Popen([sys.executable, "-c", "from comanip.sweep.child import main; main()"],
                                stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env, close_fds=True)
        frames: queue.SimpleQueue[Any] = queue.SimpleQueue()

        def reader(stream: BinaryIO) -> None:
            while True:
                try:
                    frame = _read_frame(stream)
                except Exception:  # a garbled frame (cannot happen but by a bug): the end of the child
                    frame = _EOF
                frames.put(frame)
                if frame is _EOF:
                    return

        assert proc.stdout is not None
        threading.Thread(target=reader, args=(proc.stdout,), daemon=True, name=f"run-process-{proc.pid}").start()
        self._proc, self._frames, self.pid = proc, frames, proc.pid
        try:
            ready = self._get(time.monotonic() + START_LIMIT)
        except BaseException:
            self.kill()
            raise
        if ready is _TIMEOUT or ready is _EOF or not (isinstance(ready, tuple) and ready[:1] == ("ready",)):
            self.kill()
            what = f"did not start within {START_LIMIT:g} s" if ready is _TIMEOUT else \
                f"ended before it was ready ({_signal_text(proc.returncode)}; its messages are above)"
            raise ComanipError(f"the process that runs a sweep's runs {what}: check that `{sys.executable} -c "
                               "\"import comanip.sim.simulate\"` works, or run the sweep with --run-timeout 0 (no "
                               "limit, no child process)")
        if ready[1] != comanip.__version__:
            self.kill()
            raise ComanipError(f"the run process imports comanip {ready[1]}, this process {comanip.__version__}: "
                               "reinstall comanip, then run the sweep again")

    def _get(self, deadline: float) -> Any:
        assert self._frames is not None
        left = deadline - time.monotonic()
        if left <= 0:
            return _TIMEOUT
        try:
            return self._frames.get(timeout=left)
        except queue.Empty:
            return _TIMEOUT

    def run(self, base: Any, params: dict[str, Any], run_id: str, limit: float) -> dict[str, Any]:
        """Run ``base`` with ``params`` in the child; at most ``limit`` [s] of wall time, set-up included."""
        from comanip.sweep.single import new_record

        if not self.alive:
            self.kill()
            self._start()
        assert self._proc is not None and self._proc.stdin is not None
        t0 = time.perf_counter()
        try:
            try:
                _write_frame(self._proc.stdin, (base, params, run_id))
            except BrokenPipeError:
                reply: Any = _EOF
            else:
                reply = self._get(time.monotonic() + limit)
        except BaseException:  # Ctrl-C, SIGTERM in the driver: the run goes with it
            self.kill()
            raise
        elapsed = time.perf_counter() - t0
        if isinstance(reply, dict):
            return reply
        record = new_record(run_id, params)
        record["wall_time_s"] = elapsed
        if reply is _TIMEOUT:
            self.kill()
            record["status"] = "timeout"
            record["error"] = (f"cancelled after {elapsed:.3g} s of wall time: past its limit of {limit:g} s (raise "
                               "it with run_timeout in the sweep file or --run-timeout; --retry-failed runs it again)")
        else:
            rc = self._proc.wait() if self._proc is not None else None
            self.kill()
            record["error"] = (f"the run's process ended without a result ({_signal_text(rc)}): a crash or a kill "
                               "by the system (out of memory?); --retry-failed runs it again")
        return record

    def kill(self) -> None:
        """End the child at once (SIGKILL) and release its pipes."""
        proc, self._proc, self._frames = self._proc, None, None
        if proc is None:
            return
        with contextlib.suppress(OSError):
            proc.kill()
        proc.wait()
        for stream in (proc.stdin, proc.stdout):
            with contextlib.suppress(OSError):
                if stream is not None:
                    stream.close()

    def close(self, timeout: float = 5.0) -> None:
        """Let the child exit (its stdin closed), or kill it after ``timeout`` [s]."""
        proc = self._proc
        if proc is None:
            return
        with contextlib.suppress(OSError):
            if proc.stdin is not None:
                proc.stdin.close()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            pass
        self.kill()

    def __enter__(self) -> RunProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


_local = threading.local()
_every: weakref.WeakSet[RunProcess] = weakref.WeakSet()


def thread_process() -> RunProcess:
    """This thread's :class:`RunProcess` (a Dask worker's thread keeps one for all its runs)."""
    proc = getattr(_local, "process", None)
    if proc is None:
        proc = _local.process = RunProcess()
        _every.add(proc)
    return proc


def _close_all() -> None:
    for proc in list(_every):
        proc.kill()


atexit.register(_close_all)
