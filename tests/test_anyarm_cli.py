"""Any URDF from the command line: ``comanip check`` (report, or the foundation's specific error with exit code 2
and no traceback) and ``comanip simulate --urdf`` (the pendubot of example-robot-data, end to end)."""

from __future__ import annotations

import json
import math
import warnings

import pytest

from comanip.analysis import check_report, workspace_controllability
from comanip.cli import CommandParser, main
from comanip.cli.urdf import add_simulate_arguments, format_report, simulate_urdf_scenario
from comanip.control.ik import UnsupportedKinematics
from comanip.data import example_robot_data_urdf, shipped_urdf
from comanip.exceptions import ComanipError, ComanipWarning
from comanip.model import PlanarArm
from comanip.model.chains import planar_chain_urdf

PENDUBOT = ["--passive", "joint2", "--handle", "link1", "--handle-offset", "0,0,0.1"]


def pendubot_path() -> str:
    return str(example_robot_data_urdf("double_pendulum_description", "double_pendulum_simple.urdf"))


# --------------------------------------------------------------------------- #
# unsupported robots: the foundation's error, one line, exit code 2             #
# --------------------------------------------------------------------------- #
def _link(name, mass=10.0, com="0.5 0 0"):
    return (f'<link name="{name}"><inertial><origin xyz="{com}"/><mass value="{mass}"/>'
            f'<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.8" iyz="0" izz="0.8"/></inertial></link>')


def _joint(name, parent, child, *, kind="revolute", axis="0 -1 0", xyz="0 0 0", effort=100.0):
    lim = f'<limit lower="-1.5" upper="1.5" effort="{effort}" velocity="2"/>' if kind in ("revolute",
                                                                                         "prismatic") else ""
    ax = f'<axis xyz="{axis}"/>' if kind != "fixed" else ""
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}"/>{ax}{lim}<dynamics damping="0.5"/></joint>')


def _arm(*, j1=None, j2=None, load=None, handle_parent="arm", handle_xyz="1 0 0", extra=""):
    """A one-active-joint arm in the x-z plane: shoulder (active) → arm, swing (passive) → load, handle on arm."""
    return ('<?xml version="1.0"?><robot name="t"><link name="base"/>'
            + (j1 or _joint("shoulder", "base", "arm")) + _link("arm")
            + (j2 or _joint("swing", "arm", "load", xyz="1 0 0", effort=0.0))
            + (load or _link("load", mass=2.0, com="0 0 -0.5"))
            + _joint("handle_joint", handle_parent, "handle", kind="fixed", xyz=handle_xyz)
            + '<link name="handle"/>' + extra + "</robot>")


CASES = {
    # name: (urdf text or None for a missing file, extra CLI args, the error's words)
    "missing file": (None, [], r"URDF file not found"),
    "malformed XML": ("<robot name='t'><link name='a'></robot>", [], r"malformed URDF"),
    "not a robot": ("<model/>", [], r"root element is <model>"),
    "prismatic joint": (_arm(j1=_joint("shoulder", "base", "arm", kind="prismatic", axis="1 0 0")), [],
                        r"'shoulder' is prismatic"),
    "floating joint": (_arm(j1=_joint("shoulder", "base", "arm", kind="floating")), [], r"'shoulder' is floating"),
    "non-parallel axes": (_arm(j2=_joint("swing", "arm", "load", xyz="1 0 0", axis="1 0 0", effort=0.0)), [],
                          r"axes are not parallel: joint 'swing' turns about .* 'shoulder' about"),
    "gravity out of the plane": (_arm(j1=_joint("shoulder", "base", "arm", axis="0 0 1"),
                                      j2=_joint("swing", "arm", "load", xyz="1 0 0", axis="0 0 1", effort=0.0)),
                                 [], r"out of the motion plane"),
    "no passive joint": (_arm(j2=_joint("swing", "arm", "load", xyz="1 0 0", effort=50.0)), [],
                         r"no passive joint.*'shoulder', 'swing'"),
    "several passive joints": (_arm(j1=_joint("shoulder", "base", "arm", effort=0.0)), [],
                               r"several joints have effort=\"0\".*'shoulder', 'swing'"),
    "unknown passive joint": (_arm(), ["--passive", "elbow"], r"unknown passive joint 'elbow'.*'shoulder', 'swing'"),
    "unknown handle frame": (_arm(), ["--handle", "grip"], r"unknown frame 'grip'"),
    "unknown joint to lock": (_arm(), ["--lock", "wrist"], r"unknown joint to lock 'wrist'"),
    "handle on the load": (_arm(handle_parent="load", handle_xyz="0 0 -0.5"), [],
                           r"'handle' moves with the passive joint 'swing'"),
    "negative mass": (_arm(load=_link("load", mass=-2.0, com="0 0 -0.5")), [], r"link 'load' has mass -2"),
    "load on the passive axis": (_arm(load=_link("load", mass=2.0, com="0 0 0")), [], r"no hanging position"),
}


@pytest.mark.parametrize("case", CASES)
def test_unsupported_robot_gets_its_specific_error(case, tmp_path, capsys):
    text, extra, pattern = CASES[case]
    path = tmp_path / "robot.urdf"
    if text is not None:
        path.write_text(text)
    assert main(["check", str(path), *extra]) == 2
    out = capsys.readouterr()
    assert "Traceback" not in out.err and out.out == ""
    lines = out.err.strip().splitlines()
    assert lines[-1].startswith("comanip: error: ")
    import re

    assert re.search(pattern, lines[-1]), lines[-1]


def test_handle_on_the_only_active_axis_is_refused_by_the_report(tmp_path):
    arm = PlanarArm.from_xml(_arm(handle_xyz="0 0 0"))
    with pytest.raises(UnsupportedKinematics, match=r"on the axis of 'shoulder'"):
        check_report(arm)


def test_check_refuses_a_handle_on_the_only_active_axis(tmp_path, capsys):
    path = tmp_path / "robot.urdf"
    path.write_text(_arm(handle_xyz="0 0 0"))
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "on the axis of 'shoulder'" in err


# --------------------------------------------------------------------------- #
# the report                                                                    #
# --------------------------------------------------------------------------- #
def test_report_of_the_pendubot():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        arm = PlanarArm.from_urdf(pendubot_path(), passive="joint2", handle="link1", handle_offset=(0, 0, 0.1))
    r = check_report(arm)
    json.dumps(r, allow_nan=False)  # JSON-ready
    assert r["active_joints"] == ["joint1"] and r["passive_joint"] == "joint2"
    assert r["unlimited_effort"] == ["joint1"] and r["effort_limit"][0] is None
    assert r["velocity_limit"] == [None, None]  # zero in the URDF: none
    assert r["workspace"][0]["from"].startswith("default") and r["workspace"][0]["upper_deg"] == 180.0
    assert r["plane"]["normal"] == pytest.approx([1.0, 0.0, 0.0])
    assert r["hanging_equilibrium"]["stable"] and r["hanging_equilibrium"]["q"][1] == pytest.approx(math.pi)
    assert r["ik"] == "ArcIK"
    c = r["controllability"]
    assert c["configurations"] == 33 and c["uncontrollable"] == 0 and c["min_margin"] > 0.0
    assert set(c["where"]) == {"joint1", "joint2"}
    text = format_report(r, arm.summary())
    assert "active joint1; passive joint2" in text and "controllable everywhere" in text
    assert "default: URDF limits zero or missing" in text


def test_workspace_controllability_grid_and_samples():
    arm = PlanarArm.from_urdf(shipped_urdf("crane_3dof"))
    c = workspace_controllability(arm)
    assert c["configurations"] == 125 and c["uncontrollable"] == 0 and c["not_stabilizable"] == 0
    assert 0.0 < c["min_margin"] <= c["median_margin"]
    many = PlanarArm.from_xml(planar_chain_urdf(6))
    c6 = workspace_controllability(many)
    assert c6["configurations"] == 65 and "random" in c6["method"]


def test_report_finds_an_uncontrollable_workspace():
    # a frictionless load on a one-joint arm loses controllability with the arm horizontal (paper Remark 4.2)
    arm = PlanarArm.from_xml(planar_chain_urdf(1, damping=[0.8, 0.0]))
    c = check_report(arm)["controllability"]
    assert c["uncontrollable"] >= 1 and abs(c["where"]["joint1"]) < 1e-9
    assert "NOT controllable" in format_report(check_report(arm))


@pytest.mark.parametrize("robot", ["crane_2dof", "crane_3dof"])
def test_check_prints_the_report_for_the_cranes(robot, capsys):
    assert main(["check", str(shipped_urdf(robot))]) == 0
    out = capsys.readouterr().out
    assert "passive hook_joint" in out and "controllable everywhere over the workspace" in out
    assert main(["check", str(shipped_urdf(robot)), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["controllability"]["uncontrollable"] == 0 and report["passive_joint"] == "hook_joint"


def test_check_prints_the_pendubot_with_its_warning(capsys):
    assert main(["check", pendubot_path(), *PENDUBOT]) == 0
    out = capsys.readouterr()
    assert "comanip: warning: active joint 'joint1' has effort limit 0" in out.err
    assert "unlimited    joint1" in out.out and "IK           ArcIK" in out.out


# --------------------------------------------------------------------------- #
# comanip simulate --urdf                                                       #
# --------------------------------------------------------------------------- #
def _namespace(argv):
    p = CommandParser()
    p.add_argument("scenario", nargs="?")
    p.add_argument("--duration", type=float)
    add_simulate_arguments(p)
    return p.parse_args(argv)


def test_simulate_arguments_build_the_default_scenario():
    args = _namespace(["--urdf", pendubot_path(), *PENDUBOT, "--operator", "goal", "--duration", "3"])
    sc = simulate_urdf_scenario(args)
    assert sc.robot.passive == "joint2" and sc.robot.handle == "link1" and sc.robot.handle_offset == (0, 0, 0.1)
    assert sc.operator.kind == "goal" and sc.run.duration == 3.0
    args = _namespace(["--urdf", "crane_2dof", "--handle-offset", "-0.1,0,0"])
    assert simulate_urdf_scenario(args).robot.handle_offset == (-0.1, 0.0, 0.0)


@pytest.mark.parametrize("argv, words", [
    (["--passive", "joint2"], "need --urdf"),
    (["some.toml", "--urdf", "crane_2dof"], "not both"),
    (["--urdf", "crane_2dof", "--handle-offset", "1,2"], "three numbers"),
    (["--urdf", "crane_2dof", "--handle-offset", "a,b,c"], "comma-separated numbers"),
])
def test_simulate_arguments_are_checked(argv, words):
    with pytest.raises(ComanipError, match=words):
        simulate_urdf_scenario(_namespace(argv))


def test_pendubot_default_scenario_end_to_end(tmp_path, capsys):
    """The pendubot of example-robot-data through the CLI."""
    out_json = tmp_path / "metrics.json"
    robot = ["--urdf", pendubot_path(), *PENDUBOT, "--duration", "6"]
    assert main(["simulate", *robot, "-q", "--json", str(out_json)]) == 0
    captured = capsys.readouterr()
    assert "completed" in captured.out and "Traceback" not in captured.err
    payload = json.loads(out_json.read_text())
    assert payload["status"] == "completed"
    metrics = payload["metrics"]
    assert metrics["peak_speed"] == pytest.approx(0.05, rel=1e-3)  # the capped default V0
    assert metrics["collinearity_cruise_max_deg"] <= 1.0  # one joint: the velocity is along the tangent push
    assert max(metrics["tracking_rms_rad"]) < 1e-4 and metrics["saturation_time_s"] == 0.0


def test_simulate_urdf_goal_on_the_three_joint_crane(capsys):
    assert main(["simulate", "--urdf", "crane_3dof", "--operator", "goal", "--duration", "4", "-q"]) == 0
    assert "completed" in capsys.readouterr().out


def test_the_max_points_advice_can_be_followed_on_the_command_line(capsys):
    """The crane's default schedule stops at max_points; the warning's own `--set` advice, run as written,
    lets the refinement finish (no warning) and the run complete."""
    import re

    from comanip.cli import main

    assert main(["simulate", "--urdf", "crane_3dof", "--duration", "0.2", "-q"]) == 0
    err = capsys.readouterr().err
    m = re.search(r"--set (controller\.schedule_tol=[0-9.e-]+)", err)
    assert m is not None, err
    assert main(["simulate", "--urdf", "crane_3dof", "--duration", "0.2", "-q", "--set", m.group(1)]) == 0
    assert "refinement stopped" not in capsys.readouterr().err


def test_set_overrides_a_scenario_key_and_refuses_unknown_ones(capsys, tmp_path):
    from comanip.cli import main

    out = tmp_path / "m.json"
    assert main(["simulate", "--duration", "2", "-q", "--set", "run.duration=1.0", "--set",
                 "controller.v0=0.1", "--set", "operator.amplitude=20", "--json", str(out)]) == 0
    import json

    metrics = json.loads(out.read_text())["metrics"]
    # 20 N crosses the 4.475 N threshold at 0.36 s: rise (0.6 s), then cruise at the V0 that --set gave
    assert metrics["peak_speed"] == pytest.approx(0.1, rel=1e-2)  # the paper file's V0 is 0.2 m/s
    assert metrics["duration_s"] == pytest.approx(2.0)  # --duration wins over the scenario's run.duration
    capsys.readouterr()
    assert main(["simulate", "--duration", "0.2", "-q", "--set", "controller.nope=1"]) == 2
    assert "controller.nope" in capsys.readouterr().err
    assert main(["simulate", "--duration", "0.2", "-q", "--set", "nokey"]) == 2
    assert "section.key=VALUE" in capsys.readouterr().err
