"""Record files: :func:`write_record` and :func:`read_record` (CSV or Parquet).

The layout is described in :mod:`pmol.io.record_layout`.
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from pmol.errors import InputError, OptionalDependencyError
from pmol.io.atomic import atomic_path
from pmol.io.record_checks import AXES, _check_finite, _check_time
from pmol.io.record_layout import (
    COLUMNS,
    CSV_PREFIX,
    FORMAT_VERSION,
    GROUPS,
    META_KEY,
    MODE_COLUMNS,
    REQUIRED,
)
from pmol.io.records import FlightRecord

__all__ = ["write_record", "read_record"]

_CSV_CHUNK = 4096  # rows formatted per write


def _wanted(header: dict | None) -> tuple[str, ...]:
    """Columns read: the mode columns only from files pmol wrote as version 2."""
    if header is not None and header.get("version", 1) >= 2:
        return COLUMNS + MODE_COLUMNS
    return COLUMNS


# --------------------------------------------------------------------- write
def _is_parquet(path: Path) -> bool:
    return path.suffix.lower() == ".parquet"


def _import_pyarrow(purpose: str):
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError as exc:
        raise OptionalDependencyError("pyarrow", "logs", purpose) from exc
    return pa, pq


def _csv_chunks(data: np.ndarray) -> Iterator[str]:
    """Yield the data rows of a CSV file, a few thousand rows at a time (``%.17g``)."""
    for i in range(0, data.shape[0], _CSV_CHUNK):
        buf = io.StringIO()
        np.savetxt(buf, data[i : i + _CSV_CHUNK], fmt="%.17g", delimiter=",")
        yield buf.getvalue()


def write_record(record: FlightRecord, path: str | os.PathLike) -> Path:
    """Write ``record`` to ``path`` atomically; return the path.

    Parquet when ``path`` ends in ``.parquet`` (needs pyarrow), CSV otherwise.
    A failure part-way leaves any existing file at ``path`` untouched.

    Raises
    ------
    OptionalDependencyError
        For Parquet without pyarrow (extra ``pmol[logs]``); nothing is written.
    """
    if not isinstance(record, FlightRecord):
        raise InputError("record", "a FlightRecord", type(record).__name__)
    path = Path(path)
    header = json.dumps(record.header(), allow_nan=False, separators=(",", ":"))
    cols = record.columns()
    if _is_parquet(path):
        pa, pq = _import_pyarrow("writing Parquet records")
        arrays = {}
        for k, v in cols.items():
            v = np.ascontiguousarray(v)
            arrays[k] = pa.array(v.astype(np.int32) if k in MODE_COLUMNS else v)
        table = pa.table(arrays)
        table = table.replace_schema_metadata({META_KEY: header})
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
        return path
    names = list(cols)
    data = np.column_stack([np.asarray(cols[c], dtype=np.float64) for c in names])
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(CSV_PREFIX + header + "\n")
            fh.write(",".join(names) + "\n")
            for chunk in _csv_chunks(data):
                fh.write(chunk)
            fh.flush()
            os.fsync(fh.fileno())
    return path


# ---------------------------------------------------------------------- read
def read_record(path: str | os.PathLike, *, vehicle: str | None = None) -> FlightRecord:
    """Read a record written by :func:`write_record`, or a plain CSV/Parquet table.

    Parameters
    ----------
    path
        ``.parquet`` (needs pyarrow) or CSV (any other extension). A plain
        file needs the columns ``t`` (s, uniform), ``ref_{x,y,z}``,
        ``pos_{x,y,z}`` and ``setpoint_{x,y,z}`` or ``shift_{x,y,z}`` (m);
        names are case-insensitive, other columns are ignored. Then ``dt =
        (t[-1] - t[0]) / (N - 1)``, ``shift = setpoint - ref``, ``scale = 1``,
        ``start = origin = ref[0]`` and the vehicle is the file's stem.
        Optional columns ``mode`` and ``drop_{x,y,z}`` (all three) carry flight
        modes and drop masks; values may then be NaN where a sample is dropped.
    vehicle
        Overrides the vehicle name of the file.

    Raises
    ------
    FileNotFoundError
        If ``path`` does not exist.
    InputError
        For a missing column (named), a non-finite value (column and row,
        with the file line for CSV), times going backwards (row), non-uniform
        sampling (row, step found and dt expected), or a file that does not
        parse.
    """
    path = Path(path)
    if _is_parquet(path):
        cols, header, line_of, names = _read_parquet(path)
    else:
        cols, header, line_of, names = _read_csv(path)
    where = f"{path.name}: "

    def row(i: int) -> str:
        return f"row {i}" if line_of is None else f"row {i} (line {line_of(i)})"

    missing = [c for c in REQUIRED if c not in cols]
    if missing and all(f"shift_{a}" in cols for a in AXES):
        missing = [c for c in missing if not c.startswith("setpoint_")]
    if missing:
        raise InputError(
            f"{where}columns",
            "the columns " + ", ".join(REQUIRED) + " (setpoint_* may be replaced by shift_*)",
            f"no column {', '.join(missing)}; the file has {', '.join(names)}",
        )
    t = cols["t"]
    if t.size < 2:
        raise InputError(f"{where}rows", "at least 2 samples", int(t.size))
    _check_finite(t, "t", where, row)
    drop_cols = [f"drop_{a}" for a in AXES]
    has_drop = [c in cols for c in drop_cols]
    if any(has_drop) and not all(has_drop):
        raise InputError(
            f"{where}columns",
            "all of drop_x, drop_y, drop_z or none",
            f"only {', '.join(c for c, h in zip(drop_cols, has_drop, strict=True) if h)}",
        )
    drop = np.column_stack([cols[c] for c in drop_cols]) if all(has_drop) else None
    allowed = None
    if drop is not None:
        _check_finite(drop, "drop", where, row)
        allowed = drop != 0
    mode = cols.get("mode")
    if mode is not None:
        _check_finite(mode, "mode", where, row)
    groups = {}
    for g in GROUPS:
        if all(f"{g}_{a}" in cols for a in AXES):
            groups[g] = np.column_stack([cols[f"{g}_{a}"] for a in AXES])
            _check_finite(groups[g], g, where, row, allowed)
    if "setpoint" not in groups:
        groups["setpoint"] = groups["ref"] + groups["shift"]
    if "shift" not in groups:
        groups["shift"] = groups["setpoint"] - groups["ref"]
    dt_file = header.get("dt") if header else None
    dt = _check_time(t, dt_file, where, row)
    if header is None:
        header = {}
    name = vehicle if vehicle is not None else header.get("vehicle", path.stem)
    rec_kwargs = dict(
        t=t,
        **groups,
        vehicle=name,
        dt=dt,
        scale=header.get("scale"),
        start=header.get("start"),
        origin=header.get("origin"),
        meta=header.get("meta", {}),
        mode=mode,
        drop=drop,
        mode_names=header.get("mode_names", {}),
    )
    try:
        return FlightRecord(**rec_kwargs)
    except InputError as exc:
        raise InputError(f"{where}{exc.where}", exc.expected, exc.found) from exc


def _parse_header(text: str, where: str) -> dict:
    try:
        header = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(where, "valid JSON after '# pmol-record'", str(exc)) from exc
    if not isinstance(header, dict) or header.get("format", META_KEY) != META_KEY:
        raise InputError(where, "a pmol-record JSON object", type(header).__name__)
    version = header.get("version", FORMAT_VERSION)
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise InputError(where, f"format version <= {FORMAT_VERSION}", version, hint="upgrade pmol")
    return header


def _read_parquet(path: Path):
    pa, pq = _import_pyarrow("reading Parquet records")
    if not path.exists():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise InputError(f"{path.name}", "a Parquet file", str(exc)) from exc
    meta = table.schema.metadata or {}
    raw = meta.get(META_KEY.encode())
    header = _parse_header(raw.decode("utf-8"), f"{path.name}: metadata") if raw else None
    cols = {}
    for name in table.column_names:
        key = name.strip().lower()
        if key in cols:
            raise InputError(f"{path.name}: columns", "unique column names", name)
        if key in _wanted(header):
            try:
                cols[key] = table.column(name).to_numpy().astype(np.float64)
            except (pa.ArrowInvalid, ValueError, TypeError) as exc:
                raise InputError(f"{path.name}: column {key!r}", "numbers", str(exc)) from exc
    return cols, header, None, list(table.column_names)


def _read_csv(path: Path):
    with open(path, encoding="utf-8-sig", newline="") as fh:
        try:
            lines = fh.read().splitlines()
        except UnicodeDecodeError as exc:
            raise InputError(path.name, "a UTF-8 text (CSV) file", str(exc)) from exc
    header = None
    k = 0
    while k < len(lines) and (lines[k].lstrip().startswith("#") or not lines[k].strip()):
        if lines[k].startswith(CSV_PREFIX.rstrip()):
            header = _parse_header(
                lines[k][len(CSV_PREFIX.rstrip()) :], f"{path.name}: line {k + 1}"
            )
        k += 1
    if k >= len(lines):
        raise InputError(path.name, "a header line with the column names", "an empty file")
    names = [c.strip().lower() for c in lines[k].split(",")]
    dup = {c for c in names if names.count(c) > 1}
    if dup:
        raise InputError(f"{path.name}: line {k + 1}", "unique column names", sorted(dup))
    wanted = [(i, c) for i, c in enumerate(names) if c in _wanted(header)]
    body = [(n + 1, ln) for n, ln in enumerate(lines[k + 1 :], start=k + 1) if ln.strip()]
    line_numbers = np.array([n for n, _ in body], dtype=np.int64)
    usecols = [i for i, _ in wanted]
    data = None
    if body and usecols:
        try:
            data = np.loadtxt(
                [ln for _, ln in body],
                delimiter=",",
                usecols=usecols,
                ndmin=2,
                dtype=np.float64,
                comments=None,
            )
        except ValueError:
            data = _parse_slow(path, body, names, usecols)
    elif usecols:
        data = np.empty((0, len(usecols)))
    cols = {c: data[:, j] for j, (_, c) in enumerate(wanted)} if data is not None else {}
    return cols, header, lambda i: int(line_numbers[i]), names


def _parse_slow(path: Path, body: list[tuple[int, str]], names: list[str], usecols: list[int]):
    """Parse line by line to report exactly where a value does not parse."""
    out = np.empty((len(body), len(usecols)))
    for r, (lineno, ln) in enumerate(body):
        cells = ln.split(",")
        if len(cells) != len(names):
            raise InputError(
                f"{path.name}: line {lineno}", f"{len(names)} comma-separated values", len(cells)
            )
        for j, i in enumerate(usecols):
            cell = cells[i].strip()
            try:
                out[r, j] = float(cell)
            except ValueError:
                raise InputError(
                    f"{path.name}: line {lineno}, column {names[i]!r}",
                    "a number" if cell else "a value (the cell is empty)",
                    cell,
                ) from None
    return out
