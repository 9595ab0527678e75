"""Building a run's objects from a scenario: the arm its ``[robot]`` section names.

Kept apart from :mod:`comanip.scenario` (the schema, which imports neither Pinocchio nor numpy, so that parsing
and ``--help`` stay light) and from the CLI (:mod:`comanip.cli.run`), so that the simulation, the sweep and the
benchmarks build the same arm the command line does without importing a CLI module.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from comanip.data import resolve_urdf
from comanip.scenario import Scenario, check_fits_arm

if TYPE_CHECKING:
    from comanip.model import PlanarArm

__all__ = ["load_arm"]


def load_arm(scenario: Scenario, *, urdf: str | None = None, xml: str | None = None,
             source: str | None = None) -> PlanarArm:
    """The arm a scenario's ``[robot]`` names (or ``urdf``/``xml`` with the same passive/handle/lock options).

    ``urdf`` is a shipped robot's name (``penducobot``) or a path, relative to the scenario's folder. The
    scenario's own robot (neither ``urdf`` nor ``xml`` given) is checked against the scenario with
    :func:`comanip.scenario.check_fits_arm` (lengths of the per-joint keys, the start within the URDF limits).
    """
    from comanip.model import PlanarArm  # Pinocchio loads on first use, not on import

    r = scenario.robot
    kwargs = dict(passive=r.passive, handle=r.handle, handle_offset=r.handle_offset, lock=list(r.lock))
    if xml is not None:
        return PlanarArm.from_xml(xml, source=source or "<xml>", **kwargs)
    arm = PlanarArm.from_urdf(resolve_urdf(urdf or r.urdf, scenario.base_dir), **kwargs)
    if urdf is None:
        check_fits_arm(scenario, arm)
    return arm
