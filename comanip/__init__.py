"""comanip: human-robot co-manipulation of heavy, swinging loads.

An event-controlled online trajectory generator turns the operator's force into
a smooth, bounded reference for the interaction point; an inverse-dynamics
feedforward and a scheduled LQR make a planar arm with one passive (load) joint
track it. Dynamics come from Pinocchio.
"""

from __future__ import annotations

__version__ = "0.1.0"

from comanip.exceptions import ComanipError

__all__ = ["ComanipError", "__version__"]
