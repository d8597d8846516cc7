"""Which samples of a flight the position loop tracked: drop reasons and segments.

A record imported from a log keeps every sample of the flight on its uniform
grid and says, per sample and axis, why that sample cannot be used as "the
position loop tracked this setpoint": a bit mask of :class:`Drop` reasons
(0 = kept). Segments are the maximal runs of samples with the same flight mode
and the same set of kept axes (see :func:`find_segments`).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntFlag

import numpy as np

from pmol.validate import AXES


class Drop(IntFlag):
    """Why a sample of one axis is not "position loop tracking a setpoint" (bit mask)."""

    #: No sample of the setpoint or position stream within its longest bridged
    #: interval (a hole in the log, or outside that stream's span): nothing is
    #: interpolated or held across it.
    GAP = 1
    #: The vehicle was disarmed.
    DISARMED = 2
    #: The vehicle was on the ground (land detector, LAND_COMPLETE events).
    LANDED = 4
    #: The flight mode (or the control-mode flags) did not close the position
    #: loop on this axis, or the mode is unknown.
    NOT_POSITION_MODE = 8
    #: No position setpoint on this axis: NaN in the log (PX4: the axis is under
    #: velocity or acceleration control), ignored by a MAVLink ``type_mask``, or
    #: none logged for this axis.
    NO_SETPOINT = 16
    #: The position controller did not use the setpoint (PX4: its own
    #: ``vehicle_local_position_setpoint`` is NaN there).
    NOT_CONSUMED = 32
    #: The position estimate is flagged invalid, is not finite, or is implausible.
    POSITION_INVALID = 64


#: One line per reason, for reports.
REASONS: dict[Drop, str] = {
    Drop.GAP: "gap in the log (no setpoint or position sample within the longest bridged interval)",
    Drop.DISARMED: "disarmed",
    Drop.LANDED: "on the ground",
    Drop.NOT_POSITION_MODE: "flight mode does not control this axis by position (or mode unknown)",
    Drop.NO_SETPOINT: "no position setpoint on this axis (NaN: velocity/acceleration control)",
    Drop.NOT_CONSUMED: "the position controller did not use the setpoint",
    Drop.POSITION_INVALID: "position estimate invalid",
}


def reason_names(mask: int) -> list[str]:
    """Names of the reasons set in ``mask`` (e.g. ``['GAP', 'LANDED']``)."""
    return [d.name for d in Drop if int(mask) & int(d)]


@dataclass(frozen=True)
class Segment:
    """A run of samples with one flight mode and one set of kept axes.

    Attributes
    ----------
    start, stop
        Sample indices ``[start, stop)`` into the record.
    t_start, t_end
        Times (s) of the first and last samples of the run.
    mode
        Flight-mode code (the autopilot's number; -1 unknown).
    mode_name
        Its name (``"LOITER"``, ``"POSCTL"``, ...; ``"unknown"``).
    axes
        The axes kept (position loop tracking) on every sample, e.g. ``("z",)``.
    """

    start: int
    stop: int
    t_start: float
    t_end: float
    mode: int
    mode_name: str
    axes: tuple[str, ...]

    @property
    def n_samples(self) -> int:
        """``stop - start``."""
        return self.stop - self.start

    @property
    def duration(self) -> float:
        """``t_end - t_start`` (s)."""
        return self.t_end - self.t_start

    def to_dict(self) -> dict:
        """JSON-able form."""
        return {
            "start": self.start,
            "stop": self.stop,
            "t_start": self.t_start,
            "t_end": self.t_end,
            "mode": self.mode,
            "mode_name": self.mode_name,
            "axes": "".join(self.axes),
        }


def _axes_arg(axes: str | tuple[str, ...] | list[str] | None) -> tuple[int, ...] | None:
    if axes is None:
        return None
    from pmol.errors import InputError

    names = tuple(axes)
    if not names or any(a not in AXES for a in names):
        raise InputError("axes", "a subset of 'xyz', e.g. 'xy' or 'z'", axes)
    return tuple(AXES.index(a) for a in dict.fromkeys(names))


def find_segments(
    t: np.ndarray,
    mode: np.ndarray,
    drop: np.ndarray,
    mode_names: dict[int, str] | None = None,
    *,
    axes: str | tuple[str, ...] | None = None,
    by_mode: bool = True,
    min_samples: int = 2,
) -> list[Segment]:
    """Maximal runs of samples where the position loop tracked its setpoint.

    Parameters
    ----------
    t
        (N,) s.
    mode
        (N,) flight-mode codes.
    drop
        (N, 3) :class:`Drop` masks, 0 = kept.
    mode_names
        Code -> name.
    axes
        ``None``: runs with a constant, non-empty set of kept axes. ``"xy"``,
        ``"z"``, ...: runs where all of these axes are kept (others may be
        kept or not); the segment's ``axes`` are then these.
    by_mode
        Split runs where the flight mode changes (default). ``False`` merges
        adjacent runs of different modes (``mode`` is then that of the first
        sample, ``mode_name`` joins the names with ``+``).
    min_samples
        Shorter runs are left out.
    """
    mode_names = mode_names or {}
    n = t.size
    kept = np.asarray(drop) == 0
    want = _axes_arg(axes)
    if want is None:
        key = kept[:, 0] * 1 + kept[:, 1] * 2 + kept[:, 2] * 4
        active = key > 0
    else:
        key = np.zeros(n, dtype=np.int64)
        active = kept[:, list(want)].all(axis=1)
    if by_mode:
        key = key * 1_000_003 + (np.asarray(mode, dtype=np.int64) + 1)
    change = np.ones(n, dtype=bool)
    change[1:] = (key[1:] != key[:-1]) | (active[1:] != active[:-1])
    starts = np.flatnonzero(change)
    stops = np.append(starts[1:], n)
    out = []
    for a, b in zip(starts.tolist(), stops.tolist(), strict=True):
        if not active[a] or b - a < max(1, min_samples):
            continue
        if want is None:
            names = tuple(ax for j, ax in enumerate(AXES) if kept[a, j])
        else:
            names = tuple(AXES[j] for j in want)
        m = int(mode[a])
        if by_mode:
            label = mode_names.get(m, "unknown" if m < 0 else f"mode {m}")
        else:
            seen = dict.fromkeys(int(v) for v in np.asarray(mode[a:b]))
            label = "+".join(mode_names.get(v, "unknown" if v < 0 else f"mode {v}") for v in seen)
        out.append(Segment(a, b, float(t[a]), float(t[b - 1]), m, label, names))
    return out


def drop_counts(drop: np.ndarray) -> dict[str, dict[str, int]]:
    """Per axis: samples kept and samples carrying each reason (reasons overlap)."""
    drop = np.asarray(drop, dtype=np.int64)
    out = {}
    for j, ax in enumerate(AXES):
        col = drop[:, j]
        d = {"kept": int((col == 0).sum())}
        for r in Drop:
            c = int(((col & int(r)) != 0).sum())
            if c:
                d[r.name] = c
        out[ax] = d
    return out
