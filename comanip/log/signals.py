"""SIGINT and SIGTERM during a run: a stop request the run loop polls, so that its log is always finished.

:func:`finish_on_signals` turns the first signal into :class:`StopRequest` and reports and ignores the later ones
until the log is finished; :func:`ignore_signals_after_stop` keeps ignoring them around a whole command. Handlers
write with ``os.write`` only (see :func:`_report_ignored`).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from comanip.log.writer import McapLogger

__all__ = ["StopRequest", "finish_on_signals", "ignore_signals_after_stop"]

_log = logging.getLogger("comanip")


@dataclass
class StopRequest:
    """Set by :func:`finish_on_signals` when SIGINT or SIGTERM arrives; the run loop polls ``requested``.

    Attributes:
        requested: a signal asked the run to stop; signum: that first signal (the CLI exits with 128 + signum).
        count: the signals received in all, the first and those ignored after it.
    """

    requested: bool = False
    signum: int | None = None
    count: int = 0
    _logger: McapLogger | None = field(default=None, repr=False)

    @property
    def signal_name(self) -> str:
        return signal.Signals(self.signum).name if self.signum is not None else ""


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _report_ignored(signum: int, logger: McapLogger | None) -> None:
    """One line on stderr for a signal that arrived while the run was stopping or its log was being finished.

    Written with ``os.write``: a handler that wrote through ``sys.stderr`` or ``logging`` could re-enter a
    write the main code was doing on that stream and raise in the middle of finishing the log."""
    name = _signal_name(signum)
    if logger is not None and logger.closed:
        text = f"comanip: still stopping ({name} ignored; the log {logger.path} is closed); SIGKILL aborts\n"
    elif logger is not None:
        text = (f"comanip: still finishing the log {logger.path} ({name} ignored); SIGKILL aborts, then "
                f"`comanip recover {logger.part} {logger.path}` restores the .part\n")
    else:
        text = f"comanip: still stopping the run ({name} ignored); SIGKILL aborts\n"
    with contextlib.suppress(Exception):
        os.write(2, text.encode(errors="replace"))


def _pass_on(signum: int, handler: Any, frame: Any) -> None:
    """Handle ``signum`` as ``handler`` (a previous handler, already reinstated) would have."""
    if callable(handler):
        handler(signum, frame)
    elif handler != signal.SIG_IGN:  # the default action (None: a handler not installed from Python)
        os.kill(os.getpid(), signum)


def _current_handlers(signals: tuple[int, ...]) -> dict[int, Any]:
    """The handlers of ``signals`` now, to put back when a block ends; none outside the main thread, where Python
    cannot install handlers (a block there installs nothing)."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    return {s: signal.getsignal(s) for s in signals}


def _install(handler: Any, stop: StopRequest, previous: dict[int, Any]) -> StopRequest:
    """Install ``handler`` for the signals of ``previous``, marked with its ``stop`` (nested blocks find it), and
    return ``stop``: called inside the block's ``try``, so that handlers installed before a failure are put back."""
    handler.comanip_stop = stop
    for s in previous:
        signal.signal(s, handler)
    return stop


def _reinstate(previous: dict[int, Any]) -> None:
    """Put the handlers ``previous`` back (the default action for one not installed from Python)."""
    for s, h in previous.items():
        signal.signal(s, h if h is not None else signal.SIG_DFL)


@contextlib.contextmanager
def finish_on_signals(
    logger: McapLogger | None = None, signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM)
) -> Iterator[StopRequest]:
    """Turn SIGINT/SIGTERM into a stop request for the run loop, so that the log is finished properly.

    The first signal only sets ``stop.requested`` (and ``stop.signum``): the loop must check it once per
    control period, leave the loop, write the remaining rows and call ``logger.finish(..., status="interrupted")``
    as on a normal end. Every later signal is reported (one line on stderr) and ignored until the log is
    finished: with ``logger``, the handlers stay after the block for as long as the logger is open (the rows,
    metrics, summary and indexes written after the loop), and the previous handlers come back when
    :meth:`~McapLogger.finish`, :meth:`~McapLogger.abort` or :meth:`~McapLogger.discard` closes it; without a
    logger, when the block ends. A second SIGTERM or Ctrl-C can therefore not leave the log unfinished; SIGKILL
    still stops the process at once, leaving ``<path>.part`` for ``comanip recover``.

    Inside :func:`ignore_signals_after_stop` (or another ``finish_on_signals``), the first signal also sets the
    enclosing block's request, so that it keeps ignoring signals once these handlers are gone.

    Outside the main thread (where Python cannot install signal handlers) nothing is installed and
    ``requested`` stays false.
    """
    stop = StopRequest(_logger=logger)
    previous = _current_handlers(signals)
    enclosing = {id(o): o for o in (getattr(h, "comanip_stop", None) for h in previous.values()) if o is not None}
    finishing = False  # the block is over, the logger still open
    restored = False

    def restore() -> None:
        nonlocal restored
        if restored or threading.current_thread() is not threading.main_thread():
            return  # closed in another thread: the handler passes the next signal on and restores then
        restored = True
        _reinstate(previous)

    def handler(signum: int, frame: Any) -> None:
        if logger is not None and logger.closed and finishing:  # finished, but not restored yet
            restore()
            _pass_on(signum, previous.get(signum), frame)
            return
        stop.count += 1
        if not stop.requested and not finishing:
            stop.requested, stop.signum = True, signum
            for outer in enclosing.values():
                if not outer.requested:
                    outer.requested, outer.signum, outer._logger = True, signum, logger
            _log.warning("%s received: the run stops at the end of this control period and the log is finished "
                         "(further signals are ignored until then; SIGKILL aborts)", _signal_name(signum))
            return
        _report_ignored(signum, logger)

    try:
        yield _install(handler, stop, previous)
    finally:
        if logger is not None and logger.is_open and previous:  # handlers installed: kept until the log closes
            finishing = True
            logger.when_closed(restore)
        else:
            restore()


@contextlib.contextmanager
def ignore_signals_after_stop(
    signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM), *, until_exit: bool = False
) -> Iterator[StopRequest]:
    """Around a command that runs under :func:`finish_on_signals` (``comanip simulate``): once the run inside
    took its first SIGINT/SIGTERM, every later one is reported (one line on stderr) and ignored until this block
    ends, also after the log is finished, while the command prints its results and writes its other files.
    Until then a signal acts as it did before the block (SIGINT raises :class:`KeyboardInterrupt`, SIGTERM ends
    the process). ``stop.requested`` and ``stop.signum`` say whether and by which signal the run was stopped.
    With ``until_exit`` (a command whose process exits with ``128 + signum`` right after the block), the signals
    stay ignored after a stop instead of getting their previous handlers back. In another thread than the main
    one, nothing is installed."""
    stop = StopRequest()
    previous = _current_handlers(signals)

    def handler(signum: int, frame: Any) -> None:
        if stop.requested:
            stop.count += 1
            _report_ignored(signum, stop._logger)
            return
        _reinstate({signum: previous[signum]})  # this signal acts as before the block,
        try:
            _pass_on(signum, previous[signum], frame)
        finally:
            signal.signal(signum, handler)  # then comes back here (its default action may not end the process)

    try:
        yield _install(handler, stop, previous)
    finally:
        if stop.requested and until_exit:
            # the command now exits with 128 + signum: a later signal (the interpreter's shutdown puts the default
            # actions back for the handlers it installed) would turn that exit into a kill
            for s in previous:  # none outside the main thread
                signal.signal(s, signal.SIG_IGN)
        else:
            _reinstate(previous)

