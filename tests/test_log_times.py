"""Log times start at the run's wall-clock start (or the one given), not at 1970; /tf stamps equal their log
times; comanip's readers report times from the run's start (issue 12 item 8). And two small things of issue
12: ``recover`` says what really happened to a file that ends between two records, and ``inspect`` on a file
that is not MCAP says so instead of suggesting ``recover``."""

from __future__ import annotations

import datetime
import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from comanip import cli
from comanip.data import penducobot_urdf
from comanip.log import LogError, McapLogger, Topic, part_path, read_log, recover, summarize_log
from comanip.model import PlanarArm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_log_writer import SCENARIO, synthetic_recording, write_log

T0 = 1_765_000_000_987_654_321  # 2025-12-06 05:46:40.987654321 UTC


@pytest.fixture(scope="module")
def arm():
    return PlanarArm.from_urdf(penducobot_urdf())


@pytest.fixture(scope="module")
def dated(tmp_path_factory, arm):
    rec = synthetic_recording(arm, duration=2.0)
    path = tmp_path_factory.mktemp("times") / "dated.mcap"
    write_log(path, arm, rec, scenario=SCENARIO, start_time_ns=T0)
    return path, rec


def _raw(path: Path) -> list[tuple[str, int, dict]]:
    with open(path, "rb") as f:
        return [(ch.topic, m.log_time, json.loads(m.data)) for _, ch, m in make_reader(f).iter_messages()]


def test_log_times_are_the_start_plus_simulated_time(dated):
    path, rec = dated
    raw = _raw(path)
    state = [(ns, m) for topic, ns, m in raw if topic == Topic.STATE]
    assert [ns for ns, _ in state] == [T0 + round(m["t"] * 1e9) for _, m in state]
    assert state[0][0] == T0 and len(state) == rec.count
    for topic in (Topic.ROBOT_DESCRIPTION, Topic.SCENARIO):
        assert [ns for t, ns, _ in raw if t == topic] == [T0]
    tfs = [(ns, m) for topic, ns, m in raw if topic == Topic.TF]
    assert tfs
    for ns, m in tfs:
        for tr in m["transforms"]:
            assert tr["timestamp"]["sec"] * 10**9 + tr["timestamp"]["nsec"] == ns
    info = read_log(path).metadata["comanip"]
    assert info["start_time_ns"] == str(T0)
    when = datetime.datetime.fromisoformat(info["start_time"].replace("Z", "+00:00"))
    assert when == datetime.datetime(2025, 12, 6, 5, 46, 40, 987654, tzinfo=datetime.timezone.utc)


def test_readers_report_times_from_the_run_start(dated, tmp_path, capsys):
    path, rec = dated
    log = read_log(path)
    assert log.start_ns == T0
    ns = np.array([n for n, _ in log.messages[Topic.STATE]])
    np.testing.assert_array_equal(ns, np.rint(rec.t * 1e9).astype(np.int64))
    s = summarize_log(path)
    assert s.run_start_ns == T0 and s.start_ns == 0 and s.end_ns == round(rec.t[-1] * 1e9)
    assert cli.main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert "time      0.000 – 1.999 s (duration 1.999 s) from the run's start, 2025-12-06 05:46:40.987654 UTC" in out
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap.part"
    cut.write_bytes(data[: len(data) // 2])
    report = recover(cut, tmp_path / "cut.mcap")
    assert report.run_start_ns == T0 and report.first_ns == 0 and 0 < report.last_ns < round(2e9)
    assert report.summary().startswith(f"kept {report.kept} messages (0.000–")
    assert read_log(tmp_path / "cut.mcap").start_ns == T0


def test_the_default_start_is_the_wall_clock_at_the_start(tmp_path, arm):
    rec = synthetic_recording(arm, duration=0.2, events=False)
    before = time.time_ns()
    write_log(tmp_path / "now.mcap", arm, rec)
    after = time.time_ns()
    log = read_log(tmp_path / "now.mcap")
    assert before <= log.start_ns <= after
    assert datetime.datetime.fromtimestamp(log.start_ns / 1e9, tz=datetime.timezone.utc).year >= 2025


def test_simulate_takes_a_start_time(tmp_path):
    from comanip.scenario import load_scenario, paper_scenario_path
    from comanip.sim.simulate import simulate

    out = tmp_path / "paper.mcap"
    simulate(load_scenario(paper_scenario_path()), out=out, duration=0.05, progress=False, start_time_ns=T0)
    raw = _raw(out)
    assert min(ns for _, ns, _ in raw) == T0
    assert read_log(out).state["t"][0] == 0.0


def test_a_bad_start_time_is_refused(tmp_path, arm):
    with pytest.raises(ValueError, match="start_time_ns"):
        McapLogger(tmp_path / "x.mcap", arm, start_time_ns=-1)
    with pytest.raises(ValueError, match="start_time_ns"):
        McapLogger(tmp_path / "x.mcap", arm, start_time_ns=1.5e18)


# --------------------------------------------------------------------------- #
# recover and inspect say what really happened                                 #
# --------------------------------------------------------------------------- #
def test_recover_of_a_file_cut_between_two_records_says_nothing_was_dropped(dated, tmp_path):
    path, _ = dated
    data = path.read_bytes()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    ci = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)[1]
    end = ci.chunk_start_offset + ci.chunk_length + ci.message_index_length  # the chunk and its indexes
    broken = tmp_path / "between.mcap.part"
    broken.write_bytes(data[:end])
    report = recover(broken, tmp_path / "between.mcap")
    assert not report.complete and report.bytes_lost == 0 and report.bytes_read == end
    text = report.summary()
    assert "nothing was dropped" in text and "bytes dropped" not in text and "middle of a record" not in text
    assert "without the summary and footer" in text
    # one byte less: now a record really is cut, and the summary says how much went
    broken.write_bytes(data[: end - 1])
    report = recover(broken, tmp_path / "between.mcap")
    assert report.bytes_lost > 0 and f"({report.bytes_lost} bytes dropped: " in report.summary()


def test_inspect_of_a_file_that_is_not_mcap_says_so(tmp_path, dated, capsys):
    path, _ = dated
    notes = tmp_path / "notes.mcap"
    notes.write_text("these are not the logs you are looking for\n")
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    for f, what in ((notes, "is not an MCAP file"), (empty, "is empty")):
        for command in (["inspect", str(f)], ["plot", str(f), "-o", str(tmp_path / "p.png")],
                        ["layout", str(f)]):
            assert cli.main(command) == 2
            err = capsys.readouterr().err
            assert what in err and "comanip recover" not in err and err.count("\n") == 1, (command, err)
    with pytest.raises(LogError, match="not an MCAP file"):
        read_log(notes)
    # an unfinished MCAP file still points to recover
    half = part_path(tmp_path / "half.mcap")
    half.write_bytes(path.read_bytes()[:5000])
    assert cli.main(["inspect", str(half)]) == 2
    assert "comanip recover" in capsys.readouterr().err
