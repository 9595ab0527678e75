"""Models of the human operator: open-loop force profiles and a closed-loop virtual operator.

An operator is called once per control period with the time and what it sees of the handle, and returns the
force [N] it applies there, as in-plane components in the basis of the arm's plane::

    fx, fy = operator.force(t, position, velocity, tangent)

``position`` [m] and ``velocity`` [m/s] are the handle's, ``tangent`` the unit vector along which the handle
moves when the first active joint turns positively (the paper's V_θ for a one-joint arm).

Open-loop profiles give a signed magnitude ``f(t)`` applied along a direction: ``"tangent"`` (the paper's
case: the operator pushes across the arm, C_h = L‖F_h‖), a fixed in-plane unit vector, or a direction turning
at a constant rate.
"""

from __future__ import annotations

import bisect
import csv
import itertools
import math
from array import array
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import BinaryIO

import numpy as np

from comanip.exceptions import InvalidParameter
from comanip.scenario import KEY_RANGES, ScenarioError
from comanip.scenario.schema import OperatorSection

Vec2 = Sequence[float] | np.ndarray  # an in-plane vector: a pair of floats or a (2,) array

__all__ = [
    "MAX_CSV_SAMPLES",
    "CSVForce",
    "Direction",
    "Operator",
    "PiecewiseLinearForce",
    "RampForce",
    "SineForce",
    "StepForce",
    "VirtualOperator",
]


_DEFAULT = OperatorSection  # the scenario's [operator] defaults: one default per value


def _in_range(name: str, value: object) -> None:
    """Refuse a value outside its scenario key's range (the range says what it expects)."""
    if value not in KEY_RANGES[name]:
        raise InvalidParameter(name, value, KEY_RANGES[name].expected())


def _finite(name: str, value: float, *, positive: bool = False, nonneg: bool = False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InvalidParameter(name, value, "a number") from None
    if not math.isfinite(x):
        raise InvalidParameter(name, value, "a finite number")
    if positive and not x > 0:
        raise InvalidParameter(name, value, "must be > 0")
    if nonneg and x < 0:
        raise InvalidParameter(name, value, "must be ≥ 0")
    rng = KEY_RANGES.get(name)  # the scenario key's range (comanip.scenario.KEY_RANGES)
    if rng is not None and x not in rng:
        raise InvalidParameter(name, value, rng.expected())
    return x


@dataclass(frozen=True)
class Direction:
    """Where an open-loop force points.

    Attributes:
        kind: ``"tangent"`` (along the handle's tangent, the paper's case), ``"fixed"`` (the in-plane unit
            vector at ``angle``), or ``"rotating"`` (starting at ``angle`` and turning at ``rate``).
        angle: [rad] from the plane's e1 axis towards e2.
        rate: [rad/s] turning rate for ``"rotating"``.
    """

    kind: str = "tangent"
    angle: float = 0.0
    rate: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in ("tangent", "fixed", "rotating"):
            raise InvalidParameter("direction", self.kind, "one of 'tangent', 'fixed', 'rotating'")
        _finite("direction.angle", self.angle)
        _finite("direction.rate", self.rate)

    def unit(self, t: float, tangent: Vec2) -> tuple[float, float]:
        if self.kind == "tangent":
            return float(tangent[0]), float(tangent[1])
        a = self.angle + (self.rate * t if self.kind == "rotating" else 0.0)
        return math.cos(a), math.sin(a)


class Operator:
    """Base class: ``force(t, position, velocity, tangent) -> (fx, fy)`` [N]; ``reset()`` before a run."""

    def force(self, t: float, position: Vec2, velocity: Vec2, tangent: Vec2) -> tuple[float, float]:
        raise NotImplementedError

    def reset(self) -> None:
        """Forget any state (called before each run)."""


@dataclass
class _Profile(Operator):
    direction: Direction = field(default_factory=Direction)

    def __post_init__(self) -> None:
        # each number of the profile within its scenario key's range: operator.<name> in KEY_RANGES
        for f in fields(self):
            if f.name != "direction":
                _in_range(f"operator.{f.name}", getattr(self, f.name))

    def magnitude(self, t: float) -> float:
        raise NotImplementedError

    def force(self, t, position, velocity, tangent):  # type: ignore[no-untyped-def]
        f = self.magnitude(t)
        if self.direction.kind == "tangent":  # the paper's case, per cycle: no call for the direction
            return f * tangent[0], f * tangent[1]
        ux, uy = self.direction.unit(t, tangent)
        return f * ux, f * uy


@dataclass
class SineForce(_Profile):
    """f(t) = offset + amplitude · sin(2π t / period + phase) [N] (the paper's Figure 7)."""

    amplitude: float = _DEFAULT.amplitude
    period: float = _DEFAULT.period
    phase: float = _DEFAULT.phase
    offset: float = _DEFAULT.offset

    def magnitude(self, t: float) -> float:
        return self.offset + self.amplitude * math.sin(2.0 * math.pi * t / self.period + self.phase)


@dataclass
class StepForce(_Profile):
    """``level`` [N] between ``t_on`` and ``t_off`` [s], 0 elsewhere."""

    level: float = _DEFAULT.level
    t_on: float = _DEFAULT.t_on
    t_off: float = _DEFAULT.t_off

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.t_off > self.t_on:
            raise InvalidParameter("operator.t_off", self.t_off, f"must be after t_on = {self.t_on} s")

    def magnitude(self, t: float) -> float:
        return self.level if self.t_on <= t < self.t_off else 0.0


@dataclass
class RampForce(_Profile):
    """From 0 at ``t_start`` to ``level`` at ``t_start + rise`` [s], held until ``t_end``, then 0."""

    level: float = _DEFAULT.level
    t_start: float = _DEFAULT.t_start
    rise: float = _DEFAULT.rise
    t_end: float = _DEFAULT.t_end

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.t_end >= self.t_start + self.rise:
            raise InvalidParameter("operator.t_end", self.t_end, "must be at or after t_start + rise")

    def magnitude(self, t: float) -> float:
        if t < self.t_start or t >= self.t_end:
            return 0.0
        return self.level * min(1.0, (t - self.t_start) / self.rise)


@dataclass
class PiecewiseLinearForce(_Profile):
    """Linear interpolation of a table of times [s] and signed magnitudes [N]; held at both ends."""

    times: Sequence[float] = (0.0, 1.0)
    values: Sequence[float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        self.times = [_finite("operator.times", t) for t in self.times]
        self.values = [_finite("operator.values", v) for v in self.values]
        if len(self.times) != len(self.values) or len(self.times) < 1:
            raise InvalidParameter(
                "operator.values", len(self.values), f"one value per time ({len(self.times)} times given)"
            )
        if any(b <= a for a, b in zip(self.times, self.times[1:])):
            raise InvalidParameter("operator.times", self.times, "strictly increasing times")

    def magnitude(self, t: float) -> float:
        ts, vs = self.times, self.values
        if t <= ts[0]:
            return vs[0]
        if t >= ts[-1]:
            return vs[-1]
        i = bisect.bisect_right(ts, t) - 1
        w = (t - ts[i]) / (ts[i + 1] - ts[i])
        return vs[i] + w * (vs[i + 1] - vs[i])


#: Most samples a CSV recording may hold (a day at 100 Hz, 2.8 h at 1 kHz; 240 MB as the arrays kept).
MAX_CSV_SAMPLES = 10_000_000
_MAX_CSV_LINE = 1 << 20  # [bytes]: a line of a force recording is a few dozen


class CSVForce(Operator):
    """A recorded force: a CSV file with a header and columns ``time`` [s] and either ``fx, fy`` [N]
    (in-plane components) or ``f`` [N] (a signed magnitude along ``direction``). Linear interpolation,
    zero before the first and after the last sample.

    The file is UTF-8 (a byte-order mark, as spreadsheet programs write, is accepted); a header naming a column
    twice, a row whose field count differs from the header's, a field that is not a finite number, a line over
    1 MiB, more than :data:`MAX_CSV_SAMPLES` samples or times not strictly increasing are refused with one
    :class:`~comanip.scenario.ScenarioError` naming ``key``, the file, the line and the fix (``source``: the
    scenario file the path came from, if any).
    """

    def __init__(self, path: str | Path, direction: Direction | None = None, *, key: str = "operator.path",
                 source: str = "") -> None:
        self.path = Path(path)
        self.direction = direction or Direction()
        where = str(path)

        def refuse(expected: str) -> ScenarioError:
            return ScenarioError(key, where, expected, source)

        if not self.path.is_file():
            raise refuse("an existing CSV file (time, fx, fy) or (time, f)")
        times, first, second = array("d"), array("d"), array("d")
        line = 0
        try:
            with self.path.open("rb") as fh:
                reader = csv.reader(_text_lines(fh))
                header = next(reader, None)
                cols = [c.strip() for c in header or []]
                seen: dict[str, int] = {}
                for i, c in enumerate(cols):
                    if c and c in seen:
                        raise refuse(f"a header that names each column once; {c!r} is column {seen[c] + 1} and "
                                     f"column {i + 1}: rename or remove one")
                    seen[c] = i
                if "time" not in seen or not ({"fx", "fy"} <= set(seen) or "f" in seen):
                    raise refuse(f"a header with 'time' and 'fx','fy' (or 'f'); found {cols}")
                self.planar = {"fx", "fy"} <= set(seen)
                names = ["time", "fx", "fy"] if self.planar else ["time", "f"]
                index = [seen[n] for n in names]
                for row in reader:
                    line = reader.line_num
                    if not row:  # a blank line
                        continue
                    if len(row) != len(cols):
                        raise refuse(f"line {line}: {len(row)} fields where the header has {len(cols)}")
                    vals = []
                    for n, j in zip(names, index):
                        try:
                            x = float(row[j])
                        except ValueError:
                            raise refuse(f"line {line}, column {n!r}: {row[j][:40]!r} is not a number") from None
                        if not math.isfinite(x):
                            raise refuse(f"line {line}, column {n!r}: {row[j]!r} is not a finite number")
                        vals.append(x)
                    if times and not vals[0] > times[-1]:
                        raise refuse(f"line {line}: time {vals[0]:g} s is not after the previous sample's "
                                     f"{times[-1]:g} s (times must increase strictly)")
                    if len(times) >= MAX_CSV_SAMPLES:
                        raise refuse(f"at most {MAX_CSV_SAMPLES} samples (split the recording into several runs)")
                    times.append(vals[0])
                    first.append(vals[1])
                    if self.planar:
                        second.append(vals[2])
        except _NotText as e:
            raise refuse(str(e)) from None
        except csv.Error as e:
            raise refuse(f"a CSV file of numbers; line {line + 1}: {e}: check that the file is a force "
                         "recording") from None
        except OSError as e:
            raise refuse(f"a readable file: {e.strerror or e}") from e
        if len(times) < 2:
            raise refuse("at least two samples")
        self.times = times
        self.samples = (first, second) if self.planar else (first,)

    def force(self, t, position, velocity, tangent):  # type: ignore[no-untyped-def]
        ts = self.times
        if t < ts[0] or t > ts[-1]:
            return 0.0, 0.0
        i = min(bisect.bisect_right(ts, t) - 1, len(ts) - 2)
        w = (t - ts[i]) / (ts[i + 1] - ts[i])
        vals = [c[i] + w * (c[i + 1] - c[i]) for c in self.samples]
        if self.planar:
            return vals[0], vals[1]
        ux, uy = self.direction.unit(t, tangent)
        return vals[0] * ux, vals[0] * uy


class _NotText(Exception):
    """A line of a CSV file that is not UTF-8, or too long to be a line of a force recording."""


def _text_lines(fh: BinaryIO) -> Iterator[str]:
    """The lines of a binary file as text: UTF-8 (a leading byte-order mark dropped), none longer than
    ``_MAX_CSV_LINE`` bytes (a file of one endless line is not read whole)."""
    for number in itertools.count(1):
        raw = fh.readline(_MAX_CSV_LINE + 1)
        if not raw:
            return
        if len(raw) > _MAX_CSV_LINE:
            raise _NotText(f"a CSV file of short lines; line {number} is over {_MAX_CSV_LINE} bytes: check that the "
                           "file is a force recording")
        try:
            yield raw.decode("utf-8-sig" if number == 1 else "utf-8")
        except UnicodeDecodeError as e:
            raise _NotText(f"UTF-8 text; byte 0x{raw[e.start]:02x} of line {number} (column {e.start + 1}) is not "
                           "UTF-8: save the file as UTF-8 (or plain ASCII)") from None


class VirtualOperator(Operator):
    """A person who pushes the handle towards a goal, watching it (the visual loop of the paper's Figure 1).

    F = sat_{f_max}( K (goal − x(t − delay)) − B ẋ(t − delay) ), applied from ``t_start``. The operator lets go
    (F = 0) once the handle is within ``release_distance`` of the goal and slower than ``release_speed``, and
    takes hold again only if it drifts beyond ``regrab_distance``.

    Args:
        goal: the handle's goal position [m], in-plane coordinates.
        stiffness: K [N/m]; damping: B [N·s/m]; f_max: force saturation [N]; delay: reaction delay [s].
        dt: the control period [s] (the delay is a whole number of periods).
    """

    def __init__(
        self,
        goal: Sequence[float],
        *,
        stiffness: float = 100.0,
        damping: float = 20.0,
        f_max: float = 15.0,
        delay: float = 0.2,
        release_distance: float = 0.05,
        release_speed: float = 0.01,
        regrab_distance: float = 0.15,
        t_start: float = 0.0,
        dt: float = 1e-3,
    ) -> None:
        if len(goal) != 2:
            raise InvalidParameter("operator.goal", list(goal), "two in-plane coordinates [m]")
        self.goal = (_finite("operator.goal", goal[0]), _finite("operator.goal", goal[1]))
        self.stiffness = _finite("operator.stiffness", stiffness, positive=True)
        self.damping = _finite("operator.damping", damping, nonneg=True)
        self.f_max = _finite("operator.f_max", f_max, positive=True)
        self.delay = _finite("operator.delay", delay, nonneg=True)
        self.release_distance = _finite("operator.release_distance", release_distance, positive=True)
        self.release_speed = _finite("operator.release_speed", release_speed, positive=True)
        self.regrab_distance = _finite("operator.regrab_distance", regrab_distance, positive=True)
        if self.regrab_distance <= self.release_distance:
            raise InvalidParameter(
                "operator.regrab_distance", regrab_distance, f"must exceed release_distance = {release_distance}"
            )
        self.t_start = _finite("operator.t_start", t_start, nonneg=True)
        self.dt = _finite("dt", dt, positive=True)
        if self.dt not in KEY_RANGES["run.dt"]:
            raise InvalidParameter("dt", dt, KEY_RANGES["run.dt"].expected())
        self.lag = round(self.delay / self.dt)  # the delay in whole periods
        self.reset()

    def reset(self) -> None:
        self._seen: deque[tuple[float, float, float, float]] = deque(maxlen=self.lag + 1)
        self.holding = True
        self.released_at: float | None = None

    def force(self, t, position, velocity, tangent):  # type: ignore[no-untyped-def]
        self._seen.append((float(position[0]), float(position[1]), float(velocity[0]), float(velocity[1])))
        x, y, vx, vy = self._seen[0]  # what the operator saw `delay` ago
        if t < self.t_start:
            return 0.0, 0.0
        ex, ey = self.goal[0] - x, self.goal[1] - y
        dist = math.hypot(ex, ey)
        if self.holding and dist < self.release_distance and math.hypot(vx, vy) < self.release_speed:
            self.holding = False
            self.released_at = t
        elif not self.holding and dist > self.regrab_distance:
            self.holding = True
        if not self.holding:
            return 0.0, 0.0
        fx = self.stiffness * ex - self.damping * vx
        fy = self.stiffness * ey - self.damping * vy
        norm = math.hypot(fx, fy)
        if norm > self.f_max:
            fx, fy = fx * self.f_max / norm, fy * self.f_max / norm
        return fx, fy
