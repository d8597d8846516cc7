"""The per-sample hooks of a live shift: a guard before it is sent, a fallback when it is missing.

:class:`ShiftGuard` is the contract of a per-sample guard in the learner node: every
shift, after the learner (and a prior shift, :mod:`pmol.live._prior`) made it and
before it is encoded, goes through ``guard.check(vehicle, i, ref, shift)``, which
returns the shift to send (as it is, or repaired) or ``None`` to withhold it (the
vehicle then holds and decays its last safe shift, below). A physics guard (the
speed, acceleration, tilt and geofence of the flight a shift produces) plugs in
here; :class:`BoundGuard` is the default: a shift within ``max_shift`` and finite.

:class:`ShiftFallback` is what a vehicle flies when the shift for a sample is not
there in time (lost, late, withheld, the learner gone): it holds the last safe shift
(the one it flew, within every limit) for ``hold`` seconds, then decays it linearly
to zero over ``decay`` seconds. The shift is zero at most ``hold + decay`` after the
last shift arrived, or later only where the vehicle's speed and acceleration limits
forbid a decay that fast (its governor then brings it down as fast as they allow).
When shifts come again the vehicle takes them (through the governor: no jump).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from pmol.errors import InputError

__all__ = ["ShiftGuard", "BoundGuard", "ShiftFallback"]

Vec3 = tuple[float, float, float]


@runtime_checkable
class ShiftGuard(Protocol):
    """A per-sample check of a learned shift before the learner node sends it."""

    def check(self, vehicle: str, i: int, ref: Vec3, shift: Vec3) -> Vec3 | None:
        """The shift to send for ``vehicle``'s sample ``i`` (m, ENU), or None to withhold it.

        ``ref`` is the vehicle's route at sample ``i`` (absolute, m); the setpoint it
        flies is ``ref + shift``. Called once per shift, in the node's loop: it must not
        block, and its time is the ``guard`` stage of the node's timing.
        """
        ...


@dataclass(frozen=True)
class BoundGuard:
    """The default guard: a finite shift within ``max_shift`` per axis (m) is sent, else none.

    The streaming learner already saturates its shift at ``max_shift``; a prior shift
    added to it may not be (the node saturates the sum), so this is the last check
    before the wire.
    """

    max_shift: float | None

    def check(self, vehicle: str, i: int, ref: Vec3, shift: Vec3) -> Vec3 | None:
        a, b, c = shift
        if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
            return None
        bound = self.max_shift
        if bound is not None and max(abs(a), abs(b), abs(c)) > bound * (1 + 1e-12):
            return None
        return shift


@dataclass(frozen=True)
class ShiftFallback:
    """Hold the last safe shift ``hold`` s, then decay it linearly to zero over ``decay`` s.

    Attributes
    ----------
    hold
        Seconds the last safe shift is held when no shift comes (a late shift is then
        usually there: one or two samples).
    decay
        Seconds of the linear decay to zero after the hold.
    """

    hold: float = 0.05
    decay: float = 0.5

    def __post_init__(self) -> None:
        for name in ("hold", "decay"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise InputError(f"fallback.{name}", "a finite number of seconds >= 0", v)

    @property
    def zero_after(self) -> float:
        """Seconds after the last shift by which the fallback shift is zero."""
        return self.hold + self.decay

    def factor(self, missing: int, dt: float) -> float:
        """The fraction of the held shift flown ``missing`` samples after the last shift.

        ``missing = 1`` is the first sample without a shift.
        """
        t = missing * dt
        if t <= self.hold:
            return 1.0
        if self.decay <= 0:
            return 0.0
        return max(0.0, 1.0 - (t - self.hold) / self.decay)

    def phase(self, missing: int, dt: float) -> str:
        """``"hold"``, ``"decay"`` or ``"zero"`` (for the counts)."""
        f = self.factor(missing, dt)
        return "hold" if f >= 1.0 else ("decay" if f > 0 else "zero")
