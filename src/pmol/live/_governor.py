"""The per-sample limits of a live vehicle's commanded setpoint.

A live vehicle gets its shift one sample at a time (or not at all, under a fault), so
``[limits]`` are enforced per sample by a governor with the interface of
``pmol.limits.governor.SetpointGovernor``::

    gov = SetpointGovernor(dt, max_shift, max_speed, max_accel, start)
    shift_t = gov.step(ref_t, desired_shift_t)   # or None: ramp the shift to zero

:func:`make_governor` returns that governor (provably within the limits at every
sample: see :mod:`pmol.limits.governor`), wrapped in :class:`TimedGovernor`, which
measures each step's solve time.
"""

from __future__ import annotations

import time
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.limits import SetpointGovernor
from pmol.live._stats import Histogram

__all__ = ["Governor", "TimedGovernor", "make_governor", "governor_kind"]


class Governor(Protocol):
    """The per-sample limits contract."""

    def step(self, ref_t: ArrayLike, desired_shift_t: ArrayLike | None) -> NDArray[np.float64]:
        """The shift to command at this sample (m), within the limits."""
        ...


class TimedGovernor:
    """A governor whose every step is timed (``times``: a :class:`Histogram`, s)."""

    def __init__(self, inner: Governor) -> None:
        self.inner = inner
        self.times = Histogram()

    def step(self, ref_t: ArrayLike, desired_shift_t: ArrayLike | None) -> NDArray[np.float64]:
        tic = time.perf_counter()
        out = self.inner.step(ref_t, desired_shift_t)
        self.times.add(time.perf_counter() - tic)
        return out


def governor_kind() -> str:
    """The name of the governor class in use (for the node's status)."""
    return SetpointGovernor.__name__


def make_governor(
    dt: float,
    max_shift: float | None,
    max_speed: float,
    max_accel: float,
    start: ArrayLike,
    *,
    route: ArrayLike | None = None,
) -> TimedGovernor:
    """The per-sample governor of a live vehicle, timed.

    ``route`` (the vehicle's planned route, ``(N, 3)`` m) lets the governor check it
    against the limits and brake with what the route leaves.
    """
    limits = (("max_shift", max_shift), ("max_speed", max_speed), ("max_accel", max_accel))
    for name, value in limits:
        if value is None or not np.isfinite(value) or value <= 0:
            raise InputError(
                f"limits.{name}", "a positive number for a vehicle that learns live", value
            )
    if route is None:
        return TimedGovernor(SetpointGovernor(dt, max_shift, max_speed, max_accel, start))
    return TimedGovernor(
        SetpointGovernor(dt, max_shift, max_speed, max_accel, start, route=np.asarray(route))
    )
