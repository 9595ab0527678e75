"""The operator's force, as the person in front of the viewer pushes it: the newest valid sample from any client.

Messages (JSON, from a viewer's publish or Teleop panel, or from :meth:`OperatorInput.push` in Python):

- ``{"x": FX, "y": FY}``: a force [N] in the plane's basis (e1, e2);
- ``geometry_msgs/Twist`` (``{"linear": {"x": LX, "y": LY, ...}, "angular": {...}}``, the Teleop panel's
  message): the force ``teleop_gain · (LX, LY)`` [N] (the panel's buttons send ±1 by default, so one press
  pushes with ``teleop_gain`` newtons).

The newest valid sample is the sensor's reading; once none arrived for ``timeout`` seconds (100 ms by default),
or its client went away, the reading is zero (the generator then stops smoothly). A message that is not JSON, not
one of the two shapes, has a number that is not finite, a force above ``force_max`` or more than
:data:`MAX_MESSAGE_BYTES` bytes is dropped and counted (:attr:`OperatorInput.dropped`); it never changes the
reading.

Thread safety: messages arrive on the server's threads, the loop reads on its own. The sample is one tuple
replaced whole (a reference assignment, atomic under the GIL), so the loop's read takes no lock and allocates
nothing. The compiled loop (:mod:`comanip.live.native`) reads its force from a mailbox of its own instead:
:attr:`OperatorInput.forward` gets each accepted sample (``set_force(fx, fy)``), ``clear()`` when its client
leaves and ``close()`` when the operator lets go; parsing and validation stay here.
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np

from comanip.exceptions import InvalidParameter

__all__ = ["DEFAULT_TELEOP_GAIN", "FORCE_TIMEOUT", "MAX_MESSAGE_BYTES", "OperatorInput", "parse_force"]

FORCE_TIMEOUT = 0.1  # [s] with no valid sample for this long, the force is zero
DEFAULT_TELEOP_GAIN = 10.0  # [N] per unit of the Twist's linear x / y
MAX_MESSAGE_BYTES = 4096  # a force message is a few dozen bytes: anything much longer is refused unread


def _number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError("not a number")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError("not finite")
    return x


def parse_force(data: bytes | str, teleop_gain: float = DEFAULT_TELEOP_GAIN) -> tuple[float, float]:
    """The force [N] (in-plane) that one message asks for (see the module documentation).

    Raises:
        ValueError: the message is not JSON, not one of the two shapes, or has a non-finite number.
    """
    if len(data) > MAX_MESSAGE_BYTES:
        raise ValueError(f"longer than {MAX_MESSAGE_BYTES} bytes")
    try:
        msg = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
        raise ValueError(f"not JSON: {e}") from None
    if not isinstance(msg, dict):
        raise ValueError("not a JSON object")
    if "linear" in msg:
        lin = msg["linear"]
        if not isinstance(lin, dict):
            raise ValueError("Twist 'linear' is not an object")
        return teleop_gain * _number(lin.get("x", 0.0)), teleop_gain * _number(lin.get("y", 0.0))
    if "x" not in msg or "y" not in msg:
        raise ValueError("neither {\"x\": N, \"y\": N} nor a geometry_msgs/Twist")
    return _number(msg["x"]), _number(msg["y"])


class OperatorInput:
    """The newest valid force sample, zero once it is older than ``timeout``.

    Args:
        force_max: largest accepted force magnitude [N] (the controller's ``force_max``: a larger one would be a
            sensor fault); teleop_gain: [N] per unit of a Twist's linear x / y; timeout: [s].
        clock: the wall clock [s] (monotonic).

    Attributes:
        accepted: valid samples taken; dropped: messages refused, by reason (``Counter``).
        forward: where each accepted sample is forwarded too (``set_force``, ``clear``, ``close``: the native
            loop's force mailbox), or None.
    """

    def __init__(self, *, force_max: float = 150.0, teleop_gain: float = DEFAULT_TELEOP_GAIN,
                 timeout: float = FORCE_TIMEOUT, clock: Callable[[], float] = time.monotonic) -> None:
        for name, value in (("force_max", force_max), ("teleop_gain", teleop_gain), ("timeout", timeout)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise InvalidParameter(name, value, "a finite number > 0")
        self.force_max, self.teleop_gain, self.timeout = float(force_max), float(teleop_gain), float(timeout)
        self._clock = clock
        self._sample: tuple[float, float, float, object] = (0.0, 0.0, -math.inf, None)  # fx, fy, when, source
        self.accepted = 0
        self.dropped: Counter[str] = Counter()
        self._closed = False
        self.forward: Any = None

    @property
    def dropped_total(self) -> int:
        return sum(self.dropped.values())

    def push(self, fx: float, fy: float, source: object = None) -> bool:
        """Take a force [N] (in-plane) as the newest sample; False (and counted) if it is not a finite force of
        at most ``force_max``. ``source`` tags it (a client) for :meth:`release`."""
        try:
            x, y = _number(fx), _number(fy)
        except ValueError:
            self.dropped["non-finite"] += 1
            return False
        if math.hypot(x, y) > self.force_max:
            self.dropped["above force_max"] += 1
            return False
        if self._closed:
            self.dropped["closed"] += 1
            return False
        self._sample = (x, y, self._clock(), source)
        self.accepted += 1
        if self.forward is not None:
            self.forward.set_force(x, y)
        return True

    def receive(self, data: bytes | str, source: object = None) -> bool:
        """Take one message (see the module documentation); False (and counted) if it is dropped."""
        if len(data) > MAX_MESSAGE_BYTES:
            self.dropped["oversized"] += 1
            return False
        try:
            fx, fy = parse_force(data, self.teleop_gain)
        except ValueError:
            self.dropped["malformed"] += 1
            return False
        return self.push(fx, fy, source)

    def release(self, source: object = None) -> None:
        """The sample's source went away (a client disconnected): the force is zero from now on, if the newest
        sample was its."""
        if self._sample[3] == source:
            self._sample = (0.0, 0.0, -math.inf, None)
            if self.forward is not None:
                self.forward.clear()

    def close(self) -> None:
        """Let go: the reading is zero from now on and every later sample is refused (counted as ``closed``)."""
        self._closed = True
        self._sample = (0.0, 0.0, -math.inf, None)
        if self.forward is not None:
            self.forward.close()

    def current(self, out: np.ndarray) -> bool:
        """Write the reading [N] into ``out`` (2,): the newest sample, or zero once it is older than
        ``timeout``; True while a sample is current."""
        fx, fy, when, _ = self._sample
        if self._clock() - when > self.timeout:
            out[0] = out[1] = 0.0
            return False
        out[0], out[1] = fx, fy
        return True
