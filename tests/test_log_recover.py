"""Nothing is lost: recovery of truncated files, and runs killed with SIGKILL, SIGINT and SIGTERM.

The killed runs are a synthetic driver (a subprocess that logs a 10 s Recording one simulated second per
``write_rows`` call, sleeping between calls, and polls :func:`finish_on_signals` as the simulator does): it
exercises the logger's flush and signal paths without depending on the simulator's speed.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from comanip.data import penducobot_urdf
from comanip.log import LogError, Topic, part_path, read_log, recover
from comanip.model import PlanarArm

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from test_log_writer import SCENARIO, synthetic_recording, write_log  # noqa: E402


@pytest.fixture(scope="module")
def arm():
    return PlanarArm.from_urdf(penducobot_urdf())


@pytest.fixture(scope="module")
def finished(tmp_path_factory, arm):
    path = tmp_path_factory.mktemp("rec") / "full.mcap"
    rec = synthetic_recording(arm, duration=4.0)
    write_log(path, arm, rec, scenario=SCENARIO, metrics={"peak_speed": 1.0})
    return path, rec


def _messages(path):
    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, m.data) for _, ch, m in make_reader(f).iter_messages(log_time_order=False)]


def _chunk_ends_and_counts(path):
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        out = []
        for ci in summary.chunk_indexes:
            f.seek(ci.chunk_start_offset + 9)
            chunk = Chunk.read(ReadDataStream(f))
            n = sum(isinstance(r, Message) for r in breakup_chunk(chunk))
            out.append((ci.chunk_start_offset + ci.chunk_length, n))
    return out


def test_a_finished_file_is_copied_whole(finished, tmp_path):
    path, _ = finished
    report = recover(path, tmp_path / "copy.mcap")
    assert report.complete and report.reason is None and report.bytes_lost == 0
    assert _messages(tmp_path / "copy.mcap") == _messages(path)
    assert report.kept == len(_messages(path))
    a, b = read_log(path), read_log(tmp_path / "copy.mcap")
    assert a.metadata == b.metadata and a.scenario == b.scenario and a.joint_names == b.joint_names


def test_truncation_anywhere_keeps_every_complete_chunk(finished, tmp_path):
    path, _ = finished
    data = path.read_bytes()
    chunks = _chunk_ends_and_counts(path)
    all_msgs = _messages(path)
    header_end = 8 + 9 + int.from_bytes(data[9:17], "little")  # magic, then the Header record (op, length)
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(data[: header_end - 1])
    with pytest.raises(LogError, match="ends before its header"):
        recover(broken, tmp_path / "fixed.mcap")
    cuts = sorted({*np.linspace(header_end, len(data) - 1, 23).astype(int).tolist(), *(end for end, _ in chunks),
                   *(end - 1 for end, _ in chunks), *(end + 5 for end, _ in chunks)})
    for cut in cuts:
        broken = tmp_path / "broken.mcap"
        broken.write_bytes(data[:cut])
        out = tmp_path / "fixed.mcap"
        report = recover(broken, out)
        expected = sum(n for end, n in chunks if end <= cut)
        assert report.kept == expected, cut
        got = _messages(out)  # a valid, indexed file
        assert got == all_msgs[: len(got)] or sorted(got) == sorted(all_msgs[: len(got)])
        assert report.reason if not report.complete else cut > len(data) - 8 - 30  # only the magic is missing
        assert report.bytes_read <= cut


def test_recover_refuses_what_it_cannot_do(tmp_path, finished):
    path, _ = finished
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(LogError, match="empty"):
        recover(empty, tmp_path / "o.mcap")
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(LogError, match="not an MCAP"):
        recover(junk, tmp_path / "o.mcap")
    with pytest.raises(LogError, match="not found"):
        recover(tmp_path / "nope.mcap", tmp_path / "o.mcap")
    with pytest.raises(LogError, match="differ"):
        recover(path, path)
    assert not (tmp_path / "o.mcap").exists() and not part_path(tmp_path / "o.mcap").exists()


# --------------------------------------------------------------------------- #
# places recover cannot read or write: one line, exit 2, nothing left behind    #
# --------------------------------------------------------------------------- #
def _cli(capsys, *args: str) -> tuple[int, str, str]:
    from comanip.cli import main

    code = main(["recover", *args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _one_line_error(err: str, *words: str) -> None:
    assert err.startswith("comanip: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)


def _no_temporary(*dirs: Path) -> None:
    for d in dirs:
        left = [p.name for p in d.iterdir() if ".recovering" in p.name]
        assert not left, left


def test_recover_into_a_directory_is_refused_and_leaves_nothing(finished, tmp_path, capsys):
    good, _ = finished
    logs = tmp_path / "DIR"
    logs.mkdir()
    code, out, err = _cli(capsys, str(good), str(logs))  # the issue's `comanip recover GOOD DIR`
    assert code == 2 and out == ""
    _one_line_error(err, repr(str(logs)), "is a directory", "name the file to write")
    assert logs.is_dir() and not any(logs.iterdir())
    assert not (tmp_path / "DIR.recovering").exists()
    _no_temporary(tmp_path, logs)
    code, _, err = _cli(capsys, str(good), str(tmp_path / "new") + "/")  # a directory's name, not yet made
    assert code == 2 and not (tmp_path / "new").exists()
    _one_line_error(err, "names a directory")
    _no_temporary(tmp_path)


def test_recover_into_a_place_that_cannot_be_created_is_refused(finished, tmp_path, capsys):
    good, _ = finished
    regular = tmp_path / "notes.txt"
    regular.write_text("a file, not a directory\n")
    code, out, err = _cli(capsys, str(good), str(regular / "out.mcap"))
    assert code == 2 and out == ""
    _one_line_error(err, repr(str(regular / "out.mcap")), "is a file, not a directory", "choose OUT")
    assert regular.read_text() == "a file, not a directory\n"
    code, _, err = _cli(capsys, str(good), str(tmp_path / "missing" / "out.mcap"))
    assert code == 2
    _one_line_error(err, "does not exist", "create it or choose another OUT")
    _no_temporary(tmp_path)


@pytest.mark.skipif(not Path("/sys/kernel").is_dir() or not Path("/proc/self").is_dir(), reason="Linux only")
@pytest.mark.parametrize("where", ["/sys/kernel", "/proc"])
def test_recover_into_a_read_only_place_is_refused(finished, capsys, where):
    """sysfs and procfs refuse new regular files even to root (the tests run as root: chmod would not do)."""
    good, _ = finished
    target = Path(where) / "comanip-recovered.mcap"
    code, out, err = _cli(capsys, str(good), str(target))
    assert code == 2 and out == ""
    _one_line_error(err, repr(str(target)), "choose OUT in a directory you can write")
    assert not target.exists() and not Path(str(target) + ".recovering").exists()


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root writes into read-only directories")
def test_recover_into_a_read_only_directory_is_refused(finished, tmp_path, capsys):
    good, _ = finished
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        code, _, err = _cli(capsys, str(good), str(ro / "out.mcap"))
        assert code == 2
        _one_line_error(err, "Permission denied", "choose OUT in a directory you can write")
        assert not any(ro.iterdir())
    finally:
        ro.chmod(0o700)


def test_recover_onto_its_input_is_refused_and_the_input_kept(finished, tmp_path, capsys):
    good, _ = finished
    broken = tmp_path / "run.mcap.part"
    broken.write_bytes(good.read_bytes()[:-100])
    before = broken.read_bytes()
    link = tmp_path / "link.mcap"
    link.symlink_to(broken)
    hard = tmp_path / "hard.mcap"
    os.link(broken, hard)
    for out in (broken, tmp_path / "." / "run.mcap.part", link, hard):
        code, _, err = _cli(capsys, str(broken), str(out))
        assert code == 2
        _one_line_error(err, "OUT must differ from the input", repr(str(tmp_path / "run.mcap")))
    assert broken.read_bytes() == before
    _no_temporary(tmp_path)


def test_recover_of_a_missing_file_a_directory_or_a_device_is_refused(tmp_path, capsys):
    out = tmp_path / "out.mcap"
    code, _, err = _cli(capsys, str(tmp_path / "nope.mcap.part"), str(out))
    assert code == 2
    _one_line_error(err, "not found", repr(str(tmp_path / "nope.mcap.part")))
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "run.mcap.part").write_bytes(b"")
    code, _, err = _cli(capsys, str(logs), str(out))
    assert code == 2
    _one_line_error(err, "is a directory, not a log", repr(str(logs / "run.mcap.part")))
    code, _, err = _cli(capsys, os.devnull, str(out))
    assert code == 2
    _one_line_error(err, "not a regular file")
    assert not out.exists()
    _no_temporary(tmp_path)


def test_recover_never_replaces_a_device_or_a_pipe(finished, tmp_path, capsys):
    """OUT is replaced by a rename: a FIFO (like /dev/null for root) must be refused, not replaced."""
    good, _ = finished
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    code, _, err = _cli(capsys, str(good), str(fifo))
    assert code == 2
    _one_line_error(err, "not a regular file", repr(str(fifo)))
    assert fifo.is_fifo()
    _no_temporary(tmp_path)


@pytest.mark.skipif(os.name != "posix", reason="RLIMIT_FSIZE")
def test_a_write_that_fails_half_way_leaves_no_temporary_and_the_old_out(finished, tmp_path):
    """A file-size limit smaller than the recovered file (EFBIG, the same path as a full disk): one line, exit 2,
    the existing OUT untouched, no ``.recovering``."""
    import resource

    good, _ = finished
    assert good.stat().st_size > 200_000
    out = tmp_path / "out.mcap"
    out.write_bytes(b"the previous recovery")

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000))

    proc = subprocess.run([sys.executable, "-m", "comanip.cli", "recover", str(good), str(out)],
                          preexec_fn=limit, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    _one_line_error(proc.stderr, "File too large", repr(str(out)), "choose OUT on another disk")
    assert out.read_bytes() == b"the previous recovery"
    _no_temporary(tmp_path)


# --------------------------------------------------------------------------- #
# killed runs                                                                  #
# --------------------------------------------------------------------------- #
DRIVER = r"""
import sys, time
sys.path.insert(0, {tests!r})
from test_log_writer import SCENARIO, synthetic_recording
from comanip.data import penducobot_urdf
from comanip.log import McapLogger, finish_on_signals
from comanip.model import PlanarArm

arm = PlanarArm.from_urdf(penducobot_urdf())
rec = synthetic_recording(arm, duration=10.0)
with McapLogger({path!r}, arm, scenario=SCENARIO) as log, finish_on_signals(log) as stop:
    status = "completed"
    print("started", flush=True)
    for s in range(0, rec.count, 1000):
        if stop.requested:
            status = "interrupted"
            break
        log.write_rows(rec, s, s + 1000)
        print("flushed", s + 1000, flush=True)
        time.sleep(0.08)
    log.finish(None, status=status)
print("finished", status, flush=True)
"""


def _start(path: Path) -> subprocess.Popen:
    code = DRIVER.format(tests=str(HERE), path=str(path))
    return subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for(proc: subprocess.Popen, rows: int) -> list[str]:
    lines = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line.strip())
        if line.startswith("flushed") and int(line.split()[1]) >= rows:
            return lines
    proc.kill()
    raise AssertionError(f"the driver did not get to {rows} rows: {lines} {proc.stderr.read()}")


def _last_flushed(lines: list[str]) -> int:
    return max(int(x.split()[1]) for x in lines if x.startswith("flushed"))


def test_sigkill_half_way_loses_at_most_the_second_in_progress(tmp_path):
    path = tmp_path / "killed.mcap"
    proc = _start(path)
    lines = _wait_for(proc, 5000)
    proc.send_signal(signal.SIGKILL)
    out, _ = proc.communicate(timeout=30)
    lines += out.split("\n")
    flushed = _last_flushed(lines)
    assert 5000 <= flushed < 10000
    assert not path.exists() and part_path(path).exists()
    with pytest.raises(LogError, match="comanip recover"):
        read_log(part_path(path))
    report = recover(part_path(path), path)  # the canonical call: run.mcap.part -> run.mcap
    assert report.out == path and not any(p.name.endswith(".recovering") for p in tmp_path.iterdir())
    n_state = report.per_topic[Topic.STATE]
    # every row up to the last flush is back; at most the one second being written after it is lost
    assert flushed <= n_state <= flushed + 1000
    log = read_log(path)
    assert len(log.state["t"]) == n_state and np.all(np.diff(log.state["t"]) > 0)
    assert log.state["t"][-1] == pytest.approx(n_state * 1e-3 - 1e-3)
    assert len(log.messages[Topic.TF]) == n_state // 20  # /tf at 50 Hz
    assert log.scenario["name"] == "synthetic" and log.robot_description


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_sigint_and_sigterm_leave_a_finished_indexed_file(tmp_path, sig):
    path = tmp_path / "stopped.mcap"
    proc = _start(path)
    lines = _wait_for(proc, 5000)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    lines += out.split("\n")
    assert proc.returncode == 0, err
    assert "finished interrupted" in lines
    assert signal.Signals(sig).name in err  # the warning says what arrived
    assert path.exists() and not part_path(path).exists()
    assert path.read_bytes()[-8:] == b"\x89MCAP0\r\n"
    log = read_log(path)  # indexed reader
    n = len(log.state["t"])
    assert n == _last_flushed(lines) and 5000 <= n < 10000
    assert log.status["status"] == "interrupted"
    with open(path, "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert sum(stats.channel_message_counts.values()) == sum(len(v) for v in log.messages.values())
