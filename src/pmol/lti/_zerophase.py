"""Robust (Q) filters and the preview rule: the one zero-phase filter application.

The robust filter ``alpha_k`` of the seed is a zero-phase low pass. pmol makes it a
symmetric FIR filter of half-length ``K`` (zero phase exactly, DC gain 1), which
needs ``K`` samples of preview.

:func:`apply_with_preview` is the one place where a zero-phase filter is applied
to a record, in batch; :meth:`ZeroPhaseFIR.stepper` gives the same numbers sample
by sample. The output at ``t`` is ``sum_i c_i x_e[min(t + i, t + available)]``:
it uses input samples up to ``t + available`` only, and where the filter would
reach further the last available sample is held (a zero-order prediction), so
the output stays bounded and causal with respect to what the data give.
``x_e`` is the record extended beyond its ends by the edge rule:

``"rest"`` (the learning laws, and the only rule with a preview limit or a stepper)
    zero before the start (the signals are deviations of a vehicle at rest
    before its flight), the last sample held after the end.
``"mirror"``, ``"hold"`` (trial-to-trial ILC, a whole recorded trial)
    mirrored about the first and last samples (``d c b | a b c d | c b a``,
    repeatedly for filters longer than the record), or both end samples held.
    A Q filter applied to a finished trial has no "before the start" to be at
    rest in; :mod:`pmol.ilc` measured why it mirrors by default.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal
from scipy.ndimage import correlate1d

from pmol.errors import InputError
from pmol.lti._stream import HeldStage, Ring

#: The edge rules of :func:`apply_with_preview` (see the module doc).
EDGES = ("rest", "mirror", "hold")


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

    def stepper(self, available: int | None, channels: int = 3) -> ZeroPhaseStepper:
        """Sample-by-sample :func:`apply_with_preview` (edge rule ``"rest"``)."""
        return ZeroPhaseStepper(self, available, channels)


IDENTITY = ZeroPhaseFIR(np.ones(1))


def _reach(fir: ZeroPhaseFIR, available: int | None) -> int:
    """``p``: the furthest sample ahead an output uses (may be negative)."""
    K = fir.half
    return K if available is None else min(int(available), K)


def _extend(x: NDArray, before: int, after: int, edges: str) -> NDArray:
    """``x`` with ``before`` and ``after`` samples added by the edge rule."""
    N = x.shape[0]
    j = np.arange(-before, N + after)
    if edges == "rest":
        out = x[np.clip(j, 0, N - 1)]
        out[:before] = 0.0
        return out
    if edges == "hold":
        return x[np.clip(j, 0, N - 1)]
    if N == 1:
        return x[np.zeros(j.size, dtype=int)]
    period = 2 * (N - 1)
    j = np.abs(j) % period
    return x[np.where(j > N - 1, period - j, j)]


def apply_with_preview(
    x: ArrayLike,
    fir: ZeroPhaseFIR = IDENTITY,
    available: int | None = None,
    *,
    edges: str = "rest",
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
        available ones are replaced by the last one that is available.
    edges
        How the record is extended beyond its ends (see the module doc):
        ``"rest"`` (default), ``"mirror"`` or ``"hold"`` (the last two only with
        ``available=None``).

    Returns
    -------
    ndarray, shape (N, c)
    """
    x = np.asarray(x, dtype=float)
    if edges not in EDGES:
        raise InputError("edges", f"one of {list(EDGES)}", edges)
    if edges != "rest" and available is not None:
        raise InputError("available", f"None (the whole record) with edges={edges!r}", available)
    N, K = x.shape[0], fir.half
    p = _reach(fir, available)
    if N == 0 or (K == 0 and p == 0):
        return x.copy()
    before = max(K, -p)
    ext = _extend(x, before, K, edges)
    taps = fir.taps.copy()
    tail = 0.0
    if p < K:  # taps beyond the preview act on the last available sample
        cut = max(p + 1 + K, 0)
        tail = float(taps[cut:].sum())
        taps[cut:] = 0.0
    # correlate1d: out[j] = sum_k taps[k] ext[j + k - K]; output t is at j = t + before
    out = correlate1d(ext, taps, axis=0, mode="constant")[before : before + N]
    if tail:
        out += tail * ext[before + p : before + p + N]
    return out


class ZeroPhaseStepper(HeldStage):
    """:func:`apply_with_preview` (edges ``"rest"``) one sample at a time.

    Holds a ring of the ``K + a + 1`` samples the output needs (``a`` the preview
    used, at most ``K``); output ``t`` is out once input ``t + a`` is in.
    """

    def __init__(self, fir: ZeroPhaseFIR, available: int | None, channels: int = 3) -> None:
        super().__init__()
        K = fir.half
        p = _reach(fir, available)
        ahead = max(p, 0)
        back = min(-K, p)  # the window covers x[t + back .. t + ahead]
        w = np.zeros(ahead - back + 1)
        for i, c in zip(range(-K, K + 1), fir.taps, strict=True):
            w[min(i, p) - back] += c
        self.fir = fir
        self.lookahead = ahead
        self._w = w
        self._ring = Ring(w.size, channels)

    def _feed(self, x: NDArray) -> NDArray | None:
        self._ring.append(x)
        if self.fed <= self.lookahead:
            return None
        return self._w @ self._ring.view()

    @property
    def weights(self) -> NDArray[np.float64]:
        """The weights of the ring (oldest sample first): output ``t`` is ``weights @ ring``."""
        return self._w

    def buffer_sizes(self) -> dict[str, int]:
        return {"ring": len(self._ring)}
