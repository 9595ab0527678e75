"""The ``comanip`` command line.

Subcommands register themselves through a ``register(subparsers)`` function in their own module; each sets
``func`` to a callable taking the parsed arguments and returning the exit code. A :class:`ComanipError` ends
the command with a one-line message on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from comanip import __version__
from comanip.exceptions import ComanipError

# modules that provide a ``register(subparsers)`` function, in the order of the help text
_COMMAND_MODULES = (
    "comanip.commands",
    "comanip.control.commands",
    "comanip.log.commands",
    "comanip.sweep.commands",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="comanip",
        description="Human-robot co-manipulation of heavy, swinging loads.",
    )
    parser.add_argument("--version", action="version", version=f"comanip {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log what comanip does (to stderr)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="comanip: %(message)s")
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except ComanipError as exc:
        print(f"comanip: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("comanip: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
