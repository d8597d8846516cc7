"""One fitted model of one output axis, scored: the candidates the order scan compares.

* :class:`AxisData`: the axis' segments, each in its own origin, with the split
  into estimation and held-out samples (the held-out tail moves earlier when it
  would be a quiet hover);
* :class:`FitContext`: the settings every fit of one call shares;
* :class:`Candidate`: a fit with its held-out and estimation fit, RMS error,
  BIC, trusted and excited bands, pole uncertainties, and
  :meth:`Candidate.problem`, what is wrong with it (the checks of
  :mod:`pmol.identification`);
* :func:`try_fit`: a fit whose failure becomes a reason, not an exception.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pmol.errors import ModelError
from pmol.identification._band import excited_band, trusted_band
from pmol.identification._oe import OEFit, PathSpec, SegmentData
from pmol.identification._quality import fast_poles, peak_gain_db, resonance, unsupported_poles
from pmol.signals import fit_percent

#: Estimation samples needed per estimated parameter.
SAMPLES_PER_PARAMETER = 8


@dataclass
class AxisData:
    """The segments of one output axis, each in its own origin."""

    i: int
    ranges: list[tuple[int, int]]
    segs: list[SegmentData]  # u: every column, delayed, minus its value at the start
    raw_u: list[NDArray]  # the same, not delayed (for ARX / subspace)

    @property
    def n_est(self) -> int:
        return sum(s.n_est for s in self.segs)


def axis_data(i, ranges, u, ud, y, holdout) -> AxisData:
    """The :class:`AxisData` of output ``i`` on the sample ``ranges`` (setpoints ``u``,
    delayed ``ud``, positions ``y``), each segment split by ``holdout``."""
    segs, raw = [], []
    for a, b in ranges:
        n_est = _split(u[a:b, i], holdout)
        o = ud[a].copy()
        o[~np.isfinite(o)] = 0.0
        yi = y[a:b, i] - o[i]
        segs.append(SegmentData(np.nan_to_num(ud[a:b] - o), yi, n_est))
        raw.append(np.nan_to_num(u[a:b] - o))
    return AxisData(i, list(ranges), segs, raw)


def _split(sp: NDArray, holdout: float) -> int:
    """Estimation samples of a segment: the first ``1 - holdout`` of them, unless the
    held-out tail would then carry less than half its share of the setpoint's motion (sum of
    the increments, e.g. a manoeuvre followed by a hover): then the split moves earlier, until
    the tail holds ``holdout`` of the motion, keeping at least half of the samples."""
    L = sp.size
    by_samples = L - int(round(holdout * L))
    if holdout <= 0:
        return L
    cum = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(sp)))])
    if cum[-1] <= 0 or (cum[-1] - cum[by_samples - 1]) >= 0.5 * holdout * cum[-1]:
        return by_samples
    by_motion = int(np.searchsorted(cum, (1.0 - holdout) * cum[-1], side="left")) + 1
    return max(min(by_samples, by_motion), int(math.ceil(0.5 * L)))


class Candidate:
    """One fitted model of one output: scores, band, what is wrong with it."""

    def __init__(self, fit: OEFit, data: AxisData, dt: float, holdout: float):
        self.fit = fit
        self.n = fit.paths[0].spec.order
        segs = data.segs
        yhat = fit.yhat
        self.yhat = yhat
        est = [(s.y[: s.n_est], h[: s.n_est]) for s, h in zip(segs, yhat, strict=True)]
        if holdout > 0:
            held = [(s.y[s.n_est :], h[s.n_est :]) for s, h in zip(segs, yhat, strict=True)]
        else:
            held = est
        self.fit_est = fit_percent([a for a, _ in est], [b for _, b in est])
        self.fit_held = fit_percent([a for a, _ in held], [b for _, b in held])
        # the tracking error r - y against the model's r - yhat on the same samples
        k0 = [s.n_est if holdout > 0 else 0 for s in segs]
        k1 = [len(s.y) if holdout > 0 else s.n_est for s in segs]
        r = [u[:, data.i] for u in data.raw_u]  # the setpoint, not delayed
        err = [ri[a:b] - s.y[a:b] for ri, s, a, b in zip(r, segs, k0, k1, strict=True)]
        err_hat = [ri[a:b] - h[a:b] for ri, h, a, b in zip(r, yhat, k0, k1, strict=True)]
        self.error_fit_held = fit_percent(err, err_hat)
        n_held = sum(a.size for a, _ in held)
        self.rms_held = math.sqrt(
            sum(float(np.sum((a - b) ** 2)) for a, b in held) / max(n_held, 1)
        )
        ne = data.n_est
        rss = sum(float(np.sum((a - b) ** 2)) for a, b in est)
        p = len(fit._theta) + len(fit._beta)
        self.bic = ne * math.log(max(rss / ne, 1e-300)) + p * math.log(ne)
        errors = [s.y - h for s, h in zip(segs, yhat, strict=True)]
        self.errors = errors
        direct = fit.paths[0]
        (lo, hi), f, snr, rel = trusted_band(
            fit.contributions[0], errors, dt, lambda fr: fit.response_rel_std(0, fr)
        )
        self.band = (lo, hi)
        self.excited = excited_band([s.u[:, data.i] for s in segs], dt)
        self.freq, self.snr, self.rel = f, snr, rel
        self.pole_std = fit.pole_std(0)
        self.nyquist = 0.5 / dt
        self.resonance = resonance(direct.poles, direct.num, direct.den, self.nyquist)
        self.underdamped = resonance(direct.poles, None, None, self.nyquist)
        # a first-order loop whose pole wants to be faster than the log resolves
        self.fast_limit = bool(
            direct.at_bound
            and direct.spec.order == 1
            and abs(direct.poles[0]) > 0.5 * (0.9 * math.pi / dt)
        )
        self.fast = fast_poles(direct.poles, self.excited)
        self.peak_db, self.peak_f = peak_gain_db(direct.num, direct.den, self.nyquist)

    def problem(self, allow_resonance: bool, check_loose: bool) -> str | None:
        d = self.fit.paths[0]
        if not (np.all(np.isfinite(d.den)) and np.all(np.isfinite(d.num))):
            return "non-finite coefficients"
        if not all(np.all(np.isfinite(h)) for h in self.yhat):
            return "the simulated output is not finite"
        if d.at_bound and not self.fast_limit:
            return (
                f"a pole at the limit of the identifiable range (poles {fmt_poles(d.poles)} "
                "rad/s): the record does not determine it"
            )
        if check_loose:
            loose = self.pole_std > 0.5 * np.abs(d.poles)
            if np.any(loose):
                p, e = d.poles[loose][0], self.pole_std[loose][0]
                return f"pole {complex(p):.4g} +- {e:.2g} rad/s is not determined by the data"
        why = unsupported_poles(d.poles, self.excited, self.band)
        if why is not None:
            return why
        if self.underdamped is not None and not allow_resonance:
            return self.underdamped + " (allow_resonance=True keeps it with a warning)"
        return None


def fmt_poles(p: NDArray) -> str:
    """Poles (rad/s) as ``[p1, p2, ...]``, sorted, for messages."""
    return "[" + ", ".join(f"{complex(x):.4g}" for x in np.sort_complex(p)) + "]"


@dataclass
class FitContext:
    """The settings every fit of one :func:`~pmol.identification.identify` call shares:
    sample period (s), method, holdout, DC gain and offset choices, the range of pole
    magnitudes ``w_min..w_max`` (rad/s) and the delay (samples)."""

    dt: float
    method: str
    holdout: float
    free_dc: bool
    offset: bool
    allow_resonance: bool
    w_min: float
    w_max: float
    delay: int


def _n_params(paths: list[PathSpec], n_segs: int, offset: bool) -> int:
    """Estimated parameters of a model with ``paths`` on ``n_segs`` segments: denominators,
    free numerator coefficients, initial states and offsets."""
    n = sum(2 * p.order - (p.dc is not None) for p in paths)
    return n + n_segs * (sum(p.order for p in paths) + int(offset))


def samples_needed(paths: list[PathSpec], data: AxisData, ctx: FitContext) -> int:
    """Estimation samples a model with ``paths`` needs on the segments of ``data``:
    :data:`SAMPLES_PER_PARAMETER` per estimated parameter."""
    return SAMPLES_PER_PARAMETER * _n_params(paths, len(data.segs), ctx.offset)


def try_fit(fun, *args, **kwargs):
    """``(fun(*args, **kwargs), None)``, or ``(None, why)`` when the fit fails."""
    try:
        return fun(*args, **kwargs), None
    except ModelError as exc:
        return None, str(exc)
    except (np.linalg.LinAlgError, ValueError, FloatingPointError) as exc:
        return None, f"the fit failed: {exc}"
