"""The compiled real-time loop (comanip/native/realtime.cpp, :class:`comanip.live.native.NativeRealTimeLoop`)
against its specification, the Python loop (:class:`comanip.live.loop.RealTimeLoop`): the same rows for the same
scenario and force, the stop, the duration, the controller swap at STOP, the force mailbox's timeout, the
watchdog (a robot port whose read blocks once) and the log overrun. Each test runs the 2-joint crane in real time
for at most a few seconds."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from comanip.compiled import native_module
from comanip.live import OperatorInput, RealTimeLoop, SimulatedRobot
from comanip.live.native import NativeRealTimeLoop
from comanip.sim.recording import Recording
from comanip.sim.simulate import initial_configuration, plant_arm
from tests.test_live_loop import assert_stall_stopped_and_restarted, crane_controller

nat = native_module()
pytestmark = pytest.mark.skipif(nat is None, reason="comanip was installed without its compiled part")

FORCE = (9.0, 0.0)  # [N] along e1: above the crane's threshold, it cruises


@pytest.fixture(scope="module")
def crane():
    return crane_controller()


class RowSink:
    """A log that keeps copies of the rows handed to it (optionally slow on its first call)."""

    def __init__(self, first_delay: float = 0.0) -> None:
        self.parts: list[Recording] = []
        self.first_delay = first_delay

    def write_rows(self, rec: Recording, start: int, stop: int, *, wait: bool = True) -> None:
        if self.first_delay and not self.parts:
            time.sleep(self.first_delay)
        part = rec.copy_rows(start, stop)
        part.fill_time(0, part.count)
        self.parts.append(part)

    def rows(self, name: str) -> np.ndarray:
        return np.concatenate([getattr(p, name) for p in self.parts])

    def periods(self) -> np.ndarray:
        return np.concatenate([np.arange(p.first_row, p.first_row + p.count) for p in self.parts])


def _robot(scenario, controller, timeout: float = 1e6):
    """The simulated crane and its operator (a sample that never times out unless asked: rows depend on the
    period, not on the wall clock)."""
    from comanip.scenario.build import load_arm

    arm = load_arm(scenario)
    op = OperatorInput(force_max=controller.params.otg.force_max, timeout=timeout)
    robot = SimulatedRobot(plant_arm(scenario, arm), initial_configuration(scenario, arm), scenario.run.dt, op,
                           substeps=scenario.plant.substeps, max_velocity=scenario.plant.max_velocity)
    return robot, op


def test_the_native_loop_records_the_rows_of_the_python_loop(crane):
    scenario, controller = crane
    runs = {}
    for cls in (RealTimeLoop, NativeRealTimeLoop):
        robot, op = _robot(scenario, controller)
        sink = RowSink()
        # no watchdog and no skip on a loaded machine: every period runs, whatever the wall clock did
        loop = cls(controller, robot, logger=sink, watchdog=10.0, max_catchup=10.0, flush_every=0.25,
                   on_stop=op.close)
        op.push(*FORCE)  # held from period 0 on (after the loop is made: the native loop's mailbox gets it)
        stats = loop.run(duration=1.2)
        runs[cls.__name__] = (sink, stats, list(loop.events))
    (py, py_stats, py_events), (cc, cc_stats, cc_events) = runs["RealTimeLoop"], runs["NativeRealTimeLoop"]
    assert py_stats.periods == cc_stats.periods > 1200 and cc_stats.log_overrun == 0
    assert py_stats.backend == "python" and cc_stats.backend == "native"
    np.testing.assert_array_equal(py.periods(), np.arange(py_stats.periods))
    np.testing.assert_array_equal(cc.periods(), np.arange(cc_stats.periods))
    # the same compiled controller and plant on the same inputs: equal to round-off (1e-12)
    for name in Recording.ARRAYS:
        a, b = py.rows(name), cc.rows(name)
        if a.dtype.kind == "f":
            np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12, err_msg=name)
        else:
            np.testing.assert_array_equal(b, a, err_msg=name)
    assert [(e.name, e.t, e.message) for e in cc_events] == [(e.name, e.t, e.message) for e in py_events]
    # it moved, then stopped: the force was zero from the stop on (period 1200)
    assert py.rows("ref_speed").max() > 0.1 and py.rows("phase")[-1] == 0
    assert np.all(cc.rows("force")[1200:] == 0.0) and np.all(cc.rows("force")[:1200, 0] == FORCE[0])


def test_a_stop_request_and_the_duration_end_the_run_smoothly(crane):
    scenario, controller = crane
    eps_f = scenario.controller.eps_f
    robot, op = _robot(scenario, controller)
    sink = RowSink()
    loop = NativeRealTimeLoop(controller, robot, logger=sink, on_stop=op.close)
    op.push(*FORCE)
    asked: list[int] = []

    def stop_later() -> None:
        time.sleep(1.0)  # in motion
        asked.append(loop.k)
        loop.request_stop()

    th = threading.Thread(target=stop_later)
    th.start()
    stats = loop.run()
    th.join()
    phase = sink.rows("phase")
    assert stats.status == "completed" and phase[-1] == 0 and np.count_nonzero(phase) > 500  # ended at STOP
    assert asked[0] <= stats.periods <= asked[0] + round((eps_f + 0.5) / stats.dt) + 5
    assert op.push(*FORCE) is False  # the operator let go
    # the duration: periods counted from the first deadline, then the stop (at rest: at once)
    robot, op = _robot(scenario, controller)
    stats = NativeRealTimeLoop(controller, robot, on_stop=op.close).run(duration=0.3)
    assert stats.periods == 301 and stats.sim_time == pytest.approx(0.301)


def test_a_new_controller_is_taken_at_stop_and_the_last_one_handed_over_wins(crane):
    scenario, controller = crane
    from comanip.live.params import LiveParameters

    robot, op = _robot(scenario, controller)
    loop = NativeRealTimeLoop(controller, robot, on_stop=op.close)
    params = LiveParameters(scenario, controller, loop.replace_controller)
    params.set({"v0": 0.12})
    params.set({"v0": 0.15})  # replaces the first before any STOP ran
    assert loop.pending is not None and loop.pending.params.otg.v0 == 0.15
    stats = loop.run(duration=0.1)  # at rest: taken at the first period
    assert stats.swaps == 1 and loop.controller.params.otg.v0 == 0.15 and loop.pending is None
    assert [e.t for e in loop.events if e.name == "live.parameters"] == [0.0]


def test_the_mailbox_force_times_out_is_cleared_and_closed():
    box = nat.ForceMailbox(0.1)
    assert box.read() == (0.0, 0.0, False)  # nothing yet
    box.set_force(3.0, -4.0)
    assert box.read() == (3.0, -4.0, True)
    time.sleep(0.13)  # older than 100 ms (a sleep is never shorter than asked)
    assert box.read() == (0.0, 0.0, False)
    box.set_force(1.0, 2.0)
    box.clear()  # its client left
    assert box.read() == (0.0, 0.0, False)
    box.set_force(1.0, 2.0)
    box.close()  # the operator let go, for good
    box.set_force(5.0, 5.0)
    assert box.read() == (0.0, 0.0, False)
    # the operator forwards what it accepts, and only that
    op = OperatorInput(timeout=0.1)
    op.forward = box2 = nat.ForceMailbox(0.1)
    assert op.receive(b'{"x": 2.5, "y": 1}', source="a") and not op.receive(b'{"x": NaN, "y": 0}')
    assert box2.read() == (2.5, 1.0, True)
    op.release("a")
    assert box2.read() == (0.0, 0.0, False)


def test_a_stalled_port_stops_the_robot_through_the_fault_stop_then_it_restarts(crane):
    scenario, controller = crane
    robot, op = _robot(scenario, controller)
    box = nat.ForceMailbox(op.timeout)
    port = nat.StallingPort(nat.SimulatedPort(robot.plant.compiled, box), 1000, 0.25)  # in cruise, 1 s in
    loop = NativeRealTimeLoop(controller, robot, port=port, mailbox=box, on_stop=op.close)
    op.push(*FORCE)
    stats = loop.run(duration=2.0)
    # the stalled read is period 1000's: the next period finds it late
    assert_stall_stopped_and_restarted(loop, stats, 1.0, scenario.controller.eps_f)


def test_blocks_the_log_does_not_take_in_time_are_counted_never_waited_for(crane):
    scenario, controller = crane
    robot, op = _robot(scenario, controller)
    sink = RowSink(first_delay=0.4)  # the first hand-over takes 0.4 s: the loop fills both blocks meanwhile
    loop = NativeRealTimeLoop(controller, robot, logger=sink, flush_every=0.05, blocks=2, on_stop=op.close)
    stats = loop.run(duration=0.8)
    logged = sink.periods()
    assert stats.log_overrun > 0 and len(logged) + stats.log_overrun == stats.periods, stats.table()
    assert np.all(np.diff(logged) > 0)  # in order, a gap where rows were lost
    np.testing.assert_allclose(sink.rows("t"), logged * stats.dt, rtol=0, atol=1e-12)
    assert 0.95 <= (stats.periods * stats.dt) / stats.wall_time  # it did not wait for the log


def test_the_cpu_latency_request_writes_zero_while_held_and_is_optional(tmp_path):
    """The PM QoS request: a 32-bit zero written to the file, held open while the block runs, closed after; a
    file that cannot be opened is no request (False), not an error."""
    import os
    import struct

    from comanip.live.native import cpu_latency_request

    path = tmp_path / "cpu_dma_latency"
    path.write_bytes(b"")
    with cpu_latency_request(str(path)) as granted:
        assert granted
        held = [p for p in os.listdir("/proc/self/fd") if os.path.realpath(f"/proc/self/fd/{p}") == str(path)]
        assert len(held) == 1
    assert struct.unpack("=i", path.read_bytes()) == (0,)
    assert not [p for p in os.listdir("/proc/self/fd") if os.path.realpath(f"/proc/self/fd/{p}") == str(path)]
    with cpu_latency_request(str(tmp_path / "missing" / "cpu_dma_latency")) as granted:
        assert granted is False
