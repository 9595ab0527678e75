"""The force sensor at the handle: bias, seeded noise, first-order low-pass, dropouts, latency, faults."""

from __future__ import annotations

import math
import random
from collections import deque
from dataclasses import dataclass

import numpy as np

from comanip.exceptions import InvalidParameter
from comanip.scenario import KEY_RANGES
from comanip.scenario.schema import SensorSection

__all__ = ["ForceSensor", "SensorFault", "SensorParams"]


@dataclass(frozen=True)
class SensorFault:
    """A fault injected between ``t_start`` and ``t_end`` [s]: ``"nan"`` (the sensor outputs NaN) or
    ``"dropout"`` (no sample arrives: the last one goes stale)."""

    t_start: float
    t_end: float
    kind: str = "nan"

    def __post_init__(self) -> None:
        if self.kind not in ("nan", "dropout"):
            raise InvalidParameter("sensor.faults.kind", self.kind, "one of 'nan', 'dropout'")
        if not (math.isfinite(self.t_start) and self.t_end > self.t_start):
            raise InvalidParameter("sensor.faults", (self.t_start, self.t_end), "t_end must be after t_start")


@dataclass(frozen=True)
class SensorParams:
    """What the sensor does to the true force.

    Attributes:
        noise: standard deviation [N] of white Gaussian noise on each in-plane component.
        bias: constant offset [N] on each in-plane component.
        cutoff: cut-off frequency [Hz] of a first-order low-pass (0: none).
        dropout: probability that a sample is lost (the previous one is then stale).
        latency: delay [s] between the force and its measurement (rounded to whole periods).
        seed: seed of the noise and dropout draws (runs are reproducible).
        faults: injected faults.
    """

    noise: float = SensorSection.noise  # the scenario's [sensor] defaults: one default per value
    bias: tuple[float, float] = (0.0, 0.0)
    cutoff: float = SensorSection.cutoff
    dropout: float = SensorSection.dropout
    latency: float = SensorSection.latency
    seed: int = SensorSection.seed
    faults: tuple[SensorFault, ...] = ()

    def __post_init__(self) -> None:
        for name in ("noise", "cutoff", "latency"):  # the scenario keys' ranges (comanip.scenario.KEY_RANGES)
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InvalidParameter(f"sensor.{name}", v, "a finite number ≥ 0")
            if v not in KEY_RANGES[f"sensor.{name}"]:
                raise InvalidParameter(f"sensor.{name}", v, KEY_RANGES[f"sensor.{name}"].expected())
        if not 0.0 <= self.dropout < 1.0:
            raise InvalidParameter("sensor.dropout", self.dropout, "a probability in [0, 1)")
        if len(self.bias) != 2 or not all(b in KEY_RANGES["sensor.bias"] for b in self.bias):
            raise InvalidParameter("sensor.bias", self.bias, "two finite numbers [N], "
                                   + KEY_RANGES["sensor.bias"].expected())


class ForceSensor:
    """Samples the true in-plane force once per control period.

    ``measure(t, fx, fy)`` returns ``(fx_m, fy_m, fresh)``: the measurement and whether a new sample
    arrived this period (``False`` after a dropout: the values are then the last sample's).
    """

    def __init__(self, params: SensorParams, dt: float) -> None:
        if not dt > 0:
            raise InvalidParameter("dt", dt, "must be > 0")
        if dt not in KEY_RANGES["run.dt"]:
            raise InvalidParameter("dt", dt, KEY_RANGES["run.dt"].expected())
        self.params = params
        self.dt = float(dt)
        #: the latency in whole periods
        self.lag = round(params.latency / self.dt)
        if params.cutoff > 0:
            rc = 1.0 / (2.0 * math.pi * params.cutoff)
            #: the low-pass filter's gain per period (1: no filter)
            self.alpha = self.dt / (rc + self.dt)
        else:
            self.alpha = 1.0
        p = params
        #: the sensor passes the force through (no noise, bias, filter, dropout, latency or fault)
        self.ideal = (p.noise == 0 and tuple(p.bias) == (0.0, 0.0) and self.alpha == 1.0 and p.dropout == 0
                      and self.lag == 0 and not p.faults)
        self.reset()

    def reset(self) -> None:
        self._rng = random.Random(self.params.seed)
        self._queue: deque[tuple[float, float]] = deque(maxlen=self.lag + 1)
        self._filtered: list[float] | None = None
        self._last = (0.0, 0.0)
        # an ideal sensor passes the force through: per-cycle code, so skip the pipeline's bookkeeping
        self.measure = self._pass_through if self.ideal else self._measure  # type: ignore[method-assign]

    def draw(self, normals: np.ndarray, uniforms: np.ndarray) -> None:
        """The random draws of ``len(uniforms)`` coming samples, in the order :meth:`measure` makes them (per
        sample: the noise on x then on y [N], when there is noise; the dropout's uniform, when there are
        dropouts), into ``normals`` (rows of 2) and ``uniforms``: a compiled sensor consumes them in that order."""
        p, rng = self.params, self._rng
        for j in range(len(uniforms)):
            if p.noise > 0:
                normals[j, 0] = rng.gauss(0.0, p.noise)
                normals[j, 1] = rng.gauss(0.0, p.noise)
            if p.dropout > 0:
                uniforms[j] = rng.random()

    @staticmethod
    def _pass_through(t: float, fx: float, fy: float) -> tuple[float, float, bool]:
        return fx, fy, True

    def _fault(self, t: float) -> str | None:
        for f in self.params.faults:
            if f.t_start <= t < f.t_end:
                return f.kind
        return None

    def measure(self, t: float, fx: float, fy: float) -> tuple[float, float, bool]:
        """The measurement at ``t`` of the true force ``(fx, fy)`` [N]: ``(fx_m, fy_m, fresh)``."""
        return self._measure(t, fx, fy)  # replaced per instance in reset()

    def _measure(self, t: float, fx: float, fy: float) -> tuple[float, float, bool]:
        p = self.params
        self._queue.append((fx, fy))
        x, y = self._queue[0]  # latency
        if p.noise > 0:
            x += self._rng.gauss(0.0, p.noise)
            y += self._rng.gauss(0.0, p.noise)
        x += p.bias[0]
        y += p.bias[1]
        if self._filtered is None:
            self._filtered = [x, y]
        else:
            a = self.alpha
            self._filtered[0] += a * (x - self._filtered[0])
            self._filtered[1] += a * (y - self._filtered[1])
        lost = p.dropout > 0 and self._rng.random() < p.dropout
        fault = self._fault(t) if p.faults else None
        if fault == "nan":
            return math.nan, math.nan, True
        if lost or fault == "dropout":
            return self._last[0], self._last[1], False
        self._last = (self._filtered[0], self._filtered[1])
        return self._last[0], self._last[1], True

