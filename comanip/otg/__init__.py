"""Event-controlled online trajectory generator (OTG) of the paper, Sections 3.3 and 4.3.

The operator's force is compared with thresholds (one per sense, with hysteresis); its rising
and falling crossings switch an automaton between motion (RISE → CRUISE) and immobility
(FALL → STOP); the speed follows the paper's quintic, continued from the current speed *and*
acceleration at every event (:mod:`comanip.otg.profile`); the direction follows the force.
:class:`OTG1D` works on the arc of the handle, :class:`OTG2D` in the plane; both follow the
per-cycle contract of :mod:`comanip.cycle` (:mod:`comanip.otg.base`).

>>> from comanip.cycle import TaskInput, TaskReference
>>> from comanip.otg import OTG1D, OTGParams, events_of
>>> model = OTG1D(OTGParams(v0=0.2, eps_r=0.6, eps_f=0.3, dt=1e-3))
>>> data, inp, out = model.create_data(), TaskInput(1), TaskReference(1)
>>> inp.t, inp.force[0] = 0.0, 6.0      # 6 N > f_th+ = 4.475 N: a rising crossing
>>> model.update(data, inp, out)
<Status.OK: 0>
>>> out.phase.name, [e.kind.name for e in events_of(out)]
('RISE', ['RISING', 'PHASE'])
"""

# ruff: noqa: F401 (the names imported here are re-exported: __all__ takes them from the submodules' __all__)
from __future__ import annotations

from comanip import _lazy_attributes
from comanip.otg import events, params, profile
from comanip.otg.events import ALLOWED_TRANSITIONS, EventKind, Fault, MotionState, OTGEvent, Phase
from comanip.otg.params import ISO_HAND_GUIDING_SPEED, OTGParams, Thresholds
from comanip.otg.profile import (
    ProfileBounds,
    ProgressProfile,
    Segment,
    SpeedProfile,
    profile_bounds,
    quintic_speed,
    smoothstep,
    smoothstep_integral,
)

# The generators load on first use: they import the per-cycle contract (comanip.cycle), hence the
# comanip.control package, whose controller imports this one; the parameters and the profile stay light.
_LAZY = {
    "OTGData": "comanip.otg.base",
    "OTGModel": "comanip.otg.base",
    "events_of": "comanip.otg.base",
    "OTG1D": "comanip.otg.otg1d",
    "OTG1DData": "comanip.otg.otg1d",
    "tangential_force": "comanip.otg.otg1d",
    "OTG2D": "comanip.otg.otg2d",
    "OTG2DData": "comanip.otg.otg2d",
}

# the public names: those of the submodules (each listed once, in its own __all__) and the generators'
__all__ = [*events.__all__, *params.__all__, *profile.__all__, *sorted(_LAZY)]


__getattr__, __dir__ = _lazy_attributes(__name__, _LAZY, globals())
