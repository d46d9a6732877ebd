"""Ctrl-C and SIGTERM in the experiment commands: an exception at a point the command chooses,
never a traceback, and the shell's exit code (128 + the signal: 130 for SIGINT, 143 for SIGTERM).

``catch_signals()`` turns both signals into ``Interrupted`` in the main thread (SIGINT's
default is KeyboardInterrupt, SIGTERM's is death without a word: neither leaves the run's
files whole).  ``children_ignore_interrupts()`` is held while worker processes are started:
a terminal's Ctrl-C goes to the whole foreground process group, and a worker must not die
with a traceback of its own; the parent decides when they stop.
"""

from __future__ import annotations

import contextlib
import signal
import threading


class Interrupted(Exception):
    """SIGINT or SIGTERM arrived; ``exit_code`` is what the command returns."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        self.name = signal.Signals(signum).name
        super().__init__(self.name)

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


def _raise(signum, frame):
    raise Interrupted(signum)


@contextlib.contextmanager
def catch_signals():
    """SIGINT and SIGTERM raise ``Interrupted`` inside the block (main thread only; elsewhere
    the block runs with the handlers as they are)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = {s: signal.signal(s, _raise) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def ignore_signals() -> None:
    """From here on this process ignores SIGINT and SIGTERM (a command that is cleaning up
    after the first one: a second Ctrl-C must not cut the cleanup short)."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)


@contextlib.contextmanager
def children_ignore_interrupts(exec_children: bool = False):
    """SIGINT kept from the processes started inside the block.  Forked children
    (``exec_children`` False): SIGINT blocked meanwhile; they inherit the mask, and this
    process gets a Ctrl-C of the meantime when the block ends (a blocked signal waits).
    Children that exec a new interpreter (Dask's nannies spawn theirs, and the spawn resets
    the mask): SIGINT ignored meanwhile, a disposition that survives ``exec`` and that Python
    keeps; a Ctrl-C during the block (the cluster's start) is then lost, and asked again."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if exec_children:
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)
        try:
            yield
        finally:
            signal.signal(signal.SIGINT, old)
        return
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def worker_init() -> None:
    """A pool worker's initializer: Ctrl-C is the parent's to handle; SIGTERM (the parent's
    ``terminate``) ends the worker at once, silently."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


class StopRequest:
    """SIGINT and SIGTERM for a command with a loop that can stop between steps: ``Interrupted``
    is raised until ``defer()`` (the loop has begun), and only recorded after it; the loop
    asks ``stop_request()`` (true once a signal came) and ends where it is, its files whole.
    Install with ``with request.installed():`` (main thread)."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.deferring = False

    def __call__(self) -> bool:
        return self.signum is not None

    def defer(self) -> None:
        self.deferring = True

    @property
    def exit_code(self) -> int:
        return 128 + (self.signum or 0)

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum else ""

    def _handler(self, signum, frame) -> None:
        if self.signum is None:
            self.signum = signum
        if not self.deferring:
            raise Interrupted(signum)

    @contextlib.contextmanager
    def installed(self):
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        old = {s: signal.signal(s, self._handler) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for s, h in old.items():
                signal.signal(s, h)


def quits_cleanly(prog: str):
    """A command's ``main`` that a Ctrl-C or SIGTERM ends with one line and the shell's exit
    code (130, 143), not a traceback: for the short commands (teleop-plot, teleop-report,
    teleop-doctor, teleop-study), which have no partial result worth a summary; the ones
    that do (a run, a sweep) handle ``Interrupted`` themselves."""
    import functools
    import sys

    def wrap(main):
        @functools.wraps(main)
        def run(*args, **kwargs):
            # SIGINT keeps Python's own handler (KeyboardInterrupt: subprocess's waits give a
            # child, teleop-study's runs, a moment to end on the same Ctrl-C); SIGTERM raises
            old = signal.signal(signal.SIGTERM, _raise) if threading.current_thread() is threading.main_thread() \
                else None
            try:
                return main(*args, **kwargs)
            except (Interrupted, KeyboardInterrupt) as exc:
                signum = exc.signum if isinstance(exc, Interrupted) else signal.SIGINT
                print(f"{prog}: interrupted ({signal.Signals(signum).name})", file=sys.stderr)
                return 128 + signum
            finally:
                if old is not None:
                    signal.signal(signal.SIGTERM, old)
        return run
    return wrap
