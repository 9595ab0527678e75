"""Reading a comanip MCAP log back: every topic decoded, the state topic as numpy arrays.

Times: a log's messages carry wall-clock log times (the run's start plus simulated time, see
:mod:`comanip.log.writer`); the readers here report them from the run's start (``start_time_ns`` of the
``comanip`` metadata record; 0 for a log without it), so that a time matches the state's ``t``.

Two readers: :func:`read_log` holds a whole log in memory (for small logs: a state message costs about 3 kB
decoded, some 40 times its share of the file); :class:`LogStream` makes one pass over a log, a batch of state
rows at a time, and keeps nothing else of it (``comanip plot`` uses it, with any log size). Both check every
message they decode: one that is not JSON, is not an object, or lacks a field or has one of the wrong type
is a :class:`~comanip.log.LogError` naming the topic and the log time of that record.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from comanip.log.files import LogError
from comanip.log.schemas import STATE_FIELDS, Topic

__all__ = [
    "LogData",
    "LogStream",
    "LogSummary",
    "TopicInfo",
    "is_running_metrics",
    "read_log",
    "run_start_ns",
    "summarize_log",
]

_NOT_FINISHED = (
    "{path!r} is not a finished MCAP file ({why}): the run was killed or is still running. "
    "Restore every complete message with `comanip recover {path} OUT.mcap`"
)
MCAP_MAGIC = b"\x89MCAP0\r\n"
_REWRITE = ("the file is damaged or was not written by comanip: write it again with `comanip simulate ... --out "
            "FILE.mcap`")
_KIND_TEXT = {"number": "a number", "int": "an integer", "bool": "true or false", "string": "a string"}
_STATE_KIND = {name: kind for name, kind, _ in STATE_FIELDS}


def _where(path: str | os.PathLike[str], topic: str, ns: int, t0: int) -> str:
    """How an error names one record: the file, the topic and the message's log time."""
    since = f", t = {(ns - t0) * 1e-9:.6f} s from the run's start" if t0 else ""
    return f"{str(path)!r}: the {topic} message at log time {ns} ns{since}"


def _no_constant(name: str) -> Any:
    raise ValueError(f"the constant {name}, which JSON does not have")


_DECODER = json.JSONDecoder(parse_constant=_no_constant)


def _json_text(text: object) -> Any:
    """The value that JSON ``text`` holds, or None when ``text`` is not a string of strict JSON (no NaN or
    Infinity, nested within the parser's depth): the caller names what it expected."""
    if not isinstance(text, str):
        return None
    try:
        return _DECODER.decode(text)
    except (ValueError, RecursionError):
        return None


def decode_message(path: str | os.PathLike[str], topic: str, ns: int, t0: int, data: bytes) -> dict[str, Any]:
    """A message's JSON object, or a :class:`LogError` naming the record (not JSON, NaN/Infinity, not an
    object)."""
    try:
        value = _DECODER.decode(data.decode("utf-8"))
    except (ValueError, UnicodeDecodeError, RecursionError) as e:
        why = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise LogError(f"{_where(path, topic, ns, t0)} is not valid JSON ({why}): {_REWRITE}") from None
    if not isinstance(value, dict):
        raise LogError(f"{_where(path, topic, ns, t0)} is a JSON {type(value).__name__}, not an object: {_REWRITE}")
    return value


_MISSING = object()


def _value_problem(value: Any, kind: str, size: int) -> str | None:
    """What is wrong with one field's value for its kind (None: nothing)."""
    if value is _MISSING:
        return "lacks it"
    if kind in ("joints", "active", "plane"):
        if not isinstance(value, list):
            return f"is {_shown(value)}, not a list of {size} numbers"
        if len(value) != size:
            return f"has {len(value)} numbers, not {size}"
        for x in value:
            p = _value_problem(x, "number", 0)
            if p is not None:
                return f"holds {_shown(x)}, not a number"
        return None
    if kind == "number":
        if isinstance(value, bool) or not isinstance(value, int | float):
            return f"is {_shown(value)}, not a number"
        try:
            ok = math.isfinite(float(value))
        except OverflowError:
            ok = False
        return None if ok else f"is {_shown(value)}, not a finite number"
    if kind == "int":
        return None if isinstance(value, int) and not isinstance(value, bool) and abs(value) < 2**62 else \
            f"is {_shown(value)}, not an integer"
    if kind == "bool":
        return None if isinstance(value, bool) else f"is {_shown(value)}, not true or false"
    return None if isinstance(value, str) else f"is {_shown(value)}, not a string"


def _shown(value: Any) -> str:
    text = json.dumps(value) if isinstance(value, int | float | str | bool | type(None)) else type(value).__name__
    return text if len(text) <= 40 else text[:37] + "..."


def _column(name: str, kind: str, size: int, values: list[Any], fail: Any) -> np.ndarray:
    """One state field of a batch of messages as an array, each value checked: numbers finite, vectors of
    ``size``; ``fail(i, problem)`` raises for message ``i`` of the batch."""
    try:
        arr = np.array(values)
    except (ValueError, TypeError, OverflowError):
        arr = None
    if arr is not None:
        n = len(values)
        if kind in ("joints", "active", "plane"):
            ok = arr.shape == (n, size) and arr.dtype.kind in "fi" and bool(np.isfinite(arr).all())
        elif kind == "number":
            ok = arr.shape == (n,) and arr.dtype.kind in "fi" and bool(np.isfinite(arr).all())
        elif kind == "int":
            ok = arr.shape == (n,) and arr.dtype.kind in "iu"
        elif kind == "bool":
            ok = arr.shape == (n,) and arr.dtype.kind == "b"
        else:  # numpy would turn numbers among strings into strings
            ok = arr.shape == (n,) and arr.dtype.kind == "U" and all(type(x) is str for x in values)
        if ok:
            return arr.astype(float) if kind not in ("int", "bool", "string") else arr
    for i, v in enumerate(values):
        problem = _value_problem(v, kind, size)
        if problem is not None:
            fail(i, f"field {name!r} {problem}")
    fail(0, f"field {name!r} does not hold {_KIND_TEXT.get(kind, f'lists of {size} numbers')} in every message")
    raise AssertionError("unreachable")  # pragma: no cover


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
    """The run's start [ns since the Unix epoch] from a ``comanip`` metadata record (0 when it has none or
    when it is not an integer in [0, 2⁶³))."""
    try:
        value = int(info.get("start_time_ns", "0"))
    except (ValueError, TypeError):
        return 0
    return value if 0 <= value < 2**63 else 0


def _scenario(m: dict[str, Any], where: str) -> dict[str, Any]:
    """The scenario a /comanip/scenario message ``m`` holds as JSON text; a LogError at ``where`` if it does not."""
    sc = _json_text(m.get("json"))
    if not isinstance(sc, dict):
        raise LogError(f"{where}: its field 'json' is not the scenario as JSON text: {_REWRITE}")
    return sc


def _names(path: str | os.PathLike[str], where: str, key: str, text: str | None) -> tuple[str, ...]:
    """A list of joint names kept as JSON text in a metadata map; a LogError naming it when it is not one."""
    if text is None:
        return ()
    value = _json_text(text)
    if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
        raise LogError(f"{str(path)!r}: {where} has {key} = {_shown(text)}, not a JSON list of names: {_REWRITE}")
    return tuple(value)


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
        info = meta.get("comanip", {})
        t0 = run_start_ns(info)
        for key in ("joint_names", "active_names"):
            _names(path, "the 'comanip' metadata record", key, info.get(key))
        if any(t.topic == Topic.METRICS for t in topics):
            for _, _, msg in _messages(path, reader, [Topic.METRICS]):
                m = decode_message(path, Topic.METRICS, msg.log_time, t0, msg.data)
                if is_running_metrics(m):
                    running += 1
                else:
                    metrics = m
        header = reader.get_header()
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
        msgs = self.topic(Topic.ROBOT_DESCRIPTION)
        return msgs[0]["data"] if msgs else None

    @property
    def scenario(self) -> dict[str, Any] | None:
        msgs = self.messages.get(Topic.SCENARIO, [])
        if not msgs:
            return None
        ns, m = msgs[0]
        return _scenario(m, _where(self.path, Topic.SCENARIO, ns + self.start_ns, self.start_ns))

    @property
    def metrics(self) -> dict[str, Any] | None:
        """The run's final metrics (None if the run did not write them: the running metrics do not count)."""
        final = [m for m in self.topic(Topic.METRICS) if not is_running_metrics(m)]
        return final[-1] if final else None

    @property
    def running_metrics(self) -> list[tuple[int, dict[str, Any]]]:
        """The metrics written during the run: (time [ns] from the run's start, message)."""
        return [(ns, m) for ns, m in self.messages.get(Topic.METRICS, []) if is_running_metrics(m)]

    @property
    def events(self) -> list[dict[str, Any]]:
        return self.topic(Topic.EVENTS)

    @property
    def status(self) -> dict[str, str]:
        return self.metadata.get("comanip.status", {})


def _messages(path: str | os.PathLike[str], reader: Any, topics: list[str] | None, *,
              log_time_order: bool = True) -> Iterator[Any]:
    """``reader.iter_messages`` (in log-time order, or in the file's order); a chunk that cannot be read is a
    LogError."""
    it = reader.iter_messages(topics=topics, log_time_order=log_time_order)
    while True:
        try:
            item = next(it)
        except StopIteration:
            return
        except Exception as e:  # a damaged chunk fails in many ways inside the reader
            raise LogError(f"{str(path)!r} has a chunk that cannot be read ({type(e).__name__}: "
                           f"{str(e).splitlines()[0] if str(e) else ''}): the file is damaged; `comanip recover "
                           f"{path} OUT.mcap` keeps every complete message before it") from None
        yield item


def _sizes(joint_names: Sequence[str], active_names: Sequence[str], first: dict[str, Any]) -> dict[str, int]:
    """The length of each kind of state array: from the channel's names, else from the first message."""
    def length(key: str) -> int:
        v = first.get(key)
        return len(v) if isinstance(v, list) else 0

    return {"joints": len(joint_names) or length("q"), "active": len(active_names) or length("tau"), "plane": 2,
            "number": 0, "int": 0, "bool": 0, "string": 0}


def _state_columns(path: str | os.PathLike[str], msgs: list[dict[str, Any]], times: list[int], t0: int,
                   names: Sequence[str], sizes: dict[str, int]) -> dict[str, np.ndarray]:
    """The fields ``names`` of a batch of state messages as arrays, every value checked."""
    def fail(i: int, problem: str) -> None:
        raise LogError(f"{_where(path, Topic.STATE, times[i], t0)}: its {problem}: {_REWRITE}")

    out: dict[str, np.ndarray] = {}
    for name in names:
        kind = _STATE_KIND[name]
        out[name] = _column(name, kind, sizes[kind], [m.get(name, _MISSING) for m in msgs], fail)
    return out


def _state_arrays(path: str | os.PathLike[str], msgs: list[dict[str, Any]], times: list[int], t0: int,
                  joint_names: Sequence[str], active_names: Sequence[str]) -> dict[str, np.ndarray]:
    if not msgs:
        return {}
    names = [name for name, _, _ in STATE_FIELDS if name in msgs[0]]
    return _state_columns(path, msgs, times, t0, names, _sizes(joint_names, active_names, msgs[0]))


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
        state_times: list[int] = []
        for _, channel, msg in _messages(path, reader, topics):
            messages.setdefault(channel.topic, []).append(
                (msg.log_time - t0, decode_message(path, channel.topic, msg.log_time, t0, msg.data)))
            if channel.topic == Topic.STATE:
                state_times.append(msg.log_time)
    jn, an = _channel_names(path, summary)
    data = LogData(Path(path), messages, schemas, names, meta, jn, an, start_ns=t0)
    data.state = _state_arrays(path, data.topic(Topic.STATE), state_times, t0, jn, an)
    return data


def _channel_names(path: str | os.PathLike[str], summary: Any) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The joint and active-joint names of the state channel's metadata (empty without them)."""
    state_ch = next((c for c in summary.channels.values() if c.topic == Topic.STATE), None)
    if state_ch is None or "joint_names" not in state_ch.metadata:
        return (), ()
    where = f"the {Topic.STATE} channel's metadata"
    return (_names(path, where, "joint_names", state_ch.metadata["joint_names"]),
            _names(path, where, "active_names", state_ch.metadata.get("active_names", "[]")))


class LogStream:
    """One pass over a finished log that never holds all of it: the state a batch of rows at a time.

    Use::

        with LogStream("run.mcap") as log:
            for batch in log.state_batches(["t", "q"]):   # dicts of arrays, at most ``batch`` rows each
                ...
            log.scenario, log.metrics                      # read during the same pass

    Attributes (known on opening, from the summary and the metadata): ``path``, ``start_ns`` (the run's start
    [ns since the Unix epoch], 0 if not recorded), ``joint_names``, ``active_names``, ``metadata``, ``status``,
    ``span`` (the first and last message's times [s] from the run's start), ``state_count`` (state messages).
    After :meth:`state_batches` has run: ``scenario`` (the scenario as data, or None) and ``metrics`` (the
    final metrics, or None).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self._file, self._reader, summary = _open_reader(path)
        try:
            self.metadata = {m.name: dict(m.metadata) for m in self._reader.iter_metadata()}
            self.start_ns = run_start_ns(self.metadata.get("comanip", {}))
            self.joint_names, self.active_names = _channel_names(path, summary)
            stats = summary.statistics
            counts = dict(stats.channel_message_counts) if stats else {}
            self.state_count = sum(int(counts.get(cid, 0)) for cid, ch in summary.channels.items()
                                   if ch.topic == Topic.STATE)
            self.span = ((int(stats.message_start_time) - self.start_ns) * 1e-9,
                         (int(stats.message_end_time) - self.start_ns) * 1e-9) if stats else (0.0, 0.0)
        except BaseException:
            self._file.close()
            raise
        self.scenario: dict[str, Any] | None = None
        self.metrics: dict[str, Any] | None = None

    @property
    def status(self) -> dict[str, str]:
        return self.metadata.get("comanip.status", {})

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> LogStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def state_batches(self, fields: Sequence[str], batch: int = 4096) -> Iterator[dict[str, np.ndarray]]:
        """The state topic's ``fields`` (names of :data:`~comanip.log.schemas.STATE_FIELDS`) in the file's
        order (comanip writes in log-time order), ``batch`` rows at a time (each value checked); the scenario
        and the final metrics are kept on the way. One pass over the file, one chunk of it in memory."""
        unknown = [f for f in fields if f not in _STATE_KIND]
        if unknown:
            raise ValueError(f"unknown state fields {unknown}; known: {list(_STATE_KIND)}")
        from mcap.reader import NonSeekingReader

        path, t0 = self.path, self.start_ns
        # the file from its start, record after record: one chunk in memory at a time (the indexed reader's
        # file-order iteration reads every chunk before the first message; its log-time order keeps a heap)
        self._file.seek(0)
        reader = NonSeekingReader(self._file)
        msgs: list[dict[str, Any]] = []
        times: list[int] = []
        sizes: dict[str, int] | None = None
        for _, channel, msg in _messages(path, reader, [Topic.STATE, Topic.SCENARIO, Topic.METRICS],
                                         log_time_order=False):
            topic = channel.topic
            m = decode_message(path, topic, msg.log_time, t0, msg.data)
            if topic == Topic.STATE:
                msgs.append(m)
                times.append(msg.log_time)
                if len(msgs) >= batch:
                    sizes = sizes or _sizes(self.joint_names, self.active_names, msgs[0])
                    yield _state_columns(path, msgs, times, t0, fields, sizes)
                    msgs, times = [], []
            elif topic == Topic.SCENARIO:
                self.scenario = _scenario(m, _where(path, topic, msg.log_time, t0))
            elif not is_running_metrics(m):
                self.metrics = m
        if msgs:
            sizes = sizes or _sizes(self.joint_names, self.active_names, msgs[0])
            yield _state_columns(path, msgs, times, t0, fields, sizes)
