"""What a co-manipulation run achieved: transparency, tracking, sway, safety, effort.

Two implementations of one definition: :func:`compute_metrics` from a run's whole recorded signals (the
readable specification), and :class:`MetricsAccumulator`, fed the rows block by block while the run goes on,
which keeps only bounded buffers and gives the same figures (to round-off, ~1e-15 relative: its sums are
exactly rounded where numpy's are pairwise). Neither runs inside the control cycle.

Sampled quantities: the load's hanging angle (and its swing frequency) is computed every
``max(1, min(rows // 2000, round(0.1 s / dt)))`` rows and interpolated linearly in between, the kinetic energy
every ``max(1, min(rows // 5000, round(0.04 s / dt)))`` rows, ``rows`` the run's planned number of rows (the
recording's length for a whole recording): 2000 and 5000 samples per run, and at least every 0.1 s and 0.04 s
of simulated time in runs longer than 200 s.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass

import numpy as np
import pinocchio as pin

from comanip.model import PlanarArm
from comanip.otg.events import MotionState, Phase

__all__ = ["Metrics", "MetricsAccumulator", "RowTotals", "compute_metrics", "hanging_angles", "sample_strides"]

# the phase and motion-state codes as recorded: the OTG's enums' values
STOP, RISE, CRUISE, FALL = (int(p) for p in (Phase.STOP, Phase.RISE, Phase.CRUISE, Phase.FALL))
IMMOBILITY, MOTION = int(MotionState.IMMOBILITY), int(MotionState.MOTION)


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
            √(sway² + (sway rate / ω)²), ω the load's swing frequency with the arm held at the current
            configuration (sampled with the hanging angle).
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


HANGING_SAMPLES, HANGING_MAX_STEP = 2000, 0.1  # hanging-angle samples per run, and their largest spacing [s]
ENERGY_SAMPLES, ENERGY_MAX_STEP = 5000, 0.04  # kinetic-energy samples per run, and their largest spacing [s]
RESIDUAL_WINDOW = 1.0  # [s] the residual sway is the swing's largest amplitude over the run's last second


def sample_strides(rows: int, dt: float) -> tuple[int, int]:
    """Rows between two samples of the hanging angle and of the kinetic energy, for a run of ``rows`` rows of
    ``dt`` [s]: ``max(1, min(rows // 2000, round(0.1 / dt)))`` and ``max(1, min(rows // 5000, round(0.04 / dt)))``."""
    if not (dt > 0 and math.isfinite(dt)):
        return 1, 1
    hang = max(1, min(rows // HANGING_SAMPLES, round(HANGING_MAX_STEP / dt)))
    energy = max(1, min(rows // ENERGY_SAMPLES, round(ENERGY_MAX_STEP / dt)))
    return hang, energy


def _hanging_at(arm: PlanarArm, q_active: np.ndarray, near: float) -> tuple[np.ndarray, np.ndarray]:
    """The passive joint's hanging angles for the rows of ``q_active`` (K × n_active; each within π of the one
    before, the first within π of ``near``) and the load's swing frequencies there with the arm held,
    ω = √(k / M_pp) [rad/s], k the hanging stiffness ∂g_p/∂q_p."""
    angles, stiffness, inertia = arm.hanging_equilibria(q_active, near=near)
    return angles, np.sqrt(np.maximum(stiffness, 1e-12) / inertia)


def _kinetic_energies(arm: PlanarArm, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """½ q̇ᵀ M(q) q̇ [J] for each row of ``q``, ``v`` (K × n, the run's recorded rows): the Pinocchio call of
    :meth:`PlanarArm.kinetic_energy`, without its per-call argument checks."""
    q, v = np.ascontiguousarray(q, dtype=float), np.ascontiguousarray(v, dtype=float)
    model, data = arm.model, arm.data
    return np.array([pin.computeKineticEnergy(model, data, qi, vi) for qi, vi in zip(q, v)], dtype=float)


def _sample_points(n_rows: int, stride: int) -> list[int]:
    """Rows 0, stride, 2·stride, … and the last row."""
    idx = list(range(0, n_rows, stride))
    if idx[-1] != n_rows - 1:
        idx.append(n_rows - 1)
    return idx


def _hanging_samples(arm: PlanarArm, q: np.ndarray, stride: int) -> tuple[np.ndarray, np.ndarray]:
    """The hanging angle and the swing frequency for each row of ``q`` (N × n), sampled every ``stride`` rows
    (and at the last), each sample continuous from the one before, interpolated linearly in between."""
    n_rows = q.shape[0]
    act = list(arm.active_indices)
    near = float(q[0, arm.passive_index])
    idx = _sample_points(n_rows, stride)
    vals, omegas = _hanging_at(arm, q[np.ix_(idx, act)], near)
    x = np.arange(n_rows)
    return np.interp(x, idx, vals), np.interp(x, idx, omegas)


def hanging_angles(arm: PlanarArm, q: np.ndarray, stride: int = 1) -> np.ndarray:
    """The passive joint's hanging angle for each row of ``q`` (N × n), continuous along the run (sampled every
    ``stride`` rows and at the last, interpolated linearly in between)."""
    return _hanging_samples(arm, q, stride)[0]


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
    rows: int | None = None,
) -> Metrics:
    """Metrics from recorded signals (one row per control period; ``force`` is the operator's true force).

    ``rows``: the run's planned number of rows, which sets the spacing of the sampled quantities (see the
    module documentation; default: the rows given). This is the specification that
    :class:`MetricsAccumulator` computes online.
    """
    n_rows = len(t)
    dt = float(t[1] - t[0]) if n_rows > 1 else 0.0
    h_stride, ke_stride = sample_strides(n_rows if rows is None else int(rows), dt)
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
    hanging, omega = _hanging_samples(arm, q, h_stride)
    sway_rad = q[:, p] - hanging
    sway = np.degrees(sway_rad)
    # amplitude of the swing: sway and its rate combined at the load's own frequency (arm held still),
    # so that a swing crossing zero does not count as settled
    rate = v[:, p] - (np.gradient(hanging, t) if n_rows > 2 else 0.0)
    envelope = np.degrees(np.hypot(sway_rad, rate / omega))
    last = t >= t[-1] - RESIDUAL_WINDOW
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
    ke = _kinetic_energies(arm, q[::ke_stride], v[::ke_stride])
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


# --------------------------------------------------------------------------- #
# online                                                                       #
# --------------------------------------------------------------------------- #
class _Sum:
    """A sum of many floats fed in blocks: each block's sum exactly rounded (``math.fsum``), the blocks'
    sums added with Neumaier's compensation; non-finite blocks as numpy adds them."""

    def __init__(self) -> None:
        self.hi, self.lo, self.special = 0.0, 0.0, 0.0

    def add(self, values: np.ndarray) -> None:
        if not len(values):
            return
        if not np.isfinite(values).all():
            self.special += float(np.sum(values))
            return
        s = math.fsum(values.tolist())
        hi = self.hi + s
        self.lo += (self.hi - hi) + s if abs(self.hi) >= abs(s) else (s - hi) + self.hi
        self.hi = hi

    @property
    def value(self) -> float:
        return self.hi + self.lo + self.special


class RowTotals:
    """The figures that are sums or maxima over rows, added block by block: per joint Σ e² and max |e| of the
    tracking error e = q − q_ref, the largest handle speed, per active joint max |τ|, the saturated rows and
    Σ F·ẋ. Shared by :class:`MetricsAccumulator` and the log's running metrics (which leave out the rows
    with a non-finite number)."""

    def __init__(self, n: int, n_active: int) -> None:
        self.rows = 0
        self.sq = [_Sum() for _ in range(n)]
        self.err_max = np.zeros(n)
        self.speed_max = 0.0
        self.torque_max = np.zeros(n_active)
        self.saturated = 0
        self.power = _Sum()

    def add(self, err: np.ndarray, speed: np.ndarray, torque: np.ndarray, power: np.ndarray, saturated: int) -> None:
        """Rows of e (m × n), |ẋ| (m), τ (m × n_active), F·ẋ (m) and how many of them were saturated."""
        if len(err):
            sq = err**2
            for j, s in enumerate(self.sq):
                s.add(sq[:, j])
            self.err_max = np.maximum(self.err_max, np.max(np.abs(err), axis=0))
            self.speed_max = float(np.maximum(self.speed_max, np.max(speed)))
            self.torque_max = np.maximum(self.torque_max, np.max(np.abs(torque), axis=0))
            self.power.add(power)
        self.rows += len(err)
        self.saturated += int(saturated)

    def tracking_rms(self, rows: int | None = None) -> tuple[float, ...]:
        """√(Σ e² / rows) per joint (rows: the rows added, unless given)."""
        n = self.rows if rows is None else rows
        return tuple(math.sqrt(v / n) if v >= 0 else math.nan for v in (s.value for s in self.sq))


def _cat(parts: list[np.ndarray]) -> np.ndarray:
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


class MetricsAccumulator:
    """:func:`compute_metrics` online: rows are added in order, block by block, and only bounded buffers are
    kept, so that a run of any length can be measured while it runs.

    Each block costs a few numpy operations over its rows, plus the sampled hanging angles and kinetic
    energies (see the module documentation); what is kept between blocks: sums and maxima, the rows since the
    last hanging-angle sample (at most 0.1 s of them), two rows for the sway rate's central difference, and the
    swing's amplitude over the last ``RESIDUAL_WINDOW`` second plus one block.

    Args:
        arm: the controller's arm. v0: the OTG's cruise speed [m/s] (what "moving" means).
        rows: the run's planned number of rows: it sets the samples' spacing, as ``compute_metrics(rows=...)``
            (a run stopped early keeps the spacing it was planned with).
        settle_tolerance_deg: as for :func:`compute_metrics`.

    ``add(...)`` takes the same arrays as :func:`compute_metrics` for the next rows; :meth:`result` the
    metrics of every row added (after it, nothing more can be added).
    """

    def __init__(self, arm: PlanarArm, *, v0: float, rows: int, settle_tolerance_deg: float = 0.5) -> None:
        self.arm, self.v0, self.rows, self.tol = arm, float(v0), int(rows), float(settle_tolerance_deg)
        self._p, self._act = arm.passive_index, list(arm.active_indices)
        n, na = arm.n, len(arm.active_indices)
        self.count = 0  # rows added
        self._first: list[dict[str, np.ndarray]] = []  # rows held until two are known (dt from t[1] - t[0])
        self._dt: float | None = None
        self._t0 = self._t_last = math.nan
        self._done = False
        # sums and maxima over every row
        self._coll = {"cruise": [_Sum(), 0, -math.inf], "moving": [_Sum(), 0, -math.inf]}
        self._totals = RowTotals(n, na)
        self._ke = -math.inf
        # hanging angle: the last sample (row, angle, ω) and the rows after it, not yet interpolated
        self._h_last: tuple[int, float, float] | None = None
        self._pend: dict[str, list[np.ndarray]] = {k: [] for k in ("i", "t", "qa", "qp", "vp", "ph")}
        # the sway rate's central difference: rows with their hanging angle, the first not yet differenced
        self._win: dict[str, np.ndarray] | None = None
        self._win_first_done = False
        # the swing's amplitude: settling after the last entry into STOP, and the last second
        self._prev_phase: int | None = None
        self._all_below = True
        self._k0: int | None = None
        self._t_k0 = math.nan
        self._last_above: int | None = None
        self._t_after_above = math.nan
        self._need_t_after = False
        self._sway_max = -math.inf
        self._tail: deque[tuple[np.ndarray, np.ndarray]] = deque()
        self._last_phase = STOP

    # ------------------------------------------------------------------ #
    def add_recording(self, rec, start: int, stop: int) -> None:  # type: ignore[no-untyped-def]
        """Add rows ``[start, stop)`` of a :class:`~comanip.sim.recording.Recording` (``t`` filled)."""
        s = slice(start, stop)
        self.add(t=rec.t[s], q=rec.q[s], v=rec.v[s], q_ref=rec.q_ref[s], torque=rec.tau[s],
                 saturated=rec.saturated[s], force=rec.force[s], handle_velocity=rec.handle_vel[s],
                 phase=rec.phase[s], state=rec.state[s])

    def add(self, *, t: np.ndarray, q: np.ndarray, v: np.ndarray, q_ref: np.ndarray, torque: np.ndarray,
            saturated: np.ndarray, force: np.ndarray, handle_velocity: np.ndarray, phase: np.ndarray,
            state: np.ndarray) -> None:
        """Add the next rows (the arrays as for :func:`compute_metrics`)."""
        if self._done:
            raise RuntimeError("MetricsAccumulator.result() was called: no more rows can be added")
        block = {"t": t, "q": q, "v": v, "q_ref": q_ref, "torque": torque, "saturated": saturated, "force": force,
                 "hv": handle_velocity, "phase": phase, "state": state}
        if not len(t):
            return
        if self._dt is None:
            self._first.append({k: np.array(a, copy=True) for k, a in block.items()})
            if sum(len(b["t"]) for b in self._first) < 2:
                return
            block = {k: _cat([b[k] for b in self._first]) for k in block}
            self._first = []
            self._start(block, float(block["t"][1] - block["t"][0]))
        self._rows(block)

    def _start(self, block: dict[str, np.ndarray], dt: float) -> None:
        self._dt = dt
        self._h_stride, self._ke_stride = sample_strides(self.rows, dt)
        self._t0 = float(block["t"][0])

    # ------------------------------------------------------------------ #
    def _rows(self, b: dict[str, np.ndarray]) -> None:
        t, q, v, hv, f, phase = b["t"], b["q"], b["v"], b["hv"], b["force"], b["phase"]
        m = len(t)
        i0 = self.count
        speed = np.hypot(hv[:, 0], hv[:, 1])
        fmag = np.hypot(f[:, 0], f[:, 1])
        moving = (b["state"] == MOTION) & (speed > 0.01 * self.v0) & (fmag > 0)
        for name, mask in (("moving", moving), ("cruise", moving & (phase == CRUISE))):
            if np.any(mask):
                a = _angles_deg(hv[mask], f[mask])
                c = self._coll[name]
                c[0].add(a)
                c[1] += len(a)
                c[2] = float(np.maximum(c[2], np.max(a)))
        self._totals.add(q - b["q_ref"], speed, b["torque"], np.einsum("ij,ij->i", f, hv),
                         np.count_nonzero(b["saturated"]))
        k = self._ke_stride
        first = (-i0) % k  # the rows whose number in the run is a multiple of the stride
        if first < m:
            self._ke = float(np.maximum(self._ke, np.max(_kinetic_energies(self.arm, q[first::k], v[first::k]))))
        self.count += m
        self._t_last = float(t[-1])
        self._last_phase = int(phase[-1])
        p = self._p
        self._hanging(np.arange(i0, i0 + m), t, q[:, self._act], q[:, p], v[:, p], phase, final=False)

    def _hanging(self, idx: np.ndarray, t: np.ndarray, qa: np.ndarray, qp: np.ndarray, vp: np.ndarray,
                 ph: np.ndarray, *, final: bool) -> None:
        """Sample the hanging angle at the rows due (and at the last row when ``final``), interpolate the rows
        up to the last sample, keep the others for later."""
        pend = self._pend
        for key, a in (("i", idx), ("t", t), ("qa", qa), ("qp", qp), ("vp", vp), ("ph", ph)):
            if len(a):
                pend[key].append(np.array(a, copy=True))
        if not pend["i"]:
            return
        rows = {key: _cat(parts) for key, parts in pend.items()}
        i_all = rows["i"]
        k = self._h_stride
        due = np.flatnonzero(i_all % k == 0).tolist()
        if final and (not due or due[-1] != len(i_all) - 1):
            due.append(len(i_all) - 1)
        if not due:
            for key in pend:
                pend[key] = [rows[key]]
            return
        xp, hp, wp = [], [], []
        if self._h_last is not None:
            xp.append(self._h_last[0])
            hp.append(self._h_last[1])
            wp.append(self._h_last[2])
            near = self._h_last[1]
        else:
            near = float(rows["qp"][0])  # the first sample continues from the load's first angle
        angles, omegas = _hanging_at(self.arm, rows["qa"][due], near)
        xp.extend(i_all[due].tolist())
        hp.extend(angles.tolist())
        wp.extend(omegas.tolist())
        self._h_last = (xp[-1], hp[-1], wp[-1])
        cut = due[-1] + 1
        x = i_all[:cut]
        done = {key: rows[key][:cut] for key in ("i", "t", "qp", "vp", "ph")}
        done["h"] = np.interp(x, xp, hp)
        done["w"] = np.interp(x, xp, wp)
        for key in pend:
            pend[key] = [rows[key][cut:]] if cut < len(i_all) else []
        self._rate(done, final=final)

    def _rate(self, c: dict[str, np.ndarray], *, final: bool) -> None:
        """The sway rate q̇_p − dh/dt (np.gradient's second-order differences, one-sided at the ends) of the
        rows whose neighbours are known; the last row waits for the next (or for the end)."""
        if self._win is not None:
            c = {key: np.concatenate([self._win[key], c[key]]) for key in c}
        self._win = None
        n = len(c["t"])
        start = 1 if self._win_first_done else 0  # c[0] is the row before the first not yet differenced
        if not final and n - start < 2 + (start == 0):
            self._win = c
            return
        t, h = c["t"], c["h"]
        out = np.empty(n)
        if final and self.count <= 2:  # as compute_metrics: no differences for two rows or fewer
            out[:] = 0.0
        else:
            if not self._win_first_done and n >= 2:
                out[0] = (h[1] - h[0]) / (t[1] - t[0])
            if n > 2:
                dx1, dx2 = t[1:-1] - t[:-2], t[2:] - t[1:-1]
                a = -dx2 / (dx1 * (dx1 + dx2))
                b = (dx2 - dx1) / (dx1 * dx2)
                cc = dx1 / (dx2 * (dx1 + dx2))
                out[1:-1] = a * h[:-2] + b * h[1:-1] + cc * h[2:]
            if final and n >= 2:
                out[-1] = (h[-1] - h[-2]) / (t[-1] - t[-2])
        stop = n if final else n - 1
        rows = slice(start, stop)
        self._win_first_done = True
        self._win = None if final else {key: c[key][stop - 1:] for key in c}
        sway_rad = c["qp"][rows] - h[rows]
        rate = c["vp"][rows] - out[rows]
        envelope = np.degrees(np.hypot(sway_rad, rate / c["w"][rows]))
        self._envelope(c["i"][rows], t[rows], c["ph"][rows], sway_rad, envelope)

    def _envelope(self, idx: np.ndarray, t: np.ndarray, ph: np.ndarray, sway_rad: np.ndarray,
                  env: np.ndarray) -> None:
        if not len(idx):
            return
        tol = self.tol
        self._sway_max = float(np.maximum(self._sway_max, np.max(np.abs(np.degrees(sway_rad)))))
        self._all_below = self._all_below and bool(np.all(env < tol))
        if self._need_t_after:
            self._t_after_above, self._need_t_after = float(t[0]), False
        prev = np.empty_like(ph)
        prev[1:] = ph[:-1]
        prev[0] = self._prev_phase if self._prev_phase is not None else STOP
        entries = np.flatnonzero((ph == STOP) & (prev != STOP))
        if self._prev_phase is None:
            entries = entries[entries > 0]
        self._prev_phase = int(ph[-1])
        from_row = 0
        if len(entries):
            e = int(entries[-1])
            self._k0, self._t_k0 = int(idx[e]), float(t[e])
            self._last_above, self._need_t_after = None, False
            from_row = e
        if self._k0 is not None:
            above = np.flatnonzero(env[from_row:] >= tol)
            if len(above):
                j = from_row + int(above[-1])
                self._last_above = int(idx[j])
                if j + 1 < len(t):
                    self._t_after_above, self._need_t_after = float(t[j + 1]), False
                else:
                    self._need_t_after = True
        self._tail.append((t, env))
        horizon = float(t[-1]) - RESIDUAL_WINDOW  # rows before it are before the end's window too
        while len(self._tail) > 1 and float(self._tail[0][0][-1]) < horizon:
            self._tail.popleft()

    # ------------------------------------------------------------------ #
    def result(self) -> Metrics:
        """The metrics of every row added (equal to :func:`compute_metrics` on them, to round-off)."""
        if self._done:
            raise RuntimeError("MetricsAccumulator.result() can be called once")
        if self.count == 0 and not self._first:
            raise ValueError("no rows were added: there are no metrics")
        if self._dt is None:  # a single row
            block = {k: _cat([b[k] for b in self._first]) for k in self._first[0]}
            self._first = []
            self._start(block, 0.0)
            self._rows(block)
        self._done = True
        self._hanging(np.zeros(0, dtype=np.int64), np.zeros(0), np.zeros((0, len(self._act))), np.zeros(0),
                      np.zeros(0), np.zeros(0, dtype=np.int8), final=True)
        if self._win is not None:  # rows whose hanging angle was known but whose rate waited
            self._rate({key: a[:0] for key, a in self._win.items()}, final=True)
        dt = self._dt or 0.0
        settle = math.nan
        if self._all_below:
            settle = 0.0
        elif self._k0 is not None and self._last_phase == STOP:
            if self._last_above is None:
                settle = 0.0
            elif self._last_above < self.count - 1:
                settle = self._t_after_above - self._t_k0
        tail_t = np.concatenate([x for x, _ in self._tail])
        tail_env = np.concatenate([e for _, e in self._tail])
        residual = float(np.max(tail_env[tail_t >= self._t_last - RESIDUAL_WINDOW]))

        def coll(name: str) -> tuple[float, float]:
            s, n, mx = self._coll[name]
            return (s.value / n, mx) if n else (math.nan, math.nan)

        c_mean, c_max = coll("cruise")
        m_mean, m_max = coll("moving")
        tot = self._totals
        return Metrics(
            collinearity_cruise_mean_deg=c_mean,
            collinearity_cruise_max_deg=c_max,
            collinearity_moving_mean_deg=m_mean,
            collinearity_moving_max_deg=m_max,
            tracking_rms_rad=tot.tracking_rms(),
            tracking_max_rad=tuple(float(x) for x in tot.err_max),
            sway_max_deg=self._sway_max,
            sway_residual_deg=residual,
            sway_settling_time_s=settle,
            settle_tolerance_deg=self.tol,
            peak_speed=tot.speed_max,
            peak_kinetic_energy=self._ke,
            peak_torque=tuple(float(x) for x in tot.torque_max),
            saturation_time_s=float(tot.saturated * dt),
            operator_work=tot.power.value * dt,
            duration_s=float(self._t_last - self._t0 + dt),
        )
