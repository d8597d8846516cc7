"""What an import did: :class:`ImportReport`, and the step that builds the record."""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pmol.errors import InputError
from pmol.io.records import FlightRecord
from pmol.io.resample import Gap, StreamStats
from pmol.io.segments import AXES, REASONS, Drop, Segment

__all__ = [
    "ImportReport",
    "LogImport",
    "LogImportWarning",
    "ModeSpan",
    "finish_import",
    "mode_spans",
    "FRAME",
]

FRAME = "ENU (x east, y north, z up), m"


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
    """How a log became a record.

    Attributes
    ----------
    source, format
        The file and its format (``"ulog"``, ``"dataflash"``, ``"tlog"``, ``"csv"``).
    firmware
        Autopilot and version as the log states it ("" when unknown).
    streams
        :class:`~pmol.io.resample.StreamStats` of every stream read (setpoints, positions).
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
        The record's segments (:meth:`FlightRecord.segments`).
    drops
        Per axis: samples kept and samples per :class:`~pmol.io.segments.Drop` reason.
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
    """Result of an import: the record and how it was made."""

    record: FlightRecord
    report: ImportReport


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


def finish_import(
    *,
    source: str,
    fmt: str,
    firmware: str,
    t: np.ndarray,
    dt: float,
    dt_source: str,
    setpoint: np.ndarray,
    pos: np.ndarray,
    drop: np.ndarray,
    mode: np.ndarray,
    mode_names: dict[int, str],
    modes: tuple[ModeSpan, ...],
    streams: tuple[StreamStats, ...],
    setpoint_choice: str,
    fields: dict[str, dict[str, str]],
    gaps: tuple[Gap, ...],
    n_interpolated: int,
    max_time_offset: float,
    warnings_: list[str],
    file_bytes: int | None = None,
    intact_bytes: int | None = None,
    notes: dict | None = None,
    on_gap: str = "mark",
    ref: Callable[[np.ndarray], np.ndarray] | None = None,
    vehicle: str | None = None,
    scale: Any = None,
    start: Any = None,
    origin: Any = None,
    default_vehicle: str = "vehicle",
) -> LogImport:
    """Build the record and its report from resampled arrays; issue the warnings."""
    drop = np.asarray(drop, dtype=np.int64)
    if on_gap not in ("mark", "cut", "raise"):
        raise InputError("on_gap", "'mark', 'cut' or 'raise'", on_gap)
    gap_rows = (drop & int(Drop.GAP)).any(axis=1)
    if gaps and on_gap == "raise":
        g = gaps[0]
        raise InputError(
            f"{source}: {g.topic}",
            "no interval longer than max_gap",
            f"{len(gaps)} gap(s), the first {g.start:.3f}..{g.end:.3f} s ({g.length:.3f} s)",
            hint="use on_gap='mark' (default) or 'cut', or a larger max_gap",
        )
    sl = slice(0, t.size)
    if on_gap == "cut" and gap_rows.any():
        # the longest run of samples without a gap on any axis
        m = np.concatenate([[False], ~gap_rows, [False]])
        edges = np.flatnonzero(np.diff(m.astype(np.int8)))
        runs = list(zip(edges[::2], edges[1::2], strict=True))
        if not runs:
            raise InputError(f"{source}: data", "a gap-free span", "gaps everywhere")
        a, b = max(runs, key=lambda r: r[1] - r[0])
        if b - a < 2:
            raise InputError(f"{source}: data", "a gap-free span of at least 2 samples", b - a)
        sl = slice(int(a), int(b))
    t, setpoint, pos, drop, mode = t[sl], setpoint[sl], pos[sl], drop[sl], mode[sl]
    route = setpoint if ref is None else np.asarray(ref(t.copy()), dtype=np.float64)
    if route.shape != setpoint.shape:
        raise InputError("ref", f"a function of t returning shape {setpoint.shape}", route.shape)
    # a sample whose values are missing must carry a reason (it always does; checked)
    bad = ~(np.isfinite(setpoint) & np.isfinite(pos) & np.isfinite(route)) & (drop == 0)
    if bad.any():  # pragma: no cover - a bug in an importer, not user input
        i, j = np.argwhere(bad)[0]
        raise AssertionError(f"sample {i} axis {AXES[j]} has no value and no drop reason")
    if vehicle is None:
        vehicle = default_vehicle
    record = FlightRecord.from_arrays(
        t=t,
        dt=dt,
        ref=route,
        setpoint=setpoint,
        pos=pos,
        vehicle=vehicle,
        scale=scale,
        start=start,
        origin=origin,
        mode=mode,
        drop=drop,
        mode_names=mode_names,
    )
    lo, hi = float(t[0]), float(t[-1])
    report = ImportReport(
        source=source,
        format=fmt,
        firmware=firmware,
        streams=streams,
        setpoint_choice=setpoint_choice,
        fields=fields,
        dt=dt,
        dt_source=dt_source,
        span=(lo, hi),
        gaps=tuple(dict.fromkeys(g for g in gaps if g.end > lo and g.start < hi)),
        modes=tuple(m for m in modes if m.end >= lo and m.start <= hi),
        segments=tuple(record.segments()),
        drops=record.drop_counts(),
        n_samples=record.n_samples,
        n_interpolated=int(n_interpolated),
        max_time_offset=float(max_time_offset),
        warnings=tuple(warnings_),
        file_bytes=file_bytes,
        intact_bytes=intact_bytes,
        notes=dict(notes or {}),
    )
    record = record._replace(meta={"import": report.to_dict()})
    for w in warnings_:
        warnings.warn(f"{Path(source).name}: {w}", LogImportWarning, stacklevel=3)
    return LogImport(record=record, report=report)


def describe_reasons() -> str:
    """The drop reasons, one per line (for help texts)."""
    return "\n".join(f"{d.name}: {REASONS[d]}" for d in Drop)


def file_size(source: Any) -> int | None:
    """Size in bytes of a path, else None."""
    if isinstance(source, (str, os.PathLike)):
        try:
            return Path(source).stat().st_size
        except OSError:
            return None
    return None
