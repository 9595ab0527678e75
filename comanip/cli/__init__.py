"""The ``comanip`` command line.

Subcommands register themselves through a ``register(subparsers)`` function in their own module; each sets
``func`` to a callable taking the parsed arguments and returning the exit code. A :class:`ComanipError` ends
the command with a one-line message on stderr and exit code 2, never a traceback; a signal that stops a command
gives ``128 + signal`` (130 for SIGINT, 143 for SIGTERM).

Only the module of the command being run is imported (``comanip --help`` and ``comanip check --help`` import
neither Pinocchio nor numpy): :data:`COMMANDS` says which module registers which command, and the other commands
are listed with their one-line help only.

argparse reads a token that starts with ``-`` as an option unless it is a plain number (``-5``, ``-0.5``), so
``--at -45deg`` or ``--handle-offset -0.1,0,0`` would be refused as "expected one argument". Every comanip parser
is a :class:`CommandParser`: the options a command declares with :meth:`CommandParser.allow_negative_values`
have ``--opt VALUE`` rewritten as ``--opt=VALUE`` before parsing when VALUE starts like a negative number, which
argparse's public syntax always takes as the option's value.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import signal
import sys
from collections.abc import Sequence
from typing import Any, Protocol

from comanip import __version__
from comanip.exceptions import ComanipError

__all__ = ["COMMANDS", "CommandParser", "Subcommands", "build_parser", "join_negative_values", "main"]

# command → (module whose ``register(subparsers)`` adds it, its one-line help), in the order of the help text;
# a new command goes here too (tests/test_cli_outputs.py checks this table against the modules' own parsers)
COMMANDS: dict[str, tuple[str, str]] = {
    "check": ("comanip.cli.run", "describe a robot model, or say why it is refused"),
    "simulate": ("comanip.cli.run", "run a co-manipulation scenario (default: the paper's)"),
    "gains": ("comanip.cli.gains",
              "linearise at an equilibrium and print A, B, the LQR gain K and the closed-loop poles"),
    "inspect": ("comanip.cli.logs", "topics, schemas, message counts, duration and metrics of a log"),
    "plot": ("comanip.cli.logs", "the paper's Figure 7-9 plots from a log alone (needs matplotlib)"),
    "recover": ("comanip.cli.logs", "rewrite a truncated or unfinished log into a valid indexed file"),
    "layout": ("comanip.cli.logs", "a Foxglove / Lichtblick layout for the robot of a log"),
    "sweep": ("comanip.cli.sweep", "run a parameter sweep or a Monte-Carlo study (on Dask)"),
    "live": ("comanip.cli.live", "push the simulated robot yourself from Foxglove or Lichtblick, in real time"),
    "serve-plant": ("comanip.cli.robot",
                    "serve the simulated robot over UDP, paced in real time (the robot side of comanip run --robot)"),
    "run": ("comanip.cli.robot",
            "run the controller in real time against a robot over UDP (comanip run --robot udp://HOST:PORT)"),
}


_NEGATIVE_START = re.compile(r"^-\.?\d")  # -45deg, -0.1,0,0, -.5, -1e-3


def join_negative_values(argv: Sequence[str], options: frozenset[str] | set[str]) -> list[str]:
    """``argv`` with ``--opt VALUE`` joined into ``--opt=VALUE`` where ``--opt`` is one of ``options`` (or an
    abbreviation of exactly one of them, as argparse allows) and VALUE starts like a negative number; nothing
    after ``--`` is touched."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        arg = argv[i]
        if arg == "--":
            out.extend(argv[i:])
            break
        named = arg.startswith("--") and "=" not in arg and (
            arg in options or sum(o.startswith(arg) for o in options) == 1)
        if named and i + 1 < len(argv) and _NEGATIVE_START.match(argv[i + 1]):
            out.append(f"{arg}={argv[i + 1]}")
            i += 2
            continue
        out.append(arg)
        i += 1
    return out


class CommandParser(argparse.ArgumentParser):
    """An :class:`argparse.ArgumentParser` whose declared options take values that start like a negative
    number (``--at -45deg``); its subparsers are CommandParsers too."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.negative_value_options: set[str] = set()

    def allow_negative_values(self, *options: str) -> None:
        """Let these options (each taking one value) be given ``--opt -45deg`` as well as ``--opt=-45deg``."""
        self.negative_value_options.update(options)

    def parse_known_args(self, args: Sequence[str] | None = None,
                         namespace: argparse.Namespace | None = None) -> tuple[argparse.Namespace, list[str]]:
        argv = list(sys.argv[1:] if args is None else args)
        return super().parse_known_args(join_negative_values(argv, self.negative_value_options), namespace)


class Subcommands(Protocol):
    """What a command's ``register`` receives: the object ``ArgumentParser.add_subparsers()`` returns (argparse
    does not name its type publicly); ``add_parser`` makes a :class:`CommandParser`."""

    def add_parser(self, name: str, **kwargs: Any) -> CommandParser: ...



def _command_in(argv: Sequence[str]) -> str | None:
    """The subcommand ``argv`` names: its first argument that is not an option (the top-level options take no
    value), or None."""
    for arg in argv:
        if arg == "--":
            continue
        if not arg.startswith("-"):
            return arg if arg in COMMANDS else None
    return None


def build_parser(command: str | None = None, *, full: bool = True) -> argparse.ArgumentParser:
    """The ``comanip`` parser.

    With ``full`` (the default) every command module registers its commands; otherwise only the module of
    ``command`` does (if any), and every other command is a placeholder with its help line, so that building the
    parser imports nothing heavy.
    """
    parser = CommandParser(
        prog="comanip",
        description="Human-robot co-manipulation of heavy, swinging loads.",
    )
    parser.add_argument("--version", action="version", version=f"comanip {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log what comanip does (to stderr)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = list(dict.fromkeys(m for m, _ in COMMANDS.values()))
    if not full:
        modules = [COMMANDS[command][0]] if command in COMMANDS else []
    for module in modules:
        importlib.import_module(module).register(sub)
    registered = set(sub.choices)
    for name, (_, help_text) in COMMANDS.items():
        if name not in registered:  # a placeholder: never parsed, since main registers the command it runs
            sub.add_parser(name, help=help_text, add_help=False)
    return parser


def _exit_code_of_signal(exc: BaseException) -> int:
    return 128 + int(getattr(exc, "signum", signal.SIGINT))


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        parser = build_parser(_command_in(argv), full=False)
    except ComanipError as exc:  # e.g. the URDF folder missing: shown in the --help of a command
        print(f"comanip: error: {exc}", file=sys.stderr)
        return 2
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
    except KeyboardInterrupt as exc:  # Ctrl-C outside a run's loop (a run turns signals into a stop request)
        print("comanip: interrupted", file=sys.stderr)
        return _exit_code_of_signal(exc)
    except BrokenPipeError:  # output piped into `head` and the like
        sys.stderr.close()
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
