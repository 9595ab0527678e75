"""Scenario files (TOML): everything one co-manipulation run needs, validated before anything runs.

A scenario has the sections ``[robot]``, ``[controller]``, ``[plant]``, ``[sensor]``, ``[operator]``,
``[run]`` and ``[output]``; every key is optional and has the default of the dataclass below. Unknown keys
and invalid values are errors that name the key (``controller.eps_r``) and say what is allowed.

Angles are numbers in radians or strings with a ``deg`` suffix (``"-45deg"``).

**Ranges.** Every numeric key has a sane range, :data:`KEY_RANGES` (one table; each section's docstring lists
its part), checked when the scenario loads, and the rules between keys of :data:`KEY_RULES` (a run lasts at
least one control period, a rate is at most ``1/dt``, the OTG's constraints on its parameters): a value outside
them is refused with a one-line :class:`ScenarioError` that names the key, the range and the file, before
anything is built. The ranges bound what a run may ask for (a day of simulated time, 1000 RK4 substeps, 200
grid points per joint, delays of 2 s…), never memory: a longer run is several runs.

A scenario file is read as UTF-8 (a byte-order mark is accepted), at most :data:`MAX_SCENARIO_BYTES`; binary
data, a file too large or TOML nested too deep for the parser are refused with one line naming the file.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import re
import sys
import textwrap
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
    "KEY_RANGES",
    "KEY_RULES",
    "MAX_DURATION",
    "MAX_SCENARIO_BYTES",
    "ControllerSection",
    "KeyRange",
    "OperatorSection",
    "OutputSection",
    "PlantSection",
    "RobotSection",
    "RunSection",
    "Scenario",
    "ScenarioError",
    "SensorSection",
    "check_duration",
    "check_fits_arm",
    "key_ranges_markdown",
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
# ranges                                                                       #
# --------------------------------------------------------------------------- #
#: Longest run [s] a scenario or ``--duration`` may ask for: 24 h of simulated time (a longer study is several
#: runs). Not a memory bound: the log is written as the run goes.
MAX_DURATION = 86_400.0
#: Largest scenario file read [bytes]: a scenario is a few kB; a long force recording belongs in a CSV file.
MAX_SCENARIO_BYTES = 4 * 1024 * 1024

_MIN_DT, _MAX_DT = 1e-5, 0.1
_TURNS = 4.0 * math.pi  # angles: two turns either way covers every configuration and direction
_FORCE = 1e4  # [N] a ton-force: hand guiding is tens of newtons, a crane's push a few hundred
_LENGTH = 100.0  # [m] planar arms and cranes are metres, not kilometres
_DELAY = 2.0  # [s] four times the slowest human reaction (0.15–0.5 s); a force sensor's latency is ms
_TABLE = 1_000_000  # entries of a force table (longer recordings: operator.kind = "csv")


@dataclass(frozen=True)
class KeyRange:
    """The values a numeric scenario key accepts: ``lo ≤ x ≤ hi`` (``<`` where open), and ``+inf`` when
    ``inf_ok`` (a time that never comes). For a list or a table the range holds for each entry; ``max_items``
    bounds their number. ``why`` says where the bounds come from."""

    lo: float
    hi: float
    unit: str = ""
    lo_open: bool = False
    hi_open: bool = False
    inf_ok: bool = False
    why: str = ""
    shown: str = ""  # the range as the docs show it, when the numbers alone would not read well
    max_items: int | None = None

    def __contains__(self, x: object) -> bool:
        if isinstance(x, bool) or not isinstance(x, int | float) or x != x:
            return False
        if self.inf_ok and x == math.inf:
            return True
        lo_ok = x > self.lo if self.lo_open else x >= self.lo
        hi_ok = x < self.hi if self.hi_open else x <= self.hi
        return lo_ok and hi_ok

    @property
    def interval(self) -> str:
        """The range in interval notation with its unit: ``(0, 86400] s``."""
        if self.shown:
            return self.shown
        text = f"{'(' if self.lo_open else '['}{_num(self.lo)}, {_num(self.hi)}{')' if self.hi_open else ']'}"
        text += f" {self.unit}" if self.unit else ""
        return text + (" or inf" if self.inf_ok else "")

    def expected(self) -> str:
        """What an error message says: ``must be > 0 and ≤ 86400 s (why)``."""
        if self.shown:
            text = f"must be in {self.shown}"
        else:
            lo = f"{'>' if self.lo_open else '≥'} {_num(self.lo)}"
            hi = f"{'<' if self.hi_open else '≤'} {_num(self.hi)}"
            text = f"must be {lo} and {hi}" + (f" {self.unit}" if self.unit else "")
            text += " (or inf)" if self.inf_ok else ""
        return text + (f" ({self.why})" if self.why else "")


def _num(x: float) -> str:
    if isinstance(x, int) and abs(x) >= 10**6:
        return f"{x:.3g}".replace("e+", "e")
    return f"{x:g}".replace("e+0", "e").replace("e-0", "e-").replace("e+", "e")


_ANGLE = KeyRange(-_TURNS, _TURNS, "rad", shown="[-720°, 720°] (±4π rad)", why="two turns either way")
_FORCE_RANGE = KeyRange(-_FORCE, _FORCE, "N", why="a ton-force")
_TIME = KeyRange(0.0, MAX_DURATION, "s", why="within a day of simulated time")
_TIME_OR_NEVER = KeyRange(0.0, MAX_DURATION, "s", inf_ok=True, why="within a day, or inf: never")

#: The range of every numeric scenario key (for a list or table: of each entry), checked when a scenario loads.
#: The rules between keys are :data:`KEY_RULES`.
KEY_RANGES: dict[str, KeyRange] = {
    "robot.handle_offset": KeyRange(-_LENGTH, _LENGTH, "m", why="planar arms and cranes are metres"),
    "robot.q_active": _ANGLE,
    "robot.q_passive": _ANGLE,
    "controller.v0": KeyRange(0.0, 10.0, "m/s", lo_open=True, why="40× ISO 10218-1's hand-guiding speed"),
    "controller.v_max": KeyRange(0.0, 10.0, "m/s", lo_open=True, why="40× ISO 10218-1's hand-guiding speed"),
    "controller.eps_r": KeyRange(0.0, 60.0, "s", lo_open=True, why="a transient of a minute is no hand guiding"),
    "controller.eps_f": KeyRange(0.0, 60.0, "s", lo_open=True, why="a transient of a minute is no hand guiding"),
    "controller.threshold_pos": KeyRange(0.0, _FORCE, "N", lo_open=True, why="a ton-force"),
    "controller.threshold_neg": KeyRange(-_FORCE, 0.0, "N", hi_open=True, why="a ton-force"),
    "controller.hysteresis": KeyRange(0.0, _FORCE, "N", why="a ton-force"),
    "controller.filter_tau": KeyRange(0.0, 10.0, "s", why="0: no filter; a slower filter hides the operator"),
    "controller.stale_timeout": KeyRange(0.0, 10.0, "s", lo_open=True, why="a sensor silent for 10 s is dead"),
    "controller.force_max": KeyRange(0.0, _FORCE, "N", lo_open=True, why="a ton-force"),
    "controller.turn_rate": KeyRange(0.0, 100.0, "rad/s", lo_open=True, why="16 turns per second"),
    "controller.Q": KeyRange(0.0, 1e12, why="LQR weights count by their ratios; a 1e27 spread is already "
                             "at the limit of double precision"),
    "controller.R": KeyRange(1e-15, 1e12, why="LQR weights count by their ratios; a 1e27 spread is already "
                             "at the limit of double precision"),
    "controller.schedule_points": KeyRange(1, 200, "per active joint", why="the refinement adds points where "
                                           "they are needed"),
    "controller.schedule_tol": KeyRange(0.0, 1.0, lo_open=True, hi_open=True, why="a relative error"),
    "controller.schedule_max_points": KeyRange(1, 100_000, why="one Riccati solve, about 1.5 ms, per point: "
                                               "at most 2.5 minutes of set-up"),
    "plant.mass_scale": KeyRange(1e-3, 1e3, why="a factor on a link's mass and inertia"),
    "plant.damping": KeyRange(0.0, 1e6, "N·m·s/rad", why="a joint's viscous damping"),
    "plant.substeps": KeyRange(1, 1000, "per control period", why="RK4 steps; more only costs time"),
    "plant.initial_error": _ANGLE,
    "plant.max_velocity": KeyRange(0.0, 1e4, "rad/s", lo_open=True, why="the divergence threshold"),
    "sensor.noise": KeyRange(0.0, _FORCE, "N", why="a ton-force"),
    "sensor.bias": _FORCE_RANGE,
    "sensor.cutoff": KeyRange(0.0, 5e4, "Hz", why="0: no low-pass; at most 1/(2·run.dt)"),
    "sensor.dropout": KeyRange(0.0, 1.0, hi_open=True, why="a probability"),
    "sensor.latency": KeyRange(0.0, _DELAY, "s", why="a force sensor's latency is milliseconds"),
    "sensor.seed": KeyRange(-(2**63), 2**63 - 1, shown="[-2⁶³, 2⁶³ − 1]", why="a 64-bit integer"),
    "sensor.faults": KeyRange(0.0, MAX_DURATION, "s", max_items=1000, shown="at most 1000 faults",
                              why="each is looked at every period"),
    "sensor.faults[].t_start": _TIME,
    "sensor.faults[].t_end": _TIME_OR_NEVER,
    "operator.direction_angle": _ANGLE,
    "operator.direction_rate": KeyRange(-100.0, 100.0, "rad/s", why="16 turns per second"),
    "operator.amplitude": _FORCE_RANGE,
    "operator.period": KeyRange(0.0, MAX_DURATION, "s", lo_open=True, why="within a day of simulated time"),
    "operator.phase": KeyRange(-_TURNS, _TURNS, "rad", shown="[-4π, 4π] rad", why="two turns either way"),
    "operator.offset": _FORCE_RANGE,
    "operator.level": _FORCE_RANGE,
    "operator.t_on": _TIME,
    "operator.t_off": _TIME_OR_NEVER,
    "operator.t_start": _TIME,
    "operator.rise": KeyRange(0.0, MAX_DURATION, "s", lo_open=True, why="within a day of simulated time"),
    "operator.t_end": _TIME_OR_NEVER,
    "operator.times": KeyRange(0.0, MAX_DURATION, "s", max_items=_TABLE, why="within a day of simulated time"),
    "operator.values": KeyRange(-_FORCE, _FORCE, "N", max_items=_TABLE, why="a ton-force"),
    "operator.goal": KeyRange(-_LENGTH, _LENGTH, "m", why="planar arms and cranes are metres"),
    "operator.goal_active": _ANGLE,
    "operator.stiffness": KeyRange(0.0, 1e6, "N/m", lo_open=True, why="a thousand times a human arm's"),
    "operator.damping": KeyRange(0.0, 1e6, "N·s/m", why="a thousand times a human arm's"),
    "operator.f_max": KeyRange(0.0, _FORCE, "N", lo_open=True, why="a ton-force"),
    "operator.delay": KeyRange(0.0, _DELAY, "s", why="four times the slowest human reaction"),
    "operator.release_distance": KeyRange(0.0, _LENGTH, "m", lo_open=True, why="planar arms and cranes are metres"),
    "operator.release_speed": KeyRange(0.0, 10.0, "m/s", lo_open=True, why="40× the hand-guiding speed"),
    "operator.regrab_distance": KeyRange(0.0, _LENGTH, "m", lo_open=True, why="planar arms and cranes are metres"),
    "run.duration": KeyRange(0.0, MAX_DURATION, "s", lo_open=True, why="24 h; a longer study is several runs"),
    "run.dt": KeyRange(_MIN_DT, _MAX_DT, "s", why="a control rate from 10 Hz to 100 kHz"),
    "run.tf_rate": KeyRange(0.0, 1e5, "Hz", lo_open=True, why="at most 1/run.dt; viewers advise 60 Hz"),
    "run.flush_every": KeyRange(0.0, 10.0, "s", lo_open=True, why="what a killed run may lose"),
}

#: The rules between keys, checked when a scenario loads (with the OTG's own constraints on its parameters,
#: so that a scenario that loads never fails later in :class:`~comanip.otg.OTGParams`).
KEY_RULES: tuple[str, ...] = (
    "run.duration ≥ run.dt (at least one control period; also for --duration)",
    "run.dt ≤ min(controller.eps_r, controller.eps_f) (every transient sampled)",
    "run.tf_rate ≤ 1/run.dt; run.flush_every ≥ run.dt; sensor.cutoff ≤ 1/(2·run.dt) (Nyquist)",
    "controller.v0 ≤ controller.v_max",
    "controller.hysteresis (default 1 N) ≤ min(controller.threshold_pos, −controller.threshold_neg)",
    "controller.force_max (default 150 N) > max(controller.threshold_pos, −controller.threshold_neg)",
    "controller.stale_timeout ≥ run.dt",
    "controller.schedule_points ^ (number of active joints) ≤ controller.schedule_max_points (checked "
    "against the robot)",
    "operator.period ≥ 2·run.dt (sine); operator.t_off > operator.t_on (step); operator.t_end ≥ "
    "operator.t_start + operator.rise (ramp); operator.times strictly increasing, one operator.values entry "
    "per time (table); operator.regrab_distance > operator.release_distance (goal)",
    "sensor.faults[i].t_end > sensor.faults[i].t_start; sensor.bias has 2 entries; operator.goal has 2",
)

# defaults of the OTG that a scenario leaves unset (comanip.otg.Thresholds, OTGParams), mirrored here so that
# loading a scenario imports no numpy; tests/test_hostile_scenario.py checks them against the OTG's
_OTG_DEFAULT_HYSTERESIS = 1.0
_OTG_DEFAULT_FORCE_MAX = 150.0


def key_ranges_markdown() -> str:
    """The ranges of :data:`KEY_RANGES` and the rules of :data:`KEY_RULES` as a Markdown table and list."""
    lines = ["| key | range | why |", "| --- | --- | --- |"]
    for key, r in KEY_RANGES.items():
        lines.append(f"| `{key}` | {r.interval} | {r.why} |")
    lines += ["", "Between keys:", ""] + [f"- {rule}" for rule in KEY_RULES]
    return "\n".join(lines)


def check_duration(value: object, dt: float, *, option: str = "--duration", source: str = "") -> float:
    """A run's duration [s] given outside the scenario (``--duration``, ``simulate(duration=...)``), checked as
    ``run.duration`` is: finite, at most :data:`MAX_DURATION`, and at least one control period ``dt``.

    Raises:
        ScenarioError: naming ``option``.
    """
    rng = KEY_RANGES["run.duration"]
    if isinstance(value, bool) or not isinstance(value, int | float) or value not in rng:
        raise ScenarioError(option, value, rng.expected(), source)
    if value < dt:
        raise ScenarioError(option, value, f"must be at least one control period, run.dt = {dt:g} s", source)
    return float(value)


def _check_range(key: str, rkey: str, value: Any, source: str) -> None:
    """``value`` (a number, or a list or table of them) within ``KEY_RANGES[rkey]``; ``key`` is what the error
    names."""
    rng = KEY_RANGES[rkey]
    if isinstance(value, str) or value is None:  # "hanging", an unset optional
        return
    if isinstance(value, tuple | dict):
        if rng.max_items is not None and len(value) > rng.max_items:
            raise ScenarioError(key, f"<{len(value)} entries>", f"at most {rng.max_items} entries ({rng.why})",
                                source)
        items = value.items() if isinstance(value, dict) else enumerate(value)
        for k, x in items:
            sub = f"{key}.{k}" if isinstance(value, dict) else f"{key}[{k}]"
            if not isinstance(x, dict):  # sensor.faults' tables: their own ranges
                _check_range(sub, rkey, x, source)
        return
    if value not in rng:
        raise ScenarioError(key, value, rng.expected(), source)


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


_SECTIONS: dict[str, type] = {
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
    for name, cls in _SECTIONS.items():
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
                    _check_range(f"{dotted}[{i}].{k}", f"{dotted}[].{k}", x, source)
                if fault.get("kind", "nan") not in ("nan", "dropout"):
                    raise ScenarioError(f"{dotted}[{i}].kind", fault["kind"], "one of 'nan', 'dropout'", source)
                if not fault["t_end"] > fault["t_start"]:
                    raise ScenarioError(f"{dotted}[{i}].t_end", fault["t_end"], "must be after t_start", source)
        if dotted in KEY_RANGES:
            _check_range(dotted, dotted, v, source)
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
    hyst = _OTG_DEFAULT_HYSTERESIS if c.hysteresis is None else c.hysteresis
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
    if c.force_max is None and not _OTG_DEFAULT_FORCE_MAX > level:
        key, value = (("controller.threshold_pos", c.threshold_pos) if c.threshold_pos >= -c.threshold_neg
                      else ("controller.threshold_neg", c.threshold_neg))
        refuse(key, value, f"must be under controller.force_max = {_OTG_DEFAULT_FORCE_MAX:g} N in magnitude (its "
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
    the URDF's position limits (where the URDF has some); ``Q ≥ 0`` and ``R > 0``; the gain schedule's first
    grid, ``schedule_points ^ n_active``, within ``controller.schedule_max_points``.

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
    if c.schedule_points is not None and c.schedule_points > 1 and c.schedule_points**na > c.schedule_max_points:
        raise ScenarioError(
            "controller.schedule_points", c.schedule_points,
            f"{c.schedule_points}^{na} = {c.schedule_points**na} grid points over the {na} active joints "
            f"{list(arm.active_names)}: at most controller.schedule_max_points = {c.schedule_max_points}; lower "
            "schedule_points or raise schedule_max_points", src,
        )


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a TOML scenario file (UTF-8, a byte-order mark accepted, at most
    :data:`MAX_SCENARIO_BYTES`).

    Raises:
        ComanipError: the file is missing or unreadable.
        ScenarioError: not UTF-8 text, too large, not TOML (or nested too deep for the parser), or a key refused.
    """
    p = Path(path)
    if p.is_dir():
        raise ComanipError(f"scenario {str(path)!r} is a directory; name a scenario TOML file in it")
    if not p.is_file():
        raise ComanipError(f"scenario file not found: {str(path)!r}; check the path, or run without one for "
                           "the paper's scenario")
    try:
        with p.open("rb") as f:
            raw = f.read(MAX_SCENARIO_BYTES + 1)
    except OSError as e:
        raise ComanipError(f"cannot read the scenario file {str(p)!r}: {e.strerror or e}") from e
    if len(raw) > MAX_SCENARIO_BYTES:
        raise ScenarioError("(file)", str(p), f"a scenario file of at most {MAX_SCENARIO_BYTES // 2**20} MiB "
                            "(a long force recording belongs in a CSV file: operator.kind = 'csv')")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ScenarioError("(file)", str(p), f"UTF-8 text (a TOML scenario), but byte 0x{raw[e.start]:02x} at "
                            f"offset {e.start} is not UTF-8: check that this is the scenario file") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError("(syntax)", str(p), f"valid TOML: {e}") from e
    except RecursionError:
        raise ScenarioError("(syntax)", str(p), "TOML whose arrays and tables are nested at most a few hundred "
                            "deep (a scenario needs two levels)") from None
    return parse_scenario(data, base_dir=p.parent.resolve(), source=str(p))


def paper_scenario_path() -> Path:
    """The paper's §4.5 scenario shipped with comanip (``examples/penducobot_paper.toml``)."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "scenarios" / "penducobot_paper.toml", here.parent / "examples" / "penducobot_paper.toml"):
        if candidate.is_file():
            return candidate
    raise ComanipError("the paper scenario is missing from this installation; reinstall comanip")
