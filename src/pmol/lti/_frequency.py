"""The frequency grid every frequency-domain check in pmol evaluates on.

A supremum over frequency is taken as the largest value on a grid; the grid is
logarithmic (so slow dynamics are resolved) from ``lowest_hz`` to
``highest * Nyquist``, optionally joined with a linear grid from 0 to that top
(so the band near Nyquist, where sampled inverses misbehave, is resolved too).
The callers' choices, stated once:

* the seed's convergence quantity (:mod:`pmol.transfer`): 400
  log-spaced points from 1 mHz to 0.999 Nyquist;
* ILC conditions (:mod:`pmol.ilc`): 400 log-spaced from 1 mHz and
  2001 linear from 0, both up to Nyquist inclusive;
* the trusted band of an identified model (:mod:`pmol.identification`): 240
  log-spaced from ``1 / T`` (the record length) to 0.999 Nyquist.

An integral over frequency (an H2 norm, :mod:`pmol.transfer`) is a mean
over :func:`midpoint_grid` instead: the midpoints of a uniform grid from 0 to
Nyquist (the midpoint rule).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError
from pmol.validate import sample_period


def frequency_grid(
    dt: float,
    *,
    lowest_hz: float = 1e-3,
    log_points: int = 400,
    linear_points: int = 0,
    highest: float = 0.999,
) -> NDArray[np.float64]:
    """Frequencies (Hz), increasing, for a system sampled at ``dt`` (s).

    Parameters
    ----------
    dt
        Sample period (s); Nyquist is ``0.5 / dt``.
    lowest_hz
        First point of the logarithmic part (Hz, > 0).
    log_points
        Points of the logarithmic part.
    linear_points
        Points of a linear part from 0 Hz (0: none); merged, duplicates removed.
    highest
        The top of both parts as a fraction of Nyquist, in (0, 1].
    """
    dt = sample_period("dt", dt)
    if not (0 < highest <= 1):
        raise InputError("highest", "a fraction of Nyquist in (0, 1]", highest)
    top = highest * 0.5 / dt
    if not (0 < lowest_hz < top):
        raise InputError("lowest_hz", f"a frequency in (0, {top:g}) Hz", lowest_hz)
    f = np.geomspace(lowest_hz, top, int(log_points))
    if linear_points:
        f = np.unique(np.concatenate([np.linspace(0.0, top, int(linear_points)), f]))
    return f


def midpoint_grid(dt: float, points: int = 4096) -> NDArray[np.float64]:
    """Midpoints (Hz) of ``points`` equal bands from 0 to Nyquist: ``mean(|H(f)|^2)`` over them
    is the midpoint rule for ``(1 / f_N) int_0^f_N |H(f)|^2 df``."""
    dt = sample_period("dt", dt)
    return (np.arange(int(points)) + 0.5) * (0.5 / dt) / int(points)
