"""Import a MAVLink telemetry log (``.tlog``) as a flight record.

Needs the optional package ``pymavlink`` (extra ``pmol[logs]``). A tlog is what a
ground station records: each MAVLink packet preceded by its receive time (8
bytes, µs, big endian).

What is read
------------
* Setpoint: ``POSITION_TARGET_LOCAL_NED`` (``x, y, z``, frame ``MAV_FRAME_LOCAL_NED``):
  an axis whose ``type_mask`` bit (1 x, 2 y, 4 z: *ignore* the position) is set
  has no position setpoint (``NO_SETPOINT``); targets in other frames are
  dropped and counted.
* Position: ``LOCAL_POSITION_NED`` (``x, y, z``).
* Modes: ``HEARTBEAT.custom_mode`` of the vehicle (the system sending the
  positions, component 1): ArduCopter mode numbers (``autopilot`` 3) or PX4
  main/sub modes (``autopilot`` 12, code = ``custom_mode``); armed from
  ``base_mode`` bit 128; ground contact from ``EXTENDED_SYS_STATE.landed_state``
  (1 = on ground) when sent.

Time: the vehicle's ``time_boot_ms`` for positions and targets; heartbeats and
states carry none and are put on that clock by the median offset between the
tlog's receive times and ``time_boot_ms``. ``t`` counts from the first position
or target sample (s). Bad packets (CRC errors, garbage) are skipped and counted.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pmol.errors import InputError, OptionalDependencyError
from pmol.io._segments import Drop
from pmol.io.logs._import import (
    ImportOptions,
    LogFacts,
    LogImport,
    finish_import,
    log_path,
    mode_spans,
)
from pmol.io.logs._modes import ARDUCOPTER_MODE_AXES, ARDUCOPTER_MODES, axes_mask, px4_custom_mode
from pmol.io.logs._resample import Stream, resample, state_at

MAV_FRAME_LOCAL_NED = 1
AUTOPILOT_ARDUPILOT, AUTOPILOT_PX4 = 3, 12
MAV_TYPE_GCS = 6
ARMED_FLAG = 128
LANDED_ON_GROUND = 1
_TYPES = {
    "HEARTBEAT",
    "LOCAL_POSITION_NED",
    "POSITION_TARGET_LOCAL_NED",
    "EXTENDED_SYS_STATE",
    "AUTOPILOT_VERSION",
    "STATUSTEXT",
}
# NED type_mask bits 1 (x north), 2 (y east), 4 (z down) -> ENU axes
_IGNORE_BIT = {0: 2, 1: 1, 2: 4}


def _read(path: Path) -> tuple[dict[str, list], int, int]:
    try:
        from pymavlink import mavutil
    except ImportError as exc:
        raise OptionalDependencyError(
            "pymavlink", "logs", "reading MAVLink telemetry logs"
        ) from exc
    conn = mavutil.mavlogfile(str(path), robust_parsing=True)
    out: dict[str, list] = {k: [] for k in _TYPES}
    bad = n = 0
    try:
        while True:
            try:
                m = conn.recv_msg()
            except (ValueError, IndexError, KeyError, TypeError, OSError):
                bad += 1
                continue
            if m is None:
                break
            n += 1
            typ = m.get_type()
            if typ == "BAD_DATA":
                bad += 1
            elif typ in out:
                out[typ].append(m)
    finally:
        conn.close()
    return out, n, bad


def _modes(msgs: dict, sysid: int, offset: float, t0: float, t: np.ndarray, drop, warns: list):
    """Flight modes and arming from the vehicle's heartbeats (receive times - ``offset`` -
    ``t0`` is ``t``); marks the drops in place: ``(mode per sample, names, spans, firmware)``."""
    hb = [
        m
        for m in msgs["HEARTBEAT"]
        if m.get_srcSystem() == sysid and m.get_srcComponent() == 1 and m.type != MAV_TYPE_GCS
    ]
    names: dict[int, str] = {}
    mode = np.full(t.size, -1, dtype=np.int64)
    modes: tuple = ()
    firmware = ""
    if not hb:
        warns.append("no HEARTBEAT from the vehicle: flight modes unknown, no sample kept")
        drop |= int(Drop.NOT_POSITION_MODE)
    else:
        th = np.array([m._timestamp for m in hb]) - offset - t0
        ap = hb[-1].autopilot
        codes = np.array([m.custom_mode for m in hb], dtype=np.int64)
        if ap == AUTOPILOT_PX4:
            firmware = "PX4"
            names = {int(c): px4_custom_mode(int(c))[0] for c in np.unique(codes)}
            axes = {int(c): px4_custom_mode(int(c))[1] for c in np.unique(codes)}
        elif ap == AUTOPILOT_ARDUPILOT:
            firmware = "ArduPilot"
            names, axes = dict(ARDUCOPTER_MODES), dict(ARDUCOPTER_MODE_AXES)
        else:
            warns.append(f"autopilot {ap} is neither PX4 nor ArduPilot: modes not checked")
            names = {int(c): f"mode {int(c)}" for c in np.unique(codes)}
            axes = {int(c): "xyz" for c in np.unique(codes)}
        mode = state_at(th, codes, t, -1).astype(np.int64)
        uniq, inv = np.unique(mode, return_inverse=True)
        table = np.array([axes_mask(axes.get(int(c), "")) for c in uniq], dtype=bool)
        on = table[inv.ravel()]
        drop[~on] |= int(Drop.NOT_POSITION_MODE)
        armed = state_at(th, np.array([(m.base_mode & ARMED_FLAG) != 0 for m in hb]), t, False)
        drop[~armed.astype(bool)] |= int(Drop.DISARMED)
        modes = mode_spans(th, codes, names, float(t[0]), float(t[-1]))
    return mode, names, modes, firmware


def import_tlog(source: str | os.PathLike, options: ImportOptions | None = None) -> LogImport:
    """Read a MAVLink tlog into a uniform :class:`Flight` (ENU) with modes.

    Parameters are those of :func:`import_ulog` (``setpoint_topic`` and ``require_valid``
    are PX4's).

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    InputError
        Without ``LOCAL_POSITION_NED`` or ``POSITION_TARGET_LOCAL_NED`` (naming
        the messages found).
    OptionalDependencyError
        Without pymavlink (extra ``pmol[logs]``).
    """
    options = options or ImportOptions()
    path = log_path(source)
    name = str(path)
    warns: list[str] = []
    msgs, n_msgs, n_bad = _read(path)
    if n_bad:
        warns.append(f"skipped {n_bad} bad packets (CRC errors or garbage) of {n_msgs + n_bad}")
    lpn, ptl = msgs["LOCAL_POSITION_NED"], msgs["POSITION_TARGET_LOCAL_NED"]
    if not lpn or not ptl:
        found = sorted(k for k, v in msgs.items() if v)
        raise InputError(
            f"{name}: messages",
            "LOCAL_POSITION_NED and POSITION_TARGET_LOCAL_NED",
            f"only {found}" if found else "no MAVLink messages",
        )
    sysid = lpn[0].get_srcSystem()
    lpn = [m for m in lpn if m.get_srcSystem() == sysid]
    ptl = [m for m in ptl if m.get_srcSystem() == sysid]
    # vehicle clock: time_boot_ms; receive times mapped onto it
    boot = np.array([m.time_boot_ms / 1e3 for m in lpn + ptl])
    recv = np.array([m._timestamp for m in lpn + ptl])
    offset = float(np.median(recv - boot))
    t0 = float(min(boot))

    po_t = np.array([m.time_boot_ms / 1e3 for m in lpn]) - t0
    po_ned = np.array([[m.x, m.y, m.z] for m in lpn], dtype=np.float64)
    frames = np.array([m.coordinate_frame for m in ptl])
    other = frames != MAV_FRAME_LOCAL_NED
    if other.any():
        warns.append(
            f"{int(other.sum())} POSITION_TARGET_LOCAL_NED in other frames "
            f"({sorted(set(frames[other].tolist()))}) dropped"
        )
    sp_t = np.array([m.time_boot_ms / 1e3 for m in ptl]) - t0
    sp_ned = np.array([[m.x, m.y, m.z] for m in ptl], dtype=np.float64)
    mask = np.array([m.type_mask for m in ptl], dtype=np.int64)
    enu = np.column_stack([sp_ned[:, 1], sp_ned[:, 0], -sp_ned[:, 2]])
    for a, bit in _IGNORE_BIT.items():
        enu[(mask & bit) != 0, a] = np.nan
    enu[other] = np.nan
    ignored = [int(((mask & _IGNORE_BIT[a]) != 0).sum()) for a in range(3)]
    sp_s = Stream("POSITION_TARGET_LOCAL_NED", sp_t, enu, (0, 1, 2), ("y", "x", "-z"), "setpoint")
    po_enu = np.column_stack([po_ned[:, 1], po_ned[:, 0], -po_ned[:, 2]])
    po_s = Stream("LOCAL_POSITION_NED", po_t, po_enu, (0, 1, 2), ("y", "x", "-z"), "position")

    grid = resample([sp_s], [po_s], options.dt, options.max_gap, name)
    t, drop = grid.t, grid.drop

    mode, names, modes, firmware = _modes(msgs, sysid, offset, t0, t, drop, warns)
    ext = [m for m in msgs["EXTENDED_SYS_STATE"] if m.get_srcSystem() == sysid]
    if ext:
        te = np.array([m._timestamp for m in ext]) - offset - t0
        ground = np.array([m.landed_state == LANDED_ON_GROUND for m in ext])
        drop[state_at(te, ground, t, False).astype(bool)] |= int(Drop.LANDED)
    else:
        warns.append("no EXTENDED_SYS_STATE.landed_state: ground contact not detected")
    for m in msgs["AUTOPILOT_VERSION"]:
        v = int(m.flight_sw_version)
        firmware = f"{firmware} v{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}".strip()
        break

    fields = {
        ax: {"setpoint": sp_s.field(j), "position": po_s.field(j)} for j, ax in enumerate("xyz")
    }
    facts = LogFacts(
        source=name,
        fmt="tlog",
        firmware=firmware,
        mode=mode,
        mode_names=names,
        modes=modes,
        setpoint_choice="POSITION_TARGET_LOCAL_NED (type_mask decides the valid axes: "
        f"position ignored on x {ignored[0]}, y {ignored[1]}, z {ignored[2]} samples)",
        fields=fields,
        warnings=warns,
        file_bytes=path.stat().st_size,
        intact_bytes=None,
        notes={"system_id": int(sysid), "boot_time_offset_s": offset, "t0_boot_s": t0},
        default_vehicle=path.stem,
    )
    return finish_import(grid, facts, options)
