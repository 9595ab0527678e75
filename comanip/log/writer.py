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
each chunk written whole) through one ``foxglove.Context`` per logger, so that two loggers in one process never
share a channel; the SDK writes a channel's record with its first message, so a topic that got no message is not
in the file. The rows are formatted, compressed and written by the log's own thread
(:class:`~comanip.log.background.WriterThread`), so that the run loop does not wait for them.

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
import logging
import math
import os
import time
from collections import Counter
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import foxglove
import numpy as np
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from comanip import __version__
from comanip.exceptions import InvalidParameter
from comanip.log.background import WriterThread
from comanip.log.files import LogError, open_locked, part_path
from comanip.log.meshes import arm_mesh_scene
from comanip.log.running import RunningMetrics, slot_starts
from comanip.log.schemas import TOPICS, Topic
from comanip.log.texts import (
    STATE_NUMBER_FORMAT,
    TF_HEAD,
    MessageTexts,
    clean,
    iso_time,
    json_channels,
    json_text,
    metrics_message,
)
from comanip.model import PlanarArm
from comanip.sim.recording import Event, Recording

__all__ = ["McapLogger"]

_log = logging.getLogger("comanip")

# zstd level 1 rather than the library's default 3: twice as fast on the log's messages, and smaller on them
_ZSTD_LEVEL = 1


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

        self._state = "new"  # new -> open -> closed
        self._on_close: list[Any] = []  # called once the log is closed (finish_on_signals' handlers come back)
        self._file: Any = None
        self._writer: Any = None
        self._context: foxglove.Context | None = None  # this log's channels, apart from any other logger's
        self._ch: dict[str, foxglove.Channel] = {}
        self._rec: Recording | None = None  # the last recording handed over (abort() writes its other rows)
        self._shipped_row = 0  # the run's rows [0, _shipped_row) and events [0, _shipped_event) are handed over
        self._shipped_event = 0
        self._thread: WriterThread | None = None  # writes the blocks handed over (started by start())
        self._pending: list[Event] = []  # events handed over, not written yet (after the rows written so far)
        self._last_tf_k: int | None = None
        self._start_ns = 0  # the log time of simulated time 0, set by start()
        self._last_ns = 0
        self._rows = 0
        # the running metrics over the rows written so far (those with every number finite), summed as the
        # run's metrics are
        self._metrics = RunningMetrics(arm.n, len(arm.active_indices), self.metrics_rate)
        self.message_counts: dict[str, int] = {}
        self._texts = MessageTexts(arm, self.force_scale, self.velocity_scale)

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
        """The log is finished, aborted or discarded: nothing more can be written."""
        return self._state == "closed"

    @property
    def is_open(self) -> bool:
        """Started and not closed yet."""
        return self._state == "open"

    def when_closed(self, callback: Callable[[], None]) -> None:
        """Call ``callback()`` once the log is closed (:func:`finish_on_signals` restores its handlers then)."""
        self._on_close.append(callback)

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
            self._file = open_locked(self.path, self.part)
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
        arm = self.arm
        meshes, mesh_warnings = arm_mesh_scene(arm, self._start_ns)
        self._ch = json_channels(ctx, [t for t in TOPICS if not ((t == Topic.ROBOT_DESCRIPTION and arm.urdf is None)
                                                                  or (t == Topic.MESHES and meshes is None))], arm)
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
            "links": json_text(self._texts.link_names),
            "plane": json_text({"origin": pl.origin.tolist(), "e1": pl.e1.tolist(), "e2": pl.e2.tolist(),
                                "normal": pl.normal.tolist()}),
            "start_time_ns": str(self._start_ns),
            "start_time": iso_time(self._start_ns),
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
            self._add(Topic.ROBOT_DESCRIPTION, t0, json_text({"data": arm.urdf}))
        else:
            msg = (f"no URDF text for {arm.model.name!r} (the arm was built from a pinocchio.Model): "
                   "/robot_description is not written, the 3D panel shows the /tf frames only")
            _log.warning("%s", msg)
            self._log_event(t0, "no_urdf", msg, 3)
            self._metrics.events_written += 1
        if meshes is not None:
            self._add(Topic.MESHES, t0, json_text(meshes))
        for msg in mesh_warnings:
            _log.warning("%s", msg)
            self._log_event(t0, "mesh_missing", msg, 3)
            self._metrics.events_written += 1
        if self.scenario is not None:
            sc = clean(self.scenario)
            self._add(Topic.SCENARIO, t0, json_text({
                "name": str(sc.get("name", "")), "description": str(sc.get("description", "")),
                "json": json_text(sc)}))
        self._flush()
        self._thread = WriterThread(self._write_block)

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
            self._add(Topic.EVENTS, ns, text)
        else:
            out.append((self._ch[Topic.EVENTS], ns, text.encode()))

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
        with contextlib.suppress(Exception):
            self._end_thread()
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
    def write_rows(self, rec: Recording, start: int, stop: int, *, wait: bool = True) -> None:
        """Write rows ``[start, stop)`` of ``rec`` (state, /tf and arrows at ``tf_rate``, the events up to the
        last row's period), then flush. Rows already handed over are skipped; rows must be complete (below
        ``rec.count``). ``rec`` may be a block that is reused (:meth:`Recording.recycle`): the rows are counted
        from its ``first_row``, its events from its ``first_event``.

        The rows are copied and written by the log's writer thread. With ``wait`` (the default) this returns
        once they are flushed; with ``wait=False`` (the run loop's way) at once, so that the loop goes on while
        they are formatted, compressed and written (at most two blocks wait; a third waits here). An error
        of the writer is raised by the next call, or by :meth:`finish`."""
        if self._state != "open" or self._thread is None:
            raise LogError(f"the log {str(self.path)!r} is not open (call start() first; after finish() or "
                           "abort() nothing more can be written)")
        if rec.joint_names != self.arm.joint_names:
            raise LogError(f"the recording's joints {list(rec.joint_names)} are not the logged arm's "
                           f"{list(self.arm.joint_names)}")
        self._rec = rec
        start = max(int(start), self._shipped_row - rec.first_row)
        stop = min(int(stop), rec.count)
        if stop > start:
            self._thread.put(self._hand_over(rec, start, stop))
        if wait:
            self._thread.wait()

    def _hand_over(self, rec: Recording, start: int, stop: int) -> Recording:
        """Rows ``[start, stop)`` of ``rec`` and its events not handed over yet, as a copy for the writer."""
        block = rec.copy_rows(start, stop, rec.events[max(self._shipped_event - rec.first_event, 0):])
        self._shipped_row = rec.first_row + stop
        self._shipped_event = rec.first_event + len(rec.events)
        return block

    def _write_block(self, block: Recording) -> None:
        """Write a block handed over (in the writer thread), one segment of at most ``flush_every`` simulated
        seconds at a time, each flushed."""
        self._pending.extend(block.events)
        try:
            t = block.t
            i, stop = 0, block.count
            while i < stop:
                limit = t[i] + self.flush_every * (1.0 - 1e-9)
                j = max(i + int(np.searchsorted(t[i:stop], limit, side="left")), i + 1)
                self._segment(block, i, j)
                self._flush()
                i = j
        except OSError as e:
            raise LogError(f"cannot write the log {str(self.part)!r}: {e.strerror or e}") from e

    def _segment(self, rec: Recording, a: int, b: int) -> None:
        t, q, qr = rec.t[a:b], rec.q[a:b], rec.q_ref[a:b]
        f, hp, hv = rec.force[a:b], rec.handle_pos[a:b], rec.handle_vel[a:b]
        datas, finite = self._texts.state_messages(rec, a, b)
        ns = self._start_ns + np.rint(np.maximum(t, 0.0) * 1e9).astype(np.int64)
        # /tf instants: the first row of each 1/tf_rate slot of simulated time
        starts, self._last_tf_k = slot_starts(t, self.tf_rate, self._last_tf_k)
        tf_rows = np.flatnonzero(starts & np.isfinite(q).all(axis=1))
        tf_at: dict[int, tuple[list[bytes], tuple[bytes, bytes]]] = {}
        if len(tf_rows):
            tfs = self._texts.transforms(q[tf_rows])
            arrows = self._texts.arrows(hp[tf_rows], f[tf_rows], hv[tf_rows])
            tf_at = dict(zip(tf_rows.tolist(), zip(tfs, arrows)))
        # events up to this segment's end (before the next row's time)
        t_end = rec.t[b] if b < rec.count else t[-1] + rec.dt * (1.0 - 1e-9)
        events: dict[int, list[Any]] = {}
        pending = self._pending
        k = 0
        while k < len(pending) and pending[k].t < t_end:
            events.setdefault(int(np.searchsorted(t, pending[k].t, side="right")), []).append(pending[k])
            k += 1
        del pending[:k]
        metrics_at = self._metrics.segment(rec, a, b, q - qr, hv, f, finite, events)

        times = ns.tolist()
        cid = self._ch[Topic.STATE]
        tf_cid, ar_cid, m_cid = self._ch[Topic.TF], self._ch[Topic.ARROWS], self._ch[Topic.METRICS]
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
                head = TF_HEAD % (n // 1_000_000_000, n % 1_000_000_000)
                out.append((tf_cid, n, b'{"transforms":[' + b",".join([head + x for x in body]) + b"]}"))
                out.append((ar_cid, n, b'{"deletions":[],"entities":[' + head + fe + b"," + head + ve + b"]}"))
            if i in metrics_at:
                out.append((m_cid, n, metrics_at[i]))
        out.extend(zip(cids, times[done:], datas[done:]))
        self._emit(out)
        k = b - a
        self._rows += k
        self._last_ns = max(self._last_ns, times[-1])

    def _write_events(self, evs: list[Any], out: list[tuple[foxglove.Channel, int, bytes]] | None = None) -> None:
        for ev in evs:
            t = float(ev.t)
            ns = self._start_ns + round(max(t, 0.0) * 1e9) if math.isfinite(t) else self._last_ns
            self._log_event(ns, ev.name, ev.message, ev.level, out)

    # ------------------------------------------------------------------ #
    # the end                                                             #
    # ------------------------------------------------------------------ #
    def _write_remaining_events(self) -> None:
        """The events handed over and not written yet, and the last recording's events not handed over."""
        rec = self._rec
        if rec is not None:
            self._pending.extend(rec.events[max(self._shipped_event - rec.first_event, 0):])
            self._shipped_event = rec.first_event + len(rec.events)
        rest, self._pending = self._pending, []
        self._write_events(rest)

    def _end_thread(self) -> None:
        """Write what the writer thread still has, then end it (its error, if any, stays in ``error``)."""
        if self._thread is not None:
            self._thread.close()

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
            self._end_thread()
            if self._thread is not None:
                self._thread.check()
            self._write_remaining_events()
            if metrics is not None:  # after the running metrics, at the last row's time
                self._add(Topic.METRICS, self._last_ns, json_text(metrics_message(metrics)))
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
        self._end_thread()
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
            self._end_thread()
            rec = self._rec
            if rec is not None and rec.first_row + rec.count > self._shipped_row:
                with contextlib.suppress(Exception):
                    self._write_block(self._hand_over(rec, max(self._shipped_row - rec.first_row, 0), rec.count))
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
