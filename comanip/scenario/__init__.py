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

from comanip.scenario.loading import check_fits_arm, load_scenario, paper_scenario_path
from comanip.scenario.ranges import (
    KEY_RANGES,
    KEY_RULES,
    MAX_DURATION,
    MAX_SCENARIO_BYTES,
    KeyRange,
    ScenarioError,
    check_duration,
    key_ranges_markdown,
    parse_angle,
)
from comanip.scenario.schema import (
    ControllerSection,
    OperatorSection,
    OutputSection,
    PlantSection,
    RobotSection,
    RunSection,
    Scenario,
    SensorSection,
    parse_scenario,
)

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
