"""Flight records: one file format for one flight.

A :class:`FlightRecord` holds, on a uniform time grid ``t`` (s, period ``dt``),

* ``ref`` (N, 3) m: the route the vehicle was meant to fly,
* ``setpoint`` (N, 3) m: what was commanded, ``setpoint = ref + shift``,
* ``pos`` (N, 3) m: the measured position,
* ``shift`` (N, 3) m: ``setpoint - ref`` (the feedforward that was applied),

plus the route transform of the vehicle (``ref = start + diag(scale) (r - origin)``
for a nominal route ``r``), its name and a free, JSON-able ``meta`` dict. Axes
are ENU (x east, y north, z up), metres.

Flight modes and segments (records imported from autopilot logs)
----------------------------------------------------------------
A record made by :func:`pmol.io.logs.import_log` keeps the whole flight and says,
per sample, what the autopilot was doing:

* ``mode`` (N,) int: the flight mode, as the autopilot numbers it (PX4
  ``vehicle_status.nav_state``, ArduCopter mode number, ...; -1 unknown), with
  ``mode_names`` {code: name} (e.g. ``{5: "LOITER"}``);
* ``drop`` (N, 3) int, per ENU axis: a bit mask of
  :class:`pmol.io.segments.Drop` reasons why that sample is *not* "the position
  loop tracking a position setpoint" (``GAP``, ``DISARMED``, ``LANDED``,
  ``NOT_POSITION_MODE``, ``NO_SETPOINT``, ``NOT_CONSUMED``,
  ``POSITION_INVALID``); 0 = kept. ``record.kept`` is ``drop == 0``.

Where a sample is dropped on an axis, ``setpoint``/``ref``/``shift``/``pos`` of
that axis may be NaN (nothing is held or interpolated to fill it); wherever it
is kept they are finite. A record without ``drop`` is complete (every value
finite), as records of simulated flights are; ``record.is_complete`` tells.

For identification, pick segments::

    for seg in record.segments(axes="xy", min_samples=100):   # x and y both tracked
        part = record.select(seg)       # a FlightRecord of samples seg.start:seg.stop
        part.setpoint[:, :2], part.pos[:, :2]   # finite on the segment's axes
        seg.mode_name, seg.t_start, seg.t_end, seg.axes

``record.segments()`` (no ``axes``) gives runs with a constant flight mode and
a constant, non-empty set of kept axes (:class:`pmol.io.segments.Segment`:
``start``, ``stop`` (indices, stop exclusive), ``t_start``, ``t_end``, ``mode``,
``mode_name``, ``axes``); ``by_mode=False`` merges across mode changes.
``record.drop_counts()`` counts samples per reason and axis. The import report
(segments, modes, rates, topics chosen, gaps, warnings) is in
``record.meta["import"]``.

Files
-----
``write_record`` / ``read_record`` (:mod:`pmol.io.record_files`, also importable
from here) write and read a record as CSV or Parquet; the layout (:data:`COLUMNS`,
:data:`MODE_COLUMNS`, the JSON header) is described in :mod:`pmol.io.record_layout`.
A plain CSV (or Parquet) file written by anyone with at least the columns ``t,
ref_{x,y,z}, setpoint_{x,y,z}, pos_{x,y,z}`` (s, m) can be read: see
:func:`read_record`. To bring in any other table (a motion-capture log, a
Crazyflie log) use :func:`pmol.io.csvlog.import_csv` with a column map.

Also importable from here: :data:`COLUMNS` and :data:`MODE_COLUMNS`
(:mod:`pmol.io.record_layout`), :data:`TIME_RTOL` and :data:`SHIFT_ATOL` (the
tolerances of :mod:`pmol.io.record_checks`), :class:`Drop` and :class:`Segment`
(:mod:`pmol.io.segments`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import numpy as np

from pmol.errors import InputError, OptionalDependencyError
from pmol.io.record_checks import (
    SHIFT_ATOL,
    TIME_RTOL,
    _as_float_array,
    _check_finite,
    _check_time,
    _row,
    _validate_record,
)
from pmol.io.record_layout import COLUMNS, MODE_COLUMNS, record_columns, record_header
from pmol.io.segments import Drop, Segment, drop_counts, find_segments
from pmol.validate import sample_period

__all__ = [
    "FlightRecord",
    "Deviation",
    "Drop",
    "Segment",
    "MODE_COLUMNS",
    "COLUMNS",
    "TIME_RTOL",
    "SHIFT_ATOL",
]


class Deviation(NamedTuple):
    """Signals of a flight relative to its first sample (see :meth:`FlightRecord.deviation`)."""

    ref: np.ndarray
    setpoint: np.ndarray
    pos: np.ndarray


@dataclass(frozen=True, eq=False)
class FlightRecord:
    """One flight on a uniform time grid (immutable; arrays are read-only copies).

    Parameters
    ----------
    t
        (N,) s, strictly increasing, uniform: every step and every
        ``t[k] - t[0] - k dt`` within :data:`TIME_RTOL` ``* dt``; N >= 2.
    ref
        (N, 3) m, the route (x, y, z).
    setpoint
        (N, 3) m, the commanded position, ``ref + shift``.
    pos
        (N, 3) m, the measured position.
    shift
        (N, 3) m, ``setpoint - ref`` (checked to :data:`SHIFT_ATOL` m per metre).
    vehicle
        Name of the vehicle, non-empty.
    dt
        Sample period (s), consistent with ``t``.
    scale, start, origin
        (3,) route transform: ``ref = start + diag(scale) (r - origin)`` for
        the nominal route ``r``. Defaults: ones, ``ref[0]``, ``ref[0]``.
        ``scale`` must be finite and non-zero.
    meta
        Free JSON-able dict (source file, import report, ...); stored as a
        deep copy.
    mode
        (N,) integer flight-mode codes (-1 unknown), or None (no mode known).
    drop
        (N, 3) integer :class:`Drop` masks per ENU axis (0 = kept), or None
        (every sample kept). Where non-zero, the four signals of that axis may
        be NaN; where zero they must be finite.
    mode_names
        {code: name} of the flight modes.

    Raises
    ------
    InputError
        On a wrong shape, a non-finite value on a kept sample (naming the
        column, e.g. ``'pos_y'``, and the first bad row), times that do not
        increase or are not uniform, or an inconsistent ``dt`` or ``shift``.

    Notes
    -----
    Build one with :meth:`from_arrays` (infers ``t``/``dt``, ``shift``/``setpoint``).
    Instances compare by identity; use :meth:`equals` to compare contents.
    """

    t: np.ndarray
    ref: np.ndarray
    setpoint: np.ndarray
    pos: np.ndarray
    shift: np.ndarray
    vehicle: str
    dt: float
    scale: np.ndarray | None = None
    start: np.ndarray | None = None
    origin: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    mode: np.ndarray | None = None
    drop: np.ndarray | None = None
    mode_names: dict[int, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _validate_record(self, where="", row=_row)

    # ----------------------------------------------------------------- build
    @classmethod
    def from_arrays(
        cls,
        *,
        ref: Any,
        pos: Any,
        setpoint: Any | None = None,
        shift: Any | None = None,
        t: Any | None = None,
        dt: float | None = None,
        t0: float = 0.0,
        vehicle: str = "vehicle",
        scale: Any | None = None,
        start: Any | None = None,
        origin: Any | None = None,
        meta: Mapping | None = None,
        mode: Any | None = None,
        drop: Any | None = None,
        mode_names: Mapping | None = None,
    ) -> FlightRecord:
        """Build a record, filling what can be derived.

        Parameters
        ----------
        ref, pos
            (N, 3) m.
        setpoint, shift
            (N, 3) m; give either (the other is derived: ``setpoint = ref +
            shift``, ``shift = setpoint - ref``), both (checked), or neither
            (``shift = 0``, the setpoint is the route).
        t, dt, t0
            Give ``t`` (s; ``dt`` is inferred as ``(t[-1] - t[0]) / (N - 1)``
            if not given) or ``dt`` (s; then ``t = t0 + k dt``).
        vehicle, scale, start, origin, meta, mode, drop, mode_names
            As in :class:`FlightRecord`.
        """
        ref = np.asarray(ref, dtype=np.float64)
        if ref.ndim != 2 or ref.shape[1] != 3:
            raise InputError("ref", "shape (N, 3)", ref.shape)
        n = ref.shape[0]
        if setpoint is None and shift is None:
            shift = np.zeros_like(ref)
        if setpoint is None:
            shift = _as_float_array(shift, "shift", (n, 3))
            setpoint = ref + shift
        elif shift is None:
            setpoint = _as_float_array(setpoint, "setpoint", (n, 3))
            shift = setpoint - ref
        if t is None:
            if dt is None:
                raise InputError("t, dt", "the times t (s) or the period dt (s)", None)
            dt = sample_period("dt", dt)
            t = float(t0) + float(dt) * np.arange(n)
        else:
            t = np.asarray(t, dtype=np.float64)
            if dt is None:
                if t.ndim != 1 or t.size < 2:
                    raise InputError("t", "shape (N,) with N >= 2", t.shape)
                _check_finite(t, "t", "", _row)
                dt = _check_time(t, None, "", _row)
        return cls(
            t=t,
            ref=ref,
            setpoint=setpoint,
            pos=pos,
            shift=shift,
            vehicle=vehicle,
            dt=float(dt),
            scale=scale,
            start=start,
            origin=origin,
            meta=dict(meta or {}),
            mode=mode,
            drop=drop,
            mode_names=dict(mode_names or {}),
        )

    # ---------------------------------------------------------------- basics
    def __len__(self) -> int:
        return int(self.t.size)

    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(self.t.size)

    @property
    def duration(self) -> float:
        """``t[-1] - t[0]`` (s)."""
        return float(self.t[-1] - self.t[0])

    def equals(self, other: FlightRecord) -> bool:
        """True when every field of ``other`` is bit-identical to this one's (NaN equals NaN)."""
        if not isinstance(other, FlightRecord):
            return False
        arrays = ("t", "ref", "setpoint", "pos", "shift", "scale", "start", "origin")

        def same(a, b) -> bool:
            if a is None or b is None:
                return a is None and b is None
            return bool(np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))

        return (
            all(same(getattr(self, f), getattr(other, f)) for f in arrays)
            and same(self.mode, other.mode)
            and same(self.drop, other.drop)
            and self.mode_names == other.mode_names
            and self.vehicle == other.vehicle
            and self.dt == other.dt
            and self.meta == other.meta
        )

    # -------------------------------------------------------- modes, segments
    @property
    def has_modes(self) -> bool:
        """True when the record carries flight modes or drop masks (file format 2)."""
        return self.mode is not None or self.drop is not None

    @property
    def kept(self) -> np.ndarray:
        """(N, 3) bool: the position loop tracked the setpoint on that sample and axis."""
        if self.drop is None:
            return np.ones((self.n_samples, 3), dtype=bool)
        return self.drop == 0

    @property
    def is_complete(self) -> bool:
        """True when every sample of every axis is kept (and so every value is finite)."""
        return self.drop is None or not self.drop.any()

    def modes(self) -> np.ndarray:
        """(N,) flight-mode codes (-1 where unknown, or everywhere without modes)."""
        if self.mode is None:
            return np.full(self.n_samples, -1, dtype=np.int64)
        return self.mode

    def mode_name(self, code: int) -> str:
        """Name of flight-mode ``code`` (``"unknown"`` for -1)."""
        code = int(code)
        return self.mode_names.get(code, "unknown" if code < 0 else f"mode {code}")

    def segments(
        self,
        axes: str | tuple[str, ...] | None = None,
        *,
        by_mode: bool = True,
        min_samples: int = 2,
    ) -> list[Segment]:
        """Runs of samples where the position loop tracked its setpoint.

        Parameters
        ----------
        axes
            ``None``: runs with one flight mode and a constant, non-empty set of
            kept axes. ``"xy"``, ``"z"``, ...: runs where all these axes are kept.
        by_mode
            Split at every mode change (default); ``False`` merges across them.
        min_samples
            Leave out shorter runs.

        Returns
        -------
        list of Segment
            In time order; a complete record without modes gives one segment
            of all samples and axes (mode -1).
        """
        drop = self.drop if self.drop is not None else np.zeros((self.n_samples, 3), np.int64)
        return find_segments(
            self.t,
            self.modes(),
            drop,
            self.mode_names,
            axes=axes,
            by_mode=by_mode,
            min_samples=min_samples,
        )

    def select(self, segment: Segment | slice | tuple[int, int]) -> FlightRecord:
        """The samples of ``segment`` (or ``(start, stop)`` indices) as a record (at least 2)."""
        if isinstance(segment, Segment):
            a, b = segment.start, segment.stop
        elif isinstance(segment, slice):
            a, b, step = segment.indices(self.n_samples)
            if step != 1:
                raise InputError("segment", "a contiguous slice", segment)
        else:
            a, b = (int(v) for v in segment)
        if not 0 <= a < b <= self.n_samples or b - a < 2:
            raise InputError("segment", f"indices 0 <= start < stop <= {self.n_samples}", (a, b))
        return self._take(slice(a, b))

    def drop_counts(self) -> dict[str, dict[str, int]]:
        """Per axis: samples kept and samples carrying each :class:`Drop` reason."""
        drop = self.drop if self.drop is not None else np.zeros((self.n_samples, 3), np.int64)
        return drop_counts(drop)

    # -------------------------------------------------------------- helpers
    def deviation(self, *, pos_about: Literal["own", "ref"] = "own") -> Deviation:
        """Signals as deviations from the first sample, for identification/learning.

        Returns
        -------
        Deviation
            ``ref - ref[0]``, ``setpoint - ref[0]`` and, with
            ``pos_about="own"`` (default) ``pos - pos[0]``, with
            ``pos_about="ref"`` ``pos - ref[0]``; each (N, 3) m. Subtracting
            ``pos[0]`` removes a constant offset of the position estimate at
            the start (the vehicle is taken to be at rest on its route there);
            ``"ref"`` keeps that initial tracking error in the signal.
            ``setpoint - ref[0]`` equals ``(ref - ref[0]) + shift``. On a
            record with dropped samples, take a segment first (:meth:`select`).
        """
        r0 = self.ref[0]
        if pos_about == "own":
            p0 = self.pos[0]
        elif pos_about == "ref":
            p0 = r0
        else:
            raise InputError("pos_about", "'own' or 'ref'", pos_about)
        return Deviation(ref=self.ref - r0, setpoint=self.setpoint - r0, pos=self.pos - p0)

    def tracking_error(self) -> np.ndarray:
        """``pos - ref`` (N, 3) m: how far the vehicle was from its route."""
        return self.pos - self.ref

    def map_route(self, r: Any) -> np.ndarray:
        """Map nominal route points ``r`` (..., 3) m to this vehicle.

        Returns ``start + scale * (r - origin)``.
        """
        r = np.asarray(r, dtype=np.float64)
        return self.start + self.scale * (r - self.origin)

    def unmap_route(self, p: Any) -> np.ndarray:
        """Inverse of :meth:`map_route`: ``origin + (p - start) / scale``."""
        p = np.asarray(p, dtype=np.float64)
        return self.origin + (p - self.start) / self.scale

    def with_shift(self, shift: Any) -> FlightRecord:
        """A copy commanding ``setpoint = ref + shift`` (pos kept as it is)."""
        shift = _as_float_array(shift, "shift", self.ref.shape)
        return self._replace(setpoint=self.ref + shift, shift=shift)

    def with_ref(self, ref: Any) -> FlightRecord:
        """A copy with route ``ref`` and the same setpoint: ``shift = setpoint - ref``."""
        ref = _as_float_array(ref, "ref", self.ref.shape)
        return self._replace(ref=ref, shift=self.setpoint - ref)

    def window(self, t_start: float, t_stop: float) -> FlightRecord:
        """The samples with ``t_start <= t <= t_stop`` (s); at least 2."""
        keep = (self.t >= t_start) & (self.t <= t_stop)
        if keep.sum() < 2:
            raise InputError("window", "at least 2 samples", int(keep.sum()))
        return self._take(keep)

    def _take(self, index: Any) -> FlightRecord:
        fields = {f: getattr(self, f)[index] for f in ("t", "ref", "setpoint", "pos", "shift")}
        for f in ("mode", "drop"):
            if getattr(self, f) is not None:
                fields[f] = getattr(self, f)[index]
        return self._replace(**fields)

    def _replace(self, **changes: Any) -> FlightRecord:
        fields = {
            f: getattr(self, f)
            for f in (
                "t",
                "ref",
                "setpoint",
                "pos",
                "shift",
                "vehicle",
                "dt",
                "scale",
                "start",
                "origin",
                "meta",
                "mode",
                "drop",
                "mode_names",
            )
        }
        fields.update(changes)
        return FlightRecord(**fields)

    def columns(self) -> dict[str, np.ndarray]:
        """The record as named columns: :data:`COLUMNS` (1-D float64 views), then
        :data:`MODE_COLUMNS` (int64) for a record with modes (missing ones: -1 / 0)."""
        return record_columns(self)

    def header(self) -> dict:
        """The non-array fields as the JSON-able dict stored in files."""
        return record_header(self)

    def to_frame(self):
        """A pandas DataFrame with the columns of :meth:`columns`; ``attrs`` holds :meth:`header`.

        Raises
        ------
        OptionalDependencyError
            If pandas is not installed (extra ``pmol[frame]``).
        """
        try:
            import pandas as pd
        except ImportError as exc:
            raise OptionalDependencyError("pandas", "frame", "FlightRecord.to_frame") from exc
        df = pd.DataFrame({k: np.array(v) for k, v in self.columns().items()})
        df.attrs.update(self.header())
        return df


def __getattr__(name: str) -> Any:
    """``read_record`` and ``write_record`` live in :mod:`pmol.io.record_files`."""
    if name in ("read_record", "write_record"):
        from pmol.io import record_files

        return getattr(record_files, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
