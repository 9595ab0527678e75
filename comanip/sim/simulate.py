"""One closed-loop co-manipulation run: operator → sensor → controller → plant, at the control rate.

Each control period ``k`` (time ``t = k·dt``) the operator pushes, the sensor measures, the controller
computes the torques and the plant integrates one period (:class:`PeriodLoop`, the specification). The
periods run in blocks: in compiled code (:class:`~comanip.sim.native.NativeLoop`) with the native
controller, the compiled plant and a compiled operator, else in Python (:class:`PeriodLoop`);
once per block :func:`simulate` checks for SIGINT/SIGTERM, hands full blocks to the log and the metrics and
updates the progress bar. Everything the loop needs is built and validated before the first period; the loop
itself only calls per-cycle code and writes preallocated arrays. The log (MCAP) is written about every
simulated second.

Memory: the rows are filled into a block of ``run.flush_every`` simulated seconds (at most the run), which is
handed to the log and to the online metrics (:class:`~comanip.sim.metrics.MetricsAccumulator`) when full and
then reused, so that a run of any length needs the memory of one block — unless the caller asks for the whole
recording (``keep_recording=True``, the Python API's default), which costs ``Recording.bytes_per_row``
(4n + 3·n_active + 10 doubles and 5 flags: 173 B for the penducobot) per control period, 0.17 MB per simulated
second at 1 kHz.
"""

from __future__ import annotations

import logging
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from comanip.cycle import Status
from comanip.exceptions import ComanipError, DivergenceError, InvalidParameter
from comanip.model import PlanarArm
from comanip.otg import events_of
from comanip.scenario import Scenario, check_duration
from comanip.scenario.build import load_arm
from comanip.sim.metrics import Metrics, MetricsAccumulator
from comanip.sim.native import NativeLoop
from comanip.sim.operators import (
    CSVForce,
    Direction,
    Operator,
    PiecewiseLinearForce,
    RampForce,
    SineForce,
    StepForce,
    VirtualOperator,
)
from comanip.sim.plant import DivergenceLimits, LinearPlant, NonlinearPlant
from comanip.sim.recording import Event, Recording, otg_event
from comanip.sim.sensor import ForceSensor, SensorFault, SensorParams

__all__ = ["PeriodLoop", "SimulationResult", "build_controller", "build_operator", "simulate"]

_log = logging.getLogger("comanip")


@dataclass(frozen=True)
class SimulationResult:
    """What a run produced.

    Attributes:
        recording: every signal, one row per control period (trimmed to what ran); None when the run was
            asked not to keep it (``simulate(..., keep_recording=False)``).
        metrics: the run's figures (None if fewer than two periods ran).
        status: ``"completed"``, ``"diverged"`` or ``"interrupted"``.
        error: the divergence or interruption message, if any.
        wall_time: [s] spent in the loop; real_time_factor: simulated seconds per wall second.
        log_path: the MCAP file written, if any.
        stop_signal: the signal number (SIGINT, SIGTERM) that stopped an ``"interrupted"`` run, else None.
        rows: the control periods that ran (recorded rows), kept or not.
    """

    recording: Recording
    metrics: Metrics | None
    status: str
    error: str | None
    wall_time: float
    real_time_factor: float
    scenario: Scenario
    arm: PlanarArm = field(repr=False)
    log_path: Path | None = None
    stop_signal: int | None = None
    rows: int = 0


# --------------------------------------------------------------------------- #
# building blocks from a scenario                                             #
# --------------------------------------------------------------------------- #
def build_operator(scenario: Scenario, arm: PlanarArm) -> Operator:
    """The operator model that ``[operator]`` describes."""
    op = scenario.operator
    direction = Direction(op.direction, op.direction_angle, op.direction_rate)
    if op.kind == "sine":
        return SineForce(direction, op.amplitude, op.period, op.phase, op.offset)
    if op.kind == "step":
        return StepForce(direction, op.level, op.t_on, op.t_off)
    if op.kind == "ramp":
        return RampForce(direction, op.level, op.t_start, op.rise, op.t_end)
    if op.kind == "table":
        return PiecewiseLinearForce(direction, op.times, op.values)
    if op.kind == "csv":
        return CSVForce(scenario.resolve(op.path or ""), direction, source=scenario.source)
    # goal: the virtual operator
    if op.goal_active is not None:
        q = arm.configuration(op.goal_active, 0.0)
        goal = tuple(float(x) for x in arm.handle_position(q))
    else:
        goal = tuple(op.goal or ())
    return VirtualOperator(
        goal, stiffness=op.stiffness, damping=op.damping, f_max=op.f_max, delay=op.delay,
        release_distance=op.release_distance, release_speed=op.release_speed,
        regrab_distance=op.regrab_distance, t_start=op.t_start, dt=scenario.run.dt,
    )


def build_controller(scenario: Scenario, arm: PlanarArm, q0: np.ndarray, backend: str | None = None):  # type: ignore[no-untyped-def]
    """The controller model that ``[controller]`` describes, starting at ``q0`` (gains precomputed here), with
    the backend ``backend`` (default: ``controller.backend``)."""
    from comanip.control.controller import ControllerModel, ControllerParams
    from comanip.control.schedule import ScheduleSpec, default_points
    from comanip.otg import OTGParams, Thresholds
    from comanip.scenario.defaults import default_weights

    c = scenario.controller
    th_kwargs = {"on_pos": c.threshold_pos, "on_neg": c.threshold_neg}
    if c.hysteresis is not None:
        th_kwargs["hysteresis"] = c.hysteresis
    otg_kwargs: dict = {}
    for key, name in (("stale_timeout", "stale_timeout"), ("force_max", "force_max"), ("turn_rate", "turn_rate_max")):
        if getattr(c, key) is not None:
            otg_kwargs[name] = getattr(c, key)
    otg = OTGParams(
        v0=c.v0, eps_r=c.eps_r, eps_f=c.eps_f, dt=scenario.run.dt, thresholds=Thresholds(**th_kwargs),
        filter_tau=c.filter_tau, v_max=c.v_max, **otg_kwargs,
    )
    Q, R = (c.Q, c.R) if c.Q is not None and c.R is not None else default_weights(arm, q0, dt=scenario.run.dt)
    if c.Q is not None:
        Q = c.Q
    if c.R is not None:
        R = c.R
    act = list(arm.active_indices)
    points = c.schedule_points if c.schedule_points is not None else default_points(len(act))
    if points == 1:
        schedule = ScheduleSpec.single(q0[act].tolist())
    else:
        schedule = ScheduleSpec(points=points, tol=c.schedule_tol, max_points=c.schedule_max_points)
    params = ControllerParams(
        otg=otg, Q=list(Q), R=list(R), schedule=schedule, discrete=c.discrete,
        compensate_operator=c.compensate_operator,
    )
    return ControllerModel.build(arm, params, q0.tolist(), backend=backend or c.backend or "auto")


def build_sensor(scenario: Scenario) -> ForceSensor:
    s = scenario.sensor
    faults = tuple(SensorFault(float(f["t_start"]), float(f["t_end"]), str(f.get("kind", "nan"))) for f in s.faults)
    if len(s.bias) != 2:
        raise InvalidParameter("sensor.bias", list(s.bias), "two numbers [N] (in-plane components)")
    params = SensorParams(s.noise, (s.bias[0], s.bias[1]), s.cutoff, s.dropout, s.latency, s.seed, faults)
    return ForceSensor(params, scenario.run.dt)


def initial_configuration(scenario: Scenario, arm: PlanarArm) -> np.ndarray:
    """The reference's initial configuration: the scenario's active angles and the hanging load."""
    r = scenario.robot
    if r.q_active is not None:
        qa = np.asarray(r.q_active, dtype=float)
    else:
        ranges = [arm.usable_range(i) for i in arm.active_indices]
        qa = np.array([0.5 * (lo + hi) if ok else 0.0 for lo, hi, ok in ranges])  # the middle, 0 where none
    if r.q_passive == "hanging":
        return np.array(arm.hanging_equilibrium(qa).q)
    return arm.configuration(qa, float(r.q_passive))


def plant_arm(scenario: Scenario, arm: PlanarArm) -> PlanarArm:
    """The plant's model: the controller's, or another URDF, with scaled masses and other damping."""
    p = scenario.plant
    if p.urdf is None and not p.mass_scale and not p.damping:
        return arm
    from comanip.sim.mismatch import perturbed_urdf

    if p.urdf is not None:
        base = load_arm(scenario, urdf=p.urdf)
    else:
        base = arm
    if base.urdf is None:
        raise ComanipError("the plant's model has no URDF text to perturb; load the robot from a URDF file")
    xml = perturbed_urdf(base.urdf, mass_scale=p.mass_scale, damping=p.damping)
    return load_arm(scenario, xml=xml, source=f"{base.source} (plant: perturbed)")


# --------------------------------------------------------------------------- #
# the per-period loop                                                         #
# --------------------------------------------------------------------------- #
class PeriodLoop:
    """The per-period loop in plain Python, for any operator, controller and plant: the specification of
    :class:`~comanip.sim.native.NativeLoop`, which runs the same blocks compiled and is tested against it.

    Each control period ``k`` (time ``t = k·dt``):

    1. the operator looks at the plant's handle (position, velocity, and the unit tangent ``J[:, a] / ‖J[:, a]‖``
       of the first active joint ``a``) and applies a force ``F`` (in-plane, [N]);
    2. the sensor turns ``F`` into a measurement (noise, bias, filter, dropouts, latency, faults);
    3. the controller (OTG → IK → feedforward → LQR) computes the active torques from the plant's joint state
       and the measured force;
    4. the row of the period is recorded: the state at ``t`` and what is applied from ``t`` on;
    5. the plant integrates one period under those torques (zero-order hold) and ``F``; the applied (saturated)
       torques complete the row.

    Both loops append the block's events to the recording and raise
    :class:`~comanip.exceptions.DivergenceError` for a period whose step diverged, its row recorded.

    Args:
        operator, sensor: the operator and the force sensor, reset.
        controller: a controller model (either backend); its data is made here.
        plant: the plant (nonlinear or linear), reset at the initial state.
        rec: the recording (or block of it) the rows go to.
        first_active: the model index of the first active joint (its Jacobian column gives the tangent).
    """

    #: Periods per block of :func:`simulate` (about 25 ms of wall time).
    block_rows = 250

    def __init__(self, operator: Operator, sensor: ForceSensor, controller: Any, plant: Any, rec: Recording,
                 first_active: int) -> None:
        self.operator, self.sensor, self.controller, self.plant, self.rec = operator, sensor, controller, plant, rec
        self.first_active = first_active
        self.dt = float(controller.dt)
        self.data = controller.create_data()
        self.inp, self.out = controller.create_input(self.data), controller.create_output(self.data)
        self.force = np.zeros(2)  # the operator's true force, held by the plant over the period

    def run(self, k0: int, row0: int, count: int) -> int:
        """Periods ``k0 … k0 + count − 1`` into rows ``row0 …`` of the recording; returns ``count``.

        Raises:
            DivergenceError: the plant diverged; ``rec.count`` includes that period's row.
        """
        operator, sensor, controller, plant, rec = self.operator, self.sensor, self.controller, self.plant, self.rec
        inp, out, task = self.inp, self.out, self.out.task
        for j in range(count):
            k, i = k0 + j, row0 + j
            t = k * self.dt
            jx, jy = plant.handle_jac[:, self.first_active].tolist()
            norm = math.hypot(jx, jy) or 1.0
            fx, fy = operator.force(t, plant.handle_pos, plant.handle_vel, (jx / norm, jy / norm))
            mx, my, fresh = sensor.measure(t, fx, fy)
            inp.t, inp.fresh = t, fresh
            inp.q[:] = plant.q
            inp.v[:] = plant.v
            inp.force[:] = (mx, my)
            status = controller.update(self.data, inp, out)
            rec.plant_state[i] = plant.snapshot  # q, v, the handle's position and velocity at t
            rec.record_command(i, out)
            rec.forces[i] = (fx, fy, mx, my)
            rec.fresh[i] = fresh
            rec.events.extend(otg_event(ev) for ev in events_of(task))
            rec.count = i + 1  # the row is recorded: a divergence of the step below keeps it
            self.force[:] = (fx, fy)
            plant.step(out.tau, self.force)
            rec.tau[i] = plant.applied_torque
            rec.saturated[i] = plant.saturated or bool(status & Status.SATURATED)
        return count


# --------------------------------------------------------------------------- #
# the run                                                                      #
# --------------------------------------------------------------------------- #
class _Progress:
    """A one-line progress bar on a terminal (stderr), updated at most 5 times per second."""

    def __init__(self, total: float, enabled: bool) -> None:
        self.total, self.enabled = total, enabled
        self.t0 = time.perf_counter()
        self.next = 0.0

    def __call__(self, t: float) -> None:
        now = time.perf_counter()
        if not self.enabled or now < self.next:
            return
        self.next = now + 0.2
        frac = min(1.0, t / self.total)
        rtf = t / max(now - self.t0, 1e-9)
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r[{bar:<30}] {100 * frac:5.1f}%  t = {t:7.2f} / {self.total:g} s  ({rtf:5.1f}× real time)")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\r" + " " * 80 + "\r")
            sys.stderr.flush()


def simulate(
    scenario: Scenario,
    *,
    out: str | Path | None = None,
    duration: float | None = None,
    progress: bool | None = None,
    on_row: Callable[[int], None] | None = None,
    start_time_ns: int | None = None,
    keep_recording: bool = True,
    backend: str | None = None,
) -> SimulationResult:
    """Run a scenario.

    Args:
        scenario: the validated scenario.
        out: an MCAP log to write (default: ``scenario.output.mcap``, or none). Its lock is taken before the
            run is built: while another run writes the same file, this one is refused at once
            (:class:`comanip.log.LogInUse`).
        duration: overrides ``run.duration`` [s].
        progress: show a progress bar (default: when stderr is a terminal).
        on_row: called with the row index after every period (tests and tools; not for per-cycle work).
        start_time_ns: the log time [ns since the Unix epoch] of simulated time 0 (default: the wall clock
            when ``simulate`` is called), so that viewers show the run at its date.
        keep_recording: return every row in ``result.recording``, at ``Recording.bytes_per_row`` per control
            period (173 B for the penducobot: 0.17 MB per simulated second at 1 kHz, 0.62 GB per hour). False
            (what ``comanip simulate`` does): the rows go to the log and to the metrics in blocks of
            ``run.flush_every`` seconds and are dropped, so memory does not grow with the duration.
        backend: the controller's backend, overriding ``controller.backend`` (``"auto"``, ``"python"``,
            ``"native"``).

    Returns:
        The result; a divergence ends the run early with status ``"diverged"`` (the recording and the log
        keep everything up to it), a SIGINT/SIGTERM with ``"interrupted"``. The metrics are computed block by
        block by :class:`~comanip.sim.metrics.MetricsAccumulator` (while the run goes on when the recording is
        not kept; after the loop, in the same blocks, when it is), equal to
        :func:`~comanip.sim.metrics.compute_metrics` on the whole recording (``rows`` the planned number of
        periods) to round-off.
    """
    dt = scenario.run.dt
    total = check_duration(duration if duration is not None else scenario.run.duration, dt, option="duration",
                           source=scenario.source)
    rows = round(total / dt)
    start_ns = time.time_ns() if start_time_ns is None else start_time_ns
    arm = load_arm(scenario)
    out_path = Path(out) if out is not None else (Path(scenario.output.mcap) if scenario.output.mcap else None)
    logger = None
    if out_path is not None:
        from comanip.log import McapLogger

        logger = McapLogger(out_path, arm, tf_rate=scenario.run.tf_rate, scenario=scenario.to_dict(),
                            flush_every=scenario.run.flush_every, start_time_ns=start_ns)
        logger.start()  # takes the file's lock: refused here, before the set-up, if another run writes it
    try:
        q0 = initial_configuration(scenario, arm)
        controller = build_controller(scenario, arm, q0, backend)
        parm = plant_arm(scenario, arm)
        limits = DivergenceLimits(max_velocity=scenario.plant.max_velocity)
        plant: NonlinearPlant | LinearPlant
        if scenario.plant.model == "linear":
            plant = _linear_plant(arm, q0, dt, limits, parm)
        else:
            plant = NonlinearPlant(parm, dt, substeps=scenario.plant.substeps, limits=limits)
        x0 = q0.copy()
        if scenario.plant.initial_error is not None:
            err = np.asarray(scenario.plant.initial_error, dtype=float)
            if err.shape != (arm.n,):
                raise InvalidParameter(
                    "plant.initial_error", list(err), f"{arm.n} angles, one per joint {list(arm.joint_names)}"
                )
            x0 += err
        plant.reset(x0)
        operator = build_operator(scenario, parm)
        operator.reset()
        sensor = build_sensor(scenario)
        flush_rows = max(1, min(rows, round(scenario.run.flush_every / dt)))
        rec = Recording(dt, rows if keep_recording else flush_rows, arm.joint_names, arm.active_names)
        acc = MetricsAccumulator(arm, v0=scenario.controller.v0, rows=rows)
    except BaseException:
        if logger is not None:
            logger.discard()  # the run never began: no log written, an existing one at out_path is kept
        raise
    bar = _Progress(total, sys.stderr.isatty() if progress is None else progress)

    status, error = "completed", None
    stop_signal: int | None = None
    from comanip.log import finish_on_signals

    # the per-period loop: compiled when the controller, the plant and the operator all are, else in Python
    loop_type = NativeLoop if NativeLoop.supports(operator, controller, plant) else PeriodLoop
    loop = loop_type(operator, sensor, controller, plant, rec, arm.active_indices[0])
    block = 1 if on_row is not None else loop.block_rows
    k = 0
    flushed = 0  # rows of the block handed to the log and the metrics
    recycle = not keep_recording
    t_wall0 = time.perf_counter()
    try:
        with finish_on_signals(logger) as stop:
            while k < rows:  # once per block: the signals, the rows' callback, the flush, the progress bar
                if stop.requested:
                    status, error = "interrupted", f"stopped by {stop.signal_name} at t = {k * dt:.3f} s"
                    stop_signal = stop.signum
                    break
                count = min(block, rows - k, flushed + flush_rows - rec.count)  # a block never crosses a flush
                loop.run(k, rec.count, count)
                k += count
                if on_row is not None:
                    on_row(k - 1)
                if rec.count - flushed >= flush_rows:
                    rec.fill_time(flushed, rec.count)
                    if logger is not None:  # copied and written by the log's thread while the loop goes on
                        logger.write_rows(rec, flushed, rec.count, wait=False)
                    if recycle:  # the block's rows are measured, then dropped
                        acc.add_recording(rec, flushed, rec.count)
                        rec.recycle()
                    flushed = rec.count
                bar(k * dt)
    except DivergenceError as e:
        status, error = "diverged", str(e)
        i = rec.count - 1  # the loop recorded the row of the period that diverged
        rec.tau[i] = 0.0  # the period that diverged applied nothing recorded
        rec.saturated[i] = False
        rec.events.append(Event(e.time, "divergence", str(e), 5))
        _log.error("%s", e)
    except BaseException as e:  # an error of the log or a bug: keep what was logged, then let it through
        rec.fill_time(flushed, rec.count)
        if logger is not None:
            logger.abort(f"run stopped by {type(e).__name__}: {e}")
        raise
    finally:
        bar.close()
    wall = time.perf_counter() - t_wall0
    ran = rec.first_row + rec.count
    if status == "interrupted":
        rec.events.append(Event(ran * dt, "interrupted", error or "interrupted", 3))
    rec.fill_time(flushed, rec.count)
    # a kept recording is measured after the loop, in the blocks a streamed one is (the same numbers)
    for a in range(0 if keep_recording else flushed, rec.count, flush_rows):
        acc.add_recording(rec, a, min(a + flush_rows, rec.count))
    try:
        metrics = acc.result() if ran > 1 else None
        if logger is not None:
            if rec.count > flushed:
                logger.write_rows(rec, flushed, rec.count)
            logger.finish(metrics.to_dict() if metrics else None, status=status)
    except BaseException as e:  # the log is left valid (and the signal handlers restored) whatever failed
        if logger is not None:
            logger.abort(f"run stopped by {type(e).__name__}: {e}")  # nothing to do once finished
        raise
    recording = None
    if keep_recording:
        recording = rec if rec.count == rec.rows else rec.trimmed()  # a whole run is returned as it is
    return SimulationResult(
        recording=recording,
        metrics=metrics,
        status=status,
        error=error,
        wall_time=wall,
        real_time_factor=(ran * dt) / wall if wall > 0 else math.inf,
        scenario=scenario,
        arm=arm,
        log_path=out_path,
        stop_signal=stop_signal,
        rows=ran,
    )




def _linear_plant(
    arm: PlanarArm, q0: np.ndarray, dt: float, limits: DivergenceLimits, parm: PlanarArm
) -> LinearPlant:
    """The model linearised at the initial equilibrium, in the model's joint order, with the force input."""
    from comanip.control.linearize import linear_matrices

    eq = arm.hanging_equilibrium(q0[list(arm.active_indices)], near=float(q0[arm.passive_index]))
    A, B, _ = linear_matrices(arm, np.asarray(eq.q), model_order=True)
    n = arm.n
    minv = np.linalg.inv(arm.mass_matrix(eq.q))
    BF = np.vstack([np.zeros((n, 2)), minv @ arm.handle_jacobian(eq.q).T])
    return LinearPlant(A, B, BF, eq.q, eq.active_torque, dt, effort_limit=arm.effort_limit[list(arm.active_indices)],
                       limits=limits, joint_names=arm.joint_names, arm=parm)
