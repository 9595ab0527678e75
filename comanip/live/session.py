"""A live co-manipulation session: the controller in real time against the simulated robot, served to a viewer.

Python API (the loop ``comanip live`` runs)::

    from comanip.live import LiveSession
    from comanip.scenario.defaults import default_scenario

    with LiveSession(default_scenario("crane_2dof"), port=8765) as live:   # serving; the loop runs
        live.push(8.0, 0.0)            # the operator's force [N] along e1 (hold it: push again within 100 ms)
        print(live.state()["handle_vel"])
        live.set_parameters(v0=0.15)   # validated now, taken at the next STOP
    print(live.stats.table())          # jitter, missed deadlines, the controller's time

:class:`LiveSession` builds everything from a scenario before the loop starts (the arm, the controller with its
gains, the simulated plant, the log and the server), then runs the real-time loop either in a thread of its own
(:meth:`start` … :meth:`stop`, or ``with``) or in the caller's (:meth:`run`, which the CLI uses under
:func:`~comanip.log.finish_on_signals`). With ``out``, the session is recorded in the log format of a simulated
run, its metrics (those of ``comanip simulate``, measured while it runs: :class:`~comanip.live.measure.MeasuredRows`)
at the end, also in :attr:`LiveSession.metrics`.

The loop is compiled (:class:`~comanip.live.native.NativeRealTimeLoop`: a C++ thread that never takes the GIL,
the calling thread only drains it) with the native controller, or the Python specification
(:class:`~comanip.live.loop.RealTimeLoop`); ``loop="auto"`` takes the compiled one when the controller is native.
While the Python loop runs, the interpreter's thread switch interval is lowered to 0.2 ms
(:func:`sys.setswitchinterval`; restored at the end), so that it gets the GIL back from the server's and the log's
threads within a fraction of its period.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path
from typing import Any

from comanip.exceptions import ComanipError, InvalidParameter
from comanip.live.loop import LoopStats, RealTimeLoop
from comanip.live.measure import MeasuredRows
from comanip.live.native import NativeRealTimeLoop
from comanip.live.operator import DEFAULT_TELEOP_GAIN, OperatorInput
from comanip.live.params import LiveParameters
from comanip.live.robot import SimulatedRobot
from comanip.live.server import LiveServer
from comanip.scenario import Scenario
from comanip.sim.metrics import Metrics

__all__ = ["LiveSession"]

_SWITCH_INTERVAL = 2e-4  # [s] while the loop runs


class LiveSession:
    """A live session of ``scenario`` (see the module documentation).

    Args:
        scenario: the robot, controller and plant (its operator and sensor sections are not used: the operator is
            the viewer's user).
        host, port: the WebSocket server's address (default ``127.0.0.1:8765``, this machine only; ``0.0.0.0``
            opens it to the network; port 0 takes a free one, see :attr:`port`); serve: False runs without a
            server (scripts that only push from Python).
        out: record the session to this MCAP file (the log format of a simulated run).
        state_rate: [Hz] of ``/comanip/state`` to the viewer (and of :meth:`state`); at most the control rate.
        backend: the controller's backend (default: the scenario's).
        controller: a controller model already built for this scenario (skips the build; tests, notebooks).
        teleop_gain: [N] per unit of a Teleop panel's Twist; watchdog: [s] a stall that stops the robot.
        loop: the real-time loop: ``"native"`` (compiled; needs the native controller), ``"python"``, or
            ``"auto"``: native when the controller is native; loop_options: more keyword arguments of the loop
            (``spin``, and the native loop's ``priority``).
    """

    def __init__(self, scenario: Scenario, *, host: str = "127.0.0.1", port: int = 8765, serve: bool = True,
                 out: str | Path | None = None, state_rate: float = 50.0, backend: str | None = None,
                 controller: Any = None, teleop_gain: float = DEFAULT_TELEOP_GAIN, watchdog: float = 0.1,
                 loop: str = "auto", loop_options: dict[str, Any] | None = None) -> None:
        from comanip.scenario.build import load_arm
        from comanip.sim.simulate import build_controller, initial_configuration, plant_arm

        dt = scenario.run.dt
        if not (isinstance(state_rate, int | float) and 0 < state_rate <= 1.0 / dt):
            raise InvalidParameter("state_rate", state_rate, f"a rate [Hz] in (0, {1.0 / dt:g}] (the control rate)")
        if scenario.plant.model != "nonlinear":
            raise ComanipError(f"a live session runs the nonlinear plant, not plant.model = "
                               f"{scenario.plant.model!r}; set plant.model = \"nonlinear\"")
        self.scenario = scenario
        self.arm = arm = load_arm(scenario)
        q0 = initial_configuration(scenario, arm)
        if controller is None:
            controller = build_controller(scenario, arm, q0, backend)
        self.operator = OperatorInput(force_max=controller.params.otg.force_max, teleop_gain=teleop_gain)
        self.robot = SimulatedRobot(plant_arm(scenario, arm), q0, dt, self.operator,
                                    substeps=scenario.plant.substeps, max_velocity=scenario.plant.max_velocity)
        self.out = Path(out) if out is not None else None
        self.logger: Any = None
        self._measured: MeasuredRows | None = None
        self.metrics: Metrics | None = None  # the session's metrics, once a recorded session has ended
        self._server: LiveServer | None = None
        if loop not in ("auto", "native", "python"):
            raise InvalidParameter("loop", loop, "\"native\", \"python\" or \"auto\"")
        native = loop == "native" or (loop == "auto" and getattr(controller, "backend", None) == "native"
                                      and self.robot.plant.compiled is not None)
        self.loop: RealTimeLoop | NativeRealTimeLoop = (NativeRealTimeLoop if native else RealTimeLoop)(
            controller, self.robot, publish_every=max(1, round(1.0 / (state_rate * dt))),
            flush_every=scenario.run.flush_every, watchdog=watchdog, event_sink=self._queue_event,
            on_stop=self.operator.close, **(loop_options or {}))
        self.params = LiveParameters(scenario, controller, self.loop.replace_controller)
        self._serve, self._host, self._port = serve, host, port
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._started = False
        self.stats: LoopStats | None = None
        self.status = "new"

    # ------------------------------------------------------------------ set-up and the end
    def _queue_event(self, ev: Any) -> None:
        if self._server is not None:
            self._server.queue_event(ev)

    def _open(self, duration: float | None) -> None:
        """Start the log and the server (before the loop's first period)."""
        if self._started:
            raise ComanipError("this live session was already started; make a new LiveSession for a new one")
        self._started = True
        start_ns = time.time_ns()
        if self.out is not None:
            from comanip.log import McapLogger

            self.logger = McapLogger(self.out, self.arm, tf_rate=self.scenario.run.tf_rate,
                                     scenario=self.scenario.to_dict(), metadata={"mode": "live"},
                                     flush_every=self.scenario.run.flush_every, start_time_ns=start_ns)
            self.logger.start()
            rows = None if duration is None else round(duration / self.scenario.run.dt)
            self._measured = MeasuredRows(self.logger, self.arm, v0=self.scenario.controller.v0, rows=rows)
            self.loop.logger = self._measured
        if self._serve:
            self._server = LiveServer(self.loop, self.operator, self.params, self.arm,
                                      scenario=self.scenario.to_dict(), host=self._host, port=self._port,
                                      tf_rate=self.scenario.run.tf_rate, start_ns=start_ns)
            try:
                self._server.start()
            except BaseException:
                if self.logger is not None and self._measured is not None:
                    self._measured.close()
                    self.logger.discard()
                raise

    def _close(self, error: BaseException | None) -> None:
        """Stop the server and finish the log with the session's metrics (aborted with the reason after an
        error)."""
        if self._server is not None:
            self._server.stop()
        measured = self._measured
        if self.logger is None or measured is None:
            return
        if error is None:
            try:
                self.metrics = measured.metrics()
            except BaseException as e:
                self.logger.abort(f"the session's metrics failed: {type(e).__name__}: {e}")
                raise
            self.logger.finish(self.metrics.to_dict() if self.metrics else None, status=self.status)
        else:
            measured.close()
            self.logger.abort(f"live session stopped by {type(error).__name__}: {error}")

    def run(self, duration: float | None = None, stop_requested: Any = None, on_start: Any = None) -> LoopStats:
        """Run the session in this thread for ``duration`` [s] of wall clock (None: until ``stop_requested()``
        is true or :meth:`stop`), stop the robot smoothly, finish the log; returns the loop's statistics.
        ``on_start(session)`` is called once the server listens (:attr:`url` is known), before the first
        period."""
        self._open(duration)
        if on_start is not None:
            try:
                on_start(self)
            except BaseException as e:
                self._close(e)
                raise
        previous = sys.getswitchinterval()
        if isinstance(self.loop, RealTimeLoop):
            sys.setswitchinterval(_SWITCH_INTERVAL)
        error: BaseException | None = None
        try:
            self.status = "running"
            self.stats = self.loop.run(duration, stop_requested)
            self.status = self.stats.status
            return self.stats
        except BaseException as e:
            error = e
            self.status = "failed"
            raise
        finally:
            sys.setswitchinterval(previous)
            self._close(error)

    def start(self, duration: float | None = None) -> LiveSession:
        """Run the session in a thread of its own (returns once its first period ran; :meth:`stop` ends it)."""
        def target() -> None:
            try:
                self.run(duration)
            except BaseException as e:  # raised again by start() or stop()
                self._error = e

        self._thread = threading.Thread(target=target, name="comanip-live-loop", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + 30.0  # back once the first period ran (state() has a state)
        while self.loop.display_seq == 0 and self._error is None and time.monotonic() < deadline:
            time.sleep(0.002)
        if self._error is not None:
            raise self._error
        return self

    def stop(self, timeout: float = 30.0) -> LoopStats | None:
        """Stop the robot smoothly, end the loop and the server, finish the log; the loop's statistics."""
        self.loop.request_stop()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        if self._error is not None:
            error, self._error = self._error, None
            raise error
        return self.stats

    def wait(self, timeout: float | None = None) -> LoopStats | None:
        """Wait for a session started with a duration to end."""
        if self._thread is not None:
            self._thread.join(timeout)
        return self.stats

    def __enter__(self) -> LiveSession:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ while it runs
    @property
    def port(self) -> int:
        """The server's port (the one it took when asked for port 0)."""
        return self._server.port if self._server is not None else self._port

    @property
    def url(self) -> str:
        """The address a viewer opens."""
        return f"ws://{self._host}:{self.port}"

    def push(self, fx: float, fy: float) -> bool:
        """The operator's force [N] in the plane's basis (e1, e2), as a client's message would be; it holds
        for 100 ms (push again to keep pushing). False if refused (not finite, above ``force_max``)."""
        return self.operator.push(fx, fy, source="python")

    def state(self) -> dict[str, Any]:
        """The latest state (at ``state_rate``): t [s], q, v, handle_pos, handle_vel, force, ref_speed, phase,
        fault."""
        return self.loop.snapshot()

    @property
    def parameters(self) -> dict[str, float]:
        """The live parameters' values (taken, or waiting for the next STOP)."""
        return self.params.values()

    def set_parameters(self, **values: float) -> None:
        """Set live parameters (``v0=0.15``): validated now (:class:`ComanipError` if refused), taken at the next
        STOP."""
        self.params.set(values)
