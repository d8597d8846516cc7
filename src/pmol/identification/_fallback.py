"""Named fallbacks: a model for every axis that could not be identified.

An axis whose setpoint is held, barely moves, or whose fit stays below the
threshold still needs a loop in the model file, or nothing downstream (``pmol
learn``, the 3 x 3 machinery) can run. :func:`fallbacks` gives it one of:

* **the model of another axis**: the direct path (no couplings) of an identified
  axis, the best one first;
* **a delay model**: unit DC gain and the delay ``tau`` measured on the axis'
  setpoint and position (:func:`measured_delay`: the lag of best match, the
  cross-correlation's peak normalised by the overlap), as a critically damped pair
  ``1 / (tau s / 2 + 1)^2``: its group delay at low frequency is ``tau``, it is
  stable, minimum phase and strictly proper (an inverse of it is well behaved).

Where the axis has data (its setpoint moves by :data:`MIN_EXCITATION` at least), every
candidate is simulated on it (from rest at the first measured position) and the
one with the best NRMSE fit of the position is kept; without data the best
identified axis' model is kept. When no axis is identified, delay models answer
alone, for the axes whose data they explain (:data:`ALONE_MIN_FIT`). The
model file flags such an axis (``identification.assumed``): it is an assumption,
not an identification.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pmol.identification._arguments import MIN_EXCITATION
from pmol.identification._segments import runs
from pmol.identification._zoh import simulate_tf
from pmol.signals import fit_percent
from pmol.validate import AXES

#: Longest delay (s) the cross-correlation looks for.
MAX_DELAY_S = 5.0
#: Fewest samples of data on which a candidate is scored.
MIN_SCORE_SAMPLES = 50
#: When no axis is identified, a delay model answers for an axis only if it explains at
#: least this NRMSE fit (%) of the axis' data (an integrating or unrelated record does not).
ALONE_MIN_FIT = 50.0


@dataclass
class AssumedAxis:
    """The model assumed for an axis that was not identified.

    Attributes
    ----------
    axis : str
        The output axis.
    source : str
        What was assumed: ``"model of x"`` (another axis' direct path) or
        ``"delay model"``.
    num, den : ndarray
        The continuous transfer function (highest power first; unit DC gain).
    reason : str
        Why the axis was not identified.
    delay_s : float
        The measured delay (s) of the axis (``nan`` without data).
    fit : float
        NRMSE fit (%) of the position on the axis' data (``nan`` without data).
    error_fit : float
        NRMSE fit (%) of the tracking error on the same samples.
    scores : dict
        Candidate -> its fit (%) on the axis' data.
    """

    axis: str
    source: str
    num: NDArray
    den: NDArray
    reason: str
    delay_s: float = math.nan
    fit: float = math.nan
    error_fit: float = math.nan
    scores: dict[str, float] = field(default_factory=dict)

    @property
    def note(self) -> str:
        """One line: what was assumed, how well it fits, why."""
        how = "" if math.isnan(self.fit) else f", fit {self.fit:.1f} % on the axis' data"
        return f"{self.source}{how} (not identified: {self.reason})"


def delay_entry(tau: float, dt: float) -> tuple[NDArray, NDArray]:
    """``1 / (tau s / 2 + 1)^2`` (monic), ``tau`` at least two samples."""
    tau = max(float(tau), 2.0 * dt)
    w = 2.0 / tau
    return np.array([w * w]), np.array([1.0, 2.0 * w, w * w])


def axis_data_ranges(i: int, segments, u: NDArray, y: NDArray) -> list[tuple[int, int]]:
    """The ranges to judge axis ``i`` on: its segments, else the finite runs of the record
    where its setpoint moves; empty when it does not move."""
    ranges = [(a, b) for a, b in segments if b - a >= MIN_SCORE_SAMPLES]
    if not ranges:
        ok = np.isfinite(u[:, i]) & np.isfinite(y[:, i])
        ranges = [(a, b) for a, b in runs(ok) if b - a >= MIN_SCORE_SAMPLES]
    return [(a, b) for a, b in ranges if float(np.ptp(u[a:b, i])) >= MIN_EXCITATION]


def measured_delay(i: int, ranges, u: NDArray, y: NDArray, dt: float) -> float:
    """The delay (s) of axis ``i`` over ``ranges``: the lag ``k`` that best matches the
    position to the setpoint shifted by it, ``min_k sum |y[t + k] - u[t]|^2`` (the peak
    of their cross-correlation, corrected for the energy of the overlap; a step such as
    the take-off, whose plain cross-correlation peaks at lag 0, is matched too), refined
    by a parabola; ``nan`` without data."""
    if not ranges:
        return math.nan
    L = int(min(MAX_DELAY_S / dt, max(b - a for a, b in ranges) // 3))
    if L < 2:
        return math.nan
    sse = np.zeros(L + 1)
    cnt = np.zeros(L + 1)
    for a, b in ranges:
        us, ys = u[a:b, i], y[a:b, i]
        n = us.size
        for k in range(min(L, n - 1) + 1):
            d = ys[k:] - us[: n - k]
            sse[k] += float(d @ d)
            cnt[k] += n - k
    ok = cnt > 0
    if not ok.any():
        return math.nan
    e = np.where(ok, sse / np.maximum(cnt, 1), np.inf)
    k = int(np.argmin(e))
    frac = 0.0
    if 0 < k < L and np.isfinite(e[k - 1]) and np.isfinite(e[k + 1]):
        den = e[k - 1] - 2 * e[k] + e[k + 1]
        frac = 0.5 * (e[k - 1] - e[k + 1]) / den if den > 0 else 0.0
    return float((k + frac) * dt)


def score(num, den, i: int, ranges, u: NDArray, y: NDArray, dt: float):
    """``(position fit %, tracking-error fit %)`` of ``num / den`` on axis ``i``'s ranges,
    each simulated from rest at its first measured position (the setpoint as input: the
    entries hold their dead time)."""
    ys, hs, es, ehs = [], [], [], []
    for a, b in ranges:
        y0 = y[a, i]
        h = y0 + simulate_tf(num, den, dt, np.nan_to_num(u[a:b, i] - y0))
        ys.append(y[a:b, i])
        hs.append(h)
        es.append(u[a:b, i] - y[a:b, i])
        ehs.append(u[a:b, i] - h)
    return fit_percent(ys, hs), fit_percent(es, ehs)


def fallbacks(status, models, seginfo, u, y, dt) -> dict[str, AssumedAxis]:
    """An :class:`AssumedAxis` for every axis of ``status`` that was not identified.

    ``models``: the identified :class:`~pmol.identification.AxisModel` by axis;
    ``seginfo``: the :class:`~pmol.identification.AxisSegments` by axis. Empty when
    no axis has a model to lend nor data to measure a delay on.
    """
    borrowed = sorted(models.values(), key=lambda m: -m.fit)
    out: dict[str, AssumedAxis] = {}
    delays = {}
    for a, st in status.items():
        if st.identified:
            continue
        i = AXES.index(a)
        seg = seginfo.get(a)
        ranges = axis_data_ranges(i, seg.segments if seg is not None else (), u, y)
        tau = measured_delay(i, ranges, u, y, dt)
        delays[a] = (i, ranges, tau, st.reason)
    for a, (i, ranges, tau, reason) in delays.items():
        cands = [(f"model of {m.axis}", m.num, m.den) for m in borrowed]
        if not math.isnan(tau):
            cands.append(("delay model", *delay_entry(tau, dt)))
        elif not cands:  # nothing identified: the delay the other axes show
            taus = [d[2] for d in delays.values() if not math.isnan(d[2])]
            if taus:
                cands.append(("delay model", *delay_entry(float(np.median(taus)), dt)))
        if not cands:
            continue
        scores: dict[str, tuple[float, float]] = {}
        if ranges:
            for name, num, den in cands:
                scores[name] = score(num, den, i, ranges, u, y, dt)
            name, num, den = max(cands, key=lambda c: scores[c[0]][0])
        else:
            name, num, den = cands[0]
        fit, efit = scores.get(name, (math.nan, math.nan))
        out[a] = AssumedAxis(
            axis=a,
            source=name,
            num=np.asarray(num, dtype=float),
            den=np.asarray(den, dtype=float),
            reason=reason,
            delay_s=tau,
            fit=fit,
            error_fit=efit,
            scores={k: round(v[0], 3) for k, v in scores.items()},
        )
    return out
