"""The flight: one type for every flown or recorded flight, and its file format.

A :class:`Flight` (simulated by :func:`pmol.fly` or a scenario, imported from a log,
an ILC trial, recorded live) holds, on a uniform time grid ``t`` (s, period ``dt``),

* ``route`` (N, 3) m: the route the vehicle was meant to fly,
* ``setpoint`` (N, 3) m: what was commanded, ``setpoint = route + shift``,
* ``pos`` (N, 3) m: the position (the true one of a simulated flight, the
  measured one of real data),
* ``shift`` (N, 3) m: ``setpoint - route`` (the feedforward that was applied),
* ``measured`` (N, 3) m: the positions as a learner received them (``pos`` unless
  given: a simulated flight measured with noise),

plus the route transform of the vehicle (``route = start + diag(scale) (r - origin)``
for a nominal route ``r``), its name, the linear ``model`` that flew it (simulated
flights; ``None`` for real data) and a free, JSON-able ``meta`` dict. Axes are ENU
(x east, y north, z up), metres. ``error = route - pos`` and ``rms_error`` (per axis)
say how well it flew; :meth:`Flight.plot` draws it, :meth:`Flight.to_frame` gives a
pandas table, :meth:`Flight.save` / :meth:`Flight.load` write and read its file.

Flights imported from autopilot logs carry per-sample flight modes (``mode``,
``mode_names``) and drop masks (``drop``, :class:`pmol.io.Drop` reasons; ``kept``), and
are cut into tracked segments (:meth:`Flight.segments`, :meth:`Flight.select`): see the
docs page "Flights and their files".

Files
-----
:meth:`Flight.save` / :meth:`Flight.load` (or :func:`write_record` / :func:`read_record`)
write and read a flight as CSV or Parquet. They use Parquet
(needs ``pyarrow``, extra ``pmol[logs]``) when the path ends in ``.parquet``, CSV
otherwise. Both hold the columns :data:`COLUMNS`, and a record with modes also
``mode, drop_x, drop_y, drop_z`` (:data:`MODE_COLUMNS`, format version 2; a record
without them is written as version 1, byte for byte as before). The scalar fields
are kept as JSON (:func:`record_header`): in the Parquet schema metadata under the
key ``pmol-record`` (:data:`META_KEY`), and in CSV in a first comment line
``# pmol-record {json}`` (:data:`CSV_PREFIX`). Floats are written with 17
significant digits, so a CSV round trip is exact too (NaN is written ``nan``). A
plain CSV (or Parquet) file written by anyone with at least the columns
:data:`REQUIRED` (``t, ref_{x,y,z}, setpoint_{x,y,z}, pos_{x,y,z}``, s and m) can be
read. The file's ``ref_*`` columns are the flight's ``route``; ``measured`` and ``model``
are not written (a file holds ``pos``: write the measured positions as ``pos`` to keep
them). To bring in any other table (a motion-capture log, a
Crazyflie log) use :func:`pmol.io.logs.import_csv` with a column map.

Checks
------
Every field is checked at construction (:func:`_validate_record`); ``shift`` must equal
``setpoint - route`` within :data:`SHIFT_ATOL`, ``t`` be uniform within
:data:`~pmol.validate.TIME_RTOL`.
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple

import numpy as np

from pmol.errors import InputError, OptionalDependencyError
from pmol.io._atomic import atomic_path
from pmol.io._segments import Drop, Segment, drop_counts, find_segments
from pmol.results import frame
from pmol.validate import AXES, sample_period, uniform_times

# -- the file layout -------------------------------------------------------------------
#: The (N, 3) signals of a flight as its file names them (column prefix, attribute),
#: in the order their columns are written: the file's ``ref_*`` columns hold the route.
GROUPS = (("ref", "route"), ("setpoint", "setpoint"), ("pos", "pos"), ("shift", "shift"))
#: Column names of a record file, in the order they are written.
COLUMNS: tuple[str, ...] = ("t",) + tuple(f"{g}_{a}" for g, _ in GROUPS for a in AXES)
#: Extra columns of a record with flight modes (format version 2).
MODE_COLUMNS: tuple[str, ...] = ("mode",) + tuple(f"drop_{a}" for a in AXES)
REQUIRED = ("t",) + tuple(f"{g}_{a}" for g in ("ref", "setpoint", "pos") for a in AXES)
META_KEY = "pmol-record"
CSV_PREFIX = "# pmol-record "
#: Newest file format: 1 = the columns COLUMNS; 2 = also MODE_COLUMNS and ``mode_names``.
FORMAT_VERSION = 2


def record_columns(rec: Flight) -> dict[str, np.ndarray]:
    """The flight as named columns: :data:`COLUMNS` (1-D float64 views), then
    :data:`MODE_COLUMNS` (int64) for a flight with modes (missing ones: -1 / 0)."""
    cols = {"t": rec.t}
    for g, attr in GROUPS:
        a = getattr(rec, attr)
        for j, ax in enumerate(AXES):
            cols[f"{g}_{ax}"] = a[:, j]
    if rec.has_modes:
        cols["mode"] = rec.modes()
        drop = rec.drop if rec.drop is not None else np.zeros((rec.n_samples, 3), np.int64)
        for j, ax in enumerate(AXES):
            cols[f"drop_{ax}"] = drop[:, j]
    return cols


def record_header(rec: Flight) -> dict:
    """The non-array fields as the JSON-able dict stored in files."""
    head = {
        "format": META_KEY,
        "version": 2 if rec.has_modes else 1,
        "vehicle": rec.vehicle,
        "dt": rec.dt,
        "scale": rec.scale.tolist(),
        "start": rec.start.tolist(),
        "origin": rec.origin.tolist(),
        "meta": rec.meta,
    }
    if rec.has_modes:
        head["mode_names"] = {str(k): v for k, v in rec.mode_names.items()}
    return head


# -- checks ----------------------------------------------------------------------------
#: ``shift`` must equal ``setpoint - route`` to this many metres per metre of
#: the largest coordinate (at least 1 m): float round-off only.
SHIFT_ATOL = 1e-9
_ALL_DROPS = sum(int(d) for d in Drop)


def _row(i: int) -> str:
    return f"row {i}"


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


def _as_float_array(value: Any, where: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(where, "an array of numbers", type(value).__name__) from exc
    if a.shape != shape:
        want = "(" + ", ".join(str(s) for s in shape) + (",)" if len(shape) == 1 else ")")
        raise InputError(where, f"shape {want}", a.shape)
    return a


def _check_finite(
    a: np.ndarray,
    name: str,
    where: str,
    row: Callable[[int], str],
    allowed: np.ndarray | None = None,
) -> None:
    """Raise an InputError naming the column and first row of a non-finite value.

    ``allowed`` (same shape as ``a``) marks entries that may be NaN (dropped samples).
    """
    bad = ~np.isfinite(a)
    if allowed is not None:
        bad &= ~allowed
    if not bad.any():
        return
    i, j = np.argwhere(bad)[0] if a.ndim == 2 else (int(np.flatnonzero(bad)[0]), None)
    col = name if j is None else f"{name}_{AXES[j]}"
    value = a[i] if j is None else a[i, j]
    what = "finite values" if allowed is None else "finite values on samples that are kept"
    raise InputError(f"{where}column {col!r}", what, f"{value} at {row(int(i))}")


#: one rule for uniform sampling (:func:`pmol.validate.uniform_times`)
_check_time = uniform_times


def _check_meta(meta: Any, where: str) -> dict:
    if not isinstance(meta, Mapping):
        raise InputError(where, "a dict", type(meta).__name__)
    try:
        text = json.dumps(dict(meta), allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise InputError(where, "a JSON-able dict (str keys, finite numbers)", str(exc)) from exc
    return json.loads(text)


def _check_mode_names(value: Any, where: str) -> dict[int, str]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise InputError(where, "a dict {mode code: name}", type(value).__name__)
    out = {}
    for k, v in value.items():
        try:
            code = int(k)
        except (TypeError, ValueError):
            raise InputError(where, "integer mode codes", k) from None
        if not isinstance(v, str):
            raise InputError(f"{where}[{code}]", "a mode name (str)", v)
        out[code] = v
    return dict(sorted(out.items()))


def _as_int_array(value: Any, where: str, shape: tuple[int, ...], lo: int, hi: int) -> np.ndarray:
    a = _as_float_array(value, where, shape)
    if not np.all(np.isfinite(a)) or np.any(a != np.round(a)) or a.min() < lo or a.max() > hi:
        bad = np.flatnonzero(~(np.isfinite(a) & (a == np.round(a)) & (a >= lo) & (a <= hi)))
        found = a.ravel()[bad[0]] if bad.size else None
        raise InputError(where, f"integers in {lo}..{hi}", found)
    return a.astype(np.int64)


def _validate_record(rec: Flight, *, where: str, row: Callable[[int], str]) -> None:
    """Coerce and check every field of ``rec`` (called by ``__post_init__``)."""
    set_ = object.__setattr__
    if not isinstance(rec.vehicle, str) or not rec.vehicle.strip():
        raise InputError(f"{where}vehicle", "a non-empty name", rec.vehicle)
    t = np.asarray(rec.t, dtype=np.float64)
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"{where}t", "shape (N,) with N >= 2", t.shape)
    n = t.size
    _check_finite(t, "t", where, row)
    mode = None
    if rec.mode is not None:
        mode = _as_int_array(rec.mode, f"{where}mode", (n,), -1, 2**31 - 1)
    drop, allowed = None, None
    if rec.drop is not None:
        drop = _as_int_array(rec.drop, f"{where}drop", (n, 3), 0, _ALL_DROPS)
        allowed = drop != 0
    arrays = {}
    for g, attr in GROUPS:
        a = _as_float_array(getattr(rec, attr), f"{where}{attr}", (n, 3))
        _check_finite(a, g, where, row, allowed)
        arrays[attr] = a
    measured = None
    if rec.measured is not None:
        measured = _as_float_array(rec.measured, f"{where}measured", (n, 3))
        _check_finite(measured, "measured", where, row, allowed)
    dt = rec.dt
    if isinstance(dt, (np.floating, np.integer)):
        dt = float(dt)
    dt = sample_period(f"{where}dt", dt)
    _check_time(t, float(dt), where, row)
    finite = {g: np.isfinite(a) for g, a in arrays.items()}
    both = finite["setpoint"] & finite["route"]
    if np.any(finite["shift"] != both):
        i, j = np.argwhere(finite["shift"] != both)[0]
        raise InputError(
            f"{where}shift",
            "shift = setpoint - route (NaN exactly where setpoint or route is NaN)",
            f"{arrays['shift'][i, j]} in 'shift_{AXES[j]}' at {row(int(i))}",
        )
    big = max(
        float(np.max(np.abs(arrays["setpoint"]), initial=0.0, where=finite["setpoint"])),
        float(np.max(np.abs(arrays["route"]), initial=0.0, where=finite["route"])),
    )
    scale_ref = max(1.0, big)
    err = np.where(both, np.abs(arrays["shift"] - (arrays["setpoint"] - arrays["route"])), 0.0)
    if err.max() > SHIFT_ATOL * scale_ref:
        i, j = np.unravel_index(int(np.argmax(err)), err.shape)
        raise InputError(
            f"{where}shift",
            "shift = setpoint - route",
            f"a difference of {err[i, j]:.3g} m in 'shift_{AXES[j]}' at {row(int(i))}",
        )
    vec = {}
    kept_rows = np.flatnonzero(np.isfinite(arrays["route"]).all(axis=1))
    r0 = arrays["route"][kept_rows[0]] if kept_rows.size else np.zeros(3)
    for name, default in (("scale", np.ones(3)), ("start", r0), ("origin", r0)):
        value = getattr(rec, name)
        v = default if value is None else _as_float_array(value, f"{where}{name}", (3,))
        if not np.all(np.isfinite(v)):
            raise InputError(f"{where}{name}", "3 finite numbers", v.tolist())
        vec[name] = v
    if np.any(vec["scale"] == 0):
        raise InputError(f"{where}scale", "non-zero factors", vec["scale"].tolist())
    meta = _check_meta(rec.meta, f"{where}meta")
    names = _check_mode_names(rec.mode_names, f"{where}mode_names")
    model_dt = getattr(rec.model, "dt", None)
    if model_dt is not None and not np.isclose(float(model_dt), float(dt), rtol=1e-9):
        raise InputError(f"{where}model.dt", f"the flight's dt = {dt} s", model_dt)
    set_(rec, "t", _frozen(t))
    for g, a in arrays.items():
        set_(rec, g, _frozen(a))
    set_(rec, "measured", rec.pos if measured is None else _frozen(measured))
    for name, v in vec.items():
        set_(rec, name, _frozen(v))
    for name, v in (("mode", mode), ("drop", drop)):
        if v is not None:
            v = v.copy()
            v.setflags(write=False)
        set_(rec, name, v)
    set_(rec, "dt", float(dt))
    set_(rec, "vehicle", rec.vehicle)
    set_(rec, "meta", meta)
    set_(rec, "mode_names", names)


class Deviation(NamedTuple):
    """Signals of a flight relative to its first sample (see :meth:`Flight.deviation`)."""

    route: np.ndarray
    setpoint: np.ndarray
    pos: np.ndarray


#: the fields of a :class:`Flight`, in order
_FIELDS = (
    "t", "route", "setpoint", "pos", "shift", "vehicle", "dt", "scale", "start", "origin",
    "meta", "mode", "drop", "mode_names", "measured", "model",
)  # fmt: skip


@dataclass(frozen=True, eq=False)
class Flight:
    """One flight on a uniform time grid (immutable; arrays are read-only copies).

    Every flight is one: simulated (:func:`pmol.fly`, a scenario's flights, ILC trials),
    imported from a log (:func:`pmol.load_flight`), or recorded live.

    Parameters
    ----------
    t
        (N,) s, strictly increasing, uniform: every step and every
        ``t[k] - t[0] - k dt`` within :data:`TIME_RTOL` ``* dt``; N >= 2.
    route
        (N, 3) m, the route (x, y, z): what the vehicle was meant to fly.
    setpoint
        (N, 3) m, the commanded position, ``route + shift``.
    pos
        (N, 3) m, the position (true for a simulated flight, measured for real data).
    shift
        (N, 3) m, ``setpoint - route`` (checked to :data:`SHIFT_ATOL` m per metre).
    vehicle
        Name of the vehicle, non-empty.
    dt
        Sample period (s), consistent with ``t``.
    scale, start, origin
        (3,) route transform: ``route = start + diag(scale) (r - origin)`` for
        the nominal route ``r``. Defaults: ones, ``route[0]``, ``route[0]``.
        ``scale`` must be finite and non-zero.
    meta
        Free JSON-able dict (source file, import report, ...); stored as a
        deep copy. ``meta["flight"]`` names the flight in a run (:attr:`label`).
    mode
        (N,) integer flight-mode codes (-1 unknown), or None (no mode known).
    drop
        (N, 3) integer :class:`Drop` masks per ENU axis (0 = kept), or None
        (every sample kept). Where non-zero, the signals of that axis may
        be NaN; where zero they must be finite.
    mode_names
        {code: name} of the flight modes.
    measured
        (N, 3) m, the positions as a learner received them (with sensor noise);
        ``None``: ``pos``.
    model
        The :class:`~pmol.models.VehicleModel` that flew it (simulated flights), or
        ``None`` (real data, or a simulator without a linear model); its ``dt`` must
        be the flight's.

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
    route: np.ndarray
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
    measured: np.ndarray | None = None
    model: Any = None

    def __post_init__(self) -> None:
        _validate_record(self, where="", row=_row)

    # ----------------------------------------------------------------- build
    @classmethod
    def from_arrays(
        cls,
        *,
        route: Any,
        pos: Any,
        setpoint: Any | None = None,
        shift: Any | None = None,
        t: Any | None = None,
        dt: float | None = None,
        t0: float = 0.0,
        **fields: Any,
    ) -> Flight:
        """Build a flight, filling what can be derived.

        Parameters
        ----------
        route, pos
            (N, 3) m.
        setpoint, shift
            (N, 3) m; give either (the other is derived: ``setpoint = route +
            shift``, ``shift = setpoint - route``), both (checked), or neither
            (``shift = 0``, the setpoint is the route).
        t, dt, t0
            Give ``t`` (s; ``dt`` is inferred as ``(t[-1] - t[0]) / (N - 1)``
            if not given) or ``dt`` (s; then ``t = t0 + k dt``).
        **fields
            The other fields of :class:`Flight` (``vehicle``, default
            ``"vehicle"``; ``scale``, ``start``, ``origin``, ``meta``, ``mode``, ``drop``,
            ``mode_names``, ``measured``, ``model``).
        """
        route = np.asarray(route, dtype=np.float64)
        if route.ndim != 2 or route.shape[1] != 3:
            raise InputError("route", "shape (N, 3)", route.shape)
        n = route.shape[0]
        if setpoint is None and shift is None:
            shift = np.zeros_like(route)
        if setpoint is None:
            shift = _as_float_array(shift, "shift", (n, 3))
            setpoint = route + shift
        elif shift is None:
            setpoint = _as_float_array(setpoint, "setpoint", (n, 3))
            shift = setpoint - route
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
        fields.setdefault("vehicle", "vehicle")
        fields["meta"] = dict(fields.get("meta") or {})
        fields["mode_names"] = dict(fields.get("mode_names") or {})
        return cls(
            t=t, route=route, setpoint=setpoint, pos=pos, shift=shift, dt=float(dt), **fields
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

    @property
    def label(self) -> str:
        """The flight's name in a run (``meta["flight"]``: ``"target"``, ``"source0"``,
        ...), else the vehicle's."""
        return str(self.meta.get("flight", self.vehicle))

    @property
    def error(self) -> np.ndarray:
        """``route - pos`` (N, 3) m: how far the vehicle was behind its route."""
        return self.route - self.pos

    @property
    def measured_error(self) -> np.ndarray:
        """``route - measured`` (N, 3) m: the error as a learner sees it (its ``h``)."""
        return self.route - self.measured

    @property
    def rms_error(self) -> np.ndarray:
        """(3,) m: the RMS of :attr:`error` per axis, over the samples kept on that axis
        (NaN on an axis without any)."""
        e2 = np.where(self.kept, self.error, np.nan) ** 2
        n = np.sum(np.isfinite(e2), axis=0)
        total = np.nansum(e2, axis=0)
        return np.sqrt(np.divide(total, n, out=np.full(3, np.nan), where=n > 0))

    def equals(self, other: Flight) -> bool:
        """True when every field of ``other`` is bit-identical to this one's (NaN equals
        NaN; the same ``model`` object, or none on both)."""
        if not isinstance(other, Flight):
            return False
        arrays = ("t", "route", "setpoint", "pos", "shift", "scale", "start", "origin")

        def same(a, b) -> bool:
            if a is None or b is None:
                return a is None and b is None
            return bool(np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))

        return (
            all(same(getattr(self, f), getattr(other, f)) for f in arrays)
            and same(self.measured, other.measured)
            and same(self.mode, other.mode)
            and same(self.drop, other.drop)
            and self.mode_names == other.mode_names
            and self.vehicle == other.vehicle
            and self.dt == other.dt
            and self.meta == other.meta
            and self.model is other.model
        )

    # -------------------------------------------------------- modes, segments
    @property
    def has_modes(self) -> bool:
        """True when the flight carries flight modes or drop masks (file format 2)."""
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
            In time order; a complete flight without modes gives one segment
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

    def select(self, segment: Segment | slice | tuple[int, int]) -> Flight:
        """The samples of ``segment`` (or ``(start, stop)`` indices) as a flight (at least 2)."""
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
    def deviation(self, *, pos_about: Literal["own", "route"] = "own") -> Deviation:
        """Signals as deviations from the first sample, for identification/learning.

        Returns
        -------
        Deviation
            ``route - route[0]``, ``setpoint - route[0]`` and, with
            ``pos_about="own"`` (default) ``pos - pos[0]``, with
            ``pos_about="route"`` ``pos - route[0]``; each (N, 3) m. Subtracting
            ``pos[0]`` removes a constant offset of the position estimate at
            the start (the vehicle is taken to be at rest on its route there);
            ``"route"`` keeps that initial tracking error in the signal.
            ``setpoint - route[0]`` equals ``(route - route[0]) + shift``. On a
            flight with dropped samples, take a segment first (:meth:`select`).
        """
        r0 = self.route[0]
        if pos_about == "own":
            p0 = self.pos[0]
        elif pos_about == "route":
            p0 = r0
        else:
            raise InputError("pos_about", "'own' or 'route'", pos_about)
        return Deviation(route=self.route - r0, setpoint=self.setpoint - r0, pos=self.pos - p0)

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

    def with_shift(self, shift: Any) -> Flight:
        """A copy commanding ``setpoint = route + shift`` (pos kept as it is)."""
        shift = _as_float_array(shift, "shift", self.route.shape)
        return self._replace(setpoint=self.route + shift, shift=shift)

    def with_route(self, route: Any) -> Flight:
        """A copy with route ``route`` and the same setpoint: ``shift = setpoint - route``."""
        route = _as_float_array(route, "route", self.route.shape)
        return self._replace(route=route, shift=self.setpoint - route)

    def window(self, t_start: float, t_stop: float) -> Flight:
        """The samples with ``t_start <= t <= t_stop`` (s); at least 2."""
        keep = (self.t >= t_start) & (self.t <= t_stop)
        if keep.sum() < 2:
            raise InputError("window", "at least 2 samples", int(keep.sum()))
        return self._take(keep)

    def _take(self, index: Any) -> Flight:
        names = ("t", "route", "setpoint", "pos", "shift", "measured", "mode", "drop")
        fields = {f: getattr(self, f)[index] for f in names if getattr(self, f) is not None}
        return self._replace(**fields)

    def _replace(self, **changes: Any) -> Flight:
        fields = {f: getattr(self, f) for f in _FIELDS}
        if fields["measured"] is self.pos:  # measured defaults to pos: keep it so
            fields["measured"] = None
        fields.update(changes)
        return Flight(**fields)

    # ---------------------------------------------------------- tables, files
    def columns(self) -> dict[str, np.ndarray]:
        """The flight as named columns: :data:`COLUMNS` (1-D float64 views), then
        :data:`MODE_COLUMNS` (int64) for a flight with modes (missing ones: -1 / 0)."""
        return record_columns(self)

    def header(self) -> dict:
        """The non-array fields as the JSON-able dict stored in files."""
        return record_header(self)

    def to_frame(self):
        """A pandas DataFrame with the columns of :meth:`columns` (the file's columns:
        ``ref_*`` is the route); ``attrs`` holds :meth:`header`.

        Raises
        ------
        OptionalDependencyError
            If pandas is not installed (extra ``pmol[frame]``).
        """
        cols = {k: np.array(v) for k, v in self.columns().items()}
        return frame(cols, attrs=self.header(), what="Flight.to_frame")

    def save(self, path: str | os.PathLike) -> Path:
        """Write the flight's file (:func:`write_record`: CSV, or Parquet for ``.parquet``)."""
        return write_record(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike, *, vehicle: str | None = None) -> Flight:
        """Read a flight's file (:func:`read_record`)."""
        return read_record(path, vehicle=vehicle)

    def plot(self, compare: Flight | None = None, *, title: str | None = None):
        """A matplotlib figure: per axis the route and the position (left) and the error
        ``route - pos`` (right), with ``compare``'s position and error beside them.

        A figure that cannot be drawn is never an exception: the figure shows why, and a
        warning says so (:func:`pmol.results.safe_figure`).
        """
        from pmol.io._plot import flight_figure

        return flight_figure(self, compare, title)


# -- files -----------------------------------------------------------------------------
_CSV_CHUNK = 4096  # rows formatted per write


def _wanted(header: dict | None) -> tuple[str, ...]:
    """Columns read: the mode columns only from files pmol wrote as version 2."""
    if header is not None and header.get("version", 1) >= 2:
        return COLUMNS + MODE_COLUMNS
    return COLUMNS


# --------------------------------------------------------------------- write
def _is_parquet(path: Path) -> bool:
    return path.suffix.lower() == ".parquet"


def _import_pyarrow(purpose: str):
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise OptionalDependencyError("pyarrow", "logs", purpose) from exc
    return pa, pq


def _csv_chunks(data: np.ndarray) -> Iterator[str]:
    """Yield the data rows of a CSV file, a few thousand rows at a time (``%.17g``)."""
    for i in range(0, data.shape[0], _CSV_CHUNK):
        buf = io.StringIO()
        np.savetxt(buf, data[i : i + _CSV_CHUNK], fmt="%.17g", delimiter=",")
        yield buf.getvalue()


def write_record(record: Flight, path: str | os.PathLike) -> Path:
    """Write the flight ``record`` to ``path`` atomically; return the path.

    Parquet when ``path`` ends in ``.parquet`` (needs pyarrow), CSV otherwise.
    A failure part-way leaves any existing file at ``path`` untouched.

    Raises
    ------
    OptionalDependencyError
        For Parquet without pyarrow (extra ``pmol[logs]``); nothing is written.
    """
    if not isinstance(record, Flight):
        raise InputError("record", "a Flight", type(record).__name__)
    path = Path(path)
    header = json.dumps(record.header(), allow_nan=False, separators=(",", ":"))
    cols = record.columns()
    if _is_parquet(path):
        pa, pq = _import_pyarrow("writing Parquet records")
        arrays = {}
        for k, v in cols.items():
            v = np.ascontiguousarray(v)
            arrays[k] = pa.array(v.astype(np.int32) if k in MODE_COLUMNS else v)
        table = pa.table(arrays)
        table = table.replace_schema_metadata({META_KEY: header})
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
        return path
    names = list(cols)
    data = np.column_stack([np.asarray(cols[c], dtype=np.float64) for c in names])
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(CSV_PREFIX + header + "\n")
            fh.write(",".join(names) + "\n")
            for chunk in _csv_chunks(data):
                fh.write(chunk)
            fh.flush()
            os.fsync(fh.fileno())
    return path


# ---------------------------------------------------------------------- read
def read_record(path: str | os.PathLike, *, vehicle: str | None = None) -> Flight:
    """Read a flight written by :func:`write_record`, or a plain CSV/Parquet table.

    Parameters
    ----------
    path
        ``.parquet`` (needs pyarrow) or CSV (any other extension). A plain
        file needs the columns ``t`` (s, uniform), ``ref_{x,y,z}``,
        ``pos_{x,y,z}`` and ``setpoint_{x,y,z}`` or ``shift_{x,y,z}`` (m);
        names are case-insensitive, other columns are ignored. Then ``dt =
        (t[-1] - t[0]) / (N - 1)``, ``shift = setpoint - ref``, ``scale = 1``,
        ``start = origin = ref[0]`` and the vehicle is the file's stem.
        Optional columns ``mode`` and ``drop_{x,y,z}`` (all three) carry flight
        modes and drop masks; values may then be NaN where a sample is dropped.
    vehicle
        Overrides the vehicle name of the file.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    InputError
        For a missing column (named), a non-finite value (column and row,
        with the file line for CSV), times going backwards (row), non-uniform
        sampling (row, step found and dt expected), or a file that does not
        parse.
    """
    path = Path(path)
    if _is_parquet(path):
        cols, header, line_of, names = _read_parquet(path)
    else:
        cols, header, line_of, names = _read_csv(path)
    where = f"{path.name}: "

    def row(i: int) -> str:
        return f"row {i}" if line_of is None else f"row {i} (line {line_of(i)})"

    missing = [c for c in REQUIRED if c not in cols]
    if missing and all(f"shift_{a}" in cols for a in AXES):
        missing = [c for c in missing if not c.startswith("setpoint_")]
    if missing:
        raise InputError(
            f"{where}columns",
            "the columns " + ", ".join(REQUIRED) + " (setpoint_* may be replaced by shift_*)",
            f"no column {', '.join(missing)}; the file has {', '.join(names)}",
        )
    t = cols["t"]
    if t.size < 2:
        raise InputError(f"{where}rows", "at least 2 samples", int(t.size))
    _check_finite(t, "t", where, row)
    drop_cols = [f"drop_{a}" for a in AXES]
    has_drop = [c in cols for c in drop_cols]
    if any(has_drop) and not all(has_drop):
        raise InputError(
            f"{where}columns",
            "all of drop_x, drop_y, drop_z or none",
            f"only {', '.join(c for c, h in zip(drop_cols, has_drop, strict=True) if h)}",
        )
    drop = np.column_stack([cols[c] for c in drop_cols]) if all(has_drop) else None
    allowed = None
    if drop is not None:
        _check_finite(drop, "drop", where, row)
        allowed = drop != 0
    mode = cols.get("mode")
    if mode is not None:
        _check_finite(mode, "mode", where, row)
    groups = {}
    for g, attr in GROUPS:
        if all(f"{g}_{a}" in cols for a in AXES):
            groups[attr] = np.column_stack([cols[f"{g}_{a}"] for a in AXES])
            _check_finite(groups[attr], g, where, row, allowed)
    if "setpoint" not in groups:
        groups["setpoint"] = groups["route"] + groups["shift"]
    if "shift" not in groups:
        groups["shift"] = groups["setpoint"] - groups["route"]
    dt_file = header.get("dt") if header else None
    dt = _check_time(t, dt_file, where, row)
    if header is None:
        header = {}
    name = vehicle if vehicle is not None else header.get("vehicle", path.stem)
    rec_kwargs = dict(
        t=t,
        **groups,
        vehicle=name,
        dt=dt,
        scale=header.get("scale"),
        start=header.get("start"),
        origin=header.get("origin"),
        meta=header.get("meta", {}),
        mode=mode,
        drop=drop,
        mode_names=header.get("mode_names", {}),
    )
    try:
        return Flight(**rec_kwargs)
    except InputError as exc:
        raise InputError(f"{where}{exc.where}", exc.expected, exc.found) from exc


def _parse_header(text: str, where: str) -> dict:
    try:
        header = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(where, "valid JSON after '# pmol-record'", str(exc)) from exc
    if not isinstance(header, dict) or header.get("format", META_KEY) != META_KEY:
        raise InputError(where, "a pmol-record JSON object", type(header).__name__)
    version = header.get("version", FORMAT_VERSION)
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise InputError(where, f"format version <= {FORMAT_VERSION}", version, hint="upgrade pmol")
    return header


def _read_parquet(path: Path):
    pa, pq = _import_pyarrow("reading Parquet records")
    if not path.exists():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise InputError(f"{path.name}", "a Parquet file", str(exc)) from exc
    meta = table.schema.metadata or {}
    raw = meta.get(META_KEY.encode())
    header = _parse_header(raw.decode("utf-8"), f"{path.name}: metadata") if raw else None
    cols = {}
    for name in table.column_names:
        key = name.strip().lower()
        if key in cols:
            raise InputError(f"{path.name}: columns", "unique column names", name)
        if key in _wanted(header):
            try:
                cols[key] = table.column(name).to_numpy().astype(np.float64)
            except (pa.ArrowInvalid, ValueError, TypeError) as exc:
                raise InputError(f"{path.name}: column {key!r}", "numbers", str(exc)) from exc
    return cols, header, None, list(table.column_names)


def _read_csv(path: Path):
    with open(path, encoding="utf-8-sig", newline="") as fh:
        try:
            lines = fh.read().splitlines()
        except UnicodeDecodeError as exc:
            raise InputError(path.name, "a UTF-8 text (CSV) file", str(exc)) from exc
    header = None
    k = 0
    while k < len(lines) and (lines[k].lstrip().startswith("#") or not lines[k].strip()):
        if lines[k].startswith(CSV_PREFIX.rstrip()):
            header = _parse_header(
                lines[k][len(CSV_PREFIX.rstrip()) :], f"{path.name}: line {k + 1}"
            )
        k += 1
    if k >= len(lines):
        raise InputError(path.name, "a header line with the column names", "an empty file")
    names = [c.strip().lower() for c in lines[k].split(",")]
    dup = {c for c in names if names.count(c) > 1}
    if dup:
        raise InputError(f"{path.name}: line {k + 1}", "unique column names", sorted(dup))
    wanted = [(i, c) for i, c in enumerate(names) if c in _wanted(header)]
    body = [(n + 1, ln) for n, ln in enumerate(lines[k + 1 :], start=k + 1) if ln.strip()]
    line_numbers = np.array([n for n, _ in body], dtype=np.int64)
    usecols = [i for i, _ in wanted]
    data = None
    if body and usecols:
        try:
            data = np.loadtxt(
                [ln for _, ln in body],
                delimiter=",",
                usecols=usecols,
                ndmin=2,
                dtype=np.float64,
                comments=None,
            )
        except ValueError:
            data = _parse_slow(path, body, names, usecols)
    elif usecols:
        data = np.empty((0, len(usecols)))
    cols = {c: data[:, j] for j, (_, c) in enumerate(wanted)} if data is not None else {}
    return cols, header, lambda i: int(line_numbers[i]), names


def _parse_slow(path: Path, body: list[tuple[int, str]], names: list[str], usecols: list[int]):
    """Parse line by line to report exactly where a value does not parse."""
    out = np.empty((len(body), len(usecols)))
    for r, (lineno, ln) in enumerate(body):
        cells = ln.split(",")
        if len(cells) != len(names):
            raise InputError(
                f"{path.name}: line {lineno}", f"{len(names)} comma-separated values", len(cells)
            )
        for j, i in enumerate(usecols):
            cell = cells[i].strip()
            try:
                out[r, j] = float(cell)
            except ValueError:
                raise InputError(
                    f"{path.name}: line {lineno}, column {names[i]!r}",
                    "a number" if cell else "a value (the cell is empty)",
                    cell,
                ) from None
    return out
