"""Discrete vocabulary of the OTG: phases, motion states, event kinds, faults, events.

The automaton of the paper (Figures 2–3) has two motion states and four phases::

    Σ_motion    = {RISE, CRUISE}      entered on a rising crossing  (h_r)
    Σ_immobility = {FALL, STOP}       entered on a falling crossing (h_f)

    nominal cycle:   STOP → RISE → CRUISE → FALL → STOP
    shortcuts:       RISE → FALL   (released during the rise)
                     FALL → RISE   (pushed again during the fall, same sense)

Every other transition (STOP → FALL, CRUISE → RISE, RISE → STOP, FALL → CRUISE, ...)
never happens. A reversal of sense goes FALL → STOP → RISE (possibly within one cycle).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

__all__ = [
    "ALLOWED_TRANSITIONS",
    "EventKind",
    "Fault",
    "MotionState",
    "OTGEvent",
    "Phase",
]


class Phase(IntEnum):
    """Phase of the speed profile (paper Table 1); its value is the code a recording and a log store."""

    STOP = 0
    RISE = 1
    CRUISE = 2
    FALL = 3

    @property
    def state(self) -> MotionState:
        """The motion state this phase belongs to (RISE, CRUISE → MOTION; FALL, STOP → IMMOBILITY)."""
        return MotionState.MOTION if self is Phase.RISE or self is Phase.CRUISE else MotionState.IMMOBILITY


class MotionState(IntEnum):
    """The two states of the automaton of Figure 2; its value is the code a recording and a log store."""

    IMMOBILITY = 0
    MOTION = 1


#: Phase transitions the generator can make: the nominal cycle plus the two shortcuts.
ALLOWED_TRANSITIONS: frozenset[tuple[Phase, Phase]] = frozenset(
    {
        (Phase.STOP, Phase.RISE),
        (Phase.RISE, Phase.CRUISE),
        (Phase.CRUISE, Phase.FALL),
        (Phase.FALL, Phase.STOP),
        (Phase.RISE, Phase.FALL),
        (Phase.FALL, Phase.RISE),
    }
)


class EventKind(IntEnum):
    """What happened at an :class:`OTGEvent`; its value is the code of an event record (``EVENT_DTYPE``)."""

    #: The (filtered) force crossed an on-level outwards: a request to move (the paper's h_r).
    RISING = 0
    #: The (filtered) force crossed an off-level back towards zero: a request to stop (h_f).
    FALLING = 1
    #: 2-D only: the force points more than ``reverse_angle`` away from the motion: stop, then restart.
    REVERSAL = 2
    #: The phase changed (``previous`` → ``phase``), by an event or at the end of a transient.
    PHASE = 3
    #: A fault was raised (see :class:`Fault`); a smooth stop follows.
    FAULT = 4


class Fault(IntEnum):
    """Why the generator refused the force input. ``Fault.NONE`` is falsy, every fault is truthy."""

    NONE = 0
    #: A NaN or infinite force sample.
    NONFINITE = 1
    #: No new sample within ``stale_timeout``.
    STALE = 2
    #: A finite force whose magnitude exceeds ``force_max``.
    OUT_OF_RANGE = 3


@dataclass(frozen=True, slots=True)
class OTGEvent:
    """One event, with the profile's state at the instant it happened.

    Crossings and faults happen at a sample time (the first sample past the level); phase
    changes at the end of a transient happen at their exact analytic time, between samples.

    Attributes:
        t: Time of the event [s].
        kind: What happened.
        phase: Phase right after the event.
        previous: Phase right before the event (equal to ``phase`` for events that did not
            change it).
        speed: Speed of the interaction point V_p ≥ 0 [m/s].
        speed_rate: dV_p/dt [m/s²].
        position: ``(s,)`` in 1-D (arc length [m]) or ``(x, y)`` in 2-D [m].
        velocity: ``(v,)`` (signed) in 1-D or ``(vx, vy)`` in 2-D [m/s].
        acceleration: ``(a,)`` in 1-D or ``(ax, ay)`` in 2-D [m/s²].
        force: The filtered force at the last valid sample: signed projection (1-D) or
            magnitude (2-D) [N].
        sense: 1-D: +1 / −1 sense of the motion the event concerns (0 if none); 2-D: 0.
        fault: The fault of a ``FAULT`` event, ``Fault.NONE`` otherwise.
    """

    t: float
    kind: EventKind
    phase: Phase
    previous: Phase
    speed: float
    speed_rate: float
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    acceleration: tuple[float, ...]
    force: float
    sense: int = 0
    fault: Fault = Fault.NONE

    @property
    def state(self) -> MotionState:
        """Motion state right after the event."""
        return self.phase.state
