"""The scenario's sections as validated frozen dataclasses (each section's docstring lists its keys and their
ranges), :class:`Scenario`, the whole run's description, and :func:`parse_scenario`, which builds one from data
(every key coerced to its type and range, the rules between keys checked)."""

from __future__ import annotations

import dataclasses
import functools
import math
import textwrap
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from comanip.scenario.ranges import (
    KEY_RANGES,
    OTG_DEFAULT_FORCE_MAX,
    OTG_DEFAULT_HYSTERESIS,
    Angle,
    ScenarioError,
    angle_value,
    check_range,
)


# --------------------------------------------------------------------------- #
# sections                                                                     #
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class RobotSection:
    """``[robot]``: which robot, and where it starts.

    ``urdf`` is a shipped robot's name (``penducobot``) or a path (relative to the scenario file).
    ``q_active``: initial active angles (default: the middle of each joint's range, or 0).
    ``q_passive``: ``"hanging"`` (the load hanging still) or an angle.
    """

    urdf: str = "penducobot"
    passive: str | None = None
    handle: str = "handle"
    handle_offset: tuple[float, ...] | None = None
    lock: tuple[str, ...] = ()
    q_active: tuple[Angle, ...] | None = None
    q_passive: str | Angle = "hanging"


@dataclass(frozen=True)
class ControllerSection:
    """``[controller]``: OTG (paper §3.3), feedforward and LQR (§3.4).

    v0 [m/s] cruise speed of the handle; v_max [m/s] the speed V0 may not exceed (ISO 10218-1 hand guiding);
    eps_r, eps_f [s] rise and fall times; threshold_pos, threshold_neg [N] the on-levels f_th+ and f_th−;
    hysteresis [N] the distance from each on-level to its off-level; filter_tau [s] first-order force filter
    (0: none); stale_timeout [s]; force_max [N] magnitude counted as a sensor fault; turn_rate [rad/s] the
    bounded turning rate of the 2-D direction; Q, R: diagonals of the LQR weights on
    (q_active…, q_passive, q̇_active…, q̇_passive) and the active torques; discrete: discrete-time LQR at the
    control period (default, as :class:`~comanip.control.controller.ControllerParams`); schedule_points: grid
    points per active joint of the gain schedule (1: the paper's single design point at the initial configuration;
    unset: :func:`~comanip.control.schedule.default_points`, as :class:`~comanip.control.schedule.ScheduleSpec`);
    schedule_tol: the grid is refined until the interpolated gain is within this relative error of the exact
    one at every interval's midpoint; schedule_max_points: the refinement stops at this many grid points in
    all (with a warning); compensate_operator: subtract the measured operator torque Jᵀ F from the command
    (the paper's τ = C_m + C_h); backend: the controller's implementation, ``"python"`` (plain numpy, the
    specification), ``"native"`` (compiled; refused where it is not built) or ``"auto"`` (native when built,
    else python; unset: auto); ``comanip simulate --backend`` and ``comanip sweep --backend`` override it.
    """

    v0: float = 0.2
    v_max: float = 0.25
    eps_r: float = 0.6
    eps_f: float = 0.3
    threshold_pos: float = 4.475
    threshold_neg: float = -4.45
    hysteresis: float | None = None
    filter_tau: float = 0.0
    stale_timeout: float | None = None
    force_max: float | None = None
    turn_rate: float | None = None
    Q: tuple[float, ...] | None = None
    R: tuple[float, ...] | None = None
    discrete: bool = True
    schedule_points: int | None = None
    schedule_tol: float = 2e-3
    schedule_max_points: int = 2000
    compensate_operator: bool = True
    backend: str | None = None


@dataclass(frozen=True)
class PlantSection:
    """``[plant]``: the simulated robot, which may differ from the controller's model.

    model: ``"nonlinear"`` (Pinocchio) or ``"linear"`` (linearised at the initial equilibrium);
    urdf: another robot for the plant (default: the controller's); mass_scale: factors on named links' mass
    and inertia; damping: viscous damping [N·m·s/rad] of named joints; substeps: RK4 steps per control
    period; initial_error: angles added to the initial state, one per joint (model order);
    max_velocity [rad/s]: above it the run stops as diverged.
    """

    model: str = "nonlinear"
    urdf: str | None = None
    mass_scale: dict[str, float] = field(default_factory=dict)
    damping: dict[str, float] = field(default_factory=dict)
    substeps: int = 1
    initial_error: tuple[Angle, ...] | None = None
    max_velocity: float = 50.0


@dataclass(frozen=True)
class SensorSection:
    """``[sensor]``: noise [N], bias [N] (2), cutoff [Hz], dropout (probability), latency [s], seed,
    faults (a list of ``{t_start, t_end, kind = "nan" | "dropout"}``)."""

    noise: float = 0.0
    bias: tuple[float, ...] = (0.0, 0.0)
    cutoff: float = 0.0
    dropout: float = 0.0
    latency: float = 0.0
    seed: int = 0
    faults: tuple[dict[str, Any], ...] = ()


@dataclass(frozen=True)
class OperatorSection:
    """``[operator]``: who pushes the handle.

    kind: ``sine`` | ``step`` | ``ramp`` | ``table`` | ``csv`` | ``goal``. Open-loop kinds push along
    ``direction`` (``tangent``, ``fixed`` at ``direction_angle``, or ``rotating`` from ``direction_angle``
    at ``direction_rate`` [rad/s]). sine: amplitude [N], period [s], phase [rad], offset [N]; step: level,
    t_on, t_off; ramp: level, t_start, rise, t_end; table: times [s], values [N]; csv: path (columns time,fx,fy
    or time,f); goal (the virtual operator): goal [m] (in-plane) or goal_active (active angles whose handle
    position is the goal), stiffness [N/m], damping [N·s/m], f_max [N], delay [s], release_distance [m],
    release_speed [m/s], regrab_distance [m], t_start [s].
    """

    kind: str = "sine"
    direction: str = "tangent"
    direction_angle: Angle = 0.0  # type: ignore[assignment]
    direction_rate: float = 0.0
    amplitude: float = 10.0
    period: float = 10.0
    phase: float = 0.0
    offset: float = 0.0
    level: float = 10.0
    t_on: float = 1.0
    t_off: float = math.inf
    t_start: float = 1.0
    rise: float = 1.0
    t_end: float = math.inf
    times: tuple[float, ...] = (0.0, 1.0)
    values: tuple[float, ...] = (0.0, 0.0)
    path: str | None = None
    goal: tuple[float, ...] | None = None
    goal_active: tuple[Angle, ...] | None = None
    stiffness: float = 100.0
    damping: float = 20.0
    f_max: float = 15.0
    delay: float = 0.2
    release_distance: float = 0.05
    release_speed: float = 0.01
    regrab_distance: float = 0.15


@dataclass(frozen=True)
class RunSection:
    """``[run]``: duration [s], dt [s] the control period, tf_rate [Hz] of the logged transforms,
    flush_every [s] of simulated time between log flushes."""

    duration: float = 20.0
    dt: float = 1e-3
    tf_rate: float = 50.0  # under the viewers' 60 Hz advice for display topics (the state stays at the control rate)
    flush_every: float = 1.0


@dataclass(frozen=True)
class OutputSection:
    """``[output]``: mcap (log file path), json (metrics file path); relative to the current directory."""

    mcap: str | None = None
    json: str | None = None


SECTIONS: dict[str, type] = {
    "robot": RobotSection,
    "controller": ControllerSection,
    "plant": PlantSection,
    "sensor": SensorSection,
    "operator": OperatorSection,
    "run": RunSection,
    "output": OutputSection,
}



def _document_ranges() -> None:
    """Append each section's part of :data:`KEY_RANGES` to its docstring (one table, documented where read)."""
    for name, cls in SECTIONS.items():
        parts = [f"``{key.partition('.')[2]}`` {r.interval}" for key, r in KEY_RANGES.items()
                 if key.startswith(f"{name}.")]
        if parts:
            text = textwrap.fill(f"Ranges (each entry of a list or table), checked when the scenario loads: "
                                 f"{'; '.join(parts)}. Rules between keys: :data:`KEY_RULES`.", width=112,
                                 initial_indent="    ", subsequent_indent="    ")
            cls.__doc__ = (cls.__doc__ or "").rstrip() + "\n\n" + text + "\n"


_document_ranges()

@dataclass(frozen=True)
class Scenario:
    """A validated scenario. ``base_dir`` resolves the relative paths it names."""

    name: str = "scenario"
    description: str = ""
    robot: RobotSection = field(default_factory=RobotSection)
    controller: ControllerSection = field(default_factory=ControllerSection)
    plant: PlantSection = field(default_factory=PlantSection)
    sensor: SensorSection = field(default_factory=SensorSection)
    operator: OperatorSection = field(default_factory=OperatorSection)
    run: RunSection = field(default_factory=RunSection)
    output: OutputSection = field(default_factory=OutputSection)
    base_dir: Path = field(default_factory=Path.cwd, compare=False)
    source: str = field(default="<defaults>", compare=False)

    def replace(self, **changes: Any) -> Scenario:
        """A copy with whole sections or top-level fields replaced."""
        return dataclasses.replace(self, **changes)

    def with_values(self, values: dict[str, Any]) -> Scenario:
        """A copy with dotted keys set (``{"run.duration": 5, "controller.Q": [...]}``), validated."""
        data = self.to_dict()
        for key, value in values.items():
            section, _, name = key.partition(".")
            if section not in SECTIONS or not name:
                raise ScenarioError(key, value, f"a key 'section.name' with section one of {sorted(SECTIONS)}")
            data.setdefault(section, {})[name] = value
        return parse_scenario(data, base_dir=self.base_dir, source=self.source)

    def to_dict(self) -> dict[str, Any]:
        """The scenario as TOML-ready data (None values dropped)."""
        out: dict[str, Any] = {"name": self.name, "description": self.description}
        for name in SECTIONS:
            sec = {}
            for f in dataclasses.fields(getattr(self, name)):
                value = getattr(getattr(self, name), f.name)
                if value is None:
                    continue
                if isinstance(value, tuple):
                    value = list(value)
                sec[f.name] = value
            out[name] = sec
        return out

    def resolve(self, path: str) -> Path:
        p = Path(path)
        return p if p.is_absolute() else self.base_dir / p


# --------------------------------------------------------------------------- #
# parsing                                                                      #
# --------------------------------------------------------------------------- #
#: The plain types a key may have, and what a value of each must be.
_PLAIN: dict[type, str] = {int: "an integer", bool: "true or false", str: "a string"}


def _describe(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if tp is Angle:
        return "an angle (a number [rad] or a string like '-45deg')"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(a) for a in typing.get_args(tp) if a is not type(None))
    if origin is tuple:
        return f"a list of {_describe(typing.get_args(tp)[0]).removeprefix('a ').removeprefix('an ')}s"
    if origin is dict:
        return "a table of name = number"
    return {float: "a number", **_PLAIN}.get(tp, str(tp))


def _coerce(key: str, value: Any, tp: Any) -> Any:
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1:  # Optional[X]: X's own error, which names the faulty item
            return _coerce(key, value, args[0])
        for a in sorted(args, key=lambda a: a is str):  # strings last: "45deg" is an angle
            try:
                return _coerce(key, value, a)
            except ScenarioError:
                pass
        raise ScenarioError(key, value, _describe(tp))
    if tp is Angle:
        return angle_value(key, value)
    if origin is tuple:
        (item,) = typing.get_args(tp)[:1]
        if not isinstance(value, list | tuple):
            raise ScenarioError(key, value, _describe(tp))
        return tuple(_coerce(f"{key}[{i}]", v, item) for i, v in enumerate(value))
    if origin is dict:
        if not isinstance(value, dict):
            raise ScenarioError(key, value, _describe(tp))
        item_type = typing.get_args(tp)[1]
        if item_type is Any:  # checked by the section's own rules
            return dict(value)
        return {str(k): _coerce(f"{key}.{k}", v, item_type) for k, v in value.items()}
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ScenarioError(key, value, "a number")
        x = float(value)
        if math.isnan(x):
            raise ScenarioError(key, value, "a number (not NaN)")
        return x
    if isinstance(tp, type) and tp in _PLAIN:
        if not isinstance(value, tp) or (tp is int and isinstance(value, bool)):  # true is not an integer here
            raise ScenarioError(key, value, _PLAIN[tp])
        return value
    if typing.get_origin(tp) is None and tp is Any:
        return value
    if tp == dict[str, Any]:
        return value
    raise AssertionError(f"unhandled type {tp!r} for {key}")  # pragma: no cover


_CHOICES = {
    "controller.backend": ("auto", "python", "native"),
    "plant.model": ("nonlinear", "linear"),
    "operator.kind": ("sine", "step", "ramp", "table", "csv", "goal"),
    "operator.direction": ("tangent", "fixed", "rotating"),
}
_STRING_CHOICES = {"robot.q_passive": ("hanging",)}  # a string here must be one of these (else an angle)
@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls, globalns={**globals(), "Angle": Angle})


def _parse_section(name: str, cls: type, raw: Any, source: str) -> Any:
    if not isinstance(raw, dict):
        raise ScenarioError(name, raw, f"a table [{name}]", source)
    hints = _hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in raw.items():
        dotted = f"{name}.{key}"
        if key not in fields:
            raise ScenarioError(dotted, value, f"unknown key; [{name}] accepts: {', '.join(sorted(fields))}", source)
        try:
            v = _coerce(dotted, value, hints[key])
        except ScenarioError as e:
            raise ScenarioError(e.key, e.value, e.expected, source) from None
        if dotted in _STRING_CHOICES and isinstance(v, str) and v not in _STRING_CHOICES[dotted]:
            raise ScenarioError(dotted, value, "'hanging' or an angle (a number [rad] or like '45deg')", source)
        if dotted in _CHOICES and v not in _CHOICES[dotted]:
            raise ScenarioError(dotted, value, f"one of {', '.join(map(repr, _CHOICES[dotted]))}", source)
        if dotted == "sensor.faults":
            for i, fault in enumerate(v):
                keys = {"t_start", "t_end", "kind"}
                if not isinstance(fault, dict) or set(fault) - keys or not {"t_start", "t_end"} <= set(fault):
                    raise ScenarioError(f"{dotted}[{i}]", fault, "a table {t_start, t_end, kind}", source)
                for k in ("t_start", "t_end"):
                    try:
                        x = _coerce(f"{dotted}[{i}].{k}", fault[k], float)
                    except ScenarioError as e:
                        raise ScenarioError(e.key, e.value, e.expected, source) from None
                    check_range(f"{dotted}[{i}].{k}", f"{dotted}[].{k}", x, source)
                if fault.get("kind", "nan") not in ("nan", "dropout"):
                    raise ScenarioError(f"{dotted}[{i}].kind", fault["kind"], "one of 'nan', 'dropout'", source)
                if not fault["t_end"] > fault["t_start"]:
                    raise ScenarioError(f"{dotted}[{i}].t_end", fault["t_end"], "must be after t_start", source)
        if dotted in KEY_RANGES:
            check_range(dotted, dotted, v, source)
        kwargs[key] = v
    return cls(**kwargs)


def parse_scenario(data: dict[str, Any], *, base_dir: Path | None = None, source: str = "<dict>") -> Scenario:
    """Validate scenario data (as read from TOML)."""
    if not isinstance(data, dict):
        raise ScenarioError("(top level)", data, "a table of sections", source)
    allowed = {"name", "description", *SECTIONS}
    for key in data:
        if key not in allowed:
            allowed_text = ", ".join(sorted(allowed))
            raise ScenarioError(key, data[key], f"unknown section or key; allowed: {allowed_text}", source)
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            raise ScenarioError(key, data[key], "a string", source)
    sections = {name: _parse_section(name, cls, data.get(name, {}), source) for name, cls in SECTIONS.items()}
    _check_rules(sections, source)
    return Scenario(
        name=data.get("name", "scenario"),
        description=data.get("description", ""),
        base_dir=base_dir or Path.cwd(),
        source=source,
        **sections,
    )


def _check_rules(sections: dict[str, Any], source: str) -> None:
    """The rules between keys (:data:`KEY_RULES`), including the OTG's constraints on its parameters."""
    c, r, op, sen = sections["controller"], sections["run"], sections["operator"], sections["sensor"]
    dt = r.dt

    def refuse(key: str, value: object, expected: str) -> typing.NoReturn:
        raise ScenarioError(key, value, expected, source)

    # the run
    if r.duration < dt:
        refuse("run.duration", r.duration, f"must be at least one control period, run.dt = {dt:g} s")
    if r.tf_rate * dt > 1.0 + 1e-9:
        refuse("run.tf_rate", r.tf_rate, f"must be ≤ 1/run.dt = {1.0 / dt:g} Hz (one transform per period)")
    if r.flush_every < dt:
        refuse("run.flush_every", r.flush_every, f"must be ≥ run.dt = {dt:g} s (one flush per period at most)")
    if sen.cutoff * 2.0 * dt > 1.0 + 1e-9:
        refuse("sensor.cutoff", sen.cutoff, f"must be ≤ 1/(2·run.dt) = {0.5 / dt:g} Hz (Nyquist), or 0: no low-pass")
    if len(sen.bias) != 2:
        refuse("sensor.bias", list(sen.bias), "two numbers [N] (in-plane components)")
    # the OTG (comanip.otg.OTGParams and Thresholds refuse the same, with their own names)
    if c.v0 > c.v_max:
        refuse("controller.v0", c.v0, f"must be ≤ controller.v_max = {c.v_max} m/s (ISO 10218-1's hand-guiding "
               "speed by default); raise v_max explicitly to go faster")
    for key, eps in (("controller.eps_r", c.eps_r), ("controller.eps_f", c.eps_f)):
        if dt > eps:
            refuse(key, eps, f"must be ≥ run.dt = {dt:g} s so that every transient is sampled; lengthen it "
                   "or shorten run.dt")
    hyst = OTG_DEFAULT_HYSTERESIS if c.hysteresis is None else c.hysteresis
    default = " (its default)" if c.hysteresis is None else ""
    if not c.threshold_pos - hyst >= 0.0:
        refuse("controller.threshold_pos", c.threshold_pos,
               f"must be ≥ controller.hysteresis = {hyst:g} N{default}: its off level, threshold_pos − hysteresis, "
               "would be below 0; lower controller.hysteresis or raise the threshold")
    if not c.threshold_neg + hyst <= 0.0:
        refuse("controller.threshold_neg", c.threshold_neg,
               f"must be ≤ −{hyst:g} N, −controller.hysteresis{default}: its off level, threshold_neg + hysteresis, "
               "would be above 0; lower controller.hysteresis or lower the threshold")
    level = max(c.threshold_pos, -c.threshold_neg)
    if c.force_max is not None and not c.force_max > level:
        refuse("controller.force_max", c.force_max, f"must be > the largest threshold, {level:g} N (a force "
               "beyond it is a sensor fault: no motion could start)")
    if c.force_max is None and not OTG_DEFAULT_FORCE_MAX > level:
        key, value = (("controller.threshold_pos", c.threshold_pos) if c.threshold_pos >= -c.threshold_neg
                      else ("controller.threshold_neg", c.threshold_neg))
        refuse(key, value, f"must be under controller.force_max = {OTG_DEFAULT_FORCE_MAX:g} N in magnitude (its "
               "default: a force beyond it is a sensor fault); raise controller.force_max")
    if c.stale_timeout is not None and c.stale_timeout < dt:
        refuse("controller.stale_timeout", c.stale_timeout, f"must be ≥ run.dt = {dt:g} s (a fresh sample cannot "
               "come more often)")
    # the operator's kind
    if op.kind == "csv" and not op.path:
        refuse("operator.path", None, "a CSV file path (operator.kind = 'csv')")
    if op.kind == "sine" and op.period < 2.0 * dt:
        refuse("operator.period", op.period, f"must be ≥ 2·run.dt = {2.0 * dt:g} s (a sine sampled twice per "
               "period at least)")
    if op.kind == "step" and not op.t_off > op.t_on:
        refuse("operator.t_off", op.t_off, f"must be after operator.t_on = {op.t_on:g} s")
    if op.kind == "ramp" and not op.t_end >= op.t_start + op.rise:
        refuse("operator.t_end", op.t_end, f"must be at or after operator.t_start + operator.rise = "
               f"{op.t_start + op.rise:g} s")
    if op.kind == "table":
        if not op.times:
            refuse("operator.times", [], "at least one time [s]")
        if len(op.values) != len(op.times):
            refuse("operator.values", f"<{len(op.values)} entries>", f"one value per time ({len(op.times)} times)")
        for i, (a, b) in enumerate(zip(op.times, op.times[1:])):
            if not b > a:
                refuse(f"operator.times[{i + 1}]", b, f"must be after operator.times[{i}] = {a:g} s (strictly "
                       "increasing times)")
    if op.kind == "goal" and (op.goal is None) == (op.goal_active is None):
        refuse("operator.goal", op.goal, "exactly one of operator.goal (in-plane position [m]) or "
               "operator.goal_active (active joint angles) for operator.kind = 'goal'")
    if op.goal is not None and len(op.goal) != 2:
        refuse("operator.goal", list(op.goal), "two in-plane coordinates [m]")
    if op.kind == "goal" and not op.regrab_distance > op.release_distance:
        refuse("operator.regrab_distance", op.regrab_distance, f"must exceed operator.release_distance = "
               f"{op.release_distance:g} m")
