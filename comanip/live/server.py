"""The live session's Foxglove WebSocket server (foxglove-sdk): what the log has, live, and the operator's push.

Served (topics, schemas and message texts of :mod:`comanip.log.schemas` and :mod:`comanip.log.texts`, the same
as in a log, so a viewer's layout for a log works live):

- ``/robot_description``, ``/comanip/scenario`` and, for a robot with mesh visuals, ``/comanip/meshes``: at the
  start and again whenever a client subscribes to them (a viewer that connects later gets them);
- ``/comanip/state``: the loop's snapshot at ``state_rate`` [Hz] (default 50);
- ``/tf`` and ``/comanip/arrows``: at ``tf_rate`` [Hz] (default 50; at most 60, the viewers' advice);
- ``/comanip/events``: the OTG's events, stalls, parameter changes, as they happen.

Accepted from clients (capability ``clientPublish``, encoding ``json``): ``/comanip/operator_force``
(``{"x": N, "y": N}``, or a ``geometry_msgs/Twist``) and ``/cmd_vel`` (the Teleop panel's default topic, a
Twist); see :mod:`comanip.live.operator`. Capability ``parameters``: the live parameters
(:mod:`comanip.live.params`), readable and settable; a refused value keeps the old one and the reason goes to
the clients as a status message (level error).

Log times are ``start_ns + t·1e9`` [ns] (``t`` the loop's simulated time, which keeps to the wall clock). Every
callback of the server catches everything: a client can never stop the loop.
"""

from __future__ import annotations

import collections
import logging
import threading
from typing import Any

import foxglove
from foxglove.websocket import Capability, StatusLevel

from comanip.live.loop import RealTimeLoop
from comanip.live.operator import OperatorInput
from comanip.live.params import LIVE_PARAMETERS, LiveParameters
from comanip.log.layout import LIVE_FORCE_TOPIC
from comanip.log.meshes import arm_mesh_scene
from comanip.log.schemas import Topic
from comanip.log.texts import TF_HEAD, MessageTexts, clean, json_channels, json_text
from comanip.model import PlanarArm
from comanip.sim.recording import Event, Recording

__all__ = ["FORCE_TOPICS", "LiveServer"]

_log = logging.getLogger("comanip")

#: the client topics whose messages are the operator's force
FORCE_TOPICS = (LIVE_FORCE_TOPIC, "/cmd_vel")
_SERVED = (Topic.ROBOT_DESCRIPTION, Topic.SCENARIO, Topic.MESHES, Topic.STATE, Topic.TF, Topic.ARROWS, Topic.EVENTS)
_LATCHED = (Topic.ROBOT_DESCRIPTION, Topic.SCENARIO, Topic.MESHES)


class _Listener:
    """The server's callbacks (foxglove's ``ServerListener``: every method, each one never raising)."""

    def __init__(self, server: LiveServer) -> None:
        self.server = server

    def on_subscribe(self, client: Any, channel: Any) -> None:
        if channel.topic in _LATCHED:
            self.server.republish.set()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        return None

    def on_client_advertise(self, client: Any, channel: Any) -> None:
        if channel.topic in FORCE_TOPICS:
            self.server.force_channels.add((client.id, channel.id))

    def on_client_unadvertise(self, client: Any, client_channel_id: int) -> None:
        key = (client.id, client_channel_id)
        self.server.force_channels.discard(key)
        self.server.operator.release(key)

    def on_message_data(self, client: Any, client_channel_id: int, data: bytes) -> None:
        key = (client.id, client_channel_id)
        try:
            if key in self.server.force_channels:
                self.server.operator.receive(data, source=key)
            else:
                self.server.operator.dropped["not a force topic"] += 1
        except Exception:  # a client's message never reaches the loop as an error
            self.server.operator.dropped["error"] += 1

    def on_get_parameters(self, client: Any, param_names: list[str], request_id: str | None = None) -> list[Any]:
        try:
            return self.server.parameters(param_names)
        except Exception:
            _log.exception("live: reading the parameters failed")
            return []

    def on_set_parameters(self, client: Any, parameters: list[Any], request_id: str | None = None) -> list[Any]:
        try:
            self.server.set_parameters(parameters)
            return self.server.parameters([])
        except Exception:
            _log.exception("live: setting the parameters failed")
            return []

    def on_parameters_subscribe(self, param_names: list[str]) -> None:
        return None

    def on_parameters_unsubscribe(self, param_names: list[str]) -> None:
        return None

    def on_connection_graph_subscribe(self) -> None:
        return None

    def on_connection_graph_unsubscribe(self) -> None:
        return None

    def on_playback_control_request(self, playback_control_request: Any) -> None:
        return None


class LiveServer:
    """Serves a :class:`~comanip.live.loop.RealTimeLoop` to Foxglove / Lichtblick (see the module documentation).

    Args:
        loop: the loop whose snapshots are published; operator: where the clients' force goes; params: the
            live parameters.
        arm: the controller's arm; scenario: the scenario as data (``/comanip/scenario``).
        host, port: where to listen (default localhost only; port 0 takes a free one, see :attr:`port`).
        tf_rate: [Hz] of ``/tf`` and the arrows; start_ns: the log time of simulated time 0 [ns].
    """

    def __init__(self, loop: RealTimeLoop, operator: OperatorInput, params: LiveParameters, arm: PlanarArm, *,
                 scenario: dict[str, Any] | None = None, host: str = "127.0.0.1", port: int = 8765,
                 tf_rate: float = 50.0, start_ns: int = 0, force_scale: float = 0.1,
                 velocity_scale: float = 5.0) -> None:
        self.loop, self.operator, self.params, self.arm = loop, operator, params, arm
        self.host, self.requested_port = host, int(port)
        self.tf_period = 1.0 / min(float(tf_rate), 60.0)
        self.start_ns = int(start_ns)
        self.scenario = scenario
        self.force_channels: set[tuple[int, int]] = set()
        self.republish = threading.Event()
        self._events: collections.deque[Event] = collections.deque(maxlen=1000)
        self._texts = MessageTexts(arm, force_scale, velocity_scale)
        self._row = Recording(loop.dt, 1, arm.joint_names, arm.active_names, count=1)
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self._running = threading.Event()
        self._ctx: foxglove.Context | None = None  # the server's channels (kept alive with it)
        self._ch: dict[str, foxglove.Channel] = {}
        self._latched: dict[str, bytes] = {}
        self.refused: list[str] = []  # the reasons of refused parameter values, newest last

    # ------------------------------------------------------------------ life cycle
    @property
    def port(self) -> int:
        """The port the server listens on."""
        return int(self._server.port) if self._server is not None else self.requested_port

    def start(self) -> None:
        """Start the server and its publishing thread."""
        self._ctx = ctx = foxglove.Context()
        arm = self.arm
        self._ch = json_channels(ctx, _SERVED, arm)
        if arm.urdf is not None:
            self._latched[Topic.ROBOT_DESCRIPTION] = json_text({"data": arm.urdf}).encode()
        meshes, _ = arm_mesh_scene(arm, self.start_ns)
        if meshes is not None:
            self._latched[Topic.MESHES] = json_text(meshes).encode()
        if self.scenario is not None:
            sc = clean(self.scenario)
            self._latched[Topic.SCENARIO] = json_text({"name": str(sc.get("name", "")),
                                                       "description": str(sc.get("description", "")),
                                                       "json": json_text(sc)}).encode()
        self._server = foxglove.start_server(
            name="comanip live", host=self.host, port=self.requested_port, context=ctx,
            capabilities=[Capability.ClientPublish, Capability.Parameters], server_listener=_Listener(self),
            supported_encodings=["json"],
        )
        self._running.set()
        self.republish.set()
        self._thread = threading.Thread(target=self._publish_loop, name="comanip-live-server", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Publish what is left, stop the thread and the server (idempotent)."""
        if not self._running.is_set():
            return
        self._running.clear()
        self.loop.published.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        if self._server is not None:
            self._server.stop()
        for ch in self._ch.values():
            ch.close()
        self._ch, self._ctx = {}, None

    # ------------------------------------------------------------------ parameters
    def parameters(self, names: list[str]) -> list[foxglove.Parameter]:
        """The live parameters ``names`` (all of them when empty), as foxglove parameters (float64)."""
        values = self.params.values()
        wanted = [n for n in names if n in values] if names else list(LIVE_PARAMETERS)
        return [foxglove.Parameter(n, value=float(values[n]), type=foxglove.ParameterType.Float64) for n in wanted]

    def set_parameters(self, parameters: list[Any]) -> None:
        """Take each parameter's new value, or refuse it with a status message (the old value stays)."""
        for p in parameters:
            value = p.get_value()
            try:
                self.params.set({p.name: value})
            except Exception as e:  # a ComanipError says why; anything else is refused as well
                reason = f"parameter {p.name} = {value!r} refused, the value stays {self._value_of(p.name)}: {e}"
                self.refused.append(reason)
                _log.warning("live: %s", reason)
                if self._server is not None:
                    self._server.publish_status(reason, StatusLevel.Error)
            else:
                self.queue_event(Event(self.loop.k * self.loop.dt, "live.parameter",
                                       f"{p.name} = {value!r}: taken at the next STOP", 2))

    def _value_of(self, name: str) -> str:
        value = self.params.values().get(name)
        return "unset" if value is None else f"{value:g}"

    # ------------------------------------------------------------------ publishing
    def queue_event(self, ev: Event) -> None:
        """An event for ``/comanip/events`` (from any thread: only queued here)."""
        self._events.append(ev)

    def _ns(self, t: float) -> int:
        return self.start_ns + round(max(t, 0.0) * 1e9)

    def _publish_loop(self) -> None:
        seq = -1
        next_tf = 0.0
        ch = self._ch
        row, loop = self._row, self.loop
        pairs = [(getattr(row, a), getattr(loop.display, a)) for a in Recording.ARRAYS]
        while self._running.is_set():
            loop.published.wait(0.1)
            loop.published.clear()
            try:
                if self.republish.is_set():
                    self.republish.clear()
                    for topic, data in self._latched.items():
                        ch[topic].log(data, log_time=self._ns(loop.k * loop.dt))
                while self._events:
                    ev = self._events.popleft()
                    ns = self._ns(ev.t)
                    ch[Topic.EVENTS].log(json_text({
                        "timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
                        "level": int(ev.level), "message": ev.message, "name": ev.name, "file": "", "line": 0,
                    }).encode(), log_time=ns)
                with loop.snapshot_lock:
                    if loop.display_seq == seq:
                        continue
                    seq = loop.display_seq
                    for dst, src in pairs:
                        dst[0] = src[0]
                t = float(row.t[0])
                ns = self._ns(t)
                datas, _ = self._texts.state_messages(row, 0, 1)
                ch[Topic.STATE].log(datas[0], log_time=ns)
                if t >= next_tf:
                    next_tf = t + self.tf_period - 0.5 * loop.dt
                    head = TF_HEAD % (ns // 1_000_000_000, ns % 1_000_000_000)
                    body = self._texts.transforms(row.q)[0]
                    fe, ve = self._texts.arrows(row.handle_pos, row.force, row.handle_vel)[0]
                    ch[Topic.TF].log(b'{"transforms":[' + b",".join([head + x for x in body]) + b"]}", log_time=ns)
                    ch[Topic.ARROWS].log(b'{"deletions":[],"entities":[' + head + fe + b"," + head + ve + b"]}",
                                         log_time=ns)
            except Exception:  # the viewer's feed must not stop the session
                _log.exception("live: publishing failed")
