"""Operator models and the force sensor against closed-form expectations."""

from __future__ import annotations

import math
import statistics

import numpy as np
import pytest

from comanip.exceptions import InvalidParameter
from comanip.sim.operators import (
    CSVForce,
    Direction,
    PiecewiseLinearForce,
    RampForce,
    SineForce,
    StepForce,
    VirtualOperator,
)
from comanip.sim.sensor import ForceSensor, SensorFault, SensorParams

TANGENT = (0.6, 0.8)
ZERO = (0.0, 0.0)


def test_sine_along_the_tangent():
    op = SineForce(amplitude=10.0, period=4.0)
    for t in np.linspace(0, 8, 33):
        fx, fy = op.force(t, ZERO, ZERO, TANGENT)
        f = 10.0 * math.sin(2 * math.pi * t / 4.0)
        assert (fx, fy) == pytest.approx((0.6 * f, 0.8 * f), abs=1e-12)


def test_fixed_and_rotating_directions():
    fixed = StepForce(level=2.0, t_on=0.0, direction=Direction("fixed", angle=math.pi / 2))
    assert fixed.force(1.0, ZERO, ZERO, TANGENT) == pytest.approx((0.0, 2.0), abs=1e-12)
    rot = StepForce(level=1.0, t_on=0.0, direction=Direction("rotating", angle=0.0, rate=0.5))
    fx, fy = rot.force(2.0, ZERO, ZERO, TANGENT)
    assert math.atan2(fy, fx) == pytest.approx(1.0)


def test_step_ramp_and_table():
    step = StepForce(level=5.0, t_on=1.0, t_off=2.0, direction=Direction("fixed"))
    assert [step.force(t, ZERO, ZERO, TANGENT)[0] for t in (0.99, 1.0, 1.99, 2.0)] == [0.0, 5.0, 5.0, 0.0]
    ramp = RampForce(level=4.0, t_start=1.0, rise=2.0, t_end=5.0, direction=Direction("fixed"))
    assert [ramp.force(t, ZERO, ZERO, TANGENT)[0] for t in (0.5, 2.0, 3.0, 4.9, 5.0)] == [0, 2, 4, 4, 0]
    table = PiecewiseLinearForce(times=[0, 1, 3], values=[0, 6, -6], direction=Direction("fixed"))
    assert [table.force(t, ZERO, ZERO, TANGENT)[0] for t in (-1, 0.5, 2.0, 10)] == [0, 3, 0, -6]
    with pytest.raises(InvalidParameter, match="strictly increasing"):
        PiecewiseLinearForce(times=[0, 0], values=[1, 2])


def test_csv_recording(tmp_path):
    p = tmp_path / "push.csv"
    p.write_text("time,fx,fy\n0,0,0\n1,2,-2\n2,0,4\n")
    op = CSVForce(p)
    assert op.force(0.5, ZERO, ZERO, TANGENT) == pytest.approx((1.0, -1.0))
    assert op.force(1.5, ZERO, ZERO, TANGENT) == pytest.approx((1.0, 1.0))
    assert op.force(3.0, ZERO, ZERO, TANGENT) == (0.0, 0.0)
    scalar = tmp_path / "scalar.csv"
    scalar.write_text("time,f\n0,0\n2,10\n")
    assert CSVForce(scalar).force(1.0, ZERO, ZERO, TANGENT) == pytest.approx((3.0, 4.0))
    bad = tmp_path / "bad.csv"
    bad.write_text("t,force\n0,1\n")
    with pytest.raises(InvalidParameter, match="'time' and 'fx','fy'"):
        CSVForce(bad)
    bad.write_text("time,f\n0,1\n1,x\n")
    with pytest.raises(InvalidParameter, match="line 3"):
        CSVForce(bad)


def test_virtual_operator_spring_damper_saturation_delay_and_release():
    op = VirtualOperator((1.0, 0.0), stiffness=10.0, damping=2.0, f_max=5.0, delay=0.002, dt=0.001,
                         release_distance=0.05, release_speed=0.01, regrab_distance=0.2, t_start=0.0)
    # the force answers what was seen two periods ago
    f0 = op.force(0.000, (0.9, 0.0), (0.1, 0.0), TANGENT)
    op.force(0.001, (0.0, 0.0), (0.0, 0.0), TANGENT)
    f2 = op.force(0.002, (0.0, 0.0), (0.0, 0.0), TANGENT)
    assert f0 == pytest.approx((10 * 0.1 - 2 * 0.1, 0.0))
    assert f2 == pytest.approx(f0)  # still the (0.9, 0) sample
    f3 = op.force(0.003, (0.0, 0.0), (0.0, 0.0), TANGENT)
    assert math.hypot(*f3) == pytest.approx(5.0)  # saturated: K e = 9 N > f_max
    for k in range(3):  # close and slow: lets go (after the delay)
        f = op.force(0.004 + 0.001 * k, (0.99, 0.0), (0.0, 0.0), TANGENT)
    assert f == (0.0, 0.0) and not op.holding
    for k in range(3):
        f = op.force(0.01 + 0.001 * k, (0.5, 0.0), (0.0, 0.0), TANGENT)
    assert op.holding and f[0] > 0


def test_sensor_noise_is_seeded_and_has_the_stated_spread():
    params = SensorParams(noise=0.5, bias=(1.0, -2.0), seed=42)
    a, b = ForceSensor(params, 1e-3), ForceSensor(params, 1e-3)
    xs = [a.measure(k * 1e-3, 3.0, 0.0) for k in range(20000)]
    assert xs[:100] == [b.measure(k * 1e-3, 3.0, 0.0) for k in range(100)]
    fx = [x[0] for x in xs]
    assert statistics.fmean(fx) == pytest.approx(4.0, abs=0.02)
    assert statistics.pstdev(fx) == pytest.approx(0.5, rel=0.03)


def test_sensor_low_pass_step_response():
    dt, fc = 1e-3, 5.0
    s = ForceSensor(SensorParams(cutoff=fc), dt)
    s.measure(0.0, 0.0, 0.0)
    ys = [s.measure(k * dt, 1.0, 0.0)[0] for k in range(1, 400)]
    rc = 1 / (2 * math.pi * fc)
    alpha = dt / (rc + dt)
    ref = [1 - (1 - alpha) ** k for k in range(1, 400)]  # the discrete first-order filter
    assert ys == pytest.approx(ref, abs=1e-12)
    assert ys[int(rc / dt)] == pytest.approx(1 - math.exp(-1), abs=0.01)  # ≈ its continuous time constant


def test_sensor_latency_dropout_and_faults():
    s = ForceSensor(SensorParams(latency=0.003), 1e-3)
    out = [s.measure(k * 1e-3, float(k), 0.0)[0] for k in range(10)]
    assert out == [0, 0, 0, 0, 1, 2, 3, 4, 5, 6]
    s = ForceSensor(SensorParams(dropout=0.3, seed=1), 1e-3)
    fresh = [s.measure(k * 1e-3, 1.0, 0.0)[2] for k in range(10000)]
    assert 1 - sum(fresh) / len(fresh) == pytest.approx(0.3, abs=0.02)
    s = ForceSensor(SensorParams(faults=(SensorFault(0.01, 0.02, "nan"), SensorFault(0.03, 0.04, "dropout"))), 1e-3)
    res = [s.measure(k * 1e-3, float(k), 0.0) for k in range(50)]
    assert all(math.isnan(r[0]) for r in res[10:20]) and not math.isnan(res[20][0])
    assert all(r[2] is False and r[0] == 29.0 for r in res[30:40]) and res[40][2]


def test_huge_delays_and_periods_are_refused_by_the_scenario_key_not_an_overflow():
    # issue 13: latency = 1e300 and delay = 1e300 sized a deque (OverflowError); the API refuses them as the
    # scenario does, with the scenario key's range
    with pytest.raises(InvalidParameter, match=r"invalid sensor\.latency = 1e\+300: must be ≥ 0 and ≤ 2 s"):
        SensorParams(latency=1e300)
    with pytest.raises(InvalidParameter, match=r"invalid operator\.delay = 1e\+300: must be ≥ 0 and ≤ 2 s"):
        VirtualOperator((1.0, 0.0), delay=1e300)
    with pytest.raises(InvalidParameter, match=r"invalid dt = 1e-300: must be ≥ 1e-5 and ≤ 0\.1 s"):
        ForceSensor(SensorParams(latency=1.0), 1e-300)  # 1e300 periods of latency
    with pytest.raises(InvalidParameter, match=r"invalid dt = 1e-300"):
        VirtualOperator((1.0, 0.0), delay=1.0, dt=1e-300)
    with pytest.raises(InvalidParameter, match=r"invalid operator\.period = 1e\+300: must be > 0 and ≤ 86400 s"):
        SineForce(period=1e300)
    with pytest.raises(InvalidParameter, match=r"invalid sensor\.bias"):
        SensorParams(bias=(1e300, 0.0))
    # the bounds themselves are fine: two seconds of latency at the finest period
    s = ForceSensor(SensorParams(latency=2.0), 1e-5)
    assert [s.measure(k * 1e-5, float(k + 1), 0.0)[0] for k in range(3)] == [1.0, 1.0, 1.0]  # held 2e5 periods


def test_csv_recording_reads_strictly(tmp_path):
    p = tmp_path / "push.csv"
    # a BOM, CRLF line ends, spaces around the names, a blank line and an extra column are fine
    p.write_bytes(b"\xef\xbb\xbf time , f , note\r\n0,0,a\r\n\r\n2,10,b\r\n")
    assert CSVForce(p).force(1.0, ZERO, ZERO, TANGENT) == pytest.approx((3.0, 4.0), abs=1e-15)
    p.write_text("time,f,f\n0,0,0\n1,1,1\n")
    with pytest.raises(InvalidParameter, match=r"'f' is column 2 and column 3"):
        CSVForce(p)
    p.write_text("time,f\n0,0\n1,inf\n")
    with pytest.raises(InvalidParameter, match=r"line 3, column 'f': 'inf' is not a finite number"):
        CSVForce(p)
    p.write_text("time,f\n")
    with pytest.raises(InvalidParameter, match=r"at least two samples"):
        CSVForce(p)
