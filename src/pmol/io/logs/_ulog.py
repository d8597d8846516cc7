"""Import a PX4 flight log (ULog) as a :class:`~pmol.io.Flight`.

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
  nav_state (``PX4_NAV_STATE_AXES``), with a warning.

Frame and time
--------------
PX4's local frame is NED (x north, y east, z down). Records use ENU:
``x_enu = y_ned`` (east), ``y_enu = x_ned`` (north), ``z_enu = -z_ned`` (up).
``t`` is in seconds since the log's start (``ULog.start_timestamp``), as in PX4
Flight Review. Resampling: setpoints held,
positions interpolated, nothing across gaps (as for every format).

Truncated or corrupt files
--------------------------
The message structure is walked independently of pyulog: a log that ends in the
middle of a message, or whose structure breaks, imports what parsed before that
point and warns with the bytes kept.

Here, in the order an import runs: reading the file (:func:`ulog_intact_bytes`,
:func:`load_ulog`, :func:`find_topic`, :func:`topic_times`), the choice of the setpoint
topic (:func:`choose_setpoint`), the flight states and drop masks
(:func:`flight_states`), the frame change :func:`ned_to_enu`, and the import itself,
:func:`import_ulog`.
"""

from __future__ import annotations

import dataclasses
import io
import math
import os
import struct
from pathlib import Path
from typing import Any

import numpy as np

from pmol.errors import InputError, OptionalDependencyError
from pmol.io._segments import Drop
from pmol.io.logs._import import (
    ENVELOPE_PARAMETERS,
    ImportOptions,
    LogFacts,
    LogImport,
    file_size,
    finish_import,
    mode_spans,
)
from pmol.io.logs._modes import PX4_NAV_STATE_AXES, PX4_NAV_STATES, axes_mask
from pmol.io.logs._resample import Stream, hold, prepare, resample, state_at

#: Setpoint topics ``setpoint_topic`` may name.
SETPOINT_TOPICS = ("trajectory_setpoint", "vehicle_local_position_setpoint")
POSITION_TOPIC = "vehicle_local_position"
STATE_TOPICS = ("vehicle_status", "vehicle_control_mode", "vehicle_land_detected")
_FIELDS = (("position[0]", "position[1]", "position[2]"), ("x", "y", "z"))


# -- the file --------------------------------------------------------------------------
ULOG_MAGIC = b"ULog\x01\x12\x35"
_MSG_TYPES = frozenset(b"BFIMPQARSODLC")


def ulog_intact_bytes(data: bytes) -> tuple[int, str]:
    """Walk the ULog message structure: ``(bytes that parse, why it stops)``.

    ``why`` is ``""`` for a complete file, else ``"truncated"`` (the last message
    is cut off) or ``"corrupt"`` (an impossible message type or size).
    """
    n = len(data)
    if n < 16 or data[:7] != ULOG_MAGIC:
        return 0, "corrupt"
    ofs = 16
    unpack = struct.Struct("<HB").unpack_from
    while ofs + 3 <= n:
        size, typ = unpack(data, ofs)
        if typ not in _MSG_TYPES:
            return ofs, "corrupt"
        end = ofs + 3 + size
        if end > n:
            return ofs, "truncated"
        ofs = end
    return (ofs, "") if ofs == n else (ofs, "truncated")


# ------------------------------------------------------------------ loading
def _parse(data: Any, topics: list[str]):
    from pyulog import ULog
    from pyulog.exceptions import ULogException

    try:
        return ULog(data, message_name_filter_list=topics)
    except (ULogException, ValueError, IndexError, KeyError, EOFError, OSError, struct.error) as e:
        return e


def load_ulog(source: Any, topics: list[str], warnings_: list[str]):
    """Return (ulog-like object, source name, all-topics function, file bytes, intact bytes)."""
    if not isinstance(source, (str, os.PathLike)):
        if not hasattr(source, "data_list"):
            raise InputError("source", "a ULog file path or a pyulog.ULog", type(source).__name__)
        return source, repr(source), lambda: sorted({d.name for d in source.data_list}), None, None
    path = Path(source)
    if not path.is_file():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    try:
        import pyulog  # noqa: F401
    except ImportError as exc:
        raise OptionalDependencyError("pyulog", "logs", "reading PX4 ULog files") from exc
    data = path.read_bytes()
    if data[:7] != ULOG_MAGIC:
        raise InputError(str(path), "a PX4 ULog file", f"no ULog header (first bytes {data[:7]!r})")
    intact, why = ulog_intact_bytes(data)
    ulog = _parse(io.BytesIO(data), topics)
    if isinstance(ulog, Exception) and why:
        ulog = _parse(io.BytesIO(data[:intact]), topics)  # read what is intact
    if isinstance(ulog, Exception):
        raise InputError(str(path), "a PX4 ULog file", str(ulog) or type(ulog).__name__)
    if why == "truncated":
        warnings_.append(
            f"the log ends in the middle of a message: truncated; imported the intact "
            f"{intact:,} of {len(data):,} bytes"
        )
    elif why == "corrupt":
        warnings_.append(
            f"corrupt data at byte {intact:,} of {len(data):,}"
            + (
                "; pyulog resynchronised past it (data after it may be lost)"
                if getattr(ulog, "file_corruption", False)
                else ""
            )
        )
    elif getattr(ulog, "file_corruption", False):
        warnings_.append("pyulog found corrupt data and skipped it")

    def all_topics() -> list[str]:
        full = _parse(io.BytesIO(data), None)
        found = full if not isinstance(full, Exception) else ulog
        return sorted({d.name for d in found.data_list})

    return ulog, str(path), all_topics, len(data), intact if why else len(data)


def find_topic(ulog: Any, name: str):
    """The lowest instance (multi_id) of topic ``name``, or None."""
    found = [d for d in ulog.data_list if d.name == name]
    return min(found, key=lambda d: getattr(d, "multi_id", 0)) if found else None


def topic_times(data: dict, start_us: int, prefer_sample: bool = False) -> np.ndarray:
    """Times (s since ``start_us``) of a topic's samples, at ``timestamp_sample`` when
    ``prefer_sample`` and logged; NaN where the timestamp is 0."""
    ts = np.asarray(data["timestamp"]).astype(np.int64)
    if prefer_sample and "timestamp_sample" in data:
        tss = np.asarray(data["timestamp_sample"]).astype(np.int64)
        if np.all(tss > 0):
            ts = tss
    t = (ts - np.int64(start_us)).astype(np.float64) / 1e6
    return np.where(ts > 0, t, np.nan)


def topic_field(d: Any, name: str) -> np.ndarray | None:
    """Field ``name`` of topic data ``d`` as an array, or None."""
    return None if d is None or name not in d.data else np.asarray(d.data[name])


# -- which setpoint topic --------------------------------------------------------------
#: trajectory_setpoint counts as consumed when it equals the controller's setpoint
#: to this (m, median over samples logged within PAIR_DT of each other).
AGREE_M = 0.05
PAIR_DT = 0.02


def _finite_rate(s: Stream, source: str) -> tuple[float, float]:
    t, v, st = prepare(s, source)
    fin = np.isfinite(v).any(axis=1)
    span = max(st.t_last - st.t_first, 1e-9)
    return float(fin.sum() / span), st.rate


def _agreement(a: Stream, b: Stream, source: str) -> tuple[int, float]:
    """Pairs of samples of ``a`` and ``b`` logged within PAIR_DT, and the median
    |difference| (m) where both are finite."""
    ta, va, _ = prepare(a, source)
    tb, vb, _ = prepare(b, source)
    j = np.clip(np.searchsorted(tb, ta), 1, tb.size - 1)
    j = np.where(np.abs(tb[j - 1] - ta) < np.abs(tb[j] - ta), j - 1, j)
    close = np.abs(tb[j] - ta) <= PAIR_DT
    d = np.abs(vb[j] - va)[close]
    d = d[np.isfinite(d)]
    return int(close.sum()), float(np.median(d)) if d.size else math.inf


def choose_setpoint(cands: dict[str, Stream], wanted: str, source: str) -> tuple[Stream, str]:
    ctrl, traj = cands.get("vehicle_local_position_setpoint"), cands.get("trajectory_setpoint")
    rates = {k: _finite_rate(s, source) for k, s in cands.items()}

    def desc(k: str) -> str:
        fin, rate = rates[k]
        return f"{k} {rate:.3g} Hz (finite {fin:.3g} Hz)"

    if wanted != "auto":
        if wanted not in cands:
            raise InputError(
                f"{source}: setpoint_topic",
                f"a topic of the log with finite x, y, z: one of {sorted(cands)}",
                wanted,
            )
        return cands[wanted], f"{desc(wanted)}, as asked"
    if ctrl is not None and traj is not None:
        n_pairs, med = _agreement(traj, ctrl, source)
        consumed = n_pairs > 0 and med <= AGREE_M
        how = (
            f"trajectory_setpoint equals the controller's setpoint on {n_pairs} samples logged "
            f"within {1e3 * PAIR_DT:.0f} ms (median |difference| {med:.3g} m)"
            if consumed
            else f"trajectory_setpoint differs from the controller's setpoint "
            f"(median |difference| {med:.3g} m on {n_pairs} samples logged together)"
        )
        pick = (
            "trajectory_setpoint"
            if consumed
            and rates["trajectory_setpoint"][0]
            > (rates["vehicle_local_position_setpoint"][0] * 1.2)
            else "vehicle_local_position_setpoint"
        )
        return cands[pick], (
            f"{pick}: of what the position loop consumed, the higher rate "
            f"({desc('vehicle_local_position_setpoint')}, the controller's own; "
            f"{desc('trajectory_setpoint')}; {how})"
        )
    k = next(iter(cands))
    return cands[k], f"{desc(k)}, the only setpoint topic with finite positions"


# -- what the vehicle was doing --------------------------------------------------------
def flight_states(ulog, start_us, t, drop, name, warns) -> tuple[np.ndarray, tuple, str]:
    """Apply arming, land detector and control-mode drops; return (mode per sample, spans)."""
    vs = find_topic(ulog, "vehicle_status")
    nav = topic_field(vs, "nav_state")
    if nav is None:
        warns.append("no vehicle_status.nav_state: flight modes unknown, no sample kept")
        drop |= int(Drop.NOT_POSITION_MODE)
        return np.full(t.size, -1, dtype=np.int64), (), "unknown"
    tv = topic_times(vs.data, start_us)
    mode = state_at(tv, nav.astype(np.int64), t, -1).astype(np.int64)
    modes = mode_spans(tv, nav.astype(np.int64), PX4_NAV_STATES, float(t[0]), float(t[-1]))
    arming = topic_field(vs, "arming_state")
    if arming is not None:
        armed = state_at(tv, (arming == 2).astype(np.int8), t, 0).astype(bool)
        drop[~armed] |= int(Drop.DISARMED)
    else:
        warns.append("no vehicle_status.arming_state: arming not checked")

    vcm = find_topic(ulog, "vehicle_control_mode")
    xy, z = (
        topic_field(vcm, "flag_control_position_enabled"),
        topic_field(vcm, "flag_control_altitude_enabled"),
    )
    if xy is not None and z is not None:
        tc = topic_times(vcm.data, start_us)
        on = np.column_stack(
            [
                state_at(tc, xy.astype(np.int8), t, 0),
                state_at(tc, xy.astype(np.int8), t, 0),
                state_at(tc, z.astype(np.int8), t, 0),
            ]
        ).astype(bool)
        how = (
            "vehicle_control_mode.flag_control_position_enabled (x, y), "
            "flag_control_altitude_enabled (z)"
        )
    else:
        missing = (
            "vehicle_control_mode"
            if vcm is None
            else "vehicle_control_mode.flag_control_position_enabled/altitude_enabled"
        )
        warns.append(
            f"no {missing} in the log: position-controlled axes taken from nav_state "
            "(POSCTL, MISSION, LOITER, RTL, OFFBOARD, TAKEOFF, LAND, ...: x, y, z; ALTCTL: z)"
        )
        table = np.array([axes_mask(PX4_NAV_STATE_AXES.get(int(m), "")) for m in range(64)])
        on = np.where((mode >= 0)[:, None], table[np.clip(mode, 0, 63)], False)
        how = "vehicle_status.nav_state (no vehicle_control_mode)"
    drop[~on] |= int(Drop.NOT_POSITION_MODE)
    drop[mode < 0] |= int(Drop.NOT_POSITION_MODE)

    ld = find_topic(ulog, "vehicle_land_detected")
    landed = topic_field(ld, "landed")
    if landed is not None:
        tl = topic_times(ld.data, start_us)
        on_ground = state_at(tl, landed.astype(np.int8), t, 1).astype(bool)
        drop[on_ground] |= int(Drop.LANDED)
    else:
        warns.append("no vehicle_land_detected.landed: ground contact not detected")
    return mode, modes, how


# -- the import ------------------------------------------------------------------------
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


def _setpoint_candidates(ulog: Any, start_us: int, name: str, warns: list[str], all_topics):
    """The setpoint topics of the log with finite values (or the last, all NaN)."""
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
    return cands


def _position(ulog: Any, start_us: int, name: str, require_valid: bool, all_topics) -> Stream:
    """The position stream; samples flagged invalid are NaN with ``require_valid``."""
    po_topic = find_topic(ulog, POSITION_TOPIC)
    po_stream = None if po_topic is None else _stream(po_topic, "position", start_us)
    if po_stream is None:
        raise InputError(
            f"{name}: position topic", f"{POSITION_TOPIC!r} with fields x, y, z", all_topics()
        )
    if not require_valid:
        return po_stream
    v = po_stream.values.copy()
    for flag, axes in (("xy_valid", (0, 1)), ("z_valid", (2,))):
        if flag in po_topic.data:
            bad = ~np.asarray(po_topic.data[flag]).astype(bool)
            for a in axes:
                v[bad, a] = np.nan
    return Stream(po_stream.name, po_stream.t, v, po_stream.axes, po_stream.fields, "position")


def _envelope_parameters(ulog: Any) -> dict[str, float]:
    """The log's parameters that set the flight envelope (:data:`ENVELOPE_PARAMETERS`)."""
    params = getattr(ulog, "initial_parameters", None) or {}
    out = {}
    for key in ENVELOPE_PARAMETERS:
        try:
            out[key] = float(params[key])
        except (KeyError, TypeError, ValueError):
            continue
    return out


def _firmware(ulog: Any) -> str:
    ver = getattr(ulog, "msg_info_dict", {}) or {}
    if "ver_sw_release" not in ver:
        return "PX4"
    r = int(ver["ver_sw_release"])
    return f"PX4 v{(r >> 24) & 0xFF}.{(r >> 16) & 0xFF}.{(r >> 8) & 0xFF}"


def import_ulog(source: str | os.PathLike | Any, options: ImportOptions | None = None) -> LogImport:
    """Read a PX4 ULog and resample it to a uniform :class:`Flight` (ENU) with modes.

    Parameters
    ----------
    source
        Path of a ``.ulg`` file, or an object shaped like ``pyulog.ULog``
        (``data_list`` of items with ``name``, ``multi_id``, ``data`` dict of
        arrays, and ``start_timestamp`` in µs).
    options
        :class:`~pmol.io.ImportOptions`: the grid, gaps and record fields, and
        ``setpoint_topic`` (``"auto"``, see the module notes, or one of
        :data:`SETPOINT_TOPICS`) and ``require_valid``.

    Returns
    -------
    LogImport
        ``.flight`` (``mode``, ``drop``; ``meta["import"]`` holds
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
    options = options or ImportOptions()
    if options.setpoint_topic != "auto" and options.setpoint_topic not in SETPOINT_TOPICS:
        raise InputError(
            "setpoint_topic", f"'auto' or one of {list(SETPOINT_TOPICS)}", options.setpoint_topic
        )
    warns: list[str] = []
    topics = [*SETPOINT_TOPICS, POSITION_TOPIC, *STATE_TOPICS]
    ulog, name, all_topics, nbytes, intact = load_ulog(source, topics, warns)

    start_us = getattr(ulog, "start_timestamp", None)
    if not start_us:
        start_us = min(int(np.min(np.asarray(d.data["timestamp"]))) for d in ulog.data_list)
    start_us = int(start_us)

    cands = _setpoint_candidates(ulog, start_us, name, warns, all_topics)
    sp_stream, choice = choose_setpoint(cands, options.setpoint_topic, name)
    po_stream = _position(ulog, start_us, name, options.require_valid, all_topics)
    grid = resample([sp_stream], [po_stream], options.dt, options.max_gap, name)
    unused = tuple(  # the candidate not chosen, for the report
        dataclasses.replace(prepare(s, name)[2], role="not used")
        for other, s in cands.items()
        if other != sp_stream.name
    )
    grid = dataclasses.replace(grid, streams=grid.streams + unused)
    if sp_stream.name == "trajectory_setpoint" and "vehicle_local_position_setpoint" in cands:
        ctrl = cands["vehicle_local_position_setpoint"]
        c = hold(ctrl, grid.t, options.max_gap, name)
        grid.drop[...] |= np.where(c.missing, int(Drop.NOT_CONSUMED), 0)

    # ---- modes, arming, control flags, land detector
    mode, modes, control_from = flight_states(ulog, start_us, grid.t, grid.drop, name, warns)
    if getattr(ulog, "dropouts", None):
        total = sum(getattr(d, "duration", 0) for d in ulog.dropouts)
        dropouts = {"n": len(ulog.dropouts), "total_ms": int(total)}
    else:
        dropouts = {"n": 0, "total_ms": 0}
    facts = LogFacts(
        source=name,
        fmt="ulog",
        firmware=_firmware(ulog),
        mode=mode,
        mode_names=dict(PX4_NAV_STATES),
        modes=modes,
        setpoint_choice=choice,
        fields={
            ax: {"setpoint": sp_stream.field(j), "position": po_stream.field(j)}
            for j, ax in enumerate("xyz")
        },
        warnings=warns,
        file_bytes=nbytes if nbytes is not None else file_size(source),
        intact_bytes=intact,
        notes={
            "logger_dropouts": dropouts,
            "log_start_us": start_us,
            "position_control_from": control_from,
            "parameters": _envelope_parameters(ulog),
        },
        default_vehicle=Path(name).stem if isinstance(source, (str, os.PathLike)) else "px4",
    )
    return finish_import(grid, facts, options)
