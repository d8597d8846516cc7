"""Timing statistics in constant memory: a log-spaced histogram of durations."""

from __future__ import annotations

import math
from bisect import bisect_left
from itertools import accumulate

import numpy as np

__all__ = ["Histogram", "StageTimes", "STAGES"]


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


#: The stages of a learner node, in the order a sample goes through them.
STAGES = ("receive", "verify", "decode", "learn", "guard", "encode", "sign", "publish", "round")

_SUB = 4  # sub-bins per octave: 2**_SUB (16), a resolution of 4.4 %


class StageTimes:
    """Per-stage durations in integer nanoseconds, in preallocated log-spaced bins.

    Cheap enough to stay on: :meth:`add` appends the integer to a short staging list
    (tens of nanoseconds; ``raw(stage).append`` is the same without the method call);
    every :data:`FLUSH` values of a stage are binned at once with numpy into its
    fixed bins: octaves split in 16 (a value is reported as its bin's upper edge, at
    most 4.4 % high; ``max``, ``count`` and the total are exact). Memory is fixed:
    ``len(stages)`` x 1,056 counters and at most :data:`FLUSH` staged values each.

    Stages (:data:`STAGES`): ``receive`` taking a message out of Zenoh (key, payload
    and attachment as Python objects), ``verify`` its HMAC tag, ``decode`` msgpack, the
    field checks and the replay window, ``learn`` the learner's checks, reorder window
    and streaming step (the sample that completes a round steps every source of it at
    once), ``guard`` the per-sample guard of a shift, ``encode`` and ``sign`` the shift
    message, ``publish`` the put, and ``round``: from taking the message that completed
    a round out of Zenoh to the put of the shifts it made (the node's own part of the
    sample-to-shift latency).
    """

    BINS = 66 << _SUB
    FLUSH = 1024

    def __init__(self, stages: tuple[str, ...] = STAGES) -> None:
        self.stages = tuple(stages)
        self.index = {name: k for k, name in enumerate(self.stages)}
        self._bins = np.zeros((len(self.stages), self.BINS), dtype=np.int64)
        self._raw: list[list[int]] = [[] for _ in self.stages]
        self._count = [0] * len(self.stages)
        self._total = [0] * len(self.stages)
        self._max = [0] * len(self.stages)

    def raw(self, stage: int) -> list[int]:
        """The staging list of stage number ``stage`` (append ns to it; see :meth:`check`)."""
        return self._raw[stage]

    def add(self, stage: int, ns: int) -> None:
        """Add one duration (ns) to stage number ``stage``."""
        r = self._raw[stage]
        r.append(ns)
        if len(r) >= 8 * self.FLUSH:  # nobody called check(): bin it now
            self._flush(stage)

    def check(self) -> None:
        """Bin the stages whose staging list is full (after appending to :meth:`raw`)."""
        for k, r in enumerate(self._raw):
            if len(r) >= self.FLUSH:
                self._flush(k)

    def _flush(self, stage: int) -> None:
        r = self._raw[stage]
        if not r:
            return
        ns = np.maximum(np.array(r, dtype=np.int64), 0)
        r.clear()
        bl = np.frexp(ns.astype(float))[1]  # bit length, exact below 2**53 ns
        shift = np.maximum(bl - _SUB - 1, 0)
        frac = np.right_shift(ns, shift) & ((1 << _SUB) - 1)
        b = np.where(bl <= _SUB + 1, ns, (bl << _SUB) + frac)
        np.minimum(b, self.BINS - 1, out=b)
        self._bins[stage] += np.bincount(b, minlength=self.BINS)
        self._count[stage] += ns.size
        self._total[stage] += int(ns.sum())
        self._max[stage] = max(self._max[stage], int(ns.max()))

    def count(self, stage: int) -> int:
        """Durations added to stage number ``stage``."""
        return self._count[stage] + len(self._raw[stage])

    @staticmethod
    def _upper(b: int) -> int:
        """The largest value (ns) of bin ``b``."""
        if b < (1 << (_SUB + 1)):
            return b
        bl, frac = b >> _SUB, b & ((1 << _SUB) - 1)
        low = ((1 << _SUB) | frac) << (bl - _SUB - 1)
        return low + (1 << (bl - _SUB - 1)) - 1

    def percentiles(self, stage: int, qs: list[float]) -> list[float]:
        """Percentiles (0..100) of stage number ``stage`` in ns (NaN when empty)."""
        self._flush(stage)
        n = self._count[stage]
        if n == 0:
            return [math.nan] * len(qs)
        cum = np.cumsum(self._bins[stage])
        out = []
        for q in qs:
            rank = max(1, math.ceil(q / 100.0 * n))
            b = int(np.searchsorted(cum, rank))
            out.append(float(min(self._upper(b), self._max[stage])))
        return out

    def summary(self) -> dict[str, dict]:
        """``{stage: {"count", "p50", "p99", "max", "mean", "total_ms"}}`` (us; total in ms)."""
        out = {}
        for k, name in enumerate(self.stages):
            self._flush(k)
            n = self._count[k]
            if n == 0:
                out[name] = {"count": 0}
                continue
            p50, p99 = self.percentiles(k, [50, 99])
            out[name] = {
                "count": n,
                "p50": round(p50 / 1e3, 3),
                "p99": round(p99 / 1e3, 3),
                "max": round(self._max[k] / 1e3, 3),
                "mean": round(self._total[k] / n / 1e3, 3),
                "total_ms": round(self._total[k] / 1e6, 3),
            }
        return out

    def table(self) -> str:
        """The summary as aligned text (``pmol node ... --stats``)."""
        head = (
            f"{'stage':<9} {'count':>9} {'p50 us':>9} {'p99 us':>9} {'max us':>10} {'total ms':>10}"
        )
        rows = [head]
        for name, d in self.summary().items():
            if not d["count"]:
                rows.append(f"{name:<9} {0:>9}")
                continue
            rows.append(
                f"{name:<9} {d['count']:>9} {d['p50']:>9.1f} {d['p99']:>9.1f} "
                f"{d['max']:>10.1f} {d['total_ms']:>10.1f}"
            )
        return "\n".join(rows)
