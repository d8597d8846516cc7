"""The flying window: where in a log the vehicle flies its route.

:func:`flying_window` takes a flight on a uniform grid (times, position setpoints and
positions, ENU m; NaN where a value is missing) and finds, from the data alone:

1. **The ground level**: the median height of the vehicle at rest before take-off (its
   position still within :data:`REST_SPREAD` for at least :data:`REST_MIN` s from the
   start of the log, while the setpoint is absent or below it: a vehicle on the ground
   does not follow a setpoint below it; and no higher than the lowest the vehicle ever
   is, plus half :data:`MIN_HEIGHT`: not a hover); else at rest after landing; else
   unknown (a log that starts and ends in the air: no ground cut).
2. **Where it flies**: the longest run of samples whose setpoint is above the ground
   level by more than :data:`MIN_HEIGHT` (with an unknown ground, the run of finite
   setpoints).
3. **The take-off step**: the largest jump of the setpoint in the run's first third
   (a change over :data:`JUMP_SPAN` s larger than :data:`JUMP_FACTOR` times the run's
   99th percentile and at least :data:`JUMP_MIN`; a take-off ramp is not a jump).
   Everything before it (take-off, hover) is cut, and so is its transient: the window
   starts when the error ``pos - setpoint`` of every axis that jumped has stayed within
   its band for :data:`SETTLE_HOLD` s. An axis's band is its tracking error: the 95th
   percentile of ``|pos - setpoint|`` over the middle half of the run (at least
   :data:`BAND_FLOOR`). Without a jump, the transient of the take-off itself is cut the
   same way, on every axis. Bound: at most :data:`MAX_SETTLE` s after the step (then
   a warning: it did not settle).
4. **The landing**: the largest jump in the run's last third ends the window (the
   samples from it on are the approach to the landing); then samples at the end whose
   error leaves the band of any axis (a descent the vehicle lags, a crash, an estimator
   that diverges) are cut back to the last :data:`SETTLE_HOLD` s within the bands. A
   cut of more than :data:`MAX_SETTLE` s there is a warning: the flight did not end in
   a landing.

The result, :class:`FlyingWindow`, says what it cut (:class:`Cut`: times and reasons)
and what it measured; :meth:`FlyingWindow.to_dict` is what an import report keeps.
Every threshold is a module constant, stated in the report.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError

__all__ = [
    "FlyingWindow",
    "Cut",
    "flying_window",
    "window_between",
    "MIN_HEIGHT",
    "LEAD_IN",
    "REST_SPREAD",
    "REST_MIN",
    "JUMP_SPAN",
    "JUMP_FACTOR",
    "JUMP_MIN",
    "SETTLE_HOLD",
    "MAX_SETTLE",
    "SETTLE_FRACTION",
    "CLIMB_RATE",
    "BAND_FLOOR",
    "BAND_QUANTILE",
]

#: A setpoint this far above the ground level (m) is a flying setpoint.
MIN_HEIGHT = 0.1
#: Rest on the ground kept before the take-off (s): the flight starts at rest.
LEAD_IN = 0.5
#: The position of a vehicle at rest stays within this (m, every axis).
REST_SPREAD = 0.03
#: Shortest rest (s) that gives a ground level.
REST_MIN = 0.3
#: A setpoint jump is a change over this span (s).
JUMP_SPAN = 0.05
#: ... larger than this many times the run's 99th percentile of such changes ...
JUMP_FACTOR = 4.0
#: ... and at least this (m).
JUMP_MIN = 0.1
#: Settled: the error stays within its band for this long (s).
SETTLE_HOLD = 0.5
#: Settled also within this fraction of the step (the climb's height, the jump's size).
SETTLE_FRACTION = 0.2
#: The climb has ended when the setpoint rises slower than this (m/s).
CLIMB_RATE = 0.1
#: Longest transient cut after a step (s); longer is a warning.
MAX_SETTLE = 5.0
#: Smallest band of an axis (m).
BAND_FLOOR = 0.02
#: The band is this quantile of |pos - setpoint| over the middle half of the run.
BAND_QUANTILE = 0.95
_AXES = "xyz"


@dataclass(frozen=True)
class Cut:
    """Samples ``start:stop`` (``t_start`` to ``t_end`` s) left out, and why."""

    start: int
    stop: int
    t_start: float
    t_end: float
    reason: str

    def to_dict(self) -> dict:
        """JSON-able form."""
        return {"t_start": self.t_start, "t_end": self.t_end, "reason": self.reason}


@dataclass(frozen=True)
class FlyingWindow:
    """Where the vehicle flies: samples ``start:stop`` of the grid.

    Attributes
    ----------
    start, stop
        The window (indices, ``stop`` exclusive).
    t_start, t_end
        Its first and last times (s).
    ground
        The ground level (m, z), or None when the log has no rest on the ground.
    cuts
        What was left out, in time order.
    band
        Per axis (x, y, z): the tracking-error band (m) used to judge settling.
    takeoff_step, landing_step
        Time (s) of the setpoint's take-off and landing jumps, or None.
    jumped
        The axes that jumped at take-off (``"x"``, ``"xz"``, ...; ``""`` without a jump).
    source
        ``"found"`` (from the data), ``"given"`` (an override) or ``"none"`` (all kept).
    warnings
        What looks wrong (a step that did not settle, an end that is not a landing).
    """

    start: int
    stop: int
    t_start: float
    t_end: float
    ground: float | None
    cuts: tuple[Cut, ...]
    band: tuple[float, float, float]
    takeoff_step: float | None = None
    landing_step: float | None = None
    jumped: str = ""
    source: str = "found"
    warnings: tuple[str, ...] = ()
    n_samples: int = 0
    settings: dict = field(default_factory=dict)

    @property
    def slice(self) -> slice:
        """``slice(start, stop)``."""
        return slice(self.start, self.stop)

    @property
    def flight(self) -> slice:
        """The flight: from :data:`LEAD_IN` s of rest before the take-off to the landing
        (the ground cut on both sides, nothing else), or to the window's end where it cut a
        crash or an end the vehicle did not track (a warning). A record keeps this: the
        take-off and the landing are flown, repeat, and identify the vertical loop; the
        window says where the route is tracked."""
        dt = self._dt
        start, stop = 0, self.n_samples
        for c in self.cuts:
            if c.start == 0 and "ground" in c.reason:
                start = max(0, c.stop - int(round(LEAD_IN / dt)))
            elif c.stop == self.n_samples and "ground" in c.reason:
                stop = c.start
        # what the window cut at its end, before the ground: a landing's descent (kept) or,
        # longer than MAX_SETTLE, a crash or an end the vehicle did not track (cut)
        if (stop - self.stop) * dt > MAX_SETTLE:
            stop = self.stop
        if self.source != "found":
            start, stop = self.start, self.stop
        return slice(min(start, self.start), max(stop, self.stop))

    @property
    def _dt(self) -> float:
        return (self.t_end - self.t_start) / max(self.stop - self.start - 1, 1)

    @property
    def duration(self) -> float:
        """``t_end - t_start`` (s)."""
        return self.t_end - self.t_start

    def summary(self) -> str:
        """One line: the window and what was cut."""
        if self.source == "none":
            return f"flying window: none applied ({self.t_start:.2f}..{self.t_end:.2f} s kept)"
        cut = sum(c.t_end - c.t_start for c in self.cuts)
        return (
            f"flying window {self.t_start:.2f}..{self.t_end:.2f} s ({self.source}); "
            f"cut {cut:.2f} s in {len(self.cuts)} part(s)"
        )

    def to_dict(self) -> dict:
        """JSON-able form (what the import report keeps)."""
        return {
            "source": self.source,
            "t_start": self.t_start,
            "t_end": self.t_end,
            "samples": self.stop - self.start,
            "flight_t": [
                self.t_start - (self.start - self.flight.start) * self._dt,
                self.t_end + (self.flight.stop - self.stop) * self._dt,
            ],
            "of_samples": self.n_samples,
            "ground_m": self.ground,
            "takeoff_step_s": self.takeoff_step,
            "landing_step_s": self.landing_step,
            "jumped": self.jumped,
            "band_m": {
                a: (float(v) if math.isfinite(v) else None)
                for a, v in zip(_AXES, self.band, strict=True)
            },
            "cuts": [c.to_dict() for c in self.cuts],
            "warnings": list(self.warnings),
            "settings": dict(self.settings),
        }


def _settings() -> dict:
    return {
        "min_height_m": MIN_HEIGHT,
        "rest_spread_m": REST_SPREAD,
        "rest_min_s": REST_MIN,
        "jump_span_s": JUMP_SPAN,
        "jump_factor": JUMP_FACTOR,
        "jump_min_m": JUMP_MIN,
        "settle_hold_s": SETTLE_HOLD,
        "max_settle_s": MAX_SETTLE,
        "settle_fraction": SETTLE_FRACTION,
        "climb_rate_m_s": CLIMB_RATE,
        "band": f"quantile {BAND_QUANTILE:g} of |pos - setpoint| over the run's middle half, "
        f">= {BAND_FLOOR:g} m",
    }


def _check(t: ArrayLike, setpoint: ArrayLike, pos: ArrayLike):
    t = np.asarray(t, dtype=float)
    sp = np.asarray(setpoint, dtype=float)
    po = np.asarray(pos, dtype=float)
    n = t.size
    if t.ndim != 1 or n < 2:
        raise InputError("t", "a 1-d grid of at least 2 times", t.shape)
    for name, v in (("setpoint", sp), ("pos", po)):
        if v.shape != (n, 3):
            raise InputError(name, f"shape ({n}, 3)", v.shape)
    d = np.diff(t)
    if not np.all(np.isfinite(t)) or np.any(d <= 0):
        raise InputError("t", "finite, increasing times", "other")
    return t, sp, po, float(np.median(d))


def _runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    e = np.flatnonzero(np.diff(m))
    return list(zip(e[::2].tolist(), e[1::2].tolist(), strict=True))


def _rest(po: NDArray, sp: NDArray, dt: float, from_end: bool) -> tuple[float, int] | None:
    """(ground level, length) of a rest on the ground at the start (or end) of the log."""
    idx = np.flatnonzero(np.all(np.isfinite(po), axis=1))
    if idx.size < 2:
        return None
    if from_end:
        idx = idx[::-1]
    ref = po[idx[0]]
    dev = np.abs(po[idx] - ref).max(axis=1)
    out = np.flatnonzero(dev > REST_SPREAD)
    k = int(out[0]) if out.size else idx.size
    if k * dt < REST_MIN:
        return None
    rest = idx[:k]
    z = po[rest, 2]
    s = sp[rest, 2]
    # on the ground: the setpoint is absent or below the vehicle (it cannot follow it)
    below = ~np.isfinite(s) | (s < z - REST_SPREAD / 3)
    if below.mean() < 0.5:
        return None
    level = float(np.median(z))
    if level > float(np.nanmin(po[:, 2])) + MIN_HEIGHT / 2:
        return None  # not the lowest the vehicle ever is: a hover, not the ground
    return level, k


def _jump_events(sp: NDArray, lo: int, hi: int, lag: int, mid: slice):
    """Jumps of the setpoint in ``lo:hi``: (first, last, size, axes) per event."""
    d = np.full(sp.shape, np.nan)
    d[lag:] = np.abs(sp[lag:] - sp[:-lag])
    with np.errstate(invalid="ignore"):
        typical = np.nanquantile(d[mid], 0.99, axis=0) if np.any(np.isfinite(d[mid])) else None
    if typical is None:
        return [], np.full(3, JUMP_MIN)
    thr = np.maximum(np.nan_to_num(typical, nan=0.0) * JUMP_FACTOR, JUMP_MIN)
    big = np.zeros(sp.shape[0], dtype=bool)
    with np.errstate(invalid="ignore"):
        over = d > thr
    big[lo:hi] = over[lo:hi].any(axis=1)
    events = []
    for a, b in _runs(big):
        seg = np.nan_to_num(d[a:b], nan=0.0)
        axes = "".join(_AXES[k] for k in range(3) if np.any(seg[:, k] > thr[k]))
        # the jump's first sample: where the setpoint leaves its value before it
        first = max(a - lag + 1, lo)
        events.append((first, b, float(np.max(np.linalg.norm(seg, axis=1))), axes))
    return events, thr


def _within(err: NDArray, band: NDArray, axes: list[int], hold: int) -> NDArray[np.bool_]:
    """Per sample: every axis in ``axes`` within its band (NaN: not within)."""
    with np.errstate(invalid="ignore"):
        ok = np.all(np.abs(err[:, axes]) <= band[axes], axis=1)
    return ok


def _settle(ok: NDArray[np.bool_], start: int, stop: int, hold: int) -> int | None:
    """First k in ``start:stop`` with ``ok[k:k+hold]`` all true."""
    run = 0
    for k in range(start, stop):
        run = run + 1 if ok[k] else 0
        if run >= hold:
            return k - hold + 1
    return None


def _climb_end(z: NDArray, a: int, b: int, dt: float) -> int:
    """Where the setpoint height has stopped climbing: the end of the first span of
    :data:`SETTLE_HOLD` s from ``a`` over which it changes less than :data:`CLIMB_RATE`."""
    span = max(int(round(SETTLE_HOLD / dt)), 1)
    for k in range(a, max(b - span, a)):
        dz = z[k + span] - z[k]
        if np.isfinite(dz) and abs(dz) <= CLIMB_RATE * span * dt:
            return k + span
    return a


class _Search:
    """The state of one search: the flight's arrays, the cuts and warnings so far."""

    def __init__(self, t: NDArray, sp: NDArray, po: NDArray, dt: float) -> None:
        self.t, self.sp, self.po, self.dt = t, sp, po, dt
        self.n = t.size
        self.err = po - sp
        self.cuts: list[Cut] = []
        self.warnings: list[str] = []
        self.hold = max(int(round(SETTLE_HOLD / dt)), 1)
        self.bound = max(int(round(MAX_SETTLE / dt)), self.hold)
        self.ground: float | None = None
        self.why_ground = "no setpoint"

    def cut(self, a: int, b: int, reason: str) -> None:
        if b > a:
            self.cuts.append(Cut(a, b, float(self.t[a]), float(self.t[b - 1]), reason))

    def airborne_run(self) -> tuple[int, int]:
        """The ground level, and the longest run of setpoints above it."""
        sp, po, t = self.sp, self.po, self.t
        rest, where = _rest(po, sp, self.dt, from_end=False), "the rest before take-off"
        if rest is None:
            rest, where = _rest(po, sp, self.dt, from_end=True), "the rest after landing"
        self.ground = None if rest is None else rest[0]
        with np.errstate(invalid="ignore"):
            if self.ground is None:
                air = np.all(np.isfinite(sp), axis=1)
            else:
                air = np.isfinite(sp[:, 2]) & (sp[:, 2] > self.ground + MIN_HEIGHT)
                self.why_ground = (
                    f"setpoint at or below the ground ({self.ground:.3f} m from {where}) "
                    f"+ {MIN_HEIGHT:g} m"
                )
        # missing samples between airborne ones are a gap in the data, not a landing: the
        # flight goes on through them (they stay missing)
        missing = ~np.all(np.isfinite(sp), axis=1)
        for r0, r1 in _runs(missing):
            if r0 > 0 and r1 < air.size and air[r0 - 1] and air[r1]:
                air[r0:r1] = True
        runs = _runs(air)
        if not runs:
            level = "the ground" if self.ground is None else f"{self.ground:.3f} m"
            raise InputError(
                "flying window", f"a setpoint above {level} + {MIN_HEIGHT:g} m", "none"
            )
        a, b = max(runs, key=lambda r: r[1] - r[0])
        for r0, r1 in runs:
            if (r0, r1) != (a, b):
                self.warnings.append(
                    f"another flight in the log ({t[r0]:.2f}..{t[r1 - 1]:.2f} s) is left "
                    "out: the window is the longest one"
                )
        return a, b

    def crash(self, a: int, b: int) -> int:
        """Where the vehicle is back on the ground while its setpoint flies (or ``b``)."""
        g, po, sp = self.ground, self.po, self.sp
        if g is None:
            return b
        with np.errstate(invalid="ignore"):
            up = np.flatnonzero(po[a:b, 2] > g + MIN_HEIGHT)
            if not up.size:
                return b
            lo = a + int(up[0])
            grounded = (po[lo:b, 2] <= g + MIN_HEIGHT / 2) & (sp[lo:b, 2] > g + 3 * MIN_HEIGHT)
        down = [r for r in _runs(grounded) if r[1] - r[0] >= self.hold]
        if not down:
            return b
        c = lo + down[0][0]
        self.warnings.append(
            f"the vehicle is on the ground from {self.t[c]:.2f} s while its setpoint is "
            f"{3 * MIN_HEIGHT:g} m or more above it (a crash?); cut from there"
        )
        self.cut(c, b, "on the ground while the setpoint flies (a crash?)")
        return c

    def band(self, mid: slice) -> NDArray:
        """Each axis's tracking-error band over ``mid``."""
        with np.errstate(invalid="ignore"):
            q = np.array(
                [
                    np.nanquantile(np.abs(self.err[mid, k]), BAND_QUANTILE)
                    if np.any(np.isfinite(self.err[mid, k]))
                    else np.nan
                    for k in range(3)
                ]
            )
        return np.maximum(np.nan_to_num(q, nan=BAND_FLOOR), BAND_FLOOR)

    def takeoff(self, a: int, b: int, head: list, band: NDArray) -> tuple[int, tuple | None]:
        """The window's start: after the take-off step (or the climb) has settled."""
        sp, po, err, t, n = self.sp, self.po, self.err, self.t, self.n
        if self.ground is not None:  # a jump while still on the ground is the climb's
            with np.errstate(invalid="ignore"):
                airborne = po[:, 2] > self.ground + MIN_HEIGHT
            head = [e for e in head if airborne[min(e[1], n - 1)]]
        step = max(head, key=lambda e: e[2]) if head else None
        if step is not None:
            j0, j1, _, jumped = step
            self.cut(a, j0, f"take-off and hover, before the take-off step at {t[j0]:.2f} s")
            axes = [_AXES.index(c) for c in jumped]
            size = np.abs(sp[min(j1, n - 1)] - sp[max(j0 - 1, 0)])  # the step, per axis
            from_ = j1
        else:
            j0, axes = a, [2]
            from_ = _climb_end(sp[:, 2], a, b, self.dt)
            base = self.ground if self.ground is not None else po[a, 2]
            base = base if np.isfinite(base) else sp[a, 2]
            size = np.zeros(3)
            size[2] = abs(sp[from_, 2] - base) if np.isfinite(sp[from_, 2]) else 0.0
        with np.errstate(invalid="ignore"):
            allow = np.maximum(band, SETTLE_FRACTION * np.nan_to_num(size))
            ok = np.all(np.abs(err[:, axes]) <= allow[axes], axis=1)
        end = min(from_ + self.bound, b)
        s = _settle(ok, from_, end, self.hold)
        names = "".join(_AXES[k] for k in axes)
        bands = ", ".join(f"{_AXES[k]} {band[k]:.3f} m" for k in axes)
        sizes = ", ".join(f"{_AXES[k]} {size[k]:.2f} m" for k in axes)
        what = "the take-off step" if step is not None else "the climb"
        if s is None:
            s = end
            self.warnings.append(
                f"{what} did not settle within {MAX_SETTLE:g} s (the error of {names} beyond "
                f"its band: {bands}, or {SETTLE_FRACTION:.0%} of the step: {sizes}); "
                f"cut {MAX_SETTLE:g} s"
            )
        self.cut(
            j0,
            s,
            f"{what} and its transient: until the error of {names} stayed within its band "
            f"({bands}) or {SETTLE_FRACTION:.0%} of the step ({sizes}) for {SETTLE_HOLD:g} s",
        )
        return s, step

    def landing(self, start: int, b: int, tail: list, band: NDArray) -> tuple[int, tuple | None]:
        """The window's end: before the landing step, and before an end not tracked."""
        t = self.t
        step = max(tail, key=lambda e: e[2]) if tail else None
        if step is not None and step[0] <= start:
            step = None
        stop = b
        if step is not None:
            stop = step[0]
            self.cut(stop, b, f"the landing, from the landing step at {t[stop]:.2f} s")
        axes = [k for k in range(3) if np.any(np.isfinite(self.err[start:b, k]))]
        ok = _within(self.err, band, axes, self.hold)
        k, run, new_stop = stop, 0, None
        while k > start:
            run = run + 1 if ok[k - 1] else 0
            if run >= self.hold:
                new_stop = k + self.hold - 1
                break
            k -= 1
        if new_stop is None:
            raise InputError(
                "flying window",
                f"a stretch of {SETTLE_HOLD:g} s with every axis within its tracking band",
                f"none between {t[start]:.2f} and {t[stop - 1]:.2f} s",
                hint="give the window (--window T0:T1) or import without it (--no-window)",
            )
        if new_stop < stop:
            lost = float(t[stop - 1] - t[new_stop - 1])
            bands = ", ".join(f"{_AXES[i]} {band[i]:.3f} m" for i in axes)
            self.cut(
                new_stop,
                stop,
                f"the end the vehicle does not track: an error beyond its band ({bands}) "
                f"from {t[new_stop]:.2f} s",
            )
            if lost > MAX_SETTLE and step is None:
                self.warnings.append(
                    f"the flight does not end in a landing: from {t[new_stop]:.2f} s to "
                    f"{t[stop - 1]:.2f} s ({lost:.1f} s) the position does not track the "
                    "setpoint (a crash, or an estimator that diverges?); that part is cut"
                )
            stop = new_stop
        return stop, step


def flying_window(t: ArrayLike, setpoint: ArrayLike, pos: ArrayLike) -> FlyingWindow:
    """Find where the vehicle flies (see the module doc).

    Parameters
    ----------
    t
        (N,) uniform times (s).
    setpoint, pos
        (N, 3) position setpoint and position (m, ENU, z up); NaN where missing.

    Raises
    ------
    InputError
        If the arrays do not fit, or no setpoint is ever above the ground.
    """
    t, sp, po, dt = _check(t, setpoint, pos)
    f = _Search(t, sp, po, dt)
    a, b_run = f.airborne_run()
    f.cut(0, a, f.why_ground)
    b = f.crash(a, b_run)
    length = b - a
    mid = slice(a + length // 4, b - length // 4)
    if mid.stop - mid.start < 2:
        mid = slice(a, b)
    band = f.band(mid)
    events, _ = _jump_events(sp, a, b, max(int(round(JUMP_SPAN / dt)), 1), mid)
    third = max(length // 3, 1)
    head = [e for e in events if e[0] < a + third]
    tail = [e for e in events if e[0] >= b - third and e not in head]
    start, takeoff = f.takeoff(a, b, head, band)
    stop, landing = f.landing(start, b, tail, band)
    f.cut(b_run, t.size, f.why_ground)
    if stop - start < 2:
        raise InputError("flying window", "at least 2 samples", stop - start)
    return FlyingWindow(
        start=int(start),
        stop=int(stop),
        t_start=float(t[start]),
        t_end=float(t[stop - 1]),
        ground=f.ground,
        cuts=tuple(sorted(f.cuts, key=lambda c: c.start)),
        band=tuple(float(v) for v in band),
        takeoff_step=None if takeoff is None else float(t[takeoff[0]]),
        landing_step=None if landing is None else float(t[landing[0]]),
        jumped="" if takeoff is None else takeoff[3],
        source="found",
        warnings=tuple(f.warnings),
        n_samples=t.size,
        settings=_settings(),
    )


def window_between(t: ArrayLike, t0: float | None, t1: float | None) -> FlyingWindow:
    """The window ``t0 <= t <= t1`` (s; None: the first or last sample): an override."""
    t = np.asarray(t, dtype=float)
    lo = -math.inf if t0 is None else float(t0)
    hi = math.inf if t1 is None else float(t1)
    if not lo < hi:
        raise InputError("--window", "T0:T1 with T0 < T1 (s)", f"{t0}:{t1}")
    idx = np.flatnonzero((t >= lo - 1e-9) & (t <= hi + 1e-9))
    if idx.size < 2:
        raise InputError(
            "--window", f"at least 2 samples in {t[0]:.3f}..{t[-1]:.3f} s", f"{t0}:{t1}"
        )
    a, b = int(idx[0]), int(idx[-1]) + 1
    cuts = []
    if a > 0:
        cuts.append(Cut(0, a, float(t[0]), float(t[a - 1]), "before --window"))
    if b < t.size:
        cuts.append(Cut(b, t.size, float(t[b]), float(t[-1]), "after --window"))
    return FlyingWindow(
        start=a,
        stop=b,
        t_start=float(t[a]),
        t_end=float(t[b - 1]),
        ground=None,
        cuts=tuple(cuts),
        band=(math.nan, math.nan, math.nan),
        source="given",
        n_samples=int(t.size),
    )
