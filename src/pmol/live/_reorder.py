"""A bounded reorder window: one vehicle's samples put back in order, gaps made explicit.

Samples are released strictly in index order, each exactly once. A sample that
arrives ahead of a missing one waits in the window (at most ``size`` of them); one
that arrives too far ahead (``overflow``), twice (``duplicate``) or beyond the
route's end (``beyond_end``) is refused. Nothing is ever invented for a missing
sample: the window waits for it (the learner asks the vehicle to send it again,
:mod:`pmol.live._learner`) and reports the gap (:meth:`ReorderWindow.missing`).
"""

from __future__ import annotations

from typing import Any

from pmol.errors import InputError

__all__ = ["ReorderWindow"]


class ReorderWindow:
    """Put samples ``0, 1, ..., length - 1`` back in order.

    Parameters
    ----------
    size
        How many samples beyond the next missing one may wait.
    length
        Number of samples of the route (the last index is ``length - 1``).
    """

    def __init__(self, size: int, length: int) -> None:
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise InputError("window", "a whole number of samples >= 1", size)
        self.size = size
        self.length = int(length)
        self.next = 0
        self.highest = -1
        self._waiting: dict[int, Any] = {}

    @property
    def ended(self) -> bool:
        """Every sample of the route was released."""
        return self.next >= self.length

    @property
    def waiting(self) -> int:
        """Samples held ahead of a missing one."""
        return len(self._waiting)

    @property
    def has_gap(self) -> bool:
        """A later sample was seen (held or refused as overflow) while the next is missing."""
        return self.highest >= self.next

    def offer(self, i: int, item: Any) -> str | None:
        """Take sample ``i``; return None, or why it is refused."""
        if i >= self.length:
            return "beyond_end"
        if i < self.next or i in self._waiting:
            return "duplicate"
        self.highest = max(self.highest, i)
        if i >= self.next + self.size:
            return "overflow"
        self._waiting[i] = item
        return None

    def in_order(self, i: int) -> bool:
        """Whether sample ``i`` is the next one and nothing waits (:meth:`take` it at once)."""
        return i == self.next and not self._waiting and i < self.length

    def take(self, i: int) -> None:
        """Release sample ``i`` at once (it must be :meth:`in_order`): what
        ``offer(i, item)`` then ``release()`` would do, without holding it."""
        self.next = i + 1
        if i > self.highest:
            self.highest = i

    def release(self) -> list[tuple[int, Any]]:
        """The samples now in order, ``[(i, item), ...]`` (removed from the window)."""
        out = []
        while self.next in self._waiting:
            out.append((self.next, self._waiting.pop(self.next)))
            self.next += 1
        return out

    def missing(self) -> tuple[int, int] | None:
        """``(first, stop)``: the next missing samples (at most ``size``), or None at the end.

        Up to the next sample held, else up to the latest seen, else ``size`` ahead.
        """
        if self.ended:
            return None
        if self._waiting:
            stop = min(self._waiting)
        elif self.highest >= self.next:
            stop = self.highest + 1
        else:
            stop = self.length
        return (self.next, min(stop, self.next + self.size, self.length))
