"""The per-cycle contract: one shape for every component that runs once per control period.

Every per-cycle component (the trajectory generator, the IK, the feedforward, the gain schedule, the
controller that chains them) is split as in crocoddyl into a *model* and its *data*, and is called as ruckig's
``update(input, output)``::

    model = SomeModel.build(...)          # validation, geometry, schedule: everything expensive, once
    data = model.create_data()            # every buffer the cycle needs; nothing is allocated afterwards
    status = model.update(data, inp, out) # one period: reads ``inp``, writes ``out`` in place

- the model is immutable after ``build``; all that changes from one period to the next lives in ``data``, so one
  model serves several independent runs (one data each);
- ``inp`` and ``out`` are preallocated records (the classes below); ``update`` writes into ``out``'s arrays, it
  never rebinds them, so a caller may keep views of them;
- ``status`` is a :class:`Status` flag set: ``Status.OK`` (0, falsy) or the union of what happened this period.
  Nothing per-cycle raises, except a programming error (a time that goes backwards);
- events are fixed-size records (:data:`EVENT_DTYPE`) in ``out.events[:out.n_events]``.

The controller has two backends of this contract: ``"python"``, plain numpy written as the paper's equations (the
specification), and ``"native"``, the same cycle compiled (``comanip/native/``), tested against it.

The simulated plant (:class:`comanip.sim.plant.PlantModel`) has the same shape and the same two backends,
with :class:`PlantInput` and :class:`PlantOutput`; a divergence is its ``Status.DIVERGED``.
"""

from __future__ import annotations

from enum import IntFlag

import numpy as np

from comanip import _copy_slots

__all__ = [
    "EVENT_DTYPE",
    "MAX_EVENTS",
    "CycleInput",
    "CycleOutput",
    "FeedforwardOutput",
    "JointReference",
    "PlantInput",
    "PlantOutput",
    "Status",
    "TaskInput",
    "TaskReference",
]


class Status(IntFlag):
    """What happened during one period (a union of flags; ``OK`` is 0 and falsy)."""

    OK = 0
    #: The trajectory generator refused the force (non-finite, out of range or stale) and stops smoothly.
    FAULT = 1
    #: The measured state or force was not finite: feedback and compensation dropped (τ = U_d).
    MEASUREMENT_INVALID = 2
    #: Some motor torque was clipped to its effort limit.
    SATURATED = 4
    #: The IK is near a singularity (damped least squares active) or the target is out of reach.
    IK_SINGULAR = 8
    #: The active reference is outside the gain schedule's grid (gains clamped to its border).
    SCHEDULE_CLAMPED = 16
    #: The workspace guard withheld the force (the reference would leave the usable range).
    WORKSPACE_LIMITED = 32
    #: The plant's state left the region where the simulation means anything (not finite, too fast, runaway).
    DIVERGED = 64


#: Most events one period can produce (a crossing, a phase change at the end of a transient, a fault, ...).
MAX_EVENTS = 8

#: One event of the trajectory generator, as a fixed-size record (the layout of ``comanip/native/cycle.hpp``'s
#: ``Event``, 104 bytes). ``kind``, ``phase``/``previous`` (after/before), ``state`` and ``fault`` hold the values of
#: :class:`comanip.otg.EventKind`, :class:`~comanip.otg.Phase`, :class:`~comanip.otg.MotionState` and
#: :class:`~comanip.otg.Fault`; ``position``, ``velocity``, ``acceleration`` use their first entry only in 1-D.
EVENT_DTYPE = np.dtype([
    ("t", np.float64),
    ("kind", np.int32),
    ("phase", np.int32),
    ("previous", np.int32),
    ("state", np.int32),
    ("sense", np.int32),
    ("fault", np.int32),
    ("speed", np.float64),
    ("speed_rate", np.float64),
    ("force", np.float64),
    ("position", np.float64, (2,)),
    ("velocity", np.float64, (2,)),
    ("acceleration", np.float64, (2,)),
])


class _Record:
    """Equality and repr from the slots (numpy arrays compared element by element)."""

    __slots__: tuple[str, ...] = ()

    def __repr__(self) -> str:
        body = ", ".join(f"{k}={getattr(self, k)!r}" for k in self.__slots__)
        return f"{type(self).__name__}({body})"

    def copy(self):
        """An independent copy (an ``update`` overwrites its output every period), nested records included."""
        return _copy_slots(self)


class TaskInput(_Record):
    """Input of a trajectory generator (1-D or 2-D: ``dim``).

    Attributes:
        t: time of the period [s] (non-decreasing).
        force: the operator's force [N] (dim,): in 1-D its signed projection on the arc's tangent, in 2-D its
            in-plane components.
        fresh: the force is a new sample (``False``: hold the last one; stale after ``stale_timeout``).
    """

    __slots__ = ("force", "fresh", "t")

    def __init__(self, dim: int) -> None:
        self.t = 0.0
        self.force = np.zeros(dim)
        self.fresh = True


class TaskReference(_Record):
    """Output of a trajectory generator and input of an IK: the interaction point's reference.

    Attributes:
        position, velocity, acceleration: (dim,) [m, m/s, m/s²]: the arc length ``s`` and its derivatives in
            1-D, ``(x, y)`` in the motion plane in 2-D.
        speed: the speed V_p ≥ 0 of the profile [m/s].
        phase, state, fault: codes of :class:`~comanip.otg.Phase`, :class:`~comanip.otg.MotionState`,
            :class:`~comanip.otg.Fault`.
        events: (MAX_EVENTS,) records of :data:`EVENT_DTYPE`; ``n_events`` of them are this period's.
    """

    __slots__ = ("acceleration", "events", "fault", "n_events", "phase", "position", "speed", "state", "velocity")

    def __init__(self, dim: int) -> None:
        self.position = np.zeros(dim)
        self.velocity = np.zeros(dim)
        self.acceleration = np.zeros(dim)
        self.speed = 0.0
        self.phase = 0
        self.state = 0
        self.fault = 0
        self.events = np.zeros(MAX_EVENTS, dtype=EVENT_DTYPE)
        self.n_events = 0


class JointReference(_Record):
    """Output of an IK and input of the feedforward: the active joints' reference (n_active,) [rad, rad/s, rad/s²]."""

    __slots__ = ("a", "q", "v")

    def __init__(self, n_active: int) -> None:
        self.q = np.zeros(n_active)
        self.v = np.zeros(n_active)
        self.a = np.zeros(n_active)


class FeedforwardOutput(_Record):
    """Output of the feedforward: the full reference at this sample and the torque ``U_d`` to hold.

    Attributes:
        q_ref, v_ref: reference angles [rad] and velocities [rad/s] (n,), model order.
        u: feedforward torques ``U_d`` [N·m] (n_active,) to hold over the coming period.
    """

    __slots__ = ("q_ref", "u", "v_ref")

    def __init__(self, n: int) -> None:
        self.q_ref = np.zeros(n)
        self.v_ref = np.zeros(n)
        self.u = np.zeros(n - 1)


class CycleInput(_Record):
    """Input of one controller period.

    Attributes:
        t: time [s] (non-decreasing, one period ``dt`` apart).
        q, v: measured joint angles [rad] and velocities [rad/s] (n,), model order.
        force: measured operator force at the handle [N], in-plane components (2,) in the plane's basis.
        fresh: the force is a new sample (``False``: the generator holds the last one; the operator torque is
            still compensated with ``force``).
    """

    __slots__ = ("force", "fresh", "q", "t", "v")

    def __init__(self, n: int) -> None:
        self.t = 0.0
        self.q = np.zeros(n)
        self.v = np.zeros(n)
        self.force = np.zeros(2)
        self.fresh = True


class CycleOutput(_Record):
    """Output of one controller period (arrays written in place every period).

    Attributes:
        t: time of the period [s].
        tau: motor torques of the active joints [N·m] (n_active,), after compensation and saturation.
        u: the control law ``U = U_d + K (x − x_d)`` [N·m] (n_active,), before compensation and saturation.
        u_ff: feedforward ``U_d`` [N·m]; u_fb: feedback ``K (x − x_d)`` [N·m] (n_active,).
        operator_torque: the operator's joint torque ``(Jᵀ F)_active`` at the measured configuration [N·m].
        q_ref, v_ref: the full joint reference [rad, rad/s] (n,), model order.
        error, v_error: ``q − q_ref`` (wrapped to (−π, π]) and ``q̇ − q̇_ref`` (n,), model order.
        task: the trajectory generator's output (:class:`TaskReference`, 1-D with one active joint, else 2-D),
            with this period's events.
        status: the :class:`Status` that ``update`` returned.
    """

    __slots__ = ("error", "operator_torque", "q_ref", "status", "t", "task", "tau", "u", "u_fb", "u_ff",
                 "v_error", "v_ref")

    def __init__(self, n: int, n_active: int, dim: int) -> None:
        self.t = 0.0
        self.tau = np.zeros(n_active)
        self.u = np.zeros(n_active)
        self.u_ff = np.zeros(n_active)
        self.u_fb = np.zeros(n_active)
        self.operator_torque = np.zeros(n_active)
        self.q_ref = np.zeros(n)
        self.v_ref = np.zeros(n)
        self.error = np.zeros(n)
        self.v_error = np.zeros(n)
        self.task = TaskReference(dim)
        self.status = Status.OK


class PlantInput(_Record):
    """Input of one plant period (:class:`comanip.sim.plant.PlantModel`).

    Attributes:
        torque: the active joints' torques [N·m] (n_active,), held over the period (clipped to the effort limits).
        force: the operator's force at the handle [N], in-plane components (2,), held in the handle frame.
    """

    __slots__ = ("force", "torque")

    def __init__(self, n_active: int) -> None:
        self.torque = np.zeros(n_active)
        self.force = np.zeros(2)


class PlantOutput(_Record):
    """Output of one plant period: the state at its end and the handle's kinematics there.

    Attributes:
        q, v: joint angles [rad] and velocities [rad/s] (n,), model order.
        handle_position, handle_velocity: the handle's in-plane position [m] and velocity [m/s] (2,).
        handle_jacobian: its in-plane Jacobian (2 × n).
        snapshot: ``(q, v, handle_position, handle_velocity)`` in one array (2n + 4,): a row of the recording.
        applied_torque: the torques applied over the period [N·m] (n_active,), after saturation.
        applied_force: the force applied over the period [N] (2,).
        saturated: a torque was clipped this period.
    """

    __slots__ = ("applied_force", "applied_torque", "handle_jacobian", "handle_position", "handle_velocity", "q",
                 "saturated", "snapshot", "v")

    def __init__(self, n: int, n_active: int) -> None:
        self.snapshot = np.zeros(2 * n + 4)
        self.q, self.v = self.snapshot[:n], self.snapshot[n : 2 * n]
        self.handle_position, self.handle_velocity = self.snapshot[2 * n : 2 * n + 2], self.snapshot[2 * n + 2 :]
        self.handle_jacobian = np.zeros((2, n))
        self.applied_torque = np.zeros(n_active)
        self.applied_force = np.zeros(2)
        self.saturated = False
