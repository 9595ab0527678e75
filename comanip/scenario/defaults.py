"""Defaults derived from the robot model: what a user who has only a URDF and two names gets.

Everything here is computed once, before a run, from the :class:`~comanip.model.PlanarArm`:

* **initial configuration** — the middle of each active joint's URDF range, or 0 where the URDF gives no
  usable range (missing, zero, or unbounded limits, as in many published URDFs), moved off a kinematic
  singularity if it is one (:func:`default_q_active`); the load hangs still
  (:meth:`PlanarArm.hanging_equilibrium`).
* **gain schedule** — a tensor grid over the active joints' URDF ranges, or
  :data:`~comanip.control.schedule.DEFAULT_RANGE` ``(−π, π)`` where the URDF gives none
  (:func:`schedule_range`); :func:`~comanip.control.schedule.default_points` initial breakpoints per joint
  (33, 9, 5, 4 for 1–4 active joints, refined adaptively; a single design point beyond four), and the cycle
  interpolates **multilinearly** in the cell of the active reference: ``2^d`` corner gains for ``d`` active
  joints, so the per-cycle cost does not depend on the grid's size, only the build does. Grid points where the
  linearised model is not stabilisable (an industrial arm stretched horizontal, paper Remark 4.2) are left
  out with one warning that says where, and the workspace guard keeps the reference out of their cells:
  the schedule covers the controllable part of the workspace instead of refusing the robot.
* **LQR weights** (:func:`default_weights`) — scaled to the robot's inertia so that every robot gets the same
  closed-loop bandwidth, whatever its size: each active joint, seen as the double integrator ``J_k q̈_k = u_k``
  with ``J_k`` its inertia with the load free to swing (:func:`effective_inertia`), gets ``Q_q = 1``,
  ``Q_q̇ = 2/ω²`` and ``R = 1/(J_k ω²)²`` — the LQR of that integrator has stiffness ``J_k ω²`` and damping
  ``2 J_k ω`` (critically damped at ``ω``); the load's swing is weighted as a fraction of an active error
  (``Q_p = 0.1``, ``Q_ṗ = 0.1/ω_p²``, ``ω_p`` the load's pendulum frequency). ``ω`` is
  :func:`default_bandwidth` (three times the pendulum frequency, within 1–4 Hz). The gains are designed on the
  zero-order-hold model at the control period (``controller.discrete = true``), which keeps the loop stable
  at 1 kHz whatever the fastest closed-loop pole.
* **thresholds and speeds** — the scenario defaults (:class:`~comanip.scenario.ControllerSection`: thresholds
  +4.475 N / −4.45 N, rise 0.6 s, fall 0.3 s, V₀ = 0.2 m/s under v_max = 0.25 m/s), with V₀ capped for small
  robots and by the URDF's velocity limits (:func:`default_speed`).
* **operator** (:func:`default_scenario`) — ``"sine"``: with one active joint the paper's case, a 10 N sine of
  period 10 s along the handle's tangent; with two or more, the same sine along a direction that rotates at
  2π/40 rad/s (a quarter turn per sine period), first pointing from the handle towards the first active axis
  (into the workspace); ``"goal"``: the virtual operator pushes the handle towards the handle position of a
  configuration a third of the way to the upper limits (:func:`default_goal`).

The workspace's boundary is the controller's business: with two or more active joints its workspace guard
(:mod:`comanip.control.guard`) stops the reference before a joint limit, the stretched-arm singularity or a
left-out cell of the schedule; with one active joint, before a left-out cell only (a push that lasts long
enough drives a single joint out of its URDF limits).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from comanip.control.schedule import default_points
from comanip.exceptions import ComanipWarning, InvalidParameter
from comanip.model import PlanarArm
from comanip.scenario import ControllerSection, OperatorSection, Scenario, parse_scenario

__all__ = [
    "OPERATORS",
    "default_bandwidth",
    "default_goal",
    "default_q_active",
    "default_scenario",
    "default_speed",
    "default_weights",
    "effective_inertia",
    "schedule_range",
    "swing_frequency",
]

#: Operator models :func:`default_scenario` knows.
OPERATORS = ("sine", "goal")

_MIN_BANDWIDTH = 2.0 * math.pi * 1.0  # [rad/s] slowest default closed-loop bandwidth (1 Hz)
_MAX_BANDWIDTH = 2.0 * math.pi * 4.0  # [rad/s] fastest (4 Hz)
_BANDWIDTH_OVER_SWING = 3.0  # default bandwidth: this many times the load's pendulum frequency
_SWING_WEIGHT = 0.1  # weight of 1 rad of sway relative to 1 rad of active-joint error
_SINE_AMPLITUDE = 10.0  # [N] the default sine's amplitude (2.2 × the default threshold)
_SINE_PERIOD = 10.0  # [s]
_SINGULAR_FRACTION = 0.05  # σ_min(J_active) / reach under which the default start is moved off a singularity
_MAX_ARM_RATE = 0.5  # [rad/s] default cruise speed at most this times the reach
_ROTATION_RATE = 2.0 * math.pi / 40.0  # [rad/s] the default force direction's turning rate (2+ active joints)


def schedule_range(arm: PlanarArm) -> tuple[list[float], list[float], list[bool]]:
    """Per active joint, the schedule's range ``(lower, upper)`` [rad] and whether it came from the URDF.

    :meth:`PlanarArm.usable_range <comanip.model.PlanarArm.usable_range>` of each: the URDF's limits when they
    form a usable range (finite, ``upper > lower``, at most 4π wide), else ``(−π, π)``.
    """
    lower, upper, from_urdf = [], [], []
    for i in arm.active_indices:
        lo, hi, ok = arm.usable_range(i)
        lower.append(lo)
        upper.append(hi)
        from_urdf.append(ok)
    return lower, upper, from_urdf


def default_q_active(arm: PlanarArm) -> np.ndarray:
    """The default initial active angles [rad]: the middle of each URDF range, 0 where there is none (as
    :func:`comanip.sim.simulate.initial_configuration` with no ``robot.q_active``) — unless the handle is there
    at a singularity of the active joints (e.g. a chain stretched straight, the middle of symmetric limits).

    Then every active joint after the first is bent towards its lower limit by
    ``min(¼ of its half-range, 1.2 rad / (n_a − 1))`` (a total bend of at most 1.2 rad), which puts the
    handle where it can move in every direction of the plane. Singular means: the smallest singular value of
    the handle's active Jacobian is under 5 % of the chain's reach.
    """
    lower, upper, ok = schedule_range(arm)
    qa = np.array([0.5 * (lo + hi) if k else 0.0 for lo, hi, k in zip(lower, upper, ok)])
    na = len(qa)
    if na < 2 or not _singular(arm, qa):
        return qa
    for k in range(1, na):
        half = 0.5 * (upper[k] - lower[k])
        qa[k] -= min(0.25 * half, 1.2 / (na - 1))
    return qa


def _singular(arm: PlanarArm, qa: np.ndarray) -> bool:
    from comanip.control.ik import PlanarChain

    q = arm.configuration(qa, 0.0)
    jac = arm.handle_jacobian(q)[:, list(arm.active_indices)]
    sigma = np.linalg.svd(jac, compute_uv=False)
    return bool(sigma[-1] < _SINGULAR_FRACTION * PlanarChain(arm).reach)


def _equilibrium_q(arm: PlanarArm, q0: Sequence[float] | np.ndarray | None) -> np.ndarray:
    if q0 is None:
        return np.array(arm.hanging_equilibrium(default_q_active(arm)).q)
    q = np.asarray(q0, dtype=float)
    if q.shape == (arm.n,):
        return q
    if q.shape == (arm.n - 1,):
        return np.array(arm.hanging_equilibrium(q).q)
    raise InvalidParameter("q0", q0, f"{arm.n} joint angles or {arm.n - 1} active angles [rad]")


def swing_frequency(arm: PlanarArm, q0: Sequence[float] | np.ndarray | None = None) -> float:
    """The load's pendulum frequency ``√(k_p / M_pp)`` [rad/s] at ``q0`` with the active joints held
    (``k_p`` the passive joint's gravity stiffness at the hanging position)."""
    q = _equilibrium_q(arm, q0)
    eq = arm.hanging_equilibrium(q[list(arm.active_indices)], near=float(q[arm.passive_index]))
    m = arm.mass_matrix(np.asarray(eq.q))
    p = arm.passive_index
    return math.sqrt(max(eq.stiffness, 0.0) / float(m[p, p]))


def effective_inertia(arm: PlanarArm, q0: Sequence[float] | np.ndarray | None = None) -> list[float]:
    """Per active joint, the inertia [kg·m²] it moves at ``q0`` with the other active joints held and the
    load free to swing: the diagonal of the Schur complement ``M_aa − M_ap M_pp⁻¹ M_pa``.

    With the load held (``M_kk``) a light last link carrying a heavy load would look as heavy as the load,
    although the arm can turn it with the load almost still (the rope counter-rotates): gains scaled to
    ``M_kk`` then put a closed-loop pole far above the control rate.
    """
    q = _equilibrium_q(arm, q0)
    m = arm.mass_matrix(q)
    act = list(arm.active_indices)
    p = arm.passive_index
    mpp = float(m[p, p])
    out = []
    for i in act:
        j = float(m[i, i]) - (float(m[i, p]) ** 2 / mpp if mpp > 0.0 else 0.0)
        out.append(max(j, 1e-9 * max(float(m[i, i]), 1e-12)))
    return out


def default_bandwidth(arm: PlanarArm, q0: Sequence[float] | np.ndarray | None = None, dt: float = 1e-3) -> float:
    """The default closed-loop bandwidth ω [rad/s] of the active joints.

    Three times the load's pendulum frequency (so that the arm is fast against the swing it must damp),
    within 1–4 Hz, and at most ``0.05/dt`` (a continuous design stays valid at the control period).
    """
    w = _BANDWIDTH_OVER_SWING * swing_frequency(arm, q0)
    w = min(max(w, _MIN_BANDWIDTH), _MAX_BANDWIDTH)
    return min(w, 0.05 / float(dt))


def default_weights(
    arm: PlanarArm,
    q0: Sequence[float] | np.ndarray | None = None,
    *,
    dt: float = 1e-3,
    bandwidth: float | None = None,
) -> tuple[list[float], list[float]]:
    """LQR weights ``(Q, R)`` (diagonals) scaled to the robot's inertia at ``q0``.

    The control-order state is ``(q_active…, q_passive, q̇_active…, q̇_passive)``. Each active joint ``k``
    with inertia ``J_k`` (:func:`effective_inertia`: the arm beyond it and the load, the other active joints
    held, the load free to swing) gets

        Q_q,k = 1,  Q_q̇,k = 2/ω²,  R_k = 1/(J_k ω²)²

    which makes the LQR of ``J_k q̈ = u`` a critically damped loop at ω (stiffness ``J_k ω²`` [N·m/rad],
    damping ``2 J_k ω``) — the same bandwidth on a 0.6 kg pendubot as on a 100 kg crane: scaling every mass
    (and damping) by ``c`` scales ``R`` by ``1/c²`` and leaves the closed-loop poles where they were. The
    passive joint gets ``Q_p = 0.1`` and ``Q_ṗ = 0.1/ω_p²`` (``ω_p``: :func:`swing_frequency`): a sway of
    1 rad costs a tenth of an active error of 1 rad. ``ω`` defaults to :func:`default_bandwidth`.

    Args:
        arm: the arm.
        q0: the configuration the inertia is read at (full, or active angles with the load hanging;
            default: :func:`default_q_active`).
        dt: control period [s] (bounds the default bandwidth).
        bandwidth: ω [rad/s], instead of the default.
    """
    q = _equilibrium_q(arm, q0)
    w = default_bandwidth(arm, q, dt) if bandwidth is None else float(bandwidth)
    if not (math.isfinite(w) and w > 0.0):
        raise InvalidParameter("bandwidth", bandwidth, "a closed-loop bandwidth > 0 [rad/s]")
    inertia = effective_inertia(arm, q)
    na = len(inertia)
    wp = max(swing_frequency(arm, q), 1e-3)
    Q = [1.0] * na + [_SWING_WEIGHT] + [2.0 / w**2] * na + [_SWING_WEIGHT / wp**2]
    R = [1.0 / (j * w * w) ** 2 for j in inertia]
    return Q, R


def default_speed(arm: PlanarArm, q0: Sequence[float] | np.ndarray | None = None) -> float:
    """The default cruise speed V₀ [m/s] of the handle: the scenario default (0.2 m/s), capped for small or slow
    robots.

    Two caps: ``0.5 rad/s ×`` the reach (the length of the chain from the first active axis to the handle),
    so that a small arm such as a 0.1 m pendubot is not swung round at 2 rad/s; and half of what the URDF's
    velocity limits allow at ``q0`` — the handle speed joint ``k`` alone can give is
    ``|∂x/∂q_k| · v_lim,k``, and the bound is the largest of these (a limit of 0 or inf means no bound).
    """
    from comanip.control.ik import PlanarChain

    v0 = min(ControllerSection.v0, _MAX_ARM_RATE * PlanarChain(arm).reach)
    q = _equilibrium_q(arm, q0)
    jac = arm.handle_jacobian(q)
    bounds = []
    for i in arm.active_indices:
        vl = float(arm.velocity_limit[i])
        if not (math.isfinite(vl) and vl > 0.0):
            return float(v0)  # an unlimited joint: no bound from the URDF
        bounds.append(float(np.hypot(jac[0, i], jac[1, i])) * vl)
    return float(min(v0, 0.5 * max(bounds)))


def default_goal(arm: PlanarArm, q_active0: Sequence[float]) -> tuple[list[float], float, float]:
    """The virtual operator's default goal and arm: ``(goal_active, stiffness, damping)``.

    ``goal_active`` [rad]: a third of the way from ``q_active0`` to each joint's upper limit (+1 rad where the
    URDF gives no usable range); the goal is the handle's position there. ``stiffness`` [N/m] makes the first
    push twice ``f_max`` (15 N), so that the operator pushes at ``f_max`` most of the way and stops within
    ``threshold / stiffness`` of the goal; ``damping`` [N·s/m] is ``0.1 s ×`` the stiffness.
    """
    _, upper, ok = schedule_range(arm)
    goal = []
    for k, q in enumerate(q_active0):
        goal.append(float(q + (upper[k] - q) / 3.0) if ok[k] else float(q + 1.0))
    q0 = arm.hanging_equilibrium(list(q_active0)).q
    d = float(np.hypot(*(arm.handle_position(arm.configuration(goal, 0.0)) - arm.handle_position(q0))))
    f_max = OperatorSection.f_max
    stiffness = 2.0 * f_max / max(d, 1e-6)
    return goal, stiffness, 0.1 * stiffness


def default_scenario(
    urdf: str | Path,
    *,
    passive: str | None = None,
    handle: str = "handle",
    handle_offset: Sequence[float] | None = None,
    lock: Sequence[str] = (),
    operator: str = "sine",
    duration: float | None = None,
    dt: float = 1e-3,
) -> Scenario:
    """A co-manipulation scenario for any planar URDF, with every value derived from the model.

    Loads the arm (the model's own errors — unknown names, non-planar, no passive joint… — propagate), then
    fills ``[robot]`` with the names given, ``[controller]`` with :func:`default_weights`,
    :func:`default_speed` and a schedule of :func:`~comanip.control.schedule.default_points` points per active
    joint over :func:`schedule_range`, and ``[operator]`` as the module docstring says.

    Args:
        urdf: a URDF file, or the name of a shipped robot (``"crane_2dof"``).
        passive, handle, handle_offset, lock: as :meth:`PlanarArm.from_urdf`.
        operator: ``"sine"`` or ``"goal"``.
        duration: simulated time [s] (default: 20 s for the sine, 15 s for the goal).
        dt: control period [s].

    Returns:
        A validated :class:`~comanip.scenario.Scenario` (``robot.urdf`` is an absolute path).
    """
    from comanip.data import shipped_urdfs

    if operator not in OPERATORS:
        raise InvalidParameter("operator", operator, f"one of {', '.join(OPERATORS)}")
    shipped = shipped_urdfs()
    path = shipped[str(urdf)] if str(urdf) in shipped else Path(urdf)
    lock_l = [n.strip() for n in lock.split(",") if n.strip()] if isinstance(lock, str) else list(lock)
    offset = None if handle_offset is None else [float(x) for x in handle_offset]
    with warnings.catch_warnings():
        # the effort-0 warning is for the user's own load of the arm (the CLI prints it), not for this peek
        warnings.simplefilter("ignore", ComanipWarning)
        arm = PlanarArm.from_urdf(path, passive=passive, handle=handle, handle_offset=offset, lock=lock_l)
    na = arm.n - 1
    qa0 = default_q_active(arm)
    q0 = np.array(arm.hanging_equilibrium(qa0).q)
    Q, R = default_weights(arm, q0, dt=dt)
    robot: dict = {"urdf": str(Path(path).resolve()), "passive": arm.passive_name, "handle": handle,
                   "q_active": [float(x) for x in qa0]}
    if offset is not None:
        robot["handle_offset"] = offset
    if lock_l:
        robot["lock"] = lock_l
    pts = default_points(na)
    controller = {"v0": default_speed(arm, q0), "Q": Q, "R": R, "schedule_points": pts, "discrete": True}
    if operator == "sine":
        op: dict = {"kind": "sine", "amplitude": _SINE_AMPLITUDE, "period": _SINE_PERIOD}
        if na == 1:
            op["direction"] = "tangent"
        else:
            # the first push points from the handle towards the first active axis (into the workspace)
            from comanip.control.ik import PlanarChain

            bx, by = PlanarChain(arm).base
            x = arm.handle_position(q0)
            dx, dy = bx - float(x[0]), by - float(x[1])
            start = math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-9 else 0.0
            op.update(direction="rotating", direction_angle=start, direction_rate=_ROTATION_RATE)
        total = 20.0
    else:
        goal, stiffness, damping = default_goal(arm, qa0.tolist())
        # the operator lets go within a tenth of the way (at most the scenario default) and takes hold again
        # beyond three times that
        release = min(OperatorSection.release_distance, 0.1 * 2.0 * OperatorSection.f_max / stiffness)
        op = {"kind": "goal", "goal_active": goal, "stiffness": stiffness, "damping": damping, "t_start": 1.0,
              "release_distance": release, "regrab_distance": 3.0 * release}
        total = 15.0
    data = {
        "name": f"{arm.model.name}-default-{operator}",
        "description": f"comanip's default {operator} scenario on {path} (values derived from the model)",
        "robot": robot,
        "controller": controller,
        "operator": op,
        "run": {"duration": float(duration) if duration is not None else total, "dt": float(dt)},
    }
    return parse_scenario(data, base_dir=Path.cwd(), source=f"default scenario for {path}")
