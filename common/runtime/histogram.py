"""Fixed-bin histograms for percentiles of long runs in constant memory."""

from __future__ import annotations

import numpy as np


class Histogram:
    """Counts of values in bins of ``resolution`` from 0 to ``limit``; one overflow bin; exact max."""

    def __init__(self, resolution: float, limit: float) -> None:
        self.resolution = float(resolution)
        self.n_bins = int(limit / resolution) + 1
        # a plain list: adding to it costs a third of a numpy scalar update, once per tick
        self.counts = [0] * (self.n_bins + 1)
        self.count = 0
        self.max = float("-inf")
        self._inv = 1.0 / self.resolution

    def add(self, value: float) -> None:
        # three per control tick: kept to the fewest operations
        i = int(value * self._inv)
        if i > self.n_bins:
            i = self.n_bins
        elif i < 0:
            i = 0
        self.counts[i] += 1
        self.count += 1
        if value > self.max:
            self.max = value

    def percentile(self, p: float) -> float | None:
        if self.count == 0:
            return None
        target = p / 100.0 * self.count
        c = np.cumsum(np.asarray(self.counts, dtype=np.int64))
        i = int(np.searchsorted(c, target, side="left"))
        if i >= self.n_bins:
            return self.max
        return (i + 0.5) * self.resolution

    def summary(self, scale: float = 1.0, digits: int = 1, ps=(50, 99, 99.9)) -> dict:
        out = {}
        for p in ps:
            v = self.percentile(p)
            key = "p" + str(p).replace(".", "")
            out[key] = None if v is None else round(v * scale, digits)
        out["max"] = None if self.count == 0 else round(self.max * scale, digits)
        out["count"] = self.count
        return out
