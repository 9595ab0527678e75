"""The small value types of an arm's model: vectors checked at the API, the motion plane, a hanging
equilibrium, and a joint's usable range."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from comanip.exceptions import InvalidParameter

__all__ = [
    "DEFAULT_RANGE",
    "MAX_RANGE_WIDTH",
    "Equilibrium",
    "Plane",
    "as_vector",
    "freeze_arrays",
    "positive_number",
    "readonly",
    "usable_range",
]

DEFAULT_RANGE = (-math.pi, math.pi)  # [rad] a joint's range where its URDF limits give none
MAX_RANGE_WIDTH = 4.0 * math.pi  # [rad] wider limits bound nothing usable (a continuous joint is written ±1e10)


def readonly(a: ArrayLike, dtype: type | None = float) -> np.ndarray:
    """A read-only copy of ``a``, as float64 (``dtype=None``: of its own dtype, e.g. complex poles)."""
    a = np.array(a, dtype=dtype, copy=True)
    a.setflags(write=False)
    return a


def freeze_arrays(result: object, *names: str) -> None:
    """Make the array fields ``names`` of a frozen dataclass read-only copies of their own dtype (``None`` stays
    ``None``): called from its ``__post_init__``, so that a result cannot be changed once it is made."""
    for name in names:
        value = getattr(result, name)
        if value is not None:
            object.__setattr__(result, name, readonly(value, dtype=None))


def positive_number(name: str, value: object, expected: str = "a finite number > 0") -> float:
    """``value`` as a float, when it is a finite number > 0 (a period, a gain, a tolerance).

    Raises:
        InvalidParameter: otherwise, naming ``name`` and saying what to pass (``expected``).
    """
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
        raise InvalidParameter(name, value, expected)
    return float(value)


def as_vector(x: ArrayLike, n: int, name: str, what: str) -> np.ndarray:
    """``x`` as a float64 vector of ``n`` numbers: a list, a tuple or an array (no copy when it already is one);
    with ``n == 1`` a plain number too.

    Raises:
        InvalidParameter: ``x`` is not ``n`` numbers; the message names the argument ``name`` and says what
            to pass (``what``: the quantity and its unit, e.g. "joint angles [rad], one per joint [...]").
    """
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is not None and a.ndim == 0 and n == 1:
        a = a.reshape(1)
    if a is None or a.shape != (n,):
        got = "" if a is None else f"; got shape {a.shape}"
        raise InvalidParameter(name, x, f"needs {n} value{'s' if n != 1 else ''}: {what} (a list, tuple or "
                               f"numpy array{got})")
    return a


@dataclass(frozen=True)
class Plane:
    """The motion plane: ``origin`` [m], in-plane orthonormal basis ``e1, e2`` and ``normal = e1 × e2``.

    ``e2`` points up (against gravity) when there is gravity; ``e1 = e2 × normal``.
    A world point ``p`` has in-plane coordinates ``(e1·(p − origin), e2·(p − origin))``.
    """

    origin: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    normal: np.ndarray
    basis: np.ndarray = field(repr=False)  # 3 × 2, columns e1, e2

    def to_plane(self, p: np.ndarray) -> np.ndarray:
        """In-plane coordinates [m] of the world point ``p`` (3,)."""
        return self.basis.T @ (as_vector(p, 3, "p", "a world point [m]") - self.origin)

    def vector_to_plane(self, v: np.ndarray) -> np.ndarray:
        """In-plane components of the world vector ``v`` (3,)."""
        return self.basis.T @ as_vector(v, 3, "v", "a world vector")

    def vector_to_world(self, v2: Sequence[float]) -> np.ndarray:
        """World vector (3,) of the in-plane vector ``v2`` (2,)."""
        return self.basis @ as_vector(v2, 2, "v2", "an in-plane vector (components along e1, e2)")


@dataclass(frozen=True)
class Equilibrium:
    """A static equilibrium with the load hanging still.

    Attributes:
        q: full configuration [rad].
        active_torque: torque [N·m] the active joints must supply to hold it (``g`` of the active rows).
        stiffness: ``∂²V/∂q_p²`` [N·m/rad] of the potential in the passive joint; > 0 means stable.
        stable: the passive joint sits at a minimum of the potential (a "potential well").
        passive_index: index of the passive joint in ``q``.
    """

    q: np.ndarray
    active_torque: np.ndarray
    stiffness: float
    stable: bool
    passive_index: int

    @property
    def q_passive(self) -> float:
        return float(self.q[self.passive_index])


def usable_range(lower: float, upper: float) -> tuple[float, float, bool]:
    """A joint's usable range ``(lower, upper, from_urdf)`` [rad] from its URDF limits: the rule every part of
    comanip applies (gain schedule, default start, workspace guard, ``comanip check``).

    The limits when they bound the joint — finite, ``upper > lower`` and at most :data:`MAX_RANGE_WIDTH` apart —
    with ``from_urdf`` True; else (zero or missing limits, a continuous joint) :data:`DEFAULT_RANGE` with
    ``from_urdf`` False: then the joint is unlimited, and (−π, π) is where the parts that need a finite range
    (the schedule's grid) place it.
    """
    lo, hi = float(lower), float(upper)
    if math.isfinite(lo) and math.isfinite(hi) and 0.0 < hi - lo <= MAX_RANGE_WIDTH:
        return lo, hi, True
    return DEFAULT_RANGE[0], DEFAULT_RANGE[1], False
