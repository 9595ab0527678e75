"""A second signal never loses the log: after the first SIGTERM/SIGINT, every later signal is reported (one line
on stderr) and ignored until the log is finished; SIGKILL remains the way to abort (``comanip recover`` then).

Real runs of ``comanip simulate --duration 600 --out X`` (the paper's sine scenario) get a burst of SIGTERMs and
SIGINTs right after the first signal, while they finish their file; :func:`finish_on_signals` itself is tested in
this process, with a recording handler standing in for the previous one (a signal passed on by mistake lands
there instead of ending pytest).
"""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from comanip.data import penducobot_urdf
from comanip.log import (
    LogError,
    McapLogger,
    Topic,
    finish_on_signals,
    ignore_signals_after_stop,
    part_path,
    read_log,
    recover,
)
from comanip.model import PlanarArm

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from processes import freeze  # noqa: E402
from test_log_writer import synthetic_recording  # noqa: E402

IGNORED = "still finishing the log"


@pytest.fixture(scope="module")
def arm():
    return PlanarArm.from_urdf(penducobot_urdf())


@pytest.fixture
def previous_sigterm():
    """A Python handler in place of SIGTERM's default action for the test: it records what reaches it."""
    calls: list[int] = []

    def sentinel(signum, frame):
        calls.append(signum)

    saved = signal.signal(signal.SIGTERM, sentinel)
    try:
        yield sentinel, calls
    finally:
        signal.signal(signal.SIGTERM, saved)


def _send(signum: int, seen) -> None:
    """Send ``signum`` to this process and wait until a Python handler ran (``seen()`` changed)."""
    before = seen()
    os.kill(os.getpid(), signum)
    deadline = time.monotonic() + 5
    while seen() == before and time.monotonic() < deadline:
        time.sleep(0.001)
    assert seen() != before, "no handler ran"


# --------------------------------------------------------------------------- #
# finish_on_signals in this process                                            #
# --------------------------------------------------------------------------- #
def test_signals_after_the_first_are_ignored_until_the_log_is_finished(arm, tmp_path, capfd, previous_sigterm):
    sentinel, calls = previous_sigterm
    rec = synthetic_recording(arm, duration=1.0, events=False)
    path = tmp_path / "run.mcap"
    log = McapLogger(path, arm)
    log.start()
    with finish_on_signals(log) as stop:
        assert signal.getsignal(signal.SIGTERM) is not sentinel
        _send(signal.SIGTERM, lambda: stop.count)
        assert stop.requested and stop.signum == signal.SIGTERM
        _send(signal.SIGTERM, lambda: stop.count)  # still in the loop: ignored, the first signal stays
        assert stop.signum == signal.SIGTERM
        log.write_rows(rec, 0, rec.count)
    # the loop is over, the log not finished yet: the handler stays
    assert signal.getsignal(signal.SIGTERM) is not sentinel
    _send(signal.SIGTERM, lambda: stop.count)
    _send(signal.SIGINT, lambda: stop.count)  # no KeyboardInterrupt either
    assert stop.count == 4 and calls == []
    log.finish(None, status="interrupted")
    assert signal.getsignal(signal.SIGTERM) is sentinel  # back once the file is finished
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    err = capfd.readouterr().err
    lines = [x for x in err.splitlines() if IGNORED in x]
    assert len(lines) == 3, err
    assert sum("(SIGTERM ignored)" in x for x in lines) == 2 and sum("(SIGINT ignored)" in x for x in lines) == 1
    for line in lines:
        assert line.startswith("comanip: ") and "SIGKILL aborts" in line
        assert f"`comanip recover {part_path(path)} {path}`" in line
    assert not part_path(path).exists()
    data = read_log(path)
    assert data.status["status"] == "interrupted" and len(data.state["t"]) == rec.count
    _send(signal.SIGTERM, lambda: len(calls))  # and the previous handler gets the next one
    assert calls == [signal.SIGTERM]


def test_a_signal_while_a_completed_run_finishes_is_ignored(arm, tmp_path, capfd, previous_sigterm):
    sentinel, calls = previous_sigterm
    path = tmp_path / "done.mcap"
    log = McapLogger(path, arm)
    log.start()
    with finish_on_signals(log) as stop:
        pass  # the loop ran to its end
    _send(signal.SIGTERM, lambda: stop.count)
    assert not stop.requested and stop.signum is None and calls == []  # not a stop request: the run is over
    assert IGNORED in capfd.readouterr().err
    log.finish(None)
    assert signal.getsignal(signal.SIGTERM) is sentinel and read_log(path).status["status"] == "completed"


@pytest.mark.parametrize("end", ["abort", "discard", "failed finish"])
def test_every_way_of_closing_the_log_restores_the_handlers(arm, tmp_path, capfd, previous_sigterm, end):
    sentinel, calls = previous_sigterm
    path = tmp_path / "run.mcap"
    log = McapLogger(path, arm)
    log.start()
    with finish_on_signals(log) as stop:
        _send(signal.SIGTERM, lambda: stop.count)
    assert signal.getsignal(signal.SIGTERM) is not sentinel
    if end == "abort":
        assert log.abort("test") == path and read_log(path).status["status"] == "aborted"
    elif end == "discard":
        log.discard()
        assert not part_path(path).exists() and not path.exists()
    else:
        part_path(path).unlink()  # the rename at the end of finish() fails: an OSError
        with pytest.raises(LogError, match="comanip recover"):
            log.finish(None, status="interrupted")
        assert log.closed
    assert signal.getsignal(signal.SIGTERM) is sentinel and calls == []


def test_without_a_logger_the_handlers_come_back_with_the_block(capfd, caplog, previous_sigterm):
    sentinel, calls = previous_sigterm
    with finish_on_signals() as stop:
        _send(signal.SIGTERM, lambda: stop.count)
        _send(signal.SIGTERM, lambda: stop.count)
        assert stop.requested and stop.count == 2
    assert signal.getsignal(signal.SIGTERM) is sentinel and calls == []
    err = capfd.readouterr().err
    assert "still stopping the run (SIGTERM ignored); SIGKILL aborts" in err
    assert "SIGTERM received" in caplog.text  # the first one, through logging


def test_a_command_keeps_ignoring_signals_after_its_log_is_finished(arm, tmp_path, capfd, previous_sigterm):
    """``ignore_signals_after_stop`` (around ``comanip simulate``): before a run took a signal it passes signals
    on; after, it ignores them until the command ends, also once the log is finished."""
    sentinel, calls = previous_sigterm
    path = tmp_path / "run.mcap"
    with ignore_signals_after_stop() as command:
        _send(signal.SIGTERM, lambda: len(calls))  # no run stopped yet: the previous handler gets it
        assert calls == [signal.SIGTERM] and not command.requested
        log = McapLogger(path, arm)
        log.start()
        with finish_on_signals(log) as stop:
            _send(signal.SIGTERM, lambda: stop.count)
        assert command.requested and command.signum == signal.SIGTERM
        log.finish(None, status="interrupted")
        assert signal.getsignal(signal.SIGTERM) is not sentinel  # the command's handler, not the previous one
        _send(signal.SIGTERM, lambda: command.count)
        _send(signal.SIGINT, lambda: command.count)
        assert calls == [signal.SIGTERM]
    assert signal.getsignal(signal.SIGTERM) is sentinel
    err = capfd.readouterr().err
    assert err.count(f"still stopping (SIGTERM ignored; the log {path} is closed); SIGKILL aborts") == 1
    assert err.count("still stopping (SIGINT ignored") == 1
    assert read_log(path).status["status"] == "interrupted"


def test_a_command_that_exits_after_a_stop_keeps_ignoring_signals_until_it_exits(arm, tmp_path, previous_sigterm):
    """``until_exit`` (``comanip simulate``, ``comanip live``): after a stop the block leaves SIGINT and SIGTERM
    ignored rather than putting the previous handlers back, so that a signal during the exit cannot turn the exit
    code 128 + signum into a kill; without a stop, the previous handlers come back."""
    sentinel, _ = previous_sigterm
    with ignore_signals_after_stop(until_exit=True):
        pass
    assert signal.getsignal(signal.SIGTERM) is sentinel
    previous_int = signal.getsignal(signal.SIGINT)
    try:
        with ignore_signals_after_stop(until_exit=True) as command:
            log = McapLogger(tmp_path / "run.mcap", arm)
            log.start()
            with finish_on_signals(log) as stop:
                _send(signal.SIGTERM, lambda: stop.count)
            log.finish(None, status="interrupted")
        assert command.requested
        assert signal.getsignal(signal.SIGTERM) == signal.SIG_IGN
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous_int)


# --------------------------------------------------------------------------- #
# real runs                                                                    #
# --------------------------------------------------------------------------- #
def _state_rows(part: Path, tmp: Path) -> int:
    """State messages in the complete chunks of the unfinished file (a copy of it, recovered)."""
    probe = tmp / "probe.mcap.part"
    try:
        probe.write_bytes(part.read_bytes())
        return recover(probe, tmp / "probe.mcap").per_topic.get(Topic.STATE, 0)
    except (OSError, LogError):  # not there yet, or caught before its header was complete
        return 0


@pytest.mark.parametrize("first", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_burst_of_signals_while_the_run_finishes_never_loses_the_log(tmp_path, first):
    out = tmp_path / "X.mcap"
    part = part_path(out)
    probes = tmp_path / "probes"
    probes.mkdir()
    proc = subprocess.Popen([sys.executable, "-m", "comanip.cli", "simulate", "--duration", "600", "--out",
                             str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    err_lines: queue.Queue[str] = queue.Queue()
    stdout_box: list[str] = []
    threading.Thread(target=lambda: [err_lines.put(x) for x in proc.stderr], daemon=True).start()
    threading.Thread(target=lambda: stdout_box.append(proc.stdout.read()), daemon=True).start()
    stderr: list[str] = []
    burst = [signal.SIGTERM, signal.SIGINT, signal.SIGTERM, signal.SIGINT, signal.SIGTERM, signal.SIGINT]
    try:
        deadline = time.monotonic() + 120
        while _state_rows(part, probes) == 0:  # rows in the file: the run loop is going, its handlers set
            assert proc.poll() is None, "the run ended before writing rows"
            assert time.monotonic() < deadline, "the run did not write its first rows in time"
            time.sleep(0.01)
        proc.send_signal(first)
        # signals pending together are handled lowest number first: wait until this one was taken
        while f"{signal.Signals(first).name} received" not in (stderr[-1] if stderr else ""):
            stderr.append(err_lines.get(timeout=60))
        # the burst while the run finishes (tens of ms): frozen (every thread stopped, not only SIGSTOP sent), it
        # gets them all before it can go on
        freeze(proc)
        for s in burst:
            proc.send_signal(s)
        proc.send_signal(signal.SIGCONT)
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    time.sleep(0.1)  # the reader threads reach the end of the pipes
    while not err_lines.empty():
        stderr.append(err_lines.get())
    stdout, stderr = "".join(stdout_box), "".join(stderr)
    assert proc.returncode == 128 + first, (stdout, stderr)  # 143 for SIGTERM, 130 for SIGINT
    assert "Traceback" not in stderr
    assert stderr.count(f"{signal.Signals(first).name} received") == 1
    ignored = [x for x in stderr.splitlines() if x.startswith(("comanip: still finishing", "comanip: still stopping"))]
    # signals of one kind sent while one is pending merge into one: SIGINT and SIGTERM, each reported
    assert len(ignored) == 2, stderr
    assert all("ignored" in x and "SIGKILL aborts" in x for x in ignored)
    assert all(f"`comanip recover {part} {out}`" in x for x in ignored if IGNORED in x)
    assert out.exists() and not part.exists()
    assert out.read_bytes()[-8:] == b"\x89MCAP0\r\n"
    with open(out, "rb") as f:  # mcap's own indexed reader
        reader = make_reader(f)
        stats = reader.get_summary().statistics
        n_read = sum(1 for _ in reader.iter_messages())
    assert n_read == stats.message_count == sum(stats.channel_message_counts.values()) > 0
    log = read_log(out)  # comanip's reader
    assert log.status["status"] == "interrupted"
    t = log.state["t"]
    assert 0 < len(t) < 600_000 and np.all(np.diff(t) > 0)
    assert log.events[-1]["name"] == "interrupted"
