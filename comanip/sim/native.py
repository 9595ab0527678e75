"""The simulator's per-period loop compiled (``comanip/native/simulate.cpp``): :class:`NativeLoop`.

The same block of periods as :class:`comanip.sim.simulate.PeriodLoop` (the specification), run in C++ with the
native controller and the compiled plant, without returning to Python between periods and with the GIL
released. The operator's profiles (sine, step, ramp, table, CSV along the tangent, a fixed or a rotating
direction) and the virtual operator are compiled; any other operator (a subclass written in Python) runs on
:class:`~comanip.sim.simulate.PeriodLoop`. The sensor's random draws are made in Python before each block,
from its seeded ``random.Random`` in the order the Python sensor makes them (:meth:`ForceSensor.draw`), so that
a seeded run is the same on both loops.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from comanip.compiled import native_module
from comanip.cycle import EVENT_DTYPE, TaskReference
from comanip.otg import events_of
from comanip.sim import operators as ops
from comanip.sim.plant import NonlinearPlant
from comanip.sim.recording import Recording, otg_event
from comanip.sim.sensor import ForceSensor

__all__ = ["NativeLoop"]

# the compiled operators by class (comanip::OperatorKind); a subclass may override force(): not compiled
_KINDS = {ops.SineForce: 0, ops.StepForce: 1, ops.RampForce: 2, ops.PiecewiseLinearForce: 3, ops.CSVForce: 4,
          ops.VirtualOperator: 5}
_DIRECTIONS = {"tangent": 0, "fixed": 1, "rotating": 2}
_DIVERGED = 1  # comanip::LOOP_DIVERGED


def _operator_settings(op: ops.Operator) -> Any:
    """``comanip::OperatorSettings`` from the operator's public attributes."""
    s = native_module().OperatorSettings()
    s.kind = _KINDS[type(op)]
    if isinstance(op, ops.VirtualOperator):
        s.goal_x, s.goal_y = op.goal
        for name in ("stiffness", "damping", "f_max", "release_distance", "release_speed", "regrab_distance",
                     "t_start"):
            setattr(s, name, float(getattr(op, name)))
        s.lag = op.lag
        return s
    d = op.direction
    s.direction, s.angle, s.rate = _DIRECTIONS[d.kind], float(d.angle), float(d.rate)
    if isinstance(op, ops.CSVForce):
        s.times = list(op.times)
        s.values = list(op.samples[0])
        s.planar = bool(op.planar)
        s.second = list(op.samples[1]) if op.planar else []
    elif isinstance(op, ops.PiecewiseLinearForce):
        s.times, s.values = [float(x) for x in op.times], [float(x) for x in op.values]
    else:
        for name in ("amplitude", "period", "phase", "offset", "level", "t_on", "t_off", "t_start", "rise",
                     "t_end"):
            if hasattr(op, name):
                setattr(s, name, float(getattr(op, name)))
    return s


def _sensor_settings(sensor: ForceSensor) -> Any:
    """``comanip::SensorSettings`` from the sensor's parameters."""
    p = sensor.params
    s = native_module().SensorSettings()
    s.ideal = sensor.ideal
    s.noise, s.dropout, s.alpha, s.lag = float(p.noise), float(p.dropout), sensor.alpha, sensor.lag
    s.bias_x, s.bias_y = (float(b) for b in p.bias)
    s.fault_start = [f.t_start for f in p.faults]
    s.fault_end = [f.t_end for f in p.faults]
    s.fault_nan = [int(f.kind == "nan") for f in p.faults]
    return s


class NativeLoop:
    """:class:`comanip.sim.simulate.PeriodLoop`'s blocks in compiled code (same arguments; see :meth:`supports`)."""

    #: Periods per block of :func:`~comanip.sim.simulate.simulate` (about 25 ms of wall time).
    block_rows = 5000
    #: Events the compiled loop holds in one call (it returns early, and is called again, when they are full).
    event_capacity = 1024

    @staticmethod
    def supports(operator: ops.Operator, controller: Any, plant: Any) -> bool:
        """Whether this loop runs these: the native controller, the compiled nonlinear plant, a compiled operator."""
        return (getattr(controller, "backend", None) == "native" and isinstance(plant, NonlinearPlant)
                and plant.compiled is not None and type(operator) in _KINDS)

    def __init__(self, operator: ops.Operator, sensor: ForceSensor, controller: Any, plant: NonlinearPlant,
                 rec: Recording, first_active: int) -> None:
        self.sensor, self.plant, self.rec = sensor, plant, rec
        self.data = controller.create_data()
        self.native = native_module().SimLoop(
            self.data.native, plant.compiled, _operator_settings(operator), _sensor_settings(sensor),
            float(controller.dt), int(first_active), self.event_capacity)
        self.native.bind_rows(rec.plant_state, rec.reference, rec.torques, rec.tau, rec.forces, rec.ref_speed,
                              rec.phase, rec.state, rec.saturated, rec.fault, rec.fresh)
        self.draws = not sensor.ideal and (sensor.params.noise > 0 or sensor.params.dropout > 0)
        size = min(max(rec.rows, 1), self.block_rows) if self.draws else 1  # a block's draws at most
        self.normals, self.uniforms = np.zeros((size, 2)), np.zeros(size)
        self.native.bind_draws(self.normals, self.uniforms)
        self.events = self.native.events.view(EVENT_DTYPE)
        self.task = TaskReference(controller.dim)  # holds a call's events for events_of

    def run(self, k0: int, row0: int, count: int) -> int:
        """Periods ``k0 … k0 + count − 1`` into rows ``row0 …`` (as :meth:`PeriodLoop.run`)."""
        if self.draws:
            self.sensor.draw(self.normals[:count], self.uniforms[:count])
        done = 0
        while done < count:
            ran = self.native.run(k0 + done, row0 + done, count - done, done)
            done += ran
            self.task.events, self.task.n_events = self.events, self.native.n_events
            self.rec.events.extend(otg_event(ev) for ev in events_of(self.task))
            self.rec.count = row0 + done
            self.plant.t = self.native.plant_time
            self.plant.saturated = self.native.plant_saturated
            if self.native.stop == _DIVERGED:
                self.plant.raise_divergence()
        return count
