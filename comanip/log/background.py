"""The log's writer thread: blocks of rows handed over by the run loop are written while the loop goes on.

A run loop must not wait for the disk (or for formatting and compressing its messages): it copies a block of
rows, hands it to :class:`WriterThread` and goes on with the next block; the thread writes blocks in the order
they came. The queue is bounded (``depth`` blocks), so a writer slower than the loop slows the loop down instead
of filling the memory. An error of the writer is kept and raised in the loop's thread at its next hand-over (or
when it waits), so that nothing fails silently.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Any

__all__ = ["WriterThread"]

_STOP = object()  # the last item of the queue: the thread ends after it


class WriterThread:
    """Calls ``write(item)`` in a thread of its own for every item :meth:`put` hands over, in order.

    Args:
        write: what to do with an item (writes a block of rows into the log).
        depth: how many items may wait; :meth:`put` blocks while the queue is full.
        name: the thread's name (seen in debuggers and ``/proc``).
    """

    def __init__(self, write: Callable[[Any], None], *, depth: int = 2, name: str = "comanip-log-writer") -> None:
        self._write = write
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        # a daemon: a process that ends without finishing its log does not hang on the queue (the .part
        # file keeps what was flushed, for `comanip recover`)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is _STOP:
                    return
                if self._error is None:  # after an error, the rest is dropped: the log is already broken
                    self._write(item)
            except BaseException as e:  # kept for the loop's thread, which raises it
                self._error = e
            finally:
                self._queue.task_done()

    @property
    def error(self) -> BaseException | None:
        """The error that stopped the writing, if any."""
        return self._error

    def check(self) -> None:
        """Raise the writer's error, if it had one."""
        if self._error is not None:
            raise self._error

    def put(self, item: Any) -> None:
        """Hand ``item`` over (waits while ``depth`` items are queued); raises the writer's error first."""
        self.check()
        if not self._thread.is_alive():
            raise RuntimeError("the log's writer thread was closed; nothing more can be handed to it")
        self._queue.put(item)

    def wait(self) -> None:
        """Wait until every item handed over is written; raises the writer's error."""
        self._queue.join()
        self.check()

    def close(self) -> None:
        """Write what is queued, then end the thread (a second call does nothing). Does not raise the
        writer's error: :meth:`check` does."""
        if self._thread.is_alive():
            self._queue.put(_STOP)
            self._thread.join()
