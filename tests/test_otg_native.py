"""The compiled trajectory generators (comanip/native/otg.cpp) against the Python ones, their specification.

:class:`~comanip.otg.native.NativeOTG1D` / ``NativeOTG2D`` run the force programs of ``tests/otg_programs.py``
(hypothesis, derandomised in CI), the paper's Figure 7 scenario and every fault path beside
:class:`~comanip.otg.OTG1D` / :class:`~comanip.otg.OTG2D`; every output of every cycle (the reference, the phase,
state and fault codes, the filtered force, the 2-D heading, turning rate, path length and speed rate) and every
event (each field of the record) must agree to ``TOL`` = 1e-12 (relative to the value above 1; the discrete
fields exactly). The C++ repeats the Python's arithmetic in the same order, so most runs agree bit for bit.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from otg_programs import NumpyDraw, draw_program_1d, draw_program_2d
from otg_strategies import SETTINGS, program_1d, program_2d

from comanip.compiled import NATIVE_AVAILABLE
from comanip.cycle import EVENT_DTYPE, MAX_EVENTS, Status, TaskInput, TaskReference
from comanip.exceptions import InvalidParameter
from comanip.otg import OTG1D, OTG2D, EventKind, Fault, OTGParams, Phase, Thresholds, events_of

pytestmark = pytest.mark.skipif(not NATIVE_AVAILABLE, reason="comanip was installed without C++")

if NATIVE_AVAILABLE:
    from comanip import _native
    from comanip.otg.native import NativeOTG1D, NativeOTG2D, NativeTaskInput, NativeTaskReference

TOL = 1e-12
#: event kinds as record codes: their order of declaration
KIND_CODE = {kind: code for code, kind in enumerate(EventKind)}


def _close(got: float, want: float) -> bool:
    return abs(got - want) <= TOL * max(1.0, abs(want))


class _Mismatch(list):
    def value(self, k: int, name: str, got: float, want: float) -> None:
        if not _close(float(got), float(want)):
            self.append(f"cycle {k}: {name} = {got!r}, Python {want!r}")

    def code(self, k: int, name: str, got: int, want: int) -> None:
        if int(got) != int(want):
            self.append(f"cycle {k}: {name} = {got!r}, Python {want!r}")


def _events(m: _Mismatch, k: int, out, events, dim: int) -> None:
    if out.n_events != len(events):
        m.append(f"cycle {k}: {out.n_events} events, Python {len(events)}: {events}")
        return
    for i, (rec, e) in enumerate(zip(out.events[: out.n_events], events, strict=True)):
        where = f"event {i}"
        m.code(k, f"{where} kind", rec["kind"], KIND_CODE[e.kind])
        for name, want in (("phase", e.phase), ("previous", e.previous), ("state", e.state), ("fault", e.fault),
                           ("sense", e.sense)):
            m.code(k, f"{where} {name}", rec[name], want)
        for name in ("t", "speed", "speed_rate", "force"):
            m.value(k, f"{where} {name}", rec[name], getattr(e, name))
        for name in ("position", "velocity", "acceleration"):
            want = getattr(e, name)
            for j in range(dim):
                m.value(k, f"{where} {name}[{j}]", rec[name][j], want[j])
            for j in range(dim, 2):
                m.value(k, f"{where} {name}[{j}]", rec[name][j], 0.0)


def python_1d(p: OTGParams, s0: float):
    """The Python OTG1D (the specification) as ``step(t, f, fresh) -> output`` with named attributes (s, v, a,
    speed, force, t, phase, state, fault, sense, events)."""
    model = OTG1D(p)
    data, inp, out = model.create_data((s0,)), TaskInput(1), TaskReference(1)

    def step(t: float, f: float, fresh: bool) -> SimpleNamespace:
        inp.t, inp.fresh = t, fresh
        inp.force[0] = f
        model.update(data, inp, out)
        return SimpleNamespace(s=out.position[0], v=out.velocity[0], a=out.acceleration[0], speed=out.speed,
                               force=data.force, t=data.t, phase=out.phase, state=out.state, fault=out.fault,
                               sense=data.sense, events=events_of(out))

    return step


def python_2d(p: OTGParams, x0: float, y0: float, heading: float):
    """The Python OTG2D as ``step(t, fx, fy, fresh) -> output`` with named attributes (as :func:`python_1d`)."""
    model = OTG2D(p)
    data, inp, out = model.create_data((x0, y0), heading), TaskInput(2), TaskReference(2)

    def step(t: float, fx: float, fy: float, fresh: bool) -> SimpleNamespace:
        inp.t, inp.fresh = t, fresh
        inp.force[:] = (fx, fy)
        model.update(data, inp, out)
        (x, y), (vx, vy), (ax, ay) = out.position, out.velocity, out.acceleration
        fx, fy = data.force_xy
        return SimpleNamespace(x=x, y=y, vx=vx, vy=vy, ax=ax, ay=ay, speed=out.speed, speed_rate=data.speed_rate,
                               s=data.path_length, heading=data.heading, turn_rate=data.turn_rate, fx=fx, fy=fy,
                               t=data.t, phase=out.phase, state=out.state, fault=out.fault, events=events_of(out))

    return step


def run_1d(p: OTGParams, f, fresh, s0: float = 0.0) -> list[str]:
    """Both 1-D generators on one program; the differences (empty: none)."""
    ref = python_1d(p, s0)
    model = NativeOTG1D(p)
    data, inp, out = model.create_data((s0,)), model.create_input(), model.create_output()
    m = _Mismatch()
    for k, (fk, fr) in enumerate(zip(f, fresh, strict=True)):
        t = k * p.dt
        o = ref(t, fk, fr)
        inp.t, inp.fresh = t, fr
        inp.force[0] = fk
        status = model.update(data, inp, out)
        m.code(k, "status", status, Status.FAULT if o.fault else Status.OK)
        for name, got, want in (("s", out.position[0], o.s), ("v", out.velocity[0], o.v),
                                ("a", out.acceleration[0], o.a), ("speed", out.speed, o.speed),
                                ("force", data.force, o.force), ("t", data.t, o.t)):
            m.value(k, name, got, want)
        for name, got, want in (("phase", out.phase, o.phase), ("state", out.state, o.state),
                                ("fault", out.fault, o.fault), ("data.fault", data.fault, o.fault),
                                ("sense", data.sense, o.sense)):
            m.code(k, name, got, want)
        _events(m, k, out, o.events, 1)
        if m:
            return m[:5]
    return m


def run_2d(p: OTGParams, fx, fy, fresh, x0: float = 0.0, y0: float = 0.0, heading: float = 0.0) -> list[str]:
    """Both 2-D generators on one program; the differences (empty: none)."""
    ref = python_2d(p, x0, y0, heading)
    model = NativeOTG2D(p)
    data, inp, out = model.create_data((x0, y0), heading), model.create_input(), model.create_output()
    m = _Mismatch()
    for k, (fxk, fyk, fr) in enumerate(zip(fx, fy, fresh, strict=True)):
        t = k * p.dt
        o = ref(t, fxk, fyk, fr)
        inp.t, inp.fresh = t, fr
        inp.force[:] = (fxk, fyk)
        status = model.update(data, inp, out)
        m.code(k, "status", status, Status.FAULT if o.fault else Status.OK)
        fxy = data.force_xy
        for name, got, want in (("x", out.position[0], o.x), ("y", out.position[1], o.y),
                                ("vx", out.velocity[0], o.vx), ("vy", out.velocity[1], o.vy),
                                ("ax", out.acceleration[0], o.ax), ("ay", out.acceleration[1], o.ay),
                                ("speed", out.speed, o.speed), ("speed_rate", data.speed_rate, o.speed_rate),
                                ("s", data.path_length, o.s), ("heading", data.heading, o.heading),
                                ("turn_rate", data.turn_rate, o.turn_rate), ("fx", fxy[0], o.fx),
                                ("fy", fxy[1], o.fy), ("t", data.t, o.t)):
            m.value(k, name, got, want)
        for name, got, want in (("phase", out.phase, o.phase), ("state", out.state, o.state),
                                ("fault", out.fault, o.fault), ("data.fault", data.fault, o.fault)):
            m.code(k, name, got, want)
        _events(m, k, out, o.events, 2)
        if m:
            return m[:5]
    return m


# --------------------------------------------------------------------------- the programs


@settings(max_examples=60, **SETTINGS)
@given(program_1d())
def test_1d_programs_equal_the_python_generator(prog):
    p, f, fresh = prog
    assert run_1d(p, f, fresh) == []


@settings(max_examples=40, **SETTINGS)
@given(program_2d())
def test_2d_programs_equal_the_python_generator(prog):
    p, fx, fy, fresh, _ = prog
    assert run_2d(p, fx, fy, fresh) == []


def test_seeded_programs_equal_the_python_generator():
    """A fixed batch from the fuzz benchmark's numpy draws, from non-zero starting positions and headings."""
    rng = np.random.default_rng(14)
    draw = NumpyDraw(rng)
    for _ in range(15):
        p, f, fresh = draw_program_1d(draw)
        assert run_1d(p, f, fresh, s0=float(rng.uniform(-2, 2))) == []
    for _ in range(10):
        p, fx, fy, fresh, _ = draw_program_2d(draw)
        x0, y0, heading = rng.uniform(-2, 2, 3) * (1.0, 1.0, math.pi / 2)
        assert run_2d(p, fx, fy, fresh, float(x0), float(y0), float(heading)) == []


@pytest.mark.parametrize("hysteresis", [0.0, 1.0])
def test_the_papers_sine_force_equals_the_python_generator(hysteresis):
    """Figure 7: a 10 N sine of period 10 s, 20 s at 1 kHz, the paper's thresholds (1-D, and along 30° in 2-D,
    and turning at 0.5 rad/s)."""
    p = OTGParams(v0=0.2, eps_r=0.6, eps_f=0.3, dt=1e-3, thresholds=Thresholds(hysteresis=hysteresis))
    t = np.arange(20000) * p.dt
    f = 10.0 * np.sin(2 * np.pi * t / 10.0)
    fresh = [True] * len(t)
    assert run_1d(p, f.tolist(), fresh) == []
    for angle in (np.full_like(t, math.radians(30.0)), math.radians(30.0) + 0.5 * t):
        assert run_2d(p, (f * np.cos(angle)).tolist(), (f * np.sin(angle)).tolist(), fresh) == []


def _fault_program(bad: float, n: int = 700) -> tuple[list[float], list[bool]]:
    """A push that starts a motion, then one bad sample (None: samples stop coming), then a push again."""
    f = [0.0] * 50 + [8.0] * 300
    fresh = [True] * len(f)
    if bad is None:
        f += [8.0] * 40
        fresh += [False] * 40
    else:
        f.append(bad)
        fresh.append(True)
    f += [8.0] * (n - len(f))
    fresh += [True] * (n - len(fresh))
    return f, fresh


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e4, -1e4, None],
                         ids=["nan", "inf", "-inf", "range", "-range", "stale"])
@pytest.mark.parametrize("filter_tau", [0.0, 0.02])
def test_fault_paths_equal_the_python_generator(bad, filter_tau):
    """A latched fault (NaN, ±inf, beyond force_max, stale), its smooth stop and the force ignored after it."""
    p = OTGParams(filter_tau=filter_tau)
    f, fresh = _fault_program(bad)
    assert run_1d(p, f, fresh) == []
    direction = math.radians(-120.0)
    fx = [v * math.cos(direction) if math.isfinite(v) else v for v in f]
    fy = [v * math.sin(direction) if math.isfinite(v) else 0.0 for v in f]
    assert run_2d(p, fx, fy, fresh) == []


def test_a_fault_latches_until_reset_and_reset_restarts_where_the_reference_is():
    p = OTGParams()
    model = NativeOTG1D(p)
    data, inp, out = model.create_data((0.5,)), model.create_input(), model.create_output()
    for k in range(400):
        inp.t = k * p.dt
        inp.force[0] = 8.0 if k != 300 else math.nan
        status = model.update(data, inp, out)
    assert status is Status.FAULT and out.fault is Fault.NONFINITE and data.fault is Fault.NONFINITE
    assert out.phase is Phase.FALL or out.phase is Phase.STOP
    kinds = [int(r["kind"]) for r in out.events[: out.n_events]]
    assert kinds == []  # the fault's events were those of cycle 300
    s = float(out.position[0])
    model.reset(data)
    assert data.fault is Fault.NONE and data.t == -math.inf
    inp.t = 0.0
    inp.force[0] = 0.0
    assert model.update(data, inp, out) is Status.OK
    assert out.position[0] == s and out.speed == 0.0 and out.phase is Phase.STOP


def test_2d_reset_keeps_the_position_and_the_heading_unless_given():
    p = OTGParams()
    model = NativeOTG2D(p)
    data, inp, out = model.create_data((1.0, -2.0), heading=0.3), model.create_input(), model.create_output()
    assert data.heading == 0.3
    for k in range(500):
        inp.t = k * p.dt
        inp.force[:] = (0.0, 8.0)
        model.update(data, inp, out)
    x, y, heading = float(out.position[0]), float(out.position[1]), data.heading
    assert y > -2.0 and heading == pytest.approx(math.pi / 2, abs=1e-12)
    model.reset(data)
    assert (data.heading, data.path_length, data.turn_rate) == (heading, 0.0, 0.0)
    inp.t = 0.0
    inp.force[:] = 0.0
    model.update(data, inp, out)
    assert (out.position[0], out.position[1], out.speed) == (x, y, 0.0)
    model.reset(data, (3.0, 4.0), heading=4.0)  # the heading is wrapped to (−π, π]
    assert data.heading == pytest.approx(4.0 - 2 * math.pi, abs=1e-15)


# --------------------------------------------------------------------------- the records and the errors
def test_records_view_the_compiled_buffers_with_the_contracts_layout():
    assert _native.OTG_EVENT_SIZE == EVENT_DTYPE.itemsize == 104 and _native.OTG_MAX_EVENTS == MAX_EVENTS
    model = NativeOTG2D(OTGParams())
    inp, out = model.create_input(), model.create_output()
    assert isinstance(inp, TaskInput) and isinstance(out, TaskReference)
    assert inp.force.shape == (2,) and out.position.shape == (2,) and out.events.dtype == EVENT_DTYPE
    assert out.events.shape == (MAX_EVENTS,) and not out.position.flags.writeable
    data = model.create_data()
    inp.force[:] = (9.0, 0.0)
    model.update(data, inp, out)
    assert out.n_events == 2 and [int(r["kind"]) for r in out.events[:2]] == [KIND_CODE[EventKind.RISING],
                                                                            KIND_CODE[EventKind.PHASE]]
    kept = out.copy()
    assert type(kept) is TaskReference and kept.n_events == 2 and kept.phase is Phase.RISE
    inp.t = 1e-3
    model.update(data, inp, out)
    assert out.n_events == 0 and kept.n_events == 2 and int(kept.events[0]["kind"]) == KIND_CODE[EventKind.RISING]
    assert type(inp.copy()) is TaskInput and inp.copy().force.tolist() == [9.0, 0.0]
    assert "NativeTaskReference(" in repr(out) and "NativeTaskInput(" in repr(inp)


def test_update_refuses_records_it_cannot_read_and_a_time_that_goes_back():
    p = OTGParams()
    model1, model2 = NativeOTG1D(p), NativeOTG2D(p)
    data = model1.create_data()
    inp, out = model1.create_input(), model1.create_output()
    with pytest.raises(InvalidParameter, match=r"inp.*NativeOTG1D\.create_input\(\)"):
        model1.update(data, TaskInput(1), out)
    with pytest.raises(InvalidParameter, match=r"out.*NativeOTG1D\.create_output\(\)"):
        model1.update(data, inp, TaskReference(1))
    with pytest.raises(InvalidParameter, match=r"inp.*1-D"):
        model1.update(data, model2.create_input(), out)
    with pytest.raises(InvalidParameter, match=r"data.*NativeOTG2D\.create_data\(\)"):
        model2.update(data, model2.create_input(), model2.create_output())
    with pytest.raises(InvalidParameter, match=r"in place"):
        inp.force = np.zeros(1)
    assert isinstance(inp, NativeTaskInput) and isinstance(out, NativeTaskReference)
    inp.t = 1.0
    model1.update(data, inp, out)
    for t in (0.5, math.nan, math.inf):
        inp.t = t
        with pytest.raises(InvalidParameter, match=r"previous update's t = 1\.0"):
            model1.update(data, inp, out)
    assert data.t == 1.0
    inp.t, inp.fresh = np.float64(2.0), np.bool_(True)  # numbers of other types are converted
    assert model1.update(data, inp, out) is Status.OK and data.t == 2.0
    inp.t = np.float64(1.5)  # converted, then refused as a time that goes back
    with pytest.raises(InvalidParameter, match=r"previous update's t = 2\.0"):
        model1.update(data, inp, out)
    assert data.t == 2.0
    inp.t = "3 s"
    with pytest.raises(InvalidParameter, match=r"inp\.t"):
        model1.update(data, inp, out)


@pytest.mark.parametrize(("dim", "position", "heading"),
                         [(1, (1.0, 2.0), 0.0), (1, (math.nan,), 0.0), (2, (0.0,), 0.0), (2, (0.0, math.inf), 0.0),
                          (2, (0.0, 0.0), math.nan)])
def test_create_data_refuses_a_bad_position_or_heading(dim, position, heading):
    model = (NativeOTG1D if dim == 1 else NativeOTG2D)(OTGParams())
    with pytest.raises(InvalidParameter, match=r"position|heading"):
        model.create_data(position, heading)
    with pytest.raises(InvalidParameter, match=r"must be an OTGParams"):
        NativeOTG2D({"v0": 0.2})


def test_a_copy_of_the_data_runs_on_independently_and_equally():
    p = OTGParams()
    model = NativeOTG2D(p)
    data, inp, out = model.create_data((0.5, 0.5)), model.create_input(), model.create_output()
    other = model.create_output()

    def push(d, k, o):
        inp.t = k * p.dt
        inp.force[:] = (6.0 * math.cos(0.004 * k), 6.0 * math.sin(0.004 * k))
        model.update(d, inp, o)

    for k in range(300):
        push(data, k, out)
    twin = data.copy()
    assert type(twin) is type(data) and twin.t == data.t and twin.heading == data.heading
    assert (data.phase, data.speed) == (out.phase, out.speed)
    for k in range(300, 600):
        push(data, k, out)
    assert twin.t == 299 * p.dt  # untouched by the original's updates
    for k in range(300, 600):
        push(twin, k, other)
    assert other.position.tolist() == out.position.tolist() and other.velocity.tolist() == out.velocity.tolist()
    assert (twin.heading, twin.turn_rate, twin.path_length) == (data.heading, data.turn_rate, data.path_length)
