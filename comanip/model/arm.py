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

import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from comanip.exceptions import (
    ComanipWarning,
    InvalidParameter,
    MalformedURDF,
    URDFFileNotFound,
    URDFTooLarge,
)
from comanip.model.checks import (
    check_handle_independent_of_passive,
    check_inertias,
    check_joint_kinds,
    check_joint_values,
    compute_plane,
    find_handle,
    find_passive,
    prepare_urdf_xml,
    reduce_model,
)
from comanip.model.plane import Equilibrium, Plane, as_vector, readonly, usable_range
from comanip.model.urdf import MAX_URDF_BYTES, parse_urdf

__all__ = ["PlanarArm"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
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
        model = reduce_model(model, lock, q_lock)
        check_joint_kinds(model)
        check_joint_values(model, source)
        self._model = model
        self._data = model.createData()
        n = model.nv
        if n < 2:
            raise InvalidParameter(
                "number of joints", n, "a co-manipulated arm needs at least one active and one passive joint"
            )
        self._joint_names: tuple[str, ...] = tuple(model.names[i] for i in range(1, model.njoints))
        self._passive = find_passive(model, passive)
        self._active = tuple(i for i in range(n) if i != self._passive)
        self._handle_id = find_handle(model, handle, handle_offset)
        self._data = model.createData()  # frames may have been added
        # the plane first: an axis off the plane can leave M(q) singular, which is not an inertia problem
        self._plane = compute_plane(model, self._data)
        check_inertias(model, self._data)
        check_handle_independent_of_passive(model, self._data, self._passive, self._handle_id)

        self._damping = readonly(model.damping)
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
        self._effort = readonly(effort)
        self._lower = readonly(model.lowerPositionLimit)
        self._upper = readonly(model.upperPositionLimit)
        self._vlim = readonly(model.velocityLimit)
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

        The file is screened, checked and cross-checked as :mod:`comanip.model.urdf` describes (a file
        larger than :data:`comanip.model.urdf.MAX_URDF_BYTES` is refused before it is read).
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
            URDFTooLarge: beyond comanip's documented size (:mod:`comanip.model.urdf`), refused before parsing.
            MalformedURDF: not XML, a DOCTYPE, or refused by urdfdom (with its reason).
            InvalidURDFValue: a number that is missing, does not parse or is out of its range, or a model
                that differs from the XML as written (names the link or joint and the attribute).

        Warns:
            ComanipWarning: what else urdfdom printed while reading it.
        """
        prepared, root = prepare_urdf_xml(xml, source)
        model = parse_urdf(prepared, source, root)
        return cls(model, urdf=xml, source=source, **kwargs)  # type: ignore[arg-type]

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
        stiffness = self._hang(q, near, self._weight())
        g = self.gravity(q)
        return Equilibrium(
            q=readonly(q),
            active_torque=readonly(g[self._active_arr]),
            stiffness=stiffness,
            stable=stiffness > 0.0,
            passive_index=p,
        )

    def hanging_equilibria(self, q_active: ArrayLike, near: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`hanging_equilibrium` for each row of ``q_active`` (K × n_active), checked once: the same
        closed form and the same Pinocchio calls, without building an :class:`Equilibrium` per row.

        Each row's angle is taken within π of the row before's (the first within π of ``near``), so that a
        sequence of configurations gets a continuous sequence of angles.

        Returns:
            ``(q_passive, stiffness, inertia)``, each (K,): the hanging angles φ* [rad], the stiffnesses
            ∂g_p/∂φ at them [N·m/rad] and the passive joint's inertia ``M_pp`` there [kg·m²] (the load's swing
            frequency with the arm held is √(stiffness / M_pp)).

        Raises:
            InvalidParameter: ``q_active`` is not K rows of angles, or a row has no hanging position.
        """
        na = len(self._active)
        qa = np.asarray(q_active, dtype=float)
        if qa.ndim != 2 or qa.shape[1] != na:
            raise InvalidParameter("q_active", q_active, f"rows of {na} angles [rad], one per active joint "
                                   f"{list(self.active_names)} (a K × {na} array)")
        k, p = qa.shape[0], self._passive
        phi, stiffness, inertia = np.empty(k), np.empty(k), np.empty(k)
        q = np.zeros(self.n)
        weight = self._weight()
        for i in range(k):
            q[self._active_arr] = qa[i]
            stiffness[i] = self._hang(q, near, weight)
            near = phi[i] = q[p]
            inertia[i] = pin.crba(self._model, self._data, q)[p, p]
        return phi, stiffness, inertia

    def _weight(self) -> float:
        """|g| times the arm's total mass [N]: the scale of "no hanging position"."""
        return float(np.linalg.norm(self._model.gravity.linear)) * pin.computeTotalMass(self._model)

    def _hang(self, q: np.ndarray, near: float, weight: float) -> float:
        """Set ``q``'s passive angle (q: a checked configuration) to its hanging angle within π of ``near``
        (the closed form of :meth:`hanging_equilibrium`) and return the stiffness ∂g_p/∂φ there."""
        model, data, p = self._model, self._data, self._passive
        q[p] = 0.0
        g0 = float(pin.computeGeneralizedGravity(model, data, q)[p])
        q[p] = 0.5 * np.pi
        g1 = float(pin.computeGeneralizedGravity(model, data, q)[p])
        # g_p(0) = −R sin φ*, g_p(π/2) = R cos φ*
        r = float(np.hypot(g0, g1))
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
        # stiffness ∂g_p/∂φ = R cos(φ − φ*) = R at the minimum; check it with Pinocchio's derivatives
        dg = pin.computeGeneralizedGravityDerivatives(model, data, q)
        return float(dg[p, p])
