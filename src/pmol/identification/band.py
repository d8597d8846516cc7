"""The frequency band over which an identified model can be trusted.

Rule (per axis, for the diagonal entry from the axis' setpoint to its position):
a frequency ``f`` is trusted when

1. the data carry the dynamics there: in the 1/3 octave around ``f``, the
   power of the model's simulated response to the axis' own setpoint exceeds
   the power of the simulation error (measured minus simulated output) by at
   least :data:`MIN_SNR_DB` dB (Hann-windowed periodograms of the first
   differences over the whole record); and
2. the model is certain there: the 1-sigma relative uncertainty of the
   frequency response, ``sqrt(g^H C g) / |G(j 2 pi f)|`` with ``C`` the
   covariance of the coefficients and ``g`` the gradient of ``G`` with respect
   to them, is at most :data:`MAX_REL_STD`.

The trusted band is the contiguous range of trusted frequencies (on a
logarithmic grid from ``1 / T`` to the Nyquist frequency) around the
frequency with the highest ratio in (1). The covariance assumes white
residuals, so the uncertainty is a lower bound when the model is not exact.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from pmol.identification.oe import OEFit
from pmol.lti.frequency import frequency_grid

__all__ = ["MIN_SNR_DB", "MAX_REL_STD", "band_power", "relative_std", "trusted_band"]

#: Least ratio (dB) of simulated-response power to simulation-error power.
MIN_SNR_DB = 10.0
#: Largest 1-sigma relative uncertainty of the frequency response.
MAX_REL_STD = 0.10
_GRID = 240


def band_power(x: NDArray, dt: float, f: NDArray) -> NDArray:
    """Power of ``x`` averaged over the 1/3 octave around each ``f`` (relative units).

    The periodogram is taken of the first difference of ``x`` with a Hann
    window: the difference whitens position-like signals, so the leakage of
    their large low-frequency content does not swamp the high frequencies.
    The difference scales every spectrum by the same ``|2 sin(pi f dt)|^2``,
    which cancels in the ratios the band rule uses.
    """
    x = np.diff(np.asarray(x, dtype=float))
    x = (x - x.mean()) * np.hanning(x.size)
    P = np.abs(np.fft.rfft(x)) ** 2
    fk = np.fft.rfftfreq(x.size, dt)
    r = 2.0 ** (1.0 / 6.0)
    c = np.concatenate([[0.0], np.cumsum(P[1:])])  # bins 1.. (no DC)
    lo = np.searchsorted(fk[1:], f / r, side="left")
    hi = np.searchsorted(fk[1:], f * r, side="right")
    near = 1 + np.clip(np.searchsorted(fk[1:], f), 0, fk.size - 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (c[hi] - c[lo]) / (hi - lo)
    return np.where(hi > lo, mean, P[near])


def relative_std(fit: OEFit, inp: int, f: NDArray) -> NDArray:
    """1-sigma relative uncertainty of the response from input ``inp`` at ``f`` (Hz)."""
    if fit.cov is None:
        return np.full(f.size, np.inf)
    n = fit.order
    w0 = fit.w0
    s = 2j * np.pi * f / w0  # normalised frequency
    den_n = fit.den / w0 ** np.arange(n + 1)
    inputs = list(fit.nums)
    k = inputs.index(inp)
    b_asc = np.asarray(fit.nums[inp], dtype=float)[::-1][:n] / w0 ** (n - np.arange(n))
    a = np.polyval(den_n, s)
    b = np.polyval(b_asc[::-1], s)
    G = b / a
    p = fit.cov.shape[0]
    grad = np.zeros((f.size, p), dtype=complex)
    for q in range(1, n + 1):  # dG / da'_q, a' = s^n + a'_1 s^(n-1) + ...
        grad[:, q - 1] = -G / a * s ** (n - q)
    for q in range(n):  # dG / db'_q (ascending powers)
        grad[:, n + k * n + q] = s**q / a
    var = np.einsum("fi,ij,fj->f", grad.conj(), fit.cov, grad).real
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.sqrt(np.maximum(var, 0.0)) / np.abs(G)


def trusted_band(
    response: NDArray, error: NDArray, dt: float, fit: OEFit, inp: int
) -> tuple[tuple[float, float], NDArray, NDArray, NDArray]:
    """Trusted band (Hz) of the entry from input ``inp``; also the grid and both criteria.

    Parameters
    ----------
    response
        ``(N,)`` simulated response of the output to input ``inp`` alone (m).
    error
        ``(N,)`` measured minus simulated output (m).
    dt
        Sample period (s).
    fit
        The model (for its coefficient covariance).
    inp
        Input index of the entry.

    Returns
    -------
    band : (float, float)
        ``(f_lo, f_hi)`` in Hz, ``(nan, nan)`` if no frequency qualifies.
    f, snr_db, rel_std : ndarray
        The grid (Hz), the response-to-error power ratio (dB) and the
        relative uncertainty on it.
    """
    f = frequency_grid(dt, lowest_hz=1.0 / (response.shape[0] * dt), log_points=_GRID)
    ps = band_power(response, dt, f)
    pe = band_power(error, dt, f)
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = 10 * np.log10(ps / np.maximum(pe, 1e-300))
    snr = np.where(np.isfinite(snr), snr, -np.inf)
    rel = relative_std(fit, inp, f)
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
