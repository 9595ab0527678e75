"""What a co-manipulation run achieved: transparency, tracking, sway, safety, effort.

All figures are computed from a run's recorded signals after the run (never inside the control cycle).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from comanip.robot import PlanarArm

__all__ = ["Metrics", "compute_metrics", "hanging_angles"]

# Phase and motion-state codes as recorded (the OTG's enums are mapped to these by the simulator).
STOP, RISE, CRUISE, FALL = 0, 1, 2, 3
IMMOBILITY, MOTION = 0, 1


@dataclass(frozen=True)
class Metrics:
    """Figures of one run (angles in degrees, SI units otherwise).

    Attributes:
        collinearity_cruise_mean_deg, collinearity_cruise_max_deg: angle between the handle's velocity and the
            operator's force during the cruise phase.
        collinearity_moving_mean_deg, collinearity_moving_max_deg: the same over every instant of motion
            (including rise and fall, where a force that has already turned is not yet followed).
        tracking_rms_rad, tracking_max_rad: per joint (model order), |q − q_ref|.
        sway_max_deg: largest deviation of the passive joint from its hanging angle (for the current arm).
        sway_residual_deg: amplitude of the swing over the last second of the run: the largest
            √(sway² + (sway rate / ω)²), ω the load's swing frequency with the arm held.
        sway_settling_time_s: time from the last entry into STOP until that amplitude stays below
            ``settle_tolerance_deg`` (NaN if it never settles within the run; 0 if it never exceeded it).
        peak_speed: largest handle speed [m/s]; peak_kinetic_energy [J].
        peak_torque: largest |τ| applied per active joint [N·m]; saturation_time_s: time with any torque clipped.
        operator_work: ∫ F·ẋ dt [J] done by the operator on the handle.
        duration_s: simulated time.
    """

    collinearity_cruise_mean_deg: float
    collinearity_cruise_max_deg: float
    collinearity_moving_mean_deg: float
    collinearity_moving_max_deg: float
    tracking_rms_rad: tuple[float, ...]
    tracking_max_rad: tuple[float, ...]
    sway_max_deg: float
    sway_residual_deg: float
    sway_settling_time_s: float
    settle_tolerance_deg: float
    peak_speed: float
    peak_kinetic_energy: float
    peak_torque: tuple[float, ...]
    saturation_time_s: float
    operator_work: float
    duration_s: float

    def to_dict(self) -> dict:
        """JSON-ready: tuples become lists and NaN becomes None."""

        def clean(x):  # type: ignore[no-untyped-def]
            if isinstance(x, tuple | list):
                return [clean(e) for e in x]
            if isinstance(x, float) and not math.isfinite(x):
                return None
            return x

        return {k: clean(v) for k, v in asdict(self).items()}

    def table(self) -> str:
        """A human-readable table."""
        def f(x: float, fmt: str = ".4g") -> str:
            return "n/a" if not math.isfinite(x) else format(x, fmt)

        rows = [
            ("collinearity in cruise (mean / max)",
             f"{f(self.collinearity_cruise_mean_deg, '.3f')} / {f(self.collinearity_cruise_max_deg, '.3f')} °"),
            ("collinearity while moving (mean / max)",
             f"{f(self.collinearity_moving_mean_deg, '.3f')} / {f(self.collinearity_moving_max_deg, '.3f')} °"),
            ("tracking RMS per joint", ", ".join(f"{f(x, '.3e')}" for x in self.tracking_rms_rad) + " rad"),
            ("tracking max per joint", ", ".join(f"{f(x, '.3e')}" for x in self.tracking_max_rad) + " rad"),
            ("sway max / residual (last 1 s)", f"{f(self.sway_max_deg, '.3f')} / {f(self.sway_residual_deg, '.3f')} °"),
            (f"sway settling time (< {self.settle_tolerance_deg:g}°)", f"{f(self.sway_settling_time_s, '.3f')} s"),
            ("peak handle speed", f"{f(self.peak_speed, '.4f')} m/s"),
            ("peak kinetic energy", f"{f(self.peak_kinetic_energy)} J"),
            ("peak torque per active joint", ", ".join(f(x) for x in self.peak_torque) + " N·m"),
            ("time in saturation", f"{f(self.saturation_time_s, '.3f')} s"),
            ("operator work", f"{f(self.operator_work)} J"),
            ("simulated time", f"{f(self.duration_s, '.3f')} s"),
        ]
        width = max(len(r[0]) for r in rows)
        return "\n".join(f"{name:<{width}}  {value}" for name, value in rows)


def hanging_angles(arm: PlanarArm, q: np.ndarray, stride: int = 1) -> np.ndarray:
    """The passive joint's hanging angle for each row of ``q`` (N × n), continuous along the run."""
    n_rows = q.shape[0]
    out = np.empty(n_rows)
    act = list(arm.active_indices)
    p = arm.passive_index
    near = float(q[0, p])
    idx = list(range(0, n_rows, stride))
    if idx[-1] != n_rows - 1:
        idx.append(n_rows - 1)
    vals = []
    for i in idx:
        near = arm.hanging_equilibrium(q[i, act], near=near).q_passive
        vals.append(near)
    out[:] = np.interp(np.arange(n_rows), idx, vals)
    return out


def _angles_deg(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    dot = np.einsum("ij,ij->i", v, f)
    cross = v[:, 0] * f[:, 1] - v[:, 1] * f[:, 0]
    return np.degrees(np.abs(np.arctan2(cross, dot)))


def compute_metrics(
    arm: PlanarArm,
    *,
    t: np.ndarray,
    q: np.ndarray,
    v: np.ndarray,
    q_ref: np.ndarray,
    torque: np.ndarray,
    saturated: np.ndarray,
    force: np.ndarray,
    handle_velocity: np.ndarray,
    phase: np.ndarray,
    state: np.ndarray,
    v0: float,
    settle_tolerance_deg: float = 0.5,
) -> Metrics:
    """Metrics from recorded signals (one row per control period; ``force`` is the operator's true force)."""
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    speed = np.hypot(handle_velocity[:, 0], handle_velocity[:, 1])
    fmag = np.hypot(force[:, 0], force[:, 1])
    moving = (state == MOTION) & (speed > 0.01 * v0) & (fmag > 0)
    cruise = moving & (phase == CRUISE)

    def stats(mask: np.ndarray) -> tuple[float, float]:
        if not np.any(mask):
            return math.nan, math.nan
        a = _angles_deg(handle_velocity[mask], force[mask])
        return float(np.mean(a)), float(np.max(a))

    c_mean, c_max = stats(cruise)
    m_mean, m_max = stats(moving)
    err = q - q_ref
    rms = tuple(float(x) for x in np.sqrt(np.mean(err**2, axis=0)))
    emax = tuple(float(x) for x in np.max(np.abs(err), axis=0))

    p = arm.passive_index
    act = list(arm.active_indices)
    hanging = hanging_angles(arm, q, stride=max(1, len(t) // 2000))
    sway_rad = q[:, p] - hanging
    sway = np.degrees(sway_rad)
    # amplitude of the swing: sway and its rate combined at the load's own frequency (arm held still),
    # so that a swing crossing zero does not count as settled
    eq = arm.hanging_equilibrium(q[-1, act], near=float(q[-1, p]))
    omega = math.sqrt(max(eq.stiffness, 1e-12) / float(arm.mass_matrix(eq.q)[p, p]))
    rate = v[:, p] - (np.gradient(hanging, t) if len(t) > 2 else 0.0)
    envelope = np.degrees(np.hypot(sway_rad, rate / omega))
    last = t >= t[-1] - 1.0
    stop_entries = np.flatnonzero((phase[1:] == STOP) & (phase[:-1] != STOP)) + 1
    settle = math.nan
    if np.all(envelope < settle_tolerance_deg):
        settle = 0.0
    elif len(stop_entries) and phase[-1] == STOP:
        k0 = stop_entries[-1]
        above = np.flatnonzero(envelope[k0:] >= settle_tolerance_deg)
        if len(above) == 0:
            settle = 0.0
        elif above[-1] < len(envelope[k0:]) - 1:
            settle = float(t[k0 + above[-1] + 1] - t[k0])
    ke = np.array([arm.kinetic_energy(q[i], v[i]) for i in range(0, len(t), max(1, len(t) // 5000))])
    work = float(np.sum(np.einsum("ij,ij->i", force, handle_velocity)) * dt)
    return Metrics(
        collinearity_cruise_mean_deg=c_mean,
        collinearity_cruise_max_deg=c_max,
        collinearity_moving_mean_deg=m_mean,
        collinearity_moving_max_deg=m_max,
        tracking_rms_rad=rms,
        tracking_max_rad=emax,
        sway_max_deg=float(np.max(np.abs(sway))),
        sway_residual_deg=float(np.max(envelope[last])),
        sway_settling_time_s=settle,
        settle_tolerance_deg=settle_tolerance_deg,
        peak_speed=float(np.max(speed)),
        peak_kinetic_energy=float(np.max(ke)),
        peak_torque=tuple(float(x) for x in np.max(np.abs(torque), axis=0)),
        saturation_time_s=float(np.count_nonzero(saturated) * dt),
        operator_work=work,
        duration_s=float(t[-1] - t[0] + dt),
    )
