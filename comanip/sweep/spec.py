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
from comanip.scenario import Scenario, load_scenario, paper_scenario_path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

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
    "load_sweep",
    "parse_key",
    "parse_sweep",
]

DISTRIBUTIONS = ("uniform", "normal", "loguniform", "integers", "choice", "seed")
_DIST_KEYS = {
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


# --------------------------------------------------------------------------- #
# parsing                                                                      #
# --------------------------------------------------------------------------- #
_RESERVED = {"run", "run_id", "point", "sample", "status", "error", "warnings", "wall_time_s", "real_time_factor"}
_TOP = {"name", "description", "scenario", "seed", "samples", "set", "grid", "random", "plot", "run_timeout"}


def _number(key: str, value: Any, source: str, *, integer: bool = False) -> Any:
    ok = isinstance(value, int) if integer else isinstance(value, int | float)
    if isinstance(value, bool) or not ok or (isinstance(value, float) and not math.isfinite(value)):
        raise SweepError(key, value, "an integer" if integer else "a finite number", source)
    return value


def _space(key: str, kind: str, raw: Any, source: str) -> list[float]:
    if not (isinstance(raw, list) and len(raw) == 3):
        raise SweepError(key, raw, f"{kind} = [start, stop, num]", source)
    a, b = (float(_number(key, x, source)) for x in raw[:2])
    n = _number(key, raw[2], source, integer=True)
    if n < 1:
        raise SweepError(key, raw, "num ≥ 1", source)
    if kind == "geomspace" and (a <= 0 or b <= 0):
        raise SweepError(key, raw, "geomspace needs start and stop > 0", source)
    out = []
    for i in range(n):
        f = i / (n - 1) if n > 1 else 0.0
        if kind == "linspace":
            x = b if i == n - 1 and n > 1 else a + (b - a) * f
        elif kind == "logspace":  # exponents of 10, as numpy.logspace
            x = 10.0 ** (a + (b - a) * f)
        else:  # geomspace: the end points themselves, as numpy.geomspace
            x = b if i == n - 1 and n > 1 else math.exp(math.log(a) + (math.log(b) - math.log(a)) * f)
        out.append(float(x))
    return out


def _parse_axis(i: int, raw: Any, source: str, seen: set[str]) -> GridAxis:
    where = f"grid[{i}]"
    if not isinstance(raw, dict):
        raise SweepError(where, raw, "a [[grid]] table", source)
    allowed = {"key", "keys", "name", "values", "linspace", "logspace", "geomspace", "labels"}
    for k in raw:
        if k not in allowed:
            raise SweepError(f"{where}.{k}", raw[k], f"unknown key; [[grid]] accepts {', '.join(sorted(allowed))}",
                             source)
    if ("key" in raw) == ("keys" in raw):
        raise SweepError(where, raw, "exactly one of key = 'section.name' or keys = [...]", source)
    keys = [raw["key"]] if "key" in raw else raw["keys"]
    if not isinstance(keys, list) or not keys:
        raise SweepError(f"{where}.keys", keys, "a non-empty list of keys", source)
    for k in keys:
        try:
            parse_key(k)
        except SweepError as e:
            raise SweepError(f"{where}.key", k, e.expected, source) from None
        if k in seen:
            raise SweepError(f"{where}.key", k, "already swept by another [[grid]] or [[random]] entry", source)
        seen.add(k)
    forms = [f for f in ("values", "linspace", "logspace", "geomspace") if f in raw]
    if len(forms) != 1:
        raise SweepError(where, raw, "exactly one of values = [...], linspace, logspace or geomspace = "
                         "[start, stop, num]", source)
    form = forms[0]
    if form == "values":
        values = raw["values"]
        if not isinstance(values, list) or not values:
            raise SweepError(f"{where}.values", values, "a non-empty list", source)
    else:
        if len(keys) != 1:
            raise SweepError(f"{where}.{form}", raw[form], "one key only (several keys need values = [...])", source)
        values = _space(f"{where}.{form}", form, raw[form], source)
    if len(keys) == 1:
        rows = tuple((v,) for v in values)
    else:
        for j, v in enumerate(values):
            if not isinstance(v, list) or len(v) != len(keys):
                raise SweepError(f"{where}.values[{j}]", v, f"a list of {len(keys)} values, one per key "
                                 f"({', '.join(keys)})", source)
        rows = tuple(tuple(v) for v in values)
    labels = raw.get("labels")
    if labels is not None:
        if not (isinstance(labels, list) and len(labels) == len(rows) and all(isinstance(s, str) for s in labels)):
            raise SweepError(f"{where}.labels", labels, f"{len(rows)} strings, one per value", source)
        if len(set(labels)) != len(labels):
            raise SweepError(f"{where}.labels", labels, "distinct labels", source)
    elif len(keys) > 1:
        labels = [f"#{j}" for j in range(len(rows))]
    name = raw.get("name", keys[0] if len(keys) == 1 else "+".join(keys))
    if not isinstance(name, str) or not name:
        raise SweepError(f"{where}.name", name, "a non-empty string", source)
    if labels is not None and (name in _RESERVED or name in keys):
        raise SweepError(f"{where}.name", name, "a name that is not a column of the results already "
                         f"({', '.join(sorted(_RESERVED))} or a swept key)", source)
    return GridAxis(name, tuple(keys), rows, None if labels is None else tuple(labels))


def _parse_random(i: int, raw: Any, source: str, seen: set[str]) -> RandomDraw:
    where = f"random[{i}]"
    if not isinstance(raw, dict):
        raise SweepError(where, raw, "a [[random]] table", source)
    key = raw.get("key")
    try:
        parse_key(key)  # type: ignore[arg-type]
    except SweepError as e:
        raise SweepError(f"{where}.key", key, e.expected, source) from None
    if key in seen:
        raise SweepError(f"{where}.key", key, "already swept by another [[grid]] or [[random]] entry", source)
    seen.add(key)  # type: ignore[arg-type]
    dist = raw.get("distribution")
    if dist not in DISTRIBUTIONS:
        raise SweepError(f"{where}.distribution", dist, f"one of {', '.join(map(repr, DISTRIBUTIONS))}", source)
    required, optional = _DIST_KEYS[dist]
    params = {k: v for k, v in raw.items() if k not in ("key", "distribution")}
    for k in params:
        if k not in required | optional:
            accepted = ", ".join(sorted(required | optional)) or "no parameters"
            raise SweepError(f"{where}.{k}", params[k], f"not a parameter of {dist!r}, which takes {accepted}",
                             source)
    for k in sorted(required - set(params)):
        raise SweepError(f"{where}.{k}", None, f"required by distribution {dist!r}", source)
    if dist == "choice":
        if not isinstance(params["values"], list) or not params["values"]:
            raise SweepError(f"{where}.values", params["values"], "a non-empty list", source)
    else:
        for k, v in params.items():
            _number(f"{where}.{k}", v, source, integer=dist == "integers")
        lo, hi = params.get("low", -math.inf), params.get("high", math.inf)
        if not lo <= hi:
            raise SweepError(f"{where}.high", hi, f"≥ low = {lo}", source)
        if dist == "loguniform" and lo <= 0:
            raise SweepError(f"{where}.low", lo, "> 0 for a log-uniform draw", source)
        if dist == "normal" and params["std"] < 0:
            raise SweepError(f"{where}.std", params["std"], "≥ 0", source)
    return RandomDraw(key, dist, params)  # type: ignore[arg-type]


def _metric_names() -> set[str]:
    from comanip.sim.metrics import Metrics

    return {f.name for f in dataclasses.fields(Metrics)} | {"wall_time_s", "real_time_factor"}


def _parse_plot(raw: Any, keys: tuple[str, ...], source: str) -> PlotSpec:
    if not isinstance(raw, dict):
        raise SweepError("plot", raw, "a [plot] table", source)
    allowed = {"x", "x_scale", "x_label", "metrics"}
    for k in raw:
        if k not in allowed:
            raise SweepError(f"plot.{k}", raw[k], f"unknown key; [plot] accepts {', '.join(sorted(allowed))}", source)
    x = raw.get("x")
    if x is not None and x not in keys:
        raise SweepError("plot.x", x, f"one of the swept keys ({', '.join(keys) or 'none'})", source)
    scale = float(_number("plot.x_scale", raw.get("x_scale", 1.0), source))
    label = raw.get("x_label")
    if label is not None and not isinstance(label, str):
        raise SweepError("plot.x_label", label, "a string", source)
    metrics = raw.get("metrics", list(PlotSpec.metrics))
    if not isinstance(metrics, list) or not all(isinstance(m, str) for m in metrics):
        raise SweepError("plot.metrics", metrics, "a list of metric names", source)
    known = _metric_names()
    for m in metrics:
        if m.split("[", 1)[0] not in known:
            raise SweepError("plot.metrics", m, f"a metric, one of {', '.join(sorted(known))} (list metrics take an "
                             "optional [joint] or [index])", source)
    return PlotSpec(x, scale, label, tuple(metrics))


def parse_sweep(data: dict[str, Any], *, base_dir: Path | None = None, source: str = "<dict>",
                text: str = "") -> SweepSpec:
    """Validate sweep data (as read from TOML); relative scenario paths are resolved from ``base_dir``."""
    if not isinstance(data, dict):
        raise SweepError("(top level)", data, "a table", source)
    for k in data:
        if k not in _TOP:
            raise SweepError(k, data[k], f"unknown key; a sweep file accepts {', '.join(sorted(_TOP))}", source)
    base_dir = base_dir or Path.cwd()
    ref = data.get("scenario", "paper")
    if not isinstance(ref, str):
        raise SweepError("scenario", ref, "'paper' or a scenario file path (relative to the sweep file)", source)
    path = paper_scenario_path() if ref == "paper" else (Path(ref) if Path(ref).is_absolute() else base_dir / ref)
    if not path.is_file():
        raise SweepError("scenario", ref, f"no such scenario file ({path}); give 'paper' or a path relative to the "
                         "sweep file", source)
    scenario = load_scenario(path)
    # a sweep writes no per-run logs: the runs' outputs would overwrite each other
    from comanip.scenario import OutputSection

    scenario = scenario.replace(output=OutputSection())
    set_values = data.get("set", {})
    if not isinstance(set_values, dict):
        raise SweepError("set", set_values, "a table of key = value (quote dotted keys: \"run.duration\" = 5)",
                         source)
    set_values = _flatten_set(set_values)
    for k, v in set_values.items():
        try:
            parse_key(k)
        except SweepError as e:
            raise SweepError(f"set.{k}", v, e.expected, source) from None
    try:
        scenario = apply_values(scenario, set_values)
    except ComanipError as e:
        raise SweepError("set", set_values, f"the base scenario refuses it: {e}", source) from None
    seen: set[str] = set()
    grid_raw = data.get("grid", [])
    if not isinstance(grid_raw, list):
        raise SweepError("grid", grid_raw, "an array of tables [[grid]]", source)
    grid = tuple(_parse_axis(i, g, source, seen) for i, g in enumerate(grid_raw))
    random_raw = data.get("random", [])
    if not isinstance(random_raw, list):
        raise SweepError("random", random_raw, "an array of tables [[random]]", source)
    draws = tuple(_parse_random(i, r, source, seen) for i, r in enumerate(random_raw))
    seed = _number("seed", data.get("seed", 0), source, integer=True)
    if seed < 0:
        raise SweepError("seed", seed, "an integer ≥ 0", source)
    if draws and "samples" not in data:
        raise SweepError("samples", None, "the number of random draws per grid point (required with [[random]])",
                         source)
    samples = _number("samples", data.get("samples", 1), source, integer=True)
    if samples < 1:
        raise SweepError("samples", samples, "an integer ≥ 1", source)
    if samples > 1 and not draws:
        raise SweepError("samples", samples, "1 without [[random]] entries (the samples would be identical runs); "
                         "draw a seed to repeat a run: [[random]] key = \"sensor.seed\", distribution = \"seed\"",
                         source)
    keys = tuple(k for a in grid for k in a.keys) + tuple(r.key for r in draws)
    plot = _parse_plot(data.get("plot", {}), keys, source)
    name = data.get("name", Path(source).stem if source not in ("<dict>", "") else "sweep")
    description = data.get("description", "")
    for k, v in (("name", name), ("description", description)):
        if not isinstance(v, str):
            raise SweepError(k, v, "a string", source)
    for k in keys:
        if k in set_values:
            continue
        section, fname, _, index = parse_key(k)
        if index is not None:  # the base must have the list, for every run alike: say so now
            current = scenario.to_dict().get(section, {}).get(fname)
            if not isinstance(current, list) or index >= len(current):
                raise SweepError("key", k, f"the base scenario has no {section}.{fname} with an item {index}: set the "
                                 "whole list in [set]", source)
    run_timeout = data.get("run_timeout")
    if run_timeout is not None:
        run_timeout = float(_number("run_timeout", run_timeout, source))
        if run_timeout < 0:
            raise SweepError("run_timeout", run_timeout, "seconds of wall time per run, ≥ 0 (0: no limit)", source)
    return SweepSpec(name=name, scenario=scenario, description=description, set_values=set_values, grid=grid,
                     random=draws, samples=samples, seed=seed, plot=plot, source=source, text=text,
                     run_timeout=run_timeout)


def _flatten_set(raw: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``[set]`` as dotted keys: ``"run.duration" = 5`` and ``[set.run] duration = 5`` are the same."""
    out: dict[str, Any] = {}
    for k, v in raw.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and key.count(".") < 1:
            out.update(_flatten_set(v, key + "."))
        else:
            out[key] = v
    return out


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file."""
    p = Path(path)
    if not p.is_file():
        raise ComanipError(f"sweep file not found: {str(path)!r}; check the path (e.g. examples/sweep_load_mass.toml)")
    text = p.read_text(encoding="utf-8")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SweepError("(syntax)", str(p), f"valid TOML: {e}") from e
    return parse_sweep(data, base_dir=p.parent.resolve(), source=str(p), text=text)
