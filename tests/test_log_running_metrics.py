"""Live metrics during a replay: ``/comanip/metrics`` carries running figures at 2 Hz of simulated time, each
equal to the same figure computed afresh over the rows up to it, and the run's full metrics last; one schema
declares both (issue 12 item 8)."""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from comanip.data import penducobot_urdf
from comanip.log import Topic, read_log, summarize_log
from comanip.model import PlanarArm
from comanip.sim.metrics import compute_metrics

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_log_writer import synthetic_recording, write_log


@pytest.fixture(scope="module")
def arm():
    return PlanarArm.from_urdf(penducobot_urdf())


@pytest.fixture(scope="module")
def logged(tmp_path_factory, arm):
    rec = synthetic_recording(arm, duration=3.0)
    rec.q[700:705, 1] = np.nan  # rows without a configuration: left out of the running figures
    final = compute_metrics(
        arm, t=rec.t, q=np.nan_to_num(rec.q), v=rec.v, q_ref=rec.q_ref, torque=rec.tau, saturated=rec.saturated,
        force=rec.force, handle_velocity=rec.handle_vel, phase=rec.phase, state=rec.state, v0=0.2,
    ).to_dict()
    path = tmp_path_factory.mktemp("metrics") / "run.mcap"
    write_log(path, arm, rec, step=0.7, metrics=final)  # writes that do not fall on the 0.5 s slots
    return path, rec, final


def _reference(rec, k: int) -> dict:
    """The running figures over rows [0, k], from the whole arrays (rows with a NaN left out)."""
    rows = slice(0, k + 1)
    ok = np.isfinite(rec.q[rows]).all(axis=1)
    err = (rec.q - rec.q_ref)[rows][ok]
    hv, f = rec.handle_vel[rows][ok], rec.force[rows][ok]
    t = rec.t[k]
    return {
        "t": t, "duration_s": t + rec.dt,
        "tracking_rms_rad": np.sqrt(np.mean(err**2, axis=0)), "tracking_max_rad": np.max(np.abs(err), axis=0),
        "peak_speed": np.max(np.hypot(hv[:, 0], hv[:, 1])), "peak_torque": np.max(np.abs(rec.tau[rows][ok]), axis=0),
        "saturation_time_s": np.count_nonzero(rec.saturated[rows]) * rec.dt,
        "operator_work": np.sum(np.einsum("ij,ij->i", f, hv)) * rec.dt,
        "events": sum(e.t < t for e in rec.events),
    }


def test_running_metrics_at_2_hz_match_a_fresh_computation(logged):
    path, rec, _ = logged
    log = read_log(path)
    running = log.running_metrics
    times = [ns for ns, _ in running]
    assert times == [round(x * 1e9) for x in np.arange(0.0, 3.0, 0.5)]  # 2 Hz of simulated time
    for ns, m in running:
        k = int(np.flatnonzero(np.rint(rec.t * 1e9) == ns)[0])
        ref = _reference(rec, k)
        assert m["running"] is True and set(m) == {"running", *ref}
        for key, value in ref.items():
            np.testing.assert_allclose(m[key], value, rtol=1e-12, atol=1e-15, err_msg=f"{key} at t = {ns * 1e-9}")
    assert running[-1][1]["events"] > running[1][1]["events"] > 0


def test_the_final_metrics_come_last_and_readers_tell_them_apart(logged):
    path, _, final = logged
    log = read_log(path)
    msgs = log.messages[Topic.METRICS]
    assert "running" not in msgs[-1][1] and all(m.get("running") is True for _, m in msgs[:-1])
    assert msgs[-1][0] >= msgs[-2][0]
    expected = {k: v for k, v in final.items() if v is not None}
    assert log.metrics == expected  # JSON keeps every double exactly
    s = summarize_log(path)
    assert s.metrics == log.metrics and s.running_metrics == len(msgs) - 1


def test_one_schema_declares_the_running_and_the_final_metrics(logged):
    path, _, _ = logged
    with open(path, "rb") as f:
        reader = make_reader(f)
        (channel,) = [c for c in reader.get_summary().channels.values() if c.topic == Topic.METRICS]
        schema = json.loads(reader.get_summary().schemas[channel.schema_id].data)
        msgs = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=[Topic.METRICS])]
    strict = copy.deepcopy(schema)
    strict["additionalProperties"] = False  # every field written is declared, with its type
    validator = jsonschema.Draft202012Validator(strict)
    for m in msgs:
        errors = list(validator.iter_errors(m))
        assert not errors, errors[0].message


def test_an_aborted_run_has_running_metrics_but_no_final_ones(tmp_path, arm):
    from comanip.log import McapLogger

    rec = synthetic_recording(arm, duration=1.2, events=False)
    path = tmp_path / "aborted.mcap"
    with pytest.raises(RuntimeError), McapLogger(path, arm) as log:
        log.write_rows(rec, 0, rec.count)
        raise RuntimeError("stop")
    data = read_log(path)
    assert data.metrics is None and len(data.running_metrics) == 3
    assert summarize_log(path).metrics is None
