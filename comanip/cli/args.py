"""The options and argument parsing that several commands share: the robot options (``URDF``, ``--passive``,
``--handle``, ``--handle-offset``, ``--lock``), ``simulate``'s options for a default scenario on any URDF, lists of
numbers and angles, and the checks of output paths that every command runs before its work.

Importing this module imports neither Pinocchio nor numpy (``--help`` stays quick).
"""

from __future__ import annotations

import argparse
import os
import sys
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

from comanip.data import penducobot_urdf, resolve_urdf, shipped_urdfs
from comanip.exceptions import ComanipWarning, InvalidParameter, OutputPathError
from comanip.scenario import parse_angle

if TYPE_CHECKING:
    from comanip.cli import CommandParser
    from comanip.model import PlanarArm

__all__ = [
    "OPERATORS",
    "SIMULATE_OPTIONS",
    "add_backend_argument",
    "add_robot_arguments",
    "add_simulate_arguments",
    "arm_from_args",
    "check_output_dir",
    "check_output_file",
    "parse_angles",
    "parse_floats",
    "parse_setting",
    "path_of",
    "same_file",
    "urdf_options_given",
]

# the operators of a default scenario (comanip.scenario.defaults.OPERATORS; kept here so that --help imports no numpy)
OPERATORS = ("sine", "goal")

SIMULATE_OPTIONS = (("--urdf", "urdf"), ("--passive", "passive"), ("--handle", "handle"),
                     ("--handle-offset", "handle_offset"), ("--lock", "lock"), ("--operator", "operator"))


def parse_angles(text: str) -> list[float]:
    """Comma-separated angles in radians, or in degrees with a ``deg`` suffix: ``"-45deg,0.3"``."""
    return [parse_angle("angle", item) for item in text.split(",")]


def parse_floats(text: str, what: str, example: str = "0,0,0.1") -> list[float]:
    """At least one comma-separated number (blank items are skipped: a trailing comma is accepted); ``what``
    names the option, ``example`` shows the format in the error."""
    expected = f"comma-separated numbers, e.g. {example}"
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise InvalidParameter(what, text, expected) from None
    if not values:
        raise InvalidParameter(what, text, expected)
    return values


def _shipped_names() -> str:
    return ", ".join(shipped_urdfs())


# --------------------------------------------------------------------------- #
# output paths, checked before a run                                          #
# --------------------------------------------------------------------------- #
def _first_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def check_output_file(path: str | os.PathLike[str], option: str) -> Path:
    """Refuse, before any work, an output file that could not be written at the end.

    The file may exist (it is replaced); its directory must exist and be writable, and neither the file nor
    its temporary ``<path>.part`` may be a directory. ``option`` names where the path came from (``--out``,
    ``output.mcap (in my.toml)``).

    Raises:
        OutputPathError: what is wrong and what to do instead.
    """
    p = Path(path)
    if p.is_dir():
        raise OutputPathError(option, p, f"it is a directory; name a file, e.g. {str(p / 'run.mcap')!r}")
    parent = p.parent
    if not parent.is_dir():
        existing = _first_existing(parent)
        if existing.is_dir():
            raise OutputPathError(option, p, f"directory {str(parent)!r} does not exist; create it first "
                                  f"(mkdir -p {parent}) or choose another path")
        raise OutputPathError(option, p, f"{str(existing)!r} is a file, not a directory")
    if not os.access(parent, os.W_OK):
        raise OutputPathError(option, p, f"directory {str(parent)!r} is not writable")
    part = p.with_name(p.name + ".part")
    if part.is_dir():
        raise OutputPathError(option, p, f"its temporary file {str(part)!r} is a directory; remove it")
    return p


def check_output_dir(path: str | os.PathLike[str], option: str) -> Path:
    """Refuse, before any work, an output directory that could not be created (or is a file).

    Raises:
        OutputPathError: what is wrong.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputPathError(option, p, "it is a file, not a directory; name a directory (created if missing)")
    existing = _first_existing(p)
    if not existing.is_dir():
        raise OutputPathError(option, p, f"{str(existing)!r} is a file, not a directory")
    if not os.access(existing, os.W_OK):
        raise OutputPathError(option, p, f"directory {str(existing)!r} is not writable")
    return p


def same_file(a: Path, b: Path) -> bool:
    return os.path.abspath(a) == os.path.abspath(b)


# --------------------------------------------------------------------------- #
# robots                                                                       #
# --------------------------------------------------------------------------- #
def _add_arm_options(parser: Any, handle: str | None) -> None:
    """``--passive``, ``--handle``, ``--handle-offset``, ``--lock``: how the arm is made of the URDF (the keyword
    arguments of :meth:`~comanip.model.PlanarArm.from_urdf`), on ``parser`` or an argument group of it; ``handle``
    is ``--handle``'s default."""
    parser.add_argument("--passive", metavar="NAME", help="the passive (load) joint (default: the one with effort 0)")
    parser.add_argument("--handle", metavar="FRAME", default=handle, help="the interaction frame (default: handle)")
    parser.add_argument("--handle-offset", metavar="X,Y,Z",
                        help="offset [m] of the interaction point in the handle frame")
    parser.add_argument("--lock", metavar="NAME[,NAME…]", help="joints to lock at their neutral position")


def add_robot_arguments(parser: CommandParser, *, urdf_required: bool = False) -> None:
    """The options that say which robot to load."""
    what = f"the robot's URDF file, or a shipped robot's name ({_shipped_names()})"
    if urdf_required:
        parser.add_argument("urdf", metavar="URDF", help=what)
    else:
        parser.add_argument("urdf", metavar="URDF", nargs="?", help=what + " (default: the penducobot)")
    _add_arm_options(parser, "handle")
    parser.allow_negative_values("--passive", "--handle", "--handle-offset", "--lock")  # --handle-offset -0.1,0,0


def arm_from_args(args: argparse.Namespace) -> PlanarArm:
    """Build the arm that the robot options describe (``URDF``: a path or a shipped robot's name)."""
    from comanip.model import PlanarArm

    path = resolve_urdf(args.urdf) if args.urdf else penducobot_urdf()
    offset = parse_floats(args.handle_offset, "--handle-offset") if args.handle_offset else None
    lock = [n for n in (args.lock or "").split(",") if n]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ComanipWarning)
        arm = PlanarArm.from_urdf(path, passive=args.passive, handle=args.handle, handle_offset=offset, lock=lock)
    for w in caught:
        print(f"comanip: warning: {w.message}", file=sys.stderr)
    return arm


def path_of(args: argparse.Namespace) -> str:
    return str(resolve_urdf(args.urdf) if args.urdf else penducobot_urdf())


def add_simulate_arguments(parser: CommandParser) -> None:
    """The ``simulate`` options for a default scenario on any URDF (``--urdf`` and the robot's names)."""
    g = parser.add_argument_group("default scenario on any URDF (instead of SCENARIO)")
    g.add_argument("--urdf", metavar="URDF", help=f"a URDF file or a shipped robot's name ({_shipped_names()})")
    _add_arm_options(g, None)  # None: given or not (urdf_options_given)
    g.add_argument("--operator", choices=OPERATORS, help="sine (default) or goal (a virtual operator)")
    # "--handle-offset -0.1,0,0" (and every other option of the parser that takes a value)
    parser.allow_negative_values("--urdf", "--passive", "--handle", "--handle-offset", "--lock", "--operator")


def add_backend_argument(parser: CommandParser) -> None:
    """``--backend``: the controller's implementation, over the scenario's ``controller.backend``."""
    parser.add_argument("--backend", choices=("auto", "python", "native"),
                        help="the controller's implementation: python (plain numpy), native (compiled) or auto "
                        "(native when built; default: the scenario's controller.backend, else auto)")


def urdf_options_given(args: argparse.Namespace) -> bool:
    """Some option of :func:`add_simulate_arguments` was given (then
    :func:`comanip.cli.urdf.simulate_urdf_scenario` applies)."""
    return any(getattr(args, attr, None) for _, attr in SIMULATE_OPTIONS)


def parse_setting(text: str) -> tuple[str, Any]:
    """``--set section.key=VALUE``: the key and its value read as TOML (``0.3``, ``true``, ``[1, 2]``, ``"a"``),
    or as plain text when it is not TOML (``--set robot.urdf=crane_3dof``)."""
    from comanip.scenario.loading import tomllib

    key, sep, value = text.partition("=")
    if not sep or "." not in key.strip():
        raise InvalidParameter("--set", text, "section.key=VALUE, e.g. --set controller.schedule_tol=0.3")
    try:
        parsed = tomllib.loads(f"v = {value.strip()}")["v"]
    except (tomllib.TOMLDecodeError, RecursionError):  # not TOML, or nested too deep for the parser
        parsed = value.strip()
    return key.strip(), parsed
