"""One output axis identified: from its segments to an :class:`AxisModel`, or why not.

:func:`identify_axis` runs the steps of :mod:`pmol.identification` on one
axis: the order scan of the direct path (:mod:`~pmol.identification`),
the coupling candidates and their selection (:mod:`~pmol.identification`),
the order again with the couplings in, the zeros; then the checks before a model
is accepted (the fit on the held-out data, the DC gain) and the warnings an
engineer must read (a loop faster than the log, right-half-plane zeros,
resonance), and the model with the dead time as a Pade factor.
"""

from __future__ import annotations

import math

import numpy as np

from pmol.identification._arguments import MIN_EXCITATION
from pmol.identification._candidate import AxisData, FitContext, axis_data
from pmol.identification._coupling import add_couplings, wald_p_value
from pmol.identification._model import AxisModel, AxisStatus, CouplingModel
from pmol.identification._orders import prune_zeros, scan_orders
from pmol.identification._segments import AxisSegments
from pmol.identification._zoh import pade1
from pmol.validate import AXES

#: A free DC gain further than this from 1 gets a warning.
DC_WARN = 0.05


def _with_dead_time(num, den, tau):
    if tau <= 0:
        return num, den
    pn, pd = pade1(tau)
    num, den = np.convolve(num, pn), np.convolve(den, pd)
    return num / den[0], den / den[0]


def identify_axis(
    i, seg: AxisSegments, u, ud, y, t, ctx: FitContext, orders, coupling, thresh, min_fit, dc_range
):
    """Identify output axis ``i`` on its segments ``seg``.

    Returns ``(AxisStatus, AxisModel or None, simulated output (N,) or None)``.
    """
    ax = AXES[i]
    times = tuple((float(t[a]), float(t[b - 1])) for a, b in seg.segments)
    if seg.reason is not None or not seg.segments:
        return AxisStatus(ax, False, seg.reason or "no segment", times), None, None
    data = axis_data(i, seg.segments, u, ud, y, ctx.holdout)
    if ctx.holdout > 0 and any(s.y.size - s.n_est < 2 for s in data.segs):
        return AxisStatus(ax, False, "segments too short to hold data out", times), None, None
    scan, cand = scan_orders(data, orders, ctx)
    if cand is None:
        reasons = "; ".join(f"order {n}: {why}" for n, why in scan.items())
        return AxisStatus(ax, False, f"no acceptable model ({reasons})", times), None, None
    cands = []
    dropped: dict[str, str] = {}
    _coupling_candidates(i, seg, ud, coupling, ax, cands, dropped)
    kept: dict[int, dict] = {}
    if cands:
        cand, kept, more = add_couplings(cand, data, cands, ctx, thresh)
        dropped.update(more)
    if kept:  # the order of the direct path again, now with the couplings in the model
        others = [(p.spec, p.poles) for p in cand.fit.paths[1:]]
        scan2, cand2 = scan_orders(data, orders, ctx, others)
        if cand2 is not None:
            scan = {n: (v, scan2.get(n, "not tried")) for n, v in scan.items()} | {
                n: ("not tried", v) for n, v in scan2.items() if n not in scan
            }
            cand = cand2
    cand = prune_zeros(cand, data, ctx)
    for info in kept.values():
        info["p"] = wald_p_value(cand.fit, info["k"])
    fit = cand.fit
    direct = fit.paths[0]
    on = "held-out" if ctx.holdout > 0 else "estimation"
    if not (cand.fit_held >= min_fit):
        why = (
            f"fit below threshold: the model explains {cand.fit_held:.1f} % of the {on} data "
            f"(min_fit = {min_fit:g} %)"
        )
        share = _held_motion_share(data)
        if ctx.holdout > 0 and share < 0.2:
            why += f"; the held-out parts carry only {100 * share:.0f} % of the setpoint motion"
        refused = {n: v for n, v in scan.items() if isinstance(v, str)}
        if refused:
            why += "; refused orders: " + "; ".join(f"{n}: {v}" for n, v in refused.items())
        return AxisStatus(ax, False, why, times), None, None
    warnings = []
    dc = direct.dc_gain
    if ctx.free_dc:
        if dc_range is not None and not (dc_range[0] <= dc <= dc_range[1]):
            why = (
                f"DC gain {dc:.3g} outside {list(dc_range)}: not a position closed loop "
                "(dc_gain_range=None accepts it)"
            )
            return AxisStatus(ax, False, why, times), None, None
        if abs(dc - 1.0) > DC_WARN:
            warnings.append(
                f"DC gain {dc:.3f}: a position loop with integral action has 1 "
                "(without free_dc it is fixed to 1)"
            )
    _shape_warnings(ctx, cand, direct, warnings)
    tau = (ctx.delay - 1) * ctx.dt
    num, den = _with_dead_time(direct.num, direct.den, tau)
    coupling_models = _coupling_models(ax, fit, kept, tau)
    held = [
        (float(t[a + s.n_est]), float(t[b - 1]))
        for (a, b), s in zip(seg.segments, data.segs, strict=True)
        if s.n_est < b - a
    ]
    model = AxisModel(
        axis=ax,
        order=direct.spec.order,
        num=num,
        den=den,
        poles=direct.poles,
        pole_std=cand.pole_std,
        dc_gain=float(num[-1] / den[-1]),
        peak_db=cand.peak_db,
        fit=cand.fit_held,
        fit_estimation=cand.fit_est,
        error_fit=cand.error_fit_held,
        band_hz=cand.band,
        excited_hz=cand.excited,
        coupling=coupling_models,
        dropped=dropped,
        segments=list(times),
        held_out=held,
        offsets=list(fit.offsets),
        dead_time=tau,
        residual_rms=fit.sigma,
        order_scan=scan,
        warnings=warnings,
        _freq=cand.freq,
        _snr_db=cand.snr,
        _rel_std=cand.rel,
    )
    yhat = np.full(u.shape[0], np.nan)
    for (a, b), h, s_u in zip(seg.segments, cand.yhat, data.segs, strict=True):
        yhat[a:b] = h + (y[a, i] - s_u.y[0])  # back to the record's coordinates
    return AxisStatus(ax, True, "", times), model, yhat


def _coupling_candidates(i, seg: AxisSegments, ud, coupling, ax, cands, dropped):
    """The other axes whose setpoints move enough on this axis' segments to test as couplings."""
    if coupling:
        for j in range(3):
            if j == i:
                continue
            ok = all(np.all(np.isfinite(ud[a:b, j])) for a, b in seg.segments)
            ex = max(float(np.ptp(ud[a:b, j])) if ok else 0.0 for a, b in seg.segments)
            if ok and ex >= MIN_EXCITATION:
                cands.append(j)
            elif ok and ex > 0:
                dropped[AXES[j]] = f"its setpoint moves by {ex:.2g} m only on the {ax} segments"
            elif not ok:
                dropped[AXES[j]] = f"its setpoint is not defined on the {ax} segments"


def _shape_warnings(ctx: FitContext, cand, direct, warnings):
    """What the direct path's shape warns about (fast poles, unstable zeros, damping)."""
    if cand.fast_limit:
        warnings.append(
            f"the loop settles within a sample: its pole sits at the fastest the log resolves "
            f"({abs(direct.poles[0]):.3g} rad/s at dt = {ctx.dt:g} s); the model is a "
            "one-sample lag"
        )
    elif cand.fast is not None:
        warnings.append(cand.fast)
    zeros = np.roots(np.trim_zeros(direct.num, "f")) if np.count_nonzero(direct.num) > 1 else []
    rhp = [z for z in np.atleast_1d(zeros) if z.real > 0]
    if rhp:
        fz = ", ".join(f"{abs(z) / (2 * math.pi):.3g}" for z in rhp)
        warnings.append(
            f"non-minimum-phase zero(s) at {fz} Hz (the trusted band ends at "
            f"{cand.band[1]:.3g} Hz): an inverse of this model must be stable (non-causal), "
            "with preview"
        )
    if cand.underdamped is not None:
        warnings.append(cand.underdamped + " (kept: allow_resonance=True)")
    elif cand.resonance is not None:
        lo, hi = cand.band
        where = "inside" if cand.peak_f is not None and lo <= cand.peak_f <= hi else "outside"
        warnings.append(
            f"{cand.resonance}, {where} the trusted band {lo:.3g}-{hi:.3g} Hz: the vehicle "
            "may amplify setpoints there; keep learned shifts below the band's upper edge"
        )


def _coupling_models(ax, fit, kept, tau):
    """The couplings kept, as :class:`CouplingModel` with the direct path's dead time."""
    coupling_models = {}
    for j, info in kept.items():
        pr = fit.paths[info["k"]]
        cn, cd = _with_dead_time(pr.num, pr.den, tau)
        coupling_models[AXES[j]] = CouplingModel(
            name=f"{AXES[j]}{ax}",
            num=cn,
            den=cd,
            poles=pr.poles,
            pole_std=fit.pole_std(info["k"]),
            dc_gain=pr.dc_gain,
            contribution=info["contrib"],
            p_value=info["p"],
            held_out_gain=info["gain"],
        )
    return coupling_models


def _held_motion_share(data: AxisData) -> float:
    tot = sum(float(np.sum(np.abs(np.diff(s.u[:, data.i])))) for s in data.segs)
    held = sum(float(np.sum(np.abs(np.diff(s.u[s.n_est :, data.i])))) for s in data.segs)
    return held / tot if tot > 0 else 0.0
