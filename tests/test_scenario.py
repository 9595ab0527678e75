"""Scenario files: every invalid field is refused with an error that names it."""

from __future__ import annotations

import math
import warnings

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
    ({"controller": {"threshold_neg": 2.0}}, "controller.threshold_neg", "< 0 N"),
    ({"controller": {"Q": [1, "x", 1, 1]}}, r"controller.Q\[1\]", "a number"),
    ({"controller": {"discrete": 1}}, "controller.discrete", "true or false"),
    ({"controller": {"schedule_points": 2.5}}, "controller.schedule_points", "an integer"),
    ({"robot": {"q_active": ["-45dg"]}}, r"robot.q_active\[0\]", "an angle"),
    ({"robot": {"q_passive": "down"}}, "robot.q_passive", "'hanging' or an angle"),
    ({"robot": {"lock": "wrist"}}, "robot.lock", "a list"),
    ({"plant": {"model": "lin"}}, "plant.model", "'nonlinear', 'linear'"),
    ({"plant": {"mass_scale": {"load": "big"}}}, "plant.mass_scale.load", "a number"),
    ({"plant": {"substeps": 0}}, "plant.substeps", "≥ 1 and ≤ 1000"),
    ({"controller": {"R": [0.0]}}, r"controller.R\[0\]", "≥ 1e-15"),
    ({"controller": {"Q": [1.0, -1.0, 0.0, 0.0]}}, r"controller.Q\[1\]", "≥ 0"),
    ({"sensor": {"dropout": 1.5}}, "sensor.dropout", r"≥ 0 and < 1 \(a probability\)"),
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
    ({"run": {"dt": 0.0}}, "run.dt", "≥ 1e-5 and ≤ 0.1 s"),
    ({"run": {"duration": 0.001, "dt": 0.01}}, "run.duration", "at least one control period, run.dt = 0.01 s"),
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


# --------------------------------------------------------------------------- #
# the scenario against its robot: per-joint lengths, the start within the URDF limits                      #
# --------------------------------------------------------------------------- #
# the penducobot's URDF: theta (active) in [-90°, 90°], phi (passive) in [-180°, 180°]
FITS_BAD = [
    ({"controller": {"R": [1e-9, 1.0]}}, "controller.R", r"needs 1 value, one per active joint \['theta'\]"),
    ({"controller": {"Q": [1.0, 1.0, 1.0]}}, "controller.Q", r"needs 4 values, one per state"),
    ({"robot": {"q_active": [0.1, 0.2]}}, "robot.q_active", "needs 1 value"),
    ({"robot": {"q_active": ["100deg"]}}, r"robot.q_active\[0\]",
     r"100° is outside the URDF limits of joint 'theta', \[-90°, 90°\] = \[-1.5708, 1.5708\] rad"),
    ({"robot": {"q_active": [-1.6]}}, r"robot.q_active\[0\]", r"outside the URDF limits of joint 'theta'"),
    ({"robot": {"q_passive": "190deg"}}, "robot.q_passive",
     r"outside the URDF limits of joint 'phi', \[-180°, 180°\]"),
    ({"plant": {"initial_error": [0.1]}}, "plant.initial_error", r"needs 2 values, one per joint \['theta', 'phi'\]"),
    ({"operator": {"kind": "goal", "goal_active": ["91deg"]}}, r"operator.goal_active\[0\]", "URDF limits"),
]


@pytest.mark.parametrize(("data", "key", "hint"), FITS_BAD, ids=[f"{b[1]}-{i}" for i, b in enumerate(FITS_BAD)])
def test_scenario_that_does_not_fit_its_robot_is_refused_with_key_and_file(tmp_path, data, key, hint):
    from comanip.scenario.build import load_arm

    scenario = parse_scenario(data, base_dir=tmp_path, source="my.toml")
    with pytest.raises(ScenarioError, match=rf"^invalid {key} = .*: .*{hint}.* \(in my\.toml\)\.$"):
        load_arm(scenario)  # what simulate() loads first


def test_a_start_on_the_limits_or_on_an_unbounded_joint_is_accepted():
    from comanip.data import example_robot_data_urdf
    from comanip.scenario import check_fits_arm
    from comanip.scenario.build import load_arm

    load_arm(parse_scenario({"robot": {"q_active": ["-90deg"], "q_passive": "180deg"}}))
    load_arm(parse_scenario({"robot": {"q_active": ["90deg"]}, "controller": {"R": [1.0], "Q": [1, 0, 0, 0]}}))
    # the pendubot's URDF writes its limits as 0: no limits, any start
    path = str(example_robot_data_urdf("double_pendulum_description", "double_pendulum_simple.urdf"))
    s = parse_scenario({"robot": {"urdf": path, "passive": "joint2", "handle": "link1",
                                  "q_active": ["200deg"], "q_passive": "-300deg"}})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_fits_arm(s, load_arm(s))


def test_python_api_and_scenario_defaults_agree():
    import dataclasses

    from comanip.control.controller import ControllerParams
    from comanip.control.schedule import ScheduleSpec
    from comanip.scenario import ControllerSection

    api = {f.name: f.default for f in dataclasses.fields(ControllerParams)}
    section = parse_scenario({}).controller
    assert section == ControllerSection()
    assert api["discrete"] is section.discrete is True  # the zero-order-hold design at the control period
    # schedule points unset on both sides: default_points(n_active) (33, 9, 5, 4 for 1-4 active joints)
    assert ScheduleSpec().points is None and section.schedule_points is None
    assert ScheduleSpec().tol == section.schedule_tol and ScheduleSpec().max_points == section.schedule_max_points
