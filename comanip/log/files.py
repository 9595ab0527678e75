"""The log's file on disk: its unfinished name, the lock that keeps one writer per log, and the log's errors."""

from __future__ import annotations

import os
from pathlib import Path
from typing import BinaryIO

try:
    import fcntl
except ImportError:  # not a POSIX system: no lock on the .part file
    fcntl = None  # type: ignore[assignment]

from comanip.exceptions import ComanipError

__all__ = ["LogError", "LogInUse", "lock_holder", "open_locked", "part_path", "try_lock"]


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


def lock_holder(fd: int) -> int | None:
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


def try_lock(file: int | BinaryIO) -> bool:
    """Take an exclusive ``flock`` on the open ``file`` (a descriptor or a file object) without waiting: False when
    another process holds it. On a system without ``flock`` nothing is locked, and it returns True."""
    if fcntl is None:
        return True
    try:
        fcntl.flock(file, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


def part_path(path: str | os.PathLike[str]) -> Path:
    """The temporary name a log is written under until it is finished: ``<path>.part``."""
    p = Path(path)
    return p.with_name(p.name + ".part")



def open_locked(path: Path, part: Path) -> BinaryIO:
    """``part`` (the unfinished file of the log ``path``), created or emptied, open for writing and exclusively
    locked by this process; a lock held by another process raises :class:`LogInUse` at once (nothing of that file
    is touched)."""
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0)
    for _ in range(100):
        fd = os.open(part, flags, 0o644)
        try:
            if not try_lock(fd):
                raise LogInUse(path, part, lock_holder(fd))
            # the name may have moved on while we waited (the holder renamed it when it finished):
            # lock the file that is at that name now
            try:
                here = os.stat(part)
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
    raise LogError(f"cannot lock {str(part)!r}: the file keeps being replaced by another process")
