"""The closed loop end to end: the paper's scenario, the weighting trade-off, the virtual operator."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from comanip.cli import main
from comanip.scenario import load_scenario, paper_scenario_path
from comanip.sim.simulate import simulate

Q1 = [1.0, 1e-11, 1e-8, 1e-1]
Q2 = [1e4, 1e-6, 1e-3, 1e-3]
SETTLE = 0.2  # [s] stated settling time of the tracking loop after the reference stops


@pytest.fixture(scope="module")
def paper():
    return load_scenario(paper_scenario_path())


@pytest.fixture(scope="module")
def paper_run(paper):
    return simulate(paper, progress=False)


def motion_windows(t, f, on_pos, off_pos, on_neg, off_neg):
    """Intervals [start, release) of the force requests, from the thresholds and their hysteresis alone."""
    windows, start, sense = [], None, 0
    for ti, fi in zip(t, f):
        if sense == 0 and fi >= on_pos:
            start, sense = ti, 1
        elif sense == 0 and fi <= on_neg:
            start, sense = ti, -1
        elif (sense == 1 and fi < off_pos) or (sense == -1 and fi > off_neg):
            windows.append((start, ti, sense))
            sense = 0
    if sense:
        windows.append((start, math.inf, sense))
    return windows


def test_paper_scenario_moves_only_between_force_events(paper, paper_run):
    res = paper_run
    assert res.status == "completed"
    rec, c = res.recording, paper.controller
    arm = res.arm
    # the operator's signed force along the arm's tangent
    th = rec.q[:, 0]
    f = rec.force[:, 0] * -np.sin(th) + rec.force[:, 1] * np.cos(th)
    h = c.hysteresis  # set by the paper example (0 N: the paper's plain comparator)
    wins = motion_windows(rec.t, f, c.threshold_pos, c.threshold_pos - h, c.threshold_neg, c.threshold_neg + h)
    assert [w[2] for w in wins] == [1, -1, 1, -1]  # two periods of the sine: push, pull, push, pull
    dtheta = np.abs(rec.v[:, 0])
    allowed = np.zeros(len(rec.t), dtype=bool)
    ref_allowed = np.zeros(len(rec.t), dtype=bool)
    for start, release, sense in wins:
        allowed |= (rec.t >= start) & (rec.t < release + c.eps_f + SETTLE)
        ref_allowed |= (rec.t >= start) & (rec.t <= release + c.eps_f + 1.5 * paper.run.dt)
        moving = (rec.t > start + c.eps_r) & (rec.t < release)
        # in cruise the handle moves at V0 in the force's sense
        assert np.allclose(np.sign(rec.v[moving, 0]), sense)
    assert np.all(rec.ref_speed[~ref_allowed] == 0.0)  # the reference stands still between events
    still = dtheta[~allowed] * 5.0  # handle speed [m/s] = L |θ̇|
    assert still.max() < 1e-4, still.max()  # the arm is still (< 0.1 mm/s) ε_f + 0.2 s after release
    assert res.metrics.peak_speed <= c.v0 * 1.01
    assert arm.n == 2


def test_paper_metrics_are_reported(paper_run):
    m = paper_run.metrics
    assert m.collinearity_cruise_max_deg < 1e-6  # the force is across the arm: exactly along the motion
    assert max(m.tracking_max_rad) < 1e-5  # nominal model: the feedforward alone nearly tracks
    assert m.peak_speed == pytest.approx(0.2, rel=1e-3)
    assert m.saturation_time_s == 0.0
    assert m.operator_work > 0


def test_q2_tracks_theta_better_and_phi_worse_under_mismatch(paper):
    """Paper §4.5: (Q2, R2) favours θ at φ's expense; shown with a heavier load and an initial φ error."""
    rms = {}
    for label, Q in (("Q1", Q1), ("Q2", Q2)):
        s = paper.with_values({
            "controller.Q": Q, "plant.mass_scale": {"load": 1.5}, "plant.initial_error": [0.0, "5deg"],
            "run.duration": 8.0,
        })
        res = simulate(s, progress=False)
        assert res.status == "completed", res.error
        rms[label] = res.metrics.tracking_rms_rad
    assert rms["Q2"][0] < rms["Q1"][0]  # θ
    assert rms["Q2"][1] > rms["Q1"][1]  # φ


def test_virtual_operator_brings_the_load_to_its_goal(paper):
    s = paper.with_values({
        "operator.kind": "goal", "operator.goal_active": ["-35deg"], "operator.t_start": 0.5,
        "run.duration": 12.0,
    })
    res = simulate(s, progress=False)
    assert res.status == "completed"
    arm, rec, m = res.arm, res.recording, res.metrics
    goal = arm.handle_position(arm.configuration([math.radians(-35.0)], 0.0))
    assert np.linalg.norm(rec.handle_pos[-1] - goal) < s.operator.release_distance
    assert np.all(rec.force[-1000:] == 0.0)  # the operator has let go
    assert math.isfinite(m.sway_residual_deg) and m.sway_residual_deg < m.settle_tolerance_deg
    assert math.isfinite(m.sway_settling_time_s)
    # the load really swung during the transfer, and settled
    assert m.sway_max_deg > m.settle_tolerance_deg


def test_linear_plant_runs_the_paper_scenario(paper):
    res = simulate(paper.with_values({"plant.model": "linear", "run.duration": 6.0}), progress=False)
    assert res.status == "completed"
    # linear and nonlinear plants differ by the model's nonlinearity only: small but nonzero errors
    assert 1e-6 < max(res.metrics.tracking_max_rad) < 1e-2


def test_sensor_fault_stops_smoothly(paper):
    s = paper.with_values({"sensor.faults": [{"t_start": 2.0, "t_end": 2.5, "kind": "nan"}], "run.duration": 4.0})
    res = simulate(s, progress=False)
    rec = res.recording
    assert res.status == "completed"
    assert rec.fault[(rec.t > 2.0) & (rec.t < 2.5)].any()
    after = rec.t > 2.0 + s.controller.eps_f + 0.01
    assert np.all(rec.ref_speed[after] == 0.0)  # stopped and stays stopped
    acc = np.diff(rec.v_ref[:, 0]) / s.run.dt
    assert np.max(np.abs(acc)) < 1.875 * (s.controller.v0 / 5.0) / s.controller.eps_f * 1.01  # never jumps


def test_divergence_is_a_status_not_a_crash(paper):
    s = paper.with_values({"plant.max_velocity": 0.01, "run.duration": 3.0})
    res = simulate(s, progress=False)
    assert res.status == "diverged" and "turns at" in res.error
    assert 0 < res.recording.count < 3000


def test_cli_simulate_prints_metrics_and_writes_json(tmp_path, capsys):
    out = tmp_path / "metrics.json"
    assert main(["simulate", "--duration", "1.5", "--json", str(out), "-q"]) == 0
    text = capsys.readouterr().out
    assert "penducobot-paper: completed" in text and "collinearity in cruise" in text
    data = json.loads(out.read_text())
    assert data["status"] == "completed" and data["metrics"]["duration_s"] == pytest.approx(1.5)


def test_cli_simulate_bad_scenario_names_the_field(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text("[controller]\neps_r = -1\n")
    assert main(["simulate", str(p)]) == 2
    assert "controller.eps_r" in capsys.readouterr().err


# --------------------------------------------------------------------------- the controller's backends
def _native_backend_built() -> bool:
    import importlib.util

    from comanip.compiled import NATIVE_AVAILABLE

    return NATIVE_AVAILABLE and importlib.util.find_spec("comanip.control.native_backend") is not None


@pytest.mark.parametrize("robot", ["paper", "crane_3dof"])
def test_python_and_native_backends_agree_on_every_state_sample(paper, robot):
    """The compiled controller against the specification, the python backend: the same run to 1e-9 rad."""
    if not _native_backend_built():
        pytest.skip("the native controller backend is not built here")
    import warnings

    from comanip.data import shipped_urdf
    from comanip.exceptions import ComanipWarning
    from comanip.scenario.defaults import default_scenario

    scenario = paper if robot == "paper" else default_scenario(str(shipped_urdf(robot)), duration=6.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        runs = {b: simulate(scenario, progress=False, duration=6.0, backend=b).recording for b in ("python", "native")}
    py, nat = runs["python"], runs["native"]
    assert np.ptp(py.q_ref, axis=0).max() > 1e-2  # the arm moved
    np.testing.assert_allclose(nat.q, py.q, rtol=0, atol=1e-9)
    np.testing.assert_allclose(nat.v, py.v, rtol=0, atol=1e-7)
    np.testing.assert_array_equal(nat.phase, py.phase)


def test_backend_key_and_option(paper, tmp_path, capsys, monkeypatch):
    from comanip.scenario import ScenarioError

    assert paper.controller.backend is None  # unset: auto
    assert paper.with_values({"controller.backend": "python"}).controller.backend == "python"
    with pytest.raises(ScenarioError, match=r"controller\.backend.*'auto', 'python', 'native'"):
        paper.with_values({"controller.backend": "fast"})
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "--backend", "python", "--duration", "0.05", "-q"]) == 0
    if not _native_backend_built():  # refused at once, with the fix
        assert main(["simulate", "--backend", "native", "--duration", "0.05", "-q"]) == 2
        assert "--backend python" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["simulate", "--backend", "fast"])
