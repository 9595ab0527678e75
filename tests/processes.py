"""Helpers for tests that signal a real ``comanip`` process."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path


def state_of(pid: int) -> str:
    """The process's scheduler state letter from ``/proc/<pid>/stat`` (``T`` stopped, ``Z`` zombie, ...)."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    return stat[stat.rindex(")") + 2]  # the command name in parentheses may contain spaces


def freeze(proc: subprocess.Popen, timeout: float = 30.0) -> None:
    """SIGSTOP ``proc`` and wait until every one of its threads is stopped: ``kill`` returns before the stop takes
    effect, and a signal sent in between may still be handled by the running process."""
    proc.send_signal(signal.SIGSTOP)
    deadline = time.monotonic() + timeout
    tasks = Path(f"/proc/{proc.pid}/task")
    while True:
        try:
            states = {state_of(int(t.name)) for t in tasks.iterdir()}
        except (FileNotFoundError, ProcessLookupError):  # a thread ended while we looked: look again
            states = {"?"}
        if states <= {"T", "t"}:
            return
        if proc.poll() is not None:
            raise AssertionError(f"the process ended (code {proc.returncode}) instead of stopping")
        if time.monotonic() > deadline:
            raise AssertionError(f"the process did not stop within {timeout} s (thread states {states})")
        time.sleep(0.001)
