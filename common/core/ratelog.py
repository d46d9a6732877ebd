"""Log lines a peer can provoke, at most one a second per kind, each with its count.

A refusal, a peer restart, a send that failed: each is a fault worth a line, and each can
be made to happen thousands of times a second by a flood or a replay.  ``RateLimitedLog``
says the first at once, then at most one line per ``every_s`` per key with how many there
were since the last line; what is pending when the flood stops is said by ``flush`` (called
every tick: one float compare while nothing is pending).
"""

from __future__ import annotations

import logging
import math


class RateLimitedLog:
    def __init__(self, log: logging.Logger, every_s: float = 1.0) -> None:
        self.log = log
        self.every = every_s
        # key -> [time of the next line, count since the last line, level, template, args]
        self._entries: dict[str, list] = {}
        self._next_flush = math.inf

    def note(self, key: str, now: float, level: int, template: str, *args: object, n: int = 1) -> None:
        """Count ``n`` events of ``key``; ``template % (count, *args)`` is the line."""
        e = self._entries.get(key)
        if e is None:
            e = self._entries[key] = [-math.inf, 0, level, template, args]
        e[1] += n
        e[2], e[3], e[4] = level, template, args
        if now >= e[0]:
            self._emit(e, now)
        elif e[0] < self._next_flush:
            self._next_flush = e[0]

    def _emit(self, e: list, now: float) -> None:
        self.log.log(e[2], e[3], e[1], *e[4])
        e[0] = now + self.every
        e[1] = 0

    def flush(self, now: float) -> None:
        """Say the counts still pending whose second has passed."""
        if now < self._next_flush:
            return
        nxt = math.inf
        for e in self._entries.values():
            if e[1]:
                if now >= e[0]:
                    self._emit(e, now)
                else:
                    nxt = min(nxt, e[0])
        self._next_flush = nxt
