r"""What repeats: the error a vehicle will make again on its next flight of a route.

From one or more earlier flights placed on the next route (:mod:`pmol.learn._align`), each
placement (a lap, or a whole flight) gives the tracking error ``e_j = route - position``
on the route's samples. :func:`repeating_error` estimates the part of the next flight's
error that these predict, and only that:

* **Several placements** (laps of one flight, or several flights): their weighted mean,
  each placement weighted by the inverse of its mean squared deviation from the others
  (an outlier lap counts less), then filtered per frequency by the Wiener factor
  ``Q(f) = S_r / (S_r + S_n / L)``, where ``S_n(f)`` (the error that does not repeat) is
  half the spectrum of the differences between placements, ``S_r = S_e - S_n`` the
  repeating part of the placements' spectrum ``S_e`` and ``L`` their number. All
  placements then beat any single one: their mean carries ``1/L`` of the non-repeating
  error, and ``Q`` removes what is left of it where it dominates.
* **One placement**: nothing tells what repeats but its noise floor: ``S_n`` is the level
  of the error's spectrum above :data:`NOISE_FROM_HZ` (white, the part of the error that
  no loop of a vehicle tracks), and ``Q = max(0, 1 - S_n / S_e)``.

``Q`` is never below 1 under the route's fundamental frequency (the band of the route
itself is learned), and is applied as a zero-phase filter (FFT with mirrored ends). The
band where ``Q >= 0.5`` is reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.signal import welch

__all__ = ["RepeatEstimate", "repeating_error", "route_fundamental", "NOISE_FROM_HZ"]

#: Above this frequency (Hz), a tracking error is taken as noise (no vehicle's position
#: loop tracks it: measured closed loops of quadrotors roll off below 2 Hz).
NOISE_FROM_HZ = 10.0
#: Welch segment length (s) of the spectra.
_SEGMENT = 8.0


@dataclass(frozen=True)
class RepeatEstimate:
    """The repeating error of one axis on the route's samples.

    Attributes
    ----------
    error
        ``(M,)`` the estimate (m), 0 where no placement covers the route.
    covered
        ``(M,)`` bool: a placement covers the sample.
    placements
        Number of placements used.
    band_hz
        The band where ``Q >= 0.5``: ``(f_lo, f_hi)`` (Hz).
    repeat_fraction
        Power fraction of the placements' error that repeats (``S_r / S_e``, overall), or
        NaN with one placement.
    method
        ``"placements"`` or ``"noise floor"``.
    weights
        The placements' weights.
    """

    error: NDArray[np.float64]
    covered: NDArray[np.bool_]
    placements: int
    band_hz: tuple[float, float]
    repeat_fraction: float
    method: str
    weights: tuple[float, ...]


def route_fundamental(route: NDArray, dt: float) -> float:
    """The route's fundamental frequency (Hz): the lowest frequency that carries a tenth
    of the peak of its motion's spectrum (1 / duration if it barely moves)."""
    x = np.asarray(route, dtype=float)
    x = x - x.mean(axis=0)
    n = x.shape[0]
    spec = np.sum(np.abs(np.fft.rfft(x * np.hanning(n)[:, None], axis=0)) ** 2, axis=1)
    f = np.fft.rfftfreq(n, dt)
    if n < 4 or spec[1:].max() <= 0:
        return 1.0 / (n * dt)
    k = int(np.argmax(spec[1:] >= 0.1 * spec[1:].max())) + 1
    return float(max(f[k], 1.0 / (n * dt)))


def _spectrum(x: NDArray, dt: float, nper: int) -> tuple[NDArray, NDArray]:
    f, p = welch(x, fs=1.0 / dt, nperseg=min(nper, x.size), detrend="constant")
    return f, p


def _apply(x: NDArray, dt: float, f_q: NDArray, q: NDArray) -> NDArray:
    """Zero-phase filter by the gain ``q(f_q)`` (FFT with mirrored ends)."""
    n = x.size
    pad = min(n - 1, max(int(2.0 / dt), 1))
    y = np.concatenate([x[pad:0:-1], x, x[-2 : -pad - 2 : -1]])
    Y = np.fft.rfft(y)
    f = np.fft.rfftfreq(y.size, dt)
    gain = np.interp(f, f_q, q, right=q[-1])
    return np.fft.irfft(Y * gain, y.size)[pad : pad + n]


def repeating_error(
    errors: list[NDArray],
    dt: float,
    fundamental_hz: float,
) -> RepeatEstimate:
    """The repeating error of one axis from placements ``errors`` (``(M,)`` each, NaN
    where uncovered; see the module doc)."""
    E = np.array([np.asarray(e, dtype=float) for e in errors])
    covered = np.any(np.isfinite(E), axis=0)
    L = E.shape[0]
    nper = max(int(_SEGMENT / dt), 16)
    if L >= 2:
        # weights: inverse mean squared deviation from the others' mean where both exist
        dev = np.empty(L)
        for j in range(L):
            others = np.nanmean(np.delete(E, j, axis=0), axis=0) if L > 2 else E[1 - j]
            ok = np.isfinite(E[j]) & np.isfinite(others)
            dev[j] = float(np.mean((E[j, ok] - others[ok]) ** 2)) if ok.any() else np.inf
        w = 1.0 / np.maximum(dev, 1e-18)
        w = np.where(np.isfinite(w), w, 0.0)
        W = np.where(np.isfinite(E), w[:, None], 0.0)
        mean = np.sum(np.where(np.isfinite(E), E, 0.0) * W, axis=0) / np.maximum(W.sum(0), 1e-300)
        # spectra over the samples every placement covers
        both = np.all(np.isfinite(E), axis=0)
        idx = np.flatnonzero(both)
        if idx.size >= 16:
            seg = slice(idx[0], idx[-1] + 1)
            Ec = np.where(np.isfinite(E[:, seg]), E[:, seg], 0.0)
            f, Se = _spectrum(Ec[0], dt, nper)
            Se = np.mean([_spectrum(e, dt, nper)[1] for e in Ec], axis=0)
            diffs = [Ec[j + 1] - Ec[j] for j in range(L - 1)]
            Sn = 0.5 * np.mean([_spectrum(d, dt, nper)[1] for d in diffs], axis=0)
            Sr = np.maximum(Se - Sn, 0.0)
            q = Sr / np.maximum(Sr + Sn / L, 1e-300)
            frac = float(np.sum(Sr) / max(np.sum(Se), 1e-300))
        else:
            f = np.array([0.0, 0.5 / dt])
            q = np.ones(2)
            frac = float("nan")
        method = "placements"
        est = np.where(covered, mean, 0.0)
        weights = tuple(float(v / max(w.sum(), 1e-300)) for v in w)
    else:
        e = E[0]
        est = np.where(covered, e, 0.0)
        ok = np.flatnonzero(covered)
        seg = est[ok[0] : ok[-1] + 1] if ok.size else est
        f, Se = _spectrum(seg, dt, nper)
        hi = f >= min(NOISE_FROM_HZ, 0.5 * f[-1])
        Sn = float(np.median(Se[hi])) if hi.any() else 0.0
        q = np.clip(1.0 - Sn / np.maximum(Se, 1e-300), 0.0, 1.0)
        frac = float("nan")
        method = "noise floor"
        weights = (1.0,)
    q = np.where(f <= fundamental_hz, 1.0, q)
    # a gain that falls and stays low: keep it monotone from the first drop (no islands of
    # learning among noise)
    est = _apply(est, dt, f, q)
    est = np.where(covered, est, 0.0)
    pass_band = f[q >= 0.5]
    band = (float(pass_band.min()), float(pass_band.max())) if pass_band.size else (0.0, 0.0)
    return RepeatEstimate(est, covered, L, band, frac, method, weights)
