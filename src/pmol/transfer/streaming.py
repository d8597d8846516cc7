"""The learning laws sample by sample, for live use.

:class:`StreamingTerm` runs one source term of a law with the very filter objects
of :func:`pmol.transfer.laws.design_term`, one source sample at a time, holding
their state; :class:`StreamingLearner` sums the terms, saturates and guards the
result. They emit the learner's shift for sample ``t`` as soon as the sources'
samples up to ``t + lead`` are in, and give the same numbers as the batch
:func:`~pmol.transfer.laws.learn_shift` (the tests check it).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.transfer.laws import LawFilters, start_ramp

__all__ = ["StreamingTerm", "StreamingLearner"]


class StreamingTerm:
    """One term ``w_k s_k^`` of a law, fed one source sample at a time.

    Parameters
    ----------
    filters
        The term's filters (from :func:`~pmol.transfer.laws.design_term`).
    available
        The source's lead over the learner, in samples (a live source has a
        finite lead).
    """

    def __init__(self, filters: LawFilters, available: int) -> None:
        if available is None or isinstance(available, bool) or not isinstance(available, int):
            raise InputError("available", "a whole number of samples (a live source)", available)
        if filters.causal_inverse is None:
            raise InputError(
                "filters.inverse",
                "a causal inverse (a minimum-phase learner) for sample-by-sample learning",
                filters.inverse.method,
            )
        self.filters = filters
        self._ramp = start_ramp(filters.q.half)
        # with less than the one sample of preview the inverse needs the shift comes late
        self.late = max(0, 1 - available)
        self.available = max(available, 1)
        self._pre_h = filters.pre_h.stepper()
        self._pre_s = filters.pre_s.stepper() if filters.pre_s is not None else None
        self._inv = filters.causal_inverse.stepper()
        self._mid = filters.mid.stepper() if filters.mid is not None else None
        self._inv2 = filters.causal_inverse.stepper() if filters.mid is not None else None
        self._post = filters.post.stepper() if filters.post is not None else None
        self._pre: list[NDArray] = []
        self._s: list[NDArray] = []
        self._ended = False
        self.emitted = 0

    @property
    def received(self) -> int:
        """Source samples received so far."""
        return len(self._pre)

    def _ready(self, t: int) -> bool:
        if t >= len(self._pre):
            return False
        if self._ended:
            return True
        K = self.filters.q.half
        need_pre = t + min(K, self.available - 1) + 1
        need_s = t + min(K, self.available)
        return need_pre <= len(self._pre) - 1 and need_s <= len(self._s) - 1

    def _x(self, j: int, n_known: int) -> NDArray:
        # x[j] = pre[j + 1], the record's last sample held, zero before the start (at rest)
        if j < 0:
            return np.zeros(3)
        j = min(j, n_known - 1)
        return self._pre[min(j + 1, n_known - 1)]

    def _emit(self, t: int) -> NDArray:
        q = self.filters.q
        K = q.half
        n = len(self._pre)
        limit_x = t + self.available - 1
        qx = np.zeros(3)
        for i, c in zip(range(-K, K + 1), q.taps, strict=True):
            qx += c * self._x(min(t + i, limit_x), n)
        if t < K:  # the inverse starts from rest (as apply_term)
            qx *= self._ramp[t]
        out = self._inv.step(qx)
        if self._mid is not None:
            limit_s = t + self.available
            qs = np.zeros(3)
            for i, c in zip(range(-K, K + 1), q.taps, strict=True):
                j = min(min(t + i, limit_s), n - 1)
                if j >= 0:
                    qs += c * self._s[j]
            out = self._post.step(self._inv2.step(self._mid.step(out + qs)))
        return self.filters.weight * out

    def push(self, h: ArrayLike, s: ArrayLike) -> list[NDArray[np.float64]]:
        """Feed source sample ``(h_t, s_t)``; return the learner samples now computable."""
        if self._ended:
            raise InputError("push", "no samples after finish()", None)
        h = np.asarray(h, dtype=float).reshape(3)
        s = np.asarray(s, dtype=float).reshape(3)
        pre = self._pre_h.step(h)
        if self._pre_s is not None:
            pre = pre + self._pre_s.step(s)
        self._pre.append(pre)
        self._s.append(s)
        return self._drain()

    def finish(self) -> list[NDArray[np.float64]]:
        """The source's record ended: emit the rest (its last sample held)."""
        self._ended = True
        return self._drain()

    def _drain(self) -> list[NDArray[np.float64]]:
        # learner sample t is zero for t < late, else the core sample t - late
        out = []
        while self.emitted < len(self._pre):
            t = self.emitted
            if t < self.late:
                out.append(np.zeros(3))
            elif self._ready(t - self.late):
                out.append(self._emit(t - self.late))
            else:
                break
            self.emitted += 1
        return out


class StreamingLearner:
    """The learner's shift from several live sources, sample by sample.

    Parameters
    ----------
    terms
        One :class:`StreamingTerm` per source with a non-zero weight.
    max_shift
        Saturation (m, per axis), or None.
    """

    def __init__(self, terms: Sequence[StreamingTerm], max_shift: float | None = None) -> None:
        self.terms = list(terms)
        self.max_shift = max_shift
        self._parts: list[list[NDArray]] = [[] for _ in self.terms]
        self._failed = False
        self.saturated_samples = 0
        self.warnings: list[str] = []
        self.emitted = 0

    def push(self, k: int, h: ArrayLike, s: ArrayLike) -> list[NDArray[np.float64]]:
        """Feed a sample of source ``k``; return the learner's shift samples now ready."""
        self._parts[k].extend(self.terms[k].push(h, s))
        return self._drain()

    def finish(self) -> list[NDArray[np.float64]]:
        """Every source's record ended."""
        for k, term in enumerate(self.terms):
            self._parts[k].extend(term.finish())
        return self._drain()

    def _drain(self) -> list[NDArray[np.float64]]:
        ready = min(len(p) for p in self._parts)
        out = []
        for _ in range(ready):
            total = sum(p.pop(0) for p in self._parts)
            if self._failed or not np.all(np.isfinite(total)):
                if not self._failed:
                    self.warnings.append(
                        f"the learned shift became non-finite at sample {self.emitted}; it falls "
                        "back to zero from there"
                    )
                self._failed = True
                total = np.zeros(3)
            if self.max_shift is not None and np.any(np.abs(total) > self.max_shift):
                self.saturated_samples += 1
                total = np.clip(total, -self.max_shift, self.max_shift)
            out.append(total)
            self.emitted += 1
        return out
