"""Recovering a log that was never finished (a killed run, a full disk, a copy taken while it was written).

An MCAP file is a sequence of records; the summary and indexes at its end are what indexed readers need, and
what a writer killed before ``finish()`` never wrote. :func:`recover` reads the file from the start with
``mcap``'s stream reader, keeps every record that is complete (schemas, channels, metadata, attachments, and the
messages of every complete chunk), stops at the first record that is truncated or corrupt (the chunk that was
being written when the process died), and writes all of it into a new, finished, indexed file.
"""

from __future__ import annotations

import contextlib
import errno
import os
from dataclasses import dataclass, field
from pathlib import Path

from comanip import __version__
from comanip.log.files import LogError
from comanip.log.reader import run_start_ns

__all__ = ["RecoveryReport", "recover"]


@dataclass(frozen=True)
class RecoveryReport:
    """What :func:`recover` kept.

    Attributes:
        kept: messages written to the new file; per_topic: the same by topic.
        complete: the input was a finished file (it had its footer): nothing was lost.
        bytes_read: bytes of the input up to the end of the last complete record; bytes_total: its size.
        reason: why reading stopped early (None when the input was complete).
        first_ns, last_ns: times of the first and last message kept [ns], from the run's start
            ``run_start_ns`` (the ``comanip`` metadata record's ``start_time_ns``; 0 when it has none).
        skipped: messages dropped because their channel record was lost.
    """

    source: Path
    out: Path
    kept: int
    per_topic: dict[str, int] = field(default_factory=dict)
    complete: bool = False
    bytes_read: int = 0
    bytes_total: int = 0
    reason: str | None = None
    first_ns: int = 0
    last_ns: int = 0
    schemas: int = 0
    channels: int = 0
    metadata: int = 0
    attachments: int = 0
    skipped: int = 0
    run_start_ns: int = 0

    @property
    def bytes_lost(self) -> int:
        return self.bytes_total - self.bytes_read

    def summary(self) -> str:
        span = f"{self.first_ns * 1e-9:.3f}–{self.last_ns * 1e-9:.3f} s" if self.kept else "no messages"
        lines = [f"kept {self.kept} messages ({span} from the run's start) from {self.source} into {self.out}"]
        for topic, n in sorted(self.per_topic.items()):
            lines.append(f"  {topic:<24} {n}")
        if self.complete:
            lines.append("the input was a finished file: nothing was lost")
        elif self.bytes_lost == 0:
            lines.append(f"the input ends after a complete record, at byte {self.bytes_total}, without the summary "
                         "and footer of a finished file (its writer never finished it): nothing was dropped")
        else:
            lines.append(f"the input ends in an incomplete record after byte {self.bytes_read} of {self.bytes_total} "
                         f"({self.bytes_lost} bytes dropped: {self.reason})")
        if self.skipped:
            lines.append(f"{self.skipped} messages dropped: their channel record was lost")
        return "\n".join(lines)


def recover(broken: str | os.PathLike[str], out: str | os.PathLike[str]) -> RecoveryReport:
    """Rewrite every complete message (with its schemas, channels and metadata) of ``broken`` into ``out``,
    a finished and indexed MCAP file. ``broken`` may be truncated anywhere, or finished (then it is copied).

    ``out`` is written as ``<out>.recovering`` and renamed when complete: an existing ``out`` is replaced only
    then, and nothing is left behind when recovery fails. Raises :class:`LogError` (naming the file and the fix)
    when ``broken`` is missing, a directory or not a regular file, when ``out`` is ``broken`` itself, a
    directory, or in a place that does not exist or cannot be written, and when reading or writing fails."""
    from mcap.exceptions import InvalidMagic
    from mcap.records import Attachment, Channel, DataEnd, Footer, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import CompressionType, IndexType, Writer

    src, dst = Path(broken), Path(out)
    _check_paths(src, dst, str(broken), str(out))
    total = src.stat().st_size
    if total == 0:
        raise LogError(f"{str(broken)!r} is empty: the writer was killed before its first flush (nothing to "
                       "recover). Run comanip with a SIGTERM/SIGINT handler (comanip simulate has one) or let it "
                       "flush at least once.")

    # not <out>.part: the canonical call is `recover run.mcap.part run.mcap`, whose input that is
    tmp = dst.with_name(dst.name + ".recovering")
    if tmp.resolve() == src.resolve():
        tmp = dst.with_name(dst.name + ".recovering.tmp")
    schemas: dict[int, int] = {}
    channels: dict[int, tuple[int, str]] = {}
    per_topic: dict[str, int] = {}
    kept = skipped = n_meta = n_att = 0
    first_ns = last_ns = 0
    complete = False
    reason: str | None = None
    header_seen = False
    good_offset = 0
    start_ns = 0

    try:
        fin = open(src, "rb")  # closed by the with below; each open has its own message
    except OSError as e:
        raise LogError(f"cannot read {str(broken)!r}: {e.strerror or e}") from e
    try:
        fout = open(tmp, "wb")
    except OSError as e:
        fin.close()
        raise LogError(f"cannot write {str(out)!r}: {e.strerror or e} (creating {str(tmp)!r}); choose OUT in a "
                       "directory you can write") from e
    try:
        with fin:
            reader = StreamReader(fin, validate_crcs=True, record_size_limit=total + 1)
            records = reader.records
            with fout:
                writer = Writer(fout, compression=CompressionType.ZSTD, index_types=IndexType.ALL)
                started = False

                def ensure_started(profile: str = "", library: str = "") -> None:
                    nonlocal started
                    if not started:
                        lib = f"comanip {__version__} recover" + (f" (from {library})" if library else "")
                        writer.start(profile=profile, library=lib)
                        started = True

                while True:
                    try:
                        rec = next(records)
                    except StopIteration:
                        break
                    except Exception as e:  # truncated or corrupt record: everything before it is kept
                        if not header_seen:
                            what = "no MCAP magic at its start" if isinstance(e, InvalidMagic) else _describe(e)
                            raise LogError(f"{str(broken)!r} is not an MCAP file, or ends before its header ({what}): "
                                           "nothing to recover") from e
                        reason = _describe(e)
                        break
                    if isinstance(rec, Header):
                        header_seen = True
                        ensure_started(rec.profile, rec.library)
                    elif isinstance(rec, Schema):
                        ensure_started()
                        if rec.id not in schemas:
                            schemas[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
                    elif isinstance(rec, Channel):
                        ensure_started()
                        if rec.id not in channels:
                            sid = schemas.get(rec.schema_id, 0)
                            channels[rec.id] = (writer.register_channel(rec.topic, rec.message_encoding, sid,
                                                                        dict(rec.metadata)), rec.topic)
                    elif isinstance(rec, Message):
                        ensure_started()
                        ch = channels.get(rec.channel_id)
                        if ch is None:
                            skipped += 1
                            continue
                        writer.add_message(ch[0], rec.log_time, rec.data, rec.publish_time, rec.sequence)
                        if kept == 0:
                            first_ns = last_ns = rec.log_time
                        first_ns, last_ns = min(first_ns, rec.log_time), max(last_ns, rec.log_time)
                        kept += 1
                        per_topic[ch[1]] = per_topic.get(ch[1], 0) + 1
                    elif isinstance(rec, Metadata):
                        ensure_started()
                        writer.add_metadata(rec.name, dict(rec.metadata))
                        n_meta += 1
                        if rec.name == "comanip":
                            start_ns = run_start_ns(dict(rec.metadata))
                    elif isinstance(rec, Attachment):
                        ensure_started()
                        writer.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
                        n_att += 1
                    elif isinstance(rec, DataEnd):
                        pass
                    elif isinstance(rec, Footer):
                        complete = True
                    good_offset = fin.tell()
                if complete:
                    good_offset = total
                ensure_started()
                writer.finish()
        os.replace(tmp, dst)
    except BaseException as e:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        if isinstance(e, OSError):
            raise _io_error(e, str(broken), str(out)) from e
        raise
    bytes_read = min(good_offset, total)
    if not complete and bytes_read == total:  # stopped at the end of the file, between two records
        reason = "the file ends after its last complete record, without a summary and footer"
    return RecoveryReport(
        source=src, out=dst, kept=kept, per_topic=per_topic, complete=complete, bytes_read=bytes_read,
        bytes_total=total, reason=None if complete else (reason or "the file ends without a footer"),
        first_ns=first_ns - start_ns if kept else 0, last_ns=last_ns - start_ns if kept else 0,
        schemas=len(schemas), channels=len(channels), metadata=n_meta, attachments=n_att, skipped=skipped,
        run_start_ns=start_ns,
    )


def _check_paths(src: Path, dst: Path, broken: str, out: str) -> None:
    """Refuse, before anything is written, what :func:`recover` cannot read or write (:class:`LogError`)."""
    if not src.exists():
        raise LogError(f"file to recover not found: {broken!r}; name the unfinished log (a run that was killed "
                       "leaves RUN.mcap.part where RUN.mcap would be)")
    if src.is_dir():
        parts = sorted(src.glob("*.part"))
        example = str(parts[0] if parts else src / "RUN.mcap.part")
        raise LogError(f"{broken!r} is a directory, not a log: name the file to recover in it (e.g. {example!r})")
    if not src.is_file():
        raise LogError(f"{broken!r} is not a regular file (a pipe or a device): copy the log into a file and "
                       "recover that")
    suggestion = src.name[: -len(".part")] if src.name.endswith(".part") else src.stem + ".recovered.mcap"
    if dst.is_dir() or out.endswith(("/", os.sep)):
        what = "is a directory" if dst.is_dir() else "names a directory (it ends with a slash)"
        raise LogError(f"OUT {out!r} {what}: name the file to write (e.g. {str(dst / suggestion)!r})")
    if dst.exists() and _same_file(src, dst):
        raise LogError(f"recover writes a new file: OUT must differ from the input {broken!r} (e.g. "
                       f"{str(src.with_name(suggestion))!r})")
    if dst.exists() and not dst.is_file():  # it would be replaced by the new file: never a device or a pipe
        raise LogError(f"OUT {out!r} exists and is not a regular file (a device, a pipe or a socket): choose "
                       "another OUT")
    parent = dst.parent
    if not parent.exists():
        raise LogError(f"cannot write {out!r}: directory {str(parent)!r} does not exist; create it or choose "
                       "another OUT")
    if not parent.is_dir():
        raise LogError(f"cannot write {out!r}: {str(parent)!r} is a file, not a directory; choose OUT in a "
                       "directory")


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return a.resolve() == b.resolve()


def _io_error(e: OSError, broken: str, out: str) -> LogError:
    """A read or write that failed during recovery, as one line that names the files and the fix."""
    why = e.strerror or str(e)
    if e.errno in (errno.ENOSPC, errno.EDQUOT):
        return LogError(f"cannot write {out!r}: {why}; free some space or choose OUT on another disk (nothing "
                        f"was written, {broken!r} is unchanged)")
    if e.errno == errno.EFBIG:
        return LogError(f"cannot write {out!r}: {why} (over the file size this process may write, `ulimit -f`, "
                        f"or the file system allows); raise the limit or choose OUT on another disk (nothing was "
                        f"written, {broken!r} is unchanged)")
    if e.errno == errno.EROFS or isinstance(e, PermissionError):
        return LogError(f"cannot write {out!r}: {why}; choose OUT in a directory you can write")
    return LogError(f"cannot recover {broken!r} into {out!r}: {why} (nothing was written, {broken!r} is "
                    "unchanged)")


def _describe(e: Exception) -> str:
    name = type(e).__name__
    if name == "EndOfFile":
        return "the file ends in the middle of a record"
    if name == "CRCValidationError":
        return f"a corrupt chunk ({e})"
    return f"{name}: {e}" if str(e) else name
