"""Waypoint routes sampled at ``dt``, and their transforms.

With ``m`` waypoints ``w_0 .. w_{m-1}`` and segment time ``T``, for ``t`` in
segment ``j`` (``j T <= t < (j + 1) T``, ``tau = (t - j T) / T``)::

    r(t) = w_j + b(tau) (w_{j+1} - w_j)

with ``b = 1`` (``"step"``), ``b = tau`` (``"linear"``) or
``b = 10 tau^3 - 15 tau^4 + 6 tau^5`` (``"minjerk"``); from ``(m - 1) T`` on,
``r = w_{m-1}`` for ``final_hold`` seconds. Samples are at ``t_i = i dt``,
``i = 0 .. round(D / dt)`` with ``D = (m - 1) T + final_hold``.

A route transformed by a diagonal scaling ``Lambda`` about its start point and
moved to a new start point is ``start + Lambda (r - w_0)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.validate import choice, nonnegative, positive, sample_period

SHAPES = ("step", "linear", "minjerk")


def _blend(shape: str, tau: NDArray) -> NDArray:
    if shape == "step":
        return np.ones_like(tau)
    if shape == "linear":
        return tau
    return tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)


@dataclass(frozen=True)
class Reference:
    """A sampled route: ``positions[i]`` (m) at ``t[i] = i dt`` (s).

    Attributes
    ----------
    positions : ndarray, shape (N, 3)
        Absolute positions, m.
    dt : float
        Sample period, s.
    origin : ndarray, shape (3,)
        The start point the route is expressed about (its first waypoint).
    """

    positions: NDArray[np.float64]
    dt: float
    origin: NDArray[np.float64]

    @property
    def samples(self) -> int:
        """Number of samples ``N``."""
        return self.positions.shape[0]

    @property
    def t(self) -> NDArray[np.float64]:
        """Sample times ``i dt`` (s)."""
        return np.arange(self.samples) * self.dt

    def deviation(self) -> NDArray[np.float64]:
        """Positions relative to the start point, ``(N, 3)``."""
        return self.positions - self.origin

    def transformed(self, scale: ArrayLike, start: ArrayLike) -> Reference:
        """``start + diag(scale) (r - origin)``: a scaled route with a new start point."""
        lam = np.asarray(scale, dtype=float).reshape(3)
        s0 = np.asarray(start, dtype=float).reshape(3)
        return Reference(s0 + self.deviation() * lam, self.dt, s0)


@dataclass(frozen=True)
class Route:
    """A waypoint route (see the module doc for its semantics).

    Parameters
    ----------
    waypoints
        ``(m, 3)`` positions in m, ``m >= 2``; the first is the start point.
    shape
        ``"step"``, ``"linear"`` or ``"minjerk"``.
    segment_time
        Time per segment, s.
    final_hold
        Time at the last waypoint, s.
    """

    waypoints: NDArray[np.float64]
    shape: str = "minjerk"
    segment_time: float = 1.5
    final_hold: float = 1.5

    def __post_init__(self) -> None:
        try:
            w = np.asarray(self.waypoints, dtype=float)
        except (TypeError, ValueError):
            raise InputError(
                "reference.waypoints", "a list of [x, y, z] points", self.waypoints
            ) from None
        if w.ndim != 2 or w.shape[1] != 3 or w.shape[0] < 2:
            raise InputError("reference.waypoints", "at least 2 points [x, y, z] (m)", w.shape)
        if not np.all(np.isfinite(w)):
            raise InputError("reference.waypoints", "finite numbers", w.tolist())
        choice("reference.shape", self.shape, SHAPES)
        positive("reference.segment_time", self.segment_time, unit="s")
        nonnegative("reference.final_hold", self.final_hold, unit="s")
        object.__setattr__(self, "waypoints", w)

    @property
    def duration(self) -> float:
        """``D = (m - 1) T + final_hold`` (s)."""
        return (self.waypoints.shape[0] - 1) * self.segment_time + self.final_hold

    def sample(self, dt: float) -> Reference:
        """Sample the route at ``t_i = i dt``."""
        dt = sample_period("dt", dt)
        n = int(round(self.duration / dt)) + 1
        t = np.arange(n) * dt
        w = self.waypoints
        m = w.shape[0]
        T = self.segment_time
        # segment index, robust to rounding at the segment boundaries
        j = np.floor(t / T + 1e-9).astype(int)
        inside = j < m - 1
        out = np.repeat(w[-1][None, :], n, axis=0)
        ji = j[inside]
        tau = np.clip(t[inside] / T - ji, 0.0, 1.0)
        out[inside] = w[ji] + _blend(self.shape, tau)[:, None] * (w[ji + 1] - w[ji])
        return Reference(out, float(dt), w[0].copy())
