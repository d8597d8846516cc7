"""Route alignment: where the route the vehicle flies next lies in a flight it flew before.

Given a source flight's route ``q`` (``(N, 3)`` m, NaN where the source did not fly it) and
the next route ``r`` (``(M, 3)`` m), both on one grid of period ``dt``, :func:`align_route`
finds every placement of ``r`` in ``q``:

* the **offset** of each placement (s, to a fraction of a sample: the minimum of the mean
  squared distance between the two routes over their overlap, refined by a parabola
  through the three samples around it),
* the part of the route it **covers** (route samples whose source time lies inside the
  source's flown samples),
* its **residual**: the RMS distance between the two routes over the overlap, relative to
  the RMS motion of the route there (0: the same route; the match is kept up to
  :data:`MATCH_TOLERANCE`).

A route shorter than the source (one lap of a flight of five) matches several times: each
placement is a **lap**, ordered by time. A route longer than the source, offset, or flown
from another start point in time matches once, with partial coverage. Nothing of this is
an error; a route that matches nowhere is (:class:`~pmol.errors.InputError` naming
``route``, with the best residual found).

Real flights of one route drift in time against each other (measured on repeated
Crazyflie flights: 10 to 18 samples at 100 Hz over 30 s). With ``warp=True`` each
placement also gets a slowly varying correction: the best offset in windows of
:data:`WARP_WINDOW` s every :data:`WARP_HOP` s (within :data:`WARP_RANGE` s of the
placement's offset, only where the route moves), interpolated between windows; it is kept
where it lowers the residual.

Samples of a source are read at a placement's fractional indices by linear interpolation
(:meth:`Placement.take`), NaN outside.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import fftconvolve

from pmol.errors import InputError

__all__ = [
    "Placement",
    "Alignment",
    "align_route",
    "MATCH_TOLERANCE",
    "MIN_OVERLAP",
    "WARP_WINDOW",
    "WARP_HOP",
    "WARP_RANGE",
]

#: A placement is kept while its relative residual is at most this.
MATCH_TOLERANCE = 0.25
#: A placement overlaps the route over at least this fraction of the shorter of the two.
MIN_OVERLAP = 0.5
#: Window (s), hop (s) and search range (s) of the time warp.
WARP_WINDOW = 4.0
WARP_HOP = 1.0
WARP_RANGE = 0.3
#: Below this RMS motion (m) within a window, the route carries no timing information.
_STILL = 1e-3


@dataclass(frozen=True)
class Placement:
    """One placement of the route in the source (a lap).

    Attributes
    ----------
    offset
        Source time minus route time at the placement (s): route sample ``k`` lies at
        source sample ``k + offset / dt`` (before the warp).
    index
        ``(M,)`` fractional source index of every route sample (NaN where not covered).
    covered
        ``(start, stop)``: the route samples covered (stop exclusive).
    residual
        RMS distance of the routes over the overlap, relative to the route's RMS motion.
    warped
        Whether the time warp was kept.
    """

    offset: float
    index: NDArray[np.float64]
    covered: tuple[int, int]
    residual: float
    warped: bool

    @property
    def n_covered(self) -> int:
        """Number of route samples covered."""
        return int(np.count_nonzero(np.isfinite(self.index)))

    def take(self, x: ArrayLike) -> NDArray[np.float64]:
        """``x`` (``(N, c)`` on the source grid) read at this placement: ``(M, c)``, NaN outside."""
        x = np.asarray(x, dtype=float)
        if x.ndim == 1:
            return self.take(x[:, None])[:, 0]
        out = np.full((self.index.size, x.shape[1]), np.nan)
        ok = np.isfinite(self.index)
        if not ok.any():
            return out
        k = self.index[ok]
        i0 = np.clip(np.floor(k + 1e-9).astype(int), 0, x.shape[0] - 1)
        i1 = np.clip(i0 + 1, 0, x.shape[0] - 1)
        f = (k - i0)[:, None]
        out[ok] = (1.0 - f) * x[i0] + f * x[i1]
        return out

    def to_dict(self, dt: float) -> dict:
        """What a shift file's header keeps of this placement."""
        a, b = self.covered
        return {
            "offset_s": round(self.offset, 6),
            "covered_s": [round(a * dt, 6), round(b * dt, 6)],
            "covered_samples": self.n_covered,
            "residual": round(self.residual, 6),
            "warped": self.warped,
        }


@dataclass(frozen=True)
class Alignment:
    """Every placement of the route in one source flight (:func:`align_route`)."""

    dt: float
    placements: tuple[Placement, ...]
    source: str  # "found" or "given"

    @property
    def best(self) -> Placement:
        """The placement with the largest coverage (then the smallest residual)."""
        return max(self.placements, key=lambda p: (p.n_covered, -p.residual))

    @property
    def laps(self) -> int:
        """Number of placements."""
        return len(self.placements)

    def to_dict(self) -> dict:
        """The alignment as the shift file's header keeps it."""
        return {
            "source": self.source,
            "laps": self.laps,
            "placements": [p.to_dict(self.dt) for p in self.placements],
        }


def _match_costs(q: NDArray, r: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Mean squared distance of ``r`` placed at every integer lag in ``q``, and the overlap.

    Lag ``k`` puts route sample ``i`` at source sample ``i + k``, for ``k`` from
    ``-(M - 1)`` to ``N - 1``. NaN rows of ``q`` are left out of the overlap.
    """
    n, m = q.shape[0], r.shape[0]
    mq = np.all(np.isfinite(q), axis=1).astype(float)
    qz = np.where(mq[:, None] > 0, q, 0.0)
    rr = r[::-1]  # correlation by convolution with the reversed route
    ones = np.ones(m)
    count = fftconvolve(mq, ones)  # sum over i of mq[i + k]
    sqq = fftconvolve(np.sum(qz**2, axis=1), ones)
    sqr = sum(fftconvolve(qz[:, c], rr[:, c]) for c in range(q.shape[1]))
    srr = fftconvolve(mq, np.sum(r**2, axis=1)[::-1])
    # the full convolution's index j = k + (m - 1)
    cost = (sqq - 2.0 * sqr + srr) / np.maximum(count, 1.0)
    # the route's own motion over the same overlap (for a dimensionless residual)
    sr = np.stack([fftconvolve(mq, r[::-1, c]) for c in range(r.shape[1])], axis=1)
    motion = srr / np.maximum(count, 1.0) - np.sum((sr / np.maximum(count, 1.0)[:, None]) ** 2, 1)
    lags = np.arange(-(m - 1), n)
    return lags, np.maximum(cost, 0.0), np.maximum(motion, 0.0), np.round(count).astype(int)


def _refine(cost: NDArray, j: int) -> float:
    """Sub-sample position of the minimum at ``j`` (a parabola through three samples)."""
    if 0 < j < cost.size - 1:
        den = cost[j - 1] - 2.0 * cost[j] + cost[j + 1]
        if den > 0:
            return float(np.clip(0.5 * (cost[j - 1] - cost[j + 1]) / den, -0.5, 0.5))
    return 0.0


def _covered(idx: NDArray, n_src: int, valid: NDArray) -> NDArray:
    """Fractional source indices ``idx`` whose neighbours are valid samples (an index on a
    sample needs only that one); NaN elsewhere."""
    inside = (idx >= -1e-3) & (idx <= n_src - 1 + 1e-3)  # a thousandth of a sample out: in
    idx = np.clip(idx, 0.0, n_src - 1.0)
    k0 = np.clip(np.floor(idx + 1e-9).astype(int), 0, n_src - 1)
    frac = idx - k0
    k1 = np.clip(k0 + (frac > 1e-9), 0, n_src - 1)
    ok = np.zeros(idx.size, dtype=bool)
    ok[inside] = valid[k0[inside]] & valid[k1[inside]]
    return np.where(ok, idx, np.nan)


def _placement_index(lag: float, m: int, n_src: int, valid: NDArray) -> NDArray:
    return _covered(np.arange(m) + lag, n_src, valid)


def _residual(q: NDArray, r: NDArray, index: NDArray) -> float:
    ok = np.isfinite(index)
    if np.count_nonzero(ok) < 2:
        return np.inf
    p = Placement(0.0, index, (0, 0), 0.0, False).take(q)[ok]
    d = np.sqrt(np.mean(np.sum((p - r[ok]) ** 2, axis=1)))
    motion = np.sqrt(np.mean(np.sum((r[ok] - r[ok].mean(axis=0)) ** 2, axis=1)))
    return float(d / max(motion, _STILL))


def _warp(q: NDArray, r: NDArray, lag: float, dt: float, valid: NDArray) -> NDArray:
    """Fractional source index per route sample, with a slowly varying local offset."""
    m, n = r.shape[0], q.shape[0]
    win = max(int(round(WARP_WINDOW / dt)), 8)
    hop = max(int(round(WARP_HOP / dt)), 1)
    most = max(int(round(WARP_RANGE / dt)), 1)
    centres, lags = [], []
    base = int(round(lag))
    for a in range(0, max(m - win, 0) + 1, hop):
        b = min(m, a + win)
        seg = r[a:b]
        if np.sqrt(np.mean(np.sum((seg - seg.mean(axis=0)) ** 2, axis=1))) < _STILL:
            continue
        best = None
        for k in range(base - most, base + most + 1):
            i = np.arange(a, b) + k
            if i[0] < 0 or i[-1] >= n or not valid[i].all():
                best = None if best is None else best
                continue
            c = float(np.mean(np.sum((q[i] - seg) ** 2, axis=1)))
            if best is None or c < best[0]:
                best = (c, k)
        if best is None:
            continue
        # sub-sample refinement
        k = best[1]
        cs = []
        for kk in (k - 1, k, k + 1):
            i = np.arange(a, b) + kk
            if i[0] < 0 or i[-1] >= n or not valid[i].all():
                cs = []
                break
            cs.append(float(np.mean(np.sum((q[i] - seg) ** 2, axis=1))))
        frac = _refine(np.array(cs), 1) if len(cs) == 3 else 0.0
        centres.append(0.5 * (a + b - 1))
        lags.append(k + frac)
    if len(centres) < 2:
        return _placement_index(lag, m, n, valid)
    local = np.interp(np.arange(m), centres, lags)
    return _covered(np.arange(m) + local, n, valid)


def align_route(
    source_route: ArrayLike,
    route: ArrayLike,
    dt: float,
    *,
    offset: float | None = None,
    warp: bool = True,
    tolerance: float = MATCH_TOLERANCE,
    where: str = "route",
) -> Alignment:
    """Every placement of ``route`` in ``source_route`` (see the module doc).

    Parameters
    ----------
    source_route
        ``(N, 3)`` the route the source flew (m); NaN rows where it did not fly.
    route
        ``(M, 3)`` the route to fly next (m), on the same grid (period ``dt``).
    dt
        Sample period (s) of both.
    offset
        Given offset (s, source time minus route time): one placement there, no search
        (``--offset``).
    warp
        Refine each placement with a slowly varying local offset where that lowers the
        residual.
    tolerance
        Largest relative residual of a kept placement.
    where
        The route's name in error messages.

    Returns
    -------
    Alignment

    Raises
    ------
    InputError
        If the route matches nowhere (naming ``where``, with the best residual found).
    """
    q = np.asarray(source_route, dtype=float)
    r = np.asarray(route, dtype=float)
    if q.ndim != 2 or r.ndim != 2 or q.shape[1] != r.shape[1] or q.shape[0] < 2 or r.shape[0] < 2:
        raise InputError(where, "(M, 3) and (N, 3) routes with M, N >= 2", f"{r.shape}, {q.shape}")
    if not np.all(np.isfinite(r)):
        raise InputError(where, "finite route positions", "NaN or inf")
    valid = np.all(np.isfinite(q), axis=1)
    n, m = q.shape[0], r.shape[0]
    if offset is not None:
        lag = float(offset) / dt
        index = _placement_index(lag, m, n, valid)
        if np.count_nonzero(np.isfinite(index)) < 2:
            raise InputError(
                "--offset", f"an offset that overlaps the source ({n * dt:.2f} s)", f"{offset} s"
            )
        res = _residual(q, r, index)
        return Alignment(dt, (_finish(q, r, lag, index, res, warp, dt, valid),), "given")
    lags, cost, motion, count = _match_costs(q, r)
    need = max(2, int(np.ceil(MIN_OVERLAP * min(m, int(valid.sum())))))
    rel = np.sqrt(cost / np.maximum(motion, _STILL**2))
    rel = np.where(count >= need, rel, np.inf)
    # local minima below the tolerance, at least one route length apart unless the route
    # repeats itself (laps): separation by the route's own self-similarity
    cand = [
        j
        for j in range(rel.size)
        if np.isfinite(rel[j])
        and rel[j] <= tolerance
        and (j == 0 or rel[j] <= rel[j - 1])
        and (j == rel.size - 1 or rel[j] < rel[j + 1])
    ]
    if not cand:
        best = float(np.min(rel)) if np.isfinite(rel).any() else float("inf")
        raise InputError(
            where,
            f"a route that lies in the source flight (relative residual <= {tolerance:g}, "
            f"overlap >= {MIN_OVERLAP:.0%} of the shorter)",
            f"best residual {best:.3g}",
        )
    sep = max(int(0.5 * _self_period(r, dt) / dt), 1)
    chosen: list[int] = []
    for j in sorted(cand, key=lambda j: (rel[j], -count[j])):
        if all(abs(j - c) >= sep for c in chosen):
            chosen.append(j)
    # a placement that covers much less than the best one is an edge effect, not a lap
    most = max(count[j] for j in chosen)
    chosen = [j for j in chosen if count[j] >= 0.5 * most]
    places = []
    for j in sorted(chosen):
        lag = lags[j] + _refine(np.where(np.isfinite(rel), rel, 1e30), j)
        index = _placement_index(lag, m, n, valid)
        places.append(_finish(q, r, lag, index, _residual(q, r, index), warp, dt, valid))
    return Alignment(dt, tuple(places), "found")


def _finish(q, r, lag, index, residual, warp, dt, valid) -> Placement:
    warped = False
    if warp:
        widx = _warp(q, r, lag, dt, valid)
        wres = _residual(q, r, widx)
        if wres < 0.9 * residual and np.count_nonzero(np.isfinite(widx)) >= 0.9 * np.count_nonzero(
            np.isfinite(index)
        ):
            index, residual, warped = widx, wres, True
    ok = np.flatnonzero(np.isfinite(index))
    covered = (int(ok[0]), int(ok[-1]) + 1) if ok.size else (0, 0)
    return Placement(float(lag * dt), index, covered, float(residual), warped)


def _self_period(r: NDArray, dt: float) -> float:
    """The route's own repeat period (s), or its duration if it does not repeat itself."""
    m = r.shape[0]
    x = r - r.mean(axis=0)
    total = float(np.mean(np.sum(x**2, axis=1)))
    if total <= _STILL**2 or m < 8:
        return m * dt
    lo = max(int(1.0 / dt), 2)
    best = None
    for k in range(lo, m // 2):
        d = float(np.mean(np.sum((x[k:] - x[:-k]) ** 2, axis=1)))
        if d < 0.05 * total and (best is None or d < best[1]):
            best = (k, d)
        elif best is not None and d > 0.2 * total:
            break
    return (best[0] if best else m) * dt


def place_shift(
    flight_setpoint: ArrayLike,
    setpoint: ArrayLike,
    shift: ArrayLike,
    dt: float,
    *,
    offset: float | None = None,
    where: str = "applied",
) -> NDArray[np.float64]:
    """The shift a flight flew, on its own grid, from the shift file it flew.

    The file's setpoint (``route + shift``) is placed in the flight's setpoint as a route
    is (:func:`align_route`, one placement, no warp) and its shift is read at every
    flight sample the placement covers (zero elsewhere).

    Parameters
    ----------
    flight_setpoint
        ``(N, 3)`` the setpoint the flight recorded (m; NaN where none).
    setpoint, shift
        ``(M, 3)`` the shift file's setpoint and shift (m), period ``dt``.
    dt
        Sample period (s) of both.
    offset
        Given offset (s, flight time minus file time), else found.
    where
        The file's name in error messages.

    Returns
    -------
    ``(N, 3)`` the shift flown (m).
    """
    q = np.asarray(flight_setpoint, dtype=float)
    s = np.asarray(shift, dtype=float)
    place = align_route(q, setpoint, dt, offset=offset, warp=False, where=where).best
    out = np.zeros((q.shape[0], 3))
    if place.n_covered < 2:
        return out
    # no warp: the file's sample k lies at flight sample k + offset / dt, to half a sample
    # beyond its ends (a fractional offset leaves the end samples inside)
    k = place.offset / dt + np.arange(s.shape[0])
    n = np.arange(q.shape[0])
    inside = (n >= k[0] - 0.5) & (n <= k[-1] + 0.5) & np.all(np.isfinite(q), axis=1)
    for i in range(3):
        out[inside, i] = np.interp(n[inside], k, s[:, i])
    return out
