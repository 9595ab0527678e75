"""The simulator's compiled loop (comanip/native/simulate.cpp) against its specification,
comanip.sim.simulate.PeriodLoop.

Two comparisons per case:
- the loop alone: the compiled loop against the Python loop driving the same native controller and compiled
  plant, every recorded array to 1e-12 and the same events (the operators, the sensor and the bookkeeping are
  the same arithmetic; only ``hypot`` may differ in the last bit);
- the acceptance: ``simulate(..., backend="python")`` (the Python controller, the specification) against
  ``backend="native"``, every state sample to 1e-9 rad.
Cases: every operator kind and direction, the virtual operator, a non-ideal sensor (noise, bias, cutoff,
dropout, latency, NaN and dropout faults), a divergence and an interruption.
"""

from __future__ import annotations

import math
import os
import signal

import numpy as np
import pytest

from comanip.compiled import NATIVE_AVAILABLE
from comanip.scenario import load_scenario, paper_scenario_path
from comanip.sim import native as sim_native
from comanip.sim.recording import Recording
from comanip.sim.simulate import simulate

pytestmark = pytest.mark.skipif(not NATIVE_AVAILABLE, reason="comanip was installed without its compiled module")

NOISY_SENSOR = {
    "sensor.noise": 0.3, "sensor.bias": [0.2, -0.1], "sensor.cutoff": 30.0, "sensor.dropout": 0.05,
    "sensor.latency": 0.004, "sensor.seed": 7,
    "sensor.faults": [{"t_start": 1.5, "t_end": 1.6, "kind": "dropout"}, {"t_start": 2.5, "t_end": 2.6, "kind": "nan"}],
}

CASES = {
    "sine-tangent": {},
    "step-fixed": {"operator.kind": "step", "operator.level": 8.0, "operator.t_on": 0.5, "operator.t_off": 2.0,
                   "operator.direction": "fixed", "operator.direction_angle": 0.3},
    "ramp-rotating": {"operator.kind": "ramp", "operator.level": -9.0, "operator.t_start": 0.2,
                      "operator.rise": 0.5, "operator.t_end": 2.5, "operator.direction": "rotating",
                      "operator.direction_angle": 1.0, "operator.direction_rate": 0.4},
    "table": {"operator.kind": "table", "operator.times": [0.0, 0.5, 1.5, 2.0, 3.0],
              "operator.values": [0.0, 7.0, 7.0, -8.0, 0.0]},
    "goal": {"operator.kind": "goal", "operator.goal_active": ["-35deg"], "operator.t_start": 0.3},
    "noisy-sensor": NOISY_SENSOR,
}


@pytest.fixture(scope="module")
def paper():
    return load_scenario(paper_scenario_path())


def _csv(tmp_path, planar: bool) -> str:
    t = np.arange(0.0, 3.0, 0.01)
    f = 9.0 * np.sin(2 * np.pi * t / 2.0)
    path = tmp_path / ("planar.csv" if planar else "magnitude.csv")
    if planar:
        rows = ["time,fx,fy"] + [f"{a:.3f},{-0.7 * b:.6f},{0.7 * b:.6f}" for a, b in zip(t, f)]
    else:
        rows = ["time,f"] + [f"{a:.3f},{b:.6f}" for a, b in zip(t, f)]
    path.write_text("\n".join(rows) + "\n")
    return str(path)


def _python_loop(monkeypatch) -> None:
    """Make simulate() take the Python loop whatever the backend (the specification, same components)."""
    monkeypatch.setattr(sim_native.NativeLoop, "supports", staticmethod(lambda *args: False))


def _assert_same_rows(a: Recording, b: Recording, atol: float, rtol: float = 1e-13) -> None:
    """The same rows to round-off: within ``atol`` plus ``rtol`` of the value (the loops' operators and sensors
    are two implementations of the same arithmetic, whose last-bit differences the closed loop carries into
    torques of hundreds of N m: a few ulps there)."""
    assert a.count == b.count
    for name in Recording.ARRAYS:
        x, y = getattr(a, name), getattr(b, name)
        if x.dtype.kind == "f":
            np.testing.assert_allclose(x, y, rtol=rtol, atol=atol, err_msg=name)
        else:
            np.testing.assert_array_equal(x, y, err_msg=name)
    assert [(e.t, e.name, e.message, e.level) for e in a.events] == [(e.t, e.name, e.message, e.level)
                                                                     for e in b.events]


def _run(scenario, backend, duration=3.0, **kwargs):
    return simulate(scenario, progress=False, duration=duration, backend=backend, **kwargs)


def _scenario(paper, tmp_path, case):
    if case.startswith("csv"):
        values = {"operator.kind": "csv", "operator.path": _csv(tmp_path, planar=case == "csv-planar")}
        if case == "csv-magnitude":
            values.update({"operator.direction": "fixed", "operator.direction_angle": 2.0})
        return paper.with_values(values)
    return paper.with_values(CASES[case]) if CASES[case] else paper


ALL = [*sorted(CASES), "csv-planar", "csv-magnitude"]


@pytest.mark.parametrize("case", ALL)
def test_compiled_loop_is_the_python_loop(paper, tmp_path, monkeypatch, case):
    scenario = _scenario(paper, tmp_path, case)
    compiled = _run(scenario, "native")
    assert compiled.status == "completed", compiled.error
    assert np.ptp(compiled.recording.force, axis=0).max() > 1.0  # the operator pushed
    _python_loop(monkeypatch)
    spec = _run(scenario, "native")
    _assert_same_rows(compiled.recording, spec.recording, atol=1e-12)


@pytest.mark.parametrize("case", ALL)
def test_python_and_native_backends_agree_on_every_state_sample(paper, tmp_path, case):
    scenario = _scenario(paper, tmp_path, case)
    py, nat = (_run(scenario, b).recording for b in ("python", "native"))
    np.testing.assert_allclose(nat.q, py.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(nat.v, py.v, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(nat.phase, py.phase)
    np.testing.assert_array_equal(nat.fresh, py.fresh)


def test_noisy_sensor_does_what_it_is_told(paper):
    """Independent of the loops: the measured force is the true one plus bias and noise (low-passed), NaN in
    the NaN fault, held (not fresh) in the dropout fault, and late by the latency."""
    rec = _run(paper.with_values(NOISY_SENSOR), "native").recording
    t, meas, true = rec.t, rec.force_meas, rec.force
    nan_fault = (t >= 2.5) & (t < 2.6)
    assert np.all(np.isnan(meas[nan_fault])) and not np.any(np.isnan(meas[~nan_fault]))
    assert not np.any(rec.fresh[(t >= 1.5) & (t < 1.6)])
    lost = ~rec.fresh & ~nan_fault & ~((t >= 1.5) & (t < 1.6))
    assert 0.02 < lost.mean() < 0.08  # 5 % dropouts
    ok = ~nan_fault & (t > 0.1)
    lag = 4  # 4 ms at 1 kHz
    err = meas[ok][lag:] - true[ok][:-lag] - np.array([0.2, -0.1])
    assert abs(err.mean()) < 0.05 and 0.02 < err.std() < 0.3  # the noise, low-passed at 30 Hz


def test_divergence_is_the_same_on_both_loops(paper, monkeypatch):
    scenario = paper.with_values({"plant.max_velocity": 0.01})
    compiled = _run(scenario, "native")
    assert compiled.status == "diverged" and "turns at" in compiled.error
    _python_loop(monkeypatch)
    spec = _run(scenario, "native")
    assert (spec.status, spec.error, spec.rows) == (compiled.status, compiled.error, compiled.rows)
    _assert_same_rows(compiled.recording, spec.recording, atol=1e-12)
    py = _run(scenario, "python")
    assert (py.status, py.rows) == (compiled.status, compiled.rows)
    np.testing.assert_allclose(py.recording.q, compiled.recording.q, rtol=0, atol=1e-9)


def test_interruption_and_on_row_on_both_loops(paper, monkeypatch):
    """A SIGINT sent from the rows' callback at row 1234 stops both loops there, with the same rows."""
    results = {}
    for which in ("compiled", "python loop", "python backend"):
        seen = []

        def on_row(k, seen=seen):
            seen.append(k)
            if k == 1234:
                os.kill(os.getpid(), signal.SIGINT)

        if which == "python loop":
            _python_loop(monkeypatch)
        backend = "python" if which == "python backend" else "native"
        res = _run(paper, backend, on_row=on_row)
        assert res.status == "interrupted" and res.stop_signal == signal.SIGINT
        assert seen == list(range(1235)) and res.rows == 1235
        results[which] = res
    a, b, c = (results[w] for w in ("compiled", "python loop", "python backend"))
    assert a.error == b.error == c.error == "stopped by SIGINT at t = 1.235 s"
    _assert_same_rows(a.recording, b.recording, atol=1e-12)
    np.testing.assert_allclose(c.recording.q, a.recording.q, rtol=0, atol=1e-9)


def test_a_full_event_buffer_only_splits_the_block(paper, monkeypatch):
    scenario = paper.with_values(CASES["table"])
    whole = _run(scenario, "native")
    monkeypatch.setattr(sim_native.NativeLoop, "event_capacity", 8)  # one period's events
    split = _run(scenario, "native")
    assert len(whole.recording.events) > 8
    _assert_same_rows(whole.recording, split.recording, atol=0.0)


def test_streamed_run_is_the_kept_one(paper):
    """Blocks recycled (keep_recording=False) give the metrics of the whole recording."""
    scenario = paper.with_values({"run.flush_every": 0.25})
    kept = _run(scenario, "native")
    streamed = _run(scenario, "native", keep_recording=False)
    assert streamed.recording is None and streamed.rows == kept.rows
    assert math.isclose(streamed.metrics.operator_work, kept.metrics.operator_work, rel_tol=1e-12)
