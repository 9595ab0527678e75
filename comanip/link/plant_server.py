"""The robot's side of the link, simulated: :class:`PlantServer`, the plant of ``comanip simulate`` behind UDP.

What a robot driver does, with the simulator's nonlinear plant, force sensor and operator built from a scenario
(:mod:`comanip.sim.simulate`'s builders), paced in real time on this process's own monotonic clock. Each period:

1. drain the socket: the newest valid COMMAND (:mod:`comanip.link.packet`) is the torque held from now on, its
   sender the address measurements go to;
2. HOLDING until the first command without HOLD: the plant is frozen, the measurement of the initial state is sent
   (flag HOLDING). A HOLD after that is the controller's end: the server sends one last HOLDING measurement and
   ends (status ``"finished"``);
3. the **watchdog**: no command for ``watchdog_periods`` periods, the plant gets zero torque and the measurements
   carry WATCHDOG (reported once per episode on the log); after ``grace`` seconds of it the controller counts as
   lost and the server ends (status ``"controller lost"``);
4. step the plant one period under the torque (clipped to the effort limits: CLIPPED) and the operator's force,
   then the operator looks at the new state and the sensor measures the force it will apply next; the state and
   the measurement go out as one MEASUREMENT.

A peer with another packet version or joint count is answered once (a HOLDING measurement, so that it can name the
mismatch too) and refused: :meth:`PlantServer.run` raises the error.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from comanip.exceptions import DivergenceError, InvalidParameter
from comanip.link.packet import (
    COMMAND,
    MEASUREMENT,
    NO_ECHO,
    CommandFlag,
    LinkJointMismatch,
    LinkVersionMismatch,
    MeasurementFlag,
    Outcome,
    PacketCounts,
    PacketReader,
    PacketWriter,
)
from comanip.link.udp import open_socket
from comanip.live.loop import wait_until
from comanip.scenario import Scenario

__all__ = ["PlantServer", "ServerStats"]

_log = logging.getLogger("comanip")


@dataclass(frozen=True)
class ServerStats(PacketCounts):
    """What the robot's side did.

    Attributes:
        sent: measurements sent; received, lost, duplicate, late, invalid: the commands' counts
            (:class:`~comanip.link.packet.PacketCounts`).
        status: ``"finished"`` (the controller's HOLD), ``"controller lost"`` (the watchdog's grace ran out),
            ``"duration"`` (``duration`` reached), ``"diverged"``, ``"waiting"`` (no controller came).
        periods: periods stepped (the plant ran ``periods·dt``); held_periods: periods HOLDING.
        watchdog_periods: periods at zero torque for want of a command; watchdog_trips: episodes of it.
        error: the divergence's message, if any.
    """

    status: str
    periods: int
    held_periods: int
    watchdog_periods: int
    watchdog_trips: int
    error: str | None = None


class PlantServer:
    """The simulated robot of ``scenario`` behind the UDP link (see the module documentation).

    Args:
        scenario: the robot, plant, operator and sensor (``comanip simulate``'s), and the control period.
        host, port: the address to listen on (port 0: a free one, see :attr:`port`).
        watchdog_periods: periods without a command before the plant gets zero torque (N ≥ 1).
        grace: [s] of watchdog before the server ends.
        spin: [s] busy-wait before each deadline (the rest of the wait sleeps).
    """

    def __init__(self, scenario: Scenario, *, host: str = "127.0.0.1", port: int = 0, watchdog_periods: int = 100,
                 grace: float = 1.0, spin: float = 1e-4) -> None:
        from comanip.scenario.build import load_arm
        from comanip.sim.plant import DivergenceLimits, NonlinearPlant
        from comanip.sim.simulate import build_operator, build_sensor, initial_configuration, plant_arm

        if not (isinstance(watchdog_periods, int) and watchdog_periods >= 1):
            raise InvalidParameter("watchdog_periods", watchdog_periods, "a number of periods >= 1")
        if not (isinstance(grace, int | float) and grace >= 0):
            raise InvalidParameter("grace", grace, "a time [s] >= 0")
        self.dt = dt = scenario.run.dt
        if not (isinstance(spin, int | float) and 0 <= spin < dt):
            raise InvalidParameter("spin", spin, f"a busy-wait [s] in [0, dt = {dt:g})")
        if scenario.plant.model != "nonlinear":
            raise InvalidParameter("plant.model", scenario.plant.model, "\"nonlinear\": the robot side runs the "
                                   "nonlinear plant")
        self.scenario = scenario
        arm = load_arm(scenario)
        parm = plant_arm(scenario, arm)
        self.arm = arm
        self.plant = NonlinearPlant(parm, dt, substeps=scenario.plant.substeps,
                                    limits=DivergenceLimits(max_velocity=scenario.plant.max_velocity))
        x0 = initial_configuration(scenario, arm)
        if scenario.plant.initial_error is not None:
            x0 = x0 + np.asarray(scenario.plant.initial_error, dtype=float)
        self.plant.reset(x0)
        self.operator = build_operator(scenario, parm)
        self.operator.reset()
        self.sensor = build_sensor(scenario)
        self.watchdog_periods, self.grace, self.spin = watchdog_periods, float(grace), float(spin)
        self.n, self.first_active = arm.n, arm.active_indices[0]
        na = len(arm.active_indices)
        self.reader = PacketReader(COMMAND, na, peer="the controller")
        self.writer = PacketWriter(MEASUREMENT, self.n)
        self.tau = np.zeros(na)  # the newest command's torques, held
        self._zero = np.zeros(na)
        self._force = np.zeros(2)  # the operator's force over the coming period [N]
        self.sock = open_socket(host, port)
        self.host, self.port = host, self.sock.getsockname()[1]
        self.stats: ServerStats | None = None

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> PlantServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ the robot's period
    def _measure(self) -> bool:
        """The operator's force at the plant's state, and the sensor's measurement of it into the payload."""
        plant = self.plant
        jx, jy = plant.handle_jac[:, self.first_active].tolist()
        norm = math.hypot(jx, jy) or 1.0
        t = plant.t
        fx, fy = self.operator.force(t, plant.handle_pos, plant.handle_vel, (jx / norm, jy / norm))
        self._force[:] = (fx, fy)
        mx, my, fresh = self.sensor.measure(t, fx, fy)
        p, n = self.writer.payload, self.n
        p[: 2 * n] = plant.snapshot[: 2 * n]
        p[2 * n :] = (mx, my)
        return bool(fresh)

    def run(self, duration: float | None = None) -> ServerStats:
        """Serve until the controller's HOLD, the watchdog's grace, or ``duration`` [s] of wall clock (None: no
        limit); returns the statistics (also in :attr:`stats`).

        Raises:
            LinkVersionMismatch, LinkJointMismatch: a controller of another format or robot (refused).
        """
        dt, plant, reader, sock = self.dt, self.plant, self.reader, self.sock
        clock = time.perf_counter
        peer: Any = None
        cmd_seq, cmd_time, cmd_at = NO_ECHO, 0.0, 0.0  # the newest command: seq, its time, when received
        hold = True  # the newest command's HOLD
        running = False
        silent = 0  # periods since the last accepted command
        periods = held = wd_periods = wd_trips = sent = 0
        self._measure()  # the initial state's measurement, sent while HOLDING
        status, error = "duration", None
        end_k = math.inf if duration is None else round(duration / dt)
        grace_periods = round(self.grace / dt)
        t0 = clock()
        k = 0
        try:
            while k < end_k:
                wait_until(t0 + k * dt, self.spin)
                k += 1
                # 1. the newest valid command
                got = False
                while True:
                    try:
                        nbytes, addr = sock.recvfrom_into(reader.buffer)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        continue
                    try:
                        outcome = reader.check(nbytes)
                    except (LinkVersionMismatch, LinkJointMismatch):
                        self._send(addr, MeasurementFlag.HOLDING, NO_ECHO, 0.0, 0.0)  # so that it refuses too
                        raise
                    if outcome == Outcome.ACCEPTED:
                        got, peer = True, addr
                        cmd_seq, cmd_time, cmd_at = reader.seq, reader.time, clock()
                        hold = bool(reader.flags & CommandFlag.HOLD)
                        if not hold:
                            self.tau[:] = reader.payload
                silent = 0 if got else silent + 1
                if peer is None:
                    continue  # nobody to measure for yet
                # 2. HOLDING: before the first command, and the controller's end after it
                if hold:
                    held += 1
                    self._send(peer, MeasurementFlag.HOLDING, cmd_seq, cmd_time, clock() - cmd_at)
                    sent += 1
                    if running:
                        status = "finished"
                        break
                    continue
                running = True
                # 3. the watchdog
                watchdog = silent >= self.watchdog_periods
                if watchdog:
                    if silent == self.watchdog_periods:
                        wd_trips += 1
                        _log.warning("robot side: no command for %d periods: zero torque (watchdog)", silent)
                    wd_periods += 1
                    if silent >= self.watchdog_periods + grace_periods:
                        status = "controller lost"
                        break
                # 4. one period of the plant, then the measurement of its new state
                plant.step(self._zero if watchdog else self.tau, self._force)
                periods += 1
                fresh = self._measure()
                flags = (MeasurementFlag.FORCE_FRESH if fresh else 0) | (MeasurementFlag.WATCHDOG if watchdog else 0)
                if plant.saturated:
                    flags |= MeasurementFlag.CLIPPED
                self._send(peer, flags, cmd_seq, cmd_time, clock() - cmd_at)
                sent += 1
            else:
                status = "duration" if running else "waiting"
        except DivergenceError as e:
            status, error = "diverged", str(e)
            _log.error("robot side: %s", e)
        self.stats = ServerStats.of(reader, sent, status=status, periods=periods, held_periods=held,
                                    watchdog_periods=wd_periods, watchdog_trips=wd_trips, error=error)
        return self.stats

    def _send(self, addr: Any, flags: int, echo_seq: int, echo_time: float, hold: float) -> None:
        packet = self.writer.encode(flags, time.perf_counter(), echo_seq, echo_time, hold)
        try:
            self.sock.sendto(packet, addr)
        except OSError:  # the controller's port is gone: the watchdog will tell
            pass
