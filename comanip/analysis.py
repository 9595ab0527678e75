"""What comanip makes of a robot: the report of ``comanip check`` and controllability over the workspace.

:func:`check_report` gathers, as JSON-ready data, the joints, the plane, the interaction frame, the hanging
equilibrium, the IK the controller would use, **controllability over the workspace**
(:func:`workspace_controllability`: the model linearised at the hanging equilibrium on a grid over the active
joints) and the defaults a run would take (:mod:`comanip.scenario.defaults`). The CLI (:mod:`comanip.cli.urdf`)
prints it; this module holds no argument parsing or printing.
"""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np

from comanip.control.ik import make_ik
from comanip.control.linearize import WARN_BELOW, check_controllability, linear_matrices
from comanip.control.schedule import default_points
from comanip.model import PlanarArm
from comanip.scenario.defaults import (
    default_bandwidth,
    default_q_active,
    default_speed,
    default_weights,
    effective_inertia,
    schedule_range,
    swing_frequency,
)

__all__ = ["check_report", "workspace_controllability"]

_MAX_GRID = 256  # largest number of linearisations of the workspace check
_SAMPLES = 64  # random configurations when a grid would be larger (more than four active joints)


def _num(x: float) -> float | None:
    """JSON-safe number: None for ±inf and NaN."""
    x = float(x)
    return x if math.isfinite(x) else None


def _deg(x: float) -> float:
    return round(math.degrees(float(x)), 6)


def workspace_controllability(arm: PlanarArm, *, points: int | None = None, seed: int = 0) -> dict[str, Any]:
    """Linearise at the hanging equilibrium over the active joints' workspace and test controllability.

    The workspace is :func:`comanip.scenario.defaults.schedule_range` (the URDF limits, or ``(−π, π)`` where they are
    missing or zero). With ``n_a ≤ 4`` active joints the configurations are a tensor grid of ``points`` per
    joint (default :func:`~comanip.control.schedule.default_points`, reduced to at most 256 configurations);
    beyond, 64 seeded uniform random configurations and the centre. At each, the PBH margin of
    :func:`~comanip.control.linearize.check_controllability` (0: a mode the torques cannot move).

    Returns:
        ``{"method", "configurations", "min_margin", "where" (joint → degrees), "weakest_mode" [re, im],
        "median_margin", "below_warning" (count under the warning level), "warn_below", "uncontrollable",
        "not_stabilizable"}``.
    """
    lower, upper, _ = schedule_range(arm)
    na = len(lower)
    if na <= 4:
        per = int(points) if points is not None else default_points(na)
        while per > 2 and per**na > _MAX_GRID:
            per -= 1
        axes = [np.linspace(lo, hi, per).tolist() if per > 1 else [0.5 * (lo + hi)] for lo, hi in zip(lower, upper)]
        configs = [list(c) for c in itertools.product(*axes)]
        method = f"grid of {per} points per active joint ({len(configs)} configurations)"
    else:
        rng = np.random.default_rng(seed)
        lo, hi = np.array(lower), np.array(upper)
        configs = [list(0.5 * (lo + hi))] + [list(x) for x in rng.uniform(lo, hi, size=(_SAMPLES, na))]
        method = f"{len(configs)} configurations (the centre and {_SAMPLES} uniform random, seed {seed})"
    margins = []
    worst = None
    uncontrollable = not_stab = 0
    for qa in configs:
        q = np.asarray(arm.hanging_equilibrium(qa).q)
        A, B, _ = linear_matrices(arm, q)
        c = check_controllability(A, B)
        margins.append(c.margin)
        uncontrollable += not c.controllable
        not_stab += not c.stabilizable
        if worst is None or c.margin < worst[0]:
            worst = (c.margin, q, c.weakest_mode)
    assert worst is not None
    margin, q, mode = worst
    return {
        "method": method,
        "configurations": len(configs),
        "min_margin": float(margin),
        "where": {name: _deg(q[i]) for i, name in enumerate(arm.joint_names)},
        "weakest_mode": [float(mode.real), float(mode.imag)],
        "median_margin": float(np.median(margins)),
        "below_warning": int(sum(m < WARN_BELOW for m in margins)),
        "warn_below": WARN_BELOW,
        "uncontrollable": int(uncontrollable),
        "not_stabilizable": int(not_stab),
    }


def check_report(arm: PlanarArm, *, source: str | None = None, dt: float = 1e-3) -> dict[str, Any]:
    """What comanip makes of a robot, as JSON-ready data.

    Keys: ``robot``, ``source``, ``joint_names`` (model order), ``active_joints``, ``passive_joint``,
    ``handle_frame``, ``plane`` (origin, e1, e2, normal), ``damping``, ``effort_limit`` (None: unlimited),
    ``unlimited_effort`` (active joints whose URDF effort is 0), ``velocity_limit`` (None: none),
    ``workspace`` (per active joint: range [deg] and whether it is the URDF's or the default),
    ``hanging_equilibrium`` (at the default initial configuration: q, active_torque, stiffness, stable,
    swing_frequency), ``ik`` (the controller's IK class), ``controllability``
    (:func:`workspace_controllability`), ``defaults`` (v0, bandwidth, effective inertia, Q, R, schedule
    points per joint).

    Raises:
        ComanipError: what the controller cannot handle beyond what :class:`PlanarArm` refuses — e.g.
            :class:`~comanip.control.ik.UnsupportedKinematics` (the handle on the only active axis) or
            :class:`~comanip.exceptions.InvalidParameter` (no gravity: no hanging position).
    """
    act = list(arm.active_indices)
    qa0 = default_q_active(arm)
    eq = arm.hanging_equilibrium(qa0)
    q0 = np.asarray(eq.q)
    ik = make_ik(arm, qa0.tolist(), dt)  # raises UnsupportedKinematics for a handle the active joints cannot move
    lower, upper, from_urdf = schedule_range(arm)
    Q, R = default_weights(arm, q0, dt=dt)
    unlimited = [arm.joint_names[i] for i in act if math.isinf(float(arm.effort_limit[i]))]
    vlim = [float(v) if math.isfinite(float(v)) and float(v) > 0.0 else None for v in arm.velocity_limit]
    pts = default_points(len(act))
    return {
        "robot": arm.model.name,
        "source": source if source is not None else arm.source,
        "joint_names": list(arm.joint_names),
        "active_joints": list(arm.active_names),
        "passive_joint": arm.passive_name,
        "handle_frame": arm.handle_frame,
        "plane": {k: getattr(arm.plane, k).tolist() for k in ("origin", "e1", "e2", "normal")},
        "damping": arm.damping.tolist(),
        "effort_limit": [_num(e) for e in arm.effort_limit.tolist()],
        "unlimited_effort": unlimited,
        "velocity_limit": vlim,
        "workspace": [
            {"joint": arm.joint_names[i], "lower_deg": _deg(lo), "upper_deg": _deg(hi),
             "from": "urdf" if ok else "default (the URDF's limits are zero or missing)"}
            for i, lo, hi, ok in zip(act, lower, upper, from_urdf)
        ],
        "hanging_equilibrium": {
            "q": q0.tolist(),
            "active_torque": eq.active_torque.tolist(),
            "stiffness": eq.stiffness,
            "stable": eq.stable,
            "swing_frequency": swing_frequency(arm, q0),
        },
        "ik": type(ik).__name__,
        "controllability": workspace_controllability(arm),
        "defaults": {
            "v0": default_speed(arm, q0),
            "bandwidth": default_bandwidth(arm, q0, dt),
            "effective_inertia": effective_inertia(arm, q0),
            "Q": Q,
            "R": R,
            "schedule_points": pts,
        },
    }
