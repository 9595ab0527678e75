"""The ``comanip`` command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from comanip import __version__
from comanip.exceptions import ComanipError


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="comanip",
        description="Human-robot co-manipulation of heavy, swinging loads.",
    )
    parser.add_argument("--version", action="version", version=f"comanip {__version__}")
    parser.add_subparsers(dest="command", metavar="COMMAND")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except ComanipError as exc:
        print(f"comanip: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
