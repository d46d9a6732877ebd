"""An injected network delay without I/O: items in with ``now``, items out when due.

``DelayLine`` holds whatever is sent through it (message objects in the
virtual-time runner, datagrams in the daemons) until ``now`` reaches its
delivery time: send time + delay + jitter, unless dropped by the seeded loss
model.  ``next_due()`` is the timer a caller sleeps to; the daemons poll it at
every tick, so delivery happens at tick resolution.
"""

from __future__ import annotations

import heapq
import random
from typing import Any


class DelayLine:
    def __init__(self, delay_s: float = 0.0, jitter_s: float = 0.0, loss: float = 0.0,
                 seed: int = 0, reorder: bool = False, duplicate: float = 0.0,
                 burst_enter: float = 0.0, burst_exit: float = 1.0,
                 outages: tuple[tuple[float, float], ...] = ()) -> None:
        """``loss``: independent drop probability.  ``burst_enter``/``burst_exit``: a
        Gilbert model, the probability per datagram of entering / leaving a burst in
        which everything is lost.  ``duplicate``: probability of sending a datagram
        twice.  ``outages``: (start, duration) in s from the first send, during which
        everything is lost.
        """
        if not (delay_s >= 0.0 and jitter_s >= 0.0 and 0.0 <= loss < 1.0 and 0.0 <= duplicate < 1.0
                and 0.0 <= burst_enter < 1.0 and 0.0 < burst_exit <= 1.0):
            raise ValueError(f"bad delay line: delay={delay_s} jitter={jitter_s} loss={loss} duplicate={duplicate}")
        self.delay = float(delay_s)
        self.jitter = float(jitter_s)
        self.loss = float(loss)
        self.reorder = reorder
        self.duplicate = float(duplicate)
        self.burst_enter = float(burst_enter)
        self.burst_exit = float(burst_exit)
        self.outages = tuple((float(a), float(b)) for a, b in outages)
        # without a loss model, send skips the draws (every tick, both ways)
        self._lossy = bool(self.loss or self.burst_enter or self.outages)
        self._in_burst = False
        self._t_first: float | None = None
        self._rng = random.Random(seed)
        # the FIFO as two lists read from _head on, compacted now and then: compiled, a list's
        # append and index are native where a deque's are method calls through Python
        self._due: list[float] = []
        self._items: list[Any] = []
        self._head = 0
        self._heap: list[tuple[float, int, Any]] = []
        self._n = 0
        self._last_due = float("-inf")
        self.sent = 0
        self.dropped = 0
        self.duplicated = 0

    def __len__(self) -> int:
        return len(self._due) - self._head + len(self._heap)

    def _lost(self, now: float) -> bool:
        if self._t_first is None:
            self._t_first = now
        if self.outages:
            rel = now - self._t_first
            for a, d in self.outages:
                if a <= rel < a + d:
                    return True
        if self.burst_enter:
            if self._in_burst:
                self._in_burst = self._rng.random() >= self.burst_exit
            else:
                self._in_burst = self._rng.random() < self.burst_enter
            if self._in_burst:
                return True
        return bool(self.loss) and self._rng.random() < self.loss

    def send(self, item: Any, now: float) -> None:
        self.sent += 1
        if self._lossy and self._lost(now):
            self.dropped += 1
            return
        self._enqueue(item, now)
        if self.duplicate and self._rng.random() < self.duplicate:
            self.duplicated += 1
            self._enqueue(item, now)

    def _enqueue(self, item: Any, now: float) -> None:
        due = now + self.delay
        if self.jitter:
            due += self._rng.uniform(0.0, self.jitter)
        if self.reorder:
            self._n += 1
            heapq.heappush(self._heap, (due, self._n, item))
        else:
            # without reordering a late item holds back the ones behind it, as a FIFO link does
            if due < self._last_due:
                due = self._last_due
            self._last_due = due
            self._due.append(due)
            self._items.append(item)

    def receive(self, now: float, period: float = 0.0) -> list[Any]:
        """The items due at ``now``.  A loop ticking every ``period`` passes it: it then takes
        the items due before the middle of its next period, so the delay is rounded to the
        nearest tick instead of up to the next one (a 500 ms delay is 500 ms +- half a
        period, not 500 ms plus half a period on average, and exact multiples of the period
        do not come a tick late when floating point puts the due time a hair after the tick).
        """
        limit = now + 0.5 * period
        out: list[Any] = []
        due, items = self._due, self._items
        head, n = self._head, len(due)
        while head < n and due[head] <= limit:
            out.append(items[head])
            head += 1
        if head == n:  # all delivered (every tick without delay): empty, nothing to move
            if n:
                due.clear()
                items.clear()
            head = 0
        elif head >= 1024 and 2 * head >= n:  # the delivered front dropped, at most every 1024 items
            del due[:head]
            del items[:head]
            head = 0
        self._head = head
        heap = self._heap
        while heap and heap[0][0] <= limit:
            out.append(heapq.heappop(heap)[2])
        return out

    def next_due(self) -> float | None:
        cands = []
        if self._head < len(self._due):
            cands.append(self._due[self._head])
        if self._heap:
            cands.append(self._heap[0][0])
        return min(cands) if cands else None
