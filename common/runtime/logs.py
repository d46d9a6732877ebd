"""The daemons' log: records queued by the control loop, written by a thread of their own.

A write to stderr can wait: on a file, for the filesystem's journal; on a pipe (``docker
logs``, a pager, a test's reader), until the reader drains it; on a terminal, for the
terminal.  Written from the loop, which runs under SCHED_FIFO, such a wait is a stalled
tick and, past 25 ms, a link down at the peer's watchdog.  So the loop only formats the
record and puts it on a queue (``logging.handlers.QueueHandler``, a ``queue.SimpleQueue``:
a put never blocks); a thread started before the loop takes the real-time policy, so at
ordinary priority, writes it (the stdlib's ``QueueListener`` pattern, with a stop that
gives up instead of waiting forever on a reader that never reads).  The time in each line
is the record's, taken when it was logged, not when it was written.

What a crash leaves: the lines queued and not yet written, a few milliseconds' worth, are
lost on SIGKILL; every other exit, a stop by signal or duration and an exception included,
writes them all before the process ends (``stop``).
"""

from __future__ import annotations

import logging
import logging.handlers
import queue
import threading
from typing import TextIO


class LogWriter:
    """The thread that writes what the loop logged; ``stop`` writes what is queued and ends it."""

    def __init__(self, handler: logging.Handler) -> None:
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.handler = handler
        self._thread = threading.Thread(target=self._run, name="log-writer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            record = self.queue.get()
            if record is None:
                return
            self.handler.handle(record)  # (Handler.handleError reports a failing write; never raises)

    def stop(self, timeout: float = 2.0) -> bool:
        """Write what is queued, then end the thread: False when the stream did not take it
        within ``timeout`` (a reader that never reads); the lines left are then lost."""
        self.queue.put(None)
        self._thread.join(timeout)
        if self._thread.is_alive():
            return False
        self.handler.flush()
        return True


def start_logging(stream: TextIO, level: int, fmt: str) -> LogWriter:
    """The root logger at ``level``, its records written to ``stream`` in ``fmt`` by a
    ``LogWriter``; what ``logging.basicConfig(stream=..., format=..., level=...)`` sets up,
    with the writes off the calling threads."""
    target = logging.StreamHandler(stream)
    target.setFormatter(logging.Formatter(fmt))
    writer = LogWriter(target)
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    root.addHandler(logging.handlers.QueueHandler(writer.queue))
    root.setLevel(level)
    return writer
