"""Property-based tests of the OTGs on generated force programs (hypothesis).

2000 force sequences (1200 1-D, 800 2-D) built from segments: constant levels, noise around
the thresholds, ramps, sines, sign/direction flips, rotations, NaN/inf/out-of-range bursts and
missing samples, with random rise/fall times, speeds, hysteresis, filter and switch durations
(``tests/otg_programs.py``, shared with ``benchmarks/otg_fuzz.py``, which runs 10⁵ of them).

Every cycle is checked against the stated bounds (``OTGParams.bounds``), and the events against
an independent reference: the documented filter, Schmitt trigger and fault rules.

The properties are parametrised over the backends of ``otg_programs.OTG_BACKENDS`` (every implementation of
the OTG contract). The suite runs these derandomised (the ``ci`` profile of ``tests/conftest.py``);
``--hypothesis-seed=N`` runs them on the draws of seed N instead.
"""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from otg_programs import OTG_BACKENDS, violations_1d, violations_2d
from otg_strategies import SETTINGS, program_1d, program_2d


@pytest.mark.parametrize("backend", sorted(OTG_BACKENDS))
@settings(max_examples=1200, **SETTINGS)
@given(prog=program_1d())
def test_1d_generator_properties(backend, prog):
    assert violations_1d(*prog, model_class=OTG_BACKENDS[backend][0]) == []


@pytest.mark.parametrize("backend", sorted(OTG_BACKENDS))
@settings(max_examples=800, **SETTINGS)
@given(prog=program_2d())
def test_2d_generator_properties(backend, prog):
    assert violations_2d(*prog, model_class=OTG_BACKENDS[backend][1]) == []
