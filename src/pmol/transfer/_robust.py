r"""The robust filter ``alpha_k`` chosen from the data (``robust_filter = "auto"``).

Every learning law inverts the learner's closed loop, whose gain grows towards the
Nyquist frequency: measurement noise in the sources' errors ``h_k`` comes out of
the inverse amplified by hundreds (1 mm of noise gives shifts of tens of metres on
the seed's vehicles, while the predicted error stays small: the vehicle does not
respond up there). A low pass on the learned shift is the seed's robust filter;
``"auto"`` uses the mildest one that makes the shift flyable:

1. The shift is learned with no filter; if the flyability guard
   (:func:`pmol.transfer.assess_shift`) accepts it with a margin (its chatter
   within half the guard's limit), that is the result: noise-free data keep their
   exact shift.
2. Otherwise a white-noise model predicts where to start: each source's noise
   ``sigma_k`` (m, per axis) is estimated from its own error (:func:`noise_level`:
   the smaller of the third-difference estimate of
   :func:`pmol.transfer.noise_std_estimate` and the content above a quarter
   of the sample rate), the noise reaching the shift through term ``k`` has the
   variance ``w_k^2 sum_a sigma_k,a^2 mean_f |Q(f)|^2 sum_i |H_k(f)[i, a]|^2``
   (``H_k`` the term's map from ``h_k``), and :func:`predicted_cutoff` is the
   highest cutoff that keeps it within :data:`NOISE_FRACTION` of the bound and its
   part above a quarter of the sample rate within half the chatter limit.
3. From that cutoff down, by factors of 0.8, the shift is learned again with each
   low pass and the first that passes the guard with margin is kept (down to
   :data:`MIN_CUTOFF_HZ`; if none passes, the last is used and the guard refuses it).
   The cutoff stays inside the trusted band of identified models.
4. The low pass is zero phase (:class:`~pmol.lti.ZeroPhaseFIR` with a
   Kaiser window, :data:`WINDOW`: its -92 dB floor matters behind an inverse with
   a gain of thousands) when every source leads by the samples it needs (its
   half-length on top of the inverse's preview; recorded sources always do);
   otherwise a causal Butterworth low pass on the learner's shift
   (:class:`CausalLowpass`, order 2, else 4), which needs no preview but lags.

``"lowpass"`` (zero phase, the same Kaiser window) and ``"causal-lowpass"`` with
a ``cutoff_hz`` ask for a filter directly; ``"none"`` for none.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

from pmol.errors import InputError
from pmol.lti import IDENTITY, DiscreteSS, ZeroPhaseFIR, block_diag
from pmol.models import VehicleModel
from pmol.results import StaticResult, one_line
from pmol.transfer._design import LawFilters, design_term
from pmol.transfer._fusion import noise_std_estimate
from pmol.transfer._guard import CHATTER_FRACTION, assess_shift
from pmol.transfer._laws import LearnedShift, SourceTerm, combine_terms
from pmol.validate import options_of

#: the robust filter kinds of ``[learning] robust_filter``
KINDS = ("auto", "none", "lowpass", "causal-lowpass")
#: the noise that reaches the shift may be this fraction of the bound on the shift (RMS)
NOISE_FRACTION = 0.02
#: lowest cutoff ``auto`` tries (Hz)
MIN_CUTOFF_HZ = 0.1
#: orders of the causal Butterworth low pass, tried in turn at each cutoff
CAUSAL_ORDERS = (2, 4)
#: order of an explicit ``causal-lowpass``
CAUSAL_ORDER = 2
#: window of the zero-phase low pass ``auto`` designs: a -92 dB floor (Hamming: -55 dB)
WINDOW = ("kaiser", 8.6)
_GRID = 2048


@dataclass(frozen=True)
class CausalLowpass:
    """A causal Butterworth low pass run on the learner's shift, from rest.

    Parameters
    ----------
    cutoff_hz
        -3 dB frequency (Hz).
    dt
        Sample period (s).
    order
        Butterworth order.
    """

    cutoff_hz: float
    dt: float
    order: int = CAUSAL_ORDER

    @property
    def system(self) -> DiscreteSS:
        """The filter as a 3-channel :class:`DiscreteSS` (the same on each axis)."""
        b, a = signal.butter(self.order, self.cutoff_hz, fs=1.0 / self.dt)
        A, B, C, D = signal.tf2ss(b, a)
        one = DiscreteSS(A, B, C, D, self.dt, f"butter{self.order}({self.cutoff_hz:g} Hz)")
        return block_diag([one] * 3, one.name)

    def apply(self, s: ArrayLike) -> NDArray[np.float64]:
        """The filtered shift ``(N, 3)`` (m)."""
        return self.system.run(np.asarray(s, dtype=float))

    def response(self, f_hz: ArrayLike) -> NDArray[np.complex128]:
        """Frequency response ``(len(f),)`` (the same on every axis)."""
        b, a = signal.butter(self.order, self.cutoff_hz, fs=1.0 / self.dt)
        _, h = signal.freqz(b, a, worN=np.atleast_1d(np.asarray(f_hz, float)), fs=1.0 / self.dt)
        return h


@dataclass
class RobustChoice(StaticResult):
    """The robust filter used, and why (:class:`pmol.Result`; always ``ok``).

    Attributes
    ----------
    kind
        ``"none"``, ``"lowpass"`` (zero-phase, ``q``) or ``"causal-lowpass"`` (``post``).
    q
        The zero-phase filter inside the terms (identity unless ``kind == "lowpass"``).
    post
        The causal low pass on the learner's shift, or None.
    cutoff_hz
        The cutoff (Hz), None for ``"none"``.
    requested
        What the scenario asked for (``"auto"`` or an explicit kind).
    reason
        One sentence on the choice.
    noise_std_m
        Noise estimated per source (m, per axis), where it was estimated.
    predicted_noise_rms_m
        RMS of the noise expected in the shift with the chosen filter (m).
    """

    kind: str
    q: ZeroPhaseFIR = IDENTITY
    post: CausalLowpass | None = None
    cutoff_hz: float | None = None
    requested: str = "auto"
    reason: str = ""
    noise_std_m: list[list[float]] = field(default_factory=list)
    predicted_noise_rms_m: float | None = None

    @property
    def ok(self) -> bool:
        """True: a filter was chosen."""
        return True

    @property
    def message(self) -> str:
        """One line: the filter and why."""
        cut = "" if self.cutoff_hz is None else f" at {self.cutoff_hz:.3g} Hz"
        return one_line(f"robust filter {self.kind}{cut}: {self.reason or self.requested}")

    def to_dict(self) -> dict:
        """JSON-able summary (``metrics.json`` ``robust_filter``)."""
        return {
            "kind": self.kind,
            "requested": self.requested,
            "cutoff_hz": self.cutoff_hz,
            "half_length": self.q.half,
            "causal_order": None if self.post is None else self.post.order,
            "reason": self.reason,
            "noise_std_m": self.noise_std_m,
            "predicted_noise_rms_m": self.predicted_noise_rms_m,
        }


def noise_level(h: ArrayLike, dt: float) -> NDArray[np.float64]:
    """White-noise standard deviation per axis (m) of an error ``h`` ``(N, 3)`` (module doc)."""
    h = np.asarray(h, dtype=float)
    d3 = noise_std_estimate(h)
    n = h.shape[0]
    if n < 16:
        return d3
    t = np.arange(n)
    X = np.column_stack([np.ones(n), t])
    coef, *_ = np.linalg.lstsq(X, h, rcond=None)
    spec = np.fft.rfft(h - X @ coef, axis=0)
    f = np.fft.rfftfreq(n, dt)
    spec[f <= 0.25 / dt] = 0.0
    high = np.fft.irfft(spec, n=n, axis=0)
    return np.minimum(d3, np.sqrt(2.0 * np.mean(high**2, axis=0)))


def _fits(filters: LawFilters, available: int | None, half: int) -> bool:
    """Whether a source's lead serves the inverse first and the zero-phase filter then."""
    if available is None:
        return True
    extra = int(filters.inverse.preview_needed) * (2 if filters.mid is not None else 1)
    return available - 1 - extra >= half


def explicit_filter(kind: str, cutoff_hz: float | None, dt: float) -> RobustChoice:
    """The robust filter of an explicit ``kind`` (not ``"auto"``)."""
    if kind == "none":
        return RobustChoice("none", requested=kind, reason="no robust filter (as asked)")
    if cutoff_hz is None:
        raise InputError("learning.robust_filter.cutoff_hz", f"a cutoff in Hz for {kind}", None)
    if kind == "lowpass":
        q = ZeroPhaseFIR.lowpass(float(cutoff_hz), dt, window=WINDOW)
        return RobustChoice(
            "lowpass", q=q, cutoff_hz=float(cutoff_hz), requested=kind, reason="as asked"
        )
    if kind == "causal-lowpass":
        post = CausalLowpass(float(cutoff_hz), dt)
        return RobustChoice(
            "causal-lowpass",
            post=post,
            cutoff_hz=float(cutoff_hz),
            requested=kind,
            reason="as asked",
        )
    raise InputError("learning.robust_filter.kind", f"one of {list(KINDS)}", kind)


def predicted_cutoff(
    terms: Sequence[tuple[LawFilters, ArrayLike, int | None, float]],
    *,
    dt: float,
    bound_m: float,
    top_hz: float,
) -> tuple[float | None, list[list[float]]]:
    """Where the search of ``"auto"`` starts: the white-noise model of the module doc.

    Returns the highest cutoff (Hz, at most ``top_hz``) at which the predicted noise
    in the shift meets :data:`NOISE_FRACTION` of ``bound_m`` and half the guard's
    chatter limit above a quarter of the sample rate (``None``: no filter needed),
    and the noise estimated per source and axis (m).
    """
    nyq = 0.5 / dt
    f = (np.arange(_GRID) + 0.5) * nyq / _GRID
    high = f > 0.25 / dt
    sig = [noise_level(h, dt) for _, h, _, _ in terms]
    power = np.zeros(f.size)
    for (filt, _, _, w), s in zip(terms, sig, strict=True):
        H, _ = filt.frequency_maps(f)
        scale = (w / filt.weight) ** 2 if filt.weight else 0.0
        power += scale * np.sum(np.abs(H) ** 2 * (s**2)[None, None, :], axis=(1, 2))

    def ok(gain: NDArray) -> bool:
        rms = np.sqrt(np.mean(power * gain))
        rms_high = np.sqrt(np.sum(power[high] * gain[high]) / f.size)
        return rms <= NOISE_FRACTION * bound_m and rms_high <= 0.5 * CHATTER_FRACTION * bound_m

    noise = [s.tolist() for s in sig]
    if ok(np.ones(f.size)):
        return None, noise
    for fc in np.geomspace(MIN_CUTOFF_HZ, top_hz, 40)[::-1]:
        if ok(np.abs(CausalLowpass(float(fc), dt, 4).response(f)) ** 2):
            return float(fc), noise
    return MIN_CUTOFF_HZ, noise


def _candidate(fc: float, dt: float, terms, order: int) -> RobustChoice:
    q = ZeroPhaseFIR.lowpass(fc, dt, window=WINDOW)
    if all(_fits(filt, avail, q.half) for filt, _, avail, _ in terms):
        return RobustChoice("lowpass", q=q, cutoff_hz=fc, requested="auto")
    return RobustChoice(
        "causal-lowpass", post=CausalLowpass(fc, dt, order), cutoff_hz=fc, requested="auto"
    )


def _band_top(models: Sequence[VehicleModel]) -> float | None:
    """The lowest upper edge of the trusted bands of identified models (Hz), if any."""
    tops = [hi for m in models for (_, hi) in m.trusted_band_hz.values()]
    return min(tops) if tops else None


@dataclass(frozen=True)
class FilterOptions:
    """What :func:`learn_filtered` takes as options (its keywords; see there)."""

    kind: str = "auto"
    cutoff_hz: float | None = None
    max_shift: float | None = None
    bound_m: float | None = None
    inverse: str = "auto"
    inverse_weights: tuple[float, float] = (1e-8, 0.0)
    learner_name: str = "target"
    unit: Sequence[LawFilters | None] | None = None
    verify: bool = True


def learn_filtered(
    law: str,
    learner: VehicleModel,
    terms: Sequence[SourceTerm],
    options: FilterOptions | None = None,
    *,
    route: ArrayLike,
    start: ArrayLike | None = None,
    **fields: Any,
) -> tuple[LearnedShift, RobustChoice]:
    """:func:`~pmol.transfer.combine_terms` with the robust filter of ``kind``.

    ``"auto"`` (module doc) learns the shift with no filter, then with low passes
    of falling cutoff, and keeps the first shift that the flyability guard
    (:func:`pmol.transfer.assess_shift`) accepts with a margin (its chatter
    within half the guard's limit); the search starts at the cutoff the
    white-noise model predicts (:func:`predicted_cutoff`) and steps down by a
    factor 0.8. Each term's filters are designed once without a robust filter for
    the prediction (or taken from ``unit``, one per term).

    Parameters
    ----------
    options, **fields
        A :class:`FilterOptions`, or its fields as keywords (below).
    route
        The learner's route ``(N, 3)`` (m, absolute), as flown.
    max_shift
        Saturation of the shift (m).
    bound_m
        The flyability guard's bound (default ``max_shift``, else the excursion).
    start
        Where the learner rests before the flight (m, default ``route[0]``).
    verify
        Search with the guard as above. ``False`` (when a limits QP reshapes the shift
        afterwards, and judging the raw shift would filter what the QP handles): use
        the predicted cutoff alone.

    Returns
    -------
    (LearnedShift, RobustChoice)
    """
    o = options_of(FilterOptions, options, fields, "learn_filtered")
    kind, cutoff_hz, max_shift, bound_m = o.kind, o.cutoff_hz, o.max_shift, o.bound_m
    inverse, inverse_weights, learner_name = o.inverse, o.inverse_weights, o.learner_name
    unit, verify = o.unit, o.verify

    def learn(choice: RobustChoice) -> LearnedShift:
        return combine_terms(
            law,
            learner,
            terms,
            q=choice.q,
            max_shift=max_shift,
            inverse=inverse,
            inverse_weights=inverse_weights,
            learner_name=learner_name,
            post=None if choice.post is None else choice.post.system,
        )

    if kind != "auto":
        choice = explicit_filter(kind, cutoff_hz, learner.dt)
        return learn(choice), choice
    r = np.asarray(route, dtype=float)
    r0 = r[0] if start is None else np.asarray(start, dtype=float)
    excursion = float(np.max(np.linalg.norm(r - r0, axis=1))) if r.size else 0.0
    bound = bound_m if bound_m is not None else (max_shift if max_shift is not None else excursion)
    dt = learner.dt
    used = [(k, tm) for k, tm in enumerate(terms) if tm.weight != 0]

    def passes(learned: LearnedShift) -> bool:
        a = assess_shift(
            r,
            learned.shift,
            learner,
            max_shift=bound_m or max_shift,
            start=r0,
            saturated_samples=learned.saturated_samples,
            axes=learned.axes,
        )
        return a.ok and a.chatter_rms_m <= 0.5 * a.chatter_limit_m

    none = RobustChoice("none", requested="auto")
    if verify:
        learned = learn(none)
        if passes(learned):
            none.reason = "none needed: the unfiltered shift passes the flyability guard"
            return learned, none
    choice_terms = []
    _choice_terms(law, learner, choice_terms, inverse, inverse_weights, unit, used)
    band = _band_top([learner, *(tm.model for _, tm in used)])
    top = 0.45 / dt if band is None else min(0.45 / dt, band)
    fc0, noise = predicted_cutoff(choice_terms, dt=dt, bound_m=bound, top_hz=top)
    if not verify:
        if fc0 is None:
            none.reason = "none needed: the noise predicted in the shift is small"
            none.noise_std_m = noise
            return learn(none), none
        choice = _candidate(fc0, dt, choice_terms, CAUSAL_ORDERS[-1])
        choice.noise_std_m = noise
        choice.reason = (
            f"{'zero-phase' if choice.kind == 'lowpass' else 'causal'} low pass at {fc0:.3g} "
            f"Hz: noise estimated up to {max(max(n) for n in noise):.3g} m, predicted in the "
            f"shift within {100 * NOISE_FRACTION:g} % of its bound ({bound:.3g} m)"
        )
        learned = learn(choice)
        learned.warnings += (f"{learner_name}: robust filter: {choice.reason}",)
        return learned, choice
    fc = top if fc0 is None else min(top, fc0)
    lowest = min(MIN_CUTOFF_HZ, top / 4.0)  # a trusted band may end below MIN_CUTOFF_HZ
    tried = 0
    inside = "" if band is None else f" (inside the models' trusted band, < {band:.3g} Hz)"
    choice = _candidate(fc, dt, choice_terms, CAUSAL_ORDERS[0])
    while fc >= lowest * (1 - 1e-9):
        for order in CAUSAL_ORDERS:
            choice = _candidate(fc, dt, choice_terms, order)
            learned = learn(choice)
            tried += 1
            if passes(learned):
                how = (
                    "zero-phase"
                    if choice.kind == "lowpass"
                    else f"causal (order {order}; the leads are too short for a zero-phase one)"
                )
                choice.reason = (
                    f"{how} low pass at {fc:.3g} Hz{inside}: noise estimated up to "
                    f"{max(max(n) for n in noise):.3g} m, predicted in the shift within "
                    f"{100 * NOISE_FRACTION:g} % of its bound ({bound:.3g} m), and the shift "
                    f"passes the flyability guard with margin ({tried} cutoff(s) tried)"
                )
                choice.noise_std_m = noise
                learned.warnings += (f"{learner_name}: robust filter: {choice.reason}",)
                return learned, choice
            if choice.kind == "lowpass":
                break
        fc *= 0.8
    choice.reason = (
        f"no low pass down to {lowest:.3g} Hz makes the shift flyable (noise estimated up "
        f"to {max(max(n) for n in noise):.3g} m): the last one tried is used"
    )
    choice.noise_std_m = noise
    learned.warnings += (f"{learner_name}: robust filter: {choice.reason}",)
    return learned, choice


def _choice_terms(
    law: str,
    learner: VehicleModel,
    choice_terms,
    inverse,
    inverse_weights,
    unit,
    used,
):
    """The terms the filter choice predicts from, one per used source."""
    for k, tm in used:
        filt = None if unit is None else unit[k]
        if filt is None:
            filt = design_term(
                law,
                learner,
                tm.model,
                tm.scale,
                weight=1.0,
                q=IDENTITY,
                inverse=inverse,
                available=tm.available,
                inverse_weights=inverse_weights,
            )
        choice_terms.append((filt, tm.h, tm.available, tm.weight))
