"""Scenario files (TOML): everything one co-manipulation run needs, validated before anything runs.

A scenario has the sections ``[robot]``, ``[controller]``, ``[plant]``, ``[sensor]``, ``[operator]``,
``[run]`` and ``[output]``; every key is optional and has the default of the dataclass below. Unknown keys
and invalid values are errors that name the key (``controller.eps_r``) and say what is allowed.

Angles are numbers in radians or strings with a ``deg`` suffix (``"-45deg"``).
"""

from __future__ import annotations

import dataclasses
import math
import re
import sys
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from comanip.exceptions import ComanipError, InvalidParameter

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "ControllerSection",
    "OperatorSection",
    "OutputSection",
    "PlantSection",
    "RobotSection",
    "RunSection",
    "Scenario",
    "ScenarioError",
    "SensorSection",
    "check_fits_arm",
    "load_scenario",
    "paper_scenario_path",
    "parse_angle",
    "parse_scenario",
]


class ScenarioError(InvalidParameter):
    """A scenario key is unknown or its value invalid; ``key`` is the dotted name (``controller.eps_r``)."""

    def __init__(self, key: str, value: object, expected: str, source: str = "") -> None:
        self.key = key
        self.source = source
        super().__init__(key, value, expected)
        if source:
            self.args = (f"{self.args[0][:-1]} (in {source}).",)


Angle = typing.NewType("Angle", float)  # radians; "…deg" strings accepted

_DEG = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(deg|rad)?\s*$")


def parse_angle(key: str, value: object) -> float:
    """An angle [rad] from a number (radians) or a string ``"-45deg"`` / ``"0.3rad"`` / ``"0.3"``."""
    return _angle(key, value)


def _angle(key: str, value: object) -> float:
    if isinstance(value, bool):
        raise ScenarioError(key, value, "an angle: a number [rad] or a string like '-45deg'")
    if isinstance(value, int | float):
        x = float(value)
    elif isinstance(value, str) and (m := _DEG.match(value)):
        x = float(m.group(1))
        if m.group(2) == "deg":
            x = math.radians(x)
    else:
        raise ScenarioError(key, value, "an angle: a number [rad] or a string like '-45deg'")
    if not math.isfinite(x):
        raise ScenarioError(key, value, "a finite angle")
    return x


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
    control period; schedule_points: grid points per active joint of the gain schedule (1: the paper's single
    design point at the initial configuration); schedule_tol: the grid is refined until the interpolated gain
    is within this relative error of the exact one at every interval's midpoint; schedule_max_points: the
    refinement stops at this many grid points in all (with a warning); compensate_operator:
    subtract the measured operator torque
    Jᵀ F from the command (the paper's τ = C_m + C_h).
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
    discrete: bool = False
    schedule_points: int = 15
    schedule_tol: float = 2e-3
    schedule_max_points: int = 2000
    compensate_operator: bool = True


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


_SECTIONS: dict[str, type] = {
    "robot": RobotSection,
    "controller": ControllerSection,
    "plant": PlantSection,
    "sensor": SensorSection,
    "operator": OperatorSection,
    "run": RunSection,
    "output": OutputSection,
}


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
            if section not in _SECTIONS or not name:
                raise ScenarioError(key, value, f"a key 'section.name' with section one of {sorted(_SECTIONS)}")
            data.setdefault(section, {})[name] = value
        return parse_scenario(data, base_dir=self.base_dir, source=self.source)

    def to_dict(self) -> dict[str, Any]:
        """The scenario as TOML-ready data (None values dropped)."""
        out: dict[str, Any] = {"name": self.name, "description": self.description}
        for name in _SECTIONS:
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
    return {float: "a number", int: "an integer", bool: "true or false", str: "a string"}.get(tp, str(tp))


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
        return _angle(key, value)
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
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(key, value, "an integer")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ScenarioError(key, value, "true or false")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ScenarioError(key, value, "a string")
        return value
    if typing.get_origin(tp) is None and tp is Any:
        return value
    if tp == dict[str, Any]:
        return value
    raise AssertionError(f"unhandled type {tp!r} for {key}")  # pragma: no cover


_CHOICES = {
    "plant.model": ("nonlinear", "linear"),
    "operator.kind": ("sine", "step", "ramp", "table", "csv", "goal"),
    "operator.direction": ("tangent", "fixed", "rotating"),
}
_STRING_CHOICES = {"robot.q_passive": ("hanging",)}  # a string here must be one of these (else an angle)
_POSITIVE = {
    "controller.v0", "controller.v_max", "controller.eps_r", "controller.eps_f", "run.duration", "run.dt",
    "run.tf_rate", "run.flush_every", "operator.period", "operator.rise", "operator.stiffness",
    "operator.f_max", "operator.release_distance", "operator.release_speed", "operator.regrab_distance",
    "plant.max_velocity", "controller.schedule_points", "plant.substeps", "controller.schedule_tol",
    "controller.schedule_max_points",
}
_NONNEGATIVE = {
    "controller.filter_tau", "sensor.noise", "sensor.cutoff", "sensor.latency", "operator.delay",
    "operator.damping", "operator.t_on", "operator.t_start",
}


def _parse_section(name: str, cls: type, raw: Any, source: str) -> Any:
    if not isinstance(raw, dict):
        raise ScenarioError(name, raw, f"a table [{name}]", source)
    hints = typing.get_type_hints(cls, globalns={**globals(), "Angle": Angle})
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
        if dotted in _POSITIVE and not v > 0:
            raise ScenarioError(dotted, value, "must be > 0", source)
        if dotted in _NONNEGATIVE and not v >= 0:
            raise ScenarioError(dotted, value, "must be ≥ 0", source)
        if dotted == "sensor.dropout" and not 0 <= v < 1:
            raise ScenarioError(dotted, value, "a probability in [0, 1)", source)
        if dotted == "sensor.faults":
            for i, fault in enumerate(v):
                keys = {"t_start", "t_end", "kind"}
                if not isinstance(fault, dict) or set(fault) - keys or not {"t_start", "t_end"} <= set(fault):
                    raise ScenarioError(f"{dotted}[{i}]", fault, "a table {t_start, t_end, kind}", source)
                for k in ("t_start", "t_end"):
                    _coerce(f"{dotted}[{i}].{k}", fault[k], float)
                if fault.get("kind", "nan") not in ("nan", "dropout"):
                    raise ScenarioError(f"{dotted}[{i}].kind", fault["kind"], "one of 'nan', 'dropout'", source)
                if not fault["t_end"] > fault["t_start"]:
                    raise ScenarioError(f"{dotted}[{i}].t_end", fault["t_end"], "must be after t_start", source)
        kwargs[key] = v
    return cls(**kwargs)


def parse_scenario(data: dict[str, Any], *, base_dir: Path | None = None, source: str = "<dict>") -> Scenario:
    """Validate scenario data (as read from TOML)."""
    if not isinstance(data, dict):
        raise ScenarioError("(top level)", data, "a table of sections", source)
    allowed = {"name", "description", *_SECTIONS}
    for key in data:
        if key not in allowed:
            allowed_text = ", ".join(sorted(allowed))
            raise ScenarioError(key, data[key], f"unknown section or key; allowed: {allowed_text}", source)
    for key in ("name", "description"):
        if key in data and not isinstance(data[key], str):
            raise ScenarioError(key, data[key], "a string", source)
    sections = {name: _parse_section(name, cls, data.get(name, {}), source) for name, cls in _SECTIONS.items()}
    c = sections["controller"]
    if c.v0 > c.v_max:
        raise ScenarioError(
            "controller.v0", c.v0,
            f"must be ≤ controller.v_max = {c.v_max} m/s (ISO 10218-1's hand-guiding speed by default); "
            "raise v_max explicitly to go faster", source,
        )
    if not c.threshold_pos > 0 > c.threshold_neg:
        raise ScenarioError(
            "controller.threshold_pos", (c.threshold_pos, c.threshold_neg),
            "threshold_pos must be > 0 and threshold_neg < 0 [N]", source,
        )
    r = sections["run"]
    if r.dt > r.duration:
        raise ScenarioError("run.dt", r.dt, f"must be smaller than run.duration = {r.duration} s", source)
    op = sections["operator"]
    if op.kind == "csv" and not op.path:
        raise ScenarioError("operator.path", None, "a CSV file path (operator.kind = 'csv')", source)
    if op.kind == "goal" and (op.goal is None) == (op.goal_active is None):
        raise ScenarioError(
            "operator.goal", op.goal, "exactly one of operator.goal (in-plane position [m]) or "
            "operator.goal_active (active joint angles) for operator.kind = 'goal'", source,
        )
    if op.goal is not None and len(op.goal) != 2:
        raise ScenarioError("operator.goal", list(op.goal), "two in-plane coordinates [m]", source)
    return Scenario(
        name=data.get("name", "scenario"),
        description=data.get("description", ""),
        base_dir=base_dir or Path.cwd(),
        source=source,
        **sections,
    )


def _limits(arm: Any, i: int) -> tuple[float, float] | None:
    """The URDF position limits [rad] of joint ``i``, or None where there are none (missing, zero, or a
    continuous joint loaded as ±1e10)."""
    lo, hi = float(arm.lower_limit[i]), float(arm.upper_limit[i])
    if math.isfinite(lo) and math.isfinite(hi) and hi > lo and hi - lo < 1e9:
        return lo, hi
    return None


def _check_in_limits(key: str, value: float, arm: Any, i: int, source: str) -> None:
    lim = _limits(arm, i)
    if lim is None:
        return
    lo, hi = lim
    tol = 1e-12 * max(1.0, abs(lo), abs(hi))
    if not lo - tol <= value <= hi + tol:
        raise ScenarioError(
            key, value, f"{math.degrees(value):.6g}° is outside the URDF limits of joint {arm.joint_names[i]!r}, "
            f"[{math.degrees(lo):.6g}°, {math.degrees(hi):.6g}°] = [{lo:.6g}, {hi:.6g}] rad", source,
        )


def _check_length(key: str, values: tuple[Any, ...] | None, n: int, what: str, source: str) -> None:
    if values is not None and len(values) != n:
        raise ScenarioError(key, list(values), f"needs {n} value{'s' if n != 1 else ''}, {what}", source)


def check_fits_arm(scenario: Scenario, arm: Any) -> None:
    """Check the scenario's per-joint values against the robot it runs on (a :class:`~comanip.robot.PlanarArm`),
    before anything runs: the lengths of ``robot.q_active``, ``controller.Q`` / ``R``, ``plant.initial_error``
    and ``operator.goal_active``; the start (``robot.q_active``, ``robot.q_passive``) and ``goal_active`` within
    the URDF's position limits (where the URDF has some); ``Q ≥ 0`` and ``R > 0``.

    Raises:
        ScenarioError: naming the key, what it needs and the scenario file.
    """
    src = scenario.source
    act = list(arm.active_indices)
    na, n = len(act), int(arm.n)
    active = f"one per active joint {list(arm.active_names)}"
    r, c, op = scenario.robot, scenario.controller, scenario.operator
    _check_length("robot.q_active", r.q_active, na, active, src)
    _check_length("controller.Q", c.Q, 2 * n, "one per state (q_active…, q_passive, q̇_active…, q̇_passive) = "
                  f"{[*arm.active_names, arm.passive_name]} and their velocities", src)
    _check_length("controller.R", c.R, na, active, src)
    _check_length("plant.initial_error", scenario.plant.initial_error, n, f"one per joint {list(arm.joint_names)}",
                  src)
    _check_length("operator.goal_active", op.goal_active, na, active, src)
    for key, values, ok, rule in (("controller.Q", c.Q, lambda x: math.isfinite(x) and x >= 0, "≥ 0"),
                                  ("controller.R", c.R, lambda x: math.isfinite(x) and x > 0, "> 0")):
        for k, x in enumerate(values or ()):
            if not ok(x):
                raise ScenarioError(f"{key}[{k}]", x, f"a finite weight {rule}", src)
    for key, values in (("robot.q_active", r.q_active), ("operator.goal_active", op.goal_active)):
        for k, x in enumerate(values or ()):
            _check_in_limits(f"{key}[{k}]", float(x), arm, act[k], src)
    if not isinstance(r.q_passive, str):
        _check_in_limits("robot.q_passive", float(r.q_passive), arm, int(arm.passive_index), src)


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a TOML scenario file."""
    p = Path(path)
    if not p.is_file():
        raise ComanipError(f"scenario file not found: {str(path)!r}; check the path, or run without one for "
                           "the paper's scenario")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError("(syntax)", str(p), f"valid TOML: {e}") from e
    return parse_scenario(data, base_dir=p.parent.resolve(), source=str(p))


def paper_scenario_path() -> Path:
    """The paper's §4.5 scenario shipped with comanip (``examples/penducobot_paper.toml``)."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "scenarios" / "penducobot_paper.toml", here.parent / "examples" / "penducobot_paper.toml"):
        if candidate.is_file():
            return candidate
    raise ComanipError("the paper scenario is missing from this installation; reinstall comanip")
