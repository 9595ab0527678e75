"""The MCAP log: round trip, schemas and viewer rules, /tf against Pinocchio, NaN convention, flushing, ends.

The runs are synthetic: a Recording filled with smooth joint trajectories (no simulator), so that every
logged value has an independent reference. ``synthetic_recording`` is also used by the other log tests.
"""

from __future__ import annotations

import json
import math

import jsonschema
import numpy as np
import pinocchio as pin
import pytest
from mcap.reader import make_reader

from comanip.data import penducobot_urdf
from comanip.log import LogError, McapLogger, Topic, part_path, read_log, viewer_rule_violations
from comanip.log.schemas import SCHEMAS, STATE_FIELDS, metrics_schema
from comanip.model import PlanarArm
from comanip.model.chains import planar_chain_urdf
from comanip.sim.recording import Event, Recording

DT = 1e-3


def synthetic_recording(arm: PlanarArm, duration: float = 3.0, dt: float = DT, *, nan_force=(1.2, 1.3),
                        events: bool = True) -> Recording:
    """A filled Recording: smooth q(t) on every joint, handle from the arm's kinematics, a sine force, phases
    cycling every 0.7 s, a sensor NaN fault over ``nan_force`` [s], and an event every 0.35 s."""
    rows = round(duration / dt)
    rec = Recording(dt, rows, arm.joint_names, arm.active_names)
    t = np.arange(rows) * dt
    rec.t[:] = t
    for j in range(arm.n):
        w = 0.7 + 0.45 * j
        rec.q[:, j] = 0.3 * (j + 1) * np.sin(w * t + 0.4 * j) - 0.2
        rec.v[:, j] = 0.3 * (j + 1) * w * np.cos(w * t + 0.4 * j)
    rec.q_ref[:] = rec.q + 1e-3 * np.sin(5 * t)[:, None]
    rec.v_ref[:] = rec.v - 2e-3 * np.cos(3 * t)[:, None]
    na = len(arm.active_names)
    rec.u_ff[:] = 50 * np.sin(t)[:, None] * np.arange(1, na + 1)
    rec.tau_cmd[:] = rec.u_ff + 0.5
    rec.tau[:] = np.clip(rec.tau_cmd, -40, 40)
    rec.force[:, 0] = 10 * np.sin(2 * np.pi * t / 2.0)
    rec.force[:, 1] = 3 * np.cos(t)
    rec.force_meas[:] = rec.force + 0.01
    bad = (t >= nan_force[0]) & (t < nan_force[1])
    rec.force_meas[bad] = np.nan
    for k in range(rows):
        rec.handle_pos[k] = arm.handle_position(rec.q[k])
        rec.handle_vel[k] = arm.handle_velocity(rec.q[k], rec.v[k])
    rec.ref_speed[:] = np.hypot(rec.handle_vel[:, 0], rec.handle_vel[:, 1])
    rec.phase[:] = ((t // 0.7) % 4).astype(np.int8)
    rec.state[:] = np.isin(rec.phase, (1, 2)).astype(np.int8)
    rec.saturated[:] = np.abs(rec.tau_cmd[:, 0]) > 40
    rec.fault[:] = bad
    rec.fresh[:] = (np.arange(rows) % 2) == 0
    rec.count = rows
    if events:
        for k, te in enumerate(np.arange(0.0, duration, 0.35)):
            rec.events.append(Event(float(te) + 2.5e-4, "phase", f"event {k}: \"quoted\" ünïcode", 1 + k % 5))
    return rec


def write_log(path, arm, rec, *, step: float = 1.0, metrics=None, **kw) -> McapLogger:
    n = round(step / rec.dt)
    with McapLogger(path, arm, **kw) as log:
        for s in range(0, rec.count, n):
            log.write_rows(rec, s, min(s + n, rec.count))
        log.finish(metrics)
    return log


class Tap(McapLogger):
    """A logger that also keeps every message it writes, to compare with what is read back."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.sent: dict[str, list[tuple[int, bytes]]] = {}

    def _add(self, topic, ns, text):
        self.sent.setdefault(topic, []).append((ns, text.encode()))
        super()._add(topic, ns, text)

    def _emit(self, out):
        for cid, ns, data in out:
            self.sent.setdefault(self._topic_of[cid], []).append((ns, data))
        super()._emit(out)


def _no_constants(name):
    raise ValueError(f"JSON constant {name} in a message")


@pytest.fixture(scope="module")
def arm():
    return PlanarArm.from_urdf(penducobot_urdf())


@pytest.fixture(scope="module")
def arm3():
    return PlanarArm.from_xml(planar_chain_urdf(3, link_lengths=[1.0, 0.8, 0.6]), source="chain3")


SCENARIO = {"name": "synthetic", "description": "no simulator", "operator": {"t_off": math.inf, "level": 10.0},
            "sensor": {"faults": [{"t_start": 1.2, "t_end": 1.3, "kind": "nan"}]}, "run": {"dt": DT}}
METRICS = {"peak_speed": 0.25, "tracking_rms_rad": [1e-3, 2e-3], "sway_settling_time_s": None,
           "collinearity_cruise_mean_deg": 0.5, "note": "text"}


@pytest.fixture(scope="module")
def logged(tmp_path_factory, arm):
    path = tmp_path_factory.mktemp("log") / "run.mcap"
    rec = synthetic_recording(arm)
    n = 1000
    with Tap(path, arm, scenario=SCENARIO, metadata={"seed": 7}) as tap:
        for s in range(0, rec.count, n):
            tap.write_rows(rec, s, min(s + n, rec.count))
        tap.finish(METRICS)
    return path, rec, tap


def test_every_topic_reads_back_as_written(logged):
    path, rec, tap = logged
    with open(path, "rb") as f:
        reader = make_reader(f)
        got: dict[str, list[tuple[int, bytes]]] = {}
        for _, ch, msg in reader.iter_messages(log_time_order=False):
            got.setdefault(ch.topic, []).append((msg.log_time, msg.data))
            assert msg.publish_time == msg.log_time
        counts = reader.get_summary().statistics.channel_message_counts
    assert set(got) == set(tap.sent) == {Topic.ROBOT_DESCRIPTION, Topic.SCENARIO, Topic.STATE, Topic.TF, Topic.ARROWS,
                                         Topic.EVENTS, Topic.METRICS}
    for topic in got:
        assert got[topic] == tap.sent[topic], topic
        assert tap.message_counts[topic] == len(got[topic])
    assert sum(counts.values()) == sum(len(v) for v in got.values())
    assert len(got[Topic.STATE]) == rec.count
    assert len(got[Topic.TF]) == len(got[Topic.ARROWS]) == 150  # 3 s at 50 Hz


def test_every_message_validates_and_has_no_nan(logged):
    path, _, _ = logged
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        validators = {}
        for sid, sc in summary.schemas.items():
            assert sc.encoding == "jsonschema"
            schema = json.loads(sc.data)
            jsonschema.Draft202012Validator.check_schema(schema)
            assert viewer_rule_violations(schema, sc.name) == []
            validators[sid] = jsonschema.Draft202012Validator(schema)
        n = 0
        for _, ch, msg in reader.iter_messages():
            assert ch.message_encoding == "json"
            value = json.loads(msg.data, parse_constant=_no_constants)
            errors = list(validators[ch.schema_id].iter_errors(value))
            assert not errors, (ch.topic, errors[0].message)
            n += 1
    assert n > 3000


def test_schemas_follow_the_viewer_rules():
    schemas = dict(SCHEMAS)
    schemas["comanip.Metrics"] = metrics_schema(METRICS)
    for name, schema in schemas.items():
        assert viewer_rule_violations(schema, name) == [], name
        jsonschema.Draft202012Validator.check_schema(schema)
    # the checker itself catches what viewers reject
    bad = {
        "type list": {"type": "object", "properties": {"x": {"type": ["number", "null"]}}},
        "ref": {"type": "object", "properties": {"x": {"$ref": "#/defs/x"}}},
        "nested": {"type": "object", "properties": {"m": {"type": "array", "items": {"type": "array",
                                                                                    "items": {"type": "number"}}}}},
        "untyped": {"type": "object", "properties": {"x": {"description": "?"}}},
        "oneOf": {"type": "object", "properties": {"x": {"type": "integer", "oneOf": [{"const": 0}]}}},
    }
    for what, schema in bad.items():
        assert viewer_rule_violations(schema), what


def test_state_matches_the_recording_and_the_nan_convention(logged, arm):
    path, rec, _ = logged
    log = read_log(path)
    st = log.state
    assert log.joint_names == arm.joint_names and log.active_names == arm.active_names
    for name in ("t", "q", "v", "q_ref", "v_ref", "u_ff", "tau_cmd", "tau", "force", "handle_pos", "handle_vel",
                 "ref_speed"):
        ref = getattr(rec, name)[: rec.count]
        np.testing.assert_allclose(st[name], ref, rtol=1e-9, atol=1e-12, err_msg=name)
    np.testing.assert_allclose(st["q_err"], rec.q - rec.q_ref, rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(st["v_err"], rec.v - rec.v_ref, rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(st["speed"], np.hypot(*rec.handle_vel.T), rtol=1e-9)
    np.testing.assert_allclose(st["force_norm"], np.hypot(*rec.force.T), rtol=1e-9)
    # the tangential component: along d(handle)/d(first joint), normalised
    for k in range(0, rec.count, 97):
        jac = arm.handle_jacobian(rec.q[k])[:, 0]
        assert st["force_tangential"][k] == pytest.approx(rec.force[k] @ jac / np.linalg.norm(jac), abs=1e-9)
    valid = np.isfinite(rec.force_meas).all(axis=1)
    assert (~valid).sum() == 100
    np.testing.assert_array_equal(st["force_valid"], valid)
    np.testing.assert_array_equal(st["force_meas"][~valid], 0.0)
    np.testing.assert_allclose(st["force_meas"][valid], rec.force_meas[valid], rtol=1e-9)
    np.testing.assert_array_equal(st["finite"], True)
    np.testing.assert_array_equal(st["phase"], rec.phase)
    np.testing.assert_array_equal(st["state"], rec.state)
    assert list(st["phase_name"][:3]) == ["STOP"] * 3 and set(st["phase_name"]) == {"STOP", "RISE", "CRUISE", "FALL"}
    for flag in ("saturated", "fault", "fresh"):
        np.testing.assert_array_equal(st[flag], getattr(rec, flag))


def test_events_scenario_metrics_and_metadata(logged, arm):
    path, rec, _ = logged
    log = read_log(path)
    evs = log.messages[Topic.EVENTS]
    assert [m["message"] for _, m in evs] == [e.message for e in rec.events]
    assert [m["level"] for _, m in evs] == [e.level for e in rec.events]
    for (ns, m), e in zip(evs, rec.events):  # times from the run's start; the message's own stamp is the log time
        assert ns == round(e.t * 1e9)
        assert log.start_ns + ns == m["timestamp"]["sec"] * 10**9 + m["timestamp"]["nsec"]
    sc = log.scenario
    assert sc["name"] == "synthetic" and sc["operator"]["t_off"] == "inf" and sc["sensor"]["faults"][0]["t_end"] == 1.3
    assert log.metrics == {"peak_speed": 0.25, "tracking_rms_rad": [1e-3, 2e-3], "collinearity_cruise_mean_deg": 0.5,
                           "note": "text"}
    assert log.robot_description == arm.urdf
    info = log.metadata["comanip"]
    assert json.loads(info["joint_names"]) == list(arm.joint_names) and info["seed"] == "7"
    assert log.status["status"] == "completed" and log.status["rows"] == str(rec.count)


def _chains(transforms):
    """world pose of every frame from one FrameTransforms message (4x4 matrices)."""
    parent = {}
    local = {}
    for tr in transforms:
        c = tr["child_frame_id"]
        assert c not in parent, f"{c} has two parents"
        parent[c] = tr["parent_frame_id"]
        q = tr["rotation"]
        m = np.eye(4)
        m[:3, :3] = pin.Quaternion(q["w"], q["x"], q["y"], q["z"]).toRotationMatrix()
        m[:3, 3] = [tr["translation"][k] for k in "xyz"]
        local[c] = m
    roots = {p for p in parent.values() if p not in parent}
    assert roots == {"world"}, roots

    def world(frame):
        return np.eye(4) if frame == "world" else world(parent[frame]) @ local[frame]

    return {c: world(c) for c in parent}


@pytest.mark.parametrize("which", ["penducobot", "chain3"])
def test_tf_reproduces_pinocchio_forward_kinematics(tmp_path, which, arm, arm3):
    a = arm if which == "penducobot" else arm3
    rec = synthetic_recording(a, duration=1.0, dt=2e-3, events=False)
    path = tmp_path / "tf.mcap"
    write_log(path, a, rec, tf_rate=80.0)
    log = read_log(path, topics=[Topic.TF])
    msgs = log.messages[Topic.TF]
    assert len(msgs) == 80 >= 50
    model = a.model
    data = model.createData()
    links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
    t_rows = rec.t[: rec.count]
    for ns, m in msgs:
        for tr in m["transforms"]:  # equal to the message's log time
            assert tr["timestamp"]["sec"] * 10**9 + tr["timestamp"]["nsec"] == log.start_ns + ns
        k = int(np.flatnonzero(np.rint(t_rows * 1e9).astype(np.int64) == ns)[0])
        poses = _chains(m["transforms"])
        assert set(poses) == set(links)
        pin.framesForwardKinematics(model, data, rec.q[k])
        for name in links:
            ref = data.oMf[model.getFrameId(name, pin.FrameType.BODY)].homogeneous
            np.testing.assert_allclose(poses[name], ref, atol=1e-9, rtol=0, err_msg=f"{name} at row {k}")


def test_arrows_point_along_force_and_velocity(logged, arm):
    path, rec, _ = logged
    log = read_log(path, topics=[Topic.ARROWS])
    t_rows = np.rint(rec.t[: rec.count] * 1e9).astype(np.int64)
    for ns, m in log.messages[Topic.ARROWS][::37]:
        k = int(np.searchsorted(t_rows, ns))
        ents = {e["id"]: e for e in m["entities"]}
        handle = arm.plane.origin + arm.plane.basis @ rec.handle_pos[k]
        arrows = {}
        for name, vec, scale in (("force", rec.force[k], 0.1), ("velocity", rec.handle_vel[k], 5.0)):
            e = ents[name]
            assert e["frame_id"] == "world"
            (arrow,) = e["arrows"]
            arrows[name] = arrow
            pose = arrow["pose"]
            rot = pin.Quaternion(*(pose["orientation"][c] for c in "wxyz")).toRotationMatrix()
            world = arm.plane.vector_to_world(vec)
            along = rot[:, 0] * (arrow["shaft_length"] + arrow["head_length"])
            np.testing.assert_allclose(along, world * scale, atol=1e-6)
            tail = np.array([pose["position"][c] for c in "xyz"])
            # the force pushes the handle (its head there), the velocity leaves it (its tail there)
            np.testing.assert_allclose(tail + along if name == "force" else tail, handle, atol=1e-6)
        # collinear arrows of equal length stay apart: the velocity's is at least twice as wide and see-through
        f, v = arrows["force"], arrows["velocity"]
        assert v["shaft_diameter"] >= 2 * f["shaft_diameter"] and v["head_diameter"] >= 2 * f["head_diameter"]
        assert v["color"]["a"] <= 0.6 and f["color"]["a"] == 1


def test_the_same_run_writes_the_same_bytes(tmp_path, arm):
    """Two logs of one recording at one start time are byte-identical (the writer compresses in one thread and
    stamps nothing of its own), and each logger's channels stay in its own file although both are open at once."""
    rec = synthetic_recording(arm, duration=1.5)
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    t0 = 1_750_000_000_123_456_789
    with McapLogger(a, arm, scenario=SCENARIO, start_time_ns=t0) as la, \
            McapLogger(b, arm, scenario=SCENARIO, start_time_ns=t0) as lb:
        for s in range(0, rec.count, 600):
            la.write_rows(rec, s, min(s + 600, rec.count))
            lb.write_rows(rec, s, min(s + 600, rec.count))
        la.finish(METRICS)
        lb.finish(METRICS)
    assert a.read_bytes() == b.read_bytes()
    with open(a, "rb") as f:
        stats = make_reader(f).get_summary().statistics
    assert stats.message_count == sum(la.message_counts.values())
    assert la.message_counts["/comanip/state"] == rec.count


def test_compiled_and_python_state_formatting_are_byte_identical(tmp_path, arm, monkeypatch):
    """The compiled formatter (std::to_chars) writes the state messages printf's %.10g would, byte for byte;
    the recording's numbers span many magnitudes, zeros, and the ±1e308 that stand for infinities."""
    from comanip.log import texts as texts_module

    if texts_module._native is None:
        pytest.skip("comanip was installed without its compiled part")
    rec = synthetic_recording(arm, duration=1.5)
    rng = np.random.default_rng(5)
    rec.q[:, 0] *= 10.0 ** rng.integers(-14, 14, rec.count)
    rec.v[::7, 1] = 0.0
    rec.tau[3, 0] = np.inf
    a, b = tmp_path / "compiled.mcap", tmp_path / "python.mcap"
    write_log(a, arm, rec, step=0.6, scenario=SCENARIO, metrics=METRICS, start_time_ns=0)
    monkeypatch.setattr(texts_module, "_native", None)
    write_log(b, arm, rec, step=0.6, scenario=SCENARIO, metrics=METRICS, start_time_ns=0)
    assert a.read_bytes() == b.read_bytes()


def test_non_finite_rows_are_flagged_and_written_as_numbers(tmp_path, arm):
    rec = synthetic_recording(arm, duration=0.5, events=False)
    rec.q[100:105, 1] = np.nan
    rec.tau[110, 0] = np.inf
    rec.v[120, 0] = -np.inf
    path = tmp_path / "nan.mcap"
    write_log(path, arm, rec, tf_rate=1000.0)
    with open(path, "rb") as f:
        for _, _, msg in make_reader(f).iter_messages():
            json.loads(msg.data, parse_constant=_no_constants)
    log = read_log(path)
    st = log.state
    assert not st["finite"][100:105].any() and not st["finite"][110] and not st["finite"][120]
    assert st["finite"].sum() == rec.count - 7
    np.testing.assert_array_equal(st["q"][100:105, 1], 0.0)
    assert st["tau"][110, 0] == 1e308 and st["v"][120, 0] == -1e308
    # no pose for a row without a configuration: /tf skips it
    assert len(log.messages[Topic.TF]) == rec.count - 5


def test_flushed_at_least_every_simulated_second_and_renamed_at_the_end(tmp_path, arm):
    rec = synthetic_recording(arm, duration=3.5)
    path = tmp_path / "run.mcap"
    log = McapLogger(path, arm)
    log.start()
    assert part_path(path).exists() and not path.exists()
    log.write_rows(rec, 0, 2500)  # one call spanning 2.5 s: flushed inside too
    size = part_path(path).stat().st_size
    log.write_rows(rec, 0, 2500)  # already written: nothing new
    assert part_path(path).stat().st_size == size
    log.write_rows(rec, 2500, rec.count)
    log.finish()
    assert path.exists() and not part_path(path).exists()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    spans = sorted((c.message_start_time, c.message_end_time) for c in summary.chunk_indexes)
    state_spans = [(a, b) for a, b in spans if b > 0]
    assert len(state_spans) >= 4
    assert all(b - a < 1e9 for a, b in state_spans)
    (state_id,) = [cid for cid, c in summary.channels.items() if c.topic == Topic.STATE]
    assert summary.statistics.channel_message_counts[state_id] == rec.count


def test_abort_on_exception_keeps_complete_rows(tmp_path, arm):
    rec = synthetic_recording(arm, duration=2.0)
    path = tmp_path / "abort.mcap"
    with pytest.raises(RuntimeError, match="boom"), McapLogger(path, arm) as log:
        log.write_rows(rec, 0, 1000)
        rec.count = 1500  # rows 1000..1499 filled but not handed over yet
        raise RuntimeError("boom")
    data = read_log(path)
    assert len(data.state["t"]) == 1500
    assert data.status["status"] == "aborted" and "boom" in data.status["reason"]
    assert data.events[-1]["name"] == "log_aborted" and data.events[-1]["level"] == 3
    with pytest.raises(LogError, match="not open"):
        log.write_rows(rec, 0, 10)


def test_arm_without_urdf_says_so(tmp_path, arm, caplog):
    bare = PlanarArm(arm.model.copy(), passive="phi")
    assert bare.urdf is None
    rec = synthetic_recording(bare, duration=0.2, events=False)
    path = tmp_path / "bare.mcap"
    write_log(path, bare, rec)
    log = read_log(path)
    assert Topic.ROBOT_DESCRIPTION not in log.messages
    assert log.events[0]["name"] == "no_urdf" and "URDF" in log.events[0]["message"]
    assert "no URDF text" in caplog.text
    assert len(log.messages[Topic.TF]) == 10  # 0.2 s at 50 Hz


def test_errors_name_the_problem(tmp_path, arm):
    with pytest.raises(LogError, match="does not exist"):
        McapLogger(tmp_path / "missing" / "run.mcap", arm).start()
    with pytest.raises(ValueError, match="tf_rate"):
        McapLogger(tmp_path / "x.mcap", arm, tf_rate=0.0)
    log = McapLogger(tmp_path / "y.mcap", arm)
    with pytest.raises(LogError, match="start"):
        log.write_rows(synthetic_recording(arm, 0.01, events=False), 0, 5)
    log.start()
    with pytest.raises(LogError, match="already started"):
        log.start()
    log.finish()
    assert log.finish() == tmp_path / "y.mcap"  # a second finish does nothing
    with pytest.raises(LogError, match="not a finished MCAP"):
        (tmp_path / "junk.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 64)
        read_log(tmp_path / "junk.mcap")


def test_state_fields_are_documented_once():
    names = [f[0] for f in STATE_FIELDS]
    assert len(names) == len(set(names))
    assert set(SCHEMAS["comanip.State"]["properties"]) == set(names)


def test_a_reused_block_writes_the_file_the_whole_recording_writes(tmp_path, arm):
    """The simulator's streaming: rows and events go through one block that is recycled after each write
    (its rows counted from first_row, its events from first_event); the file is the same, byte for byte."""
    rec = synthetic_recording(arm, duration=2.5)
    t0 = 1_750_000_000_123_456_789
    whole = tmp_path / "whole.mcap"
    write_log(whole, arm, rec, step=0.7, scenario=SCENARIO, metrics=METRICS, start_time_ns=t0)
    block = Recording(rec.dt, 700, rec.joint_names, rec.active_names)
    streamed = tmp_path / "block.mcap"
    with McapLogger(streamed, arm, scenario=SCENARIO, start_time_ns=t0) as log:
        for s in range(0, rec.count, 700):
            e = min(s + 700, rec.count)
            assert block.first_row == s and block.count == 0
            for name in Recording.ARRAYS:
                if name != "t":
                    getattr(block, name)[: e - s] = getattr(rec, name)[s:e]
            block.count = e - s
            block.fill_time(0, block.count)
            np.testing.assert_array_equal(block.t[: block.count], rec.t[s:e])  # k·dt, k counted in the run
            block.events.extend(ev for ev in rec.events if s * rec.dt <= ev.t < e * rec.dt)
            log.write_rows(block, 0, block.count)
            log.write_rows(block, 0, block.count)  # already written: nothing new
            block.recycle()
        log.finish(METRICS)
    assert block.first_event == len(rec.events) > 5
    assert streamed.read_bytes() == whole.read_bytes()
