"""Sweep files (TOML): a base scenario, the values to vary, and how to draw them.

A sweep is the Cartesian product of its ``[[grid]]`` axes (the first axis varies slowest), times ``samples``
random draws per grid point from its ``[[random]]`` entries::

    name = "load-mass"
    scenario = "paper"              # or a scenario file, relative to this file
    seed = 0                        # seeds every random draw (with the sample index and the key)
    samples = 1                     # random draws per grid point (the Monte-Carlo count)
    run_timeout = 600               # [s] of wall time per run (default: max(60 s, 20 × run.duration); 0: none)

    [set]                           # overrides common to every run
    "run.duration" = 5.0

    [[grid]]
    key = "plant.mass_scale.load"   # values, or linspace / logspace / geomspace = [start, stop, num]
    linspace = [0.5, 2.0, 7]

    [[grid]]                        # several keys that move together, one label per value
    name = "weights"
    keys = ["controller.Q", "controller.R"]
    values = [[[1.0, 1e-11, 1e-8, 1e-1], [1e-9]], [[1e4, 1e-6, 1e-3, 1e-3], [1e-9]]]
    labels = ["Q1R1", "Q2R2"]

    [[random]]
    key = "plant.damping.phi"       # uniform (low, high), normal (mean, std[, low, high]: clipped),
    distribution = "uniform"        # loguniform (low, high), integers (low, high: inclusive),
    low = 0.0                       # choice (values), seed (an integer in [0, 2³¹))
    high = 0.5

    [plot]
    x = "plant.mass_scale.load"     # default: the first numeric grid axis (else the first random key)
    x_scale = 2.0                   # plotted x = value × x_scale (here: the load's mass [kg])
    x_label = "load mass [kg]"
    metrics = ["tracking_rms_rad[theta]", "sway_max_deg"]   # a list metric without [joint]: every joint

**Keys** are the scenario's dotted TOML keys (``controller.v0``), an entry of a table
(``plant.mass_scale.load`` sets ``plant.mass_scale = {load = …}``, keeping the other entries), or an item of
a list (``controller.Q[1]``, ``plant.initial_error[1]``: the list must exist in the base scenario or
``[set]``). Values are TOML values as in a scenario file (angles may be ``"5deg"``). A key that does not
exist is an error of the sweep file, before anything runs; a value the scenario or the controller refuses is
an error of that run only (a row with its error).

**Wall-clock limit.** Each run may use at most ``run_timeout`` seconds of wall time, set-up included
(``comanip sweep --run-timeout`` overrides the file); past it the run is cancelled and recorded with status
``timeout`` and the time it had used (:mod:`comanip.sweep.child`). The default, :func:`default_run_timeout`,
is ``max(60 s, 20 × run.duration)`` of each run's own duration. On the 2-core machine a run's set-up (the
URDF, the gain schedule's LQR designs) takes 0.1 s for the penducobot and ≈ 7 s for the 2-joint crane or the
planar UR5, and its loop 1/30 to 1/60 of the simulated time: the floor leaves ≈ 8× for the slowest set-up, the
factor ≈ 600× for the loop (a loaded machine, the pure-Python fallback, bigger robots, finer steps), while a
run that would take hours (``plant.substeps = 1000000``: ≈ 2.5 s per 1 ms period) ends in minutes. ``0``
means no limit.

**Determinism.** A random draw depends only on ``(seed, sample index, key)`` — through SHA-256 and Python's
``random.Random``, whose ``random()`` stream is guaranteed stable across Python versions — so every grid point
sees the same draws (common random numbers: two controllers are compared under the same uncertainty), and
adding a ``[[random]]`` entry does not change the others. Each run's id is a hash of its parameters and of the
base scenario with ``[set]`` applied: runs are resumed, deduplicated and compared across execution modes by id.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import re
import statistics
import sys
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from comanip.exceptions import ComanipError
from comanip.scenario import Scenario

__all__ = [
    "DISTRIBUTIONS",
    "GridAxis",
    "PlotSpec",
    "RandomDraw",
    "Run",
    "SweepError",
    "SweepSpec",
    "apply_values",
    "default_run_timeout",
    "parse_key",
]

DISTRIBUTIONS = ("uniform", "normal", "loguniform", "integers", "choice", "seed")
DIST_KEYS = {
    "uniform": ({"low", "high"}, set()),
    "normal": ({"mean", "std"}, {"low", "high"}),
    "loguniform": ({"low", "high"}, set()),
    "integers": ({"low", "high"}, set()),
    "choice": ({"values"}, set()),
    "seed": (set(), set()),
}


TIMEOUT_FLOOR = 60.0  # [s] the shortest default limit (a run's set-up: URDF, gain schedule, LQR designs)
TIMEOUT_FACTOR = 20.0  # the default limit per simulated second [s/s]


def default_run_timeout(duration: float) -> float:
    """The default wall-clock limit [s] of a run of ``duration`` simulated seconds: ``max(60, 20 · duration)``."""
    return max(TIMEOUT_FLOOR, TIMEOUT_FACTOR * duration)


class SweepError(ComanipError):
    """A sweep file is invalid: ``key`` names the faulty entry, ``expected`` says what is allowed."""

    def __init__(self, key: str, value: object, expected: str, source: str = "") -> None:
        self.key, self.value, self.expected, self.source = key, value, expected, source
        where = f" in {source}" if source else ""
        super().__init__(f"invalid {key} = {value!r}{where}: {expected}.")


# --------------------------------------------------------------------------- #
# keys                                                                         #
# --------------------------------------------------------------------------- #
_KEY = re.compile(r"^([A-Za-z_]\w*)\.([A-Za-z_]\w*)(?:\.([\w\-]+))?(?:\[(\d+)\])?$")


def _section_types() -> dict[str, type]:
    hints = typing.get_type_hints(Scenario)
    return {name: tp for name, tp in hints.items() if isinstance(tp, type) and dataclasses.is_dataclass(tp)}


def _unwrap(tp: Any) -> Any:
    """``X | None`` → ``X``."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return tp


def parse_key(key: str) -> tuple[str, str, str | None, int | None]:
    """``(section, field, entry, index)`` of a sweep key, checked against the scenario's fields.

    ``plant.mass_scale.load`` → ``("plant", "mass_scale", "load", None)``; ``controller.Q[1]`` →
    ``("controller", "Q", None, 1)``. Raises :class:`SweepError` naming what exists.
    """
    if not isinstance(key, str):
        raise SweepError("key", key, "a string like 'plant.mass_scale.load' or 'controller.Q[1]'")
    m = _KEY.match(key)
    sections = _section_types()
    if not m:
        raise SweepError("key", key, "'section.name', 'section.table.entry' or 'section.list[i]', with section "
                         f"one of {', '.join(sections)}")
    section, name, entry, index = m.group(1), m.group(2), m.group(3), m.group(4)
    if section not in sections:
        raise SweepError("key", key, f"unknown section {section!r}; sections are {', '.join(sections)}")
    cls = sections[section]
    hints = typing.get_type_hints(cls, globalns=vars(sys.modules[cls.__module__]))
    if name not in hints:
        raise SweepError("key", key, f"[{section}] has no key {name!r}; it has {', '.join(sorted(hints))}")
    tp = _unwrap(hints[name])
    origin = typing.get_origin(tp)
    if entry is not None and origin is not dict:
        raise SweepError("key", key, f"{section}.{name} is not a table, so it has no entry {entry!r}")
    if index is not None and origin is not tuple:
        raise SweepError("key", key, f"{section}.{name} is not a list, so it cannot be indexed")
    return section, name, entry, None if index is None else int(index)


def apply_values(scenario: Scenario, values: dict[str, Any]) -> Scenario:
    """``scenario`` with sweep keys set (table entries merged, list items replaced), validated.

    Raises the scenario's own :class:`~comanip.scenario.ScenarioError` for a value it refuses, and
    :class:`SweepError` for an item of a list the scenario does not have.
    """
    data = scenario.to_dict()
    changes: dict[str, Any] = {}
    for key, value in values.items():
        section, name, entry, index = parse_key(key)
        dotted = f"{section}.{name}"
        current = changes.get(dotted, data.get(section, {}).get(name))
        if entry is not None:
            merged = dict(current or {})
            merged[entry] = value
            changes[dotted] = merged
        elif index is not None:
            if not isinstance(current, list | tuple):
                raise SweepError(key, value, f"the base scenario has no list {dotted} to index: set the whole list "
                                 "in the sweep's [set] (or the scenario)")
            if index >= len(current):
                raise SweepError(key, value, f"{dotted} has {len(current)} items (indices 0…{len(current) - 1})")
            items = list(current)
            items[index] = value
            changes[dotted] = items
        else:
            changes[dotted] = value
    return scenario.with_values(changes)


# --------------------------------------------------------------------------- #
# the parts of a sweep                                                         #
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class GridAxis:
    """One ``[[grid]]`` axis: ``keys`` take ``values[i]`` together (one item per key), labelled ``labels[i]``."""

    name: str
    keys: tuple[str, ...]
    values: tuple[tuple[Any, ...], ...]
    labels: tuple[str, ...] | None = None

    def __len__(self) -> int:
        return len(self.values)


def _unit(seed: int, sample: int, key: str) -> float:
    """A uniform number in (0, 1) that depends only on (seed, sample, key)."""
    import random

    digest = hashlib.sha256(f"comanip.sweep/{seed}/{sample}/{key}".encode()).digest()
    rng = random.Random(int.from_bytes(digest[:16], "big"))
    u = rng.random()
    while u == 0.0:  # pragma: no cover (probability 2⁻⁵³)
        u = rng.random()
    return u


@dataclass(frozen=True)
class RandomDraw:
    """One ``[[random]]`` entry: ``key`` drawn from ``distribution`` with ``params`` (see the module doc)."""

    key: str
    distribution: str
    params: dict[str, Any] = field(default_factory=dict)

    def draw(self, seed: int, sample: int) -> Any:
        """The value of draw ``sample`` of a sweep seeded with ``seed`` (deterministic, machine-independent)."""
        u = _unit(seed, sample, self.key)
        p = self.params
        d = self.distribution
        if d == "uniform":
            return p["low"] + (p["high"] - p["low"]) * u
        if d == "loguniform":
            return math.exp(math.log(p["low"]) + (math.log(p["high"]) - math.log(p["low"])) * u)
        if d == "normal":
            x = statistics.NormalDist(p["mean"], p["std"]).inv_cdf(u) if p["std"] > 0 else float(p["mean"])
            return min(max(x, p.get("low", -math.inf)), p.get("high", math.inf))
        if d == "integers":
            return int(p["low"] + min(math.floor(u * (p["high"] - p["low"] + 1)), p["high"] - p["low"]))
        if d == "choice":
            values = p["values"]
            return values[min(math.floor(u * len(values)), len(values) - 1)]
        return min(math.floor(u * 2**31), 2**31 - 1)  # seed


@dataclass(frozen=True)
class PlotSpec:
    """``[plot]``: the metrics to plot against ``x`` (a swept key), plotted as value × ``x_scale``."""

    x: str | None = None
    x_scale: float = 1.0
    x_label: str | None = None
    metrics: tuple[str, ...] = ("tracking_rms_rad", "sway_max_deg", "peak_torque")


@dataclass(frozen=True)
class Run:
    """One run of a sweep: its place (``index``, grid ``point``, random ``sample``), the values it sets,
    the labels of its grid axes, and its id (a hash of its parameters and of the base scenario)."""

    index: int
    point: int
    sample: int
    params: dict[str, Any]
    labels: dict[str, str]
    run_id: str


def _canonical(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_jsonable)


def _run_id(context_hash: str, params: dict[str, Any]) -> str:
    return hashlib.sha256(_canonical({"base": context_hash, "params": params}).encode()).hexdigest()[:16]


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, tuple):
        return list(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON-serialisable")


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep: the base scenario (with ``[set]`` applied), the axes, the draws, the plot.

    ``context`` is the base scenario as TOML-ready data; run ids hash it with each run's parameters, so changing
    the base scenario or ``[set]`` makes every run new, while adding a grid value keeps the existing runs. The
    controller's backend is left out of it: both give the same results (to round-off).
    """

    name: str
    scenario: Scenario
    description: str = ""
    set_values: dict[str, Any] = field(default_factory=dict)
    grid: tuple[GridAxis, ...] = ()
    random: tuple[RandomDraw, ...] = ()
    samples: int = 1
    seed: int = 0
    plot: PlotSpec = field(default_factory=PlotSpec)
    source: str = "<dict>"
    text: str = field(default="", repr=False)
    run_timeout: float | None = None

    @property
    def points(self) -> int:
        """Grid points (1 with no grid)."""
        return math.prod(len(a) for a in self.grid)

    def __len__(self) -> int:
        return self.points * self.samples

    @property
    def keys(self) -> tuple[str, ...]:
        """Every swept key, grid axes first, in file order."""
        return tuple(k for a in self.grid for k in a.keys) + tuple(r.key for r in self.random)

    @property
    def context(self) -> dict[str, Any]:
        data = self.scenario.to_dict()
        data["controller"].pop("backend", None)
        return data

    @property
    def context_hash(self) -> str:
        return hashlib.sha256(_canonical(self.context).encode()).hexdigest()[:16]

    def run_id(self, params: dict[str, Any]) -> str:
        """A stable id of the run that sets ``params`` on this sweep's base scenario."""
        return _run_id(self.context_hash, params)

    def run_limit(self, run: Run, run_timeout: float | None = None) -> float | None:
        """The wall-clock limit [s] of ``run``, or None for none.

        ``run_timeout`` (the command line's) overrides the file's; with neither, :func:`default_run_timeout` of
        the run's ``run.duration`` (swept or the base scenario's). 0 means no limit.
        """
        limit = self.run_timeout if run_timeout is None else run_timeout
        if limit is None:
            duration = run.params.get("run.duration", self.scenario.run.duration)
            ok = isinstance(duration, int | float) and not isinstance(duration, bool) and math.isfinite(duration)
            return default_run_timeout(float(duration) if ok and duration > 0 else self.scenario.run.duration)
        return float(limit) if limit > 0 else None

    def limit_text(self, run_timeout: float | None = None) -> str:
        """What limits each run's wall time, in words (for the command line)."""
        if run_timeout is not None:
            return f"{run_timeout:g} s of wall time per run (--run-timeout)" if run_timeout > 0 else \
                "no wall-clock limit per run (--run-timeout 0)"
        if self.run_timeout is not None:
            return f"{self.run_timeout:g} s of wall time per run (run_timeout)" if self.run_timeout > 0 else \
                "no wall-clock limit per run (run_timeout = 0)"
        return (f"max({TIMEOUT_FLOOR:g} s, {TIMEOUT_FACTOR:g} × run.duration) of wall time per run (the default; "
                f"{default_run_timeout(self.scenario.run.duration):g} s for the base scenario's "
                f"{self.scenario.run.duration:g} s)")

    def describe_run(self, run: Run, width: int = 60) -> str:
        """``sweep FILE, run N (axis = label; key = value, …)``: where a run's error comes from, every varied
        key with its value (each value cut to ``width`` characters)."""
        labels = ", ".join(f"{name} = {label}" for name, label in run.labels.items())
        values = []
        for k, v in run.params.items():
            text = _canonical(v).replace(",", ", ")
            values.append(f"{k} = {text if len(text) <= width else text[:width - 1] + '…'}")
        keys = "; ".join(x for x in (labels, ", ".join(values)) if x)
        where = f"sweep {self.source}" if self.source not in ("<dict>", "") else f"sweep {self.name!r}"
        return f"{where}, run {run.index}" + (f" ({keys})" if keys else "")

    def runs(self) -> list[Run]:
        """Every run, in order: grid points (first axis slowest), then samples."""
        out = []
        draws = [{r.key: r.draw(self.seed, s) for r in self.random} for s in range(self.samples)]
        context = self.context_hash
        for point, combo in enumerate(itertools.product(*(range(len(a)) for a in self.grid))):
            params: dict[str, Any] = {}
            labels: dict[str, str] = {}
            for axis, i in zip(self.grid, combo):
                params.update(zip(axis.keys, axis.values[i]))
                if axis.labels is not None:
                    labels[axis.name] = axis.labels[i]
            for sample in range(self.samples):
                p = {**params, **draws[sample]}
                out.append(Run(point * self.samples + sample, point, sample, p, labels, _run_id(context, p)))
        return out
