"""The live server through a real WebSocket client on 127.0.0.1 (the foxglove.sdk.v1 subprotocol, as a viewer
speaks it): parameters, the operator's push, hostile clients, the recorded session's log and ``comanip live``.

Each test is bounded in time (a session of a few seconds); the real-time figures are printed, and only the
issue's acceptance figures are asserted."""

from __future__ import annotations

import json
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

websockets = pytest.importorskip("websockets", reason="the live tests need the websockets package (test extra)")
from websockets.sync.client import connect  # noqa: E402

from comanip.live import LiveSession  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
import test_log_writer  # noqa: E402 — its log tests, run on the recorded session
from test_live_loop import crane_controller  # noqa: E402
from test_log_schemas import _check_against_published  # noqa: E402

FORCE_TOPIC = "/comanip/operator_force"
STATE = "/comanip/state"


class Client:
    """A minimal Foxglove WebSocket client: subscribes, reads parameters, advertises and publishes."""

    def __init__(self, port: int) -> None:
        self.url = f"ws://127.0.0.1:{port}"
        self.ws = None
        self.channels: dict[str, int] = {}
        self.topic_of_sub: dict[int, str] = {}
        self.messages: dict[str, list[tuple[float, dict]]] = {}
        self.responses: dict[str, list] = {}
        self.statuses: list[dict] = []
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()
        self.wait_for(lambda: STATE in self.channels, "the server's channels")
        assert self.ws.subprotocol == "foxglove.sdk.v1"

    def _read(self) -> None:
        try:
            with connect(self.url, subprotocols=["foxglove.sdk.v1"], open_timeout=10, max_size=None) as ws:
                self.ws = ws
                self._receive(ws)
        except websockets.exceptions.ConnectionClosed:
            pass

    def _receive(self, ws) -> None:
        for m in ws:
            with self._cond:
                if isinstance(m, str):
                    msg = json.loads(m)
                    op = msg.get("op")
                    if op == "advertise":
                        self.channels.update({c["topic"]: c["id"] for c in msg["channels"]})
                    elif op == "parameterValues":
                        self.responses[msg.get("id", "")] = msg["parameters"]
                    elif op == "status":
                        self.statuses.append(msg)
                elif m[0] == 1:
                    sub, _ = struct.unpack_from("<IQ", m, 1)
                    topic = self.topic_of_sub[sub]
                    self.messages.setdefault(topic, []).append((time.monotonic(), json.loads(m[13:])))
                self._cond.notify_all()

    def wait_for(self, condition, what: str, timeout: float = 10.0):
        with self._cond:
            assert self._cond.wait_for(condition, timeout), f"no {what} within {timeout} s"

    def subscribe(self, *topics: str) -> None:
        subs = []
        for topic in topics:
            sid = len(self.topic_of_sub) + 1
            self.topic_of_sub[sid] = topic
            subs.append({"id": sid, "channelId": self.channels[topic]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def parameters(self, op: str, rid: str, **kwargs) -> dict[str, float]:
        self.ws.send(json.dumps({"op": op, "id": rid, **kwargs}))
        self.wait_for(lambda: rid in self.responses, f"answer to {rid}")
        return {p["name"]: p["value"] for p in self.responses[rid]}

    def advertise(self, cid: int = 1, topic: str = FORCE_TOPIC, schema: str = "comanip.Force") -> int:
        self.ws.send(json.dumps({"op": "advertise", "channels": [
            {"id": cid, "topic": topic, "encoding": "json", "schemaName": schema}]}))
        time.sleep(0.05)  # the advertisement is handled before the first message
        return cid

    def publish(self, cid: int, payload: bytes) -> None:
        self.ws.send(b"\x01" + struct.pack("<I", cid) + payload)

    def push(self, cid: int, fx: float, fy: float, seconds: float, rate: float = 100.0) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.publish(cid, json.dumps({"x": fx, "y": fy}).encode())
            time.sleep(1.0 / rate)

    def states(self) -> list[dict]:
        with self._cond:
            return [m for _, m in self.messages.get(STATE, [])]

    def latest(self) -> dict:
        self.wait_for(lambda: self.messages.get(STATE), "state")
        return self.states()[-1]

    def close(self) -> None:
        self.ws.close()


@pytest.fixture(scope="module")
def crane():
    return crane_controller()


@pytest.fixture(params=["native", "python"])
def live(crane, tmp_path, request):
    """A served, recorded session on each real-time loop (the compiled one, the Python specification)."""
    scenario, controller = crane
    session = LiveSession(scenario, port=0, controller=controller, out=tmp_path / "live.mcap",
                          loop=request.param).start()
    yield session
    session.stop()


def _stopped_within(states: list[dict], t_from: float, limit: float) -> None:
    """Every state from ``t_from + limit`` on has a handle speed below 1e-3 m/s (and there are some)."""
    after = [s for s in states if s["t"] >= t_from + limit]
    assert after, f"no state {limit} s after t = {t_from:.3f} s"
    assert max(s["speed"] for s in after) < 1e-3, max(s["speed"] for s in after)


def _release_time(states: list[dict], t_push_end: float) -> float:
    """The state time at which the force fell to zero after the push (the 100 ms timeout), one state period
    (20 ms) earlier: the true instant is between the two states."""
    t0 = next(s["t"] for s in states if s["t"] >= t_push_end - 0.05 and s["force"] == [0, 0])
    return t0 - 0.02


# --------------------------------------------------------------------------- the acceptance
def test_a_viewer_sets_parameters_and_pushes_the_crane(live, crane):
    scenario, _ = crane
    c = Client(live.port)
    c.subscribe(STATE)
    got = c.parameters("getParameters", "g1", parameterNames=["v0", "threshold_pos"])
    assert got == {"v0": scenario.controller.v0, "threshold_pos": scenario.controller.threshold_pos}
    got = c.parameters("setParameters", "s1", parameters=[{"name": "v0", "value": -1.0}])
    assert got["v0"] == scenario.controller.v0  # refused: unchanged
    c.wait_for(lambda: c.statuses, "status message")
    assert c.statuses[0]["level"] == 2 and "v0" in c.statuses[0]["message"] and "> 0" in c.statuses[0]["message"]
    got = c.parameters("setParameters", "s2", parameters=[{"name": "v0", "value": 0.15}])
    assert got["v0"] == 0.15
    v0, eps_f = 0.15, scenario.controller.eps_f
    p0 = np.array(c.latest()["handle_pos"])
    cid = c.advertise()
    c.push(cid, 2 * scenario.controller.threshold_pos, 0.0, 3.0)
    t_end = c.latest()["t"]
    time.sleep(0.1 + eps_f + 0.4 + 0.3)
    states = c.states()
    d = np.array(states[-1]["handle_pos"]) - p0
    assert d[0] >= 0.4 * v0 * 2.0 and abs(d[1]) <= 0.2 * d[0], d
    assert max(s["ref_speed"] for s in states) == pytest.approx(v0, abs=1e-9)  # the new v0, taken at STOP
    t_zero = _release_time(states, t_end)
    assert t_zero <= t_end + 0.1 + 0.05  # no sample for 100 ms: zero force (state period and latency: 50 ms)
    _stopped_within(states, t_zero, eps_f + 0.4)
    c.close()
    stats = live.stop()
    print(stats.table())
    assert 0.95 <= stats.real_time_ratio <= 1.05, stats.table()
    assert live.operator.accepted >= 200 and live.operator.dropped_total == 0
    # the recorded session's metrics, measured while it ran: every period (but for rows lost to a log
    # overrun), and the push followed along the force
    m = live.metrics
    lost = (stats.log_overrun + 1) * stats.dt + 1e-9
    assert m is not None and m.duration_s == pytest.approx(stats.sim_time, abs=lost), (m.duration_s, stats.table())
    assert m.collinearity_cruise_max_deg < 5.0, m


# --------------------------------------------------------------------------- hostile clients
def test_bad_messages_a_client_that_leaves_and_two_clients(live, crane):
    scenario, _ = crane
    level = 2 * scenario.controller.threshold_pos
    a, b = Client(live.port), Client(live.port)
    a.subscribe(STATE)
    ca, cb = a.advertise(), b.advertise()
    p0 = np.array(a.latest()["handle_pos"])
    bad = [b"not json", b'{"x": NaN, "y": 0}', b'{"x": Infinity, "y": 0}', b'{"x": 1e999, "y": 0}',
           b'{"x": "9", "y": 0}', b'{"y": 9}', b"[]", b"\xff", b'{"x": 9000, "y": 0}',
           b'{"x": 9, "y": 0, "pad": "' + b"z" * 100_000 + b'"}']
    end = time.monotonic() + 1.0
    while time.monotonic() < end:  # only garbage for 1 s: the robot must not move
        for m in bad:
            a.publish(ca, m)
        time.sleep(0.01)
    time.sleep(0.1)
    st = a.latest()
    assert np.abs(np.array(st["handle_pos"]) - p0).max() < 1e-4 and st["phase"] == 0, st
    assert live.operator.accepted == 0 and live.operator.dropped_total >= 50 * len(bad)
    assert {"malformed", "oversized", "above force_max"} <= set(live.operator.dropped)
    # two clients push at once, then b leaves in the middle of its push: a's pushes still count
    pusher = threading.Thread(target=a.push, args=(ca, level, 0.0, 2.0))
    pusher.start()
    b.push(cb, level, 0.0, 1.0)
    b.ws.close()
    pusher.join()
    t_end = a.latest()["t"]
    time.sleep(0.1 + scenario.controller.eps_f + 0.4 + 0.3)
    states = a.states()
    moving = [s for s in states if s["t"] <= t_end]
    assert max(s["ref_speed"] for s in moving) == pytest.approx(scenario.controller.v0, abs=1e-9)
    # the robot stops once no valid force arrives
    _stopped_within(states, _release_time(states, t_end), scenario.controller.eps_f + 0.4)
    # a client that disconnects in the middle of its push: the force is zero at once (or within 100 ms)
    c = Client(live.port)
    cc = c.advertise()
    c.push(cc, level, 0.0, 1.5)
    c.ws.close()
    t_gone = a.latest()["t"]
    time.sleep(0.1 + scenario.controller.eps_f + 0.4 + 0.3)
    states = a.states()
    _stopped_within(states, _release_time(states, t_gone), scenario.controller.eps_f + 0.4)
    a.close()
    stats = live.stop()
    assert stats.status == "completed" and stats.periods > 4000
    print(stats.table(), dict(live.operator.dropped))


# --------------------------------------------------------------------------- the recorded session
def test_the_recorded_session_passes_the_log_tests(live):
    from mcap.reader import make_reader

    for _ in range(60):  # 1.2 s of push, then it stops
        live.push(9.0, 0.0)
        time.sleep(0.02)
    time.sleep(2.5)
    live.stop()
    path = live.out
    assert path.exists() and not Path(str(path) + ".part").exists()
    # the simulated run's tests: every message validates against its schema, the schemas follow the viewers'
    # rules, no NaN; the foxglove messages validate against the published schemas
    test_log_writer.test_every_message_validates_and_has_no_nan((path, None, None))
    counts = _check_against_published(path)
    with open(path, "rb") as f:
        topics = {}
        for _, ch, msg in make_reader(f).iter_messages():
            topics[ch.topic] = topics.get(ch.topic, 0) + 1
            assert msg.publish_time == msg.log_time
    assert topics[STATE] == live.stats.periods
    assert topics["/tf"] == topics["/comanip/arrows"] and topics["/tf"] >= 50 * live.stats.sim_time - 2
    assert topics["/comanip/events"] >= 2  # rising, phases
    assert counts["foxglove.FrameTransforms"] == topics["/tf"]


# --------------------------------------------------------------------------- the command
def test_comanip_live_serves_records_and_stops_smoothly_on_ctrl_c(tmp_path):
    out, layout = tmp_path / "session.mcap", tmp_path / "live.json"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "comanip.cli", "live", "--port", "0", "--out", str(out),
                             "--layout", str(layout)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)
    try:
        deadline = time.monotonic() + 60
        part = Path(str(out) + ".part")
        while not part.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    assert "127.0.0.1" in stderr and "Foxglove WebSocket" in stderr and "jitter" in stdout
    assert out.exists() and not part.exists()
    panels = json.loads(layout.read_text())["configById"]
    assert panels["Teleop!push"]["topic"] == FORCE_TOPIC and "Parameters!live" in panels
    from comanip.log.reader import summarize_log

    s = summarize_log(out)
    counts = {t.topic: t.count for t in s.topics}
    assert s.info.get("mode") == "live" and s.status.get("status") == "completed"
    assert s.metrics is not None and s.metrics["duration_s"] > 0.9  # measured while it ran, written at its end
    # the state of every period, from the first to the last: the session ran at the control rate
    assert counts[STATE] >= 900 and s.duration == pytest.approx((counts[STATE] - 1) * 1e-3, abs=1e-6)
    # the log commands work on it
    from comanip import cli

    assert cli.main(["inspect", str(out)]) == 0
    assert cli.main(["layout", str(out), "-o", str(tmp_path / "layout.json")]) == 0
    pytest.importorskip("matplotlib")
    assert cli.main(["plot", str(out), "-o", str(tmp_path / "fig.png")]) == 0
