"""Linearisation of the damped, actuated arm at an equilibrium with the load hanging still (paper §4.4).

The arm's dynamics (see :mod:`comanip.model`) are ``q̈ = f(q, q̇, u) = M⁻¹(S u − h(q, q̇) − D q̇)``. At an
equilibrium ``(q₀, q̇ = 0, u₀)`` with ``u₀`` the holding torque (the active rows of ``g(q₀)``; the passive row
of ``g`` is zero there), the first-order model of ``δx = x − x₀``, ``δu = u − u₀`` is

    δẋ = A δx + B δu,   A = [[0, I], [∂q̈/∂q, ∂q̈/∂q̇ − M⁻¹ D]],   B = [[0], [M⁻¹ S]],

with ``∂q̈/∂q``, ``∂q̈/∂q̇`` and ``M⁻¹`` from Pinocchio's analytical ABA derivatives (which ignore damping:
the ``− M⁻¹ D`` term adds it; at ``q̇ = 0`` the damping does not change ``∂q̈/∂q``).

**State order.** Every matrix here uses the control order ``x = (q_active…, q_passive, q̇_active…,
q̇_passive)`` — for the penducobot exactly the paper's ``(θ, φ, θ̇, φ̇)`` — whatever the joints' order in
the model. ``Linearization.order`` maps it back: control joint ``k`` is model joint ``order[k]``.

**Discrete time.** :meth:`Linearization.discretize` gives the exact zero-order-hold model at a period
``dt``: ``δx[k+1] = Ad δx[k] + Bd δu[k]`` with ``[[Ad, Bd], [0, I]] = expm([[A, B], [0, 0]] dt)``.

**Controllability** is checked with the Popov–Belevitch–Hautus test on a scaled pair: for every eigenvalue
``λ`` of ``A`` the smallest singular value of ``[(A − λI)/‖A‖, B̂]`` (``B̂``: ``B`` with unit-norm columns).
Its minimum over ``λ`` is :attr:`Controllability.margin` (0 when a mode cannot be moved by the inputs;
0.008–0.035 for the paper's penducobot over its range). Below ``warn_below`` (default 1e-3) a
:class:`~comanip.ComanipWarning` says controllability is nearly lost — the case of paper Remark 4.2, a
frictionless penducobot with its arm horizontal, where the load's swing cannot be influenced by the arm's
torque (there the margin is about ``0.19 |θ₀|``, so the warning covers ``|θ₀| ≲ 0.3°``).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin
import scipy.linalg

from comanip.exceptions import ComanipWarning, InvalidParameter
from comanip.model import PlanarArm, as_vector
from comanip.model.plane import freeze_arrays, positive_number

__all__ = [
    "Controllability",
    "Linearization",
    "check_controllability",
    "control_order",
    "describe_configuration",
    "linearize",
    "state_names",
]

WARN_BELOW = 1e-3  # default controllability margin under which a warning is issued
RANK_TOL = 1e-9  # margin under which a mode is counted as uncontrollable
_EQ_TOL = 1e-9  # |g_passive| / (weight · size) above which a given q_passive is not an equilibrium


def control_order(arm: PlanarArm) -> np.ndarray:
    """Model joint index of each control coordinate: the active joints in model order, then the passive one."""
    order = np.array([*arm.active_indices, arm.passive_index], dtype=int)
    order.setflags(write=False)
    return order


def state_names(arm: PlanarArm) -> tuple[str, ...]:
    """Names of the control state ``(q_active…, q_passive, q̇_active…, q̇_passive)``, e.g. ``theta_dot``."""
    joints = [*arm.active_names, arm.passive_name]
    return (*joints, *(f"{j}_dot" for j in joints))


def describe_configuration(arm: PlanarArm, q: np.ndarray) -> str:
    """``"theta = -45°, phi = 45°"``: a configuration (model order) in degrees, for messages."""
    return ", ".join(f"{name} = {math.degrees(float(q[i])):.6g}°" for i, name in enumerate(arm.joint_names))


@dataclass(frozen=True)
class Controllability:
    """Result of the PBH controllability test of ``(A, B)`` (see the module docstring).

    Attributes:
        margin: ``min_λ σ_min([(A − λI)/‖A‖, B̂])``, 0 when some mode is uncontrollable.
        rank: ``2n`` minus the number of eigenvalues whose PBH value is below ``RANK_TOL`` (1e-9).
        n: state dimension ``2n``.
        weakest_mode: the eigenvalue of ``A`` with the smallest PBH value.
        stabilizable: every eigenvalue whose PBH value is below ``RANK_TOL`` has a negative real part
            (discrete time: modulus < 1).
    """

    margin: float
    rank: int
    n: int
    weakest_mode: complex
    stabilizable: bool

    @property
    def controllable(self) -> bool:
        return self.rank == self.n


def check_controllability(A: np.ndarray, B: np.ndarray, *, discrete: bool = False) -> Controllability:
    """PBH test of ``(A, B)``; see :class:`Controllability`."""
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    nx = A.shape[0]
    a_norm = float(np.linalg.norm(A, 2)) or 1.0
    col = np.linalg.norm(B, axis=0)
    col[col == 0.0] = 1.0
    Bn = B / col
    eig = np.linalg.eigvals(A)
    values = []
    eye = np.eye(nx)
    for lam in eig:
        m = np.hstack([(A - lam * eye) / a_norm, Bn.astype(complex)])
        values.append(float(np.linalg.svd(m, compute_uv=False)[-1]))
    values_arr = np.array(values)
    weak = values_arr < RANK_TOL
    if discrete:
        stab = bool(np.all(np.abs(eig[weak]) < 1.0 - 1e-12))
    else:
        stab = bool(np.all(eig[weak].real < -1e-12 * a_norm))
    k = int(np.argmin(values_arr))
    return Controllability(
        margin=float(values_arr[k]),
        rank=int(nx - np.count_nonzero(weak)),
        n=nx,
        weakest_mode=complex(eig[k]),
        stabilizable=stab,
    )


@dataclass(frozen=True)
class Linearization:
    """The linear model of the arm at an equilibrium, in control order (see the module docstring).

    Attributes:
        A, B: continuous-time model (2n × 2n, 2n × n_active).
        q0: equilibrium configuration [rad], model order.
        u0: holding torques of the active joints [N·m].
        order: model joint index of each control coordinate.
        state_names: names of the control state's components.
        controllability: PBH test of ``(A, B)``.
        stable_equilibrium: the passive joint hangs at a potential minimum.
        dt: control period [s] of the discrete model, or ``None``.
        Ad, Bd: zero-order-hold discrete model at ``dt`` (``None`` when ``dt`` is ``None``).
    """

    A: np.ndarray
    B: np.ndarray
    q0: np.ndarray
    u0: np.ndarray
    order: np.ndarray
    state_names: tuple[str, ...]
    controllability: Controllability
    stable_equilibrium: bool
    where: str
    dt: float | None = None
    Ad: np.ndarray | None = None
    Bd: np.ndarray | None = None

    def __post_init__(self) -> None:
        freeze_arrays(self, "A", "B", "q0", "u0", "order", "Ad", "Bd")

    @property
    def n_state(self) -> int:
        return self.A.shape[0]

    @property
    def open_loop_poles(self) -> np.ndarray:
        """Eigenvalues of ``A`` (continuous time) [1/s]."""
        return np.linalg.eigvals(self.A)

    def discretize(self, dt: float) -> Linearization:
        """The same model with its exact zero-order-hold discretisation at period ``dt`` [s]."""
        dt = positive_number("dt", dt, "a control period > 0 [s]")
        Ad, Bd = zoh(self.A, self.B, dt)
        return replace(self, dt=dt, Ad=Ad, Bd=Bd)

    def to_control(self, x_model: np.ndarray) -> np.ndarray:
        """A model-order state ``(q, q̇)`` (2n,) in control order."""
        n = len(self.order)
        x_model = np.asarray(x_model, dtype=float)
        return np.concatenate([x_model[:n][self.order], x_model[n:][self.order]])

    def to_model(self, x_control: np.ndarray) -> np.ndarray:
        """A control-order state (2n,) in model order ``(q, q̇)``."""
        n = len(self.order)
        x_control = np.asarray(x_control, dtype=float)
        out = np.empty(2 * n)
        out[:n][self.order] = x_control[:n]
        out[n:][self.order] = x_control[n:]
        return out


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation ``(Ad, Bd)`` of ``ẋ = A x + B u`` at period ``dt``."""
    nx, nu = B.shape
    big = np.zeros((nx + nu, nx + nu))
    big[:nx, :nx] = A * dt
    big[:nx, nx:] = B * dt
    e = scipy.linalg.expm(big)
    return e[:nx, :nx].copy(), e[:nx, nx:].copy()


def _equilibrium(arm: PlanarArm, q_active: Sequence[float] | float, q_passive: float | None) -> tuple[np.ndarray,
                                                                                                     bool]:
    if q_passive is None:
        eq = arm.hanging_equilibrium(q_active)
        return np.array(eq.q), eq.stable
    q = arm.configuration(q_active, float(q_passive))
    g = arm.gravity(q)
    p = arm.passive_index
    scale = float(np.linalg.norm(arm.model.gravity.linear)) * pin.computeTotalMass(arm.model) * max(
        1.0, float(np.max(np.abs(arm.handle_position(q)))))
    if abs(float(g[p])) > _EQ_TOL * max(scale, 1.0):
        raise InvalidParameter(
            "q_passive", q_passive,
            f"not an equilibrium of the passive joint {arm.passive_name!r} (its gravity torque is "
            f"{float(g[p]):.3g} N·m); leave q_passive=None for the hanging position",
        )
    # stiffness ∂g_p/∂q_p > 0 at a potential well
    dg = pin.computeGeneralizedGravityDerivatives(arm.model, arm.data, q)
    return q, bool(dg[p, p] > 0.0)


def linear_matrices(arm: PlanarArm, q0: np.ndarray, *, model_order: bool = False
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, u0)`` at the equilibrium ``q0`` (model order, q̇ = 0), no checks.

    The state is in control order ``(q_active…, q_passive, q̇_active…, q̇_passive)``, or with
    ``model_order=True`` in the model's joint order ``(q, q̇)``; ``B``'s columns are the active joints in model
    order either way.
    """
    model, data = arm.model, arm.data
    n = arm.n
    q0 = as_vector(q0, n, "q0", "joint angles [rad], one per joint in the model's order")
    order = np.arange(n) if model_order else control_order(arm)
    tau0 = np.asarray(pin.computeGeneralizedGravity(model, data, q0), dtype=float).copy()
    ddq_dq, ddq_dv, minv = pin.computeABADerivatives(model, data, q0, np.zeros(n), tau0)
    # views into data: index (copies) before any other Pinocchio call
    dq = np.asarray(ddq_dq)[np.ix_(order, order)]
    minv_full = np.asarray(minv)
    minv_full = np.triu(minv_full) + np.triu(minv_full, 1).T  # Pinocchio fills at least the upper triangle
    dv = np.asarray(ddq_dv)[np.ix_(order, order)] - (minv_full * np.asarray(arm.damping)[None, :])[np.ix_(order,
                                                                                                          order)]
    A = np.zeros((2 * n, 2 * n))
    A[:n, n:] = np.eye(n)
    A[n:, :n] = dq
    A[n:, n:] = dv
    na = n - 1
    B = np.zeros((2 * n, na))
    B[n:, :] = minv_full[np.ix_(order, np.asarray(arm.active_indices))]
    return A, B, tau0[np.asarray(arm.active_indices)]


def linearize(
    arm: PlanarArm,
    q_active: Sequence[float] | float,
    *,
    q_passive: float | None = None,
    dt: float | None = None,
    warn_below: float = WARN_BELOW,
) -> Linearization:
    """Linearise the arm at the equilibrium with active angles ``q_active`` [rad].

    Args:
        arm: the arm.
        q_active: angles of the active joints [rad] (one per active joint, in model order).
        q_passive: the passive joint's angle [rad]; ``None`` (default) takes the hanging position (a
            potential well). Any other value must be an equilibrium (e.g. the load straight up).
        dt: if given, also compute the zero-order-hold discrete model at this period [s].
        warn_below: controllability margin under which a :class:`~comanip.ComanipWarning` is issued.

    Returns:
        A :class:`Linearization` in control order ``(q_active…, q_passive, q̇_active…, q̇_passive)``.

    Raises:
        InvalidParameter: ``q_passive`` is not an equilibrium, or ``dt`` is not a positive period.
    """
    q0, stable = _equilibrium(arm, q_active, q_passive)
    A, B, u0 = linear_matrices(arm, q0)
    ctrb = check_controllability(A, B)
    where = describe_configuration(arm, q0)
    if ctrb.margin < warn_below:
        warnings.warn(controllability_message(arm, where, ctrb, warn_below), ComanipWarning, stacklevel=2)
    lin = Linearization(A=A, B=B, q0=q0, u0=u0, order=control_order(arm), state_names=state_names(arm),
                        controllability=ctrb, stable_equilibrium=stable, where=where)
    return lin.discretize(dt) if dt is not None else lin


def controllability_message(arm: PlanarArm, where: str, ctrb: Controllability, warn_below: float) -> str:
    head = (
        f"the linearised model at {where} is not controllable (rank {ctrb.rank} < {ctrb.n})"
        if not ctrb.controllable
        else f"the linearised model at {where} is close to losing controllability (margin {ctrb.margin:.2g} "
        f"< {warn_below:g})"
    )
    damping = float(arm.damping[arm.passive_index])
    return (
        f"{head}; weakest mode λ = {ctrb.weakest_mode.real:.4g}{ctrb.weakest_mode.imag:+.4g}j. "
        "As in paper Remark 4.2 (frictionless penducobot, arm horizontal), the arm's torque barely moves the "
        f"load there (passive joint damping {damping:g} N·m·s/rad): expect large gains and weak control of the "
        "swing; move the operating point away, or add damping at the passive joint."
    )
