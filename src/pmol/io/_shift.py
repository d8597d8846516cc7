"""Shift files: a learned shift on its route, as ``pmol learn`` writes it.

A shift file is a CSV with the header line ``t,ref_x,ref_y,ref_z,setpoint_x,...,
shift_z`` (:data:`SHIFT_COLUMNS`) and one row per sample (17 significant digits):
the route (``ref_*``), the setpoint to command (``route + shift``) and the shift, in m,
at ``t = i dt`` (s). A live vehicle can load it and fly the setpoint.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from pmol.errors import InputError
from pmol.io._atomic import atomic_path
from pmol.validate import AXES, sample_period

#: the columns of a shift file, in order
SHIFT_COLUMNS: tuple[str, ...] = ("t",) + tuple(
    f"{g}_{a}" for g in ("ref", "setpoint", "shift") for a in AXES
)


def write_shift(
    path: str | os.PathLike, shift: Any, route: Any, *, dt: float | None = None
) -> Path:
    """Write ``shift`` on ``route`` to the shift file ``path`` atomically; return the path.

    Parameters
    ----------
    shift
        ``(N, 3)`` m, or a learned shift (:func:`pmol.learn_shift`: its ``shift`` and
        ``dt``).
    route
        ``(N, 3)`` absolute route (m), or a sampled route (:meth:`pmol.Route.sample`:
        its ``positions`` and ``dt``).
    dt
        Sample period (s), when neither ``shift`` nor ``route`` carries one; given
        with them, it must agree.
    """
    periods = [p for p in (getattr(shift, "dt", None), getattr(route, "dt", None), dt) if p]
    if not periods:
        raise InputError("dt", "the sample period (s) of the shift", None)
    step = sample_period("dt", periods[0])
    for p in periods[1:]:
        if not np.isclose(float(p), step, rtol=1e-9):
            raise InputError("dt", f"one sample period ({step} s) for shift and route", p)
    s = np.asarray(getattr(shift, "shift", shift), dtype=float)
    r = np.asarray(getattr(route, "positions", route), dtype=float)
    if r.ndim != 2 or r.shape[1] != 3:
        raise InputError("route", "shape (N, 3)", r.shape)
    if s.shape != r.shape:
        raise InputError("shift", f"the route's shape {r.shape}", s.shape)
    data = np.column_stack([np.arange(r.shape[0]) * step, r, r + s, s])
    path = Path(path)
    with atomic_path(path) as tmp:
        np.savetxt(tmp, data, delimiter=",", header=",".join(SHIFT_COLUMNS), comments="",
                   fmt="%.17g")  # fmt: skip
    return path
