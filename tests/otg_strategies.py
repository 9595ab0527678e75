"""Hypothesis strategies of the OTG force programs of ``otg_programs`` (kept apart so that the fuzz benchmark,
which shares ``otg_programs``, needs no hypothesis), and the settings the OTG property tests share."""

from __future__ import annotations

from hypothesis import HealthCheck
from hypothesis import strategies as st
from otg_programs import draw_program_1d, draw_program_2d

__all__ = ["SETTINGS", "HypothesisDraw", "program_1d", "program_2d"]

#: the programs are long and their draws large: no deadline, no too-slow / too-large health checks
SETTINGS = {"deadline": None, "suppress_health_check": [HealthCheck.too_slow, HealthCheck.data_too_large]}


class HypothesisDraw:
    """The draw interface of ``otg_programs`` on hypothesis' ``draw`` (so that failures shrink)."""

    def __init__(self, draw) -> None:
        self.draw = draw

    def choice(self, options):
        return self.draw(st.sampled_from(options))

    def floats(self, lo, hi):
        return self.draw(st.floats(lo, hi))

    def integers(self, lo, hi):
        return self.draw(st.integers(lo, hi))


@st.composite
def program_1d(draw):
    return draw_program_1d(HypothesisDraw(draw))


@st.composite
def program_2d(draw):
    return draw_program_2d(HypothesisDraw(draw))
