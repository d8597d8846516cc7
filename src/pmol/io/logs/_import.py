"""What every log reader shares: its options, the record it builds, and the report.

* :class:`ImportOptions`: what an import takes (grid, gaps, record fields, and the
  options of one format);
* :class:`LogFacts`: what a reader found besides its streams (modes, firmware, fields);
* :func:`finish_import`: the record and its :class:`ImportReport` from a resampled log
  (:class:`~pmol.io.logs._resample.Grid`) and the facts; a :class:`LogImport`.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from pmol.errors import InputError
from pmol.io._record import Flight
from pmol.io._segments import Drop, Segment
from pmol.io.logs._resample import Gap, Grid, StreamStats
from pmol.results import frame, safe_figure
from pmol.validate import AXES, sample_period

FRAME = "ENU (x east, y north, z up), m"

#: The autopilot parameters a log's import keeps (``meta["import"]["notes"]["parameters"]``):
#: those that set the vehicle's flight envelope (:func:`pmol.limits.envelope_from_parameters`).
ENVELOPE_PARAMETERS = (
    "MPC_XY_VEL_MAX", "MPC_ACC_HOR_MAX", "MPC_TILTMAX_AIR", "MPC_XY_P",
    "WPNAV_SPEED", "WPNAV_ACCEL", "ANGLE_MAX", "PSC_POSXY_P",
)  # fmt: skip


class LogImportWarning(UserWarning):
    """An import went through but lost or could not check something (truncated log,
    missing topics or fields, assumptions made)."""


@dataclass(frozen=True)
class ModeSpan:
    """A flight mode as the log reports it: from ``start`` to ``end`` (s)."""

    start: float
    end: float
    mode: int
    name: str

    def to_dict(self) -> dict:
        """JSON-able form."""
        return {"start": self.start, "end": self.end, "mode": self.mode, "name": self.name}


@dataclass(frozen=True, eq=False)
class ImportReport:
    """How a log became a flight (:class:`pmol.Result`: ``ok`` when some samples were
    position tracking; its figure shows the tracked segments).

    Attributes
    ----------
    source, format
        The file and its format (``"ulog"``, ``"dataflash"``, ``"tlog"``, ``"csv"``).
    firmware
        Autopilot and version as the log states it ("" when unknown).
    streams
        :class:`~pmol.io.logs.StreamStats` of every stream read (setpoints, positions).
    setpoint_choice
        Which setpoint source was used and why.
    fields
        Per ENU axis: ``{"setpoint": "topic.field", "position": "topic.field"}``.
    dt, dt_source
        The grid period (s) and where it came from.
    span
        (first, last) grid time (s since the log's start).
    gaps
        Every interval longer than the bridged maximum, per stream.
    modes
        The flight modes over the record, as logged (:class:`ModeSpan`).
    segments
        The record's segments (:meth:`Flight.segments`).
    drops
        Per axis: samples kept and samples per :class:`~pmol.io.Drop` reason.
    n_samples, n_interpolated
        Samples of the record; position samples bridged across missing raw samples.
    max_time_offset
        Largest distance (s) from a kept grid time to the nearest raw position sample.
    warnings
        What went wrong or was assumed; also issued as :class:`LogImportWarning`.
    file_bytes, intact_bytes
        Size of the file and of the part that parsed (equal for an intact log).
    notes
        Format-specific facts (logger dropouts, bad packets, ...).
    window
        The flying window kept (:meth:`pmol.io.FlyingWindow.to_dict`: its span, what
        was cut and why), or None when the whole log is kept.
    """

    source: str
    format: str
    firmware: str
    streams: tuple[StreamStats, ...]
    setpoint_choice: str
    fields: dict[str, dict[str, str]]
    dt: float
    dt_source: str
    span: tuple[float, float]
    gaps: tuple[Gap, ...]
    modes: tuple[ModeSpan, ...]
    segments: tuple[Segment, ...]
    drops: dict[str, dict[str, int]]
    n_samples: int
    n_interpolated: int
    max_time_offset: float
    warnings: tuple[str, ...] = ()
    file_bytes: int | None = None
    intact_bytes: int | None = None
    notes: dict[str, Any] = field(default_factory=dict)
    frame: str = FRAME
    window: dict | None = None

    @property
    def ok(self) -> bool:
        """True when some samples were position tracking (:attr:`segments`)."""
        return bool(self.segments)

    @property
    def message(self) -> str:
        """One line: the log, its samples and segments, or why there is nothing to use."""
        what = f"{Path(str(self.source)).name} ({self.format}): {self.n_samples} samples at "
        what += f"{self.dt:g} s"
        if not self.ok:
            return f"{what}; no segment where the position loop tracked its setpoint"
        return f"{what}, {len(self.segments)} tracked segment(s), {len(self.warnings)} warning(s)"

    def plot(self):
        """The tracked segments per axis over the log's time (a figure that cannot be
        drawn shows why)."""
        return safe_figure(self._figure, "the figure of the import report")

    def _figure(self):
        from matplotlib.figure import Figure

        fig = Figure(figsize=(7.0, 2.6), layout="constrained")
        ax = fig.add_subplot()
        for seg in self.segments:
            for ax_name in seg.axes:
                i = AXES.index(ax_name)
                ax.plot([seg.t_start, seg.t_end], [i, i], lw=6, solid_capstyle="butt",
                        color="#1f5fbf")  # fmt: skip
        ax.set_yticks(range(3), list(AXES))
        ax.set_xlim(*self.span)
        ax.set_xlabel("t (s)")
        ax.set_title(self.message, fontsize=8)
        return fig

    def to_frame(self):
        """One row per tracked segment (start, stop, times, mode, axes)."""
        rows = [s.to_dict() for s in self.segments]
        keys = list(rows[0]) if rows else ["start", "stop", "t_start", "t_end", "mode", "axes"]
        return frame({k: [r.get(k) for r in rows] for k in keys}, what="ImportReport.to_frame")

    def stream(self, role: str) -> StreamStats:
        """The first stream of ``role`` (``"setpoint"`` or ``"position"``)."""
        return next(s for s in self.streams if s.role == role)

    @property
    def setpoint(self) -> StreamStats:
        """Stats of the (first) setpoint stream."""
        return self.stream("setpoint")

    @property
    def position(self) -> StreamStats:
        """Stats of the (first) position stream."""
        return self.stream("position")

    def to_dict(self) -> dict:
        """A JSON-able summary (kept in ``record.meta["import"]``)."""
        return {
            "source": self.source,
            "format": self.format,
            "firmware": self.firmware,
            "frame": self.frame,
            "streams": [s.to_dict() for s in self.streams],
            "setpoint_choice": self.setpoint_choice,
            "fields": self.fields,
            "dt": self.dt,
            "dt_source": self.dt_source,
            "span": list(self.span),
            "n_samples": self.n_samples,
            "n_interpolated": self.n_interpolated,
            "max_time_offset_s": self.max_time_offset,
            "gaps": [g.to_dict() for g in self.gaps],
            "modes": [m.to_dict() for m in self.modes],
            "segments": [s.to_dict() for s in self.segments],
            "drops": self.drops,
            "warnings": list(self.warnings),
            "file_bytes": self.file_bytes,
            "intact_bytes": self.intact_bytes,
            "notes": self.notes,
            "window": self.window,
        }

    def summary(self) -> str:
        """A few lines for people."""
        fw = f", {self.firmware}" if self.firmware else ""
        lines = [f"source      {self.source} ({self.format}{fw})"]
        if (
            self.intact_bytes is not None
            and self.file_bytes
            and self.intact_bytes < self.file_bytes
        ):
            lines.append(f"intact      {self.intact_bytes:,} of {self.file_bytes:,} bytes")
        for s in self.streams:
            miss = f", {s.n_missing} NaN/invalid" if s.n_missing else ""
            bad = f", {s.n_dropped} bad times" if s.n_dropped else ""
            lines.append(
                f"{s.role:<11} {s.name}: {s.n_used}/{s.n_raw} samples{bad}{miss}, "
                f"{s.rate:.3g} Hz (median period {s.period:.4g} s)"
            )
        lines.append(f"chosen      {self.setpoint_choice}")
        for ax in AXES:
            f = self.fields.get(ax)
            if f:
                lines.append(f"axis {ax}      setpoint {f['setpoint']}, position {f['position']}")
        lines.append(f"dt          {self.dt:.6g} s ({self.dt_source}); frame {self.frame}")
        lines.append(
            f"span        {self.span[0]:.3f} .. {self.span[1]:.3f} s, {self.n_samples} samples; "
            f"{self.n_interpolated} positions interpolated across missing samples, nothing "
            "across gaps"
        )
        if "timing" in self.notes:
            lines.append(f"timing      {self.notes['timing']}")
        if "alignment" in self.notes:
            lines.append(f"aligned     {self.notes['alignment']}")
        if "position_source" in self.notes:
            lines.append(f"position    {self.notes['position_source']}")
        w = self.window
        if w is None:
            lines.append("window      none: the whole log is kept")
        else:
            how = {"found": "found in the data", "given": "given (--window)"}.get(w["source"], "")
            ground = f"; ground {w['ground_m']:.3f} m" if w.get("ground_m") is not None else ""
            lines.append(
                f"window      {w['t_start']:.2f} .. {w['t_end']:.2f} s ({how}{ground}); cut:"
            )
            for c in w["cuts"]:
                lines.append(
                    f"            {c['t_start']:8.2f} .. {c['t_end']:8.2f} s  {c['reason']}"
                )
        if self.modes:
            txt = ", ".join(f"{m.name} {m.start:.1f}-{m.end:.1f}" for m in self.modes)
            lines.append(f"modes       {txt} s")
        if self.segments:
            lines.append(f"segments    {len(self.segments)} where the position loop tracked:")
            for s in self.segments:
                lines.append(
                    f"            {s.t_start:8.2f} .. {s.t_end:8.2f} s  {s.mode_name:<12} "
                    f"axes {''.join(s.axes)}  ({s.n_samples} samples)"
                )
        else:
            lines.append("segments    none: no sample where the position loop tracked a setpoint")
        for ax in AXES:
            d = self.drops.get(ax, {})
            why = ", ".join(f"{k} {v}" for k, v in d.items() if k != "kept")
            lines.append(
                f"dropped {ax}   {self.n_samples - d.get('kept', 0)}" + (f" ({why})" if why else "")
            )
        if self.gaps:
            lines.append(f"gaps        {len(self.gaps)} longer than the bridged maximum:")
            for g in self.gaps[:12]:
                lines.append(
                    f"            {g.topic}: {g.start:.3f} .. {g.end:.3f} s ({g.length:.3f} s)"
                )
            if len(self.gaps) > 12:
                lines.append(f"            ... and {len(self.gaps) - 12} more")
        else:
            lines.append("gaps        none")
        for w in self.warnings:
            lines.append(f"warning     {w}")
        return "\n".join(lines)


@dataclass(frozen=True)
class LogImport:
    """Result of an import: the flight and how it was made (:class:`pmol.Result`).

    ``ok`` when the flight has at least one segment where the position loop tracked
    its setpoint (something to identify or learn from); ``warnings`` are the report's.
    """

    flight: Flight
    report: ImportReport

    @property
    def dt(self) -> float:
        """The flight's grid period (s)."""
        return self.flight.dt

    @property
    def warnings(self) -> tuple[str, ...]:
        """What the import lost or assumed (the report's warnings)."""
        return tuple(self.report.warnings)

    @property
    def ok(self) -> bool:
        """True when some samples were position tracking (:attr:`ImportReport.ok`)."""
        return self.report.ok

    @property
    def message(self) -> str:
        """The report's one line (:attr:`ImportReport.message`)."""
        return self.report.message

    def plot(self, **kwargs: Any):
        """The flight's figure (:meth:`pmol.Flight.plot`)."""
        return self.flight.plot(**kwargs)

    def to_frame(self):
        """The flight's table (:meth:`pmol.Flight.to_frame`)."""
        return self.flight.to_frame()


def mode_spans(
    t: np.ndarray, codes: np.ndarray, names: dict[int, str], lo: float, hi: float
) -> tuple[ModeSpan, ...]:
    """Mode changes (times ``t``, codes) as spans clipped to ``[lo, hi]``."""
    t = np.asarray(t, dtype=np.float64)
    codes = np.asarray(codes, dtype=np.int64)
    if t.size == 0:
        return ()
    order = np.argsort(t, kind="stable")
    t, codes = t[order], codes[order]
    keep = np.ones(t.size, dtype=bool)
    keep[1:] = codes[1:] != codes[:-1]
    t, codes = t[keep], codes[keep]
    ends = np.append(t[1:], np.inf)
    out = []
    for a, b, c in zip(t, ends, codes, strict=True):
        a, b = max(float(a), lo), min(float(b), hi)
        if b > a or (b == a and a == lo):
            out.append(ModeSpan(a, b, int(c), names.get(int(c), f"mode {int(c)}")))
    if out and t[0] > lo:
        out.insert(0, ModeSpan(lo, min(float(t[0]), hi), -1, "unknown"))
    return tuple(out)


@dataclass(frozen=True)
class ImportOptions:
    """What an import takes, for every log format (:func:`~pmol.io.import_log`).

    Attributes
    ----------
    dt
        Grid period (s). Default: the position stream's typical period (mean of its
        regular intervals, rounded to 3 significant digits).
    max_gap
        Longest interval (s) between two samples of a stream that is bridged.
        Default: 3 x that stream's median period.
    on_gap
        ``"mark"`` (default): keep the whole flight, samples in gaps dropped (``GAP``);
        ``"cut"``: keep the longest gap-free span; ``"raise"``: InputError.
    ref
        The route as a function of ``t`` (s since log start) returning (N, 3) ENU m;
        default: the setpoint itself (``shift = 0``), or a CSV's ``ref_*`` columns.
    vehicle, scale, start, origin
        Record fields (:class:`~pmol.io.Flight`); ``vehicle`` defaults to the
        file's stem.
    window, flying_window
        The part of the log kept: ``window=(t0, t1)`` (s since the log's start; None
        for either end: the log's) overrides; else, with ``flying_window`` true, the
        flying window found in the data (:func:`~pmol.io.flying_window`: off the
        ground, after the take-off step, before the landing); false: the whole log;
        None (default): the reader's choice (:attr:`LogFacts.window_default`: found
        for CSV, Crazyflie logs and ROS bags; not for autopilot logs, whose flight
        modes mark the samples).
    setpoint_topic
        PX4 ULog: ``"auto"`` or one of ``SETPOINT_TOPICS``
        (:func:`~pmol.io.logs.import_ulog`). ROS bag: the setpoint topic (required).
    require_valid
        PX4 ULog only: treat positions flagged ``xy_valid``/``z_valid`` false as invalid.
    pos_topic, ref_topic, child_frame, stamps
        ROS bag only (:func:`~pmol.io.logs.import_rosbag`): the position topic
        (required), the route's topic (default: the setpoint), the child frame of a TF
        topic, and the times used: ``"header"`` stamps or ``"record"`` (receive) times.
    columns, time_unit, length_unit, frame, delimiter
        CSV only (:func:`~pmol.io.logs.import_csv`; ``columns`` is required there): the
        column map (a dict or ``"key=column,..."``), the units of the time and length
        columns, the file's axes frame (``"enu"`` or ``"ned"``) and the cell separator.
    """

    dt: float | None = None
    max_gap: float | None = None
    on_gap: Literal["mark", "cut", "raise"] = "mark"
    ref: Callable[[np.ndarray], np.ndarray] | None = None
    vehicle: str | None = None
    scale: Any = None
    start: Any = None
    origin: Any = None
    window: tuple[float | None, float | None] | None = None
    flying_window: bool | None = None
    setpoint_topic: str = "auto"
    require_valid: bool = True
    pos_topic: str | None = None
    ref_topic: str | None = None
    child_frame: str | None = None
    stamps: str = "header"
    columns: Mapping[str, str] | str | None = None
    time_unit: str = "s"
    length_unit: str = "m"
    frame: str = "enu"
    delimiter: str = ","

    def __post_init__(self) -> None:
        if self.dt is not None:
            object.__setattr__(self, "dt", sample_period("dt", self.dt))
        gap = self.max_gap
        if gap is not None and not (
            isinstance(gap, (int, float)) and math.isfinite(gap) and gap > 0
        ):
            raise InputError("max_gap", "a finite duration > 0 s", gap)
        if self.on_gap not in ("mark", "cut", "raise"):
            raise InputError("on_gap", "'mark', 'cut' or 'raise'", self.on_gap)
        if self.stamps not in ("header", "record"):
            raise InputError("--time", "'header' or 'record'", self.stamps)
        if self.window is not None:
            w = tuple(self.window)
            ok = len(w) == 2 and all(
                v is None or (isinstance(v, (int, float)) and math.isfinite(v)) for v in w
            )
            if not ok or (w[0] is not None and w[1] is not None and not w[0] < w[1]):
                raise InputError("--window", "T0:T1 (s, T0 < T1; either may be empty)", w)
            object.__setattr__(self, "window", w)


@dataclass(frozen=True, eq=False)
class LogFacts:
    """What a reader found in a log besides its resampled streams, for the record and report.

    Attributes
    ----------
    source, fmt, firmware
        The file, its format name and the autopilot and version ("" when unknown).
    mode, mode_names, modes
        Per grid sample the flight mode code (-1 unknown), the names of the codes, and
        the mode spans as logged (:func:`mode_spans`).
    setpoint_choice, fields
        Which setpoint source was used and why; per ENU axis the setpoint and position
        fields read.
    warnings
        What went wrong or was assumed (issued as :class:`LogImportWarning`).
    file_bytes, intact_bytes, notes
        File size, size of the part that parsed, format-specific facts.
    default_vehicle
        The record's vehicle name when :attr:`ImportOptions.vehicle` is not given.
    route
        The route the log itself holds (a CSV's ``ref_*`` columns), used when
        :attr:`ImportOptions.ref` is not given.
    window_default
        Whether the import cuts the flying window unless told
        (:attr:`ImportOptions.flying_window` None): yes for logs that do not say where
        the vehicle flew (CSV, Crazyflie logs, ROS bags); no for autopilot logs, whose
        flight modes and drop reasons (``LANDED``, ``DISARMED``, ``NOT_POSITION_MODE``)
        already mark it per sample, and whose steps are often the excitation an
        identification needs.
    """

    source: str
    fmt: str
    firmware: str
    mode: np.ndarray
    mode_names: dict[int, str]
    modes: tuple[ModeSpan, ...]
    setpoint_choice: str
    fields: dict[str, dict[str, str]]
    warnings: list[str]
    file_bytes: int | None = None
    intact_bytes: int | None = None
    notes: dict | None = None
    default_vehicle: str = "vehicle"
    route: Callable[[np.ndarray], np.ndarray] | None = None
    window_default: bool = False


def _gap_span(grid: Grid, source: str, on_gap: str) -> slice:
    """The samples kept: all, or the longest run without a gap (``on_gap="cut"``)."""
    gap_rows = (grid.drop & int(Drop.GAP)).any(axis=1)
    if grid.gaps and on_gap == "raise":
        g = grid.gaps[0]
        raise InputError(
            f"{source}: {g.topic}",
            "no interval longer than max_gap",
            f"{len(grid.gaps)} gap(s), the first {g.start:.3f}..{g.end:.3f} s ({g.length:.3f} s)",
            hint="use on_gap='mark' (default) or 'cut', or a larger max_gap",
        )
    if on_gap != "cut" or not gap_rows.any():
        return slice(0, grid.t.size)
    # the longest run of samples without a gap on any axis
    m = np.concatenate([[False], ~gap_rows, [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    runs = list(zip(edges[::2], edges[1::2], strict=True))
    if not runs:
        raise InputError(f"{source}: data", "a gap-free span", "gaps everywhere")
    a, b = max(runs, key=lambda r: r[1] - r[0])
    if b - a < 2:
        raise InputError(f"{source}: data", "a gap-free span of at least 2 samples", b - a)
    return slice(int(a), int(b))


def finish_import(grid: Grid, facts: LogFacts, options: ImportOptions) -> LogImport:
    """Build the record and its report from a resampled log; issue the warnings."""
    source = facts.source
    drop = np.asarray(grid.drop, dtype=np.int64)
    sl = _gap_span(grid, source, options.on_gap)
    t, setpoint, pos = grid.t[sl], grid.setpoint[sl], grid.pos[sl]
    drop, mode = drop[sl], facts.mode[sl]
    warnings_ = list(facts.warnings)
    window = _window(t, setpoint, pos, drop, options, warnings_, facts.window_default)
    if window is not None:  # the flight (take-off to landing); the window is in the report
        ws = window.flight
        t, setpoint, pos, drop, mode = t[ws], setpoint[ws], pos[ws], drop[ws], mode[ws]
    ref = options.ref if options.ref is not None else facts.route
    route = setpoint if ref is None else np.asarray(ref(t.copy()), dtype=np.float64)
    if route.shape != setpoint.shape:
        raise InputError("ref", f"a function of t returning shape {setpoint.shape}", route.shape)
    # a sample whose values are missing must carry a reason (it always does; checked)
    bad = ~(np.isfinite(setpoint) & np.isfinite(pos) & np.isfinite(route)) & (drop == 0)
    if bad.any():  # pragma: no cover - a bug in an importer, not user input
        i, j = np.argwhere(bad)[0]
        raise AssertionError(f"sample {i} axis {AXES[j]} has no value and no drop reason")
    record = Flight.from_arrays(
        t=t,
        dt=grid.dt,
        route=route,
        setpoint=setpoint,
        pos=pos,
        vehicle=facts.default_vehicle if options.vehicle is None else options.vehicle,
        scale=options.scale,
        start=options.start,
        origin=options.origin,
        mode=mode,
        drop=drop,
        mode_names=facts.mode_names,
    )
    lo, hi = float(t[0]), float(t[-1])
    report = ImportReport(
        source=source,
        format=facts.fmt,
        firmware=facts.firmware,
        streams=grid.streams,
        setpoint_choice=facts.setpoint_choice,
        fields=facts.fields,
        dt=grid.dt,
        dt_source=grid.dt_source,
        span=(lo, hi),
        gaps=tuple(dict.fromkeys(g for g in grid.gaps if g.end > lo and g.start < hi)),
        modes=tuple(m for m in facts.modes if m.end >= lo and m.start <= hi),
        segments=tuple(record.segments()),
        drops=record.drop_counts(),
        n_samples=record.n_samples,
        n_interpolated=int(grid.n_interpolated),
        max_time_offset=float(grid.max_time_offset),
        warnings=tuple(warnings_),
        file_bytes=facts.file_bytes,
        intact_bytes=facts.intact_bytes,
        notes=dict(facts.notes or {}),
        window=None if window is None else window.to_dict(),
    )
    record = record._replace(meta={"import": report.to_dict()})
    for w in warnings_:
        warnings.warn(f"{Path(source).name}: {w}", LogImportWarning, stacklevel=3)
    return LogImport(flight=record, report=report)


def _window(t, setpoint, pos, drop, options: ImportOptions, warnings_: list[str], window_default):
    """The window to keep (:class:`~pmol.io.FlyingWindow`), or None for the whole log.

    The window is the flight's, not a property of one format: it is found here, for
    every reader, on the grid's values where they are kept (``drop == 0``). The record
    keeps the flight (:attr:`~pmol.io.FlyingWindow.flight`: from the rest before the
    take-off to the landing, the ground cut, a crash cut; the take-off identifies the
    vertical loop and the landing is flown again next time); the report says where the
    vehicle tracks its route (the window), what was cut and why.
    """
    from pmol.io._window import flying_window, window_between

    if options.window is not None:
        return window_between(t, *options.window)
    use = window_default if options.flying_window is None else options.flying_window
    if not use:
        return None
    kept = drop == 0
    sp = np.where(kept, setpoint, np.nan)
    po = np.where(kept, pos, np.nan)
    try:
        w = flying_window(t, sp, po)
    except InputError as exc:
        warnings_.append(
            f"no flying window found ({exc}); the whole log is kept (--window T0:T1 to choose)"
        )
        return None
    warnings_.extend(w.warnings)
    return w


def file_size(source: Any) -> int | None:
    """Size in bytes of a path, else None."""
    if isinstance(source, (str, os.PathLike)):
        try:
            return Path(source).stat().st_size
        except OSError:
            return None
    return None


def log_path(source: str | os.PathLike, *, folder: bool = False) -> Path:
    """The log ``source`` as a path; :class:`FileNotFoundError` if it is not a file (or,
    with ``folder``, a directory: a rosbag2 bag)."""
    path = Path(source)
    if not (path.is_file() or (folder and path.is_dir())):
        raise FileNotFoundError(2, "No such file or directory", str(path))
    return path
