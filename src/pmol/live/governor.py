"""The per-sample limits of a live vehicle's commanded setpoint.

A live vehicle gets its shift one sample at a time (or not at all, under a fault), so
``[limits]`` are enforced per sample by a governor with the interface of
``pmol.limits.governor.SetpointGovernor``::

    gov = SetpointGovernor(dt, max_shift, max_speed, max_accel, start)
    shift_t = gov.step(ref_t, desired_shift_t)   # or None: ramp the shift to zero

:func:`make_governor` returns that governor when it is installed. Until then it
returns :class:`RateLimitPlaceholder`, which is *not* that governor: it guarantees
the speed and acceleration limits of the commanded setpoint ``ref + shift`` at every
sample (they are all it is tested for), and the shift bound only where the route
leaves room for it. :class:`TimedGovernor` measures each step's solve time.
"""

from __future__ import annotations

import time
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.live.stats import Histogram

__all__ = ["Governor", "RateLimitPlaceholder", "TimedGovernor", "make_governor", "governor_kind"]


class Governor(Protocol):
    """The per-sample limits contract."""

    def step(self, ref_t: ArrayLike, desired_shift_t: ArrayLike | None) -> NDArray[np.float64]:
        """The shift to command at this sample (m), within the limits."""
        ...


class RateLimitPlaceholder:
    """Placeholder until ``pmol.limits.governor`` lands (see the module doc).

    Per axis, the commanded setpoint ``c_t = ref_t + s_t`` is the point nearest to
    the desired one within ``|c_t - c_{t-1}| <= v dt`` and
    ``|(c_t - c_{t-1}) - (c_{t-1} - c_{t-2})| <= a dt^2`` (starting at rest at
    ``start``); with no desired shift the shift is driven to zero along a braking
    curve ``|ds/dt| <= sqrt(2 a' |s|)`` with ``a' = a / 2``. The speed and acceleration
    limits hold at every sample whenever the previous sample respected them; the
    shift is clipped to ``max_shift`` only where that stays within them.
    """

    def __init__(
        self,
        dt: float,
        max_shift: float | None,
        max_speed: float,
        max_accel: float,
        start: ArrayLike,
    ) -> None:
        self.dt = float(dt)
        self.max_shift = max_shift
        # a relative margin of 1e-9 absorbs the rounding of ref + shift and its differences
        self.max_speed = float(max_speed) * (1 - 1e-9)
        self.max_accel = float(max_accel) * (1 - 1e-9)
        s0 = np.asarray(start, dtype=float).reshape(3)
        self._c1 = s0.copy()  # c_{t-1}
        self._v1 = np.zeros(3)  # (c_{t-1} - c_{t-2}) / dt
        self._s1 = np.zeros(3)  # s_{t-1}

    def step(self, ref_t: ArrayLike, desired_shift_t: ArrayLike | None) -> NDArray[np.float64]:
        dt, a, v = self.dt, self.max_accel, self.max_speed
        ref = np.asarray(ref_t, dtype=float).reshape(3)
        if desired_shift_t is None:
            s1 = self._s1
            # braking curve toward zero, at half the acceleration (the rest for the route)
            speed = np.minimum(np.sqrt(2 * 0.5 * a * np.abs(s1)), np.abs(s1) / dt)
            want = s1 - np.sign(s1) * speed * dt
        else:
            want = np.asarray(desired_shift_t, dtype=float).reshape(3)
            if not np.all(np.isfinite(want)):
                raise InputError("desired_shift_t", "finite numbers (m)", want.tolist())
        if self.max_shift is not None:
            want = np.clip(want, -self.max_shift, self.max_shift)
        c_want = ref + want
        lo_v = np.maximum(-v, self._v1 - a * dt)
        hi_v = np.minimum(v, self._v1 + a * dt)
        lo_v = np.minimum(lo_v, hi_v)  # never empty while the last sample was within limits
        vel = np.clip((c_want - self._c1) / dt, lo_v, hi_v)
        c = self._c1 + vel * dt
        self._v1 = vel
        self._c1 = c
        self._s1 = c - ref
        return self._s1.copy()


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
    """``"SetpointGovernor"`` when ``pmol.limits.governor`` is installed, else the placeholder."""
    try:
        from pmol.limits.governor import SetpointGovernor  # noqa: F401
    except ImportError:
        return "RateLimitPlaceholder"
    return "SetpointGovernor"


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
    try:
        from pmol.limits.governor import SetpointGovernor
    except ImportError:
        return TimedGovernor(RateLimitPlaceholder(dt, max_shift, max_speed, max_accel, start))
    if route is None:
        return TimedGovernor(SetpointGovernor(dt, max_shift, max_speed, max_accel, start))
    return TimedGovernor(
        SetpointGovernor(dt, max_shift, max_speed, max_accel, start, route=np.asarray(route))
    )
