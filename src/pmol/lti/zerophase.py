"""Robust (Q) filters and the preview rule.

The robust filter ``alpha_k`` of the seed is a zero-phase low pass. pmol makes it a
symmetric FIR filter of half-length ``K`` (zero phase exactly, DC gain 1), which
needs ``K`` samples of preview.

:func:`apply_with_preview` is the single place where the preview rule is
enforced: the output at sample ``t`` uses input samples up to ``t + available``
only. Where the filter would reach further, the last available sample is held
(a zero-order prediction), so the output stays bounded and causal with respect
to what the data give; where the record ends, its last sample is held, and
before it starts the signal is zero (at rest). The batch
and the sample-by-sample code paths both call this rule.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

from pmol.errors import InputError

__all__ = ["ZeroPhaseFIR", "apply_with_preview", "IDENTITY"]


@dataclass(frozen=True)
class ZeroPhaseFIR:
    """A symmetric FIR filter ``y[t] = sum_{i=-K..K} c_i x[t+i]``.

    Parameters
    ----------
    taps
        ``2 K + 1`` symmetric coefficients summing to 1.
    cutoff_hz
        The -6 dB frequency of the design (Hz), for reports; ``None`` for identity.
    """

    taps: NDArray[np.float64]
    cutoff_hz: float | None = None

    @property
    def half(self) -> int:
        """Half-length ``K``: the preview the filter needs (samples)."""
        return (len(self.taps) - 1) // 2

    @staticmethod
    def lowpass_half(cutoff_hz: float, dt: float) -> int:
        """Default half-length of :meth:`lowpass`, ``K = ceil(2.25 / (cutoff_hz dt))`` (>= 3)."""
        return max(3, int(np.ceil(2.25 / (cutoff_hz * dt))))

    @classmethod
    def lowpass(
        cls,
        cutoff_hz: float,
        dt: float,
        half: int | None = None,
        window: str | tuple = "hamming",
    ) -> ZeroPhaseFIR:
        """Windowed-sinc low pass with cutoff ``cutoff_hz`` (Hz).

        The default half-length spans 2.25 periods of the cutoff frequency,
        ``K = ceil(2.25 / (cutoff_hz dt))`` (at least 3; the quarter period keeps
        the outermost taps off a zero of the sinc). With the default Hamming
        window that gives better than 40 dB of attenuation one octave above the
        cutoff (a floor of about -55 dB); ``window=("kaiser", 8.6)`` lowers the
        floor to about -92 dB beyond twice the cutoff (-48 dB at 1.5 times), what
        a model inverse with a gain of thousands near Nyquist needs.
        """
        nyq = 0.5 / dt
        if not (isinstance(cutoff_hz, (int, float)) and 0 < cutoff_hz < nyq):
            raise InputError("cutoff_hz", f"a frequency in (0, {nyq:g}) Hz", cutoff_hz)
        if half is None:
            half = cls.lowpass_half(cutoff_hz, dt)
        taps = signal.firwin(2 * half + 1, cutoff_hz, fs=1.0 / dt, window=window)
        taps = 0.5 * (taps + taps[::-1])
        return cls(taps / taps.sum(), float(cutoff_hz))

    def response(self, f_hz: ArrayLike, dt: float) -> NDArray[np.float64]:
        """Real (zero-phase) frequency response at ``f_hz``."""
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        k = np.arange(-self.half, self.half + 1)
        return (self.taps[None, :] * np.cos(2 * np.pi * f[:, None] * dt * k[None, :])).sum(axis=1)


IDENTITY = ZeroPhaseFIR(np.ones(1))


def apply_with_preview(
    x: ArrayLike, fir: ZeroPhaseFIR = IDENTITY, available: int | None = None
) -> NDArray[np.float64]:
    """Filter ``x`` ``(N, c)`` so that output ``t`` uses ``x[.. t + available]`` only.

    Parameters
    ----------
    x
        Input samples, ``(N, c)``.
    fir
        The zero-phase filter (default: identity).
    available
        How many samples beyond ``t`` are available at ``t`` (may be negative);
        ``None`` means the whole record is available. Samples beyond the
        available ones, and beyond the end of the record, are replaced by the
        last one that is available; samples before the start are zero (the
        signals are deviations of a vehicle at rest before its flight).

    Returns
    -------
    ndarray, shape (N, c)
    """
    x = np.asarray(x, dtype=float)
    N = x.shape[0]
    t = np.arange(N)
    K = fir.half
    out = np.zeros_like(x)
    limit = t + (available if available is not None else N)
    for i, c in zip(range(-K, K + 1), fir.taps, strict=True):
        j = np.minimum(t + i, limit)
        idx = np.clip(j, 0, N - 1)
        out += c * np.where((j >= 0)[:, None], x[idx], 0.0)
    return out
