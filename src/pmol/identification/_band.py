"""The frequency band over which an identified model can be trusted.

Rule (per axis, for the direct path from the axis' setpoint to its position):
a frequency ``f`` is trusted when

1. the data carry the dynamics there: in the octave around ``f``, the power
   of the model's simulated response to the axis' own setpoint exceeds the
   power of the simulation error (measured minus simulated output) by at
   least :data:`MIN_SNR_DB` dB (Hann-windowed periodograms of the first
   differences, per segment, summed over the segments); and
2. the model is certain there: the 1-sigma relative uncertainty of the
   frequency response (from the parameter covariance) is at most
   :data:`MAX_REL_STD`.

The trusted band is the contiguous range of trusted frequencies (on a
logarithmic grid from ``1 / T`` of the longest segment to the Nyquist
frequency) around the frequency with the highest ratio in (1). The
covariance assumes white residuals, so the uncertainty is a lower bound when
the model is not exact.

The *excited band* is wider: the frequencies where the setpoint itself moves
(the power of its increments within :data:`EXCITED_DB` dB of its strongest
octave). A step excites every frequency; a smooth trajectory only its own
bandwidth. It decides which poles the data can support
(:data:`~pmol.identification.POLE_BAND_FACTOR`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
from numpy.typing import NDArray

from pmol.lti import frequency_grid

#: Least ratio (dB) of simulated-response power to simulation-error power.
MIN_SNR_DB = 0.0
#: Largest 1-sigma relative uncertainty of the frequency response.
MAX_REL_STD = 0.10
#: The excited band: where the setpoint's increments carry power within this many dB
#: of their strongest octave.
EXCITED_DB = 20.0
_GRID = 240
#: Width of the averaging band around each frequency (octaves).
_WIDTH_OCT = 1.0


def _grid(n: int, dt: float) -> NDArray:
    """240 log-spaced frequencies (Hz) from ``1 / (n dt)`` to 0.999 Nyquist."""
    return frequency_grid(dt, lowest_hz=1.0 / (n * dt), log_points=_GRID)


def band_power(x: NDArray, dt: float, f: NDArray) -> NDArray:
    """Power of ``x`` per FFT bin, averaged over the octave around each ``f`` (relative units).

    The periodogram is taken of the first difference of ``x`` with a Hann
    window: the difference whitens position-like signals, so the leakage of
    their large low-frequency content does not swamp the high frequencies.
    The difference scales every spectrum by the same ``|2 sin(pi f dt)|^2``,
    which cancels in the ratios the band rule uses. Frequencies without a bin
    in their band take the nearest bin.
    """
    x = np.diff(np.asarray(x, dtype=float))
    x = (x - x.mean()) * np.hanning(x.size)
    P = np.abs(np.fft.rfft(x)) ** 2
    fk = np.fft.rfftfreq(x.size, dt)
    r = 2.0 ** (_WIDTH_OCT / 2.0)
    c = np.concatenate([[0.0], np.cumsum(P[1:])])  # bins 1.. (no DC)
    lo = np.searchsorted(fk[1:], f / r, side="left")
    hi = np.searchsorted(fk[1:], f * r, side="right")
    near = 1 + np.clip(np.searchsorted(fk[1:], f), 0, fk.size - 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (c[hi] - c[lo]) / (hi - lo)
    return np.where(hi > lo, mean, P[near])


def _summed_power(xs: Sequence[NDArray], dt: float, f: NDArray) -> NDArray:
    """Band power summed over segments, each weighted by its length (energy, not density)."""
    total = np.zeros(f.size)
    for x in xs:
        if np.asarray(x).size >= 4:
            total += band_power(x, dt, f) / max(np.asarray(x).size, 1)
    return total


def trusted_band(
    responses: Sequence[NDArray],
    errors: Sequence[NDArray],
    dt: float,
    rel_std: Callable[[NDArray], NDArray],
) -> tuple[tuple[float, float], NDArray, NDArray, NDArray]:
    """Trusted band (Hz) of a path; also the grid and both criteria.

    Parameters
    ----------
    responses
        Per segment: the simulated response of the output to the path's input alone (m).
    errors
        Per segment: measured minus simulated output (m).
    dt
        Sample period (s).
    rel_std
        ``f (Hz) -> 1-sigma relative uncertainty`` of the path's frequency response.

    Returns
    -------
    band : (float, float)
        ``(f_lo, f_hi)`` in Hz, ``(nan, nan)`` if no frequency qualifies.
    f, snr_db, rel_std : ndarray
        The grid (Hz), the response-to-error power ratio (dB) and the
        relative uncertainty on it.
    """
    longest = max(np.asarray(r).size for r in responses)
    f = _grid(max(longest, 2), dt)
    ps = _summed_power(responses, dt, f)
    pe = _summed_power(errors, dt, f)
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = 10 * np.log10(ps / np.maximum(pe, 1e-300))
    snr = np.where(np.isfinite(snr), snr, -np.inf)
    rel = np.asarray(rel_std(f), dtype=float)
    ok = (snr >= MIN_SNR_DB) & (rel <= MAX_REL_STD)
    cand = np.flatnonzero(ok)
    if cand.size == 0:
        return (math.nan, math.nan), f, snr, rel
    k0 = int(cand[np.argmax(snr[cand])])
    lo = k0
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    hi = k0
    while hi < f.size - 1 and ok[hi + 1]:
        hi += 1
    return (float(f[lo]), float(f[hi])), f, snr, rel


def excited_band(inputs: Sequence[NDArray], dt: float) -> tuple[float, float]:
    """The band (Hz) where the setpoint moves (see the module doc); ``(nan, nan)`` if nowhere.

    Parameters
    ----------
    inputs
        Per segment: the setpoint of the axis (m).
    dt
        Sample period (s).
    """
    longest = max(np.asarray(x).size for x in inputs)
    f = _grid(max(longest, 2), dt)
    p = _summed_power(inputs, dt, f)
    if not np.any(p > 0):
        return (math.nan, math.nan)
    ok = np.flatnonzero(p >= p.max() * 10 ** (-EXCITED_DB / 10))
    return (float(f[ok[0]]), float(f[ok[-1]]))
