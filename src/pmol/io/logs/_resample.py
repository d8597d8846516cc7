"""From the irregular streams of a log to a uniform grid, without inventing data.

Every reader (one module per log format in :mod:`pmol.io.logs`) reads its log into
:class:`Stream` objects (times in s, values already in ENU metres, one column per ENU
axis, each column named as the log names it) and resamples them here, in one step
(:func:`resample`: the grid, the setpoints and positions on it, and the drop reasons
of missing data, as a :class:`Grid`):

* setpoints are piecewise constant (:func:`hold`: the value at ``t`` is the last
  sample at or before ``t``, what a controller uses); a NaN sample is never
  held: the axis has no position setpoint until the next finite sample;
* positions are linearly interpolated (:func:`interpolate`) between the two
  valid samples around ``t``; across missing samples (an interval longer than
  1.5 median periods, at most ``max_gap``) that is counted as *interpolated*;
* an interval between two samples longer than ``max_gap`` is a *gap*: the grid
  samples inside it get no value (NaN) and the ``GAP`` reason, and so do grid
  samples outside a stream's span.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from pmol.errors import InputError
from pmol.io._segments import Drop
from pmol.validate import check_memory

#: Intervals longer than this many median periods are gaps when ``max_gap=None``.
GAP_FACTOR = 3.0
#: Intervals longer than this many median periods bridge missing samples.
MISSING_FACTOR = 1.5
#: Time tolerance (s) when comparing grid times with log timestamps (µs resolution).
TIME_EPS = 1e-7
#: Planned bytes per grid sample (the grid's arrays, the record and its file); grids
#: beyond the memory budget (:func:`pmol.validate.memory_budget`) are refused up front.
GRID_BYTES = 1024
#: |coordinate| above this (m) is not a local position: a corrupt value.
MAX_COORDINATE = 1e6


@dataclass(frozen=True)
class Stream:
    """Raw samples of one message/topic of a log.

    Attributes
    ----------
    name
        The topic or message, as the log names it (``"trajectory_setpoint"``, ``"NTUN"``).
    t
        (n,) s since the log's start, as logged (may be unsorted or bad).
    values
        (n, k) ENU metres, NaN where the log has no value.
    axes
        (k,) the ENU axis of each column (0 x east, 1 y north, 2 z up).
    fields
        (k,) how each column is computed from the log's fields, e.g.
        ``"position[1]"`` (ENU x = NED y) or ``"-position[2]"``, ``"DPosY/100"``.
    role
        ``"setpoint"`` or ``"position"``.
    """

    name: str
    t: np.ndarray
    values: np.ndarray
    axes: tuple[int, ...]
    fields: tuple[str, ...]
    role: str

    def field(self, axis: int) -> str:
        """``topic.field`` feeding ENU ``axis`` (``-topic.field`` when negated)."""
        f = self.fields[self.axes.index(axis)]
        return f"-{self.name}.{f[1:]}" if f.startswith("-") else f"{self.name}.{f}"


@dataclass(frozen=True)
class Gap:
    """An interval without data in one stream (s since log start)."""

    topic: str
    start: float
    end: float

    @property
    def length(self) -> float:
        """``end - start`` (s)."""
        return self.end - self.start

    def to_dict(self) -> dict:
        """JSON-able form."""
        return {"topic": self.topic, "start": self.start, "end": self.end, "length": self.length}


@dataclass(frozen=True)
class StreamStats:
    """What was found in one stream.

    Attributes
    ----------
    name, role
        As in :class:`Stream`.
    n_raw
        Samples in the log.
    n_dropped
        Samples dropped because their time is not finite, zero, or out of order
        (the longest increasing run of times is kept).
    n_missing
        Samples with at least one column NaN or invalid.
    n_used
        ``n_raw - n_dropped``: samples that enter the resampling.
    period
        Median interval between used samples (s).
    t_first, t_last
        Times of the first and last used samples (s since log start).
    missing_per_axis
        NaN/invalid samples per ENU axis (x, y, z; 0 for axes not in the stream).
    """

    name: str
    role: str
    n_raw: int
    n_dropped: int
    n_missing: int
    n_used: int
    period: float
    t_first: float
    t_last: float
    missing_per_axis: tuple[int, int, int] = (0, 0, 0)

    @property
    def rate(self) -> float:
        """``1 / period`` (Hz)."""
        return 1.0 / self.period if self.period > 0 else math.inf

    def to_dict(self) -> dict:
        """JSON-able form."""
        return {
            "name": self.name,
            "role": self.role,
            "n_raw": self.n_raw,
            "n_dropped": self.n_dropped,
            "n_missing": self.n_missing,
            "n_used": self.n_used,
            "period_s": self.period,
            "rate_hz": self.rate if math.isfinite(self.rate) else None,
            "t_first": self.t_first,
            "t_last": self.t_last,
            "missing_per_axis": list(self.missing_per_axis),
        }


@dataclass(frozen=True, eq=False)
class Resampled:
    """One stream on the grid; arrays (N, 3) over ENU axes (columns of absent axes: all gap)."""

    values: np.ndarray
    gap: np.ndarray
    missing: np.ndarray
    interpolated: np.ndarray
    gaps: tuple[Gap, ...]
    stats: StreamStats
    max_gap: float
    max_time_offset: float
    axes: tuple[int, ...] = (0, 1, 2)


def combine(parts: list[Resampled], n: int) -> tuple[dict, tuple[bool, bool, bool]]:
    """Merge streams that cover different ENU axes: arrays (N, 3) and which axes are covered."""
    out = _empty(n)
    covered = [False, False, False]
    for r in parts:
        for a in r.axes:
            for k in out:
                out[k][:, a] = getattr(r, k)[:, a]
            covered[a] = True
    return out, tuple(covered)


def clean_times(t: np.ndarray) -> np.ndarray:
    """Mask of the samples kept: finite, positive times, strictly increasing.

    When times go backwards (a corrupt or reset timestamp), the longest strictly
    increasing subsequence is kept, so one bad time costs one sample, not the rest
    of the log.
    """
    t = np.asarray(t, dtype=np.float64)
    ok = np.isfinite(t)
    # a time logged twice in a row: keep the first sample
    ok[1:] &= ~(t[1:] == t[:-1])
    idx = np.flatnonzero(ok)
    tv = t[idx]
    if tv.size < 2 or np.all(np.diff(tv) > 0):
        return ok
    # longest strictly increasing subsequence (patience sorting), O(n log n)
    tails: list[float] = []
    tails_i: list[int] = []
    prev = np.full(tv.size, -1, dtype=np.int64)
    for i, v in enumerate(tv.tolist()):
        k = bisect.bisect_left(tails, v)
        if k == len(tails):
            tails.append(v)
            tails_i.append(i)
        else:
            tails[k] = v
            tails_i[k] = i
        prev[i] = tails_i[k - 1] if k > 0 else -1
    keep = np.zeros(t.size, dtype=bool)
    i = tails_i[-1]
    while i >= 0:
        keep[idx[i]] = True
        i = int(prev[i])
    return keep


def default_dt(t: np.ndarray) -> float:
    """A grid period from sample times: the mean of the regular intervals
    (0.5 to 1.5 x the median), rounded to 3 significant digits."""
    d = np.diff(t)
    period = float(np.median(d))
    regular = d[(d >= 0.5 * period) & (d <= 1.5 * period)]
    mean = float(regular.mean()) if regular.size else period
    digits = 2 - int(math.floor(math.log10(mean)))
    return round(mean, digits)


def _prepare(s: Stream, source: str) -> tuple[np.ndarray, np.ndarray, StreamStats]:
    keep = clean_times(s.t)
    t, v = np.asarray(s.t, dtype=np.float64)[keep], np.asarray(s.values, dtype=np.float64)[keep]
    v = np.where(np.abs(v) <= MAX_COORDINATE, v, np.nan)  # inf and corrupt values: missing
    if t.size < 2:
        fields = ", ".join(s.field(a) for a in s.axes)
        raise InputError(f"{source}: {fields}", "at least 2 samples with valid times", int(t.size))
    missing = ~np.isfinite(v)
    per_axis = [0, 0, 0]
    for c, a in enumerate(s.axes):
        per_axis[a] = int(missing[:, c].sum())
    stats = StreamStats(
        name=s.name,
        role=s.role,
        n_raw=int(np.asarray(s.t).size),
        n_dropped=int((~keep).sum()),
        n_missing=int(missing.any(axis=1).sum()),
        n_used=int(t.size),
        period=float(np.median(np.diff(t))),
        t_first=float(t[0]),
        t_last=float(t[-1]),
        missing_per_axis=tuple(per_axis),
    )
    return t, v, stats


def make_grid(
    setpoints: list[tuple[np.ndarray, StreamStats]],
    positions: list[tuple[np.ndarray, StreamStats]],
    dt: float,
    source: str,
) -> np.ndarray:
    """Uniform times over the span where some setpoint and some position stream overlap.

    The grid starts on the first position sample of that span (if within one
    ``dt`` of its start), so grid times sit on measurements where the rates match.
    """
    lo = max(min(st.t_first for _, st in setpoints), min(st.t_first for _, st in positions))
    hi = min(max(st.t_last for _, st in setpoints), max(st.t_last for _, st in positions))
    if not hi > lo:
        spans = "; ".join(
            f"{st.name} {st.t_first:.3f}..{st.t_last:.3f} s" for _, st in setpoints + positions
        )
        raise InputError(
            f"{source}: time span", "setpoints and positions overlapping in time", spans
        )
    n_est = (hi - lo) / dt + 1
    check_memory(
        "dt",
        n_est * GRID_BYTES,
        dt,
        what=f"{n_est:.3g} samples over the {hi - lo:.6g} s of {source}",
    )
    t_first = lo
    t_pos = min(positions, key=lambda p: p[1].t_first)[0]
    k0 = int(np.searchsorted(t_pos, lo - TIME_EPS, side="left"))
    if k0 < t_pos.size and t_pos[k0] - lo < dt and t_pos[k0] <= hi:
        t_first = max(lo, float(t_pos[k0]))
    n = int(math.floor((hi - t_first) / dt + 1e-9)) + 1
    if n < 2 and dt > hi - lo:
        raise InputError("dt", f"a period shorter than the {hi - lo:.3f} s of {source}", dt)
    if n < 2:
        raise InputError(
            f"{source}: data", f"at least 2 samples at dt = {dt:.6g} s", f"{hi - lo:.3f} s"
        )
    return t_first + dt * np.arange(n)


def _intervals(t: np.ndarray, grid: np.ndarray, max_gap: float, period: float):
    """Per grid time: index i of the last sample at or before it, whether it sits on
    sample i, and whether it is in a gap (an interval > max_gap, or outside the span)."""
    i = np.searchsorted(t, grid + TIME_EPS, side="right") - 1
    before = i < 0
    ic = np.clip(i, 0, t.size - 1)
    exact = ~before & (np.abs(grid - t[ic]) <= TIME_EPS)
    nxt = np.clip(ic + 1, 0, t.size - 1)
    after = ~before & (ic == t.size - 1)
    interval = np.where(after, np.inf, t[nxt] - t[ic])
    return ic, exact, before, after, interval


def _gap_list(t: np.ndarray, name: str, max_gap: float, lo: float, hi: float) -> list[Gap]:
    d = np.diff(t)
    return [
        Gap(name, float(t[k]), float(t[k + 1]))
        for k in np.flatnonzero(d > max_gap)
        if t[k + 1] > lo and t[k] < hi
    ]


def hold(
    s: Stream, grid: np.ndarray, max_gap: float | None, source: str, prepared=None
) -> Resampled:
    """Zero-order hold of a setpoint stream on ``grid`` (NaN samples are not held)."""
    t, v, stats = prepared if prepared is not None else _prepare(s, source)
    limit = float(max_gap) if max_gap is not None else GAP_FACTOR * stats.period
    ic, exact, before, after, interval = _intervals(t, grid, limit, stats.period)
    # after the last sample, the value holds for one period (it was current then)
    stale_end = after & (grid - t[ic] > stats.period + TIME_EPS)
    gap_rows = before | stale_end | (~exact & ~after & (interval > limit))
    out = _empty(grid.size)
    for c, a in enumerate(s.axes):
        val = v[ic, c]
        out["gap"][:, a] = gap_rows
        out["missing"][:, a] = ~gap_rows & ~np.isfinite(val)
        out["values"][:, a] = np.where(gap_rows, np.nan, val)
        out["interpolated"][:, a] = False
    gaps = _gap_list(t, s.name, limit, float(grid[0]), float(grid[-1]))
    return Resampled(
        **out, gaps=tuple(gaps), stats=stats, max_gap=limit, max_time_offset=0.0, axes=s.axes
    )


def interpolate(
    s: Stream, grid: np.ndarray, max_gap: float | None, source: str, prepared=None
) -> Resampled:
    """Linear interpolation of a position stream on ``grid``, per axis, never across gaps.

    A grid time in an interval of the raw stream longer than ``max_gap`` is a gap;
    one where the raw stream has samples but the axis's valid samples around it
    are further apart than ``max_gap`` is *missing* (invalid estimate).
    """
    t, v, stats = prepared if prepared is not None else _prepare(s, source)
    limit = float(max_gap) if max_gap is not None else GAP_FACTOR * stats.period
    ic, exact, before, after, interval = _intervals(t, grid, limit, stats.period)
    gap_rows = (before | after | (interval > limit)) & ~exact
    out = _empty(grid.size)
    offsets = []
    for c, a in enumerate(s.axes):
        ok = np.isfinite(v[:, c])
        tv, vv = t[ok], v[ok, c]
        out["gap"][:, a] = gap_rows
        if tv.size == 0:
            out["missing"][:, a] = ~gap_rows
            continue
        j, ex, bf, af, iv = _intervals(tv, grid, limit, stats.period)
        bad = ((bf | af | (iv > limit)) & ~ex) & ~gap_rows
        use = ~gap_rows & ~bad
        val = np.interp(grid, tv, vv)
        out["values"][:, a] = np.where(use, val, np.nan)
        out["missing"][:, a] = bad
        out["interpolated"][:, a] = use & ~ex & (iv > MISSING_FACTOR * stats.period)
        if use.any():
            j2 = np.clip(j + 1, 0, tv.size - 1)
            near = np.minimum(np.abs(grid - tv[j]), np.abs(tv[j2] - grid))
            offsets.append(float(near[use].max()))
    gaps = _gap_list(t, s.name, limit, float(grid[0]), float(grid[-1]))
    return Resampled(
        **out,
        gaps=tuple(gaps),
        stats=stats,
        max_gap=limit,
        max_time_offset=max(offsets, default=0.0),
        axes=s.axes,
    )


def _empty(n: int) -> dict:
    return {
        "values": np.full((n, 3), np.nan),
        "gap": np.ones((n, 3), dtype=bool),
        "missing": np.zeros((n, 3), dtype=bool),
        "interpolated": np.zeros((n, 3), dtype=bool),
    }


def state_at(t: np.ndarray, values: np.ndarray, grid: np.ndarray, initial) -> np.ndarray:
    """Zero-order hold of a state (mode, armed flag, ...) logged at times ``t``.

    Samples with bad times are dropped (as in :func:`clean_times`); grid times
    before the first sample get ``initial``.
    """
    t = np.asarray(t, dtype=np.float64)
    values = np.asarray(values)
    keep = clean_times(t)
    t, values = t[keep], values[keep]
    i = np.searchsorted(t, grid + TIME_EPS, side="right") - 1
    out = np.where(
        i >= 0, values[np.clip(i, 0, max(t.size - 1, 0))] if t.size else initial, initial
    )
    return out


def prepare(s: Stream, source: str) -> tuple[np.ndarray, np.ndarray, StreamStats]:
    """Clean a stream's times and values: ``(t, values, stats)`` (public form of the step
    :func:`hold` and :func:`interpolate` start with)."""
    return _prepare(s, source)


@dataclass(frozen=True, eq=False)
class Grid:
    """A log's setpoint and position streams on one uniform grid (:func:`resample`).

    Attributes
    ----------
    t, dt, dt_source
        The grid times (s), its period (s) and where the period came from.
    setpoint, pos
        (N, 3) ENU m; NaN where a sample has no value.
    drop
        (N, 3) :class:`~pmol.io.Drop` masks of the missing data (``GAP``,
        ``NO_SETPOINT``, ``POSITION_INVALID``); readers add their own reasons in place.
    streams, gaps
        Stats of every stream resampled (setpoints first) and every gap, by time.
    n_interpolated, max_time_offset
        Position samples bridged across missing raw samples; the largest distance (s)
        from a grid time to the nearest raw position sample.
    """

    t: np.ndarray
    dt: float
    dt_source: str
    setpoint: np.ndarray
    pos: np.ndarray
    drop: np.ndarray
    streams: tuple[StreamStats, ...]
    gaps: tuple[Gap, ...]
    n_interpolated: int
    max_time_offset: float


def resample(
    setpoints: list[Stream],
    positions: list[Stream],
    dt: float | None,
    max_gap: float | None,
    source: str,
    rate_of: str | None = None,
) -> Grid:
    """Setpoints held and positions interpolated on one grid, with the drops they imply.

    Parameters
    ----------
    setpoints, positions
        The streams (each covers some ENU axes; an axis no setpoint stream covers has
        no target in the log and is dropped on every sample).
    dt
        Grid period (s), or ``None``: the rate of the position stream with the most
        samples (:func:`default_dt`).
    max_gap
        Longest bridged interval (s); ``None``: :data:`GAP_FACTOR` median periods.
    source
        The log's name, for messages.
    rate_of
        How the report names the default period's origin (default: "<stream> rate").
    """
    preps_sp = [prepare(s, source) for s in setpoints]
    preps_po = [prepare(s, source) for s in positions]
    main = max(range(len(positions)), key=lambda i: preps_po[i][2].n_used)
    if dt is not None:
        dt_source = "argument"
    else:
        dt_source = rate_of or f"{positions[main].name} rate"
        dt = default_dt(preps_po[main][0])
    dt = float(dt)
    t = make_grid([(p[0], p[2]) for p in preps_sp], [(p[0], p[2]) for p in preps_po], dt, source)
    sp_parts = [hold(s, t, max_gap, source, p) for s, p in zip(setpoints, preps_sp, strict=True)]
    po_parts = [
        interpolate(s, t, max_gap, source, p) for s, p in zip(positions, preps_po, strict=True)
    ]
    sp, covered = combine(sp_parts, t.size)
    po, _ = combine(po_parts, t.size)
    drop = np.zeros((t.size, 3), dtype=np.int64)
    drop |= np.where(sp["gap"] | po["gap"], int(Drop.GAP), 0)
    drop |= np.where(sp["missing"], int(Drop.NO_SETPOINT), 0)
    drop |= np.where(po["missing"], int(Drop.POSITION_INVALID), 0)
    for a in range(3):
        if not covered[a]:  # the log has no target for this axis: not a gap
            drop[:, a] = int(Drop.NO_SETPOINT) | int(Drop.POSITION_INVALID)
    parts = sp_parts + po_parts
    return Grid(
        t=t,
        dt=dt,
        dt_source=dt_source,
        setpoint=sp["values"],
        pos=po["values"],
        drop=drop,
        streams=tuple(p.stats for p in parts),
        gaps=tuple(sorted((g for p in parts for g in p.gaps), key=lambda g: (g.start, g.end))),
        n_interpolated=int(po["interpolated"].any(axis=1).sum()),
        max_time_offset=max(p.max_time_offset for p in po_parts),
    )
