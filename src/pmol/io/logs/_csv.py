"""Import any CSV flight log through a column map (motion capture, Crazyflie, ...).

The map names, for each record signal, the CSV column that holds it::

    t=timestamp, setpoint_x=target_x, setpoint_y=target_y, setpoint_z=target_z,
    pos_x=otX, pos_y=otY, pos_z=otZ

Keys: ``t`` (required), ``setpoint_{x,y,z}`` and ``pos_{x,y,z}`` (at least one
axis with both), optionally ``ref_{x,y,z}`` (the route; default: the setpoint)
and ``mode`` (numbers or names, carried along as the record's mode). The axes
of the keys are those of the file's frame: with ``frame="ned"``, ``setpoint_x``
is north and is converted to ENU (x east = NED y, y north = NED x, z up = -NED
z). Units: ``time_unit`` s/ms/us, ``length_unit`` m/cm/mm.

Files as they are found: any column order; cells quoted or not (``"1.5"``, a quoted
header name, a delimiter inside quotes); **vector cells**, one column holding a vector
such as ``"[0.12, -0.40, 1.01]"`` (or ``(...)``, or numbers separated by spaces or
``;``), mapped element by element with ``COLUMN[k]`` (``pos_x=p[0],pos_y=p[1]``; a
column whose name really is ``p[0]`` is taken as it is). Times need not be uniform:
jittered or irregular time stamps are resampled onto a regular grid like a log's
(:mod:`pmol.io.logs`), and the report says so (``timing``: the spread of the
intervals). An empty or NaN cell is a missing value: a missing
setpoint is not held (``NO_SETPOINT``), a missing position is interpolated only
between valid samples at most ``max_gap`` apart (else ``POSITION_INVALID``). An
axis without setpoint or position columns is dropped on every sample.
"""

from __future__ import annotations

import csv
import os
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

from pmol.errors import InputError
from pmol.io._segments import Drop
from pmol.io.logs._import import (
    ImportOptions,
    LogFacts,
    LogImport,
    finish_import,
    log_path,
    mode_spans,
)
from pmol.io.logs._resample import Grid, Stream, hold, resample, state_at
from pmol.validate import AXES

MAP_KEYS = ("t", "mode") + tuple(f"{g}_{a}" for g in ("setpoint", "pos", "ref") for a in AXES)
TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6}
LENGTH_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3}
_NAN_CELLS = {"", "nan", "NaN", "NAN", "null", "NULL", "None", "NA", "N/A", "-"}


def parse_column_map(text: str, where: str = "--map") -> dict[str, str]:
    """``"t=timestamp,setpoint_x=target_x"`` -> ``{"t": "timestamp", ...}``."""
    out: dict[str, str] = {}
    for item in (p.strip() for p in str(text).split(",")):
        if not item:
            continue
        key, sep, col = item.partition("=")
        key, col = key.strip().lower(), col.strip()
        if not sep or not col:
            raise InputError(where, "items KEY=COLUMN separated by commas", item)
        if key not in MAP_KEYS:
            raise InputError(where, f"keys among {', '.join(MAP_KEYS)}", key)
        if key in out:
            raise InputError(where, "each key once", key)
        out[key] = col
    return out


_VECTOR = re.compile(r"^(?P<col>.+)\[(?P<k>\d+)\]$")


def _split_spec(spec: str, names: list[str]) -> tuple[str, int | None]:
    """``"p[1]"`` -> ``("p", 1)`` unless the file has a column named ``p[1]``."""
    m = _VECTOR.match(spec)
    if m is None or spec in names or spec.lower() in (n.lower() for n in names):
        return spec, None
    return m.group("col").strip(), int(m.group("k"))


def _column_index(names: list[str], col: str) -> int | None:
    hits = [i for i, n in enumerate(names) if n == col] or [
        i for i, n in enumerate(names) if n.lower() == col.lower()
    ]
    return hits[0] if hits else None


def read_header(path: Path, delimiter: str) -> tuple[list[str], list[str], int]:
    """The column names, the file's lines and the index of the header line."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InputError(path.name, "a UTF-8 text (CSV) file", str(exc)) from exc
    lines = text.splitlines()
    k = 0
    while k < len(lines) and (not lines[k].strip() or lines[k].lstrip().startswith("#")):
        k += 1
    if k >= len(lines):
        raise InputError(path.name, "a header line with the column names", "an empty file")
    names = [c.strip() for c in next(csv.reader([lines[k]], delimiter=delimiter))]
    return names, lines, k


def read_table(path: Path, wanted: list[str], delimiter: str) -> tuple[dict, np.ndarray]:
    """Columns ``wanted`` (str cells; ``COL[k]``: element ``k`` of a vector cell) and the
    file line number of each row."""
    names, lines, k = read_header(path, delimiter)
    specs = {}
    for want in wanted:
        col, elem = _split_spec(want, names)
        i = _column_index(names, col)
        if i is None:
            raise InputError(f"{path.name}: --map", f"a column {col!r} in the file", names)
        specs[want] = (i, elem, col)
    rows, line_no = [], []
    width = len(names)
    body = [(n, ln) for n, ln in enumerate(lines[k + 1 :], start=k + 2)]
    body = [(n, ln) for n, ln in body if ln.strip() and not ln.lstrip().startswith("#")]
    try:
        parsed = list(csv.reader([ln for _, ln in body], delimiter=delimiter))
    except csv.Error as exc:  # pragma: no cover - the csv module is lenient
        raise InputError(path.name, "CSV rows", str(exc)) from None
    for (n, _), cells in zip(body, parsed, strict=True):
        if len(cells) < width:
            cells += [""] * (width - len(cells))
        row = []
        for want in wanted:
            i, elem, col = specs[want]
            cell = cells[i].strip()
            if elem is not None:
                cell = _element(cell, elem, f"{path.name}: line {n}, column {col!r}")
            row.append(cell)
        rows.append(row)
        line_no.append(n)
    cols = {c: [r[j] for r in rows] for j, c in enumerate(wanted)}
    return cols, np.array(line_no, dtype=np.int64)


def _element(cell: str, k: int, where: str) -> str:
    """Element ``k`` of a vector cell (``[a, b, c]``, ``(a b c)``, ``a;b;c``); an empty cell
    stays empty (missing)."""
    inner = cell.strip()
    if inner in _NAN_CELLS:
        return ""
    if inner[:1] in "[(" and inner[-1:] in "])":
        inner = inner[1:-1]
    parts = [p for p in re.split(r"[,;\s]+", inner.strip()) if p]
    if k >= len(parts):
        raise InputError(where, f"a vector with an element {k}", cell)
    return parts[k]


def parse_numbers(cells: list[str], col: str, path: Path, lines: np.ndarray) -> np.ndarray:
    out = np.empty(len(cells))
    for i, c in enumerate(cells):
        if c in _NAN_CELLS:
            out[i] = np.nan
            continue
        try:
            out[i] = float(c)
        except ValueError:
            hint = " (a vector cell: map one element, COLUMN[k])" if c[:1] in "[(" else ""
            raise InputError(
                f"{path.name}: line {lines[i]}, column {col!r}", f"a number{hint}", c
            ) from None
    return out


def timing_note(t: np.ndarray, dt: float) -> str | None:
    """What the time stamps were like when they are not regular (some interval more than
    10 % from the median), else None."""
    t = np.asarray(t, dtype=float)
    d = np.diff(np.sort(t[np.isfinite(t)]))
    d = d[d > 0]
    if d.size < 2:
        return None
    med = float(np.median(d))
    off = np.abs(d - med) > 0.1 * med
    if not off.any():
        return None
    return (
        f"irregular time stamps ({int(off.sum())} of {d.size} intervals more than 10% from "
        f"the median {med * 1e3:.4g} ms; {d.min() * 1e3:.4g} to {d.max() * 1e3:.4g} ms, "
        f"standard deviation {np.std(d) * 1e3:.3g} ms): resampled onto a regular grid of "
        f"{dt * 1e3:.4g} ms"
    )


def _column_map(options: ImportOptions) -> dict[str, str]:
    """The checked column map and units of a CSV import."""
    columns = options.columns
    if columns is None:
        raise InputError(
            "--map",
            "a column map for a CSV log, e.g. t=time,setpoint_x=target_x,...,pos_z=z",
            None,
        )
    cmap = parse_column_map(columns) if isinstance(columns, str) else dict(columns)
    for key in cmap:
        if key not in MAP_KEYS:
            raise InputError("--map", f"keys among {', '.join(MAP_KEYS)}", key)
    if "t" not in cmap:
        raise InputError("--map", "a time column: t=COLUMN", sorted(cmap))
    if not any(f"setpoint_{a}" in cmap and f"pos_{a}" in cmap for a in AXES):
        raise InputError(
            "--map", "setpoint_A and pos_A columns for at least one axis A", sorted(cmap)
        )
    if options.time_unit not in TIME_UNITS:
        raise InputError("--time-unit", f"one of {', '.join(TIME_UNITS)}", options.time_unit)
    if options.length_unit not in LENGTH_UNITS:
        raise InputError("--length-unit", f"one of {', '.join(LENGTH_UNITS)}", options.length_unit)
    if str(options.frame).lower() not in ("enu", "ned"):
        raise InputError("--frame", "'enu' or 'ned'", str(options.frame).lower())
    return cmap


def _to_enu(frame: str) -> dict[str, tuple[int, float]]:
    """File axis -> (ENU axis, sign)."""
    if frame == "ned":
        return {"x": (1, 1.0), "y": (0, 1.0), "z": (2, -1.0)}
    return {"x": (0, 1.0), "y": (1, 1.0), "z": (2, 1.0)}


def _stream(
    label: str, group: str, cmap: dict[str, str], num: dict, tt: np.ndarray, frame: str, lu: float
) -> Stream | None:
    """The ``setpoint`` or ``pos`` columns of the axes that have both, as an ENU stream."""
    to_enu = _to_enu(frame)
    axes, vals, fields = [], [], []
    for a in AXES:
        key = f"{group}_{a}"
        if key in cmap and f"setpoint_{a}" in cmap and f"pos_{a}" in cmap:
            e, sign = to_enu[a]
            axes.append(e)
            vals.append(num[key] * lu * sign)
            unit = "" if lu == 1.0 else f"*{lu:g}"
            fields.append(("-" if sign < 0 else "") + cmap[key] + unit)
    if not axes:
        return None
    role = "setpoint" if group == "setpoint" else "position"
    return Stream(label, tt, np.column_stack(vals), tuple(axes), tuple(fields), role)


def _route(label: str, cmap, num, tt, grid: Grid, frame: str, lu: float, max_gap):
    """The route of the ``ref_*`` columns (held on the grid), or ``None`` without them."""
    ref_keys = [f"ref_{a}" for a in AXES]
    if not any(k in cmap for k in ref_keys):
        return None
    if not all(k in cmap for k in ref_keys):
        raise InputError("--map", "all of ref_x, ref_y, ref_z or none", sorted(cmap))
    to_enu = _to_enu(frame)
    rv = np.column_stack([num[f"ref_{a}"] * lu * to_enu[a][1] for a in AXES])
    order = [None, None, None]
    for a in AXES:
        order[to_enu[a][0]] = AXES.index(a)
    rv = rv[:, order]
    r_s = Stream(Path(label).name, tt, rv, (0, 1, 2), tuple(cmap[k] for k in ref_keys), "setpoint")
    r = hold(r_s, grid.t, max_gap, label)
    grid.drop[...] |= np.where(r.gap | r.missing, int(Drop.NO_SETPOINT), 0)
    ref_values, t = r.values, grid.t

    def route(tq: np.ndarray) -> np.ndarray:
        return ref_values[np.searchsorted(t, tq - 1e-9)]

    return route


def _modes(raw: list[str], tt: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, dict, tuple]:
    """The ``mode`` column (numbers or names) on the grid, its names and spans."""
    try:
        codes = np.array([int(float(c)) for c in raw], dtype=np.int64)
        names = {int(c): str(int(c)) for c in np.unique(codes)}
    except ValueError:
        labels = list(dict.fromkeys(raw))
        names = {i: lab for i, lab in enumerate(labels)}
        inv = {lab: i for i, lab in names.items()}
        codes = np.array([inv[c] for c in raw], dtype=np.int64)
    mode = state_at(tt, codes, t, -1).astype(np.int64)
    return mode, names, mode_spans(tt, codes, names, float(t[0]), float(t[-1]))


def import_csv(source: str | os.PathLike, options: ImportOptions) -> LogImport:
    """Read a CSV log with a column map into a uniform :class:`Flight` (ENU).

    Parameters
    ----------
    source
        The CSV file (a header line with column names; ``#`` lines skipped).
    options
        :class:`~pmol.io.ImportOptions` with ``columns`` (the map: a dict or
        ``"key=column,..."``; see the module notes), ``time_unit``, ``length_unit``
        and ``frame`` (units of the time and length columns, and the file's axes
        frame), ``delimiter`` (cell separator); ``dt`` defaults to the typical
        interval of the position samples.
    """
    path = log_path(source)
    cmap = _column_map(options)
    frame = str(options.frame).lower()
    choice = f"column map ({frame.upper()}, {options.time_unit}, {options.length_unit})"
    return import_table(path, cmap, options, fmt="csv", setpoint_choice=choice)


def import_table(
    path: Path,
    cmap: dict[str, str],
    options: ImportOptions,
    *,
    fmt: str,
    setpoint_choice: str,
    time_unit: str | None = None,
    times: Callable[[np.ndarray], np.ndarray] | None = None,
    notes: dict | None = None,
    warnings: list[str] | None = None,
) -> LogImport:
    """The import of a table whose column map is known (CSV, Crazyflie logs).

    ``time_unit`` overrides the options'; ``times`` maps the raw time column (in its
    unit's numbers) before scaling (e.g. unwrapping a clock).
    """
    frame, lu = str(options.frame).lower(), LENGTH_UNITS[options.length_unit]
    unit = options.time_unit if time_unit is None else time_unit
    name = str(path)
    wanted = list(dict.fromkeys(cmap.values()))
    cells, lines = read_table(path, wanted, options.delimiter)
    num = {k: parse_numbers(cells[c], c, path, lines) for k, c in cmap.items() if k != "mode"}
    raw_t = num["t"] if times is None else times(num["t"])
    t_raw = raw_t * TIME_UNITS[unit]
    finite_t = t_raw[np.isfinite(t_raw)]
    if finite_t.size < 2:
        raise InputError(f"{path.name}: column {cmap['t']!r}", "at least 2 times", finite_t.size)
    t0 = float(finite_t.min())
    tt = t_raw - t0
    sp_s = _stream(path.name, "setpoint", cmap, num, tt, frame, lu)
    po_s = _stream(path.name, "pos", cmap, num, tt, frame, lu)
    grid = resample([sp_s], [po_s], options.dt, options.max_gap, name, "position samples")
    route = None
    if options.ref is None:
        route = _route(name, cmap, num, tt, grid, frame, lu, options.max_gap)
    mode = np.full(grid.t.size, -1, dtype=np.int64)
    names: dict[int, str] = {}
    modes: tuple = ()
    if "mode" in cmap:
        mode, names, modes = _modes(cells[cmap["mode"]], tt, grid.t)
    fields = {}
    for j, ax in enumerate(AXES):
        fields[ax] = {
            "setpoint": sp_s.field(j) if j in sp_s.axes else "none in the file",
            "position": po_s.field(j) if j in po_s.axes else "none in the file",
        }
    all_notes = {"t0_s": t0, "map": cmap, **(notes or {})}
    timing = timing_note(tt, grid.dt)
    if timing is not None:
        all_notes["timing"] = timing
    facts = LogFacts(
        source=name,
        fmt=fmt,
        firmware="",
        mode=mode,
        mode_names=names,
        modes=modes,
        setpoint_choice=setpoint_choice,
        fields=fields,
        warnings=list(warnings or []),
        file_bytes=path.stat().st_size,
        intact_bytes=None,
        notes=all_notes,
        default_vehicle=path.stem,
        route=route,
        window_default=True,
    )
    return finish_import(grid, facts, options)
