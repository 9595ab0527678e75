"""The ranges of a scenario's keys and the rules between them (see :mod:`comanip.scenario`): one table,
:data:`KEY_RANGES`, checked when a scenario loads, and the angle syntax (radians, or a ``deg`` suffix)."""

from __future__ import annotations

import math
import re
import typing
from dataclasses import dataclass
from typing import Any

from comanip.exceptions import InvalidParameter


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
    return angle_value(key, value)


def angle_value(key: str, value: object) -> float:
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
OTG_DEFAULT_HYSTERESIS = 1.0
OTG_DEFAULT_FORCE_MAX = 150.0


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


def check_range(key: str, rkey: str, value: Any, source: str) -> None:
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
                check_range(sub, rkey, x, source)
        return
    if value not in rng:
        raise ScenarioError(key, value, rng.expected(), source)
