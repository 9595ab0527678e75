"""Long runs stream (issue 13 item 3): the online metrics equal the whole-recording ones, a run that keeps no
recording writes the same log and needs the same memory whatever its duration, and a crafted log given to
``plot`` or ``inspect`` is one line naming the bad record (item 2)."""

from __future__ import annotations

import json
import math
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from comanip import cli
from comanip.data import penducobot_urdf
from comanip.log import Topic
from comanip.model import PlanarArm
from comanip.scenario import load_scenario, paper_scenario_path
from comanip.sim.metrics import MetricsAccumulator, compute_metrics
from comanip.sim.simulate import simulate

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_log_writer import synthetic_recording, write_log

T0 = 1_760_000_000_000_000_000  # a fixed run start [ns], so that two logs of one run are byte for byte equal


@pytest.fixture(scope="module")
def paper():
    return load_scenario(paper_scenario_path())


def _whole(res, rows=None):
    """compute_metrics on the whole recording of a run (the specification)."""
    rec = res.recording
    return compute_metrics(
        res.arm, t=rec.t, q=rec.q, v=rec.v, q_ref=rec.q_ref, torque=rec.tau, saturated=rec.saturated,
        force=rec.force, handle_velocity=rec.handle_vel, phase=rec.phase, state=rec.state,
        v0=res.scenario.controller.v0, rows=rows,
    )


def _assert_same(got, ref, rtol=1e-12):
    a, b = got.to_dict(), ref.to_dict()
    assert a.keys() == b.keys()
    for key in a:
        x = np.asarray(a[key] if a[key] is not None else math.nan, dtype=float)
        y = np.asarray(b[key] if b[key] is not None else math.nan, dtype=float)
        np.testing.assert_allclose(x, y, rtol=rtol, atol=0, equal_nan=True, err_msg=key)


def _runs(paper):
    from comanip.scenario.defaults import default_scenario

    yield "paper", paper
    yield "crane", default_scenario("crane_2dof", operator="goal", duration=6.0)
    # a sensor NaN fault, sensor noise and a plant arm 3x heavier than the controller's: torques clipped
    yield "faults", paper.with_values({
        "sensor.faults": [{"t_start": 2.0, "t_end": 2.5, "kind": "nan"}], "sensor.noise": 0.2,
        "plant.mass_scale": {"arm": 3.0}, "run.duration": 6.0,
    })


@pytest.fixture(scope="module")
def results(paper):
    return {name: simulate(sc, progress=False) for name, sc in _runs(paper)}


@pytest.mark.parametrize("name", ["paper", "crane", "faults"])
def test_online_metrics_equal_the_whole_recordings(results, name):
    res = results[name]
    assert res.status == "completed" and res.rows == res.recording.count
    _assert_same(res.metrics, _whole(res))
    if name == "faults":  # the case is what it says
        assert res.metrics.saturation_time_s > 0.05 and res.recording.fault.any()
        assert not np.isfinite(res.recording.force_meas).all()
    if name == "crane":
        assert res.arm.n == 3 and len(res.arm.active_indices) == 2


@pytest.mark.parametrize("block", [1, 7, 997, 4096])
def test_any_block_size_gives_the_same_metrics(results, block):
    res = results["faults"] if block != 1 else results["crane"]
    rec = res.recording
    n = rec.count if block != 1 else 1500  # one row at a time: a shorter piece
    ref = compute_metrics(
        res.arm, t=rec.t[:n], q=rec.q[:n], v=rec.v[:n], q_ref=rec.q_ref[:n], torque=rec.tau[:n],
        saturated=rec.saturated[:n], force=rec.force[:n], handle_velocity=rec.handle_vel[:n], phase=rec.phase[:n],
        state=rec.state[:n], v0=res.scenario.controller.v0, rows=rec.count,
    )
    acc = MetricsAccumulator(res.arm, v0=res.scenario.controller.v0, rows=rec.count)
    for a in range(0, n, block):
        acc.add_recording(rec, a, min(a + block, n))
    _assert_same(acc.result(), ref)


def test_a_run_stopped_early_keeps_the_samples_it_was_planned_with(paper):
    s = paper.with_values({"plant.max_velocity": 0.01, "run.duration": 3.0})
    res = simulate(s, progress=False)
    assert res.status == "diverged" and 1 < res.rows < 3000
    _assert_same(res.metrics, _whole(res, rows=3000))


def test_settling_and_the_last_second_in_short_blocks():
    """The decaying swing of test_sim_metrics, fed 13 rows at a time: the settling time and the residual
    need the rows after the last entry into STOP and the last second, kept across blocks."""
    arm = PlanarArm.from_urdf(penducobot_urdf())
    dt, T = 1e-3, 6.0
    t = np.arange(0.0, T, dt)
    th0 = math.radians(-45.0)
    w, A, sigma = math.sqrt(9.81 / 0.5), math.radians(3.0), 0.8
    q = np.column_stack([np.full_like(t, th0), -th0 + A * np.exp(-sigma * t) * np.cos(w * t)])
    v = np.column_stack([np.zeros_like(t),
                         A * np.exp(-sigma * t) * (-sigma * np.cos(w * t) - w * np.sin(w * t))])
    n = len(t)
    phase = np.zeros(n, dtype=np.int8)
    phase[:10] = 2
    phase[2000:2100] = 3  # a later fall, then STOP again: the settling counts from there
    kw = dict(t=t, q=q, v=v, q_ref=q, torque=np.zeros((n, 1)), saturated=np.zeros(n, bool), force=np.zeros((n, 2)),
              handle_velocity=np.zeros((n, 2)), phase=phase, state=np.zeros(n, np.int8))
    ref = compute_metrics(arm, v0=0.2, **kw)
    assert math.isfinite(ref.sway_settling_time_s) and ref.sway_settling_time_s > 0
    acc = MetricsAccumulator(arm, v0=0.2, rows=n)
    for a in range(0, n, 13):
        acc.add(**{k: x[a:a + 13] for k, x in kw.items()})
    _assert_same(acc.result(), ref)


def test_without_the_recording_the_log_and_metrics_are_the_same(paper, tmp_path):
    s = paper.with_values({"run.duration": 4.5, "sensor.faults": [{"t_start": 1.0, "t_end": 1.2, "kind": "nan"}]})
    a = simulate(s, out=tmp_path / "kept.mcap", progress=False, start_time_ns=T0)
    b = simulate(s, out=tmp_path / "streamed.mcap", progress=False, start_time_ns=T0, keep_recording=False)
    assert b.recording is None and b.rows == a.rows == 4500
    assert a.metrics == b.metrics
    assert (tmp_path / "kept.mcap").read_bytes() == (tmp_path / "streamed.mcap").read_bytes()


def _peak_bytes(scenario, duration, out):
    tracemalloc.start()
    try:
        res = simulate(scenario, duration=duration, out=out, progress=False, keep_recording=False)
        return tracemalloc.get_traced_memory()[1], res
    finally:
        tracemalloc.stop()


def test_memory_does_not_grow_with_the_duration(paper, tmp_path):
    """Python's and numpy's allocations (tracemalloc) at their peak: a run 4x longer needs less than a quarter of
    what keeping its extra rows would (0.17 MB per simulated second are kept when the recording is). Both runs
    are longer than 2,000 rows: from there the metrics' samples of the hanging angle are at their fixed number
    (``sample_strides``), which shorter runs are still filling."""
    s = paper.with_values({"run.flush_every": 0.5})
    simulate(s, duration=0.2, progress=False)  # imports, caches
    short, r1 = _peak_bytes(s, 4.0, tmp_path / "short.mcap")
    long, r2 = _peak_bytes(s, 16.0, tmp_path / "long.mcap")
    assert r1.rows == 4000 and r2.rows == 16000
    kept = 12000 * 173  # what keeping the 12 s more would have cost
    assert long - short < 0.25 * kept, (short, long)


# --------------------------------------------------------------------------- #
# crafted logs                                                                 #
# --------------------------------------------------------------------------- #
@pytest.fixture(scope="module")
def good_log(tmp_path_factory):
    arm = PlanarArm.from_urdf(penducobot_urdf())
    path = tmp_path_factory.mktemp("crafted") / "good.mcap"
    write_log(path, arm, synthetic_recording(arm, duration=1.0), scenario={"name": "crafted"},
              metrics={"peak_speed": 0.2}, start_time_ns=T0)
    return path


def craft(src: Path, dst: Path, topic: str, nth: int, change) -> int:
    """Copy ``src`` into ``dst`` with mcap's Writer, the ``nth`` message of ``topic`` replaced by
    ``change(data)``; returns that message's log time."""
    hit = None
    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        summary = reader.get_summary()
        w = Writer(g)
        w.start(profile="", library="crafted")
        sids = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        cids = {cid: w.register_channel(c.topic, c.message_encoding, sids[c.schema_id], dict(c.metadata))
                for cid, c in summary.channels.items()}
        for m in reader.iter_metadata():
            w.add_metadata(m.name, dict(m.metadata))
        seen = 0
        for _, ch, msg in reader.iter_messages(log_time_order=True):
            data = msg.data
            if ch.topic == topic:
                if seen == nth:
                    data, hit = change(data), msg.log_time
                seen += 1
            w.add_message(cids[ch.id], msg.log_time, data, msg.publish_time)
        w.finish()
    assert hit is not None
    return hit


def _drop(field):
    def change(data):
        m = json.loads(data)
        del m[field]
        return json.dumps(m).encode()
    return change


def _set(field, value):
    def change(data):
        m = json.loads(data)
        m[field] = value
        return json.dumps(m).encode()
    return change


CRAFTED = {
    "not JSON": (lambda d: d[: len(d) // 2], "not valid JSON"),
    "binary": (lambda d: b"\xff\xfe\x00garbage", "not valid JSON"),
    "an array": (lambda d: b"[1, 2, 3]", "not an object"),
    "lacks q": (_drop("q"), "'q' lacks it"),
    "lacks t": (_drop("t"), "'t' lacks it"),
    "q a string": (_set("q", "abc"), "'q' is \"abc\", not a list of 2 numbers"),
    "q too short": (_set("q", [0.1]), "'q' has 1 numbers, not 2"),
    "q holds null": (_set("q", [0.1, None]), "'q' holds null"),
    "t a string": (_set("t", "0.5"), "'t' is \"0.5\", not a number"),
    "t NaN": (lambda d: d.replace(b'"t":', b'"t":NaN,"x":', 1), "NaN"),
    "phase_name a number": (_set("phase_name", 3), "'phase_name' is 3, not a string"),
}


@pytest.mark.parametrize("case", sorted(CRAFTED))
def test_a_crafted_state_message_is_one_line_naming_it(good_log, tmp_path, capsys, case):
    change, why = CRAFTED[case]
    bad = tmp_path / "bad.mcap"
    ns = craft(good_log, bad, Topic.STATE, 617, change)
    assert cli.main(["plot", str(bad), "-o", str(tmp_path / "p.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert Topic.STATE in err and f"log time {ns} ns" in err and "t = 0.617000 s" in err, err
    assert why in err and "comanip simulate" in err, err
    assert not (tmp_path / "p.png").exists()


@pytest.mark.parametrize("case", ["not JSON", "an array"])
def test_a_crafted_metrics_message_is_one_line_for_inspect(good_log, tmp_path, capsys, case):
    change, why = CRAFTED[case]
    bad = tmp_path / "bad.mcap"
    ns = craft(good_log, bad, Topic.METRICS, 0, change)
    for command in (["inspect", str(bad)], ["inspect", "--json", str(bad)], ["plot", str(bad), "-o",
                                                                            str(tmp_path / "p.png")]):
        assert cli.main(command) == 2, command
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and Topic.METRICS in err and f"log time {ns} ns" in err and why in err, err


def test_crafted_joint_names_are_one_line(good_log, tmp_path, capsys):
    bad = tmp_path / "names.mcap"
    with open(good_log, "rb") as f, open(bad, "wb") as g:
        reader = make_reader(f)
        summary = reader.get_summary()
        w = Writer(g)
        w.start(profile="", library="crafted")
        sids = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        cids = {}
        for cid, c in summary.channels.items():
            meta = dict(c.metadata)
            if c.topic == Topic.STATE:
                meta["joint_names"] = "{not a list"
            cids[cid] = w.register_channel(c.topic, c.message_encoding, sids[c.schema_id], meta)
        for _, ch, msg in reader.iter_messages():
            w.add_message(cids[ch.id], msg.log_time, msg.data, msg.publish_time)
        w.finish()
    assert cli.main(["plot", str(bad), "-o", str(tmp_path / "p.png")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "joint_names" in err and Topic.STATE in err, err
