"""Scenario files: every invalid field is refused with an error that names it."""

from __future__ import annotations

import math

import pytest

from comanip.scenario import ScenarioError, load_scenario, paper_scenario_path, parse_scenario


def test_paper_scenario_holds_the_papers_values():
    s = load_scenario(paper_scenario_path())
    c = s.controller
    assert (c.eps_r, c.eps_f, c.threshold_pos, c.threshold_neg) == (0.6, 0.3, 4.475, -4.45)
    assert c.Q == (1.0, 1e-11, 1e-8, 1e-1) and c.R == (1e-9,)
    assert s.robot.q_active == (pytest.approx(math.radians(-45.0)),) and s.robot.q_passive == "hanging"
    assert c.v0 <= c.v_max == 0.25


BAD = [
    ({"controler": {}}, "controler", "unknown section"),
    ({"controller": {"eps_rr": 1.0}}, "controller.eps_rr", "accepts: .*eps_r"),
    ({"controller": {"eps_r": 0.0}}, "controller.eps_r", "> 0"),
    ({"controller": {"eps_f": "fast"}}, "controller.eps_f", "a number"),
    ({"controller": {"v0": 0.3}}, "controller.v0", "v_max = 0.25"),
    ({"controller": {"threshold_neg": 2.0}}, "controller.threshold_pos", "threshold_neg < 0"),
    ({"controller": {"Q": [1, "x", 1, 1]}}, r"controller.Q\[1\]", "a number"),
    ({"controller": {"discrete": 1}}, "controller.discrete", "true or false"),
    ({"controller": {"schedule_points": 2.5}}, "controller.schedule_points", "an integer"),
    ({"robot": {"q_active": ["-45dg"]}}, r"robot.q_active\[0\]", "an angle"),
    ({"robot": {"q_passive": "down"}}, "robot.q_passive", "'hanging' or an angle"),
    ({"robot": {"lock": "wrist"}}, "robot.lock", "a list"),
    ({"plant": {"model": "lin"}}, "plant.model", "'nonlinear', 'linear'"),
    ({"plant": {"mass_scale": {"load": "big"}}}, "plant.mass_scale.load", "a number"),
    ({"plant": {"substeps": 0}}, "plant.substeps", "> 0"),
    ({"sensor": {"dropout": 1.5}}, "sensor.dropout", r"\[0, 1\)"),
    ({"sensor": {"noise": -1.0}}, "sensor.noise", "≥ 0"),
    ({"sensor": {"faults": [{"start": 1}]}}, r"sensor.faults\[0\]", "t_start, t_end"),
    ({"sensor": {"faults": [{"t_start": 1, "t_end": 2, "kind": "x"}]}}, r"sensor.faults\[0\].kind", "'nan'"),
    ({"sensor": {"faults": [{"t_start": 2, "t_end": 1}]}}, r"sensor.faults\[0\].t_end", "after t_start"),
    ({"operator": {"kind": "push"}}, "operator.kind", "'sine', 'step'"),
    ({"operator": {"direction": "up"}}, "operator.direction", "'tangent'"),
    ({"operator": {"period": -1.0}}, "operator.period", "> 0"),
    ({"operator": {"kind": "csv"}}, "operator.path", "CSV file"),
    ({"operator": {"kind": "goal"}}, "operator.goal", "exactly one of"),
    ({"operator": {"kind": "goal", "goal": [1.0]}}, "operator.goal", "two in-plane"),
    ({"run": {"dt": 0.0}}, "run.dt", "> 0"),
    ({"run": {"duration": 0.001, "dt": 0.01}}, "run.dt", "smaller than run.duration"),
    ({"output": {"mcap": 3}}, "output.mcap", "a string"),
    ({"name": 3}, "name", "a string"),
]


@pytest.mark.parametrize(("data", "key", "hint"), BAD, ids=[b[1] for b in BAD])
def test_invalid_field_is_named(data, key, hint):
    with pytest.raises(ScenarioError, match=rf"invalid {key}(?!\w).*{hint}") as info:
        parse_scenario(data, source="test.toml")
    assert info.value.key.startswith(key.replace("\\", "").split("[")[0])
    assert "(in test.toml)" in str(info.value)


def test_toml_syntax_error_is_reported(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[run\nduration = 1\n")
    with pytest.raises(ScenarioError, match="valid TOML"):
        load_scenario(p)


def test_missing_file():
    with pytest.raises(Exception, match="scenario file not found"):
        load_scenario("nope.toml")


def test_with_values_overrides_and_validates():
    s = load_scenario(paper_scenario_path())
    s2 = s.with_values({"run.duration": 5.0, "controller.Q": [1e4, 1e-6, 1e-3, 1e-3]})
    assert s2.run.duration == 5.0 and s2.controller.Q[0] == 1e4 and s2.controller.eps_r == 0.6
    with pytest.raises(ScenarioError, match=r"run\.duration"):
        s.with_values({"run.duration": -1.0})
    with pytest.raises(ScenarioError, match=r"section\.name"):
        s.with_values({"duration": 1.0})


def test_round_trip_through_dict():
    s = load_scenario(paper_scenario_path())
    assert parse_scenario(s.to_dict(), base_dir=s.base_dir) == s
