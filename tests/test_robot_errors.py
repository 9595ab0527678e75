"""Every unsupported or malformed robot is refused with its own error class and a message that says why."""

from __future__ import annotations

import numpy as np
import pytest

from comanip import exceptions as ex
from comanip.model import PlanarArm


def link(name, mass=1.0, com="0.5 0 0", inertia=(0.01, 0.1, 0.1)):
    ixx, iyy, izz = inertia
    return f"""
  <link name="{name}">
    <inertial><origin xyz="{com}"/><mass value="{mass}"/>
      <inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial>
  </link>"""


def joint(name, parent, child, *, kind="revolute", axis="0 -1 0", xyz="0 0 0", effort=100.0, limits=True):
    lim = f'<limit lower="-3" upper="3" effort="{effort}" velocity="2"/>' if limits else ""
    ax = f'<axis xyz="{axis}"/>' if kind not in ("fixed", "floating") else ""
    return f"""
  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>
    <origin xyz="{xyz}"/>{ax}{lim}<dynamics damping="0.1"/></joint>"""


def robot(*parts):
    return '<?xml version="1.0"?>\n<robot name="test">\n  <link name="base"/>' + "".join(parts) + "\n</robot>"


def arm_xml(*, j1=None, j2=None, load=None, extra=""):
    """A planar two-link arm (x-z plane) with a passive load joint `j2` and a handle on the arm."""
    return robot(
        j1 or joint("shoulder", "base", "arm"),
        link("arm"),
        j2 or joint("swing", "arm", "load", xyz="1 0 0", effort=0.0),
        load or link("load", mass=2.0, com="0 0 -0.5", inertia=(1e-4, 1e-4, 1e-4)),
        joint("handle_joint", "arm", "handle", kind="fixed", xyz="1 0 0"),
        '\n  <link name="handle"/>',
        extra,
    )


def test_the_template_is_a_valid_arm():
    arm = PlanarArm.from_xml(arm_xml())
    assert arm.active_names == ("shoulder",) and arm.passive_name == "swing"


# (xml or callable, kwargs, expected error, regex the message must match)
CASES = {
    "not xml": ("this is not <xml", {}, ex.MalformedURDF, r"XML syntax error"),
    "root is not robot": ("<model name='x'/>", {}, ex.MalformedURDF, r"root element is <model>"),
    "revolute without limits": (
        arm_xml(j1=joint("shoulder", "base", "arm", limits=False)),
        {}, ex.MalformedURDF, r"shoulder.*does not specify limits",
    ),
    "joint to a missing link": (
        arm_xml(extra=joint("dangling", "arm", "nowhere", kind="fixed")),
        {}, ex.MalformedURDF, r"nowhere|child link",
    ),
    "no passive joint": (
        arm_xml(j2=joint("swing", "arm", "load", xyz="1 0 0", effort=5.0)),
        {}, ex.NoPassiveJoint, r"no passive joint.*'shoulder', 'swing'",
    ),
    "several passive candidates": (
        arm_xml(j1=joint("shoulder", "base", "arm", effort=0.0)),
        {}, ex.SeveralPassiveJoints, r"'shoulder', 'swing'.*passive=NAME",
    ),
    "unknown passive name": (arm_xml(), {"passive": "elbow"}, ex.JointNotFound, r"'elbow'.*'shoulder', 'swing'"),
    "unknown handle frame": (arm_xml(), {"handle": "tip"}, ex.FrameNotFound, r"'tip'.*'handle'"),
    "unknown joint to lock": (arm_xml(), {"lock": ["wrist"]}, ex.JointNotFound, r"joint to lock 'wrist'"),
    "non-parallel axes": (
        arm_xml(j2=joint("swing", "arm", "load", xyz="1 0 0", effort=0.0, axis="1 0 0")),
        {}, ex.NonParallelAxes, r"'swing'.*not planar.*lock",
    ),
    "passive axis along z, load on that axis": (  # M(q) is singular too: the axes are the problem, named
        arm_xml(j2=joint("swing", "arm", "load", xyz="1 0 0", effort=0.0, axis="0 0 1"),
                load=link("load", mass=2.0, com="0 0 -0.5", inertia=(0, 0, 0))),
        {}, ex.NonParallelAxes,
        r"axes are not parallel: joint 'swing' turns about \(\+0, \+0, \+1\).*first joint 'shoulder' about "
        r"\(\+0, -1, \+0\)",
    ),
    "prismatic joint": (
        arm_xml(j1=joint("shoulder", "base", "arm", kind="prismatic", axis="1 0 0")),
        {"passive": "swing"}, ex.UnsupportedJoint, r"'shoulder' is prismatic",
    ),
    "floating joint": (
        arm_xml(j1=joint("shoulder", "base", "arm", kind="floating", limits=False)),
        {"passive": "swing"}, ex.UnsupportedJoint, r"'shoulder' is floating",
    ),
    "planar joint": (
        arm_xml(j1=joint("shoulder", "base", "arm", kind="planar", axis="0 0 1", limits=False)),
        {"passive": "swing"}, ex.UnsupportedJoint, r"'shoulder' is planar",
    ),
    "gravity out of the plane": (
        arm_xml(
            j1=joint("shoulder", "base", "arm", axis="0 0 1"),
            j2=joint("swing", "arm", "load", xyz="1 0 0", effort=0.0, axis="0 0 1"),
            load=link("load", mass=2.0, com="0.5 0 0"),
        ),
        {}, ex.GravityOutOfPlane, r"90° out of the motion plane",
    ),
    "handle on the load": (
        arm_xml(extra=joint("hook", "load", "hook_link", kind="fixed", xyz="0 0 -0.5") + '<link name="hook_link"/>'),
        {"handle": "hook_link"}, ex.HandleMovesWithPassiveJoint, r"'hook_link' moves with the passive joint 'swing'",
    ),
    "negative mass": (
        arm_xml(load=link("load", mass=-2.0, com="0 0 -0.5")), {}, ex.InvalidInertia, r"'load' has mass -2",
    ),
    "unphysical inertia": (
        arm_xml(load=link("load", mass=2.0, com="0 0 -0.5", inertia=(1.0, 1.0, 5.0))),
        {}, ex.InvalidInertia, r"'load'.*eigenvalues \(1, 1, 5\).*physical",
    ),
    "negative inertia": (
        arm_xml(load=link("load", mass=2.0, com="0 0 -0.5", inertia=(-1.0, 1.0, 1.0))),
        {}, ex.InvalidInertia, r"'load'.*eigenvalues \(-1",
    ),
    "massless load": (
        arm_xml(load=link("load", mass=0.0, com="0 0 -0.5", inertia=(0, 0, 0))),
        {}, ex.InvalidInertia, r"'load' has mass 0",
    ),
    "zero joint axis": (
        arm_xml(j1=joint("shoulder", "base", "arm", axis="0 0 0")),
        {}, ex.InvalidURDFValue, r"joint 'shoulder' <axis xyz> = '0 0 0': a nonzero direction",
    ),
    "negative effort limit": (  # Pinocchio's own words were "min_effort are greater than max_effort"
        arm_xml(j1=joint("shoulder", "base", "arm", effort=-100.0)),
        {}, ex.InvalidURDFValue, r"joint 'shoulder' <limit effort> = '-100.0': a limit >= 0",
    ),
    "origin with two coordinates": (
        arm_xml(j2=joint("swing", "arm", "load", xyz="1 0", effort=0.0)),
        {}, ex.InvalidURDFValue, r"joint 'swing' <origin xyz> = '1 0': three numbers",
    ),
    "origin a kilometre away": (
        arm_xml(j2=joint("swing", "arm", "load", xyz="1e4 0 0", effort=0.0)),
        {}, ex.InvalidURDFValue, r"joint 'swing' <origin xyz> = '1e4 0 0': coordinates \[m\] at most 1000",
    ),
    "inertial without inertia": (
        arm_xml(load='<link name="load"><inertial><mass value="2"/></inertial></link>'),
        {}, ex.InvalidURDFValue, r"link 'load' <inertia ixx> is missing",
    ),
    "mass without value": (
        arm_xml(load=link("load", mass=2.0).replace('<mass value="2.0"/>', "<mass/>")),
        {}, ex.InvalidURDFValue, r"link 'load' <mass value> is missing",
    ),
    "handle offset of wrong shape": (
        arm_xml(), {"handle_offset": (1.0, 2.0)}, ex.InvalidParameter, r"handle_offset.*three finite",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_malformed_input_raises_its_error(case):
    xml, kwargs, error, pattern = CASES[case]
    with pytest.raises(error, match=pattern) as info:
        PlanarArm.from_xml(xml, **kwargs)
    assert isinstance(info.value, ex.ComanipError)


def test_missing_file(tmp_path):
    with pytest.raises(ex.URDFFileNotFound, match=r"URDF file not found.*nope\.urdf.*Check the path"):
        PlanarArm.from_urdf(tmp_path / "nope.urdf")


def test_malformed_file_names_the_file_and_urdfdoms_reason(tmp_path):
    path = tmp_path / "bad.urdf"
    path.write_text(arm_xml(j1=joint("shoulder", "base", "arm", limits=False)))
    with pytest.raises(ex.MalformedURDF) as info:
        PlanarArm.from_urdf(path)
    assert "bad.urdf" in str(info.value)
    assert "does not specify limits" in info.value.reason  # urdfdom's words, which pinocchio only prints


def test_error_fields_are_populated():
    with pytest.raises(ex.JointNotFound) as info:
        PlanarArm.from_xml(arm_xml(), passive="elbow")
    assert info.value.name == "elbow" and info.value.valid == ("shoulder", "swing")
    with pytest.raises(ex.SeveralPassiveJoints) as info2:
        PlanarArm.from_xml(arm_xml(j1=joint("shoulder", "base", "arm", effort=0.0)))
    assert info2.value.candidates == ("shoulder", "swing")


def test_locking_an_out_of_plane_joint_gives_a_planar_sub_chain():
    # a wrist turning about x between the arm and the load: not planar unless locked
    xml = robot(
        joint("shoulder", "base", "arm"),
        link("arm"),
        joint("wrist", "arm", "wrist_link", xyz="1 0 0", axis="1 0 0"),
        link("wrist_link", mass=0.5, com="0 0 0", inertia=(1e-3, 1e-3, 1e-3)),
        joint("swing", "wrist_link", "load", effort=0.0),
        link("load", mass=2.0, com="0 0 -0.5", inertia=(1e-4, 1e-4, 1e-4)),
        joint("handle_joint", "arm", "handle", kind="fixed", xyz="1 0 0"),
        '\n  <link name="handle"/>',
    )
    with pytest.raises(ex.NonParallelAxes, match="'wrist'"):
        PlanarArm.from_xml(xml)
    arm = PlanarArm.from_xml(xml, lock=["wrist"])
    assert arm.joint_names == ("shoulder", "swing")
    # locked at a non-zero angle the swing axis tilts: refused again, naming the joint
    with pytest.raises(ex.NonParallelAxes, match="'swing'"):
        PlanarArm.from_xml(xml, lock=["wrist"], q_lock={"wrist": 0.3})
    with pytest.raises(ex.InvalidParameter, match=r"q_lock\['shoulder'\]"):
        PlanarArm.from_xml(xml, lock=["wrist"], q_lock={"shoulder": 0.3})


def test_continuous_joints_are_loaded_as_unbounded_revolute():
    xml = arm_xml(j1=joint("shoulder", "base", "arm", kind="continuous", limits=False))
    with pytest.warns(ex.ComanipWarning, match="'shoulder' has effort limit 0"):  # no <limit>: effort 0
        arm = PlanarArm.from_xml(xml, passive="swing")
    assert arm.n == 2 and arm.model.nq == 2
    assert arm.upper_limit[0] >= 1e10
    np.testing.assert_allclose(arm.handle_position(np.array([np.pi / 2, 0.0])), [0.0, 1.0], atol=1e-12)
