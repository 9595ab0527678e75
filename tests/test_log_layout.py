"""Layouts for any robot: ``comanip layout RUN.mcap`` on the 3-joint crane names every joint, every path of the
layout resolves in the log, the shipped layout is the penducobot's made by the same code, and the panels are
sized to be read (issue 12 item 8)."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from dataclasses import replace
from pathlib import Path

import pinocchio as pin
import pytest

from comanip import cli
from comanip.data import shipped_urdfs
from comanip.log import layout_path, read_log
from comanip.log.layout import PENDUCOBOT_LAYOUT, layout_text, robot_layout
from comanip.log.schemas import TOPICS, Topic


@pytest.fixture(scope="module")
def crane_log(tmp_path_factory):
    from comanip.scenario.defaults import default_scenario
    from comanip.sim.simulate import simulate

    scenario = default_scenario("crane_3dof", operator="goal", duration=1.5)
    scenario = replace(scenario, controller=replace(scenario.controller, schedule_points=1))  # a quick set-up
    out = tmp_path_factory.mktemp("crane") / "crane.mcap"
    result = simulate(scenario, out=out, progress=False)
    assert result.status == "completed"
    return out


def _urdf_joints(path: Path) -> tuple[list[str], list[str], str]:
    """(every joint in Pinocchio's order, the active ones, the passive one) from the URDF alone: the passive
    joint is the one whose effort limit is 0."""
    model = pin.buildModelFromUrdf(str(path))
    joints = [str(n) for n in model.names[1:]]
    effort = {j.get("name"): float(j.find("limit").get("effort")) for j in ET.parse(path).getroot().iter("joint")
              if j.find("limit") is not None}
    (passive,) = [j for j in joints if effort.get(j) == 0.0]
    return joints, [j for j in joints if j != passive], passive


def _leaves(node, width=1.0, height=1.0):
    """panel id -> (fraction of the window's width, of its height)."""
    if isinstance(node, str):
        return {node: (width, height)}
    f = node["splitPercentage"] / 100
    if node["direction"] == "row":
        a, b = (width * f, height), (width * (1 - f), height)
    else:
        a, b = (width, height * f), (width, height * (1 - f))
    return {**_leaves(node["first"], *a), **_leaves(node["second"], *b)}


def _resolve(path: str, log) -> object:
    """The value a panel's message path reads in the log's first message of that topic."""
    topic, _, rest = path.partition(".")
    value = log.topic(topic)[0]
    for name, index in re.findall(r"(\w+)(?:\[(\d+)\])?", rest):
        value = value[name]
        if index:
            value = value[int(index)]
    return value


def test_comanip_layout_on_the_3_joint_crane_names_every_joint(crane_log, tmp_path, capsys):
    out = tmp_path / "crane-layout.json"
    assert cli.main(["layout", str(crane_log), "-o", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    layout = json.loads(out.read_text())
    panels = layout["configById"]
    joints, active, passive = _urdf_joints(shipped_urdfs()["crane_3dof"])
    assert len(joints) == 4 and len(active) == 3

    def labelled(panel):
        return {p["label"]: p["value"] for p in panels[panel]["paths"]}

    angles, errors, torques = labelled("Plot!joints"), labelled("Plot!errors"), labelled("Plot!torque")
    for i, name in enumerate(joints):
        assert angles[name] == f"/comanip/state.q[{i}]" and angles[f"{name} reference"] == f"/comanip/state.q_ref[{i}]"
    for k, name in enumerate(active):
        assert errors[f"{name} - {name}_ref"] == f"/comanip/state.q_err[{joints.index(name)}]"
        assert torques[f"{name} applied"] == f"/comanip/state.tau[{k}]"
        assert torques[f"{name} feedforward"] == f"/comanip/state.u_ff[{k}]"
    assert len(errors) == len(active) and len(torques) == 2 * len(active) and len(angles) == 2 * len(joints)
    assert labelled("Plot!load") == {f"{passive} - {passive}_ref": f"/comanip/state.q_err[{joints.index(passive)}]"}

    # every path of every panel reads a value of this log
    log = read_log(crane_log)
    for pid, cfg in panels.items():
        for p in cfg.get("paths", []):
            value = _resolve(p["value"], log)
            assert isinstance(value, int | float | str | bool), (pid, p["value"], value)
        for key in ("topicToRender", "topicPath"):
            if key in cfg:
                assert log.topic(cfg[key]), (pid, cfg[key])
    three_d = panels["3D!comanip"]
    assert three_d["scene"]["transforms"]["enablePreloading"] is True
    assert three_d["topics"][Topic.ARROWS]["visible"] is True
    target = three_d["cameraState"]["target"]
    handle = log.state["handle_pos"]
    assert len(target) == 3 and three_d["cameraState"]["distance"] >= 2.0
    # the camera looks at the middle of the robot: within its reach of the first joint
    reach = max(float((handle**2).sum(axis=1).max()) ** 0.5, 1.0)
    assert sum(x * x for x in target) ** 0.5 <= reach


def test_layout_to_stdout_and_the_default_name(crane_log, capsys):
    assert cli.main(["layout", str(crane_log), "-o", "-"]) == 0
    layout = json.loads(capsys.readouterr().out)
    assert set(layout) == {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"}
    assert cli.main(["layout", str(crane_log)]) == 0
    default = crane_log.with_name("crane.layout.json")
    assert f"wrote {default}" in capsys.readouterr().out and json.loads(default.read_text()) == layout


def test_inspect_points_to_the_layout_command(crane_log, capsys):
    assert cli.main(["inspect", str(crane_log)]) == 0
    out = capsys.readouterr().out
    assert f"comanip layout {crane_log}" in out
    assert str(layout_path()) not in out  # the shipped layout is the penducobot's: not offered for a crane


def test_the_shipped_layout_is_the_penducobots_from_the_same_code():
    assert layout_path().read_text() == layout_text(robot_layout(*PENDUCOBOT_LAYOUT))
    panels = json.loads(layout_path().read_text())["configById"]
    values = {p["value"] for cfg in panels.values() for p in cfg.get("paths", [])}
    assert {"/comanip/state.q[0]", "/comanip/state.q[1]", "/comanip/state.tau[0]"} <= values
    assert "/comanip/state.tau[1]" not in values  # one active joint


def test_the_panels_are_sized_to_be_read():
    layout = robot_layout(*PENDUCOBOT_LAYOUT)
    sizes = _leaves(layout["layout"])
    assert sorted(sizes) == sorted(layout["configById"])
    assert sum(w * h for w, h in sizes.values()) == pytest.approx(1.0)
    # four rows of state transitions (phase, state, force valid, saturated) need a quarter of the height
    w, h = sizes["StateTransitions!phase"]
    assert h >= 0.25 and [p["label"] for p in layout["configById"]["StateTransitions!phase"]["paths"]] == [
        "phase", "state", "force valid", "saturated"]
    assert sizes["3D!comanip"][1] >= 0.45
    for pid, (w, h) in sizes.items():
        assert h >= 0.12 and w >= 0.2, pid
    for topic in layout["configById"]["3D!comanip"]["topics"]:
        assert topic in TOPICS


def test_a_layout_refuses_inconsistent_names():
    from comanip.log import LogError

    with pytest.raises(LogError, match="active joint"):
        robot_layout(["a", "b"], ["c"])


def test_display_topics_stay_under_the_viewers_60_hz(crane_log):
    """Only the state (for plots) runs at the control rate; what the 3D panel and the other panels show is at or
    under the 60 Hz the viewers advise (the crane's scenario takes comanip's defaults)."""
    from comanip.log import summarize_log

    s = summarize_log(crane_log)
    duration = s.duration + 1e-3  # one period more: the span between the first and the last message
    for t in s.topics:
        rate = t.count / duration
        if t.topic == Topic.STATE:
            assert rate == pytest.approx(1000, rel=1e-3)
        else:
            assert rate <= 60, (t.topic, rate)
    counts = {t.topic: t.count for t in s.topics}
    assert counts["/tf"] == counts[Topic.ARROWS] >= 30 * 1.5
