"""A scenario from its TOML file (read safely: UTF-8, bounded size) and checked against the arm it will drive."""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from comanip.exceptions import ComanipError
from comanip.scenario.ranges import MAX_SCENARIO_BYTES, ScenarioError
from comanip.scenario.schema import Scenario, parse_scenario

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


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
    """Check the scenario's per-joint values against the robot it runs on (a :class:`~comanip.model.PlanarArm`),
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
        data = parse_toml(text, str(p))
    except RecursionError:
        raise ScenarioError("(syntax)", str(p), "TOML whose arrays and tables are nested at most a few hundred "
                            "deep (a scenario needs two levels)") from None
    return parse_scenario(data, base_dir=p.parent.resolve(), source=str(p))


def parse_toml(text: str, source: str,
               error: Callable[[str, object, str], Exception] = ScenarioError) -> dict[str, Any]:
    """``text`` parsed as TOML; a syntax error raises ``error("(syntax)", source, "valid TOML: ...")`` (a scenario
    file's, or a sweep file's, error)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error("(syntax)", source, f"valid TOML: {e}") from e


def paper_scenario_path() -> Path:
    """The paper's §4.5 scenario shipped with comanip (``examples/penducobot_paper.toml``)."""
    here = Path(__file__).resolve().parent.parent  # the comanip package
    for candidate in (here / "scenarios" / "penducobot_paper.toml", here.parent / "examples" / "penducobot_paper.toml"):
        if candidate.is_file():
            return candidate
    raise ComanipError("the paper scenario is missing from this installation; reinstall comanip")
