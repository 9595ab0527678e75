"""The log's writer thread: blocks handed over without waiting are written as if the caller had waited, the caller
may reuse its block at once, the queue is bounded, and the writer's errors reach the caller."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from test_log_writer import METRICS, SCENARIO, synthetic_recording

from comanip.data import penducobot_urdf
from comanip.log import McapLogger, read_log
from comanip.log.background import WriterThread
from comanip.model import PlanarArm
from comanip.sim.recording import Recording

T0 = 1_750_000_000_000_000_000


@pytest.fixture(scope="module")
def arm():
    return PlanarArm.from_urdf(penducobot_urdf())


def _stream(path, arm, rec, *, wait: bool, block: int = 700, scramble: bool = False) -> None:
    """Write ``rec`` through one reused block of ``block`` rows, as the simulator does."""
    buf = Recording(rec.dt, block, rec.joint_names, rec.active_names)
    with McapLogger(path, arm, scenario=SCENARIO, start_time_ns=T0) as log:
        for s in range(0, rec.count, block):
            e = min(s + block, rec.count)
            for name in Recording.ARRAYS:
                if name != "t":
                    getattr(buf, name)[: e - s] = getattr(rec, name)[s:e]
            buf.count = e - s
            buf.fill_time(0, buf.count)
            buf.events.extend(ev for ev in rec.events if s * rec.dt <= ev.t < e * rec.dt)
            log.write_rows(buf, 0, buf.count, wait=wait)
            if scramble:  # the caller reuses its block at once: what was handed over must not change
                for name in ("q", "v", "tau", "force"):
                    getattr(buf, name)[:] = 1e3
            buf.recycle()
        log.finish(METRICS)


def test_rows_handed_over_without_waiting_write_the_same_file(tmp_path, arm):
    rec = synthetic_recording(arm, duration=3.2)
    waited, streamed = tmp_path / "waited.mcap", tmp_path / "streamed.mcap"
    _stream(waited, arm, rec, wait=True)
    _stream(streamed, arm, rec, wait=False, scramble=True)
    assert streamed.read_bytes() == waited.read_bytes()
    log = read_log(streamed)
    assert len(log.state["t"]) == rec.count
    np.testing.assert_allclose(log.state["q"], rec.q, rtol=1e-9, atol=1e-9)  # 10 significant digits
    assert [e["name"] for e in log.events] == [e.name for e in rec.events]


def test_the_queue_is_bounded_and_keeps_the_order():
    gate, written = threading.Event(), []

    def write(item):
        gate.wait(10.0)
        written.append(item)

    w = WriterThread(write, depth=2)
    w.put(0)  # taken by the thread, which waits at the gate
    w.put(1)
    w.put(2)  # the queue is full now
    third = threading.Thread(target=w.put, args=(3,), daemon=True)
    third.start()
    third.join(0.3)
    assert third.is_alive()  # the caller waits for room rather than queueing without bound
    gate.set()
    third.join(5.0)
    w.wait()
    assert written == [0, 1, 2, 3]
    w.close()
    w.close()  # a second close does nothing
    with pytest.raises(RuntimeError, match="closed"):
        w.put(4)


def test_an_error_of_the_writer_is_raised_in_the_callers_thread():
    written = []

    def write(item):
        if item == 1:
            raise OSError(28, "No space left on device")
        written.append(item)

    w = WriterThread(write)
    w.put(0)
    w.put(1)
    with pytest.raises(OSError, match="No space left"):
        w.wait()
    with pytest.raises(OSError, match="No space left"):
        w.put(2)  # refused: the log is broken
    w.close()  # does not raise, does not hang
    assert written == [0] and isinstance(w.error, OSError)


def test_abort_writes_the_blocks_still_queued_and_the_rows_not_handed_over(tmp_path, arm):
    rec = synthetic_recording(arm, duration=3.0)
    path = tmp_path / "abort.mcap"
    with pytest.raises(RuntimeError, match="boom"), McapLogger(path, arm) as log:
        log.write_rows(rec, 0, 1000, wait=False)
        log.write_rows(rec, 1000, 2000, wait=False)
        rec.count = 2500  # rows 2000..2499 filled but not handed over
        raise RuntimeError("boom")
    data = read_log(path)
    assert len(data.state["t"]) == 2500
    np.testing.assert_allclose(data.state["t"], rec.t[:2500], rtol=0, atol=1e-12)  # log times are whole ns
    assert data.status["status"] == "aborted" and data.events[-1]["name"] == "log_aborted"
