"""Reading a sweep file (TOML): its ``[set]``, ``[[grid]]``, ``[[random]]`` and ``[plot]`` tables validated
into a :class:`~comanip.sweep.spec.SweepSpec` (every error names the key and the file)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

from comanip.exceptions import ComanipError
from comanip.scenario import load_scenario, paper_scenario_path
from comanip.scenario.loading import parse_toml
from comanip.sweep.spec import (
    DIST_KEYS,
    DISTRIBUTIONS,
    GridAxis,
    PlotSpec,
    RandomDraw,
    SweepError,
    SweepSpec,
    apply_values,
    parse_key,
)

__all__ = ["load_sweep", "parse_sweep"]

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


def _check_table(raw: Any, where: str, what: str, allowed: set[str] | None, source: str) -> None:
    """Refuse ``raw`` (the sweep file's ``where``) unless it is a ``what`` table whose keys are all ``allowed``
    (any keys: ``allowed`` None)."""
    if not isinstance(raw, dict):
        raise SweepError(where, raw, f"a {what} table", source)
    for k in raw:
        if allowed is not None and k not in allowed:
            raise SweepError(f"{where}.{k}", raw[k], f"unknown key; {what} accepts {', '.join(sorted(allowed))}",
                             source)


def _check_key(key: Any, where: str, value: Any, source: str) -> None:
    """Refuse ``key`` unless it is a scenario key (``section.name``); the error names ``where`` and ``value``."""
    try:
        parse_key(key)
    except SweepError as e:
        raise SweepError(where, value, e.expected, source) from None


def _claim_key(key: Any, where: str, seen: set[str], source: str) -> None:
    """Check that ``key`` (of the entry ``where``) is a scenario key that no other entry sweeps, and note it in
    ``seen``."""
    _check_key(key, f"{where}.key", key, source)
    if key in seen:
        raise SweepError(f"{where}.key", key, "already swept by another [[grid]] or [[random]] entry", source)
    seen.add(key)


def _parse_axis(i: int, raw: Any, source: str, seen: set[str]) -> GridAxis:
    where = f"grid[{i}]"
    _check_table(raw, where, "[[grid]]", {"key", "keys", "name", "values", "linspace", "logspace", "geomspace",
                                          "labels"}, source)
    if ("key" in raw) == ("keys" in raw):
        raise SweepError(where, raw, "exactly one of key = 'section.name' or keys = [...]", source)
    keys = [raw["key"]] if "key" in raw else raw["keys"]
    if not isinstance(keys, list) or not keys:
        raise SweepError(f"{where}.keys", keys, "a non-empty list of keys", source)
    for k in keys:
        _claim_key(k, where, seen, source)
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
    _check_table(raw, where, "[[random]]", None, source)  # its keys depend on its distribution
    key = raw.get("key")
    _claim_key(key, where, seen, source)
    dist = raw.get("distribution")
    if dist not in DISTRIBUTIONS:
        raise SweepError(f"{where}.distribution", dist, f"one of {', '.join(map(repr, DISTRIBUTIONS))}", source)
    required, optional = DIST_KEYS[dist]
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
    _check_table(raw, "plot", "[plot]", {"x", "x_scale", "x_label", "metrics"}, source)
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


def _tables(data: dict[str, Any], name: str, source: str) -> list[Any]:
    """The sweep file's ``[[name]]`` entries (none when it has no ``name``); refused unless an array of tables."""
    raw = data.get(name, [])
    if not isinstance(raw, list):
        raise SweepError(name, raw, f"an array of tables [[{name}]]", source)
    return raw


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
        _check_key(k, f"set.{k}", v, source)
    try:
        scenario = apply_values(scenario, set_values)
    except ComanipError as e:
        raise SweepError("set", set_values, f"the base scenario refuses it: {e}", source) from None
    seen: set[str] = set()
    grid = tuple(_parse_axis(i, g, source, seen) for i, g in enumerate(_tables(data, "grid", source)))
    draws = tuple(_parse_random(i, r, source, seen) for i, r in enumerate(_tables(data, "random", source)))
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
    data = parse_toml(text, str(p), SweepError)
    return parse_sweep(data, base_dir=p.parent.resolve(), source=str(p), text=text)
