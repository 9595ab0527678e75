"""Building and checking an arm's Pinocchio model: the URDF text prepared for Pinocchio, the locked joints, and
every check that refuses what comanip does not support (each error names the problem and the fix, see
:mod:`comanip.exceptions`). :class:`comanip.model.PlanarArm` runs them in this order when it is built.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence

import numpy as np
import pinocchio as pin

from comanip.exceptions import (
    FrameNotFound,
    GravityOutOfPlane,
    HandleMovesWithPassiveJoint,
    InvalidInertia,
    InvalidParameter,
    InvalidURDFValue,
    JointNotFound,
    MalformedURDF,
    NonParallelAxes,
    NoPassiveJoint,
    SeveralPassiveJoints,
    UnsupportedJoint,
)
from comanip.model.plane import Plane, readonly
from comanip.model.urdf import check_urdf_values, screen_urdf, urdf_tree

__all__ = [
    "body_name",
    "check_handle_independent_of_passive",
    "check_inertias",
    "check_joint_kinds",
    "check_joint_values",
    "compute_plane",
    "find_handle",
    "find_passive",
    "prepare_urdf_xml",
    "reduce_model",
]

PARALLEL_TOL = 1e-9  # |sin| of the angle between a joint axis and the plane's normal
GRAVITY_TOL = 1e-9  # |sin| of the angle between gravity and the plane
HANDLE_TOL = 1e-9  # [m] motion of the handle allowed when only the passive joint moves


JOINT_KINDS = {
    "P": "prismatic",
    "PrismaticUnaligned": "prismatic",
    "Planar": "planar",
    "FreeFlyer": "floating",
    "Spherical": "spherical",
    "SphericalZYX": "spherical",
    "Translation": "a translation joint",
    "H": "helical",
    "Helical": "helical",
    "Mimic": "a mimic joint",
    "Composite": "a composite joint",
    "Universal": "a universal joint",
    "Ellipsoid": "an ellipsoid joint",
}



def prepare_urdf_xml(xml: str, source: str) -> tuple[str, ET.Element]:
    """Screen and check the URDF text (:mod:`comanip.model.urdf`) and turn continuous joints into unbounded
    revolute ones (so that q is angles). Returns the text for Pinocchio and the XML tree as written."""
    if not isinstance(xml, str):
        raise MalformedURDF(source, f"the URDF must be text (str), not {type(xml).__name__}")
    screen_urdf(xml, source)
    root = urdf_tree(xml, source)
    if root.tag != "robot":
        raise MalformedURDF(source, f"the root element is <{root.tag}>, not <robot>")
    check_urdf_values(root, source)
    if not any(j.get("type") == "continuous" for j in root.iter("joint")):
        return xml, root
    prepared = ET.fromstring(xml)  # a copy to edit; root stays as written
    for joint in prepared.iter("joint"):
        if joint.get("type") == "continuous":
            joint.set("type", "revolute")
            lim = joint.find("limit")
            if lim is None:
                lim = ET.SubElement(joint, "limit")
                lim.set("effort", "0")
                lim.set("velocity", "0")
            lim.set("lower", "-1e10")
            lim.set("upper", "1e10")
    return ET.tostring(prepared, encoding="unicode"), root




def reduce_model(
    model: pin.Model, lock: Sequence[str], q_lock: Mapping[str, float] | Sequence[float] | None
) -> pin.Model:
    """``model`` with the joints ``lock`` locked at ``q_lock`` (Pinocchio's reduced model; the neutral
    configuration where ``q_lock`` gives nothing)."""
    if isinstance(lock, str):
        lock = [n.strip() for n in lock.split(",") if n.strip()]
    if not lock:
        return model
    names = [model.names[i] for i in range(1, model.njoints)]
    ids = []
    for name in lock:
        if not model.existJointName(name):
            raise JointNotFound(name, names, role="joint to lock")
        ids.append(model.getJointId(name))
    q_ref = pin.neutral(model)
    if isinstance(q_lock, Mapping):
        for name, value in q_lock.items():
            if name not in lock:
                raise InvalidParameter(
                    f"q_lock[{name!r}]", value, f"only locked joints take a value; locked are {list(lock)}"
                )
            jid = model.getJointId(name)
            j = model.joints[jid]
            if j.nq != 1:
                raise InvalidParameter(
                    f"q_lock[{name!r}]", value, "a value by name is only for one-coordinate joints; "
                    "pass the whole configuration vector instead"
                )
            q_ref[j.idx_q] = float(value)
    elif q_lock is not None:
        q_ref = np.asarray(q_lock, dtype=float)
        if q_ref.shape != (model.nq,):
            raise InvalidParameter("q_lock", q_lock, f"a configuration vector of size nq = {model.nq}")
    return pin.buildReducedModel(model, ids, q_ref)

def check_joint_kinds(model: pin.Model) -> None:
    """Refuse every joint but a revolute one (:class:`~comanip.exceptions.UnsupportedJoint` says which and why)."""
    for i in range(1, model.njoints):
        short = model.joints[i].shortname()
        kind = short.removeprefix("JointModel")
        if re.fullmatch(r"R[XYZ]|RevoluteUnaligned", kind):
            continue
        if re.fullmatch(r"RUB[XYZ]|RevoluteUnboundedUnaligned", kind):
            raise UnsupportedJoint(
                model.names[i], "continuous (two coordinates, cos and sin) in a model built outside "
                "comanip; load the URDF with PlanarArm.from_urdf, which treats it as unbounded revolute"
            )
        base = re.sub(r"[XYZ]$", "", kind)
        desc = JOINT_KINDS.get(base) or JOINT_KINDS.get(kind) or f"of kind {kind}"
        raise UnsupportedJoint(model.names[i], desc)

def check_joint_values(model: pin.Model, source: str) -> None:
    """Refuse a negative or non-finite damping and a lower limit above the upper one."""
    # a URDF's values were checked as written (comanip.model.urdf); these guard a model built elsewhere
    for i in range(1, model.njoints):
        j = model.joints[i]
        for k in range(j.idx_v, j.idx_v + j.nv):
            d = float(model.damping[k])
            if not d >= 0.0 or not np.isfinite(d):
                raise InvalidURDFValue(source, f"joint {model.names[i]!r}", "<dynamics damping>", d,
                                       "a finite viscous damping [N·m·s/rad] >= 0")
        for k in range(j.idx_q, j.idx_q + j.nq):
            lo, hi = float(model.lowerPositionLimit[k]), float(model.upperPositionLimit[k])
            if lo > hi:
                raise InvalidURDFValue(source, f"joint {model.names[i]!r}", "<limit lower>", lo,
                                       f"more than <limit upper> = {hi!r}: lower must be <= upper")

def find_passive(model: pin.Model, passive: str | None) -> int:
    """The passive joint's index (model order): ``passive`` by name, else the one joint of effort limit 0."""
    names = tuple(model.names[i] for i in range(1, model.njoints))
    if passive is not None:
        if not model.existJointName(passive) or passive == "universe":
            raise JointNotFound(passive, names, role="passive joint")
        return model.joints[model.getJointId(passive)].idx_v
    zero = [names[i] for i in range(len(names)) if model.effortLimit[model.joints[i + 1].idx_v] == 0.0]
    if not zero:
        raise NoPassiveJoint(names)
    if len(zero) > 1:
        raise SeveralPassiveJoints(zero)
    return model.joints[model.getJointId(zero[0])].idx_v

def find_handle(model: pin.Model, handle: str, offset: Sequence[float] | None) -> int:
    """The interaction frame's id: ``handle``, or a frame added ``offset`` [m] from it in its own axes."""
    if not model.existFrame(handle):
        raise FrameNotFound(handle, [f.name for f in model.frames])
    fid = model.getFrameId(handle)
    if offset is None:
        return fid
    off = np.asarray(offset, dtype=float)
    if off.shape != (3,) or not np.all(np.isfinite(off)):
        raise InvalidParameter("handle_offset", offset, "three finite coordinates [m] in the handle frame")
    parent = model.frames[fid]
    placement = parent.placement * pin.SE3(np.eye(3), off)
    name = f"{handle}_offset"
    frame = pin.Frame(name, parent.parentJoint, fid, placement, pin.FrameType.OP_FRAME)
    return model.addFrame(frame)

def check_inertias(model: pin.Model, data: pin.Data) -> None:
    """Refuse an unphysical body inertia, a joint that moves no mass, and a singular mass matrix."""
    # Pinocchio merges fixed links into their moving parent: check each moving body as loaded.
    spectra = []
    for i in range(1, model.njoints):
        inertia = model.inertias[i]
        rot = np.asarray(inertia.inertia)  # about the centre of mass
        ev = np.linalg.eigvalsh(0.5 * (rot + rot.T))
        spectra.append(ev)
        # A point mass (zero rotational inertia) is allowed; the principal moments must be >= 0 and
        # satisfy the triangle inequality to be physical.
        tol = 1e-12 * max(1.0, float(np.max(np.abs(ev))))
        if inertia.mass < 0.0 or ev[0] < -tol or ev[0] + ev[1] < ev[2] - tol:
            raise InvalidInertia(body_name(model, i), inertia.mass, ev)
    for i in range(1, model.njoints):
        # a massless body is fine when mass moves beyond it; a joint that moves no mass at all is not
        if sum(float(model.inertias[j].mass) for j in model.subtrees[i]) <= 0.0:
            raise InvalidInertia(body_name(model, i), model.inertias[i].mass, spectra[i - 1])
    m0 = pin.crba(model, data, pin.neutral(model))
    try:
        np.linalg.cholesky(0.5 * (m0 + m0.T))
    except np.linalg.LinAlgError as e:
        raise InvalidInertia("(whole arm: M(q) is singular)", pin.computeTotalMass(model),
                             np.linalg.eigvalsh(0.5 * (m0 + m0.T))) from e

def body_name(model: pin.Model, joint_id: int) -> str:
    """The name of the body a joint moves (its BODY frame), else the joint's."""
    for f in model.frames:
        if f.type == pin.FrameType.BODY and f.parentJoint == joint_id:
            return f.name
    return model.names[joint_id]

def compute_plane(model: pin.Model, data: pin.Data) -> Plane:
    """The motion plane: the joints' common axis as normal, ``e2`` against gravity (refused when an axis is not
    parallel to the first one or gravity is out of the plane)."""
    q0 = pin.neutral(model)
    pin.computeJointJacobians(model, data, q0)
    axes = []
    for i in range(1, model.njoints):
        col = data.J[3:, model.joints[i].idx_v]
        axes.append(col / np.linalg.norm(col))
    normal = axes[0]
    for i, axis in enumerate(axes[1:], start=2):
        if np.linalg.norm(np.cross(axis, normal)) > PARALLEL_TOL:
            raise NonParallelAxes(model.names[i], axis, normal, reference=model.names[1])
    g = np.asarray(model.gravity.linear, dtype=float)
    gn = float(np.linalg.norm(g))
    if gn > 0.0:
        sin_out = abs(float(g @ normal)) / gn
        if sin_out > GRAVITY_TOL:
            raise GravityOutOfPlane(g, normal, np.degrees(np.arcsin(min(1.0, sin_out))))
        e2 = -g / gn
    else:
        # no gravity: any in-plane basis; take the world axis most orthogonal to the normal
        k = int(np.argmin(np.abs(normal)))
        e2 = np.eye(3)[k] - normal[k] * normal
        e2 /= np.linalg.norm(e2)
    e1 = np.cross(e2, normal)
    pin.forwardKinematics(model, data, q0)
    origin = np.array(data.oMi[1].translation, dtype=float)
    basis = np.column_stack([e1, e2])
    return Plane(readonly(origin), readonly(e1), readonly(e2), readonly(normal), readonly(basis))

def check_handle_independent_of_passive(model: pin.Model, data: pin.Data, passive: int, handle_id: int) -> None:
    """Refuse an interaction frame that moves when only the passive joint does (``passive``: its index)."""
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = rng.uniform(-np.pi, np.pi, model.nq)
        positions = []
        for qp in (0.0, 1.0, 2.5):
            q[passive] = qp
            pin.framesForwardKinematics(model, data, q)
            positions.append(np.array(data.oMf[handle_id].translation))
        if max(np.linalg.norm(p - positions[0]) for p in positions) > HANDLE_TOL:
            raise HandleMovesWithPassiveJoint(
                model.frames[handle_id].name, model.names[passive + 1]
            )
