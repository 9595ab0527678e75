"""Reading a comanip MCAP log back: every topic decoded, the state topic as numpy arrays.

Times: a log's messages carry wall-clock log times (the run's start plus simulated time, see
:mod:`comanip.log.writer`); the readers here report them from the run's start (``start_time_ns`` of the
``comanip`` metadata record; 0 for a log without it), so that a time matches the state's ``t``.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from comanip.log.schemas import (
    EVENTS_TOPIC,
    METRICS_TOPIC,
    ROBOT_DESCRIPTION_TOPIC,
    SCENARIO_TOPIC,
    STATE_FIELDS,
    STATE_TOPIC,
)
from comanip.log.writer import LogError

__all__ = ["LogData", "LogSummary", "TopicInfo", "is_running_metrics", "read_log", "run_start_ns", "summarize_log"]

_NOT_FINISHED = (
    "{path!r} is not a finished MCAP file ({why}): the run was killed or is still running. "
    "Restore every complete message with `comanip recover {path} OUT.mcap`"
)
MCAP_MAGIC = b"\x89MCAP0\r\n"


def _open_reader(path: str | os.PathLike[str]) -> tuple[Any, Any, Any]:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    p = Path(path)
    if not p.is_file():
        raise LogError(f"log file not found: {str(path)!r}")
    try:
        with open(p, "rb") as f:
            magic = f.read(len(MCAP_MAGIC))
    except OSError as e:
        raise LogError(f"cannot read {str(path)!r}: {e.strerror or e}") from e
    if not magic:
        raise LogError(f"{str(path)!r} is empty: not an MCAP file (a run killed before its first flush leaves "
                       "one; there is nothing in it to read or recover)")
    if magic != MCAP_MAGIC:
        raise LogError(f"{str(path)!r} is not an MCAP file (it does not start with the MCAP magic bytes): "
                       "comanip reads the logs that `comanip simulate --out FILE.mcap` writes")
    f = open(p, "rb")
    try:
        reader = make_reader(f)
        summary = reader.get_summary()
    except (McapError, OSError, ValueError, EOFError) as e:
        f.close()
        why = "no MCAP magic" if "magic" in str(e).lower() else f"no valid footer: {type(e).__name__}"
        raise LogError(_NOT_FINISHED.format(path=str(path), why=why)) from e
    except Exception as e:  # a truncated file fails in many ways inside the reader
        f.close()
        raise LogError(_NOT_FINISHED.format(path=str(path), why=f"unreadable end: {type(e).__name__}")) from e
    if summary is None:
        f.close()
        raise LogError(_NOT_FINISHED.format(path=str(path), why="no summary section"))
    return f, reader, summary


@dataclass(frozen=True)
class TopicInfo:
    topic: str
    schema: str
    encoding: str
    count: int


def run_start_ns(info: dict[str, str]) -> int:
    """The run's start [ns since the Unix epoch] from a ``comanip`` metadata record (0 when it has none)."""
    try:
        return int(info.get("start_time_ns", "0"))
    except ValueError:
        return 0


def is_running_metrics(msg: dict[str, Any]) -> bool:
    """A ``/comanip/metrics`` message written during the run (not the run's final metrics)."""
    return msg.get("running") is True


@dataclass(frozen=True)
class LogSummary:
    """What ``comanip inspect`` shows: topics, schemas, counts, time span, status and metrics.

    ``start_ns`` and ``end_ns`` are the first and last messages' times from the run's start ``run_start_ns``
    (ns since the Unix epoch, 0 for a log that does not record it); ``metrics`` is the final metrics (None if
    the run did not write them), ``running_metrics`` how many running-metrics messages it has.
    """

    path: Path
    size: int
    topics: tuple[TopicInfo, ...]
    start_ns: int
    end_ns: int
    message_count: int
    chunk_count: int
    status: dict[str, str]
    info: dict[str, str]
    metrics: dict[str, Any] | None
    library: str
    run_start_ns: int = 0
    running_metrics: int = 0

    @property
    def duration(self) -> float:
        """Time span of the messages [s]."""
        return (self.end_ns - self.start_ns) * 1e-9

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path), "size_bytes": self.size, "library": self.library,
            "run_start_ns": self.run_start_ns, "run_start": self.info.get("start_time", ""),
            "start_s": self.start_ns * 1e-9, "end_s": self.end_ns * 1e-9, "duration_s": self.duration,
            "messages": self.message_count, "chunks": self.chunk_count,
            "topics": [{"topic": t.topic, "schema": t.schema, "encoding": t.encoding, "count": t.count}
                       for t in self.topics],
            "status": self.status, "robot": self.info, "metrics": self.metrics,
        }


def summarize_log(path: str | os.PathLike[str]) -> LogSummary:
    """The summary of a finished log, from its index (plus the metrics message and the metadata records)."""
    f, reader, summary = _open_reader(path)
    with f:
        stats = summary.statistics
        counts = dict(stats.channel_message_counts) if stats else {}
        topics = []
        for cid, ch in sorted(summary.channels.items()):
            schema = summary.schemas.get(ch.schema_id)
            topics.append(TopicInfo(ch.topic, schema.name if schema else "", ch.message_encoding,
                                    int(counts.get(cid, 0))))
        meta: dict[str, dict[str, str]] = {}
        for m in reader.iter_metadata():
            meta[m.name] = dict(m.metadata)
        metrics = None
        running = 0
        if any(t.topic == METRICS_TOPIC for t in topics):
            for _, _, msg in reader.iter_messages(topics=[METRICS_TOPIC], log_time_order=True):
                m = json.loads(msg.data)
                if is_running_metrics(m):
                    running += 1
                else:
                    metrics = m
        header = reader.get_header()
        info = meta.get("comanip", {})
        t0 = run_start_ns(info)
        return LogSummary(
            path=Path(path), size=Path(path).stat().st_size, topics=tuple(topics),
            start_ns=int(stats.message_start_time) - t0 if stats else 0,
            end_ns=int(stats.message_end_time) - t0 if stats else 0,
            message_count=int(stats.message_count) if stats else 0, chunk_count=int(stats.chunk_count) if stats else 0,
            status=meta.get("comanip.status", {}), info=info, metrics=metrics, library=header.library,
            run_start_ns=t0, running_metrics=running,
        )


@dataclass
class LogData:
    """A whole log in memory.

    Attributes:
        messages: topic -> list of (time [ns] from the run's start, decoded JSON message), in log-time order
            (a message's log time is ``start_ns`` + its time).
        start_ns: the run's start [ns since the Unix epoch] (0 for a log that does not record it).
        schemas: topic -> the channel's JSON schema (decoded); schema_names: topic -> schema name.
        metadata: MCAP metadata records by name (``comanip``, ``comanip.status``).
        state: the state topic as arrays, one row per message (``state["q"]`` is N × n, ``state["t"]`` N, ...).
        joint_names, active_names: the order of the joint and active-joint arrays.
    """

    path: Path
    messages: dict[str, list[tuple[int, dict[str, Any]]]]
    schemas: dict[str, dict[str, Any]]
    schema_names: dict[str, str]
    metadata: dict[str, dict[str, str]]
    joint_names: tuple[str, ...] = ()
    active_names: tuple[str, ...] = ()
    state: dict[str, np.ndarray] = field(default_factory=dict)
    start_ns: int = 0

    def topic(self, name: str) -> list[dict[str, Any]]:
        """The decoded messages of a topic (empty if the log has none)."""
        return [m for _, m in self.messages.get(name, [])]

    @property
    def robot_description(self) -> str | None:
        msgs = self.topic(ROBOT_DESCRIPTION_TOPIC)
        return msgs[0]["data"] if msgs else None

    @property
    def scenario(self) -> dict[str, Any] | None:
        msgs = self.topic(SCENARIO_TOPIC)
        return json.loads(msgs[0]["json"]) if msgs else None

    @property
    def metrics(self) -> dict[str, Any] | None:
        """The run's final metrics (None if the run did not write them: the running metrics do not count)."""
        final = [m for m in self.topic(METRICS_TOPIC) if not is_running_metrics(m)]
        return final[-1] if final else None

    @property
    def running_metrics(self) -> list[tuple[int, dict[str, Any]]]:
        """The metrics written during the run: (time [ns] from the run's start, message)."""
        return [(ns, m) for ns, m in self.messages.get(METRICS_TOPIC, []) if is_running_metrics(m)]

    @property
    def events(self) -> list[dict[str, Any]]:
        return self.topic(EVENTS_TOPIC)

    @property
    def status(self) -> dict[str, str]:
        return self.metadata.get("comanip.status", {})


def _state_arrays(msgs: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    if not msgs:
        return {}
    out: dict[str, np.ndarray] = {}
    for name, kind, _ in STATE_FIELDS:
        if name not in msgs[0]:
            continue
        col = [m[name] for m in msgs]
        if kind in ("joints", "active", "plane", "number"):
            out[name] = np.asarray(col, dtype=float)
        elif kind in ("bool",):
            out[name] = np.asarray(col, dtype=bool)
        elif kind == "int":
            out[name] = np.asarray(col, dtype=np.int64)
        else:
            out[name] = np.asarray(col, dtype=object)
    return out


def read_log(path: str | os.PathLike[str], topics: list[str] | None = None) -> LogData:
    """Read a finished log (every topic, or ``topics``) with the indexed ``mcap`` reader."""
    f, reader, summary = _open_reader(path)
    with f:
        messages: dict[str, list[tuple[int, dict[str, Any]]]] = {}
        schemas: dict[str, dict[str, Any]] = {}
        names: dict[str, str] = {}
        for ch in summary.channels.values():
            sc = summary.schemas.get(ch.schema_id)
            if sc is not None:
                names[ch.topic] = sc.name
                schemas[ch.topic] = json.loads(sc.data) if sc.data else {}
        meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        t0 = run_start_ns(meta.get("comanip", {}))
        try:
            for _, channel, msg in reader.iter_messages(topics=topics, log_time_order=True):
                messages.setdefault(channel.topic, []).append((msg.log_time - t0, json.loads(msg.data)))
        except json.JSONDecodeError as e:
            raise LogError(f"{str(path)!r} holds a message that is not valid JSON: {e}") from e
    state_ch = next((c for c in summary.channels.values() if c.topic == STATE_TOPIC), None)
    jn: tuple[str, ...] = ()
    an: tuple[str, ...] = ()
    if state_ch is not None and "joint_names" in state_ch.metadata:
        jn = tuple(json.loads(state_ch.metadata["joint_names"]))
        an = tuple(json.loads(state_ch.metadata.get("active_names", "[]")))
    data = LogData(Path(path), messages, schemas, names, meta, jn, an, start_ns=t0)
    data.state = _state_arrays(data.topic(STATE_TOPIC))
    return data
