"""Subcommands about logs: ``comanip inspect``, ``comanip plot``, ``comanip recover``, ``comanip layout``."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from comanip.log.reader import summarize_log
from comanip.log.recover import recover

if TYPE_CHECKING:
    from comanip.cli import CommandParser, Subcommands

__all__ = ["register"]


# each subcommand's --help description (strings, not docstrings: `python -OO` strips docstrings)
_DESCRIPTIONS = {
    "inspect": (
        "Show what an MCAP log holds: topics with their schemas and message counts, the time span, the run's status "
        "and metrics."
    ),
    "layout": (
        "Write the layout (classic configById/layout JSON) for the robot that FILE logged: the 3D view, force, speed,"
        " OTG phase and state, every joint's angle, every active joint's tracking error and torque, the load's error,"
        " the events and the metrics."
    ),
    "plot": (
        "Regenerate the Figure 7 (force, reference velocity, thresholds, phases) and Figures 8-9 (tracking) plots "
        "from a log, without running anything."
    ),
    "recover": (
        "Read BROKEN from its start, keep every complete message (and its schemas, channels, metadata), and write "
        "them into OUT, a finished and indexed MCAP file. Says how many messages it kept."
    ),
}


def _size(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n} B"  # pragma: no cover


def _value(v: Any) -> str:
    if isinstance(v, float):
        return "n/a" if not math.isfinite(v) else f"{v:.6g}"
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    return str(v)


def _inspect(args: argparse.Namespace) -> int:
    s = summarize_log(args.file)
    if args.json:
        print(json.dumps(s.to_dict(), indent=2, allow_nan=False))
        return 0
    info = s.info
    status = s.status.get("status", "unknown (no comanip.status record)")
    print(f"file      {s.path}  ({_size(s.size)}, written by {s.library or 'an unknown writer'})")
    print(f"status    {status}" + (f": {s.status['reason']}" if s.status.get("reason") else ""))
    if info:
        joints = ", ".join(json.loads(info.get("joint_names", "[]")))
        active = ", ".join(json.loads(info.get("active_names", "[]")))
        print(f"robot     {info.get('robot', '?')}: joints {joints} (active {active}; passive "
              f"{info.get('passive_name', '?')}), handle {info.get('handle_frame', '?')!r}")
    start = info.get("start_time", "")
    since = f" from the run's start, {start.replace('T', ' ').replace('Z', ' UTC')}" if start else ""
    print(f"time      {s.start_ns * 1e-9:.3f} – {s.end_ns * 1e-9:.3f} s (duration {s.duration:.3f} s){since}; "
          f"{s.message_count} messages in {s.chunk_count} chunks")
    print("topics")
    width = max((len(t.topic) for t in s.topics), default=5)
    swidth = max((len(t.schema) for t in s.topics), default=6)
    for t in s.topics:
        rate = f"{t.count / s.duration:8.1f} Hz" if s.duration > 0 and t.count > 1 else ""
        print(f"  {t.topic:<{width}}  {t.schema:<{swidth}}  {t.count:>8}  {rate}")
    if s.metrics:
        print("metrics")
        mw = max(len(k) for k in s.metrics)
        for k, v in s.metrics.items():
            print(f"  {k:<{mw}}  {_value(v)}")
    else:
        print("metrics   (none: the run did not finish normally)")
    from comanip.log import layout_path
    from comanip.log.layout import PENDUCOBOT_LAYOUT

    out = _default_layout_path(s.path)
    print(f"layout    comanip layout {s.path} -o {out}  (this robot's layout: every joint; then in Foxglove / "
          "Lichtblick: Layouts > Import from file)")
    if info and (json.loads(info.get("joint_names", "[]")), json.loads(info.get("active_names", "[]"))) == (
            list(PENDUCOBOT_LAYOUT[0]), list(PENDUCOBOT_LAYOUT[1])):
        print(f"          or the shipped penducobot layout {layout_path()}")
    return 0


def _default_layout_path(log: Path) -> Path:
    """``run.mcap`` -> ``run.layout.json``, next to the log."""
    return log.with_name((log.stem if log.suffix == ".mcap" else log.name) + ".layout.json")


def _layout(args: argparse.Namespace) -> int:
    from comanip.log.layout import layout_text, log_layout

    if args.output == "-":
        print(layout_text(log_layout(args.file)), end="")
        return 0
    from comanip.log.layout import write_layout

    out = Path(args.output) if args.output else _default_layout_path(Path(args.file))
    write_layout(args.file, out)
    print(f"wrote {out}  (Foxglove / Lichtblick: Layouts > Import from file)")
    return 0


def _plot(args: argparse.Namespace) -> int:
    from comanip.log.plot import plot_log

    out = plot_log(args.file, args.output, dpi=args.dpi)  # one streaming pass: any log size
    print(f"wrote {out}")
    return 0


def _recover(args: argparse.Namespace) -> int:
    report = recover(args.broken, args.out)
    print(report.summary())
    return 0


def _command(subparsers: Subcommands, name: str, func: Callable[[argparse.Namespace], int], help: str,
             *, reads_log: bool = True) -> CommandParser:
    """The subcommand ``name`` that runs ``func``, described by its entry in ``_DESCRIPTIONS``; ``reads_log``: it
    reads one log, FILE (``inspect``, ``plot`` and ``layout``)."""
    p = subparsers.add_parser(name, help=help, description=_DESCRIPTIONS[name])
    if reads_log:
        p.add_argument("file", metavar="FILE", help="an MCAP log written by comanip")
    p.set_defaults(func=func)
    return p


def register(subparsers: Subcommands) -> None:
    """Add ``inspect``, ``plot``, ``recover`` and ``layout`` to the ``comanip`` command line."""
    p = _command(subparsers, "inspect", _inspect, "topics, schemas, message counts, duration and metrics of a log")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")

    p = _command(subparsers, "plot", _plot, "the paper's Figure 7-9 plots from a log alone (needs matplotlib)")
    p.add_argument("-o", "--output", metavar="PNG", required=True, help="the image to write (PNG, SVG, PDF)")
    p.add_argument("--dpi", type=int, default=120, help="resolution of raster images (default: 120)")

    p = _command(subparsers, "recover", _recover, "rewrite a truncated or unfinished log into a valid indexed file",
                 reads_log=False)
    p.add_argument("broken", metavar="BROKEN", help="the unfinished file (e.g. run.mcap.part)")
    p.add_argument("out", metavar="OUT", help="the file to write (not BROKEN itself, not a directory); an "
                                              "existing one is replaced only by a complete file")

    p = _command(subparsers, "layout", _layout, "a Foxglove / Lichtblick layout for the robot of a log")
    p.add_argument("-o", "--output", metavar="JSON",
                   help="the layout file to write (default: FILE with .layout.json instead of .mcap; - for stdout)")
