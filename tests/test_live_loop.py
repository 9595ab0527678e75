"""The live loop without a server: the operator's messages, the live parameters, the loop's pacing, its watchdog
and the controller swap at STOP (the simulated 2-joint crane, in real time: each loop test runs 1–4 s), on both
loops (``loop``: the compiled one and the Python specification) where the test is about the loop."""

from __future__ import annotations

import gc
import itertools
import json
import math
import threading
import time

import numpy as np
import pytest

from comanip.exceptions import ComanipError
from comanip.live import LIVE_PARAMETERS, LiveSession, OperatorInput
from comanip.live.operator import MAX_MESSAGE_BYTES, parse_force
from comanip.scenario.defaults import default_scenario
from comanip.sim.simulate import build_controller, initial_configuration


def crane_controller():
    """The default crane scenario (a coarser schedule tolerance: a quicker build) and its controller."""
    from comanip.scenario.build import load_arm

    scenario = default_scenario("crane_2dof").with_values({"controller.schedule_tol": 0.05})
    arm = load_arm(scenario)
    return scenario, build_controller(scenario, arm, initial_configuration(scenario, arm))


@pytest.fixture(scope="module")
def crane():
    return crane_controller()


@pytest.fixture(params=["native", "python"])
def loop(request):
    """The real-time loop of the session (LiveSession's ``loop``)."""
    return request.param


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


# --------------------------------------------------------------------------- operator messages
def test_force_messages_and_twists_are_read_in_the_plane():
    assert parse_force(b'{"x": 3.5, "y": -2}') == (3.5, -2.0)
    assert parse_force('{"linear": {"x": 1, "y": -0.5, "z": 9}, "angular": {"z": 1}}', 10.0) == (10.0, -5.0)
    assert parse_force(b'{"linear": {"x": 1}}', 4.0) == (4.0, 0.0)


@pytest.mark.parametrize("data, reason", [
    (b"not json", "malformed"), (b"[1, 2]", "malformed"), (b'{"x": 1}', "malformed"),
    (b'{"x": "1", "y": 0}', "malformed"), (b'{"x": true, "y": 0}', "malformed"),
    (b'{"x": NaN, "y": 0}', "malformed"), (b'{"x": Infinity, "y": 0}', "malformed"),
    (b'{"x": 1e400, "y": 0}', "malformed"), (b'{"linear": 3}', "malformed"), (b"\xff\xfe", "malformed"),
    (b'{"x": 1, "y": 0, "pad": "' + b"a" * MAX_MESSAGE_BYTES + b'"}', "oversized"),
    (b'{"x": 1000, "y": 0}', "above force_max"),
])
def test_bad_messages_are_dropped_counted_and_leave_the_reading(data, reason):
    clock = FakeClock()
    op = OperatorInput(force_max=150.0, clock=clock)
    assert op.receive(b'{"x": 5, "y": 1}', source="a")
    assert not op.receive(data, source="b")
    assert op.dropped[reason] == 1 and op.dropped_total == 1 and op.accepted == 1
    out = np.zeros(2)
    assert op.current(out) and out.tolist() == [5.0, 1.0]


def test_the_reading_is_zero_once_no_sample_came_for_100_ms_or_its_client_left():
    clock = FakeClock()
    op = OperatorInput(clock=clock)
    out = np.full(2, 7.0)
    assert not op.current(out) and out.tolist() == [0.0, 0.0]  # nothing yet
    op.push(6.0, 0.0, source="a")
    clock.now += 0.099
    assert op.current(out) and out.tolist() == [6.0, 0.0]
    clock.now += 0.002  # 101 ms old
    assert not op.current(out) and out.tolist() == [0.0, 0.0]
    op.push(6.0, 0.0, source="a")
    op.release("b")  # another client left: the newest sample is a's
    assert op.current(out) and out[0] == 6.0
    op.release("a")
    assert not op.current(out) and out.tolist() == [0.0, 0.0]
    op.push(6.0, 0.0)
    op.close()  # the session stops: the operator lets go, for good
    assert not op.current(out) and not op.push(6.0, 0.0) and op.dropped["closed"] == 1


# --------------------------------------------------------------------------- live parameters
def test_every_live_parameter_reads_and_a_valid_value_is_taken(crane, loop):
    scenario, controller = crane
    s = LiveSession(scenario, serve=False, controller=controller, loop=loop)
    values = s.parameters
    assert set(values) == set(LIVE_PARAMETERS)
    c = scenario.controller
    assert (values["v0"], values["threshold_pos"], values["threshold_neg"], values["eps_r"], values["eps_f"]) == (
        c.v0, c.threshold_pos, c.threshold_neg, c.eps_r, c.eps_f)
    s.set_parameters(v0=0.15, eps_f=0.4, hysteresis=0.5)
    assert s.parameters["v0"] == 0.15 and s.parameters["eps_f"] == 0.4 and s.parameters["hysteresis"] == 0.5
    pending = s.loop.pending  # the loop takes it at the next STOP
    assert pending is not None and pending.params.otg.v0 == 0.15
    assert pending.schedule is controller.schedule  # the gains are kept, no Riccati solve


@pytest.mark.parametrize("values", [
    {"v0": -1.0}, {"v0": 0.3}, {"v0": math.nan}, {"v0": True}, {"v0": "0.1"}, {"threshold_neg": 2.0},
    {"hysteresis": 10.0}, {"eps_f": 0.0}, {"eps_r": 1e-4}, {"stiffness": 1.0},
])
def test_an_invalid_value_is_refused_as_a_scenario_value_and_nothing_changes(crane, values):
    scenario, controller = crane
    s = LiveSession(scenario, serve=False, controller=controller)
    before = s.parameters
    with pytest.raises(ComanipError):
        s.set_parameters(**values)
    key = next(iter(values))
    if key in LIVE_PARAMETERS and isinstance(values[key], float) and math.isfinite(values[key]):
        with pytest.raises(ComanipError):  # the same value in a scenario is refused too
            scenario.with_values({f"controller.{key}": values[key]})
    assert s.parameters == before and s.loop.pending is None


# --------------------------------------------------------------------------- the loop
def _push_for(session: LiveSession, fx: float, fy: float, seconds: float, rate: float = 100.0) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        session.push(fx, fy)
        time.sleep(1.0 / rate)


def test_the_loop_keeps_the_wall_clock_and_reports_its_timing(crane, loop):
    scenario, controller = crane
    s = LiveSession(scenario, serve=False, controller=controller, loop=loop)
    t0 = time.monotonic()
    stats = s.run(duration=1.5)
    wall = time.monotonic() - t0
    # the periods run plus those skipped fill the wall time the run took (it never slows down)
    assert stats.periods >= 1500 and 0.95 <= stats.real_time_ratio <= 1.05, stats.table()
    assert (stats.periods + stats.skipped) * stats.dt <= wall + 0.05
    assert stats.sim_time == pytest.approx(stats.periods * stats.dt)
    assert 0 <= stats.jitter_p50 <= stats.jitter_p99 <= max(stats.jitter_max, 1e-6) + 1e-6
    assert 0 < stats.controller_mean <= stats.controller_max and stats.controller_mean < stats.dt
    assert stats.status == "completed" and stats.watchdog_stops == 0
    print(stats.table())  # the real-time figures are reported, not asserted (a loaded CI machine)


class StallingRobot:
    """A robot (the RobotIO seam) that stalls once, for ``stall`` seconds, at period ``at``."""

    def __init__(self, robot, at: int, stall: float) -> None:
        self.robot, self.at, self.stall, self.k = robot, at, stall, 0
        self.arm, self.dt = robot.arm, robot.dt
        self.applied_torque = robot.applied_torque

    @property
    def saturated(self):
        return self.robot.saturated

    def create_reading(self):
        return self.robot.create_reading()

    def read(self, reading):
        self.robot.read(reading)

    def write(self, tau):
        self.k += 1
        if self.k == self.at:
            time.sleep(self.stall)
        self.robot.write(tau)


def test_a_stall_stops_the_robot_through_the_fault_stop_then_it_restarts(crane):
    from comanip.live import RealTimeLoop

    scenario, controller = crane
    s = LiveSession(scenario, serve=False, controller=controller)
    robot = StallingRobot(s.robot, at=1500, stall=0.25)  # in cruise, 1.5 s into the push
    loop = RealTimeLoop(controller, robot)
    pusher = threading.Thread(target=_push_for, args=(s, 9.0, 0.0, 3.5))
    pusher.start()
    stats = loop.run(duration=3.0)
    pusher.join()
    assert 0.95 * 3.0 <= (stats.periods + stats.skipped) * stats.dt  # it did not slow down
    assert_stall_stopped_and_restarted(loop, stats, 1.499, scenario.controller.eps_f)


class FreezeProbe(StallingRobot):
    """A robot that notes, each period, how many objects the collector holds frozen."""

    def __init__(self, robot) -> None:
        super().__init__(robot, at=-1, stall=0.0)
        self.frozen: list[int] = []

    def read(self, reading):
        self.frozen.append(gc.get_freeze_count())
        self.robot.read(reading)


def test_the_python_loop_runs_with_the_objects_alive_at_its_start_frozen(crane):
    """A full pass of the cyclic collector over a large interpreter holds the GIL for up to hundreds of ms (a
    stall of the Python loop): while it runs, the objects alive at its start are frozen (``gc.freeze``: never
    scanned again), every period; at its end they are released, as before the run."""
    from comanip.live import RealTimeLoop

    scenario, controller = crane
    s = LiveSession(scenario, serve=False, controller=controller)
    robot = FreezeProbe(s.robot)
    garbage = [[i] for i in range(10_000)]  # objects alive at the start
    assert gc.get_freeze_count() == 0
    RealTimeLoop(controller, robot).run(duration=0.2)
    assert len(robot.frozen) >= 150 and min(robot.frozen) >= len(garbage)
    assert gc.get_freeze_count() == 0


def assert_stall_stopped_and_restarted(loop, stats, t_stall: float, eps_f: float) -> None:
    """The stall at ``t_stall`` [s] (at least 200 ms) tripped the watchdog, the generator's fault stop followed
    at once, the controller restarted once stopped (within eps_f) and, pushed on, moved again."""
    names = [(ev.name, ev.t) for ev in loop.events]
    # (a loaded machine may stall the loop once more: the figures below hold for the stall made here)
    assert stats.watchdog_stops >= 1 and stats.skipped >= 200, stats.table()
    watchdog = [t for name, t in names if name == "live.watchdog" and t >= t_stall]
    fault = [t for name, t in names if name == "otg.fault" and t >= t_stall]
    restart = [t for name, t in names if name == "live.restart" and t >= t_stall]
    assert watchdog and fault and restart, names
    assert watchdog[0] <= t_stall + 2e-3 and watchdog[0] <= fault[0] <= watchdog[0] + 2e-3
    assert fault[0] <= restart[0] <= fault[0] + eps_f + 2e-3  # a stop within eps_f
    # pushed on, it moves again after the restart
    assert any(name == "otg.rising" and t > restart[0] for name, t in names), names


def test_new_parameters_wait_for_the_stop(crane, loop):
    scenario, controller = crane
    # a watchdog of 0.5 s: a loaded machine's stall must not stop this motion (not what is tested here)
    s = LiveSession(scenario, serve=False, controller=controller, watchdog=0.5, loop=loop)
    speeds: list[tuple[float, float, str]] = []

    def operator() -> None:
        _push_for(s, 9.0, 0.0, 1.3)  # cruise at v0 = 0.2 from 0.6 s on
        s.set_parameters(v0=0.1)  # while moving
        _push_for(s, 9.0, 0.0, 0.3)
        st = s.state()
        speeds.append((st["t"], st["ref_speed"], st["phase"]))  # still 0.2: the old controller
        time.sleep(0.6)  # released: stops within 0.1 + eps_f
        _push_for(s, 9.0, 0.0, 1.2)
        st = s.state()
        speeds.append((st["t"], st["ref_speed"], st["phase"]))

    th = threading.Thread(target=operator)
    s.start()
    th.start()
    th.join()
    stats = s.stop()
    (_, v_moving, ph_moving), (_, v_after, ph_after) = speeds
    assert ph_moving == "CRUISE" and v_moving == pytest.approx(0.2, abs=1e-9)
    assert ph_after == "CRUISE" and v_after == pytest.approx(0.1, abs=1e-9)
    assert stats.swaps == 1
    events = [(ev.name, ev.t) for ev in s.loop.events]
    swap_t = next(t for name, t in events if name == "live.parameters")
    stop_t = max(t for name, t in events if name == "otg.phase" and t <= swap_t)
    assert swap_t - stop_t <= 2e-3  # taken at the period the generator reached STOP


def test_push_from_python_moves_the_handle_along_the_force(crane, loop):
    scenario, controller = crane
    with LiveSession(scenario, serve=False, controller=controller, loop=loop) as s:
        p0 = np.array(s.state()["handle_pos"])
        _push_for(s, 0.0, -9.0, 2.0)  # along -e2
        time.sleep(0.8)
        st = s.state()
    d = np.array(st["handle_pos"]) - p0
    assert d[1] < -0.4 * 0.2 * 1.0 and abs(d[0]) <= 0.2 * abs(d[1]), d
    assert math.hypot(*st["handle_vel"]) < 1e-3 and st["phase"] == "STOP"
    json.dumps(st, allow_nan=False)


def test_measured_rows_give_simulates_metrics_and_pass_every_block_on():
    """MeasuredRows (a loop's logger) measures blocks in its own thread: over a simulated run's rows, handed over
    in blocks as a loop does, its metrics are those of ``simulate`` (the same accumulator, other block bounds:
    equal to round-off), and every block reaches the log unchanged, in order."""
    from comanip.live.measure import MeasuredRows
    from comanip.scenario import load_scenario, paper_scenario_path
    from comanip.scenario.build import load_arm
    from comanip.sim.simulate import simulate

    scenario = load_scenario(paper_scenario_path()).with_values({"run.duration": 3.0})
    res = simulate(scenario, progress=False)
    rec, ref = res.recording, res.metrics
    handed: list[tuple[int, int, float]] = []

    class Log:
        def write_rows(self, r, start, stop, *, wait=True):
            handed.append((start, stop, float(r.q[stop - 1, 0])))

    sink = MeasuredRows(Log(), load_arm(scenario), v0=scenario.controller.v0, rows=rec.count)
    bounds = [*range(0, rec.count, 317), rec.count]
    for start, stop in itertools.pairwise(bounds):
        sink.write_rows(rec, start, stop, wait=False)
    got = sink.metrics()
    assert [(a, b) for a, b, _ in handed] == list(itertools.pairwise(bounds))
    assert [x for *_, x in handed] == [float(rec.q[b - 1, 0]) for b in bounds[1:]]
    for name, value in vars(ref).items():
        assert np.allclose(getattr(got, name), value, rtol=1e-12, atol=1e-12, equal_nan=True), name
    assert MeasuredRows(None, load_arm(scenario), v0=0.2, rows=10).metrics() is None  # no rows: no metrics
