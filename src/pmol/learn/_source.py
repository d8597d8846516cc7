"""A source flight as the learner reads it: where it flew, what each axis learns from.

:func:`source_of` finds a flight's span (from the rest before its take-off to its landing,
a crash cut: :attr:`pmol.io.FlyingWindow.flight`), its valid samples, whether it starts at
rest and the shift it flew. Per axis: :func:`excited` (does the setpoint excite it),
:func:`segments` (its runs for a fit), :func:`steady_error` (a vehicle that held a steady
error with a constant setpoint: its loop does not reach the setpoint).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError
from pmol.io import Flight, flying_window

__all__ = ["Source", "source_of", "runs", "excited", "steady_error", "segments", "EXCITE_MIN",
           "STEADY_MIN"]  # fmt: skip

#: An axis whose setpoint moves less than this (m, RMS about its mean) and never steps
#: is not excited: its model is not identified from it.
EXCITE_MIN = 0.02
#: Shortest stretch (s) of a constant setpoint over which a steady error is judged.
STEADY_MIN = 8.0


@dataclass
class Source:
    """One source flight as the learner reads it."""

    record: Flight
    span: slice  # the samples learned from
    warnings: list[str]
    at_rest: bool  # the span starts with the vehicle at rest (take-off)
    valid: NDArray  # (N, 3) bool within the span
    applied: NDArray  # (N, 3) the shift it flew


def source_of(rec: Flight, k: int, *, window: tuple | None = None, applied: Any = None) -> Source:
    """Source ``k`` (``flights[k]``): its span (``window``, source times in s, or the flight
    found by :func:`pmol.io.flying_window`), valid samples, rest at the start and the shift
    it flew (``applied``, else its record's)."""
    warnings: list[str] = []
    name = f"flights[{k}]"
    # what its import found wrong (a crash cut, an end not tracked) is the learner's news too
    imported = ((rec.meta or {}).get("import") or {}).get("warnings") or []
    warnings.extend(f"{name}: as imported: {w}" for w in imported)
    t, sp, pos = rec.t, rec.setpoint, rec.pos
    valid = rec.kept & np.isfinite(sp) & np.isfinite(pos) & np.isfinite(rec.route)
    if window is not None:
        t0, t1 = window
        lo = -np.inf if t0 is None else float(t0)
        hi = np.inf if t1 is None else float(t1)
        idx = np.flatnonzero((t >= lo) & (t <= hi))
        if idx.size < 2:
            raise InputError("window", f"T0:T1 within {t[0]:.2f}..{t[-1]:.2f} s", f"{t0}:{t1}")
        span = slice(int(idx[0]), int(idx[-1]) + 1)
    else:
        try:
            fw = flying_window(t, np.where(valid, sp, np.nan), np.where(valid, pos, np.nan))
        except InputError as exc:
            warnings.append(f"{name}: no flying window found ({exc}); the whole record is used")
            span = slice(0, rec.n_samples)
        else:
            # the flight: from the rest before the take-off to the landing (its descent is
            # flown and repeats); a crash or an end not tracked is cut (said)
            span = fw.flight
            warnings.extend(f"{name}: {w}" for w in fw.warnings if w not in imported)
            if span.stop < rec.n_samples:
                lost = (rec.n_samples - span.stop) * rec.dt
                warnings.append(f"{name}: the last {lost:.2f} s are not learned from (the "
                                "vehicle does not track its setpoint there)")  # fmt: skip
    mask = np.zeros(rec.n_samples, dtype=bool)
    mask[span] = True
    valid = valid & mask[:, None]
    if applied is not None:
        applied = np.asarray(applied, dtype=float)
        if applied.shape != (rec.n_samples, 3) or not np.all(np.isfinite(applied)):
            raise InputError("applied", f"a finite ({rec.n_samples}, 3) shift", applied.shape)
    else:
        applied = np.where(np.isfinite(rec.shift), rec.shift, 0.0)
    # at rest at the start: the position still (within 1 cm) for its first 0.2 s
    i0 = span.start
    k = min(i0 + max(int(round(0.2 / rec.dt)), 2), span.stop)
    head = pos[i0:k]
    at_rest = bool(head.shape[0] >= 2 and np.all(np.isfinite(head))
                   and float(np.max(np.ptp(head, axis=0))) < 0.01)  # fmt: skip
    return Source(rec, span, warnings, at_rest, valid, applied)


def runs(mask: NDArray) -> list[tuple[int, int]]:
    """The runs of true samples of ``mask`` (``(start, stop)``), 8 samples or longer."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    cut = np.flatnonzero(np.diff(idx) > 1)
    starts = np.r_[idx[0], idx[cut + 1]]
    stops = np.r_[idx[cut] + 1, idx[-1] + 1]
    return [(int(a), int(b)) for a, b in zip(starts, stops, strict=False) if b - a >= 8]


def excited(src: Source, i: int) -> bool:
    """Whether the source's **route** excites axis ``i`` (moves :data:`EXCITE_MIN` or
    steps): a shift flown on it does not count, since a learned shift follows the errors
    it cancels (a loop identified from it is biased)."""
    r = src.record.route[:, i]
    v = src.valid[:, i]
    if np.count_nonzero(v) < 8:
        return False
    x = r[v]
    steps = np.abs(np.diff(x))
    return bool(np.std(x) >= EXCITE_MIN or (steps.size and steps.max() >= 5 * EXCITE_MIN))


def steady_error(src: Source, i: int, dt: float) -> str:
    """A reason if the vehicle held a steady error with a constant setpoint, else ``""``."""
    sp = src.record.setpoint[:, i]
    e = sp - src.record.pos[:, i]
    v = src.valid[:, i]
    n = int(round(STEADY_MIN / dt))
    best = ""
    for a, b in runs(v):
        x = sp[a:b]
        # stretches where the setpoint stays within 1 cm of its running median
        flat = np.abs(x - np.median(x)) < 0.01
        for c, d in runs(flat):
            if d - c < n:
                continue
            # leave the first quarter: the loop's own settling
            c2 = c + (d - c) // 4
            seg = e[a + c2 : a + d]
            mean, sd = float(np.mean(seg)), float(np.std(seg))
            if abs(mean) > max(0.02, 3.0 * sd):
                best = (
                    f"the vehicle held a steady error of {mean:+.3f} m (spread {sd:.3f} m) for "
                    f"{(d - c2) * dt:.0f} s with a constant setpoint: its loop does not reach "
                    "the setpoint (saturation, a bias or a fault), so a shift cannot be trusted"
                )
    return best


def segments(src: Source, i: int, exclude: slice | None = None) -> tuple[list, list[bool]]:
    """``[(u, y), ...]`` of axis ``i``'s valid runs (``exclude`` left out) and whether each
    starts at rest."""
    v = src.valid[:, i].copy()
    if exclude is not None:
        v[exclude] = False
    segs, rest = [], []
    for a, b in runs(v):
        segs.append((src.record.setpoint[a:b, i], src.record.pos[a:b, i]))
        rest.append(src.at_rest and a == src.span.start)
    return segs, rest
