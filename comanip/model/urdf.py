"""The URDF text around Pinocchio's parser: what is refused before it, how it is run, what is checked after.

Pinocchio reads a URDF with urdfdom, which does not refuse everything it cannot read: an inertia it cannot
parse (``iyy="20,8"``, ``"nan"``, ``"inf"``) is printed as an error on stderr and the link is loaded without
its rotational inertia (or without its mass), a silently wrong robot. And its parser recurses over the
kinematic tree (a 10,000-joint chain overflows the stack) while Pinocchio's ``Data`` grows as the cube of the
number of joints (3,000 joints: ``MemoryError``). So comanip reads every URDF in three steps:

1. :func:`screen_urdf`, a streaming pass over the text (Python's expat, no tree built): a URDF is refused if
   it is larger than :data:`MAX_URDF_BYTES`, has more than :data:`MAX_MOVING_JOINTS` moving joints, more
   than :data:`MAX_JOINTS` ``<joint>`` or :data:`MAX_LINKS` ``<link>`` elements, more than
   :data:`MAX_ELEMENTS` XML elements or elements nested deeper than :data:`MAX_DEPTH`, or any DOCTYPE
   declaration (an entity is expanded by Python's XML parser and taken literally by urdfdom's, so the two
   would read different names);
2. :func:`check_urdf_values`: every number that enters the model, read from the XML tree, must be a plain
   decimal number (``1``, ``-0.5``, ``2.5e-3``: no unit, no comma, no ``nan``/``inf``) within a physical
   range: masses in [0, :data:`MAX_MASS`] kg (a negative one is an
   :class:`~comanip.exceptions.InvalidInertia`), inertia components at most :data:`MAX_INERTIA` kg·m² in
   magnitude, origins within :data:`MAX_LENGTH` m, joint axes nonzero, ``lower <= upper``, effort, velocity
   and damping ``>= 0`` (a negative damping feeds energy into the arm);
3. :func:`parse_urdf`: Pinocchio's parser with urdfdom's stderr captured (Python's fault handler pointed at
   the real stderr meanwhile, so a crash still reports), then :func:`check_parsed_inertias`: each moving
   body's spatial inertia as parsed must equal the one the XML describes (its links merged through fixed
   joints, computed here from the XML), and whatever urdfdom printed is an error (a value it could not read)
   or a :class:`~comanip.exceptions.ComanipWarning`.

Unphysical inertias (a principal moment negative or more than the sum of the other two) and a joint that
moves no mass are refused later, by :class:`comanip.model.PlanarArm`, on the bodies as Pinocchio merged them.
"""

from __future__ import annotations

import contextlib
import faulthandler
import math
import os
import re
import sys
import tempfile
import threading
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from dataclasses import dataclass
from xml.parsers import expat

import numpy as np
import pinocchio as pin

from comanip.exceptions import ComanipWarning, InvalidInertia, InvalidURDFValue, MalformedURDF, URDFTooLarge

__all__ = [
    "MAX_DEPTH",
    "MAX_ELEMENTS",
    "MAX_INERTIA",
    "MAX_JOINTS",
    "MAX_LENGTH",
    "MAX_LINKS",
    "MAX_MASS",
    "MAX_MOVING_JOINTS",
    "MAX_URDF_BYTES",
    "check_parsed_inertias",
    "check_urdf_values",
    "parse_urdf",
    "screen_urdf",
    "urdf_tree",
]

#: moving (non-fixed) joints: Pinocchio's Data takes ≈ 0.1 GB at 64, 1.1 GB at 256, 12 GB at 512 (measured).
#: The scaling benchmark's largest chain has 33 (32 active joints and the load's).
MAX_MOVING_JOINTS = 64
#: ``<joint>`` elements, fixed ones included (example-robot-data's largest robots have about 130).
MAX_JOINTS = 256
#: ``<link>`` elements.
MAX_LINKS = 256
#: XML elements of any kind (example-robot-data's largest URDF has about 3,900).
MAX_ELEMENTS = 100_000
#: levels of nested elements (a URDF needs about 7; urdfdom's XML parser stops at 500).
MAX_DEPTH = 100
#: size of the URDF text [bytes of UTF-8] (a large URDF is about 1 MB).
MAX_URDF_BYTES = 16 * 2**20
#: [kg] the largest mass of one link.
MAX_MASS = 1e6
#: [kg·m²] the largest magnitude of one inertia component.
MAX_INERTIA = 1e9
#: [m] the largest magnitude of one coordinate of an origin.
MAX_LENGTH = 1e3

_DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NOT_A_NUMBER = "not a number: write a plain decimal number, '.' as the decimal point and no unit (e.g. 8.53)"
_CAPTURE_LOCK = threading.Lock()  # fd 2 is the process's: one capture at a time, or a thread restores another's
_INERTIA_KEYS = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
_MOVING = frozenset({"revolute", "continuous", "prismatic", "floating", "planar"})


# --------------------------------------------------------------------------- #
# 1. before any tree is built                                                  #
# --------------------------------------------------------------------------- #
class _DoctypeFound(Exception):
    pass


def urdf_tree(xml: str, source: str) -> ET.Element:
    """The XML tree of the URDF text ``xml``; :class:`MalformedURDF` naming ``source`` on an XML syntax error."""
    try:
        return ET.fromstring(xml)
    except ET.ParseError as e:
        raise MalformedURDF(source, f"XML syntax error: {e}") from e


def screen_urdf(xml: str, source: str) -> None:
    """Refuse a URDF text beyond comanip's size limits or with a DOCTYPE, in one streaming pass (no tree).

    Raises:
        URDFTooLarge: beyond one of the ``MAX_*`` limits of this module (the message names the count and the
            limit).
        MalformedURDF: a DOCTYPE declaration (DOCTYPEs and entities are not supported), or an XML syntax error.
    """
    size = len(xml.encode("utf-8", errors="surrogatepass")) if len(xml) * 4 > MAX_URDF_BYTES else len(xml)
    if size > MAX_URDF_BYTES:
        raise URDFTooLarge(source, "bytes", size, MAX_URDF_BYTES)
    counts = {"moving": 0, "joint": 0, "link": 0, "elements": 0}
    depth = 0
    deepest = 0

    def start(name: str, attrs: dict[str, str]) -> None:
        nonlocal depth, deepest
        depth += 1
        deepest = max(deepest, depth)
        counts["elements"] += 1
        if depth == 2 and name in ("joint", "link"):  # urdfdom reads the root's children only
            counts[name] += 1
            if name == "joint" and attrs.get("type") in _MOVING:
                counts["moving"] += 1

    def end(name: str) -> None:
        nonlocal depth
        depth -= 1

    def doctype(*args: object) -> None:
        raise _DoctypeFound

    parser = expat.ParserCreate()
    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.StartDoctypeDeclHandler = doctype
    try:
        parser.Parse(xml, True)
    except _DoctypeFound:
        raise MalformedURDF(
            source,
            f"it has a DOCTYPE declaration (line {parser.CurrentLineNumber}): DOCTYPEs and the entities they "
            "define are not supported (Python's XML parser expands an entity, urdfdom's takes it literally, "
            "so the two would read different names or values); remove the <!DOCTYPE ...> and write the values "
            "out",
        ) from None
    except expat.ExpatError as e:
        raise MalformedURDF(source, f"XML syntax error: {e}") from None
    for key, what, limit in (
        ("moving", "moving joints (revolute, continuous, prismatic, planar or floating)", MAX_MOVING_JOINTS),
        ("joint", "<joint> elements", MAX_JOINTS),
        ("link", "<link> elements", MAX_LINKS),
        ("elements", "XML elements", MAX_ELEMENTS),
    ):
        if counts[key] > limit:
            raise URDFTooLarge(source, what, counts[key], limit)
    if deepest > MAX_DEPTH:
        raise URDFTooLarge(source, "levels of nested elements", deepest, MAX_DEPTH)


# --------------------------------------------------------------------------- #
# 2. the numbers as written                                                    #
# --------------------------------------------------------------------------- #
def _number(text: str | None, source: str, element: str, attribute: str) -> float:
    if text is None:
        raise InvalidURDFValue(source, element, attribute, None, "write it (a decimal number)")
    if not _DECIMAL.fullmatch(text):
        raise InvalidURDFValue(source, element, attribute, text, _NOT_A_NUMBER)
    value = float(text)
    if not math.isfinite(value):
        raise InvalidURDFValue(source, element, attribute, text, "out of the range of a double")
    return value


def _vector3(text: str | None, source: str, element: str, attribute: str, default: str = "0 0 0") -> np.ndarray:
    text = default if text is None else text
    parts = text.split()
    if len(parts) != 3:
        raise InvalidURDFValue(source, element, attribute, text, "three numbers separated by spaces")
    for p in parts:
        if not _DECIMAL.fullmatch(p):
            raise InvalidURDFValue(source, element, attribute, text, f"{p!r} is {_NOT_A_NUMBER}")
    v = np.array([float(p) for p in parts])
    if not np.all(np.isfinite(v)):
        raise InvalidURDFValue(source, element, attribute, text, "out of the range of a double")
    return v


def _origin(el: ET.Element | None, source: str, element: str, where: str) -> pin.SE3:
    """The placement an ``<origin xyz rpy>`` child of ``el`` describes (identity when there is none)."""
    o = None if el is None else el.find("origin")
    if o is None:
        return pin.SE3.Identity()
    xyz = _vector3(o.get("xyz"), source, element, f"<{where}origin xyz>")
    if np.max(np.abs(xyz)) > MAX_LENGTH:
        raise InvalidURDFValue(source, element, f"<{where}origin xyz>", o.get("xyz"),
                               f"coordinates [m] at most {MAX_LENGTH:g} in magnitude")
    rpy = _vector3(o.get("rpy"), source, element, f"<{where}origin rpy>")
    return pin.SE3(pin.rpy.rpyToMatrix(*rpy), xyz)


@dataclass(frozen=True)
class _Inertial:
    """A rigid body's mass [kg], centre of mass ``com`` [m] and rotational inertia ``rot`` about it [kg·m²],
    in some frame."""

    mass: float
    com: np.ndarray
    rot: np.ndarray

    def moved(self, placement: pin.SE3) -> _Inertial:
        """The same body in the frame where ``placement`` places this one's frame."""
        r = np.asarray(placement.rotation)
        return _Inertial(self.mass, r @ self.com + np.asarray(placement.translation), r @ self.rot @ r.T)

    def matrix(self) -> np.ndarray:
        """The 6 × 6 spatial inertia, (linear, angular) order: [[m 1, −m [c]×], [m [c]×, I_c − m [c]×²]]."""
        s = np.array([[0.0, -self.com[2], self.com[1]], [self.com[2], 0.0, -self.com[0]],
                      [-self.com[1], self.com[0], 0.0]])
        m = self.mass
        return np.block([[m * np.eye(3), -m * s], [m * s, self.rot - m * s @ s]])


def _link_inertia(link: ET.Element, source: str) -> _Inertial | None:
    """The link's inertia in its own frame, as written (None without ``<inertial>``)."""
    inertial = link.find("inertial")
    if inertial is None:
        return None
    element = f"link {link.get('name')!r}"
    placement = _origin(inertial, source, element, "inertial><")
    mass_el = inertial.find("mass")
    mass = _number(None if mass_el is None else mass_el.get("value"), source, element, "<mass value>")
    if mass > MAX_MASS:
        assert mass_el is not None  # _number refused a missing one
        raise InvalidURDFValue(source, element, "<mass value>", mass_el.get("value"),
                               f"a mass [kg] in [0, {MAX_MASS:g}]")
    inertia_el = inertial.find("inertia")
    values = {}
    for key in _INERTIA_KEYS:
        text = None if inertia_el is None else inertia_el.get(key)
        values[key] = _number(text, source, element, f"<inertia {key}>")
        if abs(values[key]) > MAX_INERTIA:
            raise InvalidURDFValue(source, element, f"<inertia {key}>", text,
                                   f"an inertia component [kg·m²] of at most {MAX_INERTIA:g} in magnitude")
    v = values
    rot = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]], [v["ixz"], v["iyz"], v["izz"]]])
    if mass < 0.0:  # refused here: Pinocchio's sum of a body's links goes wrong with it
        raise InvalidInertia(str(link.get("name")), mass, np.linalg.eigvalsh(rot))
    # written about the centre of mass in the <inertial><origin> frame
    return _Inertial(mass, np.zeros(3), rot).moved(placement)


def _check_joint(joint: ET.Element, source: str) -> pin.SE3:
    element = f"joint {joint.get('name')!r}"
    placement = _origin(joint, source, element, "")
    kind = joint.get("type")
    axis = joint.find("axis")
    if axis is not None and kind not in ("fixed", "floating", "planar"):
        a = _vector3(axis.get("xyz"), source, element, "<axis xyz>", default="1 0 0")
        if not np.any(a):
            raise InvalidURDFValue(source, element, "<axis xyz>", axis.get("xyz"), "a nonzero direction")
    limit = joint.find("limit")
    if limit is not None:
        for key in ("effort", "velocity"):
            if limit.get(key) is not None and _number(limit.get(key), source, element, f"<limit {key}>") < 0.0:
                raise InvalidURDFValue(source, element, f"<limit {key}>", limit.get(key), "a limit >= 0")
        lower = _number(limit.get("lower", "0"), source, element, "<limit lower>")
        upper = _number(limit.get("upper", "0"), source, element, "<limit upper>")
        if kind != "continuous" and lower > upper:
            raise InvalidURDFValue(
                source, element, "<limit lower>", limit.get("lower"),
                f"more than <limit upper> = {limit.get('upper')!r}: lower must be <= upper (swap them)",
            )
    dynamics = joint.find("dynamics")
    if dynamics is not None:
        if dynamics.get("damping") is not None:
            damping = _number(dynamics.get("damping"), source, element, "<dynamics damping>")
            if damping < 0.0:
                raise InvalidURDFValue(
                    source, element, "<dynamics damping>", dynamics.get("damping"),
                    "a viscous damping [N·m·s/rad] >= 0 (a negative damping feeds energy into the arm)",
                )
        if dynamics.get("friction") is not None:
            _number(dynamics.get("friction"), source, element, "<dynamics friction>")
    return placement


def check_urdf_values(root: ET.Element, source: str) -> None:
    """Check every number of ``root`` (the ``<robot>`` element) that enters the model; see the module docstring.

    Raises:
        InvalidURDFValue: the first value that is missing, not a plain decimal number, or out of its range
            (the message names the link or joint and the attribute).
    """
    for link in root.findall("link"):
        _link_inertia(link, source)
    for joint in root.findall("joint"):
        _check_joint(joint, source)


# --------------------------------------------------------------------------- #
# 3. the parse and the cross-check                                             #
# --------------------------------------------------------------------------- #
def _faulthandler_at_startup() -> bool:
    """Whether Python enabled its fault handler at start-up (``-X faulthandler`` or ``PYTHONFAULTHANDLER``),
    which then writes to fd 2."""
    if os.environ.get("PYTHONFAULTHANDLER") and not sys.flags.ignore_environment:
        return True
    argv = sys.orig_argv
    for i, arg in enumerate(argv[1:], start=1):
        if arg == "-Xfaulthandler" or (arg == "-X" and argv[i + 1 : i + 2] == ["faulthandler"]):
            return True
        if arg in ("-c", "-m") or not arg.startswith("-"):  # the interpreter's own options end here
            break
    return False


@contextlib.contextmanager
def _capture_stderr() -> Iterator[list[str]]:
    """Capture what C++ code writes to file descriptor 2 (urdfdom prints its reasons there).

    While fd 2 points at a temporary file, a fatal error's report would go into that file and vanish with
    the process; so for that time Python's fault handler writes to a duplicate of the real stderr. Its state
    is restored afterwards: off if it was off; on fd 2 if Python enabled it at start-up (``-X faulthandler``,
    ``PYTHONFAULTHANDLER``: it then writes to fd 2); untouched when a program enabled it on a file of its own
    (faulthandler cannot tell which file, and such a file is not fd 2, e.g. pytest's duplicate of it).
    """
    out: list[str] = []
    with contextlib.suppress(Exception):
        sys.stderr.flush()  # pending Python text goes to the real stderr, not into the capture
    try:
        saved = os.dup(2)
    except OSError:  # pragma: no cover - no real stderr
        yield out
        return
    was_enabled = faulthandler.is_enabled()
    take_over = not was_enabled or _faulthandler_at_startup()
    try:
        with tempfile.TemporaryFile(mode="w+b") as tmp:
            if take_over:
                faulthandler.enable(file=saved, all_threads=True)
            os.dup2(tmp.fileno(), 2)
            try:
                yield out
            finally:
                os.dup2(saved, 2)
                if take_over:
                    if was_enabled:
                        faulthandler.enable(file=2, all_threads=True)
                    else:
                        faulthandler.disable()
                tmp.seek(0)
                out.append(tmp.read().decode("utf-8", errors="replace"))
    finally:
        os.close(saved)


def _urdfdom_messages(text: str) -> tuple[list[str], list[str]]:
    """urdfdom's (console_bridge's) errors and the other lines it printed, without the "at line" lines (control
    characters such as a tab it quotes shown escaped)."""
    errors, others = [], []
    for line in text.splitlines():
        s = "".join(c if c.isprintable() else repr(c)[1:-1] for c in line.strip())
        if not s or s.startswith("at line"):
            continue
        if s.startswith("Error:"):
            errors.append(s[len("Error:"):].strip())
        elif s.startswith("Warning:"):
            others.append(s[len("Warning:"):].strip())
        else:
            others.append(s)
    return errors, others


def parse_urdf(xml: str, source: str, root: ET.Element) -> pin.Model:
    """Pinocchio's model of the URDF text ``xml`` (already screened and checked), cross-checked with ``root``.

    Raises:
        MalformedURDF: urdfdom refused the text, or printed an error while loading it (a value it could not
            read: the robot it built would be wrong); the message carries urdfdom's reason.
        InvalidURDFValue: a body's inertia as parsed differs from the XML's (names the link and attribute).

    Warns:
        ComanipWarning: for each other message urdfdom printed (e.g. an undefined material).
    """
    with _CAPTURE_LOCK, _capture_stderr() as err:
        try:
            model = pin.buildModelFromXML(xml)
        except (ValueError, RuntimeError) as e:
            failure: Exception | None = e
        else:
            failure = None
    errors, others = _urdfdom_messages(err[0] if err else "")
    if failure is not None:
        raise MalformedURDF(source, "; ".join(errors or others) or str(failure)) from failure
    check_parsed_inertias(model, root, source, urdfdom_errors=errors)
    if errors:
        raise MalformedURDF(source, "; ".join(errors) + " (urdfdom went on without that value, so the model "
                            "it built is not the robot written)")
    for message in others:
        warnings.warn(f"urdfdom, reading {source}: {message}", ComanipWarning, stacklevel=4)
    return model


def _bodies(root: ET.Element) -> dict[str, list[tuple[str, pin.SE3]]]:
    """For each joint name, the links rigidly attached to its child link (through fixed joints), each with its
    placement in the child link's frame (the joint's frame)."""
    children: dict[str, list[ET.Element]] = {}
    for j in root.findall("joint"):
        parent = j.find("parent")
        if parent is not None:
            children.setdefault(parent.get("link", ""), []).append(j)
    out: dict[str, list[tuple[str, pin.SE3]]] = {}
    for j in root.findall("joint"):
        if j.get("type") == "fixed":
            continue
        child = j.find("child")
        if child is None:
            continue
        members: list[tuple[str, pin.SE3]] = []
        stack = [(child.get("link", ""), pin.SE3.Identity())]
        seen: set[str] = set()
        while stack:
            name, placement = stack.pop()
            if name in seen:  # a loop: urdfdom refuses it; do not follow it here
                continue
            seen.add(name)
            members.append((name, placement))
            for fj in children.get(name, []):
                fchild = fj.find("child")
                if fj.get("type") == "fixed" and fchild is not None:
                    stack.append((fchild.get("link", ""), placement * _origin(fj, "", "", "")))
        out[j.get("name", "")] = members
    return out


def check_parsed_inertias(model: pin.Model, root: ET.Element, source: str, *,
                          urdfdom_errors: list[str] | tuple[str, ...] = ()) -> None:
    """Refuse a model whose bodies' inertias differ from the URDF's ``root`` as written.

    Pinocchio merges the links rigidly attached to a moving joint's child link into one body: the expected
    body is ``Σ_k X_k*(I_k)``, the links' spatial inertias (mass, centre of mass, rotational inertia about
    it, read from the XML here) moved to the joint's frame. Each body's 6 × 6 spatial inertia matrix must equal
    that sum to 1e-9 of its largest entry.

    Raises:
        InvalidURDFValue: names the link(s) and the attribute (mass, inertial origin or inertia) that differ,
            with ``urdfdom_errors`` (what urdfdom printed) as the likely reason.
    """
    links = {el.get("name", ""): el for el in root.findall("link")}
    for jname, members in _bodies(root).items():
        if not model.existJointName(jname):
            continue
        parsed = model.inertias[model.getJointId(jname)]
        moved = []
        for name, placement in members:
            inertia = _link_inertia(links[name], source) if name in links else None
            if inertia is not None:
                moved.append((name, inertia.moved(placement)))
        expected = sum((i.matrix() for _, i in moved), np.zeros((6, 6)))
        got = np.asarray(parsed.matrix())
        scale = max(1.0, float(np.max(np.abs(expected))))
        if np.all(np.isfinite(got)) and np.max(np.abs(got - expected)) <= 1e-9 * scale:
            continue
        names = [name for name, _ in moved] or [name for name, _ in members]
        element = f"link {names[0]!r}" if len(names) == 1 else (
            f"links {', '.join(repr(n) for n in names)} (merged by fixed joints into the body of {jname!r})")
        mass = float(expected[0, 0])
        if not abs(float(parsed.mass) - mass) <= 1e-9 * max(1.0, abs(mass)):
            attribute, read = "<mass value>", f"mass {float(parsed.mass):.6g} kg, {mass:.6g} kg written"
            if float(parsed.mass) == 0.0 and not np.any(got):
                attribute = "<inertial>"
                read = f"no inertia at all, {mass:.6g} kg written"
        elif not np.max(np.abs(got[3:, :3] - expected[3:, :3])) <= 1e-9 * scale:
            attribute, read = "<inertial><origin xyz>", "another centre of mass than written"
        else:
            attribute, read = "<inertia>", "another rotational inertia than written"
        why = f"; urdfdom: {'; '.join(urdfdom_errors)}" if urdfdom_errors else ""
        raise InvalidURDFValue(
            source, element, attribute, None,
            f"Pinocchio's model has {read}{why}. Write plain decimal numbers separated by single spaces",
            found="was not read as written",
        )
