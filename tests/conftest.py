"""Test-suite configuration: hypothesis profiles.

* ``ci`` (the default): derandomised — every run of the suite draws the same examples, so a red test is
  the code's doing, not the seed's; no example database.
* ``random``: hypothesis' own behaviour, new draws on every run (``--hypothesis-profile=random``). Giving
  ``--hypothesis-seed=N`` without a profile selects it, so that the seed takes effect (a derandomised
  profile ignores seeds).

Longer randomised runs of the trajectory generators belong in ``benchmarks/otg_fuzz.py``.
"""

from __future__ import annotations

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.register_profile("random", print_blob=True)


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config: pytest.Config) -> None:
    # runs before hypothesis' own pytest_configure, which then loads an explicit --hypothesis-profile
    seeded = config.getoption("--hypothesis-seed", default=None) is not None
    settings.load_profile("random" if seeded else "ci")
