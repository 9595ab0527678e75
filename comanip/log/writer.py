"""The MCAP log of a run, written while it runs, that replays in Foxglove-style viewers (Foxglove, Lichtblick).

Use::

    with McapLogger("run.mcap", arm, tf_rate=50.0, scenario=scenario.to_dict()) as log:
        ...                                   # the simulator fills Recording rows
        log.write_rows(rec, flushed, rec.count)   # about every simulated second, and at the end
        ...
        log.finish(metrics.to_dict(), status="completed")

Times: a message about simulated time ``t`` [s] has the log time ``start_ns + round(t·1e9)`` [ns], ``start_ns``
the run's start on the wall clock (``time.time_ns()`` when the log starts, or ``start_time_ns``), so that viewers
show the date of the run; the start is in the ``comanip`` metadata record (``start_time_ns``) and comanip's
readers report times from it.

What is written (topics and schemas in :mod:`comanip.log.schemas`):

- ``/robot_description`` (``std_msgs/String``): the URDF, once, at the start (with a warning event instead when
  the arm was not loaded from URDF text).
- ``/comanip/scenario`` (``comanip.Scenario``): the scenario, at the start, so that even a recovered file has it.
- ``/comanip/state`` (``comanip.State``): one message per Recording row, at the row's time.
- ``/tf`` (``foxglove.FrameTransforms``): at ``tf_rate`` [Hz] of simulated time (default 50, under the viewers'
  60 Hz advice), the transform of every URDF link relative to its parent link from Pinocchio's forward
  kinematics, under one root ``world`` (the URDF's root link hangs from ``world`` by the identity); every
  transform's timestamp equals the message's log time.
- ``/comanip/arrows`` (``foxglove.SceneUpdate``): at the same instants, in ``world``, the operator's force as a
  thin opaque red arrow whose head is at the handle (it pushes the handle; ``force_scale`` [m/N]) and the handle's
  velocity as a wide translucent blue arrow from the handle (``velocity_scale`` [m per m/s]): collinear and of
  equal length, both stay visible. Every entity carries the empty primitive arrays the published schema requires.
- ``/comanip/meshes`` (``foxglove.SceneUpdate``): for a robot with mesh visuals, once at the start, each mesh
  embedded as a glTF model frame-locked to its link (:mod:`comanip.log.meshes`: a web viewer cannot open the
  URDF's ``package://`` or relative mesh paths); a mesh that cannot be loaded is a warning event naming it.
- ``/comanip/events`` (``foxglove.Log``): the Recording's events (OTG events, faults, saturations, end of run).
- ``/comanip/metrics`` (``comanip.Metrics``): at ``metrics_rate`` [Hz] of simulated time, the running metrics
  computed here from the rows written so far (:data:`~comanip.log.schemas.RUNNING_METRICS_FIELDS`,
  ``running: true``), and last, at the last row's time, the run's metrics when :meth:`finish` gets them.
- MCAP metadata records: ``comanip`` (versions, robot, joint names, plane, start time, options, the caller's
  ``metadata``) at the start, and ``comanip.status`` (``status``, rows, end log time) at the end.

Numbers: state numbers are written with 10 significant digits (5e-11 relative), transforms with 17 (exact),
arrows with 9.
JSON never contains NaN or Infinity: a non-finite measured force (a sensor NaN fault) is written as 0 with
``force_valid: false``; any other non-finite number of a row is written as 0 (NaN) or ±1e308
(±∞) with ``finite: false``.

The file is written by foxglove-sdk's MCAP writer (``foxglove.open_mcap`` on the locked file, zstd level 1,
compressed in the calling thread, each chunk written whole) through one ``foxglove.Context`` per logger, so
that two loggers in one process never share a channel; the SDK writes a channel's record with its first
message, so a topic that got no message (no scenario, no event) is not in the file.

One writer per file: :meth:`McapLogger.start` takes an exclusive ``flock`` on ``<path>.part`` (Linux, macOS) and
refuses at once, naming the holder's PID, when another process is writing the same log; an existing ``path`` is
replaced only when the new log is finished.

Nothing is lost: the file is written under ``<path>.part`` and renamed to ``path`` when finished; every
:meth:`write_rows` call ends with a flush (the chunk is finalised, compressed and handed to the OS), and a call that
spans more than ``flush_every`` simulated seconds is flushed inside as well, so a process killed outright loses
at most the rows since the last flush (``comanip recover`` restores the rest). :func:`finish_on_signals` turns
SIGINT and SIGTERM into a request the run loop polls, so that the file is finished and indexed; later signals
are reported and ignored until it is (SIGKILL still aborts).
"""

from __future__ import annotations

import contextlib
import itertools
import json
import logging
import math
import os
import signal
import threading
import time
from collections import Counter
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
import pinocchio as pin
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

try:
    import fcntl
except ImportError:  # not a POSIX system: no lock on the .part file
    fcntl = None  # type: ignore[assignment]

from comanip import __version__
from comanip.compiled import native_module
from comanip.exceptions import ComanipError, InvalidParameter
from comanip.log.schemas import (
    ARROWS_TOPIC,
    EVENTS_TOPIC,
    MESHES_TOPIC,
    METRICS_TOPIC,
    ROBOT_DESCRIPTION_TOPIC,
    SCENARIO_TOPIC,
    SCHEMAS,
    STATE_FIELDS,
    STATE_TOPIC,
    TF_TOPIC,
    TOPICS,
    metrics_schema,
)
from comanip.otg.events import MotionState, Phase
from comanip.robot import PlanarArm
from comanip.sim.metrics import RowTotals
from comanip.sim.recording import Recording

__all__ = [
    "LogError",
    "LogInUse",
    "McapLogger",
    "StopRequest",
    "finish_on_signals",
    "ignore_signals_after_stop",
    "json_text",
    "part_path",
]

_log = logging.getLogger("comanip")
_native = native_module()  # None when comanip was installed without its compiled part

STATE_NUMBER_FORMAT = "%.10g"  # 10 significant digits: 5e-11 relative
EXACT_NUMBER_FORMAT = "%.17g"  # round-trips every double exactly
_HUGE = 1e308  # stands for ±inf: exact in 10 digits, unlike the largest double (which would round up to inf)
# zstd level 1 rather than the library's default 3: twice as fast on the log's messages and smaller on them too
# (measured on the paper run with mcap's Python writer: 6.5 ms against 12.7 ms per simulated second, 295 kB
# against 334 kB)
_ZSTD_LEVEL = 1


_ROOT = "world"
_FORCE_COLOR = b'{"r":0.9,"g":0.15,"b":0.15,"a":1}'
_VELOCITY_COLOR = b'{"r":0.15,"g":0.45,"b":1,"a":0.45}'
# arrow (shaft, head) diameters [m]: the force thin inside the wider, translucent velocity
_FORCE_WIDTH = (0.03, 0.09)
_VELOCITY_WIDTH = (0.09, 0.2)
_TF_HEAD = b'{"timestamp":{"sec":%d,"nsec":%d},'
# one transform after its _TF_HEAD: parent, child (JSON strings), translation, quaternion x y z w
_TF_BODY = (
    b'"parent_frame_id":%s,"child_frame_id":%s,'
    b'"translation":{"x":%.17g,"y":%.17g,"z":%.17g},"rotation":{"x":%.17g,"y":%.17g,"z":%.17g,"w":%.17g}}'
)
# one arrow: tail position, orientation x y z w, shaft length and diameter, head length and diameter, color
_ARROW = (
    b'{"pose":{"position":{"x":%.9g,"y":%.9g,"z":%.9g},"orientation":{"x":%.9g,"y":%.9g,"z":%.9g,"w":%.9g}},'
    b'"shaft_length":%.9g,"shaft_diameter":%.9g,"head_length":%.9g,"head_diameter":%.9g,"color":%s}'
)
# one scene entity after its _TF_HEAD: id, what it shows, magnitude, arrow (or nothing); the published
# foxglove.SceneEntity requires every primitive array
_ENTITY = (
    b'"frame_id":"world","id":"%s","lifetime":{"sec":0,"nsec":0},"frame_locked":false,'
    b'"metadata":[{"key":"shows","value":"%s"},{"key":"magnitude","value":"%.4g"}],"arrows":[%s],'
    b'"cubes":[],"spheres":[],"cylinders":[],"lines":[],"triangles":[],"texts":[],"models":[]}'
)
_FORCE_SHOWS = b"operator force [N] (red, thin; its head at the handle)"
_VELOCITY_SHOWS = b"handle velocity [m/s] (blue, wide, translucent; from the handle)"


class LogError(ComanipError):
    """A log cannot be written, read or recovered; the message says why and what to do."""


class LogInUse(LogError):
    """Another process is writing the same log (it holds the lock on ``<path>.part``).

    Attributes:
        path: the log both runs would write; part: its unfinished file; pid: the holder's process id (None when
            the system does not say).
    """

    def __init__(self, path: Path, part: Path, pid: int | None) -> None:
        self.path, self.part, self.pid = Path(path), Path(part), pid
        who = f"process {pid}" if pid is not None else "another process"
        stop = f"stop it (kill {pid})" if pid is not None else "stop it"
        super().__init__(
            f"another run is writing the log {str(path)!r}: {who} holds the lock on {str(part)!r}. Wait for it "
            f"to finish, {stop}, or choose another --out"
        )


def _lock_holder(fd: int) -> int | None:
    """The PID that holds a ``flock`` on the open file ``fd``, from ``/proc/locks`` (Linux); None elsewhere."""
    st = os.fstat(fd)
    try:
        with open("/proc/locks", encoding="ascii", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError:
        return None
    candidates: list[tuple[bool, int]] = []
    for line in lines:
        # "1: FLOCK  ADVISORY  WRITE 4242 08:01:131 0 EOF" (device major:minor in hex, inode in decimal)
        parts = line.split()
        if len(parts) < 6 or parts[1] != "FLOCK" or parts[0].endswith("->"):
            continue
        try:
            pid = int(parts[4])
            major, minor, inode = parts[5].split(":")
            if int(inode) != st.st_ino:
                continue
            same_dev = (int(major, 16), int(minor, 16)) == (os.major(st.st_dev), os.minor(st.st_dev))
        except ValueError:
            continue
        candidates.append((same_dev, pid))
    if not candidates:
        return None
    return max(candidates)[1]  # one on the same device first


def part_path(path: str | os.PathLike[str]) -> Path:
    """The temporary name a log is written under until it is finished: ``<path>.part``."""
    p = Path(path)
    return p.with_name(p.name + ".part")


def _clean(value: Any) -> Any:
    """JSON-ready data: non-finite floats become the strings "inf", "-inf", "nan"; tuples lists; others str."""
    if isinstance(value, bool) or value is None or isinstance(value, int | str):
        return value
    if isinstance(value, float | np.floating):
        x = float(value)
        if math.isfinite(x):
            return x
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, Mapping):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [_clean(v) for v in value]
    return str(value)


def _iso(ns: int) -> str:
    """``ns`` [ns since the Unix epoch] as an ISO 8601 UTC time, to the microsecond."""
    import datetime

    t = datetime.datetime.fromtimestamp(ns // 1000 / 1e6, tz=datetime.timezone.utc)
    return t.isoformat(timespec="microseconds").replace("+00:00", "Z")


def json_text(value: Any) -> str:
    """Compact JSON that a viewer accepts (raises ValueError on NaN/Infinity rather than writing them)."""
    return json.dumps(value, allow_nan=False, separators=(",", ":"), ensure_ascii=False)


def _clean_numbers(msg: dict[str, Any]) -> dict[str, Any]:
    """Non-finite numbers of a running-metrics message as numbers a viewer accepts (NaN 0, ±inf ±1e308)."""

    def fix(x: Any) -> Any:
        if isinstance(x, float) and not math.isfinite(x):
            return 0.0 if math.isnan(x) else math.copysign(_HUGE, x)
        if isinstance(x, list):
            return [fix(v) for v in x]
        return x

    return {k: fix(v) for k, v in msg.items()}


def _metrics_message(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """Metrics as a message of :func:`metrics_schema`: undefined values left out, odd shapes in ``extra``."""
    out: dict[str, Any] = {}
    extra: dict[str, Any] = {}
    for k, v in metrics.items():
        c = _clean(v)
        if c is None or (c in ("nan", "inf", "-inf") and isinstance(v, float)):
            continue
        if isinstance(c, list) and any(not isinstance(x, int | float) or isinstance(x, bool) for x in c) and not all(
            isinstance(x, str) for x in c
        ):
            extra[str(k)] = c
            continue
        if isinstance(c, dict):
            extra[str(k)] = c
            continue
        out[str(k)] = c
    if extra:
        out["extra"] = json_text(extra)
    return out


# --------------------------------------------------------------------------- #
# signals                                                                      #
# --------------------------------------------------------------------------- #
@dataclass
class StopRequest:
    """Set by :func:`finish_on_signals` when SIGINT or SIGTERM arrives; the run loop polls ``requested``.

    Attributes:
        requested: a signal asked the run to stop; signum: that first signal (the CLI exits with 128 + signum).
        count: the signals received in all, the first and those ignored after it.
    """

    requested: bool = False
    signum: int | None = None
    count: int = 0
    _logger: McapLogger | None = field(default=None, repr=False)

    @property
    def signal_name(self) -> str:
        return signal.Signals(self.signum).name if self.signum is not None else ""


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _report_ignored(signum: int, logger: McapLogger | None) -> None:
    """One line on stderr for a signal that arrived while the run was stopping or its log was being finished.

    Written with ``os.write``: a handler that wrote through ``sys.stderr`` or ``logging`` could re-enter a
    write the main code was doing on that stream and raise in the middle of finishing the log."""
    name = _signal_name(signum)
    if logger is not None and logger.closed:
        text = f"comanip: still stopping ({name} ignored; the log {logger.path} is closed); SIGKILL aborts\n"
    elif logger is not None:
        text = (f"comanip: still finishing the log {logger.path} ({name} ignored); SIGKILL aborts, then "
                f"`comanip recover {logger.part} {logger.path}` restores the .part\n")
    else:
        text = f"comanip: still stopping the run ({name} ignored); SIGKILL aborts\n"
    with contextlib.suppress(Exception):
        os.write(2, text.encode(errors="replace"))


def _pass_on(signum: int, handler: Any, frame: Any) -> None:
    """Handle ``signum`` as ``handler`` (a previous handler, already reinstated) would have."""
    if callable(handler):
        handler(signum, frame)
    elif handler != signal.SIG_IGN:  # the default action (None: a handler not installed from Python)
        os.kill(os.getpid(), signum)


@contextlib.contextmanager
def finish_on_signals(
    logger: McapLogger | None = None, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)
) -> Iterator[StopRequest]:
    """Turn SIGINT/SIGTERM into a stop request for the run loop, so that the log is finished properly.

    The first signal only sets ``stop.requested`` (and ``stop.signum``): the loop must check it once per
    control period, leave the loop, write the remaining rows and call ``logger.finish(..., status="interrupted")``
    as on a normal end. Every later signal is reported (one line on stderr) and ignored until the log is
    finished: with ``logger``, the handlers stay after the block for as long as the logger is open (the rows,
    metrics, summary and indexes written after the loop), and the previous handlers come back when
    :meth:`~McapLogger.finish`, :meth:`~McapLogger.abort` or :meth:`~McapLogger.discard` closes it; without a
    logger, when the block ends. A second SIGTERM or Ctrl-C can therefore not leave the log unfinished; SIGKILL
    still stops the process at once, leaving ``<path>.part`` for ``comanip recover``.

    Inside :func:`ignore_signals_after_stop` (or another ``finish_on_signals``), the first signal also sets the
    enclosing block's request, so that it keeps ignoring signals once these handlers are gone.

    Outside the main thread (where Python cannot install signal handlers) nothing is installed and
    ``requested`` stays false.
    """
    stop = StopRequest(_logger=logger)
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {s: signal.getsignal(s) for s in signals}
    enclosing = {id(o): o for o in (getattr(h, "comanip_stop", None) for h in previous.values()) if o is not None}
    finishing = False  # the block is over, the logger still open
    restored = False

    def restore() -> None:
        nonlocal restored
        if restored or threading.current_thread() is not threading.main_thread():
            return  # closed in another thread: the handler passes the next signal on and restores then
        restored = True
        for s, h in previous.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)

    def handler(signum: int, frame: Any) -> None:
        if logger is not None and logger.closed and finishing:  # finished, but not restored yet
            restore()
            _pass_on(signum, previous.get(signum), frame)
            return
        stop.count += 1
        if not stop.requested and not finishing:
            stop.requested, stop.signum = True, signum
            for outer in enclosing.values():
                if not outer.requested:
                    outer.requested, outer.signum, outer._logger = True, signum, logger
            _log.warning("%s received: the run stops at the end of this control period and the log is finished "
                         "(further signals are ignored until then; SIGKILL aborts)", _signal_name(signum))
            return
        _report_ignored(signum, logger)

    handler.comanip_stop = stop  # type: ignore[attr-defined]  # nested blocks find it
    for s in signals:
        signal.signal(s, handler)
    try:
        yield stop
    finally:
        if logger is not None and logger._state == "open":
            finishing = True
            logger._on_close.append(restore)
        else:
            restore()


@contextlib.contextmanager
def ignore_signals_after_stop(signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[StopRequest]:
    """Around a command that runs under :func:`finish_on_signals` (``comanip simulate``): once the run inside
    took its first SIGINT/SIGTERM, every later one is reported (one line on stderr) and ignored until this block
    ends, also after the log is finished, while the command prints its results and writes its other files.
    Until then a signal acts as it did before the block (SIGINT raises :class:`KeyboardInterrupt`, SIGTERM ends
    the process). ``stop.requested`` and ``stop.signum`` say whether and by which signal the run was stopped.
    In another thread than the main one, nothing is installed."""
    stop = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = {s: signal.getsignal(s) for s in signals}

    def handler(signum: int, frame: Any) -> None:
        if stop.requested:
            stop.count += 1
            _report_ignored(signum, stop._logger)
            return
        before = previous.get(signum)
        if callable(before):
            before(signum, frame)
        elif before != signal.SIG_IGN:  # the default action (None: a handler not installed from Python)
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
            signal.signal(signum, handler)  # a signal whose default action is not to end the process

    handler.comanip_stop = stop  # type: ignore[attr-defined]
    for s in signals:
        signal.signal(s, handler)
    try:
        yield stop
    finally:
        for s, h in previous.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)


# --------------------------------------------------------------------------- #
# the logger                                                                   #
# --------------------------------------------------------------------------- #
def _quat(r: Any) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix."""
    qu = pin.Quaternion(np.asarray(r, dtype=float))
    return float(qu.x), float(qu.y), float(qu.z), float(qu.w)


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton product of quaternions stored (x, y, z, w)."""
    av, aw = a[:, :3], a[:, 3:4]
    bv, bw = b[:, :3], b[:, 3:4]
    v = aw * bv + bw * av + np.cross(av, bv)
    w = aw * bw - np.einsum("ij,ij->i", av, bv)[:, None]
    return np.hstack([v, w])


class McapLogger:
    """Writes a run's MCAP log while it runs (see the module documentation for what is written).

    Args:
        path: the log file to produce; written as ``<path>.part`` until :meth:`finish`/:meth:`abort`.
        arm: the controller's arm (its URDF text, kinematics, joint names and plane).
        tf_rate: rate [Hz] of simulated time of ``/tf`` and the arrows (default 50: viewers advise topics of at
            most 60 Hz and keep ~10k transforms per frame; not the control rate).
        scenario: the scenario as data (``Scenario.to_dict()``), written on ``/comanip/scenario``.
        metadata: extra key/value pairs for the ``comanip`` metadata record (values turned into strings).
        flush_every: at most this much simulated time [s] between two flushes.
        force_scale: arrow length per newton [m/N]; velocity_scale: arrow length per m/s [m·s/m].
        compression: ``"zstd"`` (default), ``"lz4"`` or ``"none"``.
        chunk_size: bytes (uncompressed) after which the writer closes a chunk by itself (between flushes).
        start_time_ns: the log time [ns since the Unix epoch] of simulated time 0 (default: the wall clock when
            :meth:`start` is called).
        metrics_rate: rate [Hz] of simulated time of the running metrics on ``/comanip/metrics`` (default 2).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        arm: PlanarArm,
        *,
        tf_rate: float = 50.0,
        scenario: Mapping[str, Any] | None = None,
        metadata: Mapping[str, Any] | None = None,
        flush_every: float = 1.0,
        force_scale: float = 0.1,
        velocity_scale: float = 5.0,
        compression: str = "zstd",
        chunk_size: int = 16 * 1024 * 1024,
        start_time_ns: int | None = None,
        metrics_rate: float = 2.0,
    ) -> None:
        for name, value in (("tf_rate", tf_rate), ("flush_every", flush_every), ("force_scale", force_scale),
                            ("velocity_scale", velocity_scale), ("metrics_rate", metrics_rate)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise InvalidParameter(name, value, "a finite number > 0")
        if start_time_ns is not None and not (
            isinstance(start_time_ns, int | np.integer) and not isinstance(start_time_ns, bool)
            and 0 <= int(start_time_ns) < 2**62
        ):
            raise InvalidParameter("start_time_ns", start_time_ns, "an integer number of nanoseconds since the "
                                   "Unix epoch, >= 0 (e.g. time.time_ns())")
        if compression not in ("zstd", "lz4", "none"):
            raise InvalidParameter("compression", compression, "'zstd', 'lz4' or 'none'")
        self.path = Path(path)
        self.part = part_path(self.path)
        self.arm = arm
        self.tf_rate = float(tf_rate)
        self.metrics_rate = float(metrics_rate)
        self.start_time_ns = int(start_time_ns) if start_time_ns is not None else None
        self.flush_every = float(flush_every)
        self.force_scale = float(force_scale)
        self.velocity_scale = float(velocity_scale)
        self.scenario = dict(scenario) if scenario is not None else None
        self.metadata = {str(k): str(v) for k, v in (metadata or {}).items()}
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self._topic_of: dict[foxglove.Channel, str] = {}
        self._pieces: dict[tuple[bytes, tuple[bytes, ...], tuple[bytes, ...]], list[str]] = {}  # see _fill

        self._state = "new"  # new -> open -> closed
        self._on_close: list[Any] = []  # called once the log is closed (finish_on_signals' handlers come back)
        self._file: Any = None
        self._writer: Any = None
        self._context: foxglove.Context | None = None  # this log's channels, apart from any other logger's
        self._ch: dict[str, foxglove.Channel] = {}
        self._rec: Recording | None = None
        self._next_row = 0
        self._next_event = 0
        self._last_tf_k: int | None = None
        self._last_metrics_k: int | None = None
        self._start_ns = 0  # the log time of simulated time 0, set by start()
        self._last_ns = 0
        self._rows = 0
        self._events_written = 0
        n, na = arm.n, len(arm.active_indices)
        # the running metrics over the rows written so far (those with every number finite), summed as the
        # run's metrics are
        self._totals = RowTotals(n, na)
        self._metrics_t0: float | None = None
        self._suffix: dict[int, bytes] = {}
        # the same texts by code (phase << 8 | flags), for the compiled formatter
        self._suffix_table: list[bytes] = [b""] * 1024
        self.message_counts: dict[str, int] = {}
        self._prepare_kinematics()

    # ------------------------------------------------------------------ #
    # set-up                                                              #
    # ------------------------------------------------------------------ #
    def _prepare_kinematics(self) -> None:
        """The link tree (world -> URDF root link -> ... every link) and, for each parent -> child pair, either
        the constant transform (both on one joint) or the constants of ``A · Rot(axis, q_j) · B`` across the one
        revolute joint ``j`` between them (A = parent frame⁻¹ · joint placement, B = child frame in joint j)."""
        arm = self.arm
        model = arm.model
        self._model = model
        self._data = model.createData()  # our own: the simulator's arm.data is its scratch space
        body = pin.FrameType.BODY
        frames = model.frames
        links = [i for i in range(len(frames)) if frames[i].type == body]

        def parent_link(fid: int) -> int | None:
            p = frames[fid].parentFrame
            seen = 0
            while p != 0 and frames[p].type != body and seen < len(frames):
                p = frames[p].parentFrame
                seen += 1
            return None if p == 0 or frames[p].type != body else p

        data = self._data
        pin.framesForwardKinematics(model, data, pin.neutral(model))
        # pairs: ("const", tail) or ("rev", pj, cj, idx_q, axis, qA, RA, tA, qB, tB) or ("fk", par, fid, pj, cj)
        self._pairs: list[tuple[Any, ...]] = []
        self._links: list[tuple[int | None, int]] = []
        names = {fid: frames[fid].name for fid in links}
        for fid in links:
            par = parent_link(fid)
            child_name = names[fid]
            if par is None and child_name == _ROOT:
                continue  # the URDF's root link is itself called "world"
            parent_name = names[par] if par is not None else _ROOT
            self._links.append((par, fid))
            pj = json.dumps(parent_name).encode()
            cj = json.dumps(child_name).encode()
            pjoint = frames[par].parentJoint if par is not None else 0
            j = frames[fid].parentJoint
            if j == pjoint:
                o = data.oMf
                m = o[fid] if par is None else o[par].actInv(o[fid])
                self._pairs.append(("const", _TF_BODY % (pj, cj, *m.translation, *_quat(m.rotation))))
            elif model.parents[j] == pjoint and model.joints[j].nq == 1:
                pa = frames[par].placement if par is not None else pin.SE3.Identity()
                a_ = pa.inverse() * model.jointPlacements[j]
                b_ = frames[fid].placement
                axis = np.asarray(data.joints[j].S, dtype=float).ravel()[3:6]
                linear = np.asarray(data.joints[j].S, dtype=float).ravel()[:3]
                if np.linalg.norm(linear) > 0 or abs(np.linalg.norm(axis) - 1) > 1e-12:
                    self._pairs.append(("fk", par, fid, pj, cj))
                    continue
                self._pairs.append(("rev", pj, cj, model.joints[j].idx_q, axis, np.array(_quat(a_.rotation)),
                                    np.array(a_.rotation), np.array(a_.translation), np.array(_quat(b_.rotation)),
                                    np.array(b_.translation)))
            else:
                self._pairs.append(("fk", par, fid, pj, cj))
        self._link_names = [names[f] for _, f in self._links]
        pl = arm.plane
        self._basis = np.asarray(pl.basis, dtype=float)
        self._origin = np.asarray(pl.origin, dtype=float)
        self._normal = np.asarray(pl.normal, dtype=float)
        self._origin2 = (0.0, 0.0)  # the first joint's axis is the plane's origin (in-plane coordinates)

    def _transforms(self, q: np.ndarray) -> list[list[bytes]]:
        """For each row of ``q`` (K × n), the transform bodies (after their timestamp head) of every link."""
        k = q.shape[0]
        cols: list[list[bytes]] = []
        for pair in self._pairs:
            kind = pair[0]
            if kind == "const":
                cols.append([pair[1]] * k)
            elif kind == "rev":
                _, pj, cj, iq, ax, qa, ra, ta, qb, tb = pair
                th = q[:, iq]
                c, s_ = np.cos(th), np.sin(th)
                h_c, h_s = np.cos(0.5 * th), np.sin(0.5 * th)
                qj = np.column_stack([ax[0] * h_s, ax[1] * h_s, ax[2] * h_s, h_c])
                quat = _qmul(_qmul(np.broadcast_to(qa, (k, 4)), qj), np.broadcast_to(qb, (k, 4)))
                rtb = (np.outer(c, tb) + np.outer(s_, np.cross(ax, tb)) + np.outer((1.0 - c) * float(ax @ tb), ax))
                tr = ta + rtb @ ra.T
                cols.append(self._fill(_TF_BODY, np.hstack([tr, quat]), 17, head=(pj, cj)))
            else:
                _, par, fid, pj, cj = pair
                col = []
                model, data = self._model, self._data
                for row in q:
                    pin.framesForwardKinematics(model, data, row)
                    o = data.oMf
                    m = o[fid] if par is None else o[par].actInv(o[fid])
                    col.append(_TF_BODY % (pj, cj, *m.translation, *_quat(m.rotation)))
                cols.append(col)
        return [list(r) for r in zip(*cols)]

    def _arrows(self, hp: np.ndarray, f: np.ndarray, hv: np.ndarray) -> list[tuple[bytes, bytes]]:
        """For each row, the force and velocity scene entities (after their timestamp head): the force's arrow
        ends at the handle (tail at ``handle − force_scale·F``), the velocity's starts there."""
        pos = self._origin + hp @ self._basis.T
        out = []
        ents = []
        for vec, scale, name, shows, color, width, into in (
            (f, self.force_scale, b"force", _FORCE_SHOWS, _FORCE_COLOR, _FORCE_WIDTH, True),
            (hv, self.velocity_scale, b"velocity", _VELOCITY_SHOWS, _VELOCITY_COLOR, _VELOCITY_WIDTH, False),
        ):
            w = vec @ self._basis.T
            mag = np.sqrt(np.einsum("ij,ij->i", w, w))
            length = mag * scale
            show = np.isfinite(length) & (length > 1e-6) & np.isfinite(pos).all(axis=1)
            d = w / np.where(show, mag, 1.0)[:, None]
            tails = pos - d * length[:, None] if into else pos
            qw = 1.0 + d[:, 0]
            qv = np.column_stack([np.zeros_like(qw), -d[:, 2], d[:, 1], qw])
            flip = qw < 1e-12
            if flip.any():  # d = -x: half a turn about an axis orthogonal to x
                ax = self._normal.copy()
                ax[0] = 0.0
                ax = ax / np.linalg.norm(ax) if np.linalg.norm(ax) > 1e-9 else np.array([0.0, 0.0, 1.0])
                qv[flip] = [ax[0], ax[1], ax[2], 0.0]
            qv /= np.linalg.norm(qv, axis=1)[:, None]
            head_len = np.minimum(0.2, 0.4 * length)
            k = len(length)
            vals = np.nan_to_num(np.column_stack([tails, qv, length - head_len, np.full(k, width[0]), head_len,
                                                  np.full(k, width[1])]))
            mags = np.nan_to_num(mag, nan=0.0, posinf=0.0, neginf=0.0).tolist()
            visible = show.tolist()
            arrows = self._fill(_ARROW, vals, 9, tail=(color,))
            ents.append([_ENTITY % (name, shows, mags[i], arrows[i] if visible[i] else b"") for i in range(k)])
        out = list(zip(ents[0], ents[1]))
        return out

    def _fill(self, template: bytes, vals: np.ndarray, digits: int, head: tuple[bytes, ...] = (),
              tail: tuple[bytes, ...] = ()) -> list[bytes]:
        """``template % (*head, *row, *tail)`` for each row of ``vals``, the numbers as ``%.<digits>g`` (the
        template's ``%s`` fields all before or all after them): in compiled code when it is built."""
        if _native is None:
            return [template % (*head, *v, *tail) for v in vals.tolist()]
        key = (template, head, tail)
        pieces = self._pieces.get(key)
        if pieces is None:  # the template cut at its numbers, the %s fields filled in
            parts = template.split(b"%%.%dg" % digits)
            parts[0] = parts[0] % head if head else parts[0]
            parts[-1] = parts[-1] % tail if tail else parts[-1]
            pieces = self._pieces[key] = [x.decode() for x in parts]
        return _native.format_rows(np.ascontiguousarray(vals), pieces, digits, np.zeros(len(vals), dtype=np.int64),
                                   [b""], "")

    def _build_state_format(self) -> bytes:
        n, na = self.arm.n, len(self.arm.active_indices)
        f = STATE_NUMBER_FORMAT
        sizes = {"number": 0, "joints": n, "active": na, "plane": 2}
        parts = []
        for name, kind, _ in STATE_FIELDS:
            if kind not in sizes:
                continue
            k = sizes[kind]
            parts.append(f'"{name}":{f}' if k == 0 else f'"{name}":[' + ",".join([f] * k) + "]")
        fmt = "{" + ",".join(parts) + ",%s}"
        # the same template cut at its numbers, for the compiled formatter: pieces, then the flags, then tail
        pieces = fmt.split(f)
        last, self._state_tail = pieces[-1].split("%s")
        self._state_pieces = [*pieces[:-1], last]
        return fmt.encode()

    def _state_texts(self, block: np.ndarray, codes: np.ndarray) -> list[bytes]:
        """The state messages of a block of rows: the template filled with each row's numbers (``%.10g``)
        and the flags of its code. The hot loop of the log: in compiled code (``std::to_chars``, the same
        text as printf's ``%.10g``, ~3× cheaper) when comanip was built with it, else one ``%`` per row."""
        table = self._suffix_table
        for c in np.unique(codes).tolist():
            if c not in self._suffix:
                s = self._make_suffix(c)
                if 0 <= c < len(table):
                    table[c] = s
        if _native is not None and 0 <= int(codes.min()) and int(codes.max()) < len(table):
            return _native.format_rows(np.ascontiguousarray(block), self._state_pieces, 10, codes, table,
                                       self._state_tail)
        fmt, suffix = self._state_fmt, self._suffix
        return [fmt % r for r in zip(*block.T.tolist(), [suffix[c] for c in codes.tolist()])]

    def _make_suffix(self, code: int) -> bytes:
        phase, flags = code >> 8, code & 0xFF
        pname = Phase(phase).name if 0 <= phase < len(Phase) else "UNKNOWN"
        state = flags & 0x3
        sname = MotionState(state).name if state < len(MotionState) else "UNKNOWN"

        def b(bit: int) -> str:
            return "true" if flags & bit else "false"

        s = (f'"force_valid":{b(64)},"phase":{phase},"phase_name":"{pname}","state":{state},'
             f'"state_name":"{sname}","saturated":{b(4)},"fault":{b(8)},"fresh":{b(16)},"finite":{b(32)}').encode()
        self._suffix[code] = s
        return s

    # ------------------------------------------------------------------ #
    # life cycle                                                          #
    # ------------------------------------------------------------------ #
    def __enter__(self) -> McapLogger:
        self.start()
        return self

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if self._state != "open":
            return
        if exc_type is None:
            self.finish(None)
        else:
            reason = "interrupted" if isinstance(exc, KeyboardInterrupt) else f"stopped by an error: {exc!r}"
            self.abort(reason)

    @property
    def closed(self) -> bool:
        return self._state == "closed"

    def _open_locked(self) -> Any:
        """``<path>.part``, created or emptied, open for writing and exclusively locked by this process; a lock
        held by another process raises :class:`LogInUse` at once (nothing of that file is touched)."""
        flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0)
        for _ in range(100):
            fd = os.open(self.part, flags, 0o644)
            try:
                if fcntl is not None:
                    try:
                        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    except BlockingIOError:
                        raise LogInUse(self.path, self.part, _lock_holder(fd)) from None
                # the name may have moved on while we waited (the holder renamed it when it finished):
                # lock the file that is at that name now
                try:
                    here = os.stat(self.part)
                except FileNotFoundError:
                    here = None
                mine = os.fstat(fd)
                if here is not None and (here.st_dev, here.st_ino) == (mine.st_dev, mine.st_ino):
                    os.ftruncate(fd, 0)
                    return os.fdopen(fd, "wb")
            except BaseException:
                os.close(fd)
                raise
            os.close(fd)
        raise LogError(f"cannot lock {str(self.part)!r}: the file keeps being replaced by another process")

    def start(self) -> None:
        """Lock and create ``<path>.part`` (:class:`LogInUse` if another process is writing it), register the
        schemas and channels, write the URDF, the scenario and the ``comanip`` metadata record, and flush."""
        if self._state != "new":
            raise LogError(f"the log {str(self.path)!r} was already started; make a new McapLogger for a new run")
        parent = self.path.parent
        if not parent.is_dir():
            raise LogError(f"cannot write the log {str(self.path)!r}: directory {str(parent)!r} does not exist; "
                           "create it or choose another --out")
        try:
            self._file = self._open_locked()
        except OSError as e:
            raise LogError(f"cannot write the log {str(self.path)!r}: {e.strerror or e}") from e
        self._start_ns = self.start_time_ns if self.start_time_ns is not None else time.time_ns()
        self._last_ns = self._start_ns
        comp = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, "none": None}[self.compression]
        options = MCAPWriteOptions(
            compression=comp, compression_level=_ZSTD_LEVEL if self.compression == "zstd" else 0,
            compression_threads=0,  # compressed in this thread: the same bytes every time, no extra threads
            # each chunk built in memory and written whole when it is finished (a flush): the file only ever
            # ends in complete chunks, and grows only at a flush (else the SDK streams a chunk into the file
            # and seeks back to its header)
            disable_seeking=True,
            chunk_size=self.chunk_size, profile="",
        )
        self._context = ctx = foxglove.Context()
        try:
            self._writer = foxglove.open_mcap(self._file, context=ctx, writer_options=options)
        except RuntimeError as e:  # foxglove's error for a file it cannot write
            self._file.close()
            raise LogError(f"cannot write the log {str(self.part)!r}: {e}") from e
        all_schemas = {**SCHEMAS, "comanip.Metrics": metrics_schema()}
        schemas = {name: foxglove.Schema(name=name, encoding="jsonschema", data=json_text(s).encode())
                   for name, s in all_schemas.items()}
        arm = self.arm
        meshes, mesh_warnings = self._mesh_scene()
        names_meta = {"joint_names": json_text(list(arm.joint_names)),
                      "active_names": json_text(list(arm.active_names))}
        for topic, schema in TOPICS.items():
            if (topic == ROBOT_DESCRIPTION_TOPIC and arm.urdf is None) or (topic == MESHES_TOPIC and meshes is None):
                continue
            meta = names_meta if topic == STATE_TOPIC else {}
            self._ch[topic] = foxglove.Channel(topic, message_encoding="json", schema=schemas[schema], context=ctx,
                                               metadata=meta)
        self._state_fmt = self._build_state_format()
        self._topic_of = {ch: topic for topic, ch in self._ch.items()}
        pl = arm.plane
        info = {
            "comanip_version": __version__,
            "robot": str(arm.model.name),
            "source": str(arm.source),
            "joint_names": json_text(list(arm.joint_names)),
            "active_names": json_text(list(arm.active_names)),
            "passive_name": arm.passive_name,
            "handle_frame": arm.handle_frame,
            "links": json_text(self._link_names),
            "plane": json_text({"origin": pl.origin.tolist(), "e1": pl.e1.tolist(), "e2": pl.e2.tolist(),
                                "normal": pl.normal.tolist()}),
            "start_time_ns": str(self._start_ns),
            "start_time": _iso(self._start_ns),
            "tf_rate": repr(self.tf_rate),
            "metrics_rate": repr(self.metrics_rate),
            "flush_every": repr(self.flush_every),
            "force_scale": repr(self.force_scale),
            "velocity_scale": repr(self.velocity_scale),
            "state_number_format": STATE_NUMBER_FORMAT,
        }
        info.update(self.metadata)
        self._state = "open"
        self._write_metadata("comanip", info)
        t0 = self._start_ns
        if arm.urdf is not None:
            self._add(ROBOT_DESCRIPTION_TOPIC, t0, json_text({"data": arm.urdf}))
        else:
            msg = (f"no URDF text for {arm.model.name!r} (the arm was built from a pinocchio.Model): "
                   "/robot_description is not written, the 3D panel shows the /tf frames only")
            _log.warning("%s", msg)
            self._log_event(t0, "no_urdf", msg, 3)
            self._events_written += 1
        if meshes is not None:
            self._add(MESHES_TOPIC, t0, json_text(meshes))
        for msg in mesh_warnings:
            _log.warning("%s", msg)
            self._log_event(t0, "mesh_missing", msg, 3)
            self._events_written += 1
        if self.scenario is not None:
            sc = _clean(self.scenario)
            self._add(SCENARIO_TOPIC, t0, json_text({
                "name": str(sc.get("name", "")), "description": str(sc.get("description", "")),
                "json": json_text(sc)}))
        self._flush()

    def _mesh_scene(self) -> tuple[dict[str, Any] | None, list[str]]:
        """The URDF's mesh visuals as one ``foxglove.SceneUpdate`` (None without any that loads), and the
        warnings about those left out. A visual never fails a run: an unreadable URDF is one more warning."""
        from comanip.log.meshes import mesh_scene

        arm = self.arm
        if arm.urdf is None:
            return None, []
        base = arm.urdf_path.parent if arm.urdf_path is not None else None
        try:
            scene = mesh_scene(arm.urdf, base_dir=base, stamp_ns=self._start_ns)
        except ComanipError as e:
            return None, [f"the URDF's mesh visuals are not embedded: {e}"]
        if scene is None:
            return None, []
        return (scene.update if scene.count else None), list(scene.warnings)

    def _add(self, topic: str, ns: int, text: str) -> None:
        self._ch[topic].log(text.encode(), log_time=ns)
        self.message_counts[topic] = self.message_counts.get(topic, 0) + 1

    def _emit(self, out: list[tuple[foxglove.Channel, int, bytes]]) -> None:
        """Log (channel, log time, data) messages, in order (the writer sets publish time = log time)."""
        if not out:
            return
        for ch, ns, data in out:
            ch.log(data, log_time=ns)
        counts = self.message_counts
        for ch, c in Counter([m[0] for m in out]).items():
            t = self._topic_of[ch]
            counts[t] = counts.get(t, 0) + c

    def _log_event(self, ns: int, name: str, message: str, level: int,
                   out: list[tuple[foxglove.Channel, int, bytes]] | None = None) -> None:
        lvl = int(level) if isinstance(level, int | np.integer) and 0 <= int(level) <= 5 else 0
        self._last_ns = max(self._last_ns, ns)
        text = json_text({"timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}, "level": lvl,
                          "message": str(message), "name": str(name), "file": "", "line": 0})
        if out is None:
            self._add(EVENTS_TOPIC, ns, text)
        else:
            out.append((self._ch[EVENTS_TOPIC], ns, text.encode()))

    def _flush(self) -> None:
        """Finish the current chunk (compressed, with its message index) and hand it to the OS."""
        try:
            self._writer.flush()
        except RuntimeError as e:  # foxglove's error when the file cannot be written (disk full, ...)
            raise OSError(f"the MCAP writer failed: {e}") from e
        self._file.flush()

    def _write_metadata(self, name: str, info: Mapping[str, str]) -> None:
        """An MCAP metadata record (the writer finishes the current chunk first)."""
        try:
            self._writer.write_metadata(name, dict(info))
        except RuntimeError as e:
            raise OSError(f"the MCAP writer failed: {e}") from e

    def _close_channels(self) -> None:
        """Unadvertise this log's channels (to any other sink of its context) and drop them."""
        for ch in self._ch.values():
            with contextlib.suppress(Exception):
                ch.close()
        self._ch, self._topic_of, self._context = {}, {}, None

    def _release(self) -> None:
        """Close the writer (as far as it still can write), the channels and the file, without raising."""
        if self._writer is not None:
            with contextlib.suppress(Exception):
                self._writer.close()
        self._close_channels()
        with contextlib.suppress(Exception):
            self._file.close()

    def _set_closed(self) -> None:
        """Mark the log closed and run what waited for it (:func:`finish_on_signals` restoring its handlers)."""
        self._state = "closed"
        hooks, self._on_close = self._on_close, []
        for hook in hooks:
            with contextlib.suppress(Exception):
                hook()

    # ------------------------------------------------------------------ #
    # rows                                                                #
    # ------------------------------------------------------------------ #
    def write_rows(self, rec: Recording, start: int, stop: int) -> None:
        """Write rows ``[start, stop)`` of ``rec`` (state, /tf and arrows at ``tf_rate``, the events up to the
        last row's period), then flush. Rows already written are skipped; rows must be complete (below
        ``rec.count``). ``rec`` may be a block that is reused (:meth:`Recording.recycle`): the rows are counted
        from its ``first_row``, its events from its ``first_event``."""
        if self._state != "open":
            raise LogError(f"the log {str(self.path)!r} is not open (call start() first; after finish() or "
                           "abort() nothing more can be written)")
        if rec.joint_names != self.arm.joint_names:
            raise LogError(f"the recording's joints {list(rec.joint_names)} are not the logged arm's "
                           f"{list(self.arm.joint_names)}")
        self._rec = rec
        start = max(int(start), self._next_row - rec.first_row)
        stop = min(int(stop), rec.count)
        try:
            t = rec.t
            i = start
            while i < stop:
                limit = t[i] + self.flush_every * (1.0 - 1e-9)
                j = i + int(np.searchsorted(t[i:stop], limit, side="left"))
                j = max(j, i + 1)
                self._segment(rec, i, j)
                self._flush()
                i = j
            if stop > start:
                self._next_row = rec.first_row + stop
        except OSError as e:
            raise LogError(f"cannot write the log {str(self.part)!r}: {e.strerror or e}") from e

    def _segment(self, rec: Recording, a: int, b: int) -> None:
        t = rec.t[a:b]
        q, v, qr, vr = rec.q[a:b], rec.v[a:b], rec.q_ref[a:b], rec.v_ref[a:b]
        f, fm = rec.force[a:b], rec.force_meas[a:b]
        hp, hv = rec.handle_pos[a:b], rec.handle_vel[a:b]
        fvalid = np.isfinite(fm).all(axis=1)
        if not fvalid.all():
            fm = np.where(fvalid[:, None], fm, 0.0)
        rx, ry = hp[:, 0] - self._origin2[0], hp[:, 1] - self._origin2[1]
        r = np.hypot(rx, ry)
        with np.errstate(invalid="ignore", divide="ignore"):
            ft = np.where(r > 0, (rx * f[:, 1] - ry * f[:, 0]) / np.where(r > 0, r, 1.0), 0.0)
        block = np.column_stack([
            t, q, v, qr, vr, q - qr, v - vr, rec.u_ff[a:b], rec.tau_cmd[a:b], rec.tau[a:b], f, fm, hp, hv,
            np.hypot(hv[:, 0], hv[:, 1]), rec.ref_speed[a:b], np.hypot(f[:, 0], f[:, 1]), ft,
        ])
        finite = np.isfinite(block).all(axis=1)
        if not finite.all():
            block = np.nan_to_num(block, nan=0.0, posinf=_HUGE, neginf=-_HUGE)
        ns = self._start_ns + np.rint(np.maximum(t, 0.0) * 1e9).astype(np.int64)
        codes = ((rec.phase[a:b].astype(np.int64) << 8) | (rec.state[a:b].astype(np.int64) & 0x3)
                 | (rec.saturated[a:b].astype(np.int64) << 2) | (rec.fault[a:b].astype(np.int64) << 3)
                 | (rec.fresh[a:b].astype(np.int64) << 4) | (finite.astype(np.int64) << 5)
                 | (fvalid.astype(np.int64) << 6))
        # /tf instants: the first row of each 1/tf_rate slot of simulated time
        slot = np.floor(t * self.tf_rate + 1e-6).astype(np.int64)
        prev = np.empty_like(slot)
        prev[0] = self._last_tf_k if self._last_tf_k is not None else slot[0] - 1
        prev[1:] = slot[:-1]
        tf_rows = np.flatnonzero((slot != prev) & np.isfinite(q).all(axis=1))
        self._last_tf_k = int(slot[-1])
        tf_at: dict[int, tuple[list[bytes], tuple[bytes, bytes]]] = {}
        if len(tf_rows):
            tfs = self._transforms(q[tf_rows])
            arrows = self._arrows(hp[tf_rows], f[tf_rows], hv[tf_rows])
            tf_at = dict(zip(tf_rows.tolist(), zip(tfs, arrows)))
        # events up to this segment's end (before the next row's time)
        t_end = rec.t[b] if b < rec.count else t[-1] + rec.dt * (1.0 - 1e-9)
        events: dict[int, list[Any]] = {}
        evs, e0 = rec.events, rec.first_event
        self._next_event = max(self._next_event, e0)
        while self._next_event - e0 < len(evs) and evs[self._next_event - e0].t < t_end:
            ev = evs[self._next_event - e0]
            events.setdefault(int(np.searchsorted(t, ev.t, side="right")), []).append(ev)
            self._next_event += 1
        metrics_at = self._running_metrics(rec, a, b, q - qr, hv, f, finite, events)

        times = ns.tolist()
        datas = self._state_texts(block, codes)
        cid = self._ch[STATE_TOPIC]
        tf_cid, ar_cid, m_cid = self._ch[TF_TOPIC], self._ch[ARROWS_TOPIC], self._ch[METRICS_TOPIC]
        out: list[tuple[foxglove.Channel, int, bytes]] = []
        cids = itertools.repeat(cid)
        done = 0  # state rows [0, done) are in `out`
        for i in sorted(events.keys() | tf_at.keys() | metrics_at.keys()):
            if i in events:  # events before row i
                out.extend(zip(cids, times[done:i], datas[done:i]))
                done = i
                self._write_events(events[i], out)
            if i in tf_at or i in metrics_at:  # /tf, arrows and running metrics right after row i
                out.extend(zip(cids, times[done:i + 1], datas[done:i + 1]))
                done = i + 1
                n = times[i]
            if i in tf_at:
                body, (fe, ve) = tf_at[i]
                head = _TF_HEAD % (n // 1_000_000_000, n % 1_000_000_000)
                out.append((tf_cid, n, b'{"transforms":[' + b",".join([head + x for x in body]) + b"]}"))
                out.append((ar_cid, n, b'{"deletions":[],"entities":[' + head + fe + b"," + head + ve + b"]}"))
            if i in metrics_at:
                out.append((m_cid, n, metrics_at[i]))
        out.extend(zip(cids, times[done:], datas[done:]))
        self._emit(out)
        k = b - a
        self._rows += k
        self._last_ns = max(self._last_ns, times[-1])

    def _running_metrics(self, rec: Recording, a: int, b: int, err: np.ndarray, hv: np.ndarray, f: np.ndarray,
                         finite: np.ndarray, events: dict[int, list[Any]]) -> dict[int, bytes]:
        """Add rows ``[a, b)`` to the running totals (:class:`~comanip.sim.metrics.RowTotals`, as the run's
        metrics sum them); return the ``/comanip/metrics`` messages of this segment by row (the first row of
        each ``1/metrics_rate`` slot of simulated time), each over the rows up to and including its own. Rows
        with a non-finite number are left out of the sums and maxima (not of the saturated time)."""
        tot, dt = self._totals, rec.dt
        t = rec.t[a:b]
        if self._metrics_t0 is None:
            self._metrics_t0 = float(t[0])
        speed = np.hypot(hv[:, 0], hv[:, 1])
        power = np.einsum("ij,ij->i", f, hv)
        tau, sat = rec.tau[a:b], rec.saturated[a:b]

        def feed(lo: int, hi: int) -> None:
            ok = finite[lo:hi]
            tot.add(err[lo:hi][ok], speed[lo:hi][ok], tau[lo:hi][ok], power[lo:hi][ok], np.count_nonzero(sat[lo:hi]))

        slot = np.floor(t * self.metrics_rate + 1e-6).astype(np.int64)
        prev = np.empty_like(slot)
        prev[0] = self._last_metrics_k if self._last_metrics_k is not None else slot[0] - 1
        prev[1:] = slot[:-1]
        self._last_metrics_k = int(slot[-1])
        keys = sorted(events)
        counts = np.cumsum([len(events[k]) for k in keys]) if keys else np.zeros(0, dtype=np.int64)
        out: dict[int, bytes] = {}
        done = 0
        for i in np.flatnonzero(slot != prev).tolist():
            feed(done, i + 1)
            done = i + 1
            j = int(np.searchsorted(keys, i, side="right"))  # this segment's events before row i + 1
            msg = {
                "running": True, "t": float(t[i]), "duration_s": float(t[i]) - self._metrics_t0 + dt,
                "tracking_rms_rad": list(tot.tracking_rms(max(tot.rows, 1))), "tracking_max_rad": tot.err_max.tolist(),
                "peak_speed": tot.speed_max, "peak_torque": tot.torque_max.tolist(),
                "saturation_time_s": tot.saturated * dt, "operator_work": tot.power.value * dt,
                "events": self._events_written + (int(counts[j - 1]) if j else 0),
            }
            out[i] = json_text(_clean_numbers(msg)).encode()
        feed(done, len(t))
        self._events_written += int(counts[-1]) if keys else 0
        return out

    def _write_events(self, evs: list[Any], out: list[tuple[foxglove.Channel, int, bytes]] | None = None) -> None:
        for ev in evs:
            t = float(ev.t)
            ns = self._start_ns + round(max(t, 0.0) * 1e9) if math.isfinite(t) else self._last_ns
            self._log_event(ns, ev.name, ev.message, ev.level, out)

    # ------------------------------------------------------------------ #
    # the end                                                             #
    # ------------------------------------------------------------------ #
    def _write_remaining_events(self) -> None:
        rec = self._rec
        if rec is None:
            return
        evs, e0 = rec.events, rec.first_event
        rest = evs[max(self._next_event - e0, 0):]
        self._next_event = e0 + len(evs)
        self._write_events(rest)

    def _close(self, status: str, extra: Mapping[str, str] | None = None) -> None:
        info = {"status": str(status), "rows": str(self._rows), "t_end_ns": str(self._last_ns)}
        info.update(extra or {})
        self._write_metadata("comanip.status", info)
        try:
            self._writer.close()  # the summary and indexes
        except RuntimeError as e:
            raise OSError(f"the MCAP writer failed: {e}") from e
        self._close_channels()
        self._file.flush()
        # renamed while still locked: a run waiting for the lock then finds the name gone and makes a new file
        os.replace(self.part, self.path)
        self._file.close()
        self._set_closed()

    def finish(self, metrics: Mapping[str, Any] | None = None, *, status: str = "completed") -> Path:
        """Write the remaining events and the metrics, finish the file (summary and indexes) and rename it to
        ``path``; ``status`` ("completed", "diverged", "interrupted", ...) goes into the ``comanip.status``
        metadata record. Returns the path. A second call does nothing."""
        if self._state == "closed":
            return self.path
        if self._state != "open":
            raise LogError(f"the log {str(self.path)!r} was never started")
        try:
            self._write_remaining_events()
            if metrics is not None:  # after the running metrics, at the last row's time
                self._add(METRICS_TOPIC, self._last_ns, json_text(_metrics_message(metrics)))
            self._close(status)
        except BaseException as e:
            if self._state != "closed":  # what was written stays in the .part; release it
                self._release()
                self._set_closed()
            if isinstance(e, OSError):
                raise LogError(f"cannot finish the log {str(self.part)!r}: {e.strerror or e}; what was written "
                               f"stays there: `comanip recover {self.part} {self.path}` restores it") from e
            raise
        _log.info("log written: %s", self.path)
        return self.path

    def discard(self) -> None:
        """Drop a log whose run never began (its set-up failed after :meth:`start`): delete ``<path>.part`` and
        release it; an existing ``path`` is left as it was. Does nothing once the log is finished."""
        if self._state != "open":
            return
        with contextlib.suppress(OSError):
            self.part.unlink()
        self._release()
        self._set_closed()

    def abort(self, reason: str = "aborted") -> Path | None:
        """Finish the file with what it has so far (plus the Recording's complete rows not yet written), with a
        warning event saying why, so that it is still a valid indexed file at ``path``. Never raises: if even
        that fails, the ``.part`` file is left for ``comanip recover`` and None is returned."""
        if self._state != "open":
            return self.path if self._state == "closed" else None
        try:
            rec = self._rec
            if rec is not None and rec.first_row + rec.count > self._next_row:
                with contextlib.suppress(Exception):
                    self._segment(rec, max(self._next_row - rec.first_row, 0), rec.count)
                    self._next_row = rec.first_row + rec.count
            self._write_remaining_events()
            self._log_event(self._last_ns, "log_aborted", f"the log ends here: {reason}", 3)
            self._close("aborted", {"reason": str(reason)})
            _log.warning("the log was finished early (%s): %s", reason, self.path)
            return self.path
        except Exception as e:  # the exception that brought us here matters more
            _log.error("could not finish the log %s (%s); recover it with `comanip recover %s OUT`",
                       self.part, e, self.part)
            self._release()
            self._set_closed()
            return None
