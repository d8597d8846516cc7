"""Route files.

A route is either a TOML file with ``dt`` and a ``[reference]`` table (a
scenario file is one too) or a CSV with the columns ``t, ref_x, ref_y, ref_z``
(s, m; uniform ``t``), e.g. from ``pmol excite``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pmol.errors import InputError
from pmol.references.routes import Route
from pmol.validate import read_toml

__all__ = ["load_route"]


def load_route(path: str | os.PathLike) -> tuple[np.ndarray, float]:
    """``(positions (N, 3) m, dt s)`` of a route file (see the module doc)."""
    p = Path(path)
    if p.suffix.lower() == ".toml":
        data = read_toml(p)
        if "reference" not in data or "dt" not in data:
            raise InputError(str(p), "a TOML file with dt and a [reference] table", sorted(data))
        ref = data["reference"]
        dt = data["dt"]
        route = Route(
            ref.get("waypoints"),
            ref.get("shape", "minjerk"),
            ref.get("segment_time", 1.5),
            ref.get("final_hold", 1.5),
        )
        return route.sample(dt).positions, float(dt)
    with open(p) as fh:  # FileNotFoundError propagates
        header = fh.readline()
        while header.startswith("#"):
            header = fh.readline()
    names = [h.strip() for h in header.strip().split(",")]
    need = ["t", "ref_x", "ref_y", "ref_z"]
    missing = [n for n in need if n not in names]
    if missing:
        raise InputError(f"{p}: columns", f"at least {need}", names, hint=f"missing {missing}")
    try:
        data = np.loadtxt(
            p,
            delimiter=",",
            comments="#",
            skiprows=1,
            usecols=[names.index(n) for n in need],
            ndmin=2,
        )
    except ValueError as exc:
        raise InputError(str(p), "numbers in every row", None, hint=str(exc)) from None
    if not np.all(np.isfinite(data)):
        row = int(np.argmax(~np.all(np.isfinite(data), axis=1)))
        raise InputError(f"{p}: row {row + 1}", "finite numbers", data[row].tolist())
    t = data[:, 0]
    steps = np.diff(t)
    if t.size < 2 or np.any(steps <= 0):
        raise InputError(f"{p}: t", "strictly increasing times", None)
    dt = float((t[-1] - t[0]) / (t.size - 1))
    bad = np.abs(steps - dt) > 1e-6 * dt + 1e-9
    if np.any(bad):
        i = int(np.argmax(bad))
        raise InputError(
            f"{p}: t at row {i + 2}",
            f"uniform sampling, dt = {dt:.6g} s",
            f"a step of {steps[i]:.6g} s",
        )
    return data[:, 1:4], dt
