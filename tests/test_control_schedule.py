"""Gain schedules: interpolated gains against LQR designs solved exactly at off-grid configurations."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from comanip.control import GainSchedule, ScheduleSpec, linearize, lqr
from comanip.control.schedule import DEFAULT_RANGE
from comanip.cycle import Status
from comanip.data import example_robot_data_urdf, penducobot_urdf
from comanip.exceptions import ComanipWarning, ControllabilityError, InvalidParameter
from comanip.model import PlanarArm
from comanip.model.chains import planar_chain_urdf

Q1, R1 = (1.0, 1e-11, 1e-8, 1e-1), 1e-9
Q2, R2 = (1e4, 1e-6, 1e-3, 1e-3), 1e-9
DT = 1e-3


def exact(arm, qa, Q, R, discrete):
    """The gain designed at exactly this configuration through the public API (linearize + lqr)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        lin = linearize(arm, qa, dt=DT if discrete else None)
    return lqr(lin, Q, R, discrete=discrete).K


def rel(a, b):
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


@pytest.fixture(scope="module")
def penducobot():
    return PlanarArm.from_urdf(penducobot_urdf())


@pytest.mark.parametrize("Q, R", [(Q1, R1), (Q2, R2)], ids=["Q1R1", "Q2R2"])
@pytest.mark.parametrize("discrete", [False, True], ids=["continuous", "discrete"])
def test_penducobot_schedule_off_grid_within_one_percent(penducobot, Q, R, discrete):
    sched = GainSchedule.build(penducobot, Q, R, dt=DT, discrete=discrete)
    # default grid: the URDF limits of theta, ±90°
    assert sched.axes[0][0] == pytest.approx(-math.pi / 2) and sched.axes[0][-1] == pytest.approx(math.pi / 2)
    rng = np.random.default_rng(7)
    grid = sched.axes[0]
    worst = 0.0
    for th in rng.uniform(-math.pi / 2, math.pi / 2, 40):
        assert np.min(np.abs(grid - th)) > 0  # off-grid
        K = sched.gain([th])
        worst = max(worst, rel(K, exact(penducobot, [th], Q, R, discrete)))
    assert worst < 0.01, worst


def test_q1_needs_a_refined_grid_near_the_horizontal(penducobot):
    """(Q1, R1): the gains change tenfold within ±20° of the horizontal; refinement puts points there."""
    sched = GainSchedule.build(penducobot, Q1, R1)
    spacing = np.diff(sched.axes[0])
    near = spacing[np.abs(sched.axes[0][:-1]) < math.radians(20)]
    far = spacing[np.abs(sched.axes[0][:-1]) > math.radians(60)]
    assert near.min() < far.min() / 3
    assert sched.max_midpoint_error is not None and sched.max_midpoint_error <= 2e-3


def test_three_joint_arm_schedule_off_grid_within_one_percent():
    arm = PlanarArm.from_xml(planar_chain_urdf(3))
    Q, R = [100.0, 100.0, 100.0, 1.0, 1.0, 1.0, 1.0, 1.0], [1e-3, 1e-3, 1e-3]
    centre = np.array([-0.6, -0.3, 0.3])
    spec = ScheduleSpec(points=3, lower=centre - 0.3, upper=centre + 0.3, tol=5e-3)
    sched = GainSchedule.build(arm, Q, R, spec=spec)
    assert sched.gains.shape[-2:] == (3, 8)
    rng = np.random.default_rng(3)
    out = np.zeros((3, 8))
    data = sched.create_data()
    worst = 0.0
    for qa in rng.uniform(centre - 0.3, centre + 0.3, (25, 3)):
        assert sched.update(data, qa, out) == Status.OK
        worst = max(worst, rel(out, exact(arm, qa, Q, R, False)))
    assert worst < 0.01, worst


def test_multilinear_interpolation_at_nodes_and_cell_centres():
    axes = [[0.0, 1.0, 3.0], [-1.0, 1.0]]
    rng = np.random.default_rng(0)
    gains = rng.standard_normal((3, 2, 2, 6))
    sched = GainSchedule(axes, gains, state_names=tuple("abcdef"), discrete=False, dt=None)
    out = np.zeros((2, 6))
    data = sched.create_data()  # no hold: interpolated every update
    for i, x in enumerate(axes[0]):
        for j, y in enumerate(axes[1]):
            assert sched.update(data, np.array([x, y]), out) == Status.OK
            np.testing.assert_allclose(out, gains[i, j], atol=1e-15)
    centre = gains[1:, :].mean(axis=(0, 1))  # cell [1, 3] × [−1, 1]
    sched.update(data, np.array([2.0, 0.0]), out)
    np.testing.assert_allclose(out, centre, atol=1e-14)
    np.testing.assert_allclose(sched.gain([2.0, 0.0]), centre, atol=1e-14)
    # a point of the cell, against the bilinear formula
    wx, wy = (2.5 - 1.0) / 2.0, (0.2 + 1.0) / 2.0
    bilinear = ((1 - wx) * (1 - wy) * gains[1, 0] + wx * (1 - wy) * gains[2, 0] + (1 - wx) * wy * gains[1, 1]
                + wx * wy * gains[2, 1])
    np.testing.assert_allclose(sched.gain([2.5, 0.2]), bilinear, atol=1e-14)
    # outside the grid: clamped to the boundary, and said so
    assert sched.update(data, np.array([5.0, -3.0]), out) == Status.SCHEDULE_CLAMPED
    np.testing.assert_allclose(out, gains[2, 0], atol=1e-15)
    assert sched.update(data, np.array([0.5, 0.5]), out) == Status.OK
    # with a hold, the gain is kept until the point moves by more than it on some axis
    held = sched.create_data(hold=[0.1, 0.1])
    sched.update(held, np.array([0.5, 0.5]), out)
    sched.update(held, np.array([0.55, 0.45]), out)
    np.testing.assert_allclose(out, sched.gain([0.5, 0.5]), atol=1e-15)
    sched.update(held, np.array([0.65, 0.5]), out)
    np.testing.assert_allclose(out, sched.gain([0.65, 0.5]), atol=1e-15)


def test_one_point_schedule_is_the_papers_single_design(penducobot):
    th0 = math.radians(-45.0)
    sched = GainSchedule.build(penducobot, Q2, R2, spec=ScheduleSpec.single([th0]))
    assert sched.shape == (1,)
    K = exact(penducobot, [th0], Q2, R2, False)
    np.testing.assert_allclose(sched.gain([0.7]), K, rtol=1e-12)  # the same everywhere
    np.testing.assert_allclose(sched.gain([-1.2]), K, rtol=1e-12)


def test_default_range_where_urdf_limits_are_zero():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        arm = PlanarArm.from_urdf(
            example_robot_data_urdf("double_pendulum_description", "double_pendulum_simple.urdf"),
            passive="joint2", handle="link1", handle_offset=(0, 0, 0.1),
        )
    sched = GainSchedule.build(arm, [1.0, 1.0, 0.1, 0.1], 0.01, spec=ScheduleSpec(points=9, tol=None))
    assert tuple(sched.axes[0][[0, -1]]) == pytest.approx(DEFAULT_RANGE)


def frictionless_penducobot():
    """Paper Remark 4.2: with no friction the penducobot is not controllable with the arm horizontal."""
    return PlanarArm.from_xml(penducobot_urdf().read_text().replace('damping="0.8"', 'damping="0"'))


def test_uncontrollable_grid_point_is_named():
    arm = frictionless_penducobot()
    spec = ScheduleSpec(points=3, lower=[-0.5], upper=[0.5], tol=None, exclude_uncontrollable=False)
    with pytest.raises(ControllabilityError, match="grid point theta = 0°"):
        GainSchedule.build(arm, Q1, R1, spec=spec)
    with pytest.warns(ComanipWarning, match="close to losing controllability"):
        GainSchedule.build(arm, Q2, R2, spec=ScheduleSpec(points=2, lower=[-0.5], upper=[1e-3], tol=None))


def test_uncontrollable_grid_point_is_left_out_with_one_warning_that_says_where():
    arm = frictionless_penducobot()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sched = GainSchedule.build(arm, Q1, R1, spec=ScheduleSpec(points=3, lower=[-0.5], upper=[0.5], tol=None))
    left = [str(w.message) for w in caught if "leaves out" in str(w.message)]
    assert len(left) == 1 and "1 of its 3 grid points" in left[0] and "theta ∈ {0°}" in left[0]
    assert sched.valid.tolist() == [True, False, True] and sched.excluded == ((0.0,),)
    # the share of the gain from the left-out point: the linear interpolation weight of θ = 0
    for th, w in ((-0.5, 0.0), (-0.4, 0.2), (-0.25, 0.5), (0.0, 1.0), (0.1, 0.8), (0.5, 0.0), (0.9, 0.0)):
        assert sched.excluded_weight([th]) == pytest.approx(w, abs=1e-15)
    # the designed points keep their exact gains
    for th in (-0.5, 0.5):
        np.testing.assert_allclose(sched.gain([th]), exact(arm, [th], Q1, R1, False), rtol=1e-10)
    # a two-joint schedule with nothing left out has no excluded weight anywhere
    assert GainSchedule.build(arm, Q1, R1, spec=ScheduleSpec(points=3, lower=[-0.5], upper=[-0.1])).excluded == ()


def test_an_uncontrollable_midpoint_becomes_a_left_out_grid_point():
    arm = frictionless_penducobot()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ComanipWarning)
        sched = GainSchedule.build(arm, Q1, R1, spec=ScheduleSpec(points=2, lower=[-0.5], upper=[0.5]))
    assert sched.excluded == ((0.0,),)  # found at the midpoint of [-0.5, 0.5] and made a grid point
    assert sched.excluded_weight([-0.01]) > 0.0 and sched.excluded_weight([-0.5]) == 0.0


def test_nothing_controllable_is_refused():
    arm = frictionless_penducobot()
    with pytest.raises(ControllabilityError, match="theta = 0°"):
        GainSchedule.build(arm, Q1, R1, spec=ScheduleSpec.single([0.0]))  # the one design point: nothing to leave out
    with pytest.raises(ControllabilityError, match="every grid point"):
        GainSchedule.build(arm, Q1, R1, spec=ScheduleSpec(points=2, lower=[0.0], upper=[math.pi], tol=None))


def test_max_points_warning_gives_a_tolerance_that_silences_it(penducobot):
    """The advice names a scenario key that exists and a value that, set, lets the refinement finish."""
    import dataclasses
    import re

    from comanip.scenario import ControllerSection

    spec = ScheduleSpec(points=5, max_points=12)
    with pytest.warns(ComanipWarning, match="refinement stopped") as caught:
        GainSchedule.build(penducobot, Q1, R1, spec=spec)
    text = next(str(w.message) for w in caught if "refinement stopped" in str(w.message))
    m = re.search(r"scenario key controller\.(\w+) = ([0-9.e-]+)", text)
    assert m is not None, text
    assert m.group(1) in {f.name for f in dataclasses.fields(ControllerSection)}
    with warnings.catch_warnings(record=True) as again:
        warnings.simplefilter("always")
        sched = GainSchedule.build(penducobot, Q1, R1, spec=dataclasses.replace(spec, tol=float(m.group(2))))
    assert not [w for w in again if "refinement stopped" in str(w.message)]
    assert sched.size <= 12 and sched.max_midpoint_error <= float(m.group(2))


def test_spec_validation(penducobot):
    with pytest.raises(InvalidParameter):
        ScheduleSpec(tol=0.0)
    with pytest.raises(InvalidParameter):
        GainSchedule.build(penducobot, Q1, R1, spec=ScheduleSpec(lower=[1.0], upper=[0.0]))
    with pytest.raises(InvalidParameter):
        GainSchedule.build(penducobot, Q1, R1, spec=ScheduleSpec(points=[3, 3]))
    with pytest.raises(InvalidParameter):
        GainSchedule.build(penducobot, Q1, R1, discrete=True)  # no dt
    with pytest.raises(InvalidParameter):
        GainSchedule.build(penducobot, Q1, R1, spec=ScheduleSpec(points=50, max_points=10))
