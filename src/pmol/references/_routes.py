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
class SampledRoute:
    """A sampled route: ``positions[i]`` (m) at ``t[i] = i dt`` (s), and its transform.

    A route sampled from waypoints (:meth:`Route.sample`) starts at its first
    waypoint; :meth:`transformed` scales it about its start point and moves it to a
    new one. The route keeps that transform, ``positions = start + diag(scale)
    (r - origin)`` for the nominal route ``r``, as a :class:`pmol.Flight` does.

    Attributes
    ----------
    positions : ndarray, shape (N, 3)
        Absolute positions, m.
    dt : float
        Sample period, s.
    start : ndarray, shape (3,)
        The route's start point ``positions[0]`` (m): deviations are taken about it.
    scale : ndarray, shape (3,)
        The scaling from the nominal route (ones for a route as sampled).
    origin : ndarray, shape (3,)
        The nominal route's start point (its first waypoint; ``start`` by default).
    """

    positions: NDArray[np.float64]
    dt: float
    start: NDArray[np.float64]
    scale: NDArray[np.float64] | None = None
    origin: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=float)
        if pos.ndim != 2 or pos.shape[1] != 3 or pos.shape[0] < 2:
            raise InputError("route.positions", "shape (N, 3) with N >= 2", pos.shape)
        dt = sample_period("route.dt", self.dt)
        start = np.asarray(self.start, dtype=float).reshape(3)
        scale = np.ones(3) if self.scale is None else np.asarray(self.scale, float).reshape(3)
        if np.any(scale == 0) or not np.all(np.isfinite(scale)):
            raise InputError("route.scale", "three finite non-zero numbers", scale.tolist())
        origin = start if self.origin is None else np.asarray(self.origin, float).reshape(3)
        for name, value in (("positions", pos), ("start", start), ("scale", scale),
                            ("origin", origin)):  # fmt: skip
            object.__setattr__(self, name, value)
        object.__setattr__(self, "dt", float(dt))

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
        return self.positions - self.start

    def transformed(self, scale: ArrayLike, start: ArrayLike) -> SampledRoute:
        """``start + diag(scale) (r - self.start)``: scaled about the start point, moved to
        a new one (the transform composes: the result's ``scale`` is ``self.scale * scale``)."""
        lam = np.asarray(scale, dtype=float).reshape(3)
        s0 = np.asarray(start, dtype=float).reshape(3)
        return SampledRoute(s0 + self.deviation() * lam, self.dt, s0, self.scale * lam, self.origin)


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

    def sample(self, dt: float) -> SampledRoute:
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
        return SampledRoute(out, float(dt), w[0].copy())
