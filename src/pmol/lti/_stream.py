"""Sample-by-sample stages with preview, in bounded memory.

A *stage* turns a stream of input samples into a stream of output samples, one
output per input, the same numbers as its batch counterpart on the whole record:

* ``push(x_t)`` feeds one input sample and returns the outputs now computable
  (a list, often of one sample): output ``t`` is out as soon as input
  ``t + lookahead`` is in;
* ``finish()`` says the record ended and returns the remaining outputs,
  computed with the record's last sample held (the batch rule at the end of a
  record, :mod:`pmol.lti`).

Every finite-preview stage holds a fixed amount of memory: its state vectors and
a :class:`Ring` of the last few input samples (sized by its preview and filter
lengths), whatever the length of the stream; ``buffer_sizes()`` reports the
buffers' lengths. A whole-record stage (:class:`WholeRecord`, for data that are
all available before the output is needed) keeps the record and emits at
``finish``.

:class:`Chain` runs stages in series; :class:`CausalStage` wraps a
:class:`~pmol.lti.DiscreteSS` (a causal recursion, lookahead 0);
:class:`Advance` is the one-sample advance ``x[t] = w[t + 1]``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.lti._statespace import DiscreteSS


@runtime_checkable
class Stage(Protocol):
    """What a sample-by-sample stage offers (see the module doc)."""

    lookahead: int | None

    def push(self, x: ArrayLike) -> list[NDArray[np.float64]]: ...

    def finish(self) -> list[NDArray[np.float64]]: ...

    def buffer_sizes(self) -> dict[str, int]: ...


class Ring:
    """The last ``length`` samples of ``channels`` channels, oldest first, in fixed memory.

    Stored twice side by side, so :meth:`view` is always one contiguous slice
    (no copy) and :meth:`flat` one vector for a single matrix product. Starts
    filled with zeros (a signal at rest before it starts).
    """

    __slots__ = ("_buf", "_i", "length")

    def __init__(self, length: int, channels: int) -> None:
        self.length = max(int(length), 1)
        self._buf = np.zeros((2 * self.length, channels))
        self._i = 0

    def append(self, v: NDArray) -> None:
        i = self._i
        self._buf[i] = v
        self._buf[i + self.length] = v
        self._i = i + 1 if i + 1 < self.length else 0

    def view(self) -> NDArray[np.float64]:
        """``(length, channels)``, oldest first (a view: do not keep it)."""
        return self._buf[self._i : self._i + self.length]

    def flat(self) -> NDArray[np.float64]:
        """:meth:`view` as one vector, sample-major."""
        return self._buf[self._i : self._i + self.length].reshape(-1)

    def oldest(self) -> NDArray[np.float64]:
        return self._buf[self._i]

    def __len__(self) -> int:
        return self.length


class HeldStage:
    """Base of the stages: counts samples and holds the last input at ``finish``.

    Subclasses define ``_feed(x) -> output or None``, called once per input
    sample (real, or the last one held after the record ended; ``fed`` counts
    both); it returns an output as soon as one is due, for a stage with a
    lookahead ``a`` when ``fed > a``.
    """

    lookahead: int | None = 0

    def __init__(self) -> None:
        self.received = 0
        self.emitted = 0
        self.fed = 0  # samples fed to _feed: the received ones and the held ones after them
        self._last: NDArray | None = None
        self._ended = False

    def push(self, x: NDArray) -> list[NDArray[np.float64]]:
        """Feed input sample ``t = received`` (a float array); return the outputs now computable.

        The stage may keep a reference to ``x`` until its next sample: pass a new
        array (or one that is not changed until then) each time.
        """
        if self._ended:
            raise InputError("push", "no samples after finish()", type(self).__name__)
        self._last = x
        self.received += 1
        self.fed += 1
        y = self._feed(x)
        if y is None:
            return []
        self.emitted += 1
        return [y]

    def finish(self) -> list[NDArray[np.float64]]:
        """The record ended: the remaining outputs, its last sample held."""
        self._ended = True
        out = []
        while self.emitted < self.received:
            self.fed += 1
            y = self._feed(self._last)
            if y is not None:
                out.append(y)
                self.emitted += 1
        return out

    def buffer_sizes(self) -> dict[str, int]:
        return {}

    def _feed(self, x: NDArray) -> NDArray | None:  # pragma: no cover - abstract
        raise NotImplementedError


class CausalStage(HeldStage):
    """A causal recursion (:class:`DiscreteSS`), one output per input, lookahead 0."""

    def __init__(self, system: DiscreteSS) -> None:
        super().__init__()
        self.system = system
        self._step = system.stepper().step

    def _feed(self, x: NDArray) -> NDArray:
        return self._step(x)


class Advance(HeldStage):
    """``x[t] = w[t + 1]``, the last sample of the record held (lookahead 1)."""

    lookahead = 1

    def _feed(self, x: NDArray) -> NDArray | None:
        # every input after the first gives the output one sample before it
        return x if self.received > 1 else None

    def finish(self) -> list[NDArray[np.float64]]:
        self._ended = True
        if self.emitted < self.received:
            self.emitted += 1
            return [self._last]
        return []


class WholeRecord(HeldStage):
    """Keeps the whole record and applies ``batch`` to it at :meth:`finish`.

    For data that are all there before the output is needed (a recorded flight,
    ``lead = "all"``): memory grows with the record, one row per sample.
    """

    lookahead = None

    def __init__(self, batch: Callable[[NDArray], NDArray]) -> None:
        super().__init__()
        self._batch = batch
        self._rows: list[NDArray] = []

    def push(self, x: ArrayLike) -> list[NDArray[np.float64]]:
        super().push(x)
        self._rows.append(self._last)
        return []

    def _feed(self, x: NDArray) -> None:
        return None

    def finish(self) -> list[NDArray[np.float64]]:
        self._ended = True
        if not self._rows:
            return []
        y = self._batch(np.vstack(self._rows))
        self._rows = []
        self.emitted = self.received
        return list(y)

    def buffer_sizes(self) -> dict[str, int]:
        return {"record": len(self._rows)}


class Chain:
    """Stages in series: each output of one is pushed into the next."""

    def __init__(self, stages: Sequence[Stage]) -> None:
        self.stages = list(stages)

    @property
    def lookahead(self) -> int | None:
        total = 0
        for s in self.stages:
            if s.lookahead is None:
                return None
            total += s.lookahead
        return total

    def push(self, x: ArrayLike) -> list[NDArray[np.float64]]:
        outs = [x]
        for st in self.stages:
            nxt: list[NDArray] = []
            for o in outs:
                nxt.extend(st.push(o))
            if not nxt:
                return []
            outs = nxt
        return outs

    def finish(self) -> list[NDArray[np.float64]]:
        carry: list[NDArray] = []
        for st in self.stages:
            out: list[NDArray] = []
            for c in carry:
                out.extend(st.push(c))
            out.extend(st.finish())
            carry = out
        return carry

    def buffer_sizes(self) -> dict[str, int]:
        out = {}
        for i, st in enumerate(self.stages):
            for k, v in st.buffer_sizes().items():
                out[f"{i}.{type(st).__name__}.{k}"] = v
        return out
