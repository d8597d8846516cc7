"""One entry point for flight logs of every autopilot: :func:`import_log`.

* ``ulog`` (PX4): ``ULog`` magic bytes or ``.ulg``; :func:`pmol.io.ulog.import_ulog`;
* ``dataflash`` (ArduPilot ``.bin``): ``A3 95`` header bytes or ``.bin``;
  :func:`pmol.io.dataflash.import_dataflash`;
* ``tlog`` (MAVLink telemetry): a MAVLink start byte (``FE``/``FD``) after an
  8-byte time, or ``.tlog``; :func:`pmol.io.tlog.import_tlog`;
* ``csv`` (with a column map): ``.csv``/``.txt`` or delimited text;
  :func:`pmol.io.csvlog.import_csv`.

Each gives a :class:`~pmol.io.report.LogImport`: a record with per-sample flight
modes and drop reasons (see :mod:`pmol.io.records`) and an
:class:`~pmol.io.report.ImportReport`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pmol.errors import InputError
from pmol.io.report import LogImport

__all__ = ["import_log", "detect_format", "FORMATS"]

FORMATS = ("ulog", "dataflash", "tlog", "csv")
_EXT = {".ulg": "ulog", ".bin": "dataflash", ".tlog": "tlog", ".csv": "csv", ".txt": "csv"}
_MAVLINK_STX = (0xFE, 0xFD)


def detect_format(path: str | os.PathLike) -> str:
    """The format of a log file, from its first bytes (then its extension).

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    InputError
        If neither the bytes nor the extension tell.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    with open(path, "rb") as fh:
        head = fh.read(4096)
    if head.startswith(b"ULog\x01\x12\x35"):
        return "ulog"
    if head[:2] == b"\xa3\x95":
        return "dataflash"
    if len(head) > 9 and head[8] in _MAVLINK_STX and path.suffix.lower() != ".csv":
        return "tlog"
    ext = _EXT.get(path.suffix.lower())
    if ext is not None:
        return ext
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        text = None
    if text is not None and ("," in text or ";" in text or "\t" in text):
        return "csv"
    raise InputError(
        f"{path.name}: --format",
        f"a log of a known format ({', '.join(FORMATS)}) or --format",
        f"first bytes {head[:8]!r}",
    )


def import_log(
    source: str | os.PathLike,
    *,
    format: str = "auto",
    dt: float | None = None,
    max_gap: float | None = None,
    on_gap: str = "mark",
    setpoint_topic: str = "auto",
    require_valid: bool = True,
    columns: Mapping[str, str] | str | None = None,
    time_unit: str = "s",
    length_unit: str = "m",
    frame: str = "enu",
    delimiter: str = ",",
    ref: Callable[[np.ndarray], np.ndarray] | None = None,
    vehicle: str | None = None,
    scale: Any | None = None,
    start: Any | None = None,
    origin: Any | None = None,
) -> LogImport:
    """Import a flight log of any supported format into a record with modes and segments.

    Parameters
    ----------
    source
        The log file.
    format
        ``"auto"`` (:func:`detect_format`) or one of :data:`FORMATS`.
    dt, max_gap, on_gap
        Grid period (s; default: the position stream's rate), longest bridged
        interval (s; default 3 median periods), and what gaps do (``"mark"``:
        samples dropped as ``GAP``; ``"cut"``: longest gap-free span; ``"raise"``).
    setpoint_topic, require_valid
        PX4 only (see :func:`pmol.io.ulog.import_ulog`).
    columns, time_unit, length_unit, frame, delimiter
        CSV only (see :func:`pmol.io.csvlog.import_csv`); ``columns`` is required there.
    ref, vehicle, scale, start, origin
        Record fields (see :class:`pmol.io.records.FlightRecord`).
    """
    fmt = detect_format(source) if format == "auto" else format
    if fmt not in FORMATS:
        raise InputError("--format", f"auto or one of {', '.join(FORMATS)}", format)
    if not Path(source).is_file():
        raise FileNotFoundError(2, "No such file or directory", str(source))
    if fmt != "ulog" and setpoint_topic != "auto":
        raise InputError("--setpoint-topic", "only with a PX4 ULog", setpoint_topic)
    if fmt != "csv" and columns is not None:
        raise InputError("--map", "only with a CSV log (--format csv)", columns)
    common = dict(
        dt=dt,
        max_gap=max_gap,
        on_gap=on_gap,
        ref=ref,
        vehicle=vehicle,
        scale=scale,
        start=start,
        origin=origin,
    )
    if fmt == "ulog":
        from pmol.io.ulog import import_ulog

        return import_ulog(
            source, setpoint_topic=setpoint_topic, require_valid=require_valid, **common
        )
    if fmt == "dataflash":
        from pmol.io.dataflash import import_dataflash

        return import_dataflash(source, **common)
    if fmt == "tlog":
        from pmol.io.tlog import import_tlog

        return import_tlog(source, **common)
    from pmol.io.csvlog import import_csv

    if columns is None:
        raise InputError(
            "--map",
            "a column map for a CSV log, e.g. t=time,setpoint_x=target_x,...,pos_z=z",
            None,
        )
    return import_csv(
        source,
        columns=columns,
        time_unit=time_unit,
        length_unit=length_unit,
        frame=frame,
        delimiter=delimiter,
        **common,
    )
