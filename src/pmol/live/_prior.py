"""A shift learned from a vehicle's own previous flight, applied live from the first sample.

``pmol learn`` writes ``SHIFT.csv`` with the columns ``t, ref_x, ref_y, ref_z,
setpoint_x, ..., shift_x, shift_y, shift_z`` (s, m; absolute route positions), below
optional ``#`` lines (:func:`pmol.io.write_shift`'s header: how it was learned).
:func:`load_prior` reads one and aligns it on a vehicle's live route by time: sample
``i`` of the route (at ``i dt``) gets the file's shift at the same time from its first
row, interpolated linearly between rows (the files of the same route and rate are
taken as they are), zero beyond the file's last row. The file's route at those times
must be the vehicle's route (within ``tolerance`` m): a shift learned on another route,
or another start point, is refused naming the sample where they part.

A vehicle (``pmol node vehicle --prior``) adds it to the shift it flies; a learner node
(``pmol node learner --prior NAME=SHIFT.csv``) adds it to what it learns live for that
vehicle and sends the sum (saturated at ``max_shift``): the live learning from the
sources comes on top of what the vehicle learned from its own last flight.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError

__all__ = ["PriorShift", "load_prior", "PRIOR_COLUMNS"]

PRIOR_COLUMNS = ("t", "ref_x", "ref_y", "ref_z", "shift_x", "shift_y", "shift_z")


@dataclass(frozen=True)
class PriorShift:
    """A previous flight's shift on the samples of a live route.

    Attributes
    ----------
    shift
        ``(N, 3)`` m: the shift for the route's samples (zero beyond the file).
    path
        The file it came from.
    covered
        Samples of the route the file covers (the rest are zero).
    ref_error
        Largest distance (m, per axis) between the file's route and the live one.
    """

    shift: NDArray[np.float64]
    path: str
    covered: int
    ref_error: float

    def flat(self) -> NDArray[np.float64]:
        """The shift as one contiguous vector, sample-major (for the per-sample paths)."""
        return np.ascontiguousarray(self.shift, dtype=float).reshape(-1)

    def describe(self) -> dict:
        """JSON-able summary (status files)."""
        return {
            "path": self.path,
            "samples": int(self.shift.shape[0]),
            "covered": self.covered,
            "ref_error_m": self.ref_error,
            "max_abs_shift_m": float(np.abs(self.shift).max()) if self.shift.size else 0.0,
        }


def _read(path: Path) -> dict[str, NDArray]:
    header, skip = "", 0
    try:
        with path.open(encoding="utf-8", errors="replace") as fh:
            for skip, line in enumerate(fh, 1):  # noqa: B007
                if line.strip() and not line.lstrip().startswith("#"):
                    header = line  # the ``# pmol <key>: ...`` lines above it say how it was learned
                    break
    except OSError as exc:
        raise InputError("--prior", "a readable SHIFT.csv (pmol learn --out)", str(exc)) from None
    names = [h.strip() for h in header.strip().split(",")]
    missing = [c for c in PRIOR_COLUMNS if c not in names]
    if missing:
        raise InputError(
            f"{path.name}: columns",
            f"the columns of pmol learn's SHIFT.csv {list(PRIOR_COLUMNS)}",
            names,
            hint=f"missing {missing}",
        )
    try:
        data = np.loadtxt(
            path,
            delimiter=",",
            comments="#",
            skiprows=skip,
            ndmin=2,
            usecols=[names.index(c) for c in PRIOR_COLUMNS],
        )
    except ValueError as exc:
        raise InputError(str(path), "numbers in every row", None, hint=str(exc)) from None
    if data.shape[0] < 2:
        raise InputError(str(path), "at least 2 rows", data.shape[0])
    if not np.all(np.isfinite(data)):
        k = int(np.argmax(~np.all(np.isfinite(data), axis=1)))
        raise InputError(f"{path.name}: row {k + 1}", "finite numbers", data[k].tolist())
    t = data[:, 0]
    if np.any(np.diff(t) <= 0):
        k = int(np.argmax(np.diff(t) <= 0))
        raise InputError(f"{path.name}: t", "increasing times", f"t[{k + 1}] = {t[k + 1]}")
    return {c: data[:, k] for k, c in enumerate(PRIOR_COLUMNS)}


def load_prior(
    path: str | os.PathLike,
    route: NDArray[np.float64],
    dt: float,
    *,
    tolerance: float = 0.05,
) -> PriorShift:
    """``path`` (``SHIFT.csv``) aligned on ``route`` (``(N, 3)`` m, absolute) sampled at ``dt``.

    Raises :class:`~pmol.errors.InputError` naming the column, row or sample at fault.
    """
    path = Path(path)
    cols = _read(path)
    route = np.asarray(route, dtype=float)
    N = route.shape[0]
    t_file = cols["t"] - cols["t"][0]
    t = np.arange(N) * float(dt)
    inside = t <= t_file[-1] + 1e-9 * max(1.0, t_file[-1])
    shift = np.zeros((N, 3))
    ref = np.zeros((N, 3))
    for k, ax in enumerate("xyz"):
        shift[:, k] = np.interp(t, t_file, cols[f"shift_{ax}"])
        ref[:, k] = np.interp(t, t_file, cols[f"ref_{ax}"])
    shift[~inside] = 0.0
    covered = int(inside.sum())
    err = np.abs(ref[inside] - route[inside]).max(axis=1) if covered else np.zeros(0)
    if covered and err.max() > tolerance:
        i = int(np.argmax(err > tolerance))
        raise InputError(
            f"{path.name}: ref at t = {t[i]:.4g} s",
            f"the vehicle's route within {tolerance} m (a shift from its own previous "
            "flight of this route and start point)",
            f"{err[i]:.4g} m away at sample {i}",
        )
    return PriorShift(shift, str(path), covered, float(err.max()) if covered else 0.0)
