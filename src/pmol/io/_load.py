"""A flight from any file: a flight's own file, or a flight log of any format."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from pmol.io._record import CSV_PREFIX, Flight, read_record
from pmol.io.logs import ImportOptions, import_log
from pmol.validate import options_of


def is_record_file(path: str | os.PathLike) -> bool:
    """Whether ``path`` is a flight's own file (:meth:`Flight.save`): Parquet, or a CSV
    whose first line is the ``# pmol-record`` header."""
    p = Path(path)
    if p.suffix.lower() == ".parquet":
        return True
    if p.suffix.lower() == ".toml" or not p.is_file():
        return False
    with open(p, errors="replace") as fh:
        return fh.readline().startswith(CSV_PREFIX.rstrip())


def load_flight(
    path: str | os.PathLike,
    options: ImportOptions | None = None,
    *,
    format: str = "auto",
    **fields: Any,
) -> Flight:
    """The flight in ``path``: a flight's own file (:meth:`Flight.load`), or a log of
    any supported format (:func:`pmol.io.import_log`, with its modes and segments).

    Parameters
    ----------
    path
        The file.
    options, **fields
        An :class:`~pmol.io.ImportOptions`, or its fields as keywords (``dt``,
        ``max_gap``, ``vehicle``, ``columns`` for a CSV log, ...); for a flight's own
        file only ``vehicle`` applies.
    format
        ``"auto"`` (:func:`~pmol.io.detect_format`) or one of :data:`~pmol.io.FORMATS`.

    Returns
    -------
    Flight
        Without a ``model`` (real data). The import report is in ``meta["import"]``;
        what it lost or assumed is also issued as :class:`~pmol.io.LogImportWarning`.
    """
    o = options_of(ImportOptions, options, fields, "load_flight")
    if format == "auto" and is_record_file(path):
        return read_record(path, vehicle=o.vehicle)
    return import_log(path, o, format=format).flight
