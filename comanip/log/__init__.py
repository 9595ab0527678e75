"""MCAP logs of co-manipulation runs, for Foxglove-style viewers (Foxglove, Lichtblick) and for comanip's tools.

- :class:`McapLogger` writes a run while it runs (state, /tf, arrows, events, URDF, scenario, metrics);
- :func:`finish_on_signals` turns SIGINT/SIGTERM into a stop request so that the file is finished properly (later
  signals are ignored until it is);
- :func:`read_log` reads a finished log back (every topic decoded, the state as numpy arrays);
- :func:`recover` rewrites every complete message of a truncated or unfinished file into a valid indexed file;
- :func:`log_layout` / :func:`write_layout` make the Foxglove layout of a log's robot (``comanip layout``);
  :func:`layout_path` is the shipped one, the penducobot's (classic ``configById``/``layout`` JSON).

Topics and schemas: :mod:`comanip.log.schemas`.
"""

from __future__ import annotations

from pathlib import Path

from comanip.log.files import LogError, LogInUse, part_path
from comanip.log.layout import log_layout, robot_layout, write_layout
from comanip.log.reader import LogData, LogSummary, read_log, summarize_log
from comanip.log.recover import RecoveryReport, recover
from comanip.log.schemas import Topic, viewer_rule_violations
from comanip.log.signals import StopRequest, finish_on_signals, ignore_signals_after_stop
from comanip.log.writer import McapLogger

__all__ = [
    "LogData",
    "LogError",
    "LogInUse",
    "LogSummary",
    "McapLogger",
    "RecoveryReport",
    "StopRequest",
    "Topic",
    "finish_on_signals",
    "ignore_signals_after_stop",
    "layout_path",
    "log_layout",
    "part_path",
    "read_log",
    "recover",
    "robot_layout",
    "summarize_log",
    "viewer_rule_violations",
    "write_layout",
]


def layout_path() -> Path:
    """The Foxglove layout shipped with comanip (``comanip/log/layout.json``)."""
    return Path(__file__).resolve().parent / "layout.json"
