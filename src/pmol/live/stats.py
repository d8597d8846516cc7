"""Timing statistics in constant memory: a log-spaced histogram of durations."""

from __future__ import annotations

import math
from bisect import bisect_left
from itertools import accumulate

__all__ = ["Histogram"]


class Histogram:
    """Durations (s) in log-spaced bins: 1 % resolution from 100 ns to 1000 s.

    Percentiles are read off the bins (the bin's upper edge, at most 1 % high);
    ``max`` and ``count`` are exact. Memory does not grow with the number of samples.
    """

    LOW = 1e-7
    HIGH = 1e3
    STEP = 1.01

    def __init__(self) -> None:
        self._log_step = math.log(self.STEP)
        self._n_bins = int(math.ceil(math.log(self.HIGH / self.LOW) / self._log_step)) + 2
        self._bins = [0] * self._n_bins
        self.count = 0
        self.max = 0.0
        self.total = 0.0

    def add(self, seconds: float) -> None:
        """Add one duration (s); non-finite or negative values count as 0."""
        x = float(seconds)
        if not x > 0 or not math.isfinite(x):
            x = 0.0
        self.count += 1
        self.total += x
        if x > self.max:
            self.max = x
        if x <= self.LOW:
            b = 0
        else:
            b = min(self._n_bins - 1, 1 + int(math.log(x / self.LOW) / self._log_step))
        self._bins[b] += 1

    def percentile(self, q: float) -> float:
        """The ``q``-th percentile (0..100) in seconds (NaN when empty)."""
        return self.percentiles([q])[0]

    def percentiles(self, qs: list[float]) -> list[float]:
        """Several percentiles (0..100) in seconds, from one pass over the bins."""
        if self.count == 0:
            return [math.nan] * len(qs)
        cum = list(accumulate(self._bins))  # C loops: ~30 us for the 2300 bins
        out = []
        for q in qs:
            rank = max(1, math.ceil(q / 100.0 * self.count))
            b = bisect_left(cum, rank)  # the first bin where the count reaches the rank
            if b >= len(cum):  # pragma: no cover - rank <= count = cum[-1]
                out.append(self.max)
                continue
            out.append(min(self.LOW * self.STEP**b, self.max))
        return out

    def summary(self, scale: float = 1e6) -> dict:
        """``{"count", "p50", "p99", "max", "mean"}`` in ``1/scale`` s (default microseconds)."""
        if self.count == 0:
            return {"count": 0}
        p50, p99 = self.percentiles([50, 99])
        return {
            "count": self.count,
            "p50": round(p50 * scale, 3),
            "p99": round(p99 * scale, 3),
            "max": round(self.max * scale, 3),
            "mean": round(self.total / self.count * scale, 3),
        }
