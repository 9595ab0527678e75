"""Errors raised by comanip.

Every error derives from :class:`ComanipError`, carries the offending values as
fields, and its message says what is wrong *and* how to fix it. Third-party
exceptions (Pinocchio, urdfdom, python-control) are caught at the boundary and
re-raised as one of these, chained with ``raise ... from``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

__all__ = [
    "ComanipError",
    "ComanipWarning",
    "ControllabilityError",
    "DivergenceError",
    "FrameNotFound",
    "GravityOutOfPlane",
    "HandleMovesWithPassiveJoint",
    "InvalidInertia",
    "InvalidParameter",
    "InvalidURDFValue",
    "JointNotFound",
    "MalformedURDF",
    "NoPassiveJoint",
    "NonParallelAxes",
    "OutputPathError",
    "SeveralPassiveJoints",
    "URDFFileNotFound",
    "URDFTooLarge",
    "UnsupportedJoint",
]


def _names(names: Sequence[str], limit: int = 30) -> str:
    shown = ", ".join(repr(n) for n in list(names)[:limit])
    if len(names) > limit:
        shown += f", … ({len(names) - limit} more)"
    return shown or "(none)"


class ComanipError(Exception):
    """Base class of every error raised by comanip."""


class ComanipWarning(UserWarning):
    """Something comanip accepted but the user should know (a default taken, a margin that is thin)."""


# --------------------------------------------------------------------------- #
# Robot description                                                            #
# --------------------------------------------------------------------------- #
class URDFFileNotFound(ComanipError, FileNotFoundError):
    """The URDF path does not point to a readable file; ``shipped`` lists the robots a name may stand for."""

    def __init__(self, path: str, shipped: Sequence[str] = ()) -> None:
        self.path = str(path)
        self.shipped = tuple(shipped)
        names = f", name a shipped robot ({', '.join(self.shipped)})" if self.shipped else ""
        super().__init__(
            f"URDF file not found: {self.path!r}. Check the path (relative paths are resolved from the "
            f"current directory){names}, or pass the URDF text itself with PlanarArm.from_xml(...)."
        )


class MalformedURDF(ComanipError, ValueError):
    """The URDF could not be parsed; ``reason`` is urdfdom's own explanation."""

    def __init__(self, source: str, reason: str) -> None:
        self.source = source
        self.reason = reason.strip() or "(the parser gave no reason)"
        super().__init__(
            f"malformed URDF {source}: {self.reason}. Fix the XML (check it with `check_urdf` from "
            f"liburdfdom-tools, or `comanip check FILE`) and load it again."
        )


class URDFTooLarge(ComanipError):
    """A robot description beyond comanip's documented size, refused before it is parsed.

    ``what`` is what was counted (``"moving joints"``, ``"<link> elements"``, ``"bytes"``, ...), ``count`` how
    many there are (for a file, at least that many), ``limit`` the most comanip accepts.
    """

    def __init__(self, source: str, what: str, count: int, limit: int) -> None:
        self.source = source
        self.what = what
        self.count = int(count)
        self.limit = int(limit)
        super().__init__(
            f"URDF {source} is too large: {self.count:,} {what}, at most {self.limit:,} accepted (comanip is made "
            "for planar arms with a few joints, and refuses larger descriptions before parsing them). Keep only "
            "the planar arm and its load in the URDF."
        )


class InvalidURDFValue(ComanipError, ValueError):
    """A number written in the URDF is missing, not a number, or outside its physical range.

    ``element`` names the link or joint (``"link 'boom'"``), ``attribute`` the attribute as written
    (``"<inertia iyy>"``), ``value`` the text found (None when missing), ``expected`` the valid range;
    ``found`` replaces "= value" in the message (e.g. "was not read as written").
    """

    def __init__(self, source: str, element: str, attribute: str, value: object, expected: str,
                 found: str | None = None) -> None:
        self.source = source
        self.element = element
        self.attribute = attribute
        self.value = value
        self.expected = expected
        if found is not None:
            pass
        elif value is None:
            found = "is missing"
        else:
            shown = repr(value) if len(repr(value)) <= 60 else repr(value)[:57] + "..."
            found = f"= {shown}"
        super().__init__(f"invalid URDF {source}: {element} {attribute} {found}: {expected}. Fix it in the URDF.")


class JointNotFound(ComanipError, KeyError):
    """A joint name does not exist in the model."""

    def __init__(self, name: str, valid: Sequence[str], role: str = "joint") -> None:
        self.name = name
        self.valid = tuple(valid)
        self.role = role
        super().__init__(f"unknown {role} {name!r}; valid joint names are: {_names(self.valid)}.")

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0])


class FrameNotFound(ComanipError, KeyError):
    """A frame name does not exist in the model."""

    def __init__(self, name: str, valid: Sequence[str]) -> None:
        self.name = name
        self.valid = tuple(valid)
        super().__init__(
            f"unknown frame {name!r}; valid frame names (links, joints, fixed frames) are: "
            f"{_names(self.valid)}."
        )

    def __str__(self) -> str:
        return str(self.args[0])


class NoPassiveJoint(ComanipError):
    """No joint could be identified as the passive (load) joint."""

    def __init__(self, joints: Sequence[str]) -> None:
        self.joints = tuple(joints)
        super().__init__(
            "no passive joint: no revolute joint has effort=\"0\" in its <limit>. Name the load's joint "
            f"with passive=NAME (--passive NAME), one of: {_names(self.joints)}, or set effort=\"0\" on it "
            "in the URDF."
        )


class SeveralPassiveJoints(ComanipError):
    """More than one joint looks passive; the model supports exactly one."""

    def __init__(self, candidates: Sequence[str]) -> None:
        self.candidates = tuple(candidates)
        super().__init__(
            f"several joints have effort=\"0\" and could be the passive joint: {_names(self.candidates)}. "
            "comanip supports exactly one passive joint: name it with passive=NAME (--passive NAME); "
            "the other zero-effort joints are then treated as active (unlimited effort), or lock them "
            "with lock=[...] (--lock)."
        )


class UnsupportedJoint(ComanipError):
    """A joint of a kind comanip cannot handle (prismatic, planar, floating, ...)."""

    def __init__(self, joint: str, kind: str) -> None:
        self.joint = joint
        self.kind = kind
        super().__init__(
            f"joint {joint!r} is {kind}: only revolute (or continuous) joints about parallel axes are "
            f"supported. Lock it at a reference configuration with lock=[{joint!r}] (--lock {joint}), "
            "or remove it from the URDF."
        )


class NonParallelAxes(ComanipError):
    """The joint axes are not all parallel, so the arm does not move in one plane."""

    def __init__(self, joint: str, axis: Iterable[float], normal: Iterable[float], reference: str = "") -> None:
        self.joint = joint
        self.axis = tuple(float(a) for a in axis)
        self.normal = tuple(float(n) for n in normal)
        self.reference = reference
        ax = ", ".join(f"{a:+.3g}" for a in self.axis)
        nm = ", ".join(f"{n:+.3g}" for n in self.normal)
        first = f"the first joint {reference!r}" if reference else "the first joint"
        super().__init__(
            f"the joint axes are not parallel: joint {joint!r} turns about ({ax}) in the world, {first} about "
            f"({nm}), the motion plane's normal: the arm is not planar. Make the axes parallel in the URDF, or "
            f"lock the out-of-plane joints with lock=[...] (--lock {joint}) to obtain a planar sub-chain."
        )


class GravityOutOfPlane(ComanipError):
    """Gravity has a component along the plane's normal."""

    def __init__(self, gravity: Iterable[float], normal: Iterable[float], angle_deg: float) -> None:
        self.gravity = tuple(float(g) for g in gravity)
        self.normal = tuple(float(n) for n in normal)
        self.angle_deg = float(angle_deg)
        super().__init__(
            f"gravity {self.gravity} is {self.angle_deg:.3g}° out of the motion plane (normal "
            f"{self.normal}): a swinging load would leave the plane. Mount the arm so that its joint axes "
            "are horizontal (orthogonal to gravity), e.g. rotate the base joint's origin in the URDF."
        )


class HandleMovesWithPassiveJoint(ComanipError):
    """The interaction frame is carried by the passive joint."""

    def __init__(self, frame: str, passive: str) -> None:
        self.frame = frame
        self.passive = passive
        super().__init__(
            f"interaction frame {frame!r} moves with the passive joint {passive!r}: the operator's handle "
            "must sit on the actuated arm (its position may depend on the active joints only). Choose a "
            "frame attached to a link before the passive joint (handle=NAME, --handle NAME)."
        )


class InvalidInertia(ComanipError):
    """A link has a non-positive mass or a rotational inertia that is not positive-definite or not physical."""

    def __init__(self, link: str, mass: float, eigenvalues: Iterable[float]) -> None:
        self.link = link
        self.mass = float(mass)
        self.eigenvalues = tuple(float(e) for e in eigenvalues)
        ev = ", ".join(f"{e:.3g}" for e in self.eigenvalues)
        super().__init__(
            f"link {link!r} has mass {self.mass:.6g} kg and rotational inertia eigenvalues ({ev}) "
            "kg·m²: a moving body needs a mass > 0 (or heavier links beyond it), and a rotational inertia "
            "about its centre of mass that is positive (semi-)definite and physical, each principal moment at "
            "most the sum of the other two (a point mass has all three 0). Fix its <inertial> block."
        )


# --------------------------------------------------------------------------- #
# Parameters, control, simulation                                              #
# --------------------------------------------------------------------------- #
class InvalidParameter(ComanipError, ValueError):
    """A parameter is outside its valid range; ``expected`` states the valid range."""

    def __init__(self, name: str, value: object, expected: str) -> None:
        self.name = name
        self.value = value
        self.expected = expected
        super().__init__(f"invalid {name} = {value!r}: {expected}.")


class ControllabilityError(ComanipError):
    """The linearised model is not controllable, so no stabilising gain exists."""

    def __init__(self, where: str, rank: int, n: int, hint: str = "") -> None:
        self.where = where
        self.rank = int(rank)
        self.n = int(n)
        super().__init__(
            f"the linearised model at {where} is not controllable (controllability rank {rank} < {n}). "
            + (hint or "Move the operating point, or add damping at the passive joint.")
        )


class DivergenceError(ComanipError):
    """The simulation left the region where its results mean anything."""

    def __init__(self, time: float, state: Iterable[float], cause: str) -> None:
        self.time = float(time)
        self.state = tuple(float(s) for s in state)
        self.cause = cause
        st = ", ".join(f"{s:.4g}" for s in self.state)
        super().__init__(f"simulation diverged at t = {self.time:.4f} s, state = ({st}): {cause}")


class OutputPathError(ComanipError):
    """An output file (or directory) a command was asked to write cannot be written; refused before the run.

    ``option`` is how the user named it (``--out``, ``output.json (in my.toml)``), ``reason`` what is wrong.
    """

    def __init__(self, option: str, path: object, reason: str) -> None:
        self.option = option
        self.path = str(path)
        self.reason = reason
        super().__init__(f"cannot write {option} {self.path!r}: {reason}")
