"""Shift files: a learned shift on its route, as ``pmol learn`` writes it.

A shift file is a CSV with the header line ``t,ref_x,ref_y,ref_z,setpoint_x,...,
shift_z`` (:data:`SHIFT_COLUMNS`) and one row per sample (17 significant digits):
the route (``ref_*``), the setpoint to command (``route + shift``) and the shift, in m,
at ``t = i dt`` (s). A live vehicle can load it and fly the setpoint.

Above the header, lines that start with ``#`` may say how the shift was learned: one
``# pmol <key>: <JSON>`` line per key (:func:`write_shift`'s ``header``, e.g. the route's
alignment in the flight learned from). CSV readers skip them with ``comment="#"``
(pandas) or ``comments="#"`` (numpy); :func:`read_shift` reads both parts.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pmol.errors import InputError
from pmol.io._atomic import atomic_path
from pmol.validate import AXES, sample_period, uniform_times

#: the columns of a shift file, in order
SHIFT_COLUMNS: tuple[str, ...] = ("t",) + tuple(
    f"{g}_{a}" for g in ("ref", "setpoint", "shift") for a in AXES
)


def write_shift(
    path: str | os.PathLike,
    shift: Any,
    route: Any,
    *,
    dt: float | None = None,
    header: dict[str, Any] | None = None,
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
    header
        What to keep above the CSV header, one ``# pmol <key>: <JSON>`` line per key
        (values JSON-serialisable).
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
    lines = [f"# pmol {k}: {json.dumps(v, separators=(',', ':'))}" for k, v in
             (header or {}).items()]  # fmt: skip
    path = Path(path)
    with atomic_path(path) as tmp:
        np.savetxt(tmp, data, delimiter=",", header="\n".join([*lines, ",".join(SHIFT_COLUMNS)]),
                   comments="", fmt="%.17g")  # fmt: skip
    return path


@dataclass(frozen=True)
class ShiftFile:
    """A shift file read back (:func:`read_shift`).

    Attributes
    ----------
    t
        ``(N,)`` times (s).
    dt
        Sample period (s).
    route, setpoint, shift
        ``(N, 3)`` m.
    header
        The ``# pmol <key>: <JSON>`` lines, by key.
    """

    t: np.ndarray
    dt: float
    route: np.ndarray
    setpoint: np.ndarray
    shift: np.ndarray
    header: dict[str, Any] = field(default_factory=dict)


def read_shift(path: str | os.PathLike, *, where: str = "shift file") -> ShiftFile:
    """Read a shift file written by :func:`write_shift` (``pmol learn``'s ``SHIFT.csv``).

    Raises
    ------
    InputError
        If ``path`` is not a shift file (naming ``where``: missing columns, non-finite or
        irregular rows).
    """
    p = Path(path)
    header: dict[str, Any] = {}
    names = None
    skip = 0
    with open(p, encoding="utf-8", errors="replace") as fh:  # OSError propagates
        for skip, line in enumerate(fh, 1):  # noqa: B007
            text = line.strip()
            if text.startswith("# pmol ") and ":" in text:
                key, _, value = text[7:].partition(":")
                try:
                    header[key.strip()] = json.loads(value)
                except ValueError:
                    header[key.strip()] = value.strip()
            elif text and not text.startswith("#"):
                names = [c.strip() for c in text.split(",")]
                break
    missing = [c for c in SHIFT_COLUMNS if names is None or c not in names]
    if missing:
        raise InputError(where, f"a shift file with columns {','.join(SHIFT_COLUMNS)}",
                         f"missing {missing}")  # fmt: skip
    try:
        data = np.loadtxt(p, delimiter=",", comments="#", skiprows=skip, ndmin=2,
                          usecols=[names.index(c) for c in SHIFT_COLUMNS])  # fmt: skip
    except ValueError as exc:
        raise InputError(where, "numbers in every row", None, hint=str(exc)) from None
    if data.shape[0] < 2 or not np.all(np.isfinite(data)):
        raise InputError(where, "at least 2 rows of finite numbers", f"{data.shape[0]} rows")
    dt = uniform_times(data[:, 0], None, f"{where}: ", lambda k: f"row {k + 1}")
    return ShiftFile(data[:, 0], dt, data[:, 1:4], data[:, 4:7], data[:, 7:10], header)
