"""Where the robot descriptions live: the URDFs shipped with comanip and example-robot-data's."""

from __future__ import annotations

import importlib.metadata
import os
from pathlib import Path

from comanip.exceptions import ComanipError, URDFFileNotFound

__all__ = ["example_robot_data_urdf", "penducobot_urdf", "resolve_urdf", "shipped_urdf", "shipped_urdfs"]


def _urdf_dir() -> Path:
    here = Path(__file__).resolve().parent
    for candidate in (here / "urdf", here.parent / "urdf"):  # installed wheel, then source tree
        if candidate.is_dir():
            return candidate
    raise ComanipError(
        f"comanip's URDF folder is missing (looked in {here / 'urdf'} and {here.parent / 'urdf'}); "
        "reinstall comanip with `pip install .` from its source tree."
    )


def shipped_urdfs() -> dict[str, Path]:
    """The robots shipped with comanip, by name (file stem)."""
    return {p.stem: p for p in sorted(_urdf_dir().glob("*.urdf"))}


def shipped_urdf(name: str) -> Path:
    """Path of a shipped URDF by name, e.g. ``"penducobot"``."""
    robots = shipped_urdfs()
    if name not in robots:
        raise URDFFileNotFound(f"{name} (shipped robots: {', '.join(robots) or 'none'})")
    return robots[name]


def resolve_urdf(urdf: str | os.PathLike[str], base_dir: str | os.PathLike[str] | None = None) -> Path:
    """The URDF file that ``urdf`` names: a shipped robot's name (``"crane_2dof"``, see :func:`shipped_urdfs`)
    or a path, relative to ``base_dir`` (default: the current directory). A shipped name wins over a file of
    the same name in the current directory; write ``./crane_2dof`` for the file.

    Raises:
        URDFFileNotFound: neither a shipped name nor a file (the message lists the shipped names).
    """
    shipped = shipped_urdfs()
    name = os.fspath(urdf)
    if name in shipped:
        return shipped[name]
    p = Path(name)
    if base_dir is not None and not p.is_absolute():
        p = Path(base_dir) / p
    if not p.is_file():
        raise URDFFileNotFound(str(p), shipped=list(shipped))
    return p


def penducobot_urdf() -> Path:
    """Path of ``urdf/penducobot.urdf``, the paper's reference robot."""
    return shipped_urdf("penducobot")


def example_robot_data_urdf(description: str, filename: str) -> Path:
    """A URDF of the ``example-robot-data`` distribution, found through its installed metadata.

    Example: ``example_robot_data_urdf("double_pendulum_description", "double_pendulum_simple.urdf")``.
    """
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as e:
        raise ComanipError(
            "example-robot-data is not installed: `pip install example-robot-data`."
        ) from e
    anchor = next((f for f in dist.files or () if str(f).endswith("share/example-robot-data/package.xml")), None)
    if anchor is None:
        raise ComanipError("example-robot-data is installed without its share/ folder; reinstall it.")
    root = Path(str(dist.locate_file(anchor))).parent
    path = root / "robots" / description / "urdf" / filename
    if not path.is_file():
        available = sorted(p.name for p in (root / "robots" / description / "urdf").glob("*.urdf"))
        raise URDFFileNotFound(f"{path} (available in {description}: {', '.join(available) or 'none'})")
    return path
