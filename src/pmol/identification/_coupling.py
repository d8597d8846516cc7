"""Coupling paths into one output axis: which other setpoint axes enter the model.

Every other setpoint axis that moves on the axis' segments is a candidate.
One whose increments are correlated with those of an input already in the
model (above :data:`COLLINEAR`) cannot be told apart from it and is dropped
with that reason. The others are added one at a time, each with its own
:data:`COUPLING_ORDER` poles, and kept when the path is significant (Wald
test, p < :data:`COUPLING_P`), its contribution is at least
``coupling_threshold`` of the output's RMS deviation, its poles are damped
and determined, and it lowers the held-out RMS error by at least
:data:`COUPLING_GAIN` (BIC with ``holdout=0``).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from pmol.identification._candidate import (
    AxisData,
    Candidate,
    FitContext,
    fmt_poles,
    samples_needed,
    try_fit,
)
from pmol.identification._oe import OEFit, PathSpec, butterworth_poles, fit_oe
from pmol.identification._quality import resonance
from pmol.validate import AXES

#: Significance level of the Wald test that keeps a coupling path.
COUPLING_P = 1e-3
#: Least relative drop of the held-out RMS error that keeps a coupling path.
COUPLING_GAIN = 0.01
#: Poles of a coupling path.
COUPLING_ORDER = 2
#: Inputs whose increments correlate more than this cannot be told apart.
COLLINEAR = 0.95


def _coupling_spec(j: int, ctx: FitContext) -> PathSpec:
    return PathSpec(j, COUPLING_ORDER, None if ctx.free_dc else 0.0)


def wald_p_value(fit: OEFit, k: int) -> float:
    """p-value of 'the free numerator coefficients of path k are zero'."""
    if fit.cov is None:
        return 0.0
    sl = fit._num_slices[k]
    if sl.stop == sl.start:
        return 1.0
    beta = fit._beta[sl]
    off = len(fit._theta)
    C = fit.cov[off + sl.start : off + sl.stop, off + sl.start : off + sl.stop]
    try:
        chi2 = float(beta @ np.linalg.solve(C, beta))
    except np.linalg.LinAlgError:
        chi2 = float(beta @ np.linalg.pinv(C) @ beta)
    return float(stats.chi2.sf(chi2, beta.size))


def _increment_corr(data: AxisData, j: int, others: list[int]) -> tuple[float, int]:
    """Largest |correlation| of the increments of input ``j`` with those of ``others``."""
    dj = np.concatenate([np.diff(s.u[: s.n_est, j]) for s in data.segs])
    best, which = 0.0, others[0]
    for k in others:
        dk = np.concatenate([np.diff(s.u[: s.n_est, k]) for s in data.segs])
        nj, nk = np.linalg.norm(dj), np.linalg.norm(dk)
        if nj == 0 or nk == 0:
            continue
        r = abs(float(dj @ dk) / (nj * nk))
        if r > best:
            best, which = r, k
    return best, which


def add_couplings(base: Candidate, data: AxisData, cands: list[int], ctx: FitContext, thresh):
    """Forward selection of coupling paths (see the module doc)."""
    dropped: dict[str, str] = {}
    kept: dict[int, dict] = {}
    if ctx.method != "oe":
        for j in cands:
            dropped[AXES[j]] = f"coupling paths need method 'oe' (method is {ctx.method!r})"
        return base, kept, dropped
    remaining = list(cands)
    scale = math.sqrt(
        sum(float(np.sum((s.y[: s.n_est] - s.y[: s.n_est].mean()) ** 2)) for s in data.segs)
        / max(data.n_est, 1)
    )
    while remaining:
        inputs = [data.i] + list(kept)
        best = None
        for j in list(remaining):
            r, k = _increment_corr(data, j, inputs)
            if r > COLLINEAR:
                dropped[AXES[j]] = (
                    f"not identifiable: the {AXES[j]} and {AXES[k]} setpoints move together "
                    f"(increments correlated at {r:.3f} > {COLLINEAR:g})"
                )
                remaining.remove(j)
                continue
            trial, why = _try_coupling(base, data, j, ctx)
            if trial is None:
                dropped[AXES[j]] = why
                continue
            cand, k_path = trial
            p = wald_p_value(cand.fit, k_path)
            contrib = math.sqrt(
                sum(
                    float(np.sum(c[: s.n_est] ** 2))
                    for c, s in zip(cand.fit.contributions[k_path], data.segs, strict=True)
                )
                / max(data.n_est, 1)
            ) / max(scale, 1e-12)
            if ctx.holdout > 0:
                gain = 1.0 - cand.rms_held / max(base.rms_held, 1e-300)
                better = gain >= COUPLING_GAIN
                how = f"held-out RMS error {'-' if gain >= 0 else '+'}{100 * abs(gain):.2g} %"
            else:
                gain = 0.0
                better = cand.bic < base.bic
                how = f"BIC {cand.bic - base.bic:+.3g}"
            pr = cand.fit.paths[k_path]
            res = resonance(pr.poles, None, None, 0.5 / ctx.dt)
            if p >= COUPLING_P:
                why = f"not significant (Wald p = {p:.2g}, {how})"
            elif contrib < thresh:
                why = f"too small ({100 * contrib:.2g} % of the output < {100 * thresh:g} %)"
            elif not better:
                why = (
                    f"does not improve the held-out data ({how}, needs -{100 * COUPLING_GAIN:g} %)"
                )
            elif pr.at_bound:
                why = f"its poles {fmt_poles(pr.poles)} rad/s sit at the identifiable limit"
            elif res is not None:
                why = "spurious " + res
            elif (bad := cand.problem(ctx.allow_resonance, False)) is not None:
                why = f"with it the direct path is refused ({bad})"
            else:
                why = None
            if why is not None:
                dropped[AXES[j]] = why
                continue
            info = {"p": p, "contrib": contrib, "gain": gain, "k": k_path}
            if best is None or gain > best[2]["gain"]:
                best = (j, cand, info)
        if best is None:
            break
        j, base, info = best
        kept[j] = info
        remaining.remove(j)
        dropped.pop(AXES[j], None)
    return base, kept, dropped


def _try_coupling(base: Candidate, data: AxisData, j: int, ctx: FitContext):
    specs = [p.spec for p in base.fit.paths] + [_coupling_spec(j, ctx)]
    need = samples_needed(specs, data, ctx)
    if data.n_est < need:
        return None, f"too few samples for the path ({data.n_est} < {need})"
    known = [p.poles for p in base.fit.paths]
    wn = float(np.exp(np.mean(np.log(np.abs(base.fit.paths[0].poles)))))
    starts = []
    for r in (0.3 * wn, wn, 3.0 * wn):
        r = float(np.clip(r, ctx.w_min * 2, ctx.w_max / 2))
        starts.append(known + [butterworth_poles(COUPLING_ORDER, r)])
    fit, why = try_fit(
        fit_oe,
        data.segs,
        ctx.dt,
        specs,
        starts=starts,
        w_min=ctx.w_min,
        w_max=ctx.w_max,
        offset=ctx.offset,
    )
    if fit is None:
        return None, f"the model with the path failed ({why})"
    return (Candidate(fit, data, ctx.dt, ctx.holdout), len(specs) - 1), None
