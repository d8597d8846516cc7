"""Import a PX4 flight log (ULog) as a :class:`~pmol.io.records.FlightRecord`.

Needs the optional package ``pyulog`` (extra ``pmol[logs]``).

What is read
------------
* Setpoint: ``trajectory_setpoint`` (fields ``position[0..2]``; PX4 <= 1.13
  logs ``x, y, z``), else ``vehicle_local_position_setpoint`` (``x, y, z``).
  PX4 writes NaN on an axis it does not control by position (e.g. during a
  velocity-controlled takeoff): such a value is replaced by the last finite
  value of that axis, and the samples affected are reported. Samples before
  every axis has had a finite value are dropped.
* Position: ``vehicle_local_position`` (``x, y, z``, at ``timestamp_sample``
  when logged, else ``timestamp``). With ``require_valid=True`` a sample whose
  ``xy_valid`` or ``z_valid`` flag is false counts as missing.

Frame
-----
PX4's local frame is NED (x north, y east, z down). Records use ENU:
``x_enu = y_ned`` (east), ``y_enu = x_ned`` (north), ``z_enu = -z_ned`` (up).

Time and resampling
-------------------
``t`` is in seconds since the log's start (``ULog.start_timestamp``), as in
PX4 Flight Review. The record is put on a uniform grid of period ``dt`` that
starts at the first raw position sample where both topics are defined
(at most one ``dt`` after the start of the common span), without inventing
data:

* setpoints are piecewise constant (zero-order hold: the value at ``t`` is the
  last setpoint published at or before ``t``, which is what the controller
  uses); note that the logger usually records the setpoint at a reduced rate;
* positions are linearly interpolated between the two raw samples around
  ``t``. Between consecutive samples at normal spacing (at most 1.5 x the
  median period apart) this is plain resampling, counted as *measured*; across
  missing samples (a short gap, at most ``max_gap``) it is counted as
  *interpolated*.
* An interval longer than ``max_gap`` in either topic is a *gap*. With
  ``on_gap="cut"`` (default) the record keeps the longest gap-free span and the
  report lists every gap; with ``on_gap="raise"`` an InputError is raised.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from pmol.errors import InputError, OptionalDependencyError
from pmol.io.records import FlightRecord
from pmol.validate import check_memory, sample_period

__all__ = [
    "import_ulog",
    "UlogImport",
    "UlogReport",
    "TopicStats",
    "Gap",
    "SETPOINT_TOPICS",
    "POSITION_TOPIC",
    "ned_to_enu",
]

#: Setpoint topics, in the order ``setpoint_topic="auto"`` tries them.
SETPOINT_TOPICS = ("trajectory_setpoint", "vehicle_local_position_setpoint")
POSITION_TOPIC = "vehicle_local_position"
_FIELDS = (("position[0]", "position[1]", "position[2]"), ("x", "y", "z"))
#: Intervals longer than this many median periods are gaps when ``max_gap=None``.
GAP_FACTOR = 3.0
#: Intervals longer than this many median periods bridge missing samples.
MISSING_FACTOR = 1.5
#: Time tolerance (s) when comparing grid times with log timestamps (µs resolution).
TIME_EPS = 1e-7
#: planned bytes per sample of the resampling grid (arrays of the grid, the record, its file)
ULOG_BYTES = 2048
FRAME = "ENU (x = east = NED y, y = north = NED x, z = up = -NED z)"


def ned_to_enu(a: np.ndarray) -> np.ndarray:
    """PX4 local NED (N, 3) -> ENU (N, 3): ``(y, x, -z)``."""
    a = np.asarray(a, dtype=np.float64)
    return np.stack([a[..., 1], a[..., 0], -a[..., 2]], axis=-1)


@dataclass(frozen=True)
class Gap:
    """An interval without data in one topic (s since log start)."""

    topic: str
    start: float
    end: float

    @property
    def length(self) -> float:
        """``end - start`` (s)."""
        return self.end - self.start


@dataclass(frozen=True)
class TopicStats:
    """What was found in one topic.

    Attributes
    ----------
    name
        Topic name.
    n_raw
        Samples in the log.
    n_dropped
        Samples dropped because their timestamp is zero or not after the previous one.
    n_missing
        Samples without usable values: positions flagged invalid or non-finite,
        setpoints before every axis had a finite value.
    n_used
        ``n_raw - n_dropped - n_missing``: samples that enter the resampling.
    period
        Median interval between used samples (s).
    t_first, t_last
        Times of the first and last used samples (s since log start).
    """

    name: str
    n_raw: int
    n_dropped: int
    n_missing: int
    n_used: int
    period: float
    t_first: float
    t_last: float

    @property
    def rate(self) -> float:
        """``1 / period`` (Hz)."""
        return 1.0 / self.period


@dataclass(frozen=True, eq=False)
class UlogReport:
    """How a ULog was turned into a record.

    Attributes
    ----------
    source
        The log file (or ``repr`` of the object given).
    setpoint, position
        :class:`TopicStats` of the two topics used.
    dt, dt_source
        The grid period (s) and where it came from (``"argument"`` or
        ``"position topic"``: the mean of its regular intervals, 0.5 to 1.5 x
        the median, rounded to 3 significant digits).
    max_gap
        Longest interval (s) bridged, per topic.
    common_span
        (start, end) s where both topics are defined.
    span
        (start, end) s of the record.
    gaps
        Every gap inside ``common_span``.
    cut
        True when gaps made the record shorter than ``common_span``.
    pos_interpolated
        (N,) bool: the position bridges missing raw samples (else *measured*).
    setpoint_nan_held
        (N, 3) bool, ENU axes: the setpoint on that axis was NaN in the log
        and holds the last finite value.
    setpoint_nan_raw
        Used raw setpoint samples with NaN, per ENU axis.
    max_time_offset
        Largest distance (s) from a grid time to the nearest raw position sample.
    log_start_us
        The log's start timestamp (µs); ``t`` counts from it.
    frame
        Axes convention of the record.
    """

    source: str
    setpoint: TopicStats
    position: TopicStats
    dt: float
    dt_source: str
    max_gap: dict[str, float]
    common_span: tuple[float, float]
    span: tuple[float, float]
    gaps: tuple[Gap, ...]
    cut: bool
    pos_interpolated: np.ndarray
    setpoint_nan_held: np.ndarray
    setpoint_nan_raw: tuple[int, int, int]
    max_time_offset: float
    log_start_us: int
    frame: str = FRAME

    @property
    def n_samples(self) -> int:
        """Samples in the record."""
        return int(self.pos_interpolated.size)

    @property
    def n_interpolated(self) -> int:
        """Position samples interpolated across missing raw samples."""
        return int(self.pos_interpolated.sum())

    @property
    def n_measured(self) -> int:
        """Position samples resampled between consecutive raw samples."""
        return self.n_samples - self.n_interpolated

    @property
    def n_setpoint_held(self) -> int:
        """Record samples with at least one setpoint axis held over a NaN."""
        return int(self.setpoint_nan_held.any(axis=1).sum())

    def to_dict(self) -> dict:
        """A JSON-able summary (no per-sample arrays; index ranges instead)."""

        def topic(s: TopicStats) -> dict:
            return {
                "name": s.name,
                "n_raw": s.n_raw,
                "n_dropped": s.n_dropped,
                "n_missing": s.n_missing,
                "n_used": s.n_used,
                "period_s": s.period,
                "rate_hz": s.rate,
                "t_first": s.t_first,
                "t_last": s.t_last,
            }

        return {
            "source": self.source,
            "frame": self.frame,
            "log_start_us": self.log_start_us,
            "setpoint_topic": topic(self.setpoint),
            "position_topic": topic(self.position),
            "dt": self.dt,
            "dt_source": self.dt_source,
            "max_gap_s": dict(self.max_gap),
            "common_span": list(self.common_span),
            "span": list(self.span),
            "gaps": [
                {"topic": g.topic, "start": g.start, "end": g.end, "length": g.length}
                for g in self.gaps
            ],
            "cut": self.cut,
            "n_samples": self.n_samples,
            "n_interpolated": self.n_interpolated,
            "interpolated_ranges": _ranges(self.pos_interpolated),
            "n_setpoint_held": self.n_setpoint_held,
            "setpoint_nan_raw": list(self.setpoint_nan_raw),
            "max_time_offset_s": self.max_time_offset,
        }

    def summary(self) -> str:
        """A few lines for people."""
        sp, po = self.setpoint, self.position
        lines = [
            f"source      {self.source}",
            f"setpoint    {sp.name}: {sp.n_used}/{sp.n_raw} samples used, "
            f"{sp.rate:.3g} Hz (median period {sp.period:.4g} s)",
            f"position    {po.name}: {po.n_used}/{po.n_raw} samples used, "
            f"{po.rate:.3g} Hz (median period {po.period:.4g} s)",
            f"dt          {self.dt:.6g} s ({self.dt_source}); frame {self.frame}",
            f"span        {self.span[0]:.3f} .. {self.span[1]:.3f} s, {self.n_samples} samples "
            f"(both topics: {self.common_span[0]:.3f} .. {self.common_span[1]:.3f} s)",
            f"position    {self.n_measured} measured, {self.n_interpolated} interpolated "
            f"across missing samples; grid at most {1e3 * self.max_time_offset:.3g} ms "
            "from a raw sample",
            f"setpoint    zero-order hold; {self.n_setpoint_held} samples hold an axis over NaN "
            f"(raw NaN per axis x, y, z: {', '.join(map(str, self.setpoint_nan_raw))})",
        ]
        if self.gaps:
            lines.append(
                f"gaps        {len(self.gaps)} longer than max_gap"
                + (", record cut to the longest gap-free span" if self.cut else "")
            )
            for g in self.gaps:
                lines.append(
                    f"            {g.topic}: {g.start:.3f} .. {g.end:.3f} s ({g.length:.3f} s)"
                )
        else:
            lines.append("gaps        none")
        return "\n".join(lines)


@dataclass(frozen=True)
class UlogImport:
    """Result of :func:`import_ulog`: the record and how it was made."""

    record: FlightRecord
    report: UlogReport


def _ranges(mask: np.ndarray) -> list[list[int]]:
    """Index ranges ``[start, stop)`` where ``mask`` is true."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [[int(a), int(b)] for a, b in zip(edges[::2], edges[1::2], strict=True)]


# ------------------------------------------------------------------ loading
def _load(source: Any, topics: list[str]) -> tuple[Any, str, Callable[[], list[str]]]:
    """Return (ulog-like object, source name, function listing all topics logged)."""
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        if not path.is_file():
            raise FileNotFoundError(2, "No such file or directory", str(path))
        try:
            from pyulog import ULog
            from pyulog.exceptions import ULogException
        except ImportError as exc:
            raise OptionalDependencyError("pyulog", "logs", "reading PX4 ULog files") from exc
        try:
            with open(path, "rb") as fh:  # closed on a corrupt file too (pyulog leaves it open)
                ulog = ULog(fh, message_name_filter_list=topics)
        except FileNotFoundError:
            raise
        except (ULogException, ValueError, IndexError, KeyError, EOFError, OSError) as exc:
            # pyulog reports corrupt files in several ways (e.g. OSError from a bad seek)
            raise InputError(str(path), "a PX4 ULog file", str(exc) or type(exc).__name__) from exc

        def all_topics() -> list[str]:
            try:
                with open(path, "rb") as fh:
                    return sorted({d.name for d in ULog(fh).data_list})
            except Exception:  # only used for an error message: fall back to what was read
                return sorted({d.name for d in ulog.data_list})

        return ulog, str(path), all_topics
    if not hasattr(source, "data_list"):
        raise InputError("source", "a ULog file path or a pyulog.ULog", type(source).__name__)

    def listed() -> list[str]:
        return sorted({d.name for d in source.data_list})

    return source, repr(source), listed


def _topic(ulog: Any, name: str):
    """The lowest instance (multi_id) of topic ``name``, or None."""
    found = [d for d in ulog.data_list if d.name == name]
    return min(found, key=lambda d: getattr(d, "multi_id", 0)) if found else None


def _xyz(data: dict, topic: str) -> np.ndarray | None:
    for names in _FIELDS:
        if all(n in data for n in names):
            return np.column_stack([np.asarray(data[n], dtype=np.float64) for n in names])
    return None


def _times(data: dict, log_start: int, prefer_sample: bool) -> tuple[np.ndarray, np.ndarray]:
    """Times (s since log start) and the mask of samples kept (increasing, non-zero)."""
    ts = np.asarray(data["timestamp"]).astype(np.int64)
    if prefer_sample and "timestamp_sample" in data:
        tss = np.asarray(data["timestamp_sample"]).astype(np.int64)
        if np.all(tss > 0):
            ts = tss
    keep = ts > 0
    # keep a sample only if it is later than every sample kept before it
    prev = np.maximum.accumulate(np.where(keep, ts, np.iinfo(np.int64).min))
    keep[1:] &= ts[1:] > prev[:-1]
    return (ts - np.int64(log_start)).astype(np.float64) / 1e6, keep


def _median_period(t: np.ndarray, topic: str, source: str) -> float:
    if t.size < 2:
        raise InputError(f"{source}: {topic}", "at least 2 usable samples", int(t.size))
    return float(np.median(np.diff(t)))


def _default_dt(t: np.ndarray, period: float) -> float:
    d = np.diff(t)
    regular = d[(d >= 0.5 * period) & (d <= 1.5 * period)]
    mean = float(regular.mean()) if regular.size else period
    digits = 2 - int(math.floor(math.log10(mean)))
    return round(mean, digits)


def _gaps(t: np.ndarray, topic: str, max_gap: float) -> list[Gap]:
    d = np.diff(t)
    return [Gap(topic, float(t[i]), float(t[i + 1])) for i in np.flatnonzero(d > max_gap)]


# ------------------------------------------------------------------- import
def import_ulog(
    source: str | os.PathLike | Any,
    *,
    dt: float | None = None,
    setpoint_topic: str = "auto",
    max_gap: float | None = None,
    on_gap: Literal["cut", "raise"] = "cut",
    require_valid: bool = True,
    ref: Callable[[np.ndarray], np.ndarray] | None = None,
    vehicle: str | None = None,
    scale: Any | None = None,
    start: Any | None = None,
    origin: Any | None = None,
) -> UlogImport:
    """Read a PX4 ULog and resample it to a uniform :class:`FlightRecord` (ENU).

    Parameters
    ----------
    source
        Path of a ``.ulg`` file, or an object shaped like ``pyulog.ULog``
        (``data_list`` of items with ``name``, ``multi_id``, ``data`` dict of
        arrays, and ``start_timestamp`` in µs).
    dt
        Grid period (s). Default: the position topic's typical period (mean of
        its regular intervals, rounded to 3 significant digits).
    setpoint_topic
        ``"auto"`` (``trajectory_setpoint``, else
        ``vehicle_local_position_setpoint``) or a topic name.
    max_gap
        Longest interval (s) between two samples of a topic that is bridged.
        Default: 3 x that topic's median period.
    on_gap
        ``"cut"``: keep the longest gap-free span; ``"raise"``: InputError.
    require_valid
        Treat positions flagged ``xy_valid``/``z_valid`` false as missing.
    ref
        The route as a function of ``t`` (s since log start) returning (N, 3)
        ENU m; default: the setpoint itself (``shift = 0``).
    vehicle, scale, start, origin
        Record fields; ``vehicle`` defaults to the file's stem.

    Returns
    -------
    UlogImport
        ``.record`` (its ``meta`` holds ``report.to_dict()``) and ``.report``.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    InputError
        If the file is not a ULog, lacks the topics (naming those looked for
        and those found), has no common span, or ``on_gap="raise"`` and a gap.
    OptionalDependencyError
        Without pyulog (extra ``pmol[logs]``).
    """
    if dt is not None:
        dt = sample_period("dt", dt)
    if max_gap is not None and not (
        isinstance(max_gap, (int, float)) and math.isfinite(max_gap) and max_gap > 0
    ):
        raise InputError("max_gap", "a finite duration > 0 s", max_gap)
    if on_gap not in ("cut", "raise"):
        raise InputError("on_gap", "'cut' or 'raise'", on_gap)
    candidates = list(SETPOINT_TOPICS) if setpoint_topic == "auto" else [setpoint_topic]
    ulog, name, all_topics = _load(source, candidates + [POSITION_TOPIC])

    # ---- choose topics
    sp_topic, sp_xyz = None, None
    for cand in candidates:
        d = _topic(ulog, cand)
        xyz = None if d is None else _xyz(d.data, cand)
        if xyz is not None and np.isfinite(xyz).any(axis=0).all():
            sp_topic, sp_xyz = d, xyz
            break
    if sp_topic is None:
        raise InputError(
            f"{name}: setpoint_topic",
            f"a position setpoint topic with finite x, y, z, one of {candidates}",
            all_topics(),
        )
    po_topic = _topic(ulog, POSITION_TOPIC)
    po_xyz = None if po_topic is None else _xyz(po_topic.data, POSITION_TOPIC)
    if po_xyz is None:
        raise InputError(
            f"{name}: position topic",
            f"{POSITION_TOPIC!r} with fields x, y, z",
            all_topics(),
        )
    start_us = getattr(ulog, "start_timestamp", None)
    if not start_us:
        start_us = int(min(np.min(np.asarray(d.data["timestamp"])) for d in (sp_topic, po_topic)))
    start_us = int(start_us)

    # ---- setpoints: clean times, hold NaN per axis, drop the leading part
    t_sp, keep = _times(sp_topic.data, start_us, prefer_sample=False)
    n_sp_raw, n_sp_dropped = int(keep.size), int((~keep).sum())
    t_sp, v_sp = t_sp[keep], ned_to_enu(sp_xyz[keep])
    nan_sp = ~np.isfinite(v_sp)
    seen = np.maximum.accumulate(~nan_sp, axis=0).all(axis=1)
    if not seen.any():
        raise InputError(
            f"{name}: {sp_topic.name}", "a sample with finite x, y, z", "NaN on every sample"
        )
    first = int(np.argmax(seen))
    n_sp_missing = first
    t_sp, v_sp, nan_sp = t_sp[first:], v_sp[first:].copy(), nan_sp[first:]
    for j in range(3):
        idx = np.where(~nan_sp[:, j], np.arange(t_sp.size), 0)
        np.maximum.accumulate(idx, out=idx)
        v_sp[:, j] = v_sp[idx, j]
    sp_period = _median_period(t_sp, sp_topic.name, name)

    # ---- positions: clean times, drop invalid samples
    t_po, keep = _times(po_topic.data, start_us, prefer_sample=True)
    n_po_raw, n_po_dropped = int(keep.size), int((~keep).sum())
    valid = np.isfinite(po_xyz).all(axis=1)
    if require_valid:
        for flag in ("xy_valid", "z_valid"):
            if flag in po_topic.data:
                valid &= np.asarray(po_topic.data[flag]).astype(bool)
    n_po_missing = int((keep & ~valid).sum())
    keep &= valid
    t_po, v_po = t_po[keep], ned_to_enu(po_xyz[keep])
    po_period = _median_period(t_po, po_topic.name, name)

    # ---- dt, gaps, span
    dt_source = "argument" if dt is not None else "position topic"
    dt = float(dt) if dt is not None else _default_dt(t_po, po_period)
    gap_sp = float(max_gap) if max_gap is not None else GAP_FACTOR * sp_period
    gap_po = float(max_gap) if max_gap is not None else GAP_FACTOR * po_period
    lo, hi = max(t_sp[0], t_po[0]), min(t_sp[-1], t_po[-1])
    if not hi > lo:
        raise InputError(
            f"{name}: time span",
            f"{sp_topic.name} and {POSITION_TOPIC} overlapping in time",
            f"setpoints {t_sp[0]:.3f}..{t_sp[-1]:.3f} s, positions {t_po[0]:.3f}..{t_po[-1]:.3f} s",
        )
    gaps = sorted(
        (
            g
            for g in _gaps(t_sp, sp_topic.name, gap_sp) + _gaps(t_po, POSITION_TOPIC, gap_po)
            if g.end > lo and g.start < hi
        ),
        key=lambda g: (g.start, g.end),
    )
    if gaps and on_gap == "raise":
        g = gaps[0]
        limit = gap_sp if g.topic == sp_topic.name else gap_po
        raise InputError(
            f"{name}: {g.topic}",
            f"no interval longer than max_gap = {limit:.3g} s",
            f"{len(gaps)} gap(s), the first {g.start:.3f}..{g.end:.3f} s ({g.length:.3f} s)",
            hint="use on_gap='cut' to keep the longest gap-free span, or a larger max_gap",
        )
    segments, cursor = [], lo
    for g in gaps:
        if g.start > cursor:
            segments.append((cursor, min(g.start, hi)))
        cursor = max(cursor, g.end)
    if cursor < hi:
        segments.append((cursor, hi))
    seg = max(segments, key=lambda s: s[1] - s[0]) if segments else (lo, lo)
    # start the grid on the first raw position sample of the span (if within one
    # dt of its start), so that grid times sit as close as possible to measurements
    k0 = int(np.searchsorted(t_po, seg[0] - TIME_EPS, side="left"))
    t_first = seg[0]
    if k0 < t_po.size and t_po[k0] - seg[0] < dt and t_po[k0] <= seg[1]:
        t_first = max(seg[0], float(t_po[k0]))
    span = seg[1] - t_first
    check_memory(
        "dt", (span / dt + 1) * ULOG_BYTES, dt, what=f"{span:.3g} s of log at dt = {dt:g} s"
    )
    n = int(math.floor(span / dt + 1e-9)) + 1
    if n < 2 and dt_source == "argument" and span > 0:
        raise InputError("dt", f"a period at most the gap-free span of {span:.3f} s", dt)
    if n < 2 and max_gap is not None:
        raise InputError(
            "max_gap", "an interval longer than the topics' sampling periods (s)", max_gap
        )
    if n < 2:
        raise InputError(
            f"{name}: data",
            f"a gap-free span of at least 2 samples at dt = {dt:.6g} s",
            f"{seg[1] - seg[0]:.3f} s",
        )
    t = t_first + dt * np.arange(n)
    te = np.clip(t, seg[0], seg[1])

    # ---- zero-order hold of setpoints
    j = np.clip(np.searchsorted(t_sp, te + TIME_EPS, side="right") - 1, 0, t_sp.size - 1)
    sp = v_sp[j]
    sp_held = nan_sp[j]

    # ---- linear interpolation of positions
    pos = np.column_stack([np.interp(te, t_po, v_po[:, a]) for a in range(3)])
    i = np.clip(np.searchsorted(t_po, te + TIME_EPS, side="right") - 1, 0, t_po.size - 2)
    exact = np.abs(te - t_po[i]) <= TIME_EPS
    interval = t_po[i + 1] - t_po[i]
    interpolated = ~exact & (interval > MISSING_FACTOR * po_period)
    nearest = np.minimum(np.abs(te - t_po[i]), np.abs(t_po[i + 1] - te))
    max_offset = float(nearest.max())

    report = UlogReport(
        source=name,
        setpoint=TopicStats(
            sp_topic.name,
            n_sp_raw,
            n_sp_dropped,
            n_sp_missing,
            int(t_sp.size),
            sp_period,
            float(t_sp[0]),
            float(t_sp[-1]),
        ),
        position=TopicStats(
            POSITION_TOPIC,
            n_po_raw,
            n_po_dropped,
            n_po_missing,
            int(t_po.size),
            po_period,
            float(t_po[0]),
            float(t_po[-1]),
        ),
        dt=dt,
        dt_source=dt_source,
        max_gap={sp_topic.name: gap_sp, POSITION_TOPIC: gap_po},
        common_span=(float(lo), float(hi)),
        span=(float(t[0]), float(t[-1])),
        gaps=tuple(gaps),
        cut=bool(seg[0] > lo + TIME_EPS or seg[1] < hi - TIME_EPS),
        pos_interpolated=interpolated,
        setpoint_nan_held=sp_held,
        setpoint_nan_raw=tuple(int(c) for c in nan_sp.sum(axis=0)),
        max_time_offset=max_offset,
        log_start_us=start_us,
    )
    route = sp if ref is None else np.asarray(ref(t.copy()), dtype=np.float64)
    if route.shape != sp.shape:
        raise InputError("ref", f"a function of t returning shape {sp.shape}", route.shape)
    if vehicle is None:
        vehicle = Path(name).stem if isinstance(source, (str, os.PathLike)) else "px4"
    record = FlightRecord.from_arrays(
        t=t,
        dt=dt,
        ref=route,
        setpoint=sp,
        pos=pos,
        vehicle=vehicle,
        scale=scale,
        start=start,
        origin=origin,
        meta={"import_ulog": report.to_dict()},
    )
    return UlogImport(record=record, report=report)
