"""The signals of a run, one row per control period, preallocated before the run starts.

A :class:`Recording` holds either a whole run (``rows`` periods) or a block of it that is reused: the simulator
fills the block, hands it to the log and the metrics, then :meth:`Recording.recycle` starts it over at the next
row, so that a run of any length needs the memory of one block (see :func:`comanip.sim.simulate.simulate`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Event", "Recording", "otg_event"]


@dataclass(frozen=True)
class Event:
    """Something that happened at time ``t`` [s]: an OTG event, a fault, a saturation, the end of a run.

    ``level`` follows foxglove.Log: 1 debug, 2 info, 3 warning, 4 error, 5 fatal.
    """

    t: float
    name: str
    message: str
    level: int = 2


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


@dataclass
class Recording:
    """Preallocated signals of a run (``rows`` periods of ``dt`` [s]); ``count`` rows are filled.

    Row ``i`` of the arrays is the run's period ``first_row + i`` (``first_row`` is 0 for a whole run, and
    advances when a block is recycled); ``events`` are the run's events from number ``first_event`` on.

    Joint-space arrays are in the model's joint order (``joint_names``); active-joint arrays in the order of
    ``active_names``. In-plane vectors are in the basis (e1, e2) of the arm's plane.

    Attributes:
        t: time [s]. q, v: measured joint angles [rad] and velocities [rad/s]. q_ref, v_ref: reference.
        u_ff: feedforward torque [N·m]; tau_cmd: controller's command; tau: torque applied (after saturation).
        force: the operator's true force [N]; force_meas: what the sensor reported (NaN during a NaN fault).
        handle_pos, handle_vel: the handle's position [m] and velocity [m/s]; ref_speed: the OTG's speed [m/s].
        phase, state: OTG phase and motion state codes (:class:`~comanip.otg.events.Phase`,
            :class:`~comanip.otg.events.MotionState` values).
        saturated: a torque was clipped; fault: the OTG's fault flag; fresh: a new force sample arrived.
    """

    dt: float
    rows: int
    joint_names: tuple[str, ...]
    active_names: tuple[str, ...]
    count: int = 0
    events: list[Event] = field(default_factory=list)
    first_row: int = 0
    first_event: int = 0

    def __post_init__(self) -> None:
        n, na, r = len(self.joint_names), len(self.active_names), self.rows
        self.t = np.zeros(r)
        # q, v, handle_pos and handle_vel are column blocks of one array: the simulator fills a row of it
        # with the plant's snapshot (q, v, pos, vel) in one copy per period
        self.plant_state = np.zeros((r, 2 * n + 4))
        self.q = self.plant_state[:, :n]
        self.v = self.plant_state[:, n : 2 * n]
        self.handle_pos = self.plant_state[:, 2 * n : 2 * n + 2]
        self.handle_vel = self.plant_state[:, 2 * n + 2 :]
        self.reference = np.zeros((r, 2 * n))  # (q_ref, v_ref): the controller's reference, one copy per period
        self.q_ref = self.reference[:, :n]
        self.v_ref = self.reference[:, n:]
        self.torques = np.zeros((r, 2 * na))  # (u_ff, tau_cmd) likewise
        self.u_ff = self.torques[:, :na]
        self.tau_cmd = self.torques[:, na:]
        self.tau = np.zeros((r, na))
        self.forces = np.zeros((r, 4))  # (force, force_meas): one copy per period
        self.force = self.forces[:, :2]
        self.force_meas = self.forces[:, 2:]
        self.ref_speed = np.zeros(r)
        self.phase = np.zeros(r, dtype=np.int8)
        self.state = np.zeros(r, dtype=np.int8)
        self.saturated = np.zeros(r, dtype=bool)
        self.fault = np.zeros(r, dtype=bool)
        self.fresh = np.ones(r, dtype=bool)

    ARRAYS = (
        "t", "q", "v", "q_ref", "v_ref", "u_ff", "tau_cmd", "tau", "force", "force_meas", "handle_pos",
        "handle_vel", "ref_speed", "phase", "state", "saturated", "fault", "fresh",
    )

    @property
    def bytes_per_row(self) -> int:
        """Memory of one row [bytes]: (4n + 3·n_active + 10) doubles and 5 flags, n the joints."""
        return sum(getattr(self, name).itemsize * (getattr(self, name)[0].size if self.rows else 0)
                   for name in self.ARRAYS)

    def record_command(self, i: int, out: Any) -> None:
        """Row ``i``'s controller part from a controller output (:class:`~comanip.cycle.CycleOutput`): the
        reference, the feedforward and commanded torques, and the OTG's speed, phase, state and fault."""
        task = out.task
        self.q_ref[i] = out.q_ref
        self.v_ref[i] = out.v_ref
        self.u_ff[i] = out.u_ff
        self.tau_cmd[i] = out.tau
        self.ref_speed[i] = task.speed
        self.phase[i] = task.phase
        self.state[i] = task.state
        self.fault[i] = task.fault != 0

    def fill_time(self, start: int, stop: int) -> None:
        """Set ``t`` on rows ``start:stop`` (row i is period ``first_row + i``, at that number times ``dt``;
        written in blocks, not per period)."""
        self.t[start:stop] = np.arange(self.first_row + start, self.first_row + stop) * self.dt

    def recycle(self) -> None:
        """Start the block over after its rows and events were used: the next row filled is period
        ``first_row + count`` of the run, at index 0; the events are dropped."""
        self.first_row += self.count
        self.first_event += len(self.events)
        self.count = 0
        self.events.clear()

    def copy_rows(self, start: int, stop: int, events: list[Event] | None = None) -> Recording:
        """Rows ``[start, stop)`` as a Recording of their own (copies: this one may be reused at once), numbered
        from the run's period ``first_row + start``, with ``events`` (default: this recording's)."""
        out = Recording(self.dt, 0, self.joint_names, self.active_names, stop - start,
                        list(self.events if events is None else events), self.first_row + start, self.first_event)
        out.rows = stop - start
        for name in self.ARRAYS:
            setattr(out, name, getattr(self, name)[start:stop].copy())
        return out

    def trimmed(self) -> Recording:
        """A copy holding only the filled rows."""
        return self.copy_rows(0, self.count)
