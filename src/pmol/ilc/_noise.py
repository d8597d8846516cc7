r"""The Q-filter chosen from the data, and the trials file.

Noise through a learning update chatters: white measurement noise of ``sigma`` enters
every update at every frequency, while the error worth learning repeats from trial to
trial only in a band. :func:`choose_q` reads both off the trials flown so far:

* the noise, per axis, from **trial-to-trial differences**: the change of the measured
  error between two trials less what the model predicts the shift's change did,
  ``d = h_j - h_{j-1} + P (s_j - s_{j-1})``, is the two trials' noise (and slow model
  error); its first difference is dominated by the noise, ``var(diff d) = 4 sigma^2``,
  read robustly as ``sigma = 1.4826 MAD(diff d) / 2``. From one trial, the second
  difference of the error (``var = 6 sigma^2``: the flight itself is smooth at the
  sample rate) gives it;
* the band where the error repeats: where the (smoothed) periodogram of the measured
  error stands :data:`SNR_MIN` times above the noise's ``N sigma^2``; the Q-filter's
  cutoff is the top of that band (at least :data:`Q_MIN_HZ`).

The update then learns from the error low-passed (zero phase, 2nd-order Butterworth) at
that cutoff: nothing above the band where the error repeats enters the shift, so it never
chatters.

:class:`TrialsFile` writes every trial (its shift, flown positions, true and measured
error) as one JSON line **as soon as the trial ends**, appended with one ``write`` on a
file opened for appending and flushed to disk, so nothing flown is lost on any failure.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = ["choose_q", "lowpass", "QChoice", "TrialsFile", "SNR_MIN", "Q_MIN_HZ", "read_trials"]

#: The error repeats where its periodogram stands this many times above the noise's.
SNR_MIN = 10.0
#: Noise below this fraction of the largest error is negligible: no filter.
NOISE_NEGLIGIBLE = 1e-5
#: The data-chosen cutoff is never below this (Hz).
Q_MIN_HZ = 0.2
#: The noise is read off the band above ``TOP_BAND`` of the Nyquist frequency, where it
#: is flat: the band from ``NOISE_BAND`` holds no more than ``FLAT_RATIO`` times its power.
NOISE_BAND = 0.6
TOP_BAND = 0.8
FLAT_RATIO = 2.0
#: Bins of the periodogram's moving average.
SMOOTH_BINS = 5


@dataclass(frozen=True)
class QChoice:
    """The data's Q-filter: the noise estimate per axis (m) and the cutoff (Hz; None: the
    noise is negligible, no filter)."""

    noise_m: NDArray[np.float64]
    cutoff_hz: float | None
    source: str

    def describe(self) -> str:
        """One line: the noise and the cutoff."""
        cut = "none" if self.cutoff_hz is None else f"{self.cutoff_hz:.3g} Hz"
        mm = ", ".join(f"{1e3 * v:.3g}" for v in self.noise_m)
        return f"Q-filter from the data: noise ({mm}) mm ({self.source}), cutoff {cut}"


def _detrend(x: NDArray) -> NDArray:
    """``x`` less the line through its first and last samples (no jump at the wrap)."""
    ramp = np.linspace(0.0, 1.0, x.shape[0])[:, None]
    return x - x[0] - ramp * (x[-1] - x[0])


def _high_band_sigma(x: NDArray, dt: float, copies: float) -> NDArray:
    """The white noise's standard deviation per column of ``x`` from its periodogram in the
    top of the band (module doc), ``copies`` the number of noise records summed in ``x``;
    0 where that band is not flat (a falling spectrum is the flight's, not noise)."""
    n = x.shape[0]
    spec = np.abs(np.fft.rfft(_detrend(x), axis=0)) ** 2
    f = np.fft.rfftfreq(n, dt) / (0.5 / dt)
    low = np.median(spec[(f >= NOISE_BAND) & (f < TOP_BAND)], axis=0)
    top = np.median(spec[f >= TOP_BAND], axis=0)
    # the median of a chi-square(2) periodogram is ln 2 times its mean
    sigma = np.sqrt(top / (np.log(2.0) * copies * n))
    return np.where(low < FLAT_RATIO * np.maximum(top, 1e-300), sigma, 0.0)


def choose_q(measured: NDArray, shifts: NDArray, model, dt: float) -> QChoice:
    """The Q-filter's cutoff from the trials flown so far (module doc).

    Parameters
    ----------
    measured
        Measured errors of the trials so far ``(k, N, 3)`` (m), ``k >= 1``.
    shifts
        Their shifts ``(k, N, 3)`` (m).
    model
        The nominal model (a :class:`~pmol.models.VehicleModel`), for the shift's
        predicted effect between trials.
    dt
        Sample period (s).

    Returns
    -------
    QChoice
    """
    h = np.asarray(measured, dtype=float)
    k, N = h.shape[0], h.shape[1]
    if N < 16:
        return QChoice(np.zeros(3), None, "too short a trial")
    if k >= 2:
        ds = shifts[-1] - shifts[-2]
        d = h[-1] - h[-2] + model.discrete.run(ds)
        sigma = _high_band_sigma(d, dt, 2.0)
        source = f"trials {k - 2} and {k - 1}"
    else:  # one trial shows no repetition (nor the noise apart from the flight): no filter
        return QChoice(np.zeros(3), None, "one trial: nothing repeats yet")
    scale = max(float(np.abs(h[-1]).max()), 1e-12)
    if float(sigma.max()) <= NOISE_NEGLIGIBLE * scale:
        return QChoice(sigma, None, source)
    e = _detrend(h[-1])
    spec = np.abs(np.fft.rfft(e, axis=0)) ** 2
    kernel = np.ones(SMOOTH_BINS) / SMOOTH_BINS
    smooth = np.column_stack([np.convolve(spec[:, a], kernel, mode="same") for a in range(3)])
    f = np.fft.rfftfreq(N, dt)
    floor = N * np.maximum(sigma, 1e-12) ** 2
    above = smooth > SNR_MIN * floor[None, :]
    top = f[np.flatnonzero(above.any(axis=1))].max(initial=0.0)
    cutoff = float(min(max(top, Q_MIN_HZ), 0.45 / dt))
    return QChoice(sigma, None if cutoff >= 0.45 / dt else cutoff, source)


def lowpass(h: NDArray, dt: float, cutoff_hz: float | None) -> NDArray:
    """``h`` low-passed at ``cutoff_hz`` (zero phase, 2nd-order Butterworth, per column)."""
    if cutoff_hz is None or h.shape[0] < 16:
        return h
    from scipy.signal import butter, sosfiltfilt

    sos = butter(2, cutoff_hz * 2 * dt, output="sos")
    return sosfiltfilt(sos, h, axis=0)


class TrialsFile:
    """A JSON-lines file of the trials, one line appended per trial as it ends.

    Parameters
    ----------
    path
        The file (created, or truncated when it exists: one file per run).
    dt
        Sample period (s), written in the first line.
    """

    def __init__(self, path: str | os.PathLike, dt: float) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.path.write_text("")
        self._append({"format": "pmol-trials", "version": 1, "dt": float(dt)})

    def _append(self, row: dict) -> None:
        line = (json.dumps(row, separators=(",", ":")) + "\n").encode()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, line)  # one write on an O_APPEND file: the line lands whole
            os.fsync(fd)
        finally:
            os.close(fd)

    def write(self, trial: int, shift: NDArray, pos: NDArray, error: NDArray,
              measured: NDArray, note: str = "") -> None:  # fmt: skip
        """Append trial ``trial``: its shift, positions, true and measured errors (m)."""
        self._append({
            "trial": int(trial), "shift": np.round(shift, 9).tolist(),
            "pos": np.round(pos, 9).tolist(), "error": np.round(error, 9).tolist(),
            "measured_error": np.round(measured, 9).tolist(), "note": note,
        })  # fmt: skip


def read_trials(path: str | os.PathLike) -> tuple[float, list[dict]]:
    """A trials file's ``dt`` (s) and its trials (dicts of ``(N, 3)`` arrays, m); a last
    line cut short by a crash is left out."""
    dt, rows = float("nan"), []
    for line in Path(path).read_text().splitlines():
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            continue
        if row.get("format") == "pmol-trials":
            dt = float(row["dt"])
            continue
        for key in ("shift", "pos", "error", "measured_error"):
            row[key] = np.asarray(row[key], dtype=float)
        rows.append(row)
    return dt, rows
