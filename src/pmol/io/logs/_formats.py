"""One entry point for flight logs of every format, and the one registry of formats.

:data:`FORMATS` maps a format's name to its :class:`LogFormat`: how it is recognised
(first bytes, then file extension, then delimited text) and the function that reads it
(``reader(source, options) -> LogImport``, imported when a log of the format is read).
The CLI's ``--format`` choices come from it. A new format is one new module in
:mod:`pmol.io.logs` and one entry here.

* ``ulog`` (PX4): ``ULog`` magic bytes or ``.ulg``; :func:`~pmol.io.logs.import_ulog`;
* ``dataflash`` (ArduPilot ``.bin``): ``A3 95`` header bytes or ``.bin``;
  :func:`~pmol.io.logs.import_dataflash`;
* ``tlog`` (MAVLink telemetry): a MAVLink start byte (``FE``/``FD``) after an
  8-byte time, or ``.tlog``; :func:`~pmol.io.logs.import_tlog`;
* ``csv`` (with a column map): ``.csv``/``.txt`` or delimited text;
  :func:`~pmol.io.logs.import_csv`.

Each gives a :class:`~pmol.io.LogImport`: a record with per-sample flight modes and
drop reasons (see :class:`~pmol.io.Flight`) and an :class:`~pmol.io.ImportReport`.
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pmol.errors import InputError
from pmol.io.logs._import import ImportOptions, LogImport, log_path

_MAVLINK_STX = (0xFE, 0xFD)


@dataclass(frozen=True)
class LogFormat:
    """A log format: how a file of it is recognised and what reads it.

    Attributes
    ----------
    name
        The format's name (``--format NAME``).
    reader
        ``"module:function"``; the function takes ``(source, options: ImportOptions)``
        and returns a :class:`~pmol.io.LogImport`. Imported on first use.
    extensions
        File endings of the format (lower case, with the dot).
    magic
        ``magic(head, path)``: whether the first 4,096 bytes ``head`` of ``path`` are
        of this format (tested before any extension).
    text
        Recognised as delimited text (``,``, ``;`` or tab), when nothing else tells.
    label
        The format in messages ("a PX4 ULog").
    exclusive
        :class:`~pmol.io.ImportOptions` fields only this format (and the others that
        list them) takes: with another format a value other than the default is
        refused, naming its CLI ``flag``.
    folder
        The log may be a folder (a rosbag2 bag).
    """

    name: str
    reader: str
    extensions: tuple[str, ...] = ()
    magic: Callable[[bytes, Path], bool] | None = None
    text: bool = False
    label: str = ""
    exclusive: tuple[tuple[str, str], ...] = ()
    folder: bool = False

    def read(self, source: Any, options: ImportOptions) -> LogImport:
        """Read ``source`` with this format's reader."""
        module, _, function = self.reader.partition(":")
        return getattr(importlib.import_module(module), function)(source, options)


def _is_tlog(head: bytes, path: Path) -> bool:
    return len(head) > 9 and head[8] in _MAVLINK_STX and path.suffix.lower() != ".csv"


def _header_names(head: bytes) -> list[str]:
    """The column names of a delimited text's header line (``[]``: none)."""
    try:
        text = head.decode("utf-8-sig")
    except UnicodeDecodeError:
        return []
    for line in text.splitlines():
        if line.strip() and not line.lstrip().startswith("#"):
            for sep in (",", ";", "\t"):
                if sep in line:
                    return [c.strip().strip('"') for c in line.split(sep)]
            return []
    return []


def _is_crazyflie(head: bytes, path: Path) -> bool:
    """A delimited header naming Crazyflie log variables (ctrltarget, stateEstimate, ...)."""
    from pmol.io.logs._crazyflie import looks_like_crazyflie

    names = _header_names(head)
    return bool(names) and looks_like_crazyflie(names)


def _is_neuralfly(head: bytes, path: Path) -> bool:
    """A delimited header with a Neural-Fly experiment's columns (t, p, p_d)."""
    from pmol.io.logs._neuralfly import looks_like_neuralfly

    names = _header_names(head)
    return bool(names) and looks_like_neuralfly(names)


#: The log formats by name, in the order their first bytes are tested.
FORMATS: dict[str, LogFormat] = {
    f.name: f
    for f in (
        LogFormat(
            "ulog",
            "pmol.io.logs._ulog:import_ulog",
            (".ulg",),
            magic=lambda head, path: head.startswith(b"ULog\x01\x12\x35"),
            label="a PX4 ULog",
            exclusive=(("setpoint_topic", "--setpoint-topic"),),
        ),
        LogFormat(
            "dataflash",
            "pmol.io.logs._dataflash:import_dataflash",
            (".bin",),
            magic=lambda head, path: head[:2] == b"\xa3\x95",
            label="an ArduPilot DataFlash log",
        ),
        LogFormat(
            "tlog",
            "pmol.io.logs._tlog:import_tlog",
            (".tlog",),
            magic=_is_tlog,
            label="a MAVLink telemetry log",
        ),
        LogFormat(
            "rosbag",
            "pmol.io.logs._rosbag:import_rosbag",
            (".bag", ".mcap", ".db3"),
            magic=lambda head, path: head.startswith((b"#ROSBAG V2.0", b"\x89MCAP")),
            label="a ROS bag",
            exclusive=(
                ("setpoint_topic", "--setpoint-topic"),
                ("pos_topic", "--pos-topic"),
                ("ref_topic", "--ref-topic"),
                ("child_frame", "--frame CHILD"),
                ("stamps", "--time"),
            ),
            folder=True,
        ),
        LogFormat(
            "crazyflie",
            "pmol.io.logs._crazyflie:import_crazyflie",
            (),
            magic=_is_crazyflie,
            label="a Crazyflie log",
        ),
        LogFormat(
            "neuralfly",
            "pmol.io.logs._neuralfly:import_neuralfly",
            (),
            magic=_is_neuralfly,
            label="a Neural-Fly experiment file",
        ),
        LogFormat(
            "csv",
            "pmol.io.logs._csv:import_csv",
            (".csv", ".txt"),
            text=True,
            label="a CSV log (--format csv)",
            exclusive=(("columns", "--map"),),
        ),
    )
}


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
    if path.is_dir():
        from pmol.io.logs._rosbag import is_bag

        if is_bag(path):
            return "rosbag"
        raise InputError(
            f"{path.name}: --format",
            "a log file, or a rosbag2 folder (with metadata.yaml)",
            "a folder",
        )
    if not path.is_file():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    with open(path, "rb") as fh:
        head = fh.read(4096)
    for f in FORMATS.values():
        if f.magic is not None and f.magic(head, path):
            return f.name
    ext = path.suffix.lower()
    for f in FORMATS.values():
        if ext in f.extensions:
            return f.name
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        text = None
    if text is not None and ("," in text or ";" in text or "\t" in text):
        return next(f.name for f in FORMATS.values() if f.text)
    raise InputError(
        f"{path.name}: --format",
        f"a log of a known format ({', '.join(FORMATS)}) or --format",
        f"first bytes {head[:8]!r}",
    )


def import_log(
    source: str | os.PathLike, options: ImportOptions | None = None, *, format: str = "auto"
) -> LogImport:
    """Import a flight log of any supported format into a record with modes and segments.

    Parameters
    ----------
    source
        The log file.
    options
        :class:`~pmol.io.ImportOptions`: grid period, gaps, record fields and the
        options of one format (``setpoint_topic`` for PX4, ``columns`` and units for
        CSV: required there).
    format
        ``"auto"`` (:func:`detect_format`) or one of :data:`FORMATS`.
    """
    options = options or ImportOptions()
    fmt = detect_format(source) if format == "auto" else format
    if fmt not in FORMATS:
        raise InputError("--format", f"auto or one of {', '.join(FORMATS)}", format)
    p = Path(source)
    if not (FORMATS[fmt].folder and p.is_dir()):
        log_path(source)
    defaults = ImportOptions()
    mine = {f for f, _ in FORMATS[fmt].exclusive}
    for other in FORMATS.values():
        for field, flag in other.exclusive:
            value = getattr(options, field)
            if field not in mine and value != getattr(defaults, field):
                takers = [f.label for f in FORMATS.values() if field in dict(f.exclusive)]
                raise InputError(flag, f"only with {' or '.join(takers)}", value)
    return FORMATS[fmt].read(source, options)
