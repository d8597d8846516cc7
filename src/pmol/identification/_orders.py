"""The direct path of one output axis: its order and its zeros.

Order selection (``order="auto"``)
----------------------------------
The direct path is fitted for orders 1, 2, ... up to
:data:`~pmol.identification.MAX_ORDER`, each
started from the previous order's poles plus a faster one, from ARX and from
Butterworth pole sets. An order is refused when a pole sits at the limit of
the identifiable range (slower than ``1 / T`` or faster than 0.9 x Nyquist),
has a 1-sigma uncertainty above half its magnitude, lies far above what the
setpoint excites, when the model has no trusted band, or when a pole pair is
damped below 0.2 (``allow_resonance=True`` keeps it with a warning). A gain
peak above 6 dB is kept with a loud warning (where it is, and whether inside
the trusted band). The
scan stops at the first order that does not lower the held-out RMS error by
more than :data:`ORDER_TOLERANCE`; the lowest order within that tolerance of
the best is chosen (BIC with ``holdout=0``).

Zeros
-----
A direct path starts with ``order - 1`` zeros (relative degree 1, which a
loop with velocity feed-forward has). Once its order and couplings are
chosen, its leading numerator coefficient is dropped (one zero fewer) while
it is not significant (within :data:`ZERO_T` standard deviations of zero)
and the held-out error does not grow: zeros the data do not show are not
invented (a spurious zero in the right half plane makes every inverse of
the model ring).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmol.errors import ModelError
from pmol.identification._arx import arx_continuous, fit_arx
from pmol.identification._candidate import (
    AxisData,
    Candidate,
    FitContext,
    fmt_poles,
    samples_needed,
    try_fit,
)
from pmol.identification._oe import OEFit, PathSpec, butterworth_poles, evaluate_poles, fit_oe
from pmol.identification._subspace import fit_subspace

#: Relative slack on the held-out RMS error when choosing the lowest order.
ORDER_TOLERANCE = 0.02
#: Butterworth radii (rad/s) that start the output-error search besides ARX.
START_RADII = (1.5, 6.0)
#: The leading numerator coefficient of a direct path is dropped (one zero fewer) while
#: its estimate is within this many standard deviations of zero.
ZERO_T = 2.0


def _direct_spec(i: int, n: int, ctx: FitContext) -> PathSpec:
    return PathSpec(i, n, None if ctx.free_dc else 1.0)


def _direct_starts(data: AxisData, n: int, ctx: FitContext, extra, others) -> list[list[NDArray]]:
    """Starting poles: the previous order's (``extra``), ARX's and Butterworth sets.

    ``others``: (spec, poles) of the coupling paths, appended to every start.
    """
    tail = [np.asarray(p) for _, p in others]
    starts = [[np.asarray(e)] + tail for e in extra]
    k = int(np.argmax([s.n_est for s in data.segs]))
    try:
        a, _, _ = fit_arx(
            data.raw_u[k], data.segs[k].y, n, [data.i], delay=ctx.delay, n_est=data.segs[k].n_est
        )
        z = np.roots(a).astype(complex)
        z = np.where(np.abs(z) < 1e-6, 1e-6, z)
        starts.append([np.log(z) / ctx.dt] + tail)
    except (np.linalg.LinAlgError, ValueError):
        pass
    for r in START_RADII:
        r = float(np.clip(r, ctx.w_min * 2, ctx.w_max / 2))
        starts.append([butterworth_poles(n, r)] + tail)
    return starts


def _fit_direct(data: AxisData, n: int, ctx: FitContext, extra=(), others=()) -> OEFit:
    spec = [_direct_spec(data.i, n, ctx)] + [sp for sp, _ in others]
    if ctx.method == "oe":
        return fit_oe(
            data.segs,
            ctx.dt,
            spec,
            starts=_direct_starts(data, n, ctx, extra, others),
            w_min=ctx.w_min,
            w_max=ctx.w_max,
            offset=ctx.offset,
        )
    k = int(np.argmax([s.n_est for s in data.segs]))
    u, y, ne = data.raw_u[k], data.segs[k].y, data.segs[k].n_est
    if ctx.method == "arx":
        a, b, _ = fit_arx(u, y, n, [data.i], delay=ctx.delay, n_est=ne)
        den, _ = arx_continuous(a, b, ctx.dt)
    else:
        den, _ = fit_subspace(
            u, y, ctx.dt, n, [data.i], method=ctx.method, delay=ctx.delay, n_est=ne
        )
    poles = np.roots(den)
    if not np.all(np.isfinite(den)):
        raise ModelError(f"{ctx.method}: non-finite coefficients")
    if np.any(poles.real >= 0):
        raise ModelError(f"unstable: poles {fmt_poles(poles)} rad/s")
    return evaluate_poles(
        data.segs, ctx.dt, spec, [poles], w_min=ctx.w_min, w_max=ctx.w_max, offset=ctx.offset
    )


def scan_orders(data: AxisData, orders: list[int], ctx: FitContext, others=()):
    """Fit the direct path for increasing orders; pick one (see the module doc).

    ``others``: (spec, poles) of coupling paths fitted along (none in the first pass).
    """
    scan: dict[int, Any] = {}
    cands: dict[int, Candidate] = {}
    prev = None
    best = math.inf
    for n in orders:
        need = samples_needed([_direct_spec(data.i, n, ctx)] + [sp for sp, _ in others], data, ctx)
        if data.n_est < need:
            scan[n] = f"needs {need} estimation samples, the segments have {data.n_est}"
            break
        extra = []
        if prev is not None:  # continue from the previous order with a faster pole
            p = prev.fit.paths[0].poles
            extra.append(np.concatenate([p, [-3.0 * float(np.abs(p).max())] * (n - prev.n)]))
        fit, why = try_fit(_fit_direct, data, n, ctx, extra, others)
        cand = None if fit is None else Candidate(fit, data, ctx.dt, ctx.holdout)
        problem = why if cand is None else cand.problem(ctx.allow_resonance, len(orders) > 1)
        if problem is not None:
            scan[n] = problem
            if cands:
                break
            continue
        scan[n] = round(cand.fit_held, 3)
        cands[n] = cand
        prev = cand
        score = _score(cand, ctx.holdout)
        improved = score < best - _margin(best, ctx.holdout)
        best = min(best, score)
        if len(cands) > 1 and not improved:
            break
    if not cands:
        return scan, None
    return scan, cands[_choose(cands, ctx.holdout)]


def _score(c: Candidate, holdout: float) -> float:
    return c.rms_held if holdout > 0 else c.bic


def _margin(best: float, holdout: float) -> float:
    if not math.isfinite(best):
        return 0.0
    return best * ORDER_TOLERANCE / (1 + ORDER_TOLERANCE) if holdout > 0 else 0.0


def _choose(cands: dict[int, Candidate], holdout: float) -> int:
    if len(cands) == 1:
        return next(iter(cands))
    if holdout > 0:
        best = min(c.rms_held for c in cands.values())
        return min(n for n, c in cands.items() if c.rms_held <= best * (1 + ORDER_TOLERANCE))
    return min(cands, key=lambda n: cands[n].bic)


def prune_zeros(cand: Candidate, data: AxisData, ctx: FitContext) -> Candidate:
    """Raise the direct path's relative degree while its leading numerator coefficient is
    not significant (|t| < :data:`ZERO_T`) and the held-out error does not grow."""
    if ctx.method != "oe":
        return cand
    while True:
        fit = cand.fit
        spec = fit.paths[0].spec
        sl = fit._num_slices[0]
        if fit.cov is None or sl.stop == sl.start or spec.rel_degree >= spec.order:
            return cand
        k = fit._theta.size + sl.stop - 1
        sd = math.sqrt(max(float(fit.cov[k, k]), 0.0))
        if sd == 0 or abs(float(fit._beta[sl.stop - 1])) >= ZERO_T * sd:
            return cand
        specs = [replace(spec, rel_degree=spec.rel_degree + 1)] + [p.spec for p in fit.paths[1:]]
        refit, _ = try_fit(
            fit_oe,
            data.segs,
            ctx.dt,
            specs,
            starts=[[p.poles for p in fit.paths]],
            w_min=ctx.w_min,
            w_max=ctx.w_max,
            offset=ctx.offset,
        )
        if refit is None:
            return cand
        c2 = Candidate(refit, data, ctx.dt, ctx.holdout)
        worse = ctx.holdout > 0 and c2.rms_held > cand.rms_held * (1 + ORDER_TOLERANCE)
        if worse or c2.problem(ctx.allow_resonance, False) is not None:
            return cand
        cand = c2
