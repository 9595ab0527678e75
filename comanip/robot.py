"""The model of a planar arm with one passive (load) joint, on top of Pinocchio.

A :class:`PlanarArm` owns one ``pinocchio.Model`` and its ``Data``. The joint
coordinates are the joint angles ``q ∈ Rⁿ`` in the model's order (continuous
joints are loaded as unbounded revolute joints so that ``q`` is always a plain
vector of angles). The dynamics it implements are

    M(q) q̈ + h(q, q̇) = S u − D q̇ + J(q)ᵀ F,

with ``h = C(q, q̇) q̇ + g(q)`` (Pinocchio's nonlinear effects), ``S`` the
selection of the active joints (the passive joint's torque is zero), ``D`` the
diagonal viscous damping of the URDF's ``<dynamics damping>``, ``J`` the
in-plane (2 × n) Jacobian of the interaction point and ``F`` the operator's
force at that point, expressed in the plane's basis ``(e1, e2)``.

Pinocchio's ``aba``/``rnea`` ignore damping; this class adds it everywhere it
matters (forward dynamics here, linearisation in :mod:`comanip.control`).
"""

from __future__ import annotations

import math
import os
import re
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from comanip.exceptions import (
    ComanipWarning,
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
    URDFFileNotFound,
    URDFTooLarge,
)
from comanip.urdf_checks import MAX_URDF_BYTES, check_urdf_values, parse_urdf, screen_urdf

__all__ = ["DEFAULT_RANGE", "MAX_RANGE_WIDTH", "Equilibrium", "PlanarArm", "Plane", "as_vector", "usable_range"]

DEFAULT_RANGE = (-math.pi, math.pi)  # [rad] a joint's range where its URDF limits give none
MAX_RANGE_WIDTH = 4.0 * math.pi  # [rad] wider limits bound nothing usable (a continuous joint is written ±1e10)

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_PARALLEL_TOL = 1e-9  # |sin| of the angle between a joint axis and the plane's normal
_GRAVITY_TOL = 1e-9  # |sin| of the angle between gravity and the plane
_HANDLE_TOL = 1e-9  # [m] motion of the handle allowed when only the passive joint moves

_JOINT_KINDS = {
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


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


def as_vector(x: ArrayLike, n: int, name: str, what: str) -> np.ndarray:
    """``x`` as a float64 vector of ``n`` numbers: a list, a tuple or an array (no copy when it already is one);
    with ``n == 1`` a plain number too.

    Raises:
        InvalidParameter: ``x`` is not ``n`` numbers; the message names the argument ``name`` and says what
            to pass (``what``: the quantity and its unit, e.g. "joint angles [rad], one per joint [...]").
    """
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is not None and a.ndim == 0 and n == 1:
        a = a.reshape(1)
    if a is None or a.shape != (n,):
        got = "" if a is None else f"; got shape {a.shape}"
        raise InvalidParameter(name, x, f"needs {n} value{'s' if n != 1 else ''}: {what} (a list, tuple or "
                               f"numpy array{got})")
    return a


@dataclass(frozen=True)
class Plane:
    """The motion plane: ``origin`` [m], in-plane orthonormal basis ``e1, e2`` and ``normal = e1 × e2``.

    ``e2`` points up (against gravity) when there is gravity; ``e1 = e2 × normal``.
    A world point ``p`` has in-plane coordinates ``(e1·(p − origin), e2·(p − origin))``.
    """

    origin: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    normal: np.ndarray
    basis: np.ndarray = field(repr=False)  # 3 × 2, columns e1, e2

    def to_plane(self, p: np.ndarray) -> np.ndarray:
        """In-plane coordinates [m] of the world point ``p`` (3,)."""
        return self.basis.T @ (as_vector(p, 3, "p", "a world point [m]") - self.origin)

    def vector_to_plane(self, v: np.ndarray) -> np.ndarray:
        """In-plane components of the world vector ``v`` (3,)."""
        return self.basis.T @ as_vector(v, 3, "v", "a world vector")

    def vector_to_world(self, v2: Sequence[float]) -> np.ndarray:
        """World vector (3,) of the in-plane vector ``v2`` (2,)."""
        return self.basis @ as_vector(v2, 2, "v2", "an in-plane vector (components along e1, e2)")


@dataclass(frozen=True)
class Equilibrium:
    """A static equilibrium with the load hanging still.

    Attributes:
        q: full configuration [rad].
        active_torque: torque [N·m] the active joints must supply to hold it (``g`` of the active rows).
        stiffness: ``∂²V/∂q_p²`` [N·m/rad] of the potential in the passive joint; > 0 means stable.
        stable: the passive joint sits at a minimum of the potential (a "potential well").
        passive_index: index of the passive joint in ``q``.
    """

    q: np.ndarray
    active_torque: np.ndarray
    stiffness: float
    stable: bool
    passive_index: int

    @property
    def q_passive(self) -> float:
        return float(self.q[self.passive_index])


def _prepare_urdf_xml(xml: str, source: str) -> tuple[str, ET.Element]:
    """Screen and check the URDF text (:mod:`comanip.urdf_checks`) and turn continuous joints into unbounded
    revolute ones (so that q is angles). Returns the text for Pinocchio and the XML tree as written."""
    if not isinstance(xml, str):
        raise MalformedURDF(source, f"the URDF must be text (str), not {type(xml).__name__}")
    screen_urdf(xml, source)
    try:
        root = ET.fromstring(xml)
    except ET.ParseError as e:
        raise MalformedURDF(source, f"XML syntax error: {e}") from e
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


def usable_range(lower: float, upper: float) -> tuple[float, float, bool]:
    """A joint's usable range ``(lower, upper, from_urdf)`` [rad] from its URDF limits: the rule every part of
    comanip applies (gain schedule, default start, workspace guard, ``comanip check``).

    The limits when they bound the joint — finite, ``upper > lower`` and at most :data:`MAX_RANGE_WIDTH` apart —
    with ``from_urdf`` True; else (zero or missing limits, a continuous joint) :data:`DEFAULT_RANGE` with
    ``from_urdf`` False: then the joint is unlimited, and (−π, π) is where the parts that need a finite range
    (the schedule's grid) place it.
    """
    lo, hi = float(lower), float(upper)
    if math.isfinite(lo) and math.isfinite(hi) and 0.0 < hi - lo <= MAX_RANGE_WIDTH:
        return lo, hi, True
    return DEFAULT_RANGE[0], DEFAULT_RANGE[1], False


class PlanarArm:
    """A planar arm with active revolute joints and exactly one passive joint carrying the load.

    Build it with :meth:`from_urdf` or :meth:`from_xml`. The passive joint is named, or found as the
    single joint whose URDF effort limit is 0; the interaction point ("handle") is a frame whose position
    depends on the active joints only. Joints outside the plane can be locked at a reference
    configuration (Pinocchio's reduced model).

    All arrays the object exposes are read-only; methods return fresh arrays.
    """

    def __init__(
        self,
        model: pin.Model,
        *,
        passive: str | None = None,
        handle: str = "handle",
        handle_offset: Sequence[float] | None = None,
        lock: Sequence[str] = (),
        q_lock: Mapping[str, float] | Sequence[float] | None = None,
        urdf: str | None = None,
        source: str = "<model>",
    ) -> None:
        self.source = source
        self.urdf = urdf
        #: the URDF file the arm was loaded from (:meth:`from_urdf`), for the files its visuals name
        self.urdf_path: Path | None = None
        model = self._reduce(model, lock, q_lock)
        self._check_joint_kinds(model)
        self._check_joint_values(model, source)
        self._model = model
        self._data = model.createData()
        n = model.nv
        if n < 2:
            raise InvalidParameter(
                "number of joints", n, "a co-manipulated arm needs at least one active and one passive joint"
            )
        self._joint_names: tuple[str, ...] = tuple(model.names[i] for i in range(1, model.njoints))
        self._passive = self._find_passive(model, passive)
        self._active = tuple(i for i in range(n) if i != self._passive)
        self._handle_id = self._find_handle(model, handle, handle_offset)
        self._data = model.createData()  # frames may have been added
        # the plane first: an axis off the plane can leave M(q) singular, which is not an inertia problem
        self._plane = self._compute_plane()
        self._check_inertias(model)
        self._check_handle_independent_of_passive()

        self._damping = _readonly(model.damping)
        self._D = np.array(model.damping, dtype=float)
        effort = np.array(model.effortLimit, dtype=float)
        for i in self._active:
            if effort[i] == 0.0:
                # many published URDFs write 0 in every limit: once the passive joint is known, an active
                # joint with a zero effort limit is taken as unlimited rather than as a joint that cannot move
                effort[i] = np.inf
                warnings.warn(
                    f"active joint {self._joint_names[i]!r} has effort limit 0 in {source}: treated as "
                    "unlimited (set <limit effort=...> in the URDF to saturate its torque)",
                    ComanipWarning,
                    stacklevel=3,
                )
        self._effort = _readonly(effort)
        self._lower = _readonly(model.lowerPositionLimit)
        self._upper = _readonly(model.upperPositionLimit)
        self._vlim = _readonly(model.velocityLimit)
        self._active_arr = np.array(self._active, dtype=int)
        self._active_arr.setflags(write=False)
        self._tau = np.zeros(n)
        self._negD = -self._D
        # the active joints usually form one contiguous block: keep a view on it for the hot path
        if self._active == tuple(range(self._active[0], self._active[0] + len(self._active))):
            self._tau_active: np.ndarray | None = self._tau[self._active[0] : self._active[0] + len(self._active)]
        else:
            self._tau_active = None
        self._basisT = np.ascontiguousarray(self._plane.basis.T)

    # ------------------------------------------------------------------ #
    # construction                                                        #
    # ------------------------------------------------------------------ #
    @classmethod
    def from_urdf(cls, path: str | os.PathLike[str], **kwargs: object) -> PlanarArm:
        """Load the arm from a URDF file (keyword arguments as in the constructor).

        The file is screened, checked and cross-checked as :mod:`comanip.urdf_checks` describes (a file
        larger than :data:`comanip.urdf_checks.MAX_URDF_BYTES` is refused before it is read).
        """
        p = Path(path)
        if not p.is_file():
            raise URDFFileNotFound(str(path))
        try:
            size = p.stat().st_size
            if size > MAX_URDF_BYTES:
                raise URDFTooLarge(repr(str(path)), "bytes", size, MAX_URDF_BYTES)
            xml = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as e:
            raise MalformedURDF(repr(str(path)), f"cannot read the file: {e}") from e
        arm = cls.from_xml(xml, source=repr(str(path)), **kwargs)  # type: ignore[arg-type]
        arm.urdf_path = p.resolve()
        return arm

    @classmethod
    def from_xml(cls, xml: str, *, source: str = "<xml>", **kwargs: object) -> PlanarArm:
        """Load the arm from URDF text (keyword arguments as in the constructor).

        Raises:
            URDFTooLarge: beyond comanip's documented size (:mod:`comanip.urdf_checks`), refused before parsing.
            MalformedURDF: not XML, a DOCTYPE, or refused by urdfdom (with its reason).
            InvalidURDFValue: a number that is missing, does not parse or is out of its range, or a model
                that differs from the XML as written (names the link or joint and the attribute).

        Warns:
            ComanipWarning: what else urdfdom printed while reading it.
        """
        prepared, root = _prepare_urdf_xml(xml, source)
        model = parse_urdf(prepared, source, root)
        return cls(model, urdf=xml, source=source, **kwargs)  # type: ignore[arg-type]

    @staticmethod
    def _reduce(
        model: pin.Model, lock: Sequence[str], q_lock: Mapping[str, float] | Sequence[float] | None
    ) -> pin.Model:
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

    @staticmethod
    def _check_joint_kinds(model: pin.Model) -> None:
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
            desc = _JOINT_KINDS.get(base) or _JOINT_KINDS.get(kind) or f"of kind {kind}"
            raise UnsupportedJoint(model.names[i], desc)

    @staticmethod
    def _check_joint_values(model: pin.Model, source: str) -> None:
        # a URDF's values were checked as written (comanip.urdf_checks); these guard a model built elsewhere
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

    def _find_passive(self, model: pin.Model, passive: str | None) -> int:
        names = self._joint_names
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

    @staticmethod
    def _find_handle(model: pin.Model, handle: str, offset: Sequence[float] | None) -> int:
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

    def _check_inertias(self, model: pin.Model) -> None:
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
                raise InvalidInertia(self._body_name(model, i), inertia.mass, ev)
        for i in range(1, model.njoints):
            # a massless body is fine when mass moves beyond it; a joint that moves no mass at all is not
            if sum(float(model.inertias[j].mass) for j in model.subtrees[i]) <= 0.0:
                raise InvalidInertia(self._body_name(model, i), model.inertias[i].mass, spectra[i - 1])
        m0 = pin.crba(model, self._data, pin.neutral(model))
        try:
            np.linalg.cholesky(0.5 * (m0 + m0.T))
        except np.linalg.LinAlgError as e:
            raise InvalidInertia("(whole arm: M(q) is singular)", pin.computeTotalMass(model),
                                 np.linalg.eigvalsh(0.5 * (m0 + m0.T))) from e

    @staticmethod
    def _body_name(model: pin.Model, joint_id: int) -> str:
        for f in model.frames:
            if f.type == pin.FrameType.BODY and f.parentJoint == joint_id:
                return f.name
        return model.names[joint_id]

    def _compute_plane(self) -> Plane:
        model, data = self._model, self._data
        q0 = pin.neutral(model)
        pin.computeJointJacobians(model, data, q0)
        axes = []
        for i in range(1, model.njoints):
            col = data.J[3:, model.joints[i].idx_v]
            axes.append(col / np.linalg.norm(col))
        normal = axes[0]
        for i, axis in enumerate(axes[1:], start=2):
            if np.linalg.norm(np.cross(axis, normal)) > _PARALLEL_TOL:
                raise NonParallelAxes(model.names[i], axis, normal, reference=model.names[1])
        g = np.asarray(model.gravity.linear, dtype=float)
        gn = float(np.linalg.norm(g))
        if gn > 0.0:
            sin_out = abs(float(g @ normal)) / gn
            if sin_out > _GRAVITY_TOL:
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
        return Plane(_readonly(origin), _readonly(e1), _readonly(e2), _readonly(normal), _readonly(basis))

    def _check_handle_independent_of_passive(self) -> None:
        model, data = self._model, self._data
        rng = np.random.default_rng(0)
        for _ in range(3):
            q = rng.uniform(-np.pi, np.pi, model.nq)
            positions = []
            for qp in (0.0, 1.0, 2.5):
                q[self._passive] = qp
                pin.framesForwardKinematics(model, data, q)
                positions.append(np.array(data.oMf[self._handle_id].translation))
            if max(np.linalg.norm(p - positions[0]) for p in positions) > _HANDLE_TOL:
                raise HandleMovesWithPassiveJoint(
                    model.frames[self._handle_id].name, self._joint_names[self._passive]
                )

    # ------------------------------------------------------------------ #
    # description                                                         #
    # ------------------------------------------------------------------ #
    @property
    def model(self) -> pin.Model:
        """The Pinocchio model (treat as read-only; comanip never changes it after construction)."""
        return self._model

    @property
    def data(self) -> pin.Data:
        """The Pinocchio data this object computes into (scratch space: its content changes on every call)."""
        return self._data

    @property
    def n(self) -> int:
        """Number of joints (active + passive)."""
        return self._model.nv

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._joint_names

    @property
    def active_indices(self) -> tuple[int, ...]:
        """Indices of the active joints in ``q``."""
        return self._active

    @property
    def passive_index(self) -> int:
        """Index of the passive joint in ``q``."""
        return self._passive

    @property
    def active_names(self) -> tuple[str, ...]:
        return tuple(self._joint_names[i] for i in self._active)

    @property
    def passive_name(self) -> str:
        return self._joint_names[self._passive]

    @property
    def handle_frame(self) -> str:
        return self._model.frames[self._handle_id].name

    @property
    def handle_frame_id(self) -> int:
        return self._handle_id

    @property
    def plane(self) -> Plane:
        return self._plane

    @property
    def damping(self) -> np.ndarray:
        """Viscous damping coefficients [N·m·s/rad], one per joint (the diagonal of D)."""
        return self._damping

    @property
    def effort_limit(self) -> np.ndarray:
        """Effort limits [N·m], one per joint: the URDF's, with 0 on the passive joint and ``inf`` on an
        active joint whose URDF limit is 0 (taken as unlimited, with a warning)."""
        return self._effort

    @property
    def lower_limit(self) -> np.ndarray:
        return self._lower

    @property
    def upper_limit(self) -> np.ndarray:
        return self._upper

    def usable_range(self, i: int) -> tuple[float, float, bool]:
        """Joint ``i``'s (model order) usable range ``(lower, upper, from_urdf)`` [rad]: :func:`usable_range`
        of its limits."""
        return usable_range(self._lower[i], self._upper[i])

    @property
    def velocity_limit(self) -> np.ndarray:
        return self._vlim

    @property
    def selection(self) -> np.ndarray:
        """The actuation selection S (n × n_active): torques of the active joints into joint space."""
        s = np.zeros((self.n, len(self._active)))
        s[self._active_arr, np.arange(len(self._active))] = 1.0
        s.setflags(write=False)
        return s

    def __repr__(self) -> str:
        return (
            f"PlanarArm({self._model.name!r}, active={list(self.active_names)}, passive={self.passive_name!r}, "
            f"handle={self.handle_frame!r})"
        )

    def summary(self) -> str:
        """A human-readable description of the model."""
        pl = self._plane
        lines = [
            f"robot        {self._model.name}  (from {self.source})",
            f"joints       {self.n}: active {', '.join(self.active_names)}; passive {self.passive_name}",
            f"handle       frame {self.handle_frame!r}",
            "plane        normal ({:+.3f}, {:+.3f}, {:+.3f}), e1 ({:+.3f}, {:+.3f}, {:+.3f}), "
            "e2 ({:+.3f}, {:+.3f}, {:+.3f})".format(*(np.concatenate([pl.normal, pl.e1, pl.e2]).round(12) + 0.0)),
            f"damping      {', '.join(f'{n} {d:g}' for n, d in zip(self.joint_names, self._damping))} N·m·s/rad",
            f"effort       {', '.join(f'{n} {e:g}' for n, e in zip(self.joint_names, self._effort))} N·m",
            f"total mass   {sum(float(i.mass) for i in self._model.inertias):g} kg",
        ]
        return "\n".join(lines)

    # ------------------------------------------------------------------ #
    # argument checks                                                     #
    # ------------------------------------------------------------------ #
    def _joints(self, x: ArrayLike, name: str, unit: str) -> np.ndarray:
        return as_vector(x, self.n, name, f"{unit}, one per joint {list(self._joint_names)}")

    def _q(self, q: ArrayLike, name: str = "q") -> np.ndarray:
        return self._joints(q, name, "joint angles [rad]")

    def _v(self, v: ArrayLike, name: str = "v") -> np.ndarray:
        return self._joints(v, name, "joint velocities [rad/s]")

    def _u(self, u: ArrayLike) -> np.ndarray:
        return as_vector(u, len(self._active), "u", f"torques [N·m], one per active joint {list(self.active_names)}")

    @staticmethod
    def _force(force: ArrayLike) -> np.ndarray:
        return as_vector(force, 2, "force", "the handle force [N] in the plane's basis (e1, e2)")

    # ------------------------------------------------------------------ #
    # dynamics                                                            #
    # ------------------------------------------------------------------ #
    def mass_matrix(self, q: ArrayLike) -> np.ndarray:
        """M(q) [kg·m²], the full symmetric joint-space inertia matrix."""
        return pin.crba(self._model, self._data, self._q(q))  # full symmetric, a fresh array

    def nonlinear_effects(self, q: ArrayLike, v: ArrayLike) -> np.ndarray:
        """h(q, q̇) = C(q, q̇) q̇ + g(q) [N·m]."""
        return pin.nonLinearEffects(self._model, self._data, self._q(q), self._v(v))

    def gravity(self, q: ArrayLike) -> np.ndarray:
        """g(q) [N·m], the generalised gravity torques."""
        return pin.computeGeneralizedGravity(self._model, self._data, self._q(q))

    def damping_torque(self, v: ArrayLike) -> np.ndarray:
        """D q̇ [N·m]; the viscous friction torque acting on the joints is −D q̇."""
        return self._D * self._v(v)

    def joint_torque(self, u: ArrayLike) -> np.ndarray:
        """S u: the active torques ``u`` (n_active,) placed in joint space (0 on the passive joint)."""
        tau = np.zeros(self.n)
        tau[self._active_arr] = self._u(u)
        return tau

    def forward_dynamics(
        self, q: ArrayLike, v: ArrayLike, u: ArrayLike, force: ArrayLike | None = None
    ) -> np.ndarray:
        """q̈ = M⁻¹(S u − h − D q̇ + Jᵀ F) [rad/s²].

        Per-cycle code: float64 numpy arrays go straight to Pinocchio; anything else (lists, tuples, other
        dtypes) is converted and checked only when that call refuses it.

        Args:
            q: joint angles [rad] (n,).
            v: joint velocities [rad/s] (n,).
            u: torques of the active joints [N·m] (n_active,).
            force: operator's force at the handle [N], in-plane components (2,), or None for no force.

        Raises:
            InvalidParameter: an argument is not a vector of the right length.
        """
        try:
            return self._forward_dynamics(q, v, u, force)
        except (TypeError, ValueError):  # Boost.Python's ArgumentError is a TypeError
            f = None if force is None else self._force(force)
            return self._forward_dynamics(self._q(q), self._v(v), self._u(u), f)

    def _forward_dynamics(self, q: np.ndarray, v: np.ndarray, u: np.ndarray, force: np.ndarray | None) -> np.ndarray:
        tau = self._tau
        np.multiply(self._negD, v, out=tau)
        if self._tau_active is not None:
            self._tau_active += u  # a view of tau's active block, made once
        else:
            tau[self._active_arr] += u
        if force is not None:
            tau += self.handle_jacobian(q).T @ force
        return pin.aba(self._model, self._data, q, v, tau)  # a fresh array (eigenpy copies)

    def forward_dynamics_tau(self, q: ArrayLike, v: ArrayLike, tau: ArrayLike) -> np.ndarray:
        """q̈ = M⁻¹(τ − h − D q̇) for a full joint-space torque ``τ`` (n,) [N·m] (no handle force).

        Per-cycle code, converted and checked like :meth:`forward_dynamics`."""
        try:
            return self._forward_dynamics_tau(q, v, tau)
        except (TypeError, ValueError):
            return self._forward_dynamics_tau(self._q(q), self._v(v), self._joints(tau, "tau", "torques [N·m]"))

    def _forward_dynamics_tau(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        t = self._tau
        np.multiply(self._D, v, out=t)
        np.subtract(tau, t, out=t)
        return pin.aba(self._model, self._data, q, v, t)

    def kinetic_energy(self, q: ArrayLike, v: ArrayLike) -> float:
        """½ q̇ᵀ M(q) q̇ [J]."""
        return float(pin.computeKineticEnergy(self._model, self._data, self._q(q), self._v(v)))

    def potential_energy(self, q: ArrayLike) -> float:
        """Gravitational potential energy [J] (zero at the world origin's height)."""
        return float(pin.computePotentialEnergy(self._model, self._data, self._q(q)))

    # ------------------------------------------------------------------ #
    # interaction point                                                   #
    # ------------------------------------------------------------------ #
    def handle_position(self, q: ArrayLike) -> np.ndarray:
        """In-plane position [m] of the interaction point (2,)."""
        pin.framesForwardKinematics(self._model, self._data, self._q(q))
        p = self._data.oMf[self._handle_id].translation
        return self._basisT @ (p - self._plane.origin)

    def handle_jacobian(self, q: ArrayLike) -> np.ndarray:
        """In-plane Jacobian J(q) (2 × n) of the interaction point: ẋ = J q̇ (its passive column is 0)."""
        j6 = pin.computeFrameJacobian(self._model, self._data, self._q(q), self._handle_id, _LWA)
        return self._basisT @ j6[:3]

    def handle_kinematics(self, q: ArrayLike, v: ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position [m], velocity [m/s] (both (2,)) and Jacobian (2 × n) of the interaction point, from one
        Pinocchio call (per-cycle code, converted and checked like :meth:`forward_dynamics`)."""
        try:
            return self._handle_kinematics(q, v)
        except (TypeError, ValueError):
            return self._handle_kinematics(self._q(q), self._v(v))

    def _handle_kinematics(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        j6 = pin.computeFrameJacobian(self._model, self._data, q, self._handle_id, _LWA)
        jac = self._basisT @ j6[:3]
        pos = self._basisT @ (self._data.oMf[self._handle_id].translation - self._plane.origin)
        return pos, jac @ v, jac

    def handle_velocity(self, q: ArrayLike, v: ArrayLike) -> np.ndarray:
        """In-plane velocity [m/s] of the interaction point (2,)."""
        pin.forwardKinematics(self._model, self._data, self._q(q), self._v(v))
        vel = pin.getFrameVelocity(self._model, self._data, self._handle_id, _LWA).linear
        return self._basisT @ vel

    def handle_acceleration(self, q: ArrayLike, v: ArrayLike, a: ArrayLike) -> np.ndarray:
        """In-plane (classical) acceleration [m/s²] of the interaction point (2,): J q̈ + J̇ q̇."""
        acc_q = self._joints(a, "a", "joint accelerations [rad/s²]")
        pin.forwardKinematics(self._model, self._data, self._q(q), self._v(v), acc_q)
        acc = pin.getFrameClassicalAcceleration(self._model, self._data, self._handle_id, _LWA).linear
        return self._basisT @ acc

    def force_to_world(self, force: ArrayLike) -> np.ndarray:
        """World vector (3,) of an in-plane force (2,)."""
        return self._plane.basis @ self._force(force)

    # ------------------------------------------------------------------ #
    # equilibrium                                                         #
    # ------------------------------------------------------------------ #
    def configuration(self, q_active: ArrayLike, q_passive: float = 0.0) -> np.ndarray:
        """Full configuration (n,) from the active angles and the passive angle [rad]."""
        qa = as_vector(q_active, len(self._active), "q_active",
                       f"angles [rad], one per active joint {list(self.active_names)}")
        try:
            qp = float(q_passive)
        except (TypeError, ValueError):
            raise InvalidParameter("q_passive", q_passive, f"one angle [rad] of the passive joint "
                                   f"{self.passive_name!r}") from None
        q = np.empty(self.n)
        q[self._active_arr] = qa
        q[self._passive] = qp
        return q

    def hanging_equilibrium(self, q_active: ArrayLike, near: float = 0.0) -> Equilibrium:
        """The equilibrium of the passive joint with the load hanging still, for given active angles.

        With the other joints fixed, the part of the arm beyond the passive joint is one rigid body
        turning about the passive axis, so its potential is ``V(φ) = c − R cos(φ − φ*)``: the
        generalised gravity torque of the passive joint, ``g_p(φ) = R sin(φ − φ*)``, read at two angles,
        gives ``φ*`` exactly. ``φ*`` is returned in ``(near − π, near + π]``.

        Raises:
            InvalidParameter: the load's centre of mass lies on the passive axis, or there is no
                gravity (no unique hanging position).
        """
        q = self.configuration(q_active, 0.0)
        p = self._passive
        g0 = float(self.gravity(q)[p])
        q[p] = 0.5 * np.pi
        g1 = float(self.gravity(q)[p])
        # g_p(0) = −R sin φ*, g_p(π/2) = R cos φ*
        r = float(np.hypot(g0, g1))
        weight = float(np.linalg.norm(self._model.gravity.linear)) * pin.computeTotalMass(self._model)
        if r <= 1e-12 * max(1.0, weight):
            raise InvalidParameter(
                "passive joint", self.passive_name,
                "the load has no hanging position (no gravity, or its centre of mass is on the passive axis)",
            )
        phi = float(np.arctan2(-g0, g1))
        phi = near + ((phi - near + np.pi) % (2.0 * np.pi)) - np.pi
        if phi <= near - np.pi:
            phi += 2.0 * np.pi
        q[p] = phi
        g = self.gravity(q)
        # stiffness ∂g_p/∂φ = R cos(φ − φ*) = R at the minimum; check it with Pinocchio's derivatives
        dg = pin.computeGeneralizedGravityDerivatives(self._model, self._data, q)
        stiffness = float(dg[p, p])
        return Equilibrium(
            q=_readonly(q),
            active_torque=_readonly(g[self._active_arr]),
            stiffness=stiffness,
            stable=stiffness > 0.0,
            passive_index=p,
        )
