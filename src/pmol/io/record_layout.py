"""The file layout of a flight record: its columns and its JSON header.

``write_record`` / ``read_record`` (:mod:`pmol.io.record_files`) use Parquet
(needs ``pyarrow``, extra ``pmol[logs]``) when the path ends in ``.parquet``, CSV
otherwise. Both hold the columns :data:`COLUMNS`, and a record with modes also
``mode, drop_x, drop_y, drop_z`` (:data:`MODE_COLUMNS`, format version 2; a record
without them is written as version 1, byte for byte as before). The scalar fields
are kept as JSON (:func:`record_header`): in the Parquet schema metadata under the
key ``pmol-record`` (:data:`META_KEY`), and in CSV in a first comment line
``# pmol-record {json}`` (:data:`CSV_PREFIX`). Floats are written with 17
significant digits, so a CSV round trip is exact too (NaN is written ``nan``). A
plain CSV (or Parquet) file written by anyone with at least the columns
:data:`REQUIRED` (``t, ref_{x,y,z}, setpoint_{x,y,z}, pos_{x,y,z}``, s and m) can be
read.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from pmol.validate import AXES

if TYPE_CHECKING:
    from pmol.io.records import FlightRecord

__all__ = [
    "GROUPS",
    "COLUMNS",
    "MODE_COLUMNS",
    "REQUIRED",
    "META_KEY",
    "CSV_PREFIX",
    "FORMAT_VERSION",
    "record_columns",
    "record_header",
]

#: The (N, 3) signals of a record, in the order their columns are written.
GROUPS = ("ref", "setpoint", "pos", "shift")
#: Column names of a record file, in the order they are written.
COLUMNS: tuple[str, ...] = ("t",) + tuple(f"{g}_{a}" for g in GROUPS for a in AXES)
#: Extra columns of a record with flight modes (format version 2).
MODE_COLUMNS: tuple[str, ...] = ("mode",) + tuple(f"drop_{a}" for a in AXES)
REQUIRED = ("t",) + tuple(f"{g}_{a}" for g in ("ref", "setpoint", "pos") for a in AXES)
META_KEY = "pmol-record"
CSV_PREFIX = "# pmol-record "
#: Newest file format: 1 = the columns COLUMNS; 2 = also MODE_COLUMNS and ``mode_names``.
FORMAT_VERSION = 2


def record_columns(rec: FlightRecord) -> dict[str, np.ndarray]:
    """The record as named columns: :data:`COLUMNS` (1-D float64 views), then
    :data:`MODE_COLUMNS` (int64) for a record with modes (missing ones: -1 / 0)."""
    cols = {"t": rec.t}
    for g in GROUPS:
        a = getattr(rec, g)
        for j, ax in enumerate(AXES):
            cols[f"{g}_{ax}"] = a[:, j]
    if rec.has_modes:
        cols["mode"] = rec.modes()
        drop = rec.drop if rec.drop is not None else np.zeros((rec.n_samples, 3), np.int64)
        for j, ax in enumerate(AXES):
            cols[f"drop_{ax}"] = drop[:, j]
    return cols


def record_header(rec: FlightRecord) -> dict:
    """The non-array fields as the JSON-able dict stored in files."""
    head = {
        "format": META_KEY,
        "version": 2 if rec.has_modes else 1,
        "vehicle": rec.vehicle,
        "dt": rec.dt,
        "scale": rec.scale.tolist(),
        "start": rec.start.tolist(),
        "origin": rec.origin.tolist(),
        "meta": rec.meta,
    }
    if rec.has_modes:
        head["mode_names"] = {str(k): v for k, v in rec.mode_names.items()}
    return head
