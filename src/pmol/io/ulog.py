"""Import a PX4 flight log (ULog) as a :class:`~pmol.io.records.FlightRecord`.

Needs the optional package ``pyulog`` (extra ``pmol[logs]``).

What is read
------------
* Setpoint: ``vehicle_local_position_setpoint`` (``x, y, z``: the setpoint the
  multicopter position controller used, published by it) or
  ``trajectory_setpoint`` (``position[0..2]``; PX4 <= 1.13 logs ``x, y, z``: the
  controller's input). ``setpoint_topic="auto"`` takes, of the two, the one the
  position loop consumed at the higher logged rate: the controller's own topic,
  or ``trajectory_setpoint`` if it is logged faster *and* equals the
  controller's setpoint on samples logged at the same time (within 5 cm). A NaN
  setpoint axis is under velocity or acceleration control: it is never held,
  the sample is dropped (``NO_SETPOINT``). With ``trajectory_setpoint``, an axis
  where the controller's own setpoint is NaN (landed, takeoff ramp) is dropped
  as ``NOT_CONSUMED``.
* Position: ``vehicle_local_position`` (``x, y, z``, at ``timestamp_sample``
  when logged, else ``timestamp``). With ``require_valid=True`` a sample whose
  ``xy_valid`` (x, y) or ``z_valid`` (z) flag is false counts as invalid.
* Modes: ``vehicle_status.nav_state`` (the record's ``mode``) and
  ``arming_state``; ``vehicle_control_mode.flag_control_position_enabled``
  (x, y) and ``flag_control_altitude_enabled`` (z) say which axes the position
  loop closed; ``vehicle_land_detected.landed`` marks ground contact. A log
  without ``vehicle_control_mode`` (or these fields) falls back on the
  nav_state (:data:`pmol.io.modes.PX4_NAV_STATE_AXES`), with a warning.

Frame and time
--------------
PX4's local frame is NED (x north, y east, z down). Records use ENU:
``x_enu = y_ned`` (east), ``y_enu = x_ned`` (north), ``z_enu = -z_ned`` (up).
``t`` is in seconds since the log's start (``ULog.start_timestamp``), as in PX4
Flight Review. Resampling: :mod:`pmol.io.resample` (setpoints held,
positions interpolated, nothing across gaps).

Truncated or corrupt files
--------------------------
The message structure is walked independently of pyulog: a log that ends in the
middle of a message, or whose structure breaks, imports what parsed before that
point and warns with the bytes kept.

Modules: reading the file (:mod:`pmol.io.ulog_file`;
:func:`~pmol.io.ulog_file.ulog_intact_bytes` is re-exported here), the choice of
the setpoint topic (:mod:`pmol.io.ulog_setpoint`), the flight states and drop
masks (:mod:`pmol.io.ulog_states`); here the import itself, :func:`import_ulog`,
and the frame change :func:`ned_to_enu`.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import numpy as np

from pmol.errors import InputError
from pmol.io.modes import PX4_NAV_STATES
from pmol.io.report import ImportReport, LogImport, file_size, finish_import
from pmol.io.resample import (
    Gap,
    Stream,
    StreamStats,
    default_dt,
    hold,
    interpolate,
    make_grid,
    prepare,
)
from pmol.io.segments import Drop
from pmol.io.ulog_file import find_topic, load_ulog, topic_times, ulog_intact_bytes
from pmol.io.ulog_setpoint import choose_setpoint
from pmol.io.ulog_states import flight_states
from pmol.validate import sample_period

__all__ = [
    "import_ulog",
    "ned_to_enu",
    "ulog_intact_bytes",
    "SETPOINT_TOPICS",
    "POSITION_TOPIC",
    "UlogImport",
    "UlogReport",
    "TopicStats",
    "Gap",
]

#: Setpoint topics ``setpoint_topic`` may name.
SETPOINT_TOPICS = ("trajectory_setpoint", "vehicle_local_position_setpoint")
POSITION_TOPIC = "vehicle_local_position"
STATE_TOPICS = ("vehicle_status", "vehicle_control_mode", "vehicle_land_detected")
_FIELDS = (("position[0]", "position[1]", "position[2]"), ("x", "y", "z"))


# backward-compatible names
UlogImport = LogImport
UlogReport = ImportReport
TopicStats = StreamStats


def ned_to_enu(a: np.ndarray) -> np.ndarray:
    """NED (..., 3) -> ENU (..., 3): ``(y, x, -z)``."""
    a = np.asarray(a, dtype=np.float64)
    return np.stack([a[..., 1], a[..., 0], -a[..., 2]], axis=-1)


def _xyz(data: dict) -> tuple[np.ndarray, tuple[str, str, str]] | None:
    for names in _FIELDS:
        if all(n in data for n in names):
            return np.column_stack([np.asarray(data[n], dtype=np.float64) for n in names]), names
    return None


def _stream(d: Any, role: str, start_us: int) -> Stream | None:
    found = _xyz(d.data)
    if found is None:
        return None
    xyz, names = found
    enu = ned_to_enu(xyz)
    fields = (names[1], names[0], f"-{names[2]}")
    return Stream(
        d.name, topic_times(d.data, start_us, role == "position"), enu, (0, 1, 2), fields, role
    )


# ------------------------------------------------------------------- import
def import_ulog(
    source: str | os.PathLike | Any,
    *,
    dt: float | None = None,
    setpoint_topic: str = "auto",
    max_gap: float | None = None,
    on_gap: Literal["mark", "cut", "raise"] = "mark",
    require_valid: bool = True,
    ref: Callable[[np.ndarray], np.ndarray] | None = None,
    vehicle: str | None = None,
    scale: Any | None = None,
    start: Any | None = None,
    origin: Any | None = None,
) -> LogImport:
    """Read a PX4 ULog and resample it to a uniform :class:`FlightRecord` (ENU) with modes.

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
        ``"auto"`` (see the module notes) or one of :data:`SETPOINT_TOPICS`.
    max_gap
        Longest interval (s) between two samples of a topic that is bridged.
        Default: 3 x that topic's median period.
    on_gap
        ``"mark"`` (default): keep the whole flight, samples in gaps dropped
        (``GAP``); ``"cut"``: keep the longest gap-free span; ``"raise"``: InputError.
    require_valid
        Treat positions flagged ``xy_valid``/``z_valid`` false as invalid.
    ref
        The route as a function of ``t`` (s since log start) returning (N, 3)
        ENU m; default: the setpoint itself (``shift = 0``).
    vehicle, scale, start, origin
        Record fields; ``vehicle`` defaults to the file's stem.

    Returns
    -------
    LogImport
        ``.record`` (``mode``, ``drop``; ``meta["import"]`` holds
        ``report.to_dict()``) and ``.report``.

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
    if on_gap not in ("mark", "cut", "raise"):
        raise InputError("on_gap", "'mark', 'cut' or 'raise'", on_gap)
    if setpoint_topic != "auto" and setpoint_topic not in SETPOINT_TOPICS:
        raise InputError(
            "setpoint_topic", f"'auto' or one of {list(SETPOINT_TOPICS)}", setpoint_topic
        )
    warns: list[str] = []
    topics = [*SETPOINT_TOPICS, POSITION_TOPIC, *STATE_TOPICS]
    ulog, name, all_topics, nbytes, intact = load_ulog(source, topics, warns)

    start_us = getattr(ulog, "start_timestamp", None)
    if not start_us:
        start_us = min(int(np.min(np.asarray(d.data["timestamp"]))) for d in ulog.data_list)
    start_us = int(start_us)

    # ---- streams
    cands = {}
    for topic in SETPOINT_TOPICS:
        d = find_topic(ulog, topic)
        s = None if d is None else _stream(d, "setpoint", start_us)
        if s is not None and np.isfinite(s.values).any():
            cands[topic] = s
        elif s is not None and not cands and topic == SETPOINT_TOPICS[-1]:
            cands[topic] = s  # only NaN setpoints (e.g. a log cut while on the ground)
            warns.append(f"{topic} has no finite position setpoint: no sample is kept")
    if not cands:
        raise InputError(
            f"{name}: setpoint_topic",
            f"a position setpoint topic with finite x, y, z, one of {list(SETPOINT_TOPICS)}",
            all_topics(),
        )
    sp_stream, choice = choose_setpoint(cands, setpoint_topic, name)
    po_topic = find_topic(ulog, POSITION_TOPIC)
    po_stream = None if po_topic is None else _stream(po_topic, "position", start_us)
    if po_stream is None:
        raise InputError(
            f"{name}: position topic", f"{POSITION_TOPIC!r} with fields x, y, z", all_topics()
        )
    if require_valid:
        v = po_stream.values.copy()
        for flag, axes in (("xy_valid", (0, 1)), ("z_valid", (2,))):
            if flag in po_topic.data:
                bad = ~np.asarray(po_topic.data[flag]).astype(bool)
                for a in axes:
                    v[bad, a] = np.nan
        po_stream = Stream(
            po_stream.name, po_stream.t, v, po_stream.axes, po_stream.fields, "position"
        )

    # ---- grid and resampling
    sp_prep, po_prep = prepare(sp_stream, name), prepare(po_stream, name)
    dt_source = "argument" if dt is not None else f"{POSITION_TOPIC} rate"
    dt = float(dt) if dt is not None else default_dt(po_prep[0])
    t = make_grid([(sp_prep[0], sp_prep[2])], [(po_prep[0], po_prep[2])], dt, name)
    sp = hold(sp_stream, t, max_gap, name, sp_prep)
    po = interpolate(po_stream, t, max_gap, name, po_prep)
    drop = np.zeros((t.size, 3), dtype=np.int64)
    drop |= np.where(sp.gap | po.gap, int(Drop.GAP), 0)
    drop |= np.where(sp.missing, int(Drop.NO_SETPOINT), 0)
    drop |= np.where(po.missing, int(Drop.POSITION_INVALID), 0)
    streams = [sp.stats, po.stats]
    for other, s_other in cands.items():  # the candidate not chosen, for the report
        if other != sp_stream.name:
            streams.append(dataclasses.replace(prepare(s_other, name)[2], role="not used"))
    gaps = list(sp.gaps) + list(po.gaps)
    if sp_stream.name == "trajectory_setpoint" and "vehicle_local_position_setpoint" in cands:
        ctrl = cands["vehicle_local_position_setpoint"]
        c = hold(ctrl, t, max_gap, name)
        drop |= np.where(c.missing, int(Drop.NOT_CONSUMED), 0)

    # ---- modes, arming, control flags, land detector
    mode, modes, control_from = flight_states(ulog, start_us, t, drop, name, warns)
    if getattr(ulog, "dropouts", None):
        total = sum(getattr(d, "duration", 0) for d in ulog.dropouts)
        dropouts = {"n": len(ulog.dropouts), "total_ms": int(total)}
    else:
        dropouts = {"n": 0, "total_ms": 0}
    fields = {
        ax: {"setpoint": sp_stream.field(j), "position": po_stream.field(j)}
        for j, ax in enumerate("xyz")
    }
    ver = getattr(ulog, "msg_info_dict", {}) or {}
    firmware = "PX4" + (f" {ver['ver_sw_release']:#010x}" if "ver_sw_release" in ver else "")
    if "ver_sw_release" in ver:
        r = int(ver["ver_sw_release"])
        firmware = f"PX4 v{(r >> 24) & 0xFF}.{(r >> 16) & 0xFF}.{(r >> 8) & 0xFF}"
    return finish_import(
        source=name,
        fmt="ulog",
        firmware=firmware,
        t=t,
        dt=dt,
        dt_source=dt_source,
        setpoint=sp.values,
        pos=po.values,
        drop=drop,
        mode=mode,
        mode_names=dict(PX4_NAV_STATES),
        modes=modes,
        streams=tuple(streams),
        setpoint_choice=choice,
        fields=fields,
        gaps=tuple(sorted(gaps, key=lambda g: (g.start, g.end))),
        n_interpolated=int(po.interpolated.any(axis=1).sum()),
        max_time_offset=po.max_time_offset,
        warnings_=warns,
        file_bytes=nbytes if nbytes is not None else file_size(source),
        intact_bytes=intact,
        notes={
            "logger_dropouts": dropouts,
            "log_start_us": start_us,
            "position_control_from": control_from,
        },
        on_gap=on_gap,
        ref=ref,
        vehicle=vehicle,
        scale=scale,
        start=start,
        origin=origin,
        default_vehicle=Path(name).stem if isinstance(source, (str, os.PathLike)) else "px4",
    )
