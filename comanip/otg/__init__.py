"""Event-controlled online trajectory generator (OTG) of the paper, Sections 3.3 and 4.3.

The operator's force is compared with thresholds (one per sense, with hysteresis); its rising
and falling crossings switch an automaton between motion (RISE → CRUISE) and immobility
(FALL → STOP); the speed follows the paper's quintic, continued from the current speed *and*
acceleration at every event (:mod:`comanip.otg.profile`); the direction follows the force.

>>> from comanip.otg import OTGParams, OTG1D
>>> gen = OTG1D(OTGParams(v0=0.2, eps_r=0.6, eps_f=0.3, dt=1e-3))
>>> out = gen.update(0.0, 6.0)          # 6 N > f_th+ = 4.475 N: a rising crossing
>>> out.phase.name, [e.kind.name for e in out.events]
('RISE', ['RISING', 'PHASE'])
"""

from comanip.otg.events import ALLOWED_TRANSITIONS, EventKind, Fault, MotionState, OTGEvent, Phase
from comanip.otg.generator import OTG1D, OTG2D, OTGOutput, OTGOutput2D, tangential_force
from comanip.otg.params import ISO_HAND_GUIDING_SPEED, OTGParams, Thresholds
from comanip.otg.profile import (
    ProfileBounds,
    SpeedProfile,
    profile_bounds,
    quintic_speed,
    smoothstep,
    smoothstep_integral,
)

__all__ = [
    "ALLOWED_TRANSITIONS",
    "ISO_HAND_GUIDING_SPEED",
    "OTG1D",
    "OTG2D",
    "EventKind",
    "Fault",
    "MotionState",
    "OTGEvent",
    "OTGOutput",
    "OTGOutput2D",
    "OTGParams",
    "Phase",
    "ProfileBounds",
    "SpeedProfile",
    "Thresholds",
    "profile_bounds",
    "quintic_speed",
    "smoothstep",
    "smoothstep_integral",
    "tangential_force",
]
