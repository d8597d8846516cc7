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

Times need not be uniform: the samples are resampled like a log's
(:mod:`pmol.io.resample`). An empty or NaN cell is a missing value: a missing
setpoint is not held (``NO_SETPOINT``), a missing position is interpolated only
between valid samples at most ``max_gap`` apart (else ``POSITION_INVALID``). An
axis without setpoint or position columns is dropped on every sample.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np

from pmol.errors import InputError
from pmol.io.report import LogImport, finish_import, mode_spans
from pmol.io.resample import (
    Stream,
    combine,
    default_dt,
    hold,
    interpolate,
    make_grid,
    prepare,
    state_at,
)
from pmol.io.segments import Drop
from pmol.validate import AXES, sample_period

__all__ = ["import_csv", "parse_column_map", "MAP_KEYS", "TIME_UNITS", "LENGTH_UNITS"]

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


def _read_table(path: Path, wanted: list[str], delimiter: str) -> tuple[dict, np.ndarray]:
    """Columns ``wanted`` (str cells) and the file line number of each row."""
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
    names = [c.strip() for c in lines[k].split(delimiter)]
    index = {}
    for col in wanted:
        hits = [i for i, n in enumerate(names) if n == col] or [
            i for i, n in enumerate(names) if n.lower() == col.lower()
        ]
        if not hits:
            raise InputError(f"{path.name}: --map", f"a column {col!r} in the file", names)
        index[col] = hits[0]
    rows, line_no = [], []
    width = len(names)
    for n, ln in enumerate(lines[k + 1 :], start=k + 2):
        if not ln.strip() or ln.lstrip().startswith("#"):
            continue
        cells = ln.split(delimiter)
        if len(cells) < width:
            cells += [""] * (width - len(cells))
        rows.append([cells[index[c]].strip() for c in wanted])
        line_no.append(n)
    cols = {c: [r[j] for r in rows] for j, c in enumerate(wanted)}
    return cols, np.array(line_no, dtype=np.int64)


def _numbers(cells: list[str], col: str, path: Path, lines: np.ndarray) -> np.ndarray:
    out = np.empty(len(cells))
    for i, c in enumerate(cells):
        if c in _NAN_CELLS:
            out[i] = np.nan
            continue
        try:
            out[i] = float(c)
        except ValueError:
            raise InputError(
                f"{path.name}: line {lines[i]}, column {col!r}", "a number", c
            ) from None
    return out


def import_csv(
    source: str | os.PathLike,
    *,
    columns: Mapping[str, str] | str,
    time_unit: str = "s",
    length_unit: str = "m",
    frame: Literal["enu", "ned"] = "enu",
    delimiter: str = ",",
    dt: float | None = None,
    max_gap: float | None = None,
    on_gap: Literal["mark", "cut", "raise"] = "mark",
    ref: Callable[[np.ndarray], np.ndarray] | None = None,
    vehicle: str | None = None,
    scale: Any | None = None,
    start: Any | None = None,
    origin: Any | None = None,
) -> LogImport:
    """Read a CSV log with a column map into a uniform :class:`FlightRecord` (ENU).

    Parameters
    ----------
    source
        The CSV file (a header line with column names; ``#`` lines skipped).
    columns
        The map (a dict or ``"key=column,..."``; see the module notes).
    time_unit, length_unit, frame
        Units of the time and length columns, and the file's axes frame.
    delimiter
        Cell separator.
    dt, max_gap, on_gap, ref, vehicle, scale, start, origin
        As in :func:`pmol.io.ulog.import_ulog`; ``dt`` defaults to the typical
        interval of the position samples.
    """
    path = Path(source)
    if not path.is_file():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    cmap = parse_column_map(columns) if isinstance(columns, str) else dict(columns)
    for key in cmap:
        if key not in MAP_KEYS:
            raise InputError("--map", f"keys among {', '.join(MAP_KEYS)}", key)
    if "t" not in cmap:
        raise InputError("--map", "a time column: t=COLUMN", sorted(cmap))
    pairs = [a for a in AXES if f"setpoint_{a}" in cmap and f"pos_{a}" in cmap]
    if not pairs:
        raise InputError(
            "--map", "setpoint_A and pos_A columns for at least one axis A", sorted(cmap)
        )
    if time_unit not in TIME_UNITS:
        raise InputError("--time-unit", f"one of {', '.join(TIME_UNITS)}", time_unit)
    if length_unit not in LENGTH_UNITS:
        raise InputError("--length-unit", f"one of {', '.join(LENGTH_UNITS)}", length_unit)
    frame = str(frame).lower()
    if frame not in ("enu", "ned"):
        raise InputError("--frame", "'enu' or 'ned'", frame)
    if dt is not None:
        dt = sample_period("dt", dt)
    name = str(path)
    wanted = list(dict.fromkeys(cmap.values()))
    cells, lines = _read_table(path, wanted, delimiter)
    num = {k: _numbers(cells[c], c, path, lines) for k, c in cmap.items() if k != "mode"}
    t_raw = num["t"] * TIME_UNITS[time_unit]
    finite_t = t_raw[np.isfinite(t_raw)]
    if finite_t.size < 2:
        raise InputError(f"{path.name}: column {cmap['t']!r}", "at least 2 times", finite_t.size)
    t0 = float(finite_t.min())
    tt = t_raw - t0
    lu = LENGTH_UNITS[length_unit]
    # file axes -> ENU axes
    to_enu = (
        {"x": (1, 1.0), "y": (0, 1.0), "z": (2, -1.0)}
        if frame == "ned"
        else {"x": (0, 1.0), "y": (1, 1.0), "z": (2, 1.0)}
    )

    def stream(group: str, role: str) -> Stream | None:
        axes, vals, fields = [], [], []
        for a in AXES:
            key = f"{group}_{a}"
            if key in cmap and a in pairs:
                e, sign = to_enu[a]
                axes.append(e)
                vals.append(num[key] * lu * sign)
                unit = "" if lu == 1.0 else f"*{lu:g}"
                fields.append(("-" if sign < 0 else "") + cmap[key] + unit)
        if not axes:
            return None
        return Stream(path.name, tt, np.column_stack(vals), tuple(axes), tuple(fields), role)

    sp_s, po_s = stream("setpoint", "setpoint"), stream("pos", "position")
    sp_p, po_p = prepare(sp_s, name), prepare(po_s, name)
    dt_source = "argument" if dt is not None else "position samples"
    dt = float(dt) if dt is not None else default_dt(po_p[0])
    t = make_grid([(sp_p[0], sp_p[2])], [(po_p[0], po_p[2])], dt, name)
    sp_r = hold(sp_s, t, max_gap, name, sp_p)
    po_r = interpolate(po_s, t, max_gap, name, po_p)
    sp, covered = combine([sp_r], t.size)
    po, _ = combine([po_r], t.size)
    drop = np.zeros((t.size, 3), dtype=np.int64)
    drop |= np.where(sp["gap"] | po["gap"], int(Drop.GAP), 0)
    drop |= np.where(sp["missing"], int(Drop.NO_SETPOINT), 0)
    drop |= np.where(po["missing"], int(Drop.POSITION_INVALID), 0)
    for a in range(3):
        if not covered[a]:
            drop[:, a] = int(Drop.NO_SETPOINT) | int(Drop.POSITION_INVALID)

    route_fn = ref
    ref_keys = [f"ref_{a}" for a in AXES]
    if route_fn is None and any(k in cmap for k in ref_keys):
        if not all(k in cmap for k in ref_keys):
            raise InputError("--map", "all of ref_x, ref_y, ref_z or none", sorted(cmap))
        rv = np.column_stack([num[f"ref_{a}"] * lu * to_enu[a][1] for a in AXES])
        order = [None, None, None]
        for a in AXES:
            order[to_enu[a][0]] = AXES.index(a)
        rv = rv[:, order]
        r_s = Stream(path.name, tt, rv, (0, 1, 2), tuple(cmap[k] for k in ref_keys), "setpoint")
        r = hold(r_s, t, max_gap, name)
        drop |= np.where(r.gap | r.missing, int(Drop.NO_SETPOINT), 0)
        ref_values = r.values

        def route_fn(tq: np.ndarray) -> np.ndarray:
            return ref_values[np.searchsorted(t, tq - 1e-9)]

    mode = np.full(t.size, -1, dtype=np.int64)
    names: dict[int, str] = {}
    modes: tuple = ()
    if "mode" in cmap:
        raw = cells[cmap["mode"]]
        try:
            codes = np.array([int(float(c)) for c in raw], dtype=np.int64)
            names = {int(c): str(int(c)) for c in np.unique(codes)}
        except ValueError:
            labels = list(dict.fromkeys(raw))
            names = {i: lab for i, lab in enumerate(labels)}
            inv = {lab: i for i, lab in names.items()}
            codes = np.array([inv[c] for c in raw], dtype=np.int64)
        mode = state_at(tt, codes, t, -1).astype(np.int64)
        modes = mode_spans(tt, codes, names, float(t[0]), float(t[-1]))
    fields = {}
    for j, ax in enumerate(AXES):
        fields[ax] = {
            "setpoint": sp_s.field(j) if j in sp_s.axes else "none in the file",
            "position": po_s.field(j) if j in po_s.axes else "none in the file",
        }
    return finish_import(
        source=name,
        fmt="csv",
        firmware="",
        t=t,
        dt=dt,
        dt_source=dt_source,
        setpoint=sp["values"],
        pos=po["values"],
        drop=drop,
        mode=mode,
        mode_names=names,
        modes=modes,
        streams=(sp_r.stats, po_r.stats),
        setpoint_choice=f"column map ({frame.upper()}, {time_unit}, {length_unit})",
        fields=fields,
        gaps=tuple(sorted(sp_r.gaps + po_r.gaps, key=lambda g: (g.start, g.end))),
        n_interpolated=int(po["interpolated"].any(axis=1).sum()),
        max_time_offset=po_r.max_time_offset,
        warnings_=[],
        file_bytes=path.stat().st_size,
        intact_bytes=None,
        notes={"t0_s": t0, "map": cmap},
        on_gap=on_gap,
        ref=route_fn,
        vehicle=vehicle,
        scale=scale,
        start=start,
        origin=origin,
        default_vehicle=path.stem,
    )
