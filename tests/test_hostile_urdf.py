"""Hostile URDFs (issue 13, items 1, 2, 6, 7): no silently wrong model, no crash, no unbounded memory.

Each input is refused by ``PlanarArm.from_urdf`` with its own error class naming the link or joint and the
attribute, and by ``comanip check FILE`` with exit code 2 and one line on stderr (no traceback). The crane's
files are copies of ``urdf/crane_2dof.urdf`` edited here; the expected values are the ones written in it.
"""

from __future__ import annotations

import faulthandler
import glob
import os
import subprocess
import sys
import time
import warnings
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from comanip import exceptions as ex
from comanip.cli import main
from comanip.data import example_robot_data_urdf, shipped_urdf
from comanip.model import PlanarArm
from comanip.model import urdf as urdf_checks
from comanip.model.chains import planar_chain_urdf

CRANE = shipped_urdf("crane_2dof").read_text()
BOOM_IYY = 'iyy="8.533333333333333"'  # the boom's first iyy (its <inertia>)
BOOM_MASS = '<mass value="40"/>'
BOOM_DAMPING = '<dynamics damping="5.0" friction="0"/>'  # the boom joint's, the first in the file
BOOM_LIMITS = 'lower="-0.3490658503988659" upper="1.3089969389957472"'
BOOM_INERTIAL_ORIGIN = '<origin xyz="0.8 0 0" rpy="0 0 0"/>\n      <mass value="40"/>'


def edited(old: str, new: str, text: str = CRANE) -> str:
    assert old in text
    return text.replace(old, new, 1)


def write(tmp_path, text: str, name: str = "robot.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return path


def check_exits_2_with_one_line(path, capsys, *fragments: str) -> str:
    code = main(["check", str(path)])
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert code == 2, captured.err
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("comanip: error: ") and "Traceback" not in captured.err
    for fragment in fragments:
        assert fragment in lines[0]
    assert captured.out == ""
    return lines[0]


# --------------------------------------------------------------------------- #
# item 1: no silently wrong model                                              #
# --------------------------------------------------------------------------- #
def test_the_crane_as_shipped_loads_its_written_inertias():
    """The reference: the unedited file gives the boom's body as written (40 kg at 0.8 m, iyy 8.5333)."""
    arm = PlanarArm.from_urdf(shipped_urdf("crane_2dof"))
    boom = arm.model.inertias[arm.model.getJointId("boom_joint")]
    assert boom.mass == 40.0
    np.testing.assert_allclose(boom.lever, [0.8, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(np.diag(boom.inertia), [0.1, 40 * 1.6**2 / 12, 40 * 1.6**2 / 12], rtol=1e-12)


@pytest.mark.parametrize("value", ["20,8", "nan", "inf"])
def test_an_inertia_that_does_not_parse_is_refused_naming_link_and_attribute(tmp_path, capsys, value):
    path = write(tmp_path, edited(BOOM_IYY, f'iyy="{value}"'))
    with pytest.raises(ex.InvalidURDFValue) as info:
        PlanarArm.from_urdf(path)
    err = info.value
    assert (err.element, err.attribute, err.value) == ("link 'boom'", "<inertia iyy>", value)
    assert str(path) in str(err) and "not a number" in str(err)
    check_exits_2_with_one_line(path, capsys, "link 'boom'", "<inertia iyy>", repr(value), str(path))


@pytest.mark.parametrize("value", ["2kg", "nan"])
def test_a_mass_that_does_not_parse_is_refused_naming_link_and_attribute(tmp_path, capsys, value):
    path = write(tmp_path, edited(BOOM_MASS, f'<mass value="{value}"/>'))
    with pytest.raises(ex.InvalidURDFValue) as info:
        PlanarArm.from_urdf(path)
    assert (info.value.element, info.value.attribute, info.value.value) == ("link 'boom'", "<mass value>", value)
    check_exits_2_with_one_line(path, capsys, "link 'boom'", "<mass value>", repr(value))


def test_a_huge_mass_is_refused_with_its_bound(tmp_path, capsys):
    """Item 2: ``<mass value="1e300"/>``; masses are accepted in [0, 1e6] kg."""
    path = write(tmp_path, edited(BOOM_MASS, '<mass value="1e300"/>'))
    with pytest.raises(ex.InvalidURDFValue, match=r"a mass \[kg\] in \[0, 1e\+06\]") as info:
        PlanarArm.from_urdf(path)
    assert (info.value.element, info.value.attribute) == ("link 'boom'", "<mass value>")
    check_exits_2_with_one_line(path, capsys, "link 'boom'", "<mass value>", "'1e300'", "1e+06")
    # the bound itself is accepted
    PlanarArm.from_xml(edited(BOOM_MASS, '<mass value="1e6"/>'))


@pytest.mark.parametrize("text, attribute", [
    ('iyy="1e10"', "<inertia iyy>"),  # above MAX_INERTIA = 1e9 kg·m²
    ('iyy="1e400"', "<inertia iyy>"),  # a decimal number beyond a double
])
def test_inertia_components_are_bounded(text, attribute):
    with pytest.raises(ex.InvalidURDFValue) as info:
        PlanarArm.from_xml(edited(BOOM_IYY, text))
    assert (info.value.element, info.value.attribute) == ("link 'boom'", attribute)


def test_what_urdfdom_drops_silently_is_caught_by_the_cross_check(tmp_path, capsys):
    """A tab in the inertial origin: Python's XML parser normalises it to a space, urdfdom fails on it, prints
    "Could not parse inertial element" and loads the boom without any inertia: the body as parsed no longer
    matches the XML, which is refused naming the link, with urdfdom's reason."""
    path = write(tmp_path, edited(BOOM_INERTIAL_ORIGIN, BOOM_INERTIAL_ORIGIN.replace("0.8 0 0", "0.8\t0 0")))
    with pytest.raises(ex.InvalidURDFValue) as info:
        PlanarArm.from_urdf(path)
    assert (info.value.element, info.value.attribute) == ("link 'boom'", "<inertial>")
    assert "Could not parse inertial element for Link [boom]" in str(info.value)
    check_exits_2_with_one_line(path, capsys, "link 'boom'", "<inertial>", "was not read as written")


@pytest.mark.parametrize("old, new, attribute", [
    (BOOM_MASS, '<mass value="41"/>', "<mass value>"),
    (BOOM_INERTIAL_ORIGIN, BOOM_INERTIAL_ORIGIN.replace("0.8 0 0", "0.7 0 0"), "<inertial><origin xyz>"),
    (BOOM_IYY, 'iyy="9"', "<inertia>"),
])
def test_the_cross_check_names_what_differs(old, new, attribute):
    """A model parsed from the crane against the XML of an edited crane: each difference is named."""
    model = pin.buildModelFromXML(CRANE)
    urdf_checks.check_parsed_inertias(model, ET.fromstring(CRANE), "crane")  # the same: accepted
    with pytest.raises(ex.InvalidURDFValue) as info:
        urdf_checks.check_parsed_inertias(model, ET.fromstring(edited(old, new)), "crane")
    assert (info.value.element, info.value.attribute) == ("link 'boom'", attribute)


def test_the_cross_check_merges_fixed_links_like_pinocchio():
    """The rope and the point load (a fixed joint 0.8 m below) form one body; a load written 0.1 kg heavier is
    a mismatch naming both links."""
    model = pin.buildModelFromXML(CRANE)
    heavier = edited('<mass value="30"/>', '<mass value="30.1"/>')
    with pytest.raises(ex.InvalidURDFValue) as info:
        urdf_checks.check_parsed_inertias(model, ET.fromstring(heavier), "crane")
    assert info.value.attribute == "<mass value>" and "'load'" in info.value.element


def test_every_example_robot_data_urdf_that_pinocchio_reads_passes_the_checks():
    """No false refusal: the checks and the cross-check accept the real robots of example-robot-data (meshes,
    fixed links merged with rotations, continuous joints), except the one beyond the size limit."""
    root = example_robot_data_urdf("ur_description", "ur5_robot.urdf").parents[3]
    files = sorted(glob.glob(str(root / "**" / "*.urdf"), recursive=True))
    assert len(files) > 30
    refused = {}
    for f in files:
        text = open(f, encoding="utf-8").read()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ex.ComanipWarning)
                PlanarArm.from_xml(text, source=f)
        except (ex.InvalidURDFValue, ex.URDFTooLarge, ex.MalformedURDF) as e:
            refused[os.path.basename(f)] = e
        except ex.ComanipError:
            pass  # not a planar arm with one passive joint: refused later, for what it is
    assert isinstance(refused.pop("tiago_dual.urdf"), ex.URDFTooLarge)  # 101 moving joints
    assert set(refused) <= {"ur3.urdf"}, refused  # no robot name: Pinocchio refuses it too
    for e in refused.values():
        assert isinstance(e, ex.MalformedURDF) and "No name given for the robot" in str(e)


def test_urdfdom_errors_and_warnings_are_told_apart():
    text = ("Error:   Inertial: mass [2kg] is not a float\n         at line 299 in link.cpp\n"
            "Warning: link 'arm' material 'red' undefined.\n         at line 85 in model.cpp\n"
            "Error:   Unable to parse component [0.8\t0]\n")
    errors, others = urdf_checks._urdfdom_messages(text)
    assert errors == ["Inertial: mass [2kg] is not a float", "Unable to parse component [0.8\\t0]"]
    assert others == ["link 'arm' material 'red' undefined."]


# --------------------------------------------------------------------------- #
# item 6: deep or huge robots                                                  #
# --------------------------------------------------------------------------- #
def chain(n: int) -> str:
    """A chain of ``n`` revolute joints (the issue's hostile robot)."""
    out = ['<?xml version="1.0"?>', '<robot name="deep">', '<link name="l0"/>']
    for i in range(n):
        out.append(f'<joint name="j{i}" type="revolute"><parent link="l{i}"/><child link="l{i + 1}"/>'
                   '<axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>')
        out.append(f'<link name="l{i + 1}"><inertial><mass value="1"/>'
                   '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>')
    out.append("</robot>")
    return "\n".join(out)


@pytest.mark.parametrize("n", [10_000, 3_000])
def test_a_huge_chain_is_refused_before_parsing(tmp_path, capsys, n):
    """10,000 joints crashed urdfdom's parser (stack overflow), 3,000 ran out of memory: both are refused by
    counting the moving joints in one streaming pass (the parser is never reached: it would crash the test)."""
    text = chain(n)
    t0 = time.perf_counter()
    with pytest.raises(ex.URDFTooLarge) as info:
        PlanarArm.from_xml(text)
    assert time.perf_counter() - t0 < 2.0
    assert (info.value.count, info.value.limit) == (n, urdf_checks.MAX_MOVING_JOINTS) == (n, 64)
    assert f"{n:,} moving joints" in str(info.value) and "at most 64" in str(info.value)
    path = write(tmp_path, text)
    check_exits_2_with_one_line(path, capsys, f"{n:,} moving joints", "at most 64", str(path))


def test_the_size_limit_is_above_the_largest_benchmarked_chain():
    """benchmarks/scaling.py builds chains of up to 32 active joints (33 moving); 64 moving joints load, 65
    do not."""
    assert PlanarArm.from_xml(planar_chain_urdf(32)).n == 33
    assert PlanarArm.from_xml(planar_chain_urdf(63)).n == 64
    with pytest.raises(ex.URDFTooLarge) as info:
        PlanarArm.from_xml(planar_chain_urdf(64))
    assert (info.value.count, info.value.limit) == (65, 64)


def test_links_joints_elements_and_depth_are_bounded():
    root = ET.fromstring(CRANE)
    n_links, n_joints = len(root.findall("link")), len(root.findall("joint"))  # 6 and 5
    links = "".join(f'<link name="extra{i}"/>' for i in range(257 - n_links))
    with pytest.raises(ex.URDFTooLarge, match=r"257 <link> elements, at most 256"):
        PlanarArm.from_xml(edited("</robot>", links + "</robot>"))
    joints = "".join(f'<joint name="fixed{i}" type="fixed"><parent link="jib"/><child link="handle"/></joint>'
                     for i in range(257 - n_joints))
    with pytest.raises(ex.URDFTooLarge, match=r"257 <joint> elements, at most 256"):
        PlanarArm.from_xml(edited("</robot>", joints + "</robot>"))
    with pytest.raises(ex.URDFTooLarge, match=r"XML elements, at most 100,000"):
        PlanarArm.from_xml(edited("</robot>", "<gazebo>" + "<a/>" * 100_000 + "</gazebo></robot>"))
    # <robot><gazebo> and 148 levels inside it
    with pytest.raises(ex.URDFTooLarge, match=r"150 levels of nested elements, at most 100"):
        PlanarArm.from_xml(edited("</robot>", "<gazebo>" + "<a>" * 148 + "</a>" * 148 + "</gazebo></robot>"))
    # joints nested elsewhere (a <transmission>'s) are not the robot's joints
    transmissions = "".join(f'<transmission name="t{i}"><joint name="boom_joint"/></transmission>' for i in range(300))
    PlanarArm.from_xml(edited("</robot>", transmissions + "</robot>"))


def test_a_file_beyond_the_byte_limit_is_refused_before_it_is_read(tmp_path, capsys):
    path = write(tmp_path, edited("<robot", "<!-- " + "x" * urdf_checks.MAX_URDF_BYTES + " -->\n<robot"))
    with pytest.raises(ex.URDFTooLarge, match=r"bytes, at most 16,777,216"):
        PlanarArm.from_urdf(path)
    check_exits_2_with_one_line(path, capsys, "bytes, at most 16,777,216")
    with pytest.raises(ex.URDFTooLarge, match=r"bytes, at most 16,777,216"):
        PlanarArm.from_xml(path.read_text())


def test_stderr_and_the_fault_handler_are_restored_after_a_parse(capfd):
    before = faulthandler.is_enabled()
    PlanarArm.from_urdf(shipped_urdf("crane_2dof"))
    assert faulthandler.is_enabled() == before
    os.write(2, b"fd 2 is the real stderr again\n")
    assert "fd 2 is the real stderr again" in capfd.readouterr().err


CRASH = """
import os, signal
from comanip.model.urdf import _capture_stderr
with _capture_stderr():
    os.kill(os.getpid(), signal.SIGSEGV)  # what a crash inside the parser does
"""


@pytest.mark.parametrize("options", [[], ["-X", "faulthandler"]])
def test_a_crash_while_stderr_is_captured_still_reports(options):
    """fd 2 points at a temporary file during the parse; the fault handler writes to the real stderr then,
    whether or not it was enabled before."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONFAULTHANDLER"}
    proc = subprocess.run([sys.executable, *options, "-c", CRASH], capture_output=True, text=True, timeout=120,
                          env=env)
    assert proc.returncode != 0
    assert "Fatal Python error: Segmentation fault" in proc.stderr


# --------------------------------------------------------------------------- #
# item 7: damping, limits, DOCTYPE                                             #
# --------------------------------------------------------------------------- #
def test_negative_damping_is_refused(tmp_path, capsys):
    path = write(tmp_path, edited(BOOM_DAMPING, BOOM_DAMPING.replace('"5.0"', '"-5.0"')))
    with pytest.raises(ex.InvalidURDFValue, match="feeds energy") as info:
        PlanarArm.from_urdf(path)
    assert (info.value.element, info.value.attribute, info.value.value) == (
        "joint 'boom_joint'", "<dynamics damping>", "-5.0")
    check_exits_2_with_one_line(path, capsys, "joint 'boom_joint'", "<dynamics damping>", "'-5.0'")


def test_lower_above_upper_is_refused(tmp_path, capsys):
    path = write(tmp_path, edited(BOOM_LIMITS, 'lower="1.3089969389957472" upper="-0.3490658503988659"'))
    with pytest.raises(ex.InvalidURDFValue, match="lower must be <= upper") as info:
        PlanarArm.from_urdf(path)
    assert (info.value.element, info.value.attribute) == ("joint 'boom_joint'", "<limit lower>")
    check_exits_2_with_one_line(path, capsys, "joint 'boom_joint'", "<limit lower>", "<limit upper>")


def test_a_model_built_elsewhere_gets_the_same_checks():
    model = pin.buildModelFromXML(CRANE)
    damping = np.array(model.damping)
    damping[1] = -1.0
    model.damping = damping
    with pytest.raises(ex.InvalidURDFValue) as info:
        PlanarArm(model)
    assert (info.value.element, info.value.attribute) == ("joint 'jib_joint'", "<dynamics damping>")
    model = pin.buildModelFromXML(CRANE)
    lower = np.array(model.lowerPositionLimit)
    lower[0] = 2.0
    model.lowerPositionLimit = lower
    with pytest.raises(ex.InvalidURDFValue) as info:
        PlanarArm(model)
    assert (info.value.element, info.value.attribute) == ("joint 'boom_joint'", "<limit lower>")


ENTITY_IN_A_NAME = edited('<?xml version="1.0"?>', '<?xml version="1.0"?>\n<!DOCTYPE robot [\n'
                          '  <!ENTITY jib "jib_joint">\n]>').replace('<joint name="jib_joint"', '<joint name="&jib;"')


@pytest.mark.parametrize("text", [
    ENTITY_IN_A_NAME,
    edited('<?xml version="1.0"?>', '<?xml version="1.0"?>\n<!DOCTYPE robot>'),
    '<?xml version="1.0"?>\n<!DOCTYPE robot [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">'
    '<!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;">]>\n<robot name="&c;"/>',  # billion laughs, shortened
], ids=["entity in a joint name", "bare DOCTYPE", "nested entities"])
def test_a_doctype_is_refused(tmp_path, capsys, text):
    path = write(tmp_path, text)
    with pytest.raises(ex.MalformedURDF, match=r"DOCTYPE declaration \(line 2\).*not supported") as info:
        PlanarArm.from_urdf(path)
    assert str(path) in str(info.value)
    check_exits_2_with_one_line(path, capsys, "DOCTYPE", "not supported", str(path))


def test_parses_in_threads_leave_stderr_as_it_was(capfd):
    """fd 2 is redirected during each parse: concurrent loads take turns, so none restores another's capture."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(4) as pool:
        arms = list(pool.map(lambda _: PlanarArm.from_xml(CRANE), range(16)))
    assert all(a.n == 3 for a in arms)
    os.write(2, b"still the real stderr\n")
    assert "still the real stderr" in capfd.readouterr().err
