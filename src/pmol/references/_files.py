"""Route files, and the ``[reference]`` table of scenario and route files.

A route is either a TOML file with ``dt`` and a ``[reference]`` table (a
scenario file is one too) or a CSV with the columns ``t, ref_x, ref_y, ref_z``
(s, m; uniform ``t``, within :data:`pmol.validate.TIME_RTOL`), e.g. from
``pmol excite``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from pmol.errors import InputError
from pmol.references._routes import SHAPES, Route
from pmol.validate import (
    choice,
    nonnegative,
    only_keys,
    positive,
    read_toml,
    required,
    sample_count,
    sample_period,
    table,
    uniform_times,
    vector,
)

REFERENCE_KEYS = ("waypoints", "shape", "segment_time", "final_hold")
#: Largest coordinate (m) of a waypoint or start point: beyond it a route (or its
#: squares in the learning filters) stops being a flight.
MAX_COORDINATE = 1e7
#: Planned bytes per sample of learning on a route file (route, records, filters).
ROUTE_BYTES = 4096


def coordinates(where: str, value: Any) -> np.ndarray:
    """A point ``[x, y, z]`` (m), each coordinate within :data:`MAX_COORDINATE`."""
    out = vector(where, value, unit="m")
    if np.any(np.abs(out) > MAX_COORDINATE):
        raise InputError(where, f"coordinates within +-{MAX_COORDINATE:g} m", value)
    return out


def route_from_table(where: str, value: Any, dt: float) -> Route:
    """A ``[reference]`` table as a :class:`Route`, every field checked (``where`` its name)."""
    ref = table(where, value)
    only_keys(where, ref, REFERENCE_KEYS)
    raw = required(where, ref, "waypoints")
    if not isinstance(raw, list) or len(raw) < 2:
        raise InputError(f"{where}.waypoints", "a list of at least 2 points [x, y, z] (m)", raw)
    waypoints = np.array([coordinates(f"{where}.waypoints[{i}]", w) for i, w in enumerate(raw)])
    shape = choice(f"{where}.shape", ref.get("shape", "minjerk"), SHAPES)
    seg = positive(f"{where}.segment_time", ref.get("segment_time", 1.5), unit="s")
    if seg < dt:
        raise InputError(f"{where}.segment_time", f"at least dt = {dt} s", seg)
    hold = nonnegative(f"{where}.final_hold", ref.get("final_hold", 1.5), unit="s")
    return Route(waypoints, shape, seg, hold)


def _load_toml(p: Path) -> tuple[np.ndarray, float]:
    data = read_toml(p)
    if "reference" not in data or "dt" not in data:
        raise InputError(str(p), "a TOML file with dt and a [reference] table", sorted(data))
    dt = sample_period(f"{p}: dt", data["dt"])
    route = route_from_table(f"{p}: reference", data["reference"], dt)
    moving = (route.waypoints.shape[0] - 1) * route.segment_time
    sample_count(
        route.duration,
        dt,
        ROUTE_BYTES,
        where_dt=f"{p}: dt",
        where_duration=f"{p}: reference."
        + ("segment_time" if moving >= route.final_hold else "final_hold"),
    )
    return route.sample(dt).positions, dt


def _load_csv(p: Path) -> tuple[np.ndarray, float]:
    with open(p, encoding="utf-8", errors="replace") as fh:  # OSError propagates
        header, header_line, rows = None, 0, 0
        for line_no, line in enumerate(fh, 1):
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            if header is None:
                header, header_line = line, line_no
            else:
                rows += 1
                if rows >= 2:
                    break
    if header is None:
        raise InputError(str(p), "a CSV with a header t, ref_x, ref_y, ref_z", "an empty file")
    names = [h.strip() for h in header.strip().split(",")]
    need = ["t", "ref_x", "ref_y", "ref_z"]
    missing = [n for n in need if n not in names]
    if missing:
        raise InputError(f"{p}: columns", f"at least {need}", names, hint=f"missing {missing}")
    if rows < 2:
        raise InputError(str(p), "at least 2 rows of numbers under the header", rows)
    try:
        data = np.loadtxt(
            p,
            delimiter=",",
            comments="#",
            skiprows=header_line,
            usecols=[names.index(n) for n in need],
            ndmin=2,
        )
    except ValueError as exc:
        raise InputError(str(p), "numbers in every row", None, hint=str(exc)) from None
    bad = ~np.all(np.isfinite(data), axis=1)
    if bad.any():
        k = int(np.argmax(bad))
        raise InputError(f"{p}: row {k + 1}", "finite numbers", data[k].tolist())
    far = np.any(np.abs(data[:, 1:]) > MAX_COORDINATE, axis=1)
    if far.any():
        k = int(np.argmax(far))
        raise InputError(
            f"{p}: row {k + 1}", f"coordinates within +-{MAX_COORDINATE:g} m", data[k].tolist()
        )
    dt = uniform_times(data[:, 0], None, f"{p}: ", lambda k: f"row {k + 1}")
    return data[:, 1:4], dt


def load_route(path: str | os.PathLike) -> tuple[np.ndarray, float]:
    """``(positions (N, 3) m, dt s)`` of a route file (see the module doc)."""
    p = Path(path)
    if p.suffix.lower() == ".toml":
        return _load_toml(p)
    return _load_csv(p)
