"""Gain scheduling: LQR gains precomputed on a grid over the active joints, interpolated in the cycle.

The linearised model depends on the arm's configuration (the load hangs below wherever the arm is), so
one gain is only right near one point. :class:`GainSchedule` solves the Riccati equation at the points of a
tensor grid over the active joints — before the control loop, never inside it — and the cycle interpolates
the gains multilinearly (linearly in each active joint) at the current active reference.

**Grid.** Each axis has sorted breakpoints, uniform to start with, then refined adaptively: an interval
is split (on that axis, for every combination of the other axes' breakpoints) while the gain at its
midpoint differs from the linear interpolation of its ends by more than ``tol`` (relative, Frobenius
norm). The paper's single design point is the special case of a one-point grid
(:meth:`ScheduleSpec.single`). Outside the grid the scheduling variable is clamped to it (and
:meth:`GainSchedule.update` returns ``Status.SCHEDULE_CLAMPED``).

**The controllable part of the workspace.** Where the linearised model is not stabilisable (paper
Remark 4.2: a frictionless passive joint with the arm horizontal; an industrial arm stretched out), no gain
exists. Such grid points are left out, with one warning that says where: their gains are filled in from the
nearest controllable point only so that the tables stay rectangular, and :meth:`GainSchedule.excluded_weight`
is the share of the interpolated gain that comes from them (0 in every cell whose corners are all
controllable). The controller's workspace guard (:mod:`comanip.control.guard`) keeps the reference from
moving to where that share grows, so it stops before such a cell. An interval whose midpoint is not
stabilisable is split there, so that the left-out point is a grid point.

Why refine: with the paper's (Q1, R1) the penducobot's gains change by a factor of ten within ±20° of
the horizontal (the arm becomes open-loop unstable above it, and φ is barely weighted), while with (Q2, R2)
they hardly change at all; a uniform grid fine enough for the first is wasteful for the second.

**Cost.** One Riccati solve costs ~0.5–1 ms with python-control (scipy backend); a schedule of a few
hundred points is built in well under a second. BLAS is limited to one thread while building when
``threadpoolctl`` is installed (multi-threaded BLAS makes these tiny solves ~15× slower on 2 cores).
"""

from __future__ import annotations

import contextlib
import itertools
import math
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from comanip.control.linearize import (
    WARN_BELOW,
    check_controllability,
    describe_configuration,
    linear_matrices,
    state_names,
    zoh,
)
from comanip.control.lqr import Weight, lqr_gain, weight_matrix
from comanip.cycle import Status
from comanip.exceptions import ComanipWarning, ControllabilityError, InvalidParameter
from comanip.model import DEFAULT_RANGE, PlanarArm
from comanip.model.plane import positive_number

__all__ = ["DEFAULT_RANGE", "GainSchedule", "ScheduleData", "ScheduleSpec", "default_points", "exact_gain"]

#: Range [rad] used for an active joint whose URDF limits are missing, zero or unbounded.
_MAX_GRID_DIM = 4  # beyond this, the default schedule is a single point


def default_points(n_active: int) -> int:
    """Initial breakpoints per axis of the default grid (before refinement): 33, 9, 5, 4 for 1–4 joints."""
    return {1: 33, 2: 9, 3: 5, 4: 4}.get(n_active, 1)


@contextlib.contextmanager
def _one_blas_thread() -> Iterator[None]:
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # optional: without it the build is only slower on multi-core machines
        yield
        return
    with threadpool_limits(limits=1, user_api="blas"):
        yield


@dataclass(frozen=True)
class ScheduleSpec:
    """How to build a :class:`GainSchedule`.

    Attributes:
        points: initial breakpoints per active joint (one number for all, or one per joint); ``None``
            takes :func:`default_points`; 1 on an axis freezes that joint's value at ``at`` (or its range's
            middle).
        lower, upper: grid range [rad] per active joint; ``None`` takes the URDF limits, or
            :data:`DEFAULT_RANGE` where they are missing, zero or unbounded.
        at: the design configuration [rad] of a one-point schedule (see :meth:`single`), or the value of
            axes with one point.
        tol: refinement tolerance (relative Frobenius error of the interpolated gain at interval
            midpoints); ``None`` disables refinement.
        max_points: cap on the total number of grid points (refinement stops there, with a warning); at
            ~1.5 ms per Riccati solve the default 2000 bounds a build to a few seconds.
        exclude_uncontrollable: leave out the grid points where the model is not stabilisable (one warning
            names them; see the module docstring) instead of raising
            :class:`~comanip.exceptions.ControllabilityError`. A one-point schedule always raises.
    """

    points: int | Sequence[int] | None = None
    lower: Sequence[float] | None = None
    upper: Sequence[float] | None = None
    at: Sequence[float] | None = None
    tol: float | None = 2e-3
    max_points: int = 2000
    exclude_uncontrollable: bool = True

    @classmethod
    def single(cls, at: Sequence[float] | float | None = None) -> ScheduleSpec:
        """The paper's case: one design point at the active angles ``at`` [rad] (default: the controller's
        initial configuration)."""
        return cls(points=1, at=None if at is None else tuple(np.atleast_1d(np.asarray(at, dtype=float))),
                   tol=None)

    def __post_init__(self) -> None:
        if self.tol is not None and not (isinstance(self.tol, (int, float)) and 0.0 < self.tol < 1.0):
            raise InvalidParameter("schedule.tol", self.tol, "a relative tolerance in (0, 1), or None")
        if not (isinstance(self.max_points, int) and self.max_points >= 1):
            raise InvalidParameter("schedule.max_points", self.max_points, "an integer >= 1")
        if not isinstance(self.exclude_uncontrollable, bool):
            raise InvalidParameter("schedule.exclude_uncontrollable", self.exclude_uncontrollable, "True or False")


def _axis_ranges(arm: PlanarArm, spec: ScheduleSpec) -> tuple[list[float], list[float]]:
    act = list(arm.active_indices)
    na = len(act)
    lower, upper = [], []
    for i in act:
        lo, hi, _ = arm.usable_range(i)
        lower.append(lo)
        upper.append(hi)
    for name, given, dest in (("lower", spec.lower, lower), ("upper", spec.upper, upper)):
        if given is not None:
            g = np.atleast_1d(np.asarray(given, dtype=float))
            if g.shape != (na,) or not np.all(np.isfinite(g)):
                raise InvalidParameter(f"schedule.{name}", given, f"{na} finite angles [rad], one per active joint")
            dest[:] = g.tolist()
    for k in range(na):
        if not lower[k] <= upper[k]:
            raise InvalidParameter("schedule range", (lower[k], upper[k]),
                                   f"lower <= upper for {arm.active_names[k]!r}")
    return lower, upper


class ScheduleData:
    """One run's interpolation state (:meth:`GainSchedule.create_data`).

    Attributes:
        K: the gain in use (n_active × 2n). at: the active reference [rad] where it was interpolated.
        held: ``K`` holds an interpolation (False after a reset). clamped: that point was outside the grid.
        hold: per active joint, how far [rad] the reference may move before the gain is interpolated again.
    """

    __slots__ = ("K", "at", "clamped", "held", "hold")

    def __init__(self, schedule: GainSchedule, hold: Sequence[float] | None = None) -> None:
        self.K = np.zeros((schedule.n_in, schedule.n_x))
        self.at = np.zeros(schedule.na)
        self.held = False
        self.clamped = False
        self.hold = np.zeros(schedule.na) if hold is None else np.array(hold, dtype=float)
        if self.hold.shape != (schedule.na,) or np.any(self.hold < 0.0):
            raise InvalidParameter("hold", hold, f"{schedule.na} distances >= 0 [rad], one per active joint")


class GainSchedule:
    """LQR gains on a tensor grid over the active joints (see the module docstring).

    Build it with :meth:`build`. In the control cycle, :meth:`update` (the per-cycle contract of
    :mod:`comanip.cycle`, with a :class:`ScheduleData` from :meth:`create_data`) interpolates the gain at
    the active reference; it never solves a Riccati equation.

    Sign convention: as :class:`~comanip.control.lqr.LQRResult`, ``U = U_d + K (x − x_d)`` on the control
    order state ``(q_active…, q_passive, q̇_active…, q̇_passive)``.

    Attributes:
        axes: breakpoints [rad] of each active joint's axis.
        gains: the gains at the grid points, shape ``(*len(axes), n_active, 2n)``.
        discrete: designed on the zero-order-hold model at ``dt``.
        dt: the period [s] of a discrete design, else ``None``.
        max_midpoint_error: largest relative error of the interpolated gain at the midpoints of the final
            grid's intervals (checked in the last refinement round; an estimate of the interpolation error;
            ``None`` without refinement).
        valid: per grid point, a gain was designed there (``False``: left out, not stabilisable; its entry of
            ``gains`` is the nearest valid point's); read-only, shape :attr:`shape`.
        excluded: the active angles [rad] of the points left out.
    """

    def __init__(self, axes: Sequence[Sequence[float]], gains: np.ndarray, *, state_names: tuple[str, ...],
                 discrete: bool, dt: float | None, max_midpoint_error: float | None = None,
                 valid: np.ndarray | None = None) -> None:
        self.axes = tuple(np.asarray(a, dtype=float) for a in axes)
        for a in self.axes:
            a.setflags(write=False)
        g = np.array(gains, dtype=float)
        shape = tuple(len(a) for a in self.axes)
        if g.shape[: len(shape)] != shape:
            raise InvalidParameter("gains", g.shape, f"a grid of shape {shape} followed by (n_active, 2n)")
        ok = np.ones(shape, dtype=bool) if valid is None else np.array(valid, dtype=bool)
        if ok.shape != shape or not ok.any():
            raise InvalidParameter("valid", ok.shape, f"a grid of shape {shape} with at least one valid point")
        if not ok.all():  # fill the left-out points from the nearest valid one (index distance)
            good = np.argwhere(ok)
            for index in np.argwhere(~ok):
                g[tuple(index)] = g[tuple(good[int(np.argmin(((good - index) ** 2).sum(axis=1)))])]
        ok.setflags(write=False)
        self.valid = ok
        self.excluded = tuple(tuple(float(self.axes[j][i]) for j, i in enumerate(index)) for index in np.argwhere(~ok))
        g.setflags(write=False)
        self.gains = g
        self.state_names = state_names
        self.discrete = bool(discrete)
        self.dt = dt
        self.max_midpoint_error = max_midpoint_error
        self.na = len(self.axes)
        self.n_in, self.n_x = g.shape[-2], g.shape[-1]
        # Interpolation tables: the live axes (more than one point), and per cell of them the gains and the
        # left-out flags of its 2^d corners, corner bit b ↔ live axis b (the lower corner first)
        self._live = [i for i in range(self.na) if len(self.axes[i]) > 1]
        flat = g.reshape(-1, self.n_in, self.n_x)
        strides = [int(np.prod(shape[i + 1:])) for i in range(self.na)]
        corners = [0]
        for ax in self._live:
            corners = corners + [c + strides[ax] for c in corners]
        cshape = [len(self.axes[i]) - 1 for i in self._live]
        self._cell_strides = [int(np.prod(cshape[b + 1:])) for b in range(len(cshape))]
        rows = np.array([[sum(index[b] * strides[ax] for b, ax in enumerate(self._live)) + c for c in corners]
                         for index in itertools.product(*(range(c) for c in cshape))])
        self._cells = flat[rows]  # (cells, corners, n_active, 2n)
        self._cell_bad = (~ok).reshape(-1).astype(float)[rows]  # (cells, corners)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a) for a in self.axes)

    @property
    def size(self) -> int:
        """Number of grid points (= Riccati solves of the build)."""
        return int(np.prod(self.shape))

    def __repr__(self) -> str:
        kind = f"discrete dt={self.dt:g} s" if self.discrete else "continuous"
        return f"GainSchedule(shape={self.shape}, {kind})"

    # ------------------------------------------------------------------ per cycle
    def _cell_weights(self, q_active: np.ndarray) -> tuple[int, np.ndarray, bool]:
        """The grid cell holding ``q_active`` [rad] (clamped to the grid), the multilinear weights of its corners
        (in the tables' corner order) and whether ``q_active`` was outside the grid."""
        cell = 0
        weights = np.ones(1)
        clamped = False
        for b, ax in enumerate(self._live):
            br = self.axes[ax]
            x = q_active[ax]
            i = min(max(int(np.searchsorted(br, x, side="right")) - 1, 0), len(br) - 2)
            w = (x - br[i]) / (br[i + 1] - br[i])
            if not 0.0 <= w <= 1.0:
                clamped = True
                w = min(max(w, 0.0), 1.0)
            cell += i * self._cell_strides[b]
            weights = np.concatenate([weights * (1.0 - w), weights * w])
        return cell, weights, clamped

    def _interpolate(self, q_active: np.ndarray, out: np.ndarray) -> bool:
        """The interpolated gain at ``q_active`` into ``out``; returns whether ``q_active`` was clamped."""
        cell, weights, clamped = self._cell_weights(q_active)
        out[:] = np.tensordot(weights, self._cells[cell], axes=1)
        return clamped

    def create_data(self, hold: Sequence[float] | None = None) -> ScheduleData:
        """The state of one run's interpolation.

        Args:
            hold: per active joint, how far [rad] the active reference may move from where the gain was last
                interpolated before it is interpolated again (:meth:`hold_steps`); ``None``: every period.
        """
        return ScheduleData(self, hold)

    def reset(self, data: ScheduleData) -> None:
        """Forget the held gain: the next update interpolates."""
        data.held = False

    def update(self, data: ScheduleData, q_active: np.ndarray, K_out: np.ndarray) -> Status:
        """The gain (n_active × 2n) at the active reference ``q_active`` [rad] into ``K_out``: the held one while
        the reference stays within the data's ``hold`` of where it was interpolated, else interpolated there.
        Returns ``Status.SCHEDULE_CLAMPED`` while that point is outside the grid."""
        if not data.held or (np.abs(q_active - data.at) > data.hold).any():
            data.clamped = self._interpolate(q_active, data.K)
            data.at[:] = q_active
            data.held = True
        K_out[:] = data.K
        return Status.SCHEDULE_CLAMPED if data.clamped else Status.OK

    def excluded_weight(self, q_active: Sequence[float]) -> float:
        """The share of the interpolated gain at ``q_active`` [rad] that comes from left-out grid points:
        the sum of the multilinear weights of the cell's corners that are not :attr:`valid` (0 with every
        corner valid, or on a face of the cell away from the left-out corners; 1 at a left-out point).
        Clamped outside the grid as the gain is."""
        if not self.excluded:
            return 0.0
        cell, weights, _ = self._cell_weights(np.asarray(q_active, dtype=float))
        return float(weights @ self._cell_bad[cell])

    def hold_steps(self, fraction: float) -> np.ndarray:
        """Per active joint, ``fraction`` of the grid's smallest cell width on that axis [rad] (``inf`` on an
        axis with one point): a controller may keep its interpolated gain until the active reference has
        moved by more than this on some axis, which changes the interpolant by at most ``fraction`` of the
        largest jump of the gains across one cell."""
        return np.array([math.inf if len(a) < 2 else float(fraction) * float(np.min(np.diff(a))) for a in self.axes])

    def gain(self, q_active: Sequence[float] | float) -> np.ndarray:
        """The interpolated gain (n_active × 2n) at ``q_active`` [rad] (allocates; for use outside the cycle)."""
        out = np.empty((self.n_in, self.n_x))
        self._interpolate(np.atleast_1d(np.asarray(q_active, dtype=float)), out)
        return out

    # ------------------------------------------------------------------ build
    @classmethod
    def build(
        cls,
        arm: PlanarArm,
        Q: Weight,
        R: Weight,
        *,
        spec: ScheduleSpec | None = None,
        dt: float | None = None,
        discrete: bool = False,
        at: Sequence[float] | None = None,
        warn_below: float = WARN_BELOW,
    ) -> GainSchedule:
        """Solve the LQR problem on a grid over the active joints.

        Args:
            arm: the arm.
            Q, R: weights on the control-order state and on the inputs (as :func:`~comanip.control.lqr.lqr`).
            spec: the grid (default :class:`ScheduleSpec()`: the URDF limits, refined).
            dt: control period [s]; required when ``discrete``.
            discrete: design each gain on the zero-order-hold model at ``dt``.
            at: active angles [rad] used for a one-point schedule without ``spec.at`` and for axes with one
                point (e.g. the controller's initial configuration).
            warn_below: controllability margin under which a warning is issued (once for the whole grid).

        Raises:
            InvalidParameter: bad weights, range or period.
            ControllabilityError: the design point of a one-point schedule, or every grid point, is not
                stabilisable; or some grid point is and ``spec.exclude_uncontrollable`` is False (the message
                names it).
            LQRDesignError: the Riccati equation failed at some grid point.
        """
        spec = spec or ScheduleSpec()
        na = arm.n - 1
        n = arm.n
        Qm = weight_matrix("Q", Q, 2 * n, definite=False)
        Rm = weight_matrix("R", R, na, definite=True)
        if discrete:
            positive_number("dt", dt, "a control period > 0 [s] for a discrete design")
        lower, upper = _axis_ranges(arm, spec)
        pts = spec.points if spec.points is not None else default_points(na)
        per_axis = [int(pts)] * na if isinstance(pts, (int, np.integer)) else [int(p) for p in pts]
        if len(per_axis) != na or any(p < 1 for p in per_axis):
            raise InvalidParameter("schedule.points", spec.points, f"integers >= 1, one or {na} of them")
        centre = spec.at if spec.at is not None else at
        if centre is not None:
            centre_l = [float(c) for c in np.atleast_1d(np.asarray(centre, dtype=float))]
            if len(centre_l) != na:
                raise InvalidParameter("schedule.at", centre, f"{na} active angles [rad]")
        else:
            centre_l = [0.5 * (lower[k] + upper[k]) for k in range(na)]
        axes: list[list[float]] = []
        for k in range(na):
            if per_axis[k] == 1:
                axes.append([centre_l[k]])
            else:
                axes.append(np.linspace(lower[k], upper[k], per_axis[k]).tolist())
        if int(np.prod([len(a) for a in axes])) > spec.max_points:
            raise InvalidParameter("schedule.points", per_axis,
                                   f"at most max_points = {spec.max_points} grid points in all")

        names = state_names(arm)
        weak: dict[tuple[float, ...], tuple[float, str]] = {}  # point → (margin, where), under warn_below
        grid = any(len(a) > 1 for a in axes)
        exclude = spec.exclude_uncontrollable and grid
        left_out: dict[tuple[float, ...], tuple[str, int, int]] = {}  # point → (where, rank, n)

        def solve(qa: tuple[float, ...]) -> np.ndarray | None:
            eq = arm.hanging_equilibrium(list(qa))
            A, B, _ = linear_matrices(arm, np.asarray(eq.q))
            ctrb = check_controllability(A, B)
            where = describe_configuration(arm, np.asarray(eq.q))
            if not ctrb.stabilizable:
                if exclude:
                    left_out[qa] = (where, ctrb.rank, ctrb.n)
                    return None
                fix = ("Move the design point (the initial configuration, robot.q_active in a scenario)"
                       if not grid else "Leave such points out (ScheduleSpec(exclude_uncontrollable=True)), narrow "
                       "the schedule's range (ScheduleSpec(lower=..., upper=...))")
                raise ControllabilityError(
                    f"{'grid' if grid else 'design'} point {where}", ctrb.rank, ctrb.n,
                    "No gain stabilises it (paper Remark 4.2: a frictionless passive joint with the arm "
                    f"horizontal). {fix} or add damping at the passive joint (<dynamics damping> in the URDF).",
                )
            if ctrb.margin < warn_below:
                weak[qa] = (ctrb.margin, where)
            if discrete:
                A, B = zoh(A, B, float(dt))  # type: ignore[arg-type]
            K, _, _ = lqr_gain(A, B, Qm, Rm, discrete=discrete, where=where)
            return K

        cache: dict[tuple[float, ...], np.ndarray | None] = {}

        def gain_at(qa: tuple[float, ...]) -> np.ndarray | None:
            if qa not in cache:
                cache[qa] = solve(qa)
            return cache[qa]

        max_err: float | None = None
        with _one_blas_thread():
            for point in itertools.product(*axes):
                gain_at(point)
            if spec.tol is not None:
                while True:
                    max_err = 0.0  # of this round: after the last round, the estimate for the final grid
                    changed, stop = False, False
                    for k in range(na):
                        if len(axes[k]) < 2:
                            continue
                        others = [axes[j] if j != k else [0.0] for j in range(na)]
                        new: list[float] = []
                        for i in range(len(axes[k]) - 1):
                            a, b = axes[k][i], axes[k][i + 1]
                            if b - a < 1e-6:
                                continue
                            m = 0.5 * (a + b)
                            worst = 0.0
                            split = False
                            for combo in itertools.product(*others):
                                pa = tuple(a if j == k else combo[j] for j in range(na))
                                pb = tuple(b if j == k else combo[j] for j in range(na))
                                pm = tuple(m if j == k else combo[j] for j in range(na))
                                Ka, Kb = gain_at(pa), gain_at(pb)
                                if Ka is None or Kb is None:  # next to a left-out point: not refined
                                    continue
                                Km = gain_at(pm)
                                if Km is None:  # a left-out point between two designs: make it a grid point
                                    split = True
                                    continue
                                err = float(np.linalg.norm(0.5 * (Ka + Kb) - Km))
                                worst = max(worst, err / max(float(np.linalg.norm(Km)), 1e-300))
                            max_err = max(max_err, worst)
                            if split or worst > spec.tol:
                                new.append(m)
                        if not new:
                            continue
                        size = int(np.prod([len(a) for a in axes]))
                        if size // len(axes[k]) * (len(axes[k]) + len(new)) > spec.max_points:
                            warnings.warn(_max_points_message(size, spec, max_err), ComanipWarning, stacklevel=2)
                            stop = True
                            break
                        axes[k] = sorted(axes[k] + new)
                        changed = True
                    if stop or not changed:
                        break
            shape = tuple(len(a) for a in axes)
            gains = np.zeros((*shape, na, 2 * n))
            valid = np.ones(shape, dtype=bool)
            weak_grid = []  # of the final grid's points (the refinement also solved at midpoints it dropped)
            for index in itertools.product(*(range(s) for s in shape)):
                point = tuple(axes[j][index[j]] for j in range(na))
                K = gain_at(point)
                if K is None:
                    valid[index] = False
                else:
                    gains[index] = K
                    if point in weak:
                        weak_grid.append(weak[point])
        if not valid.any():
            where, rank, size = next(iter(left_out.values()))
            raise ControllabilityError(
                f"every grid point of the gain schedule (e.g. {where})", rank, size,
                "No gain stabilises the arm anywhere in the schedule's range (paper Remark 4.2). Add damping "
                "at the passive joint (<dynamics damping> in the URDF) or move the range "
                "(ScheduleSpec(lower=..., upper=...)).",
            )
        if weak_grid:
            margin, where = min(weak_grid)
            warnings.warn(
                f"{len(weak_grid)} of the gain schedule's {valid.size} points are close to losing controllability "
                f"(smallest margin {margin:.2g} < {warn_below:g} at {where}). As in paper Remark 4.2, the arm's torque "
                "barely moves the load there: expect large gains; add damping at the passive joint (<dynamics damping> "
                "in the URDF) or narrow the schedule's range (ScheduleSpec(lower=..., upper=...)).",
                ComanipWarning, stacklevel=2,
            )
        sched = cls(axes, gains, state_names=names, discrete=discrete, dt=float(dt) if discrete else None,
                    max_midpoint_error=max_err, valid=valid)
        if sched.excluded:
            warnings.warn(_excluded_message(arm, sched, at), ComanipWarning, stacklevel=2)
        return sched


def _max_points_message(size: int, spec: ScheduleSpec, max_err: float) -> str:
    """The warning of a refinement stopped by ``max_points``, with a tolerance that accepts the grid."""
    err = max(max_err, float(spec.tol or 0.0), 1e-12)
    scale = 10.0 ** math.floor(math.log10(err))
    accept = min(math.ceil(err / scale * (1 + 1e-9)) * scale, 0.5)  # err rounded up to one digit
    return (
        f"gain schedule refinement stopped at {size} grid points (max_points = {spec.max_points}): between them "
        f"the interpolated gain may be off by up to {max_err:.2g} relative, for a tolerance of {spec.tol:g}. To "
        f"accept that, set the tolerance to {accept:.2g} (scenario key controller.schedule_tol = {accept:.2g}; on the "
        f"command line: comanip simulate ... --set controller.schedule_tol={accept:.2g}; in Python: "
        f"ScheduleSpec(tol=...)); to refine further, raise the cap (controller.schedule_max_points, above "
        f"{spec.max_points}; ScheduleSpec(max_points=...)): one Riccati solve, about 1.5 ms, per grid point"
    )


def _excluded_message(arm: PlanarArm, sched: GainSchedule, at: Sequence[float] | None) -> str:
    """One warning for the points left out: how many, where (per joint), and what the controller does."""
    names = list(arm.active_names)
    bad = np.argwhere(~sched.valid)
    parts = []
    combos = 1
    for j, axis in enumerate(sched.axes):
        values = sorted({int(i) for i in bad[:, j]})
        combos *= len(values)
        if len(axis) > 1 and len(values) == len(axis):
            parts.append(f"{names[j]} any")
        else:
            shown = ", ".join(f"{math.degrees(float(axis[i])):.4g}°" for i in values[:6])
            parts.append(f"{names[j]} ∈ {{{shown}{', …' if len(values) > 6 else ''}}}")
    # every combination of the values listed, or some of them
    where = " × ".join(parts) if combos == len(bad) else "some combinations of " + " and ".join(parts)
    first = ", ".join(f"{names[j]} = {math.degrees(x):.4g}°" for j, x in enumerate(sched.excluded[0]))
    text = (
        f"the gain schedule leaves out {len(bad)} of its {sched.size} grid points, where the linearised model is "
        f"not stabilisable (paper Remark 4.2: the torques cannot move the load's swing there): at {where} "
        f"(e.g. {first}). The controller's workspace guard stops the reference before it "
        "reaches their cells (where their gains, copied from the nearest controllable point, would count). "
        "To control the arm there, add damping at the passive joint (<dynamics damping> "
        "in the URDF)."
    )
    if at is not None and sched.excluded_weight(list(np.atleast_1d(np.asarray(at, dtype=float)))) > 0.0:
        text += " The initial configuration is in a cell next to one of them: only motions away from it are followed."
    return text


def exact_gain(arm: PlanarArm, q_active: Sequence[float] | float, Q: Weight, R: Weight, *, dt: float | None = None,
               discrete: bool = False) -> np.ndarray:
    """The LQR gain solved at exactly this configuration (for checks; solves a Riccati equation)."""
    na = arm.n - 1
    Qm = weight_matrix("Q", Q, 2 * arm.n, definite=False)
    Rm = weight_matrix("R", R, na, definite=True)
    eq = arm.hanging_equilibrium(list(np.atleast_1d(np.asarray(q_active, dtype=float))))
    A, B, _ = linear_matrices(arm, np.asarray(eq.q))
    if discrete:
        A, B = zoh(A, B, float(dt))  # type: ignore[arg-type]
    return lqr_gain(A, B, Qm, Rm, discrete=discrete)[0]
