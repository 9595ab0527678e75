"""Two runs on one ``--out``: the second is refused at once, naming the first one's PID, and neither the first
run's log nor an older log at that path is ever corrupted or lost (issue 12 item 5).

The first run is a synthetic driver (a real process that writes half of a 10 s Recording, holds the log open
until the test tells it to go on, then finishes); the second is a real ``comanip simulate`` process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from comanip.data import penducobot_urdf
from comanip.log import LogInUse, McapLogger, Topic, part_path, read_log, recover, summarize_log
from comanip.model import PlanarArm

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from test_log_recover import _start, _wait_for  # noqa: E402
from test_log_writer import synthetic_recording, write_log  # noqa: E402

HOLDER = r"""
import sys
sys.path.insert(0, {tests!r})
from test_log_writer import SCENARIO, synthetic_recording
from comanip.data import penducobot_urdf
from comanip.log import McapLogger
from comanip.model import PlanarArm

arm = PlanarArm.from_urdf(penducobot_urdf())
rec = synthetic_recording(arm, duration=10.0)
with McapLogger({path!r}, arm, scenario=SCENARIO) as log:
    log.write_rows(rec, 0, 5000)
    print("holding", flush=True)
    sys.stdin.readline()  # until the test says go on
    log.write_rows(rec, 5000, rec.count)
    log.finish(None)
print("finished", flush=True)
"""


def _holder(path: Path) -> subprocess.Popen:
    code = HOLDER.format(tests=str(HERE), path=str(path))
    proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if line.strip() != "holding":
        proc.kill()
        raise AssertionError(f"the first run did not start: {line!r} {proc.communicate()}")
    return proc


@pytest.fixture(scope="module")
def arm():
    return PlanarArm.from_urdf(penducobot_urdf())


def _simulate(out: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "comanip.cli", "simulate", "--out", str(out), "--duration", "0.3", "-q"]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def _messages(path: Path) -> int:
    with open(path, "rb") as f:
        return sum(1 for _ in make_reader(f).iter_messages())


def test_a_second_run_on_the_same_out_is_refused_naming_the_first(tmp_path, arm):
    out = tmp_path / "run.mcap"
    older = synthetic_recording(arm, duration=0.5, events=False)
    write_log(out, arm, older)  # a finished log from an earlier run
    before = out.read_bytes()
    first = _holder(out)  # writing run.mcap.part, half-way
    try:
        second = _simulate(out)
        assert second.returncode == 2, second
        err = second.stderr.strip()
        assert err.count("\n") == 0 and f"process {first.pid}" in err and "another run" in err, err
        assert "--out" in err and "simulated" not in second.stdout
        assert out.read_bytes() == before  # not touched by the refused run
        stdout, stderr = first.communicate("go on\n", timeout=60)
    finally:
        if first.poll() is None:
            first.kill()
    assert first.returncode == 0 and stdout.strip() == "finished", stderr
    # the first run's log is whole for both independent readers: the indexed one and the stream reader
    log = read_log(out)
    assert len(log.state["t"]) == 10_000 and log.status["status"] == "completed"
    report = recover(out, tmp_path / "copy.mcap")
    assert report.complete and report.kept == _messages(out) and report.per_topic[Topic.STATE] == 10_000
    assert summarize_log(out).status["status"] == "completed"
    assert not part_path(out).exists()


def test_a_killed_run_releases_the_lock_and_the_older_log_survives(tmp_path, arm):
    out = tmp_path / "run.mcap"
    write_log(out, arm, synthetic_recording(arm, duration=0.5, events=False))
    before = out.read_bytes()
    first = _start(out)
    _wait_for(first, 2000)
    first.send_signal(signal.SIGKILL)
    first.communicate(timeout=30)
    assert out.read_bytes() == before  # replaced only at the end of a run: the killed one never got there
    assert part_path(out).exists()  # its unfinished file, for `comanip recover`
    # the kernel dropped the dead process's lock: a new run takes the file
    rec = synthetic_recording(arm, duration=0.3, events=False)
    write_log(out, arm, rec)
    assert len(read_log(out).state["t"]) == rec.count and not part_path(out).exists()


def test_the_lock_is_per_file_even_within_one_process(tmp_path, arm):
    out = tmp_path / "run.mcap"
    a = McapLogger(out, arm)
    a.start()
    b = McapLogger(out, arm)
    t0 = time.perf_counter()
    with pytest.raises(LogInUse) as info:
        b.start()
    assert time.perf_counter() - t0 < 1.0  # at once, not after a wait
    assert info.value.pid == os.getpid() and info.value.part == part_path(out)
    assert f"process {os.getpid()}" in str(info.value) and f"kill {os.getpid()}" in str(info.value)
    a.finish()
    assert read_log(out).status["status"] == "completed"
    other = McapLogger(tmp_path / "other.mcap", arm)  # another --out is not affected
    other.start()
    other.finish()


def test_a_run_whose_set_up_fails_leaves_no_log_and_keeps_the_older_one(tmp_path, arm):
    from dataclasses import replace

    from comanip.exceptions import ComanipError
    from comanip.scenario import load_scenario, paper_scenario_path
    from comanip.sim.simulate import simulate

    out = tmp_path / "run.mcap"
    write_log(out, arm, synthetic_recording(arm, duration=0.3, events=False))
    before = out.read_bytes()
    scenario = load_scenario(paper_scenario_path())
    bad = replace(scenario, plant=replace(scenario.plant, initial_error=(0.1, 0.2, 0.3)))  # 3 angles, 2 joints
    with pytest.raises(ComanipError, match="initial_error"):
        simulate(bad, out=out, duration=0.1, progress=False)
    assert out.read_bytes() == before and not part_path(out).exists()
