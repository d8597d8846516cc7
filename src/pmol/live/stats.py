"""Timing statistics in constant memory: a log-spaced histogram of durations."""

from __future__ import annotations

import math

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
        if self.count == 0:
            return math.nan
        rank = max(1, math.ceil(q / 100.0 * self.count))
        seen = 0
        for b, n in enumerate(self._bins):
            seen += n
            if seen >= rank:
                edge = self.LOW * self.STEP**b
                return min(edge, self.max)
        return self.max  # pragma: no cover

    def summary(self, scale: float = 1e6) -> dict:
        """``{"count", "p50", "p99", "max", "mean"}`` in ``1/scale`` s (default microseconds)."""
        if self.count == 0:
            return {"count": 0}
        return {
            "count": self.count,
            "p50": round(self.percentile(50) * scale, 3),
            "p99": round(self.percentile(99) * scale, 3),
            "max": round(self.max * scale, 3),
            "mean": round(self.total / self.count * scale, 3),
        }
