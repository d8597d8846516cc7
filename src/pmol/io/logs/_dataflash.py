"""Import an ArduPilot (ArduCopter) DataFlash log (``.bin``) as a flight record.

Needs the optional package ``pymavlink`` (extra ``pmol[logs]``); messages are
read with its ``DFReader``.

What is read, by firmware (the messages present decide, not the version string)
--------------------------------------------------------------------------------
=================  ==========================  ==========================  =============
firmware           target                      actual                      units, frame
=================  ==========================  ==========================  =============
Copter 4.1+        ``PSCN.TPN``, ``PSCE.TPE``,  ``PSCN.PN``, ``PSCE.PE``,   m, NED
                   ``PSCD.TPD``                ``PSCD.PD``
Copter 3.6 / 4.0   ``PSC.TPX``, ``PSC.TPY``     ``PSC.PX``, ``PSC.PY``       cm, N/E
Copter 3.1 - 3.3   ``NTUN.DPosX``, ``DPosY``    ``NTUN.PosX``, ``PosY``      cm, N/E
altitude (< 4.1)   ``CTUN.DAlt``               ``CTUN.Alt``                m, up
=================  ==========================  ==========================  =============

A log with none of the horizontal messages (e.g. a 3.4 ALT_HOLD flight) gives z
only; x and y are dropped as ``NO_SETPOINT``/``POSITION_INVALID``.

Modes and states
----------------
``MODE.ModeNum`` (``Mode`` in older logs) is the record's ``mode`` (ArduCopter
numbers, :data:`pmol.io.logs.ARDUCOPTER_MODES`); the axes each mode closes by
position are :data:`pmol.io.logs.ARDUCOPTER_MODE_AXES`. ``EV`` events give
arming (10 ARMED, 11 DISARMED) and ground contact (28 NOT_LANDED, 18
LAND_COMPLETE); without them those checks are skipped, with a warning.

Time is ``DFReader``'s message time minus that of the log's first message (s).
Truncated or corrupt logs: the message structure is walked first (header bytes,
lengths from the log's own FMT messages); only whole, well-formed messages are
parsed and the bytes kept are reported.
"""

from __future__ import annotations

import math
import os
import re
import struct
import tempfile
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
    finish_import,
    log_path,
    mode_spans,
)
from pmol.io.logs._modes import ARDUCOPTER_MODE_AXES, ARDUCOPTER_MODES, axes_mask
from pmol.io.logs._resample import Stream, resample, state_at

DATAFLASH_MAGIC = b"\xa3\x95"
_FMT_TYPE = 128
_FMT_LEN = 89
EV_ARMED, EV_DISARMED, EV_LAND_COMPLETE, EV_NOT_LANDED = 10, 11, 18, 28
_TYPES = ["MSG", "VER", "MODE", "EV", "NTUN", "PSC", "PSCN", "PSCE", "PSCD", "CTUN", "PARM"]


def dataflash_intact(data: bytes) -> tuple[bytes, int, int, str]:
    """Walk DataFlash messages: ``(clean bytes, bytes kept, bytes skipped, why)``.

    A message is kept when it starts with the header ``A3 95``, has a type
    defined by an earlier FMT message (or is FMT) and lies within the file.
    Bytes between good messages are skipped (``why = "corrupt"``); a message cut
    off by the end of the file makes ``why = "truncated"`` (both may apply:
    ``"corrupt, truncated"``).
    """
    n = len(data)
    lengths = {_FMT_TYPE: _FMT_LEN}
    ofs, kept, skipped = 0, [], 0
    reasons = set()
    while ofs + 3 <= n:
        if data[ofs] != 0xA3 or data[ofs + 1] != 0x95 or data[ofs + 2] not in lengths:
            nxt = data.find(DATAFLASH_MAGIC, ofs + 1)
            if nxt < 0:
                nxt = n
            skipped += nxt - ofs
            reasons.add("corrupt")
            ofs = nxt
            continue
        typ = data[ofs + 2]
        ln = lengths[typ]
        if ofs + ln > n:
            reasons.add("truncated")
            break
        if typ == _FMT_TYPE:
            ftype, flen = data[ofs + 3], data[ofs + 4]
            if flen >= 3:
                lengths[ftype] = flen
        kept.append((ofs, ofs + ln))
        ofs += ln
    if 0 < n - ofs < 3:
        reasons.add("truncated")
    why = ", ".join(sorted(reasons))
    if not why:
        return data, n, 0, ""
    clean = b"".join(data[a:b] for a, b in kept)
    return clean, len(clean), skipped, why


def _read(path: Path, warns: list[str]) -> tuple[dict[str, list], int, int]:
    """Messages of interest: {type: [(t, msg), ...]}, file size, bytes kept."""
    try:
        from pymavlink import DFReader
    except ImportError as exc:
        raise OptionalDependencyError(
            "pymavlink", "logs", "reading ArduPilot DataFlash logs"
        ) from exc
    data = path.read_bytes()
    if data[:2] != DATAFLASH_MAGIC:
        raise InputError(
            str(path), "an ArduPilot DataFlash log (.bin)", f"first bytes {data[:4]!r}"
        )
    clean, kept, skipped, why = dataflash_intact(data)
    if not clean:
        raise InputError(str(path), "an ArduPilot DataFlash log (.bin)", "no intact message")
    if why:
        what = []
        if "corrupt" in why:
            what.append(f"skipped {skipped:,} corrupt bytes")
        if "truncated" in why:
            what.append("the last message is cut off (truncated)")
        warns.append(f"{' and '.join(what)}: imported the intact {kept:,} of {len(data):,} bytes")
    tmp = None
    try:
        if why:
            fd, tmp = tempfile.mkstemp(suffix=".bin")
            with os.fdopen(fd, "wb") as fh:
                fh.write(clean)
        reader = DFReader.DFReader_binary(tmp or str(path), zero_time_base=False)
        out: dict[str, list] = {k: [] for k in _TYPES}
        while True:
            try:
                m = reader.recv_match(type=_TYPES)
            except (struct.error, ValueError, IndexError, KeyError, TypeError) as exc:
                warns.append(f"stopped reading at a message that does not parse ({exc})")
                break
            if m is None:
                break
            ts = getattr(m, "_timestamp", None)
            out[m.get_type()].append((float(ts) if ts is not None else math.nan, m))
        reader.close() if hasattr(reader, "close") else None
    finally:
        if tmp is not None:
            os.unlink(tmp)
    return out, len(data), kept


def _col(rows: list, name: str, factor: float = 1.0) -> np.ndarray:
    return np.array([float(getattr(m, name, math.nan)) * factor for _, m in rows], dtype=np.float64)


def _t(rows: list, t0: float) -> np.ndarray:
    return np.array([ts for ts, _ in rows], dtype=np.float64) - t0


def _streams(msgs: dict, t0: float) -> tuple[list[Stream], list[Stream], str]:
    """Setpoint and position streams (ENU), and which layout was found."""
    sp, po = [], []
    if msgs["PSCN"] and msgs["PSCE"] and msgs["PSCD"]:
        for typ, axis, tgt, act, sign in (
            ("PSCE", 0, "TPE", "PE", 1.0),
            ("PSCN", 1, "TPN", "PN", 1.0),
            ("PSCD", 2, "TPD", "PD", -1.0),
        ):
            rows, t = msgs[typ], _t(msgs[typ], t0)
            pre = "-" if sign < 0 else ""
            sp.append(
                Stream(typ, t, _col(rows, tgt, sign)[:, None], (axis,), (pre + tgt,), "setpoint")
            )
            po.append(
                Stream(typ, t, _col(rows, act, sign)[:, None], (axis,), (pre + act,), "position")
            )
        return sp, po, "PSCN/PSCE/PSCD (Copter 4.1+, m, NED)"
    layout = "CTUN only (no horizontal position target in the log)"
    for typ, tx, ty, px, py, what in (
        ("PSC", "TPY", "TPX", "PY", "PX", "PSC (Copter 3.6/4.0, cm)"),
        ("NTUN", "DPosY", "DPosX", "PosY", "PosX", "NTUN (Copter 3.1-3.3, cm)"),
    ):
        rows = msgs[typ]
        if rows and hasattr(rows[0][1], tx) and hasattr(rows[0][1], px):
            t = _t(rows, t0)
            sv = np.column_stack([_col(rows, tx, 0.01), _col(rows, ty, 0.01)])
            pv = np.column_stack([_col(rows, px, 0.01), _col(rows, py, 0.01)])
            sp.append(Stream(typ, t, sv, (0, 1), (f"{tx}/100", f"{ty}/100"), "setpoint"))
            po.append(Stream(typ, t, pv, (0, 1), (f"{px}/100", f"{py}/100"), "position"))
            layout = what + " and CTUN (m)"
            break
    rows = msgs["CTUN"]
    if rows and hasattr(rows[0][1], "DAlt") and hasattr(rows[0][1], "Alt"):
        t = _t(rows, t0)
        sp.append(Stream("CTUN", t, _col(rows, "DAlt")[:, None], (2,), ("DAlt",), "setpoint"))
        po.append(Stream("CTUN", t, _col(rows, "Alt")[:, None], (2,), ("Alt",), "position"))
    return sp, po, layout


def _mode_code(m: Any) -> int:
    for f in ("ModeNum", "Mode"):
        v = getattr(m, f, None)
        if v is None:
            continue
        if isinstance(v, (bytes, str)):
            name = v.decode() if isinstance(v, bytes) else v
            inv = {n: k for k, n in ARDUCOPTER_MODES.items()}
            return inv.get(name.strip().upper(), -1)
        return int(v)
    return -1


def _firmware(msgs: dict) -> str:
    for _, m in msgs["VER"]:
        fw = getattr(m, "FWS", None)
        if fw:
            return str(fw).strip()
    for _, m in msgs["MSG"]:
        text = str(getattr(m, "Message", ""))
        if re.search(r"(Ardu|APM:)\w*\s+V\d", text):
            return text.strip()
    return ""


def import_dataflash(source: str | os.PathLike, options: ImportOptions | None = None) -> LogImport:
    """Read an ArduCopter DataFlash log into a uniform :class:`Flight` with modes.

    Parameters are those of :func:`import_ulog` (``dt`` defaults to the position
    messages' rate; ``setpoint_topic`` and ``require_valid`` are PX4's).

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    InputError
        If the file is not a DataFlash log or has no position-controller messages
        (naming those looked for and those found).
    OptionalDependencyError
        Without pymavlink (extra ``pmol[logs]``).
    """
    options = options or ImportOptions()
    path = log_path(source)
    name = str(path)
    warns: list[str] = []
    msgs, nbytes, intact = _read(path, warns)
    times = [ts for rows in msgs.values() for ts, _ in rows if math.isfinite(ts)]
    if not times:
        raise InputError(name, "DataFlash messages with times", "none")
    t0 = float(min(times))
    firmware = _firmware(msgs)
    sp_streams, po_streams, layout = _streams(msgs, t0)
    if not sp_streams:
        found = sorted(k for k, v in msgs.items() if v)
        raise InputError(
            f"{name}: messages",
            "position-controller messages: PSCN/PSCE/PSCD, PSC, NTUN or CTUN (DAlt, Alt)",
            found,
        )
    grid = resample(sp_streams, po_streams, options.dt, options.max_gap, name)
    t, drop = grid.t, grid.drop

    # ---- modes and events
    is_copter = bool(re.search(r"copter", firmware, re.I)) or not firmware
    if not is_copter:
        warns.append(f"{firmware!r} is not ArduCopter: modes not checked")
    tm = _t(msgs["MODE"], t0)
    codes = np.array([_mode_code(m) for _, m in msgs["MODE"]], dtype=np.int64)
    mode = state_at(tm, codes, t, -1).astype(np.int64) if codes.size else np.full(t.size, -1)
    if is_copter:
        if not codes.size:
            warns.append("no MODE messages: flight modes unknown, no sample kept")
        table = np.array([axes_mask(ARDUCOPTER_MODE_AXES.get(m, "")) for m in range(64)])
        on = np.where((mode >= 0)[:, None], table[np.clip(mode, 0, 63)], False)
        drop[~on] |= int(Drop.NOT_POSITION_MODE)
    names = dict(ARDUCOPTER_MODES) if is_copter else {}
    modes = mode_spans(tm, codes, names, float(t[0]), float(t[-1]))
    _events(msgs, t0, t, drop, warns)

    fields = {}
    for a, ax in enumerate("xyz"):
        s = next((s for s in sp_streams if a in s.axes), None)
        p = next((s for s in po_streams if a in s.axes), None)
        fields[ax] = {
            "setpoint": s.field(a) if s else "none in the log",
            "position": p.field(a) if p else "none in the log",
        }
    facts = LogFacts(
        source=name,
        fmt="dataflash",
        firmware=firmware,
        mode=mode,
        mode_names=names,
        modes=modes,
        setpoint_choice=layout,
        fields=fields,
        warnings=warns,
        file_bytes=nbytes,
        intact_bytes=intact,
        notes={"log_start_s": t0, "layout": layout, "parameters": _parameters(msgs)},
        default_vehicle=path.stem,
    )
    return finish_import(grid, facts, options)


def _parameters(msgs: dict) -> dict[str, float]:
    """The PARM values that set the flight envelope (:data:`ENVELOPE_PARAMETERS`; the last
    value of each)."""
    out: dict[str, float] = {}
    for _, m in msgs.get("PARM", []):
        name = str(getattr(m, "Name", ""))
        if name in ENVELOPE_PARAMETERS:
            try:
                out[name] = float(m.Value)
            except (TypeError, ValueError):
                continue
    return out


def _events(msgs: dict, t0: float, t: np.ndarray, drop: np.ndarray, warns: list[str]) -> None:
    """Arming and ground contact from EV events."""
    rows = msgs["EV"]
    te = _t(rows, t0)
    ids = np.array([int(getattr(m, "Id", -1)) for _, m in rows], dtype=np.int64)
    for kinds, on_first, flag, what in (
        ((EV_ARMED, EV_DISARMED), EV_ARMED, Drop.DISARMED, "arming"),
        ((EV_NOT_LANDED, EV_LAND_COMPLETE), EV_NOT_LANDED, Drop.LANDED, "ground contact"),
    ):
        sel = np.isin(ids, kinds)
        if not sel.any():
            warns.append(f"no EV events for {what} ({kinds[0]}, {kinds[1]}): {what} not checked")
            continue
        # the state before the first event is the opposite of what that event starts
        off = ids[sel] == kinds[1]  # DISARMED or LAND_COMPLETE: the bad state
        initial = int(ids[sel][0] == on_first)
        bad = state_at(te[sel], off.astype(np.int8), t, initial).astype(bool)
        drop[bad] |= int(flag)
