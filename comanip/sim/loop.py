"""The simulator's per-period loop, written once in plain Python: the specification of the compiled one.

Each control period ``k`` (time ``t = k·dt``):

1. the operator looks at the plant's handle (position, velocity, and the unit tangent ``J[:, a] / ‖J[:, a]‖``
   of the first active joint ``a``) and applies a force ``F`` (in-plane, [N]);
2. the sensor turns ``F`` into a measurement (noise, bias, filter, dropouts, latency, faults);
3. the controller (OTG → IK → feedforward → LQR) computes the active torques from the plant's joint state and
   the measured force;
4. the row of the period is recorded: the state at ``t`` and what is applied from ``t`` on;
5. the plant integrates one period under those torques (zero-order hold) and ``F``; the applied (saturated)
   torques complete the row.

:class:`PeriodLoop` runs a block of periods this way; :class:`comanip.sim.native_loop.NativeLoop` runs the same
block in compiled code (``comanip/native/simloop.cpp``) and is tested against it (``tests/test_sim_loop.py``).
Both write a :class:`~comanip.sim.recording.Recording`'s rows and append the block's events to it, and both
raise :class:`~comanip.exceptions.DivergenceError` for a period whose step diverged, with its row recorded.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from comanip.cycle import Status
from comanip.otg import events_of
from comanip.sim.operators import Operator
from comanip.sim.recording import Event, Recording
from comanip.sim.sensor import ForceSensor

__all__ = ["PeriodLoop", "otg_event"]

_EVENT_LEVEL = {"RISING": 2, "FALLING": 2, "REVERSAL": 2, "PHASE": 1, "FAULT": 4}


def otg_event(ev: Any) -> Event:
    """A trajectory generator's event (:class:`comanip.otg.OTGEvent`) as a log event."""
    kind = ev.kind.name
    if kind == "PHASE":
        msg = f"phase {ev.previous.name} → {ev.phase.name} (speed {ev.speed:.4f} m/s)"
    elif kind == "FAULT":
        msg = f"sensor fault {ev.fault.name}: smooth stop from {ev.speed:.4f} m/s"
    else:
        msg = f"{kind.lower()} crossing, force {ev.force:+.3f} N (speed {ev.speed:.4f} m/s)"
    return Event(float(ev.t), f"otg.{kind.lower()}", msg, _EVENT_LEVEL.get(kind, 2))


class PeriodLoop:
    """The per-period loop in Python (see the module docstring), for any operator, controller and plant.

    Args:
        operator, sensor: the operator and the force sensor, reset.
        controller: a controller model (either backend); its data is made here.
        plant: the plant (nonlinear or linear), reset at the initial state.
        rec: the recording (or block of it) the rows go to.
        first_active: the model index of the first active joint (its Jacobian column gives the tangent).
    """

    #: Periods per block of :func:`~comanip.sim.simulate.simulate` (about 20 ms of wall time).
    block_rows = 500

    def __init__(self, operator: Operator, sensor: ForceSensor, controller: Any, plant: Any, rec: Recording,
                 first_active: int) -> None:
        self.operator, self.sensor, self.controller, self.plant, self.rec = operator, sensor, controller, plant, rec
        self.first_active = first_active
        self.dt = float(controller.dt)
        self.data = controller.create_data()
        self.inp, self.out = controller.create_input(self.data), controller.create_output(self.data)
        self.force = np.zeros(2)  # the operator's true force, held by the plant over the period

    def run(self, k0: int, row0: int, count: int) -> int:
        """Periods ``k0 … k0 + count − 1`` into rows ``row0 …`` of the recording; returns ``count``.

        Raises:
            DivergenceError: the plant diverged; ``rec.count`` includes that period's row.
        """
        operator, sensor, controller, plant, rec = self.operator, self.sensor, self.controller, self.plant, self.rec
        inp, out, task = self.inp, self.out, self.out.task
        for j in range(count):
            k, i = k0 + j, row0 + j
            t = k * self.dt
            jx, jy = plant.handle_jac[:, self.first_active].tolist()
            norm = math.hypot(jx, jy) or 1.0
            fx, fy = operator.force(t, plant.handle_pos, plant.handle_vel, (jx / norm, jy / norm))
            mx, my, fresh = sensor.measure(t, fx, fy)
            inp.t, inp.fresh = t, fresh
            inp.q[:] = plant.q
            inp.v[:] = plant.v
            inp.force[:] = (mx, my)
            status = controller.update(self.data, inp, out)
            rec.plant_state[i] = plant.snapshot  # q, v, the handle's position and velocity at t
            rec.q_ref[i] = out.q_ref
            rec.v_ref[i] = out.v_ref
            rec.u_ff[i] = out.u_ff
            rec.tau_cmd[i] = out.tau
            rec.forces[i] = (fx, fy, mx, my)
            rec.ref_speed[i] = task.speed
            rec.phase[i] = task.phase
            rec.state[i] = task.state
            rec.fault[i] = task.fault != 0
            rec.fresh[i] = fresh
            rec.events.extend(otg_event(ev) for ev in events_of(task))
            rec.count = i + 1  # the row is recorded: a divergence of the step below keeps it
            self.force[:] = (fx, fy)
            plant.step(out.tau, self.force)
            rec.tau[i] = plant.applied_torque
            rec.saturated[i] = plant.saturated or bool(status & Status.SATURATED)
        return count
