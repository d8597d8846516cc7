"""Identify a vehicle's closed loop (position setpoint -> position) from a flight.

Every axis is treated on its own: the segments of the record that identify
it are picked (:mod:`pmol.identification.segments`: finite, position
controlled, airborne, excited; the last ``holdout`` of each segment is held
out, more when that tail would be a quiet hover), its direct path is fitted
by output error with the initial state of every segment estimated
(:mod:`pmol.identification.oe`), coupling paths are added only when the
held-out data ask for them, and the model is checked the way a
flight-control engineer would (:mod:`pmol.identification.quality`). An axis
that cannot be identified is reported with the reason; the call fails only
when no axis is identified.

Model
-----
Per output axis ``i``: ``y_i = P_ii u_i + sum_j P_ij u_j + x_0 transient``,
every path ``P_ij`` with its own continuous dynamics, sampled with a
zero-order hold as pmol uses it. By default ``P(0) = I`` (a position loop
with integral action: direct DC gain 1, couplings 0); ``free_dc=True``
fits the DC gains. A constant per segment (``offset``) takes a steady
disturbance between setpoint and position, e.g. the bias of a position
estimate under GPS interference (7-10 cm on the shared offboard log); it is
not a substitute for the initial state, which is always estimated.

Why output error by default
---------------------------
``benchmarks/bench_identification.py`` fits one axis of known loops simulated
at 100 Hz (python-control ZOH), 60 s of the default multisine (0.1-5 Hz,
0.5 m, 2 m/s, 8 m/s^2), 2 mm white measurement noise, true order given,
scored on the last 30 % (see its results file for today's figures).
Equation-error ARX and the subspace methods weight the high frequencies,
where at 100 Hz there is only noise: their discrete poles land near ``z = 0``
or on the negative real axis (no continuous model has that ZOH
discretisation), or outside the unit circle. The output-error fit is the
maximum-likelihood estimate for white measurement noise, fits the continuous
coefficients directly and is stable by construction. Hence ``"oe"`` is the
default; ``"arx"`` and, with their optional packages, ``"n4sid"``,
``"moesp"`` (sippy_unipi) and ``"nfoursid"`` give the poles of the direct
path (the numerator and initial states are then fitted by least squares);
coupling paths need ``"oe"``.

Order selection (``order="auto"``)
----------------------------------
The direct path is fitted for orders 1, 2, ... up to :data:`MAX_ORDER`, each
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

Coupling paths
--------------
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
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from pmol.errors import InputError, ModelError
from pmol.identification import band as _band
from pmol.identification import quality
from pmol.identification.arx import arx_continuous, fit_arx
from pmol.identification.model import (
    AXES,
    AxisModel,
    AxisStatus,
    CouplingModel,
    IdentifiedModel,
)
from pmol.identification.oe import (
    OEFit,
    PathSpec,
    SegmentData,
    butterworth_poles,
    evaluate_poles,
    fit_oe,
)
from pmol.identification.segments import AxisSegments, pick_segments
from pmol.identification.subspace import SUBSPACE_METHODS, fit_subspace
from pmol.identification.zoh import pade1
from pmol.validate import sample_period

__all__ = [
    "identify",
    "identify_record",
    "METHODS",
    "MAX_ORDER",
    "ORDER_TOLERANCE",
    "COUPLING_P",
    "COUPLING_GAIN",
    "COUPLING_ORDER",
    "COLLINEAR",
    "MIN_EXCITATION",
    "MIN_SAMPLES",
]

METHODS = ("oe", "arx", *SUBSPACE_METHODS)
#: Highest order of a direct path tried by ``order="auto"`` (and accepted as an int).
MAX_ORDER = 4
#: Relative slack on the held-out RMS error when choosing the lowest order.
ORDER_TOLERANCE = 0.02
#: Significance level of the Wald test that keeps a coupling path.
COUPLING_P = 1e-3
#: Least relative drop of the held-out RMS error that keeps a coupling path.
COUPLING_GAIN = 0.01
#: Poles of a coupling path.
COUPLING_ORDER = 2
#: Inputs whose increments correlate more than this cannot be told apart.
COLLINEAR = 0.95
#: An axis whose setpoint moves less than this (m, peak to peak) is not excited.
MIN_EXCITATION = 0.01
#: Fewest samples accepted in a record.
MIN_SAMPLES = 40
#: Estimation samples needed per estimated parameter.
SAMPLES_PER_PARAMETER = 8
#: Butterworth radii (rad/s) that start the output-error search besides ARX.
START_RADII = (1.5, 6.0)
#: The leading numerator coefficient of a direct path is dropped (one zero fewer) while
#: its estimate is within this many standard deviations of zero.
ZERO_T = 2.0
#: A free DC gain further than this from 1 gets a warning.
DC_WARN = 0.05


# ------------------------------------------------------------------ checks
def _as_signal(name: str, value: Any) -> NDArray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(name, "an (N, 3) array of numbers (m)", type(value).__name__) from None
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(name, "shape (N, 3) (x, y, z columns, m)", a.shape)
    if np.isinf(a).any():
        k, j = np.argwhere(np.isinf(a))[0]
        raise InputError(f"{name}[{k}, {j}]", "finite values or NaN (not usable)", a[k, j])
    return a


def _check_args(u, y, dt, order, holdout, method, delay, coupling_threshold, min_fit):
    u = _as_signal("u", u)
    y = _as_signal("y", y)
    if u.shape[0] != y.shape[0]:
        raise InputError("y", f"as many samples as u ({u.shape[0]})", y.shape[0])
    if u.shape[0] < MIN_SAMPLES:
        raise InputError("u", f"at least {MIN_SAMPLES} samples", f"{u.shape[0]} samples")
    dt = sample_period("dt", dt)
    if order != "auto":
        if (
            isinstance(order, bool)
            or not isinstance(order, (int, np.integer))
            or not (1 <= order <= MAX_ORDER)
        ):
            raise InputError("order", f"'auto' or an integer 1..{MAX_ORDER}", order)
        order = int(order)
    if (
        isinstance(holdout, bool)
        or not isinstance(holdout, (int, float))
        or not (0 <= holdout <= 0.8)
    ):
        raise InputError("holdout", "a fraction in [0, 0.8]", holdout)
    if method not in METHODS:
        raise InputError("method", f"one of {list(METHODS)}", method)
    if (
        isinstance(delay, bool)
        or not isinstance(delay, (int, np.integer))
        or not (1 <= delay <= 50)
    ):
        raise InputError("delay", "an integer number of samples 1..50 (1: ZOH only)", delay)
    if not (isinstance(coupling_threshold, (int, float)) and 0 <= coupling_threshold < 1):
        raise InputError("coupling_threshold", "a fraction in [0, 1)", coupling_threshold)
    if not (isinstance(min_fit, (int, float)) and min_fit <= 100):
        raise InputError("min_fit", "a fit in % (at most 100)", min_fit)
    return u, y, float(dt), order, float(holdout), int(delay)


def _axes_arg(axes: Any) -> list[int]:
    if axes is None:
        return [0, 1, 2]
    if (
        not isinstance(axes, str)
        or not axes
        or any(a not in AXES for a in axes)
        or len(set(axes)) != len(axes)
    ):
        raise InputError("axes", "distinct letters among 'xyz', e.g. 'xyz' or 'z'", axes)
    return sorted(AXES.index(a) for a in axes)


def _segments_arg(segments, u, y, dt, controlled, ground, axes) -> dict[str, AxisSegments]:
    N = u.shape[0]
    names = "".join(AXES[i] for i in axes)
    if controlled is not None:
        controlled = np.asarray(controlled)
        if controlled.shape != (N, 3) or controlled.dtype != bool:
            raise InputError("controlled", f"a bool array of shape ({N}, 3)", controlled.shape)
    if ground is not None:
        ground = np.asarray(ground)
        if ground.shape != (N,) or ground.dtype != bool:
            raise InputError("ground", f"a bool array of shape ({N},)", ground.shape)
    if isinstance(segments, str) and segments == "auto":
        return pick_segments(
            u,
            y,
            dt,
            controlled=controlled,
            ground=ground,
            min_excitation=MIN_EXCITATION,
            axes=names,
        )
    if segments is None:
        segments = [(0, N)]
    try:
        pairs = [(int(a), int(b)) for a, b in segments]
    except (TypeError, ValueError):
        raise InputError(
            "segments", "'auto', None or a list of (start, stop) indices", segments
        ) from None
    for a, b in pairs:
        if not (0 <= a < b <= N):
            raise InputError("segments", f"ranges 0 <= start < stop <= {N}", (a, b))
    out = {}
    for i in axes:
        ok = []
        for a, b in pairs:
            if np.all(np.isfinite(u[a:b, i])) and np.all(np.isfinite(y[a:b, i])):
                ok.append((a, b))
        ex = max((float(np.ptp(u[a:b, i])) for a, b in ok), default=0.0)
        reason = None
        if not ok:
            reason = "no segment with finite setpoint and position"
        elif ex < MIN_EXCITATION:
            reason = (
                f"no excitation: the setpoint moves by {ex:.3g} m peak to peak "
                f"(needs {MIN_EXCITATION:g} m)"
            )
        out[AXES[i]] = AxisSegments(AXES[i], tuple(ok) if reason is None else (), ex, reason)
    return out


# ------------------------------------------------------------- data per axis
@dataclass
class _AxisData:
    """The segments of one output axis, each in its own origin."""

    i: int
    ranges: list[tuple[int, int]]
    segs: list[SegmentData]  # u: every column, delayed, minus its value at the start
    raw_u: list[NDArray]  # the same, not delayed (for ARX / subspace)

    @property
    def n_est(self) -> int:
        return sum(s.n_est for s in self.segs)


def _axis_data(i, ranges, u, ud, y, holdout) -> _AxisData:
    segs, raw = [], []
    for a, b in ranges:
        n_est = _split(u[a:b, i], holdout)
        o = ud[a].copy()
        o[~np.isfinite(o)] = 0.0
        yi = y[a:b, i] - o[i]
        segs.append(SegmentData(np.nan_to_num(ud[a:b] - o), yi, n_est))
        raw.append(np.nan_to_num(u[a:b] - o))
    return _AxisData(i, list(ranges), segs, raw)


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


def _fit_percent(ys: list[NDArray], yhats: list[NDArray]) -> float:
    """NRMSE fit over several segments (each about its own mean)."""
    num = sum(float(np.sum((y - h) ** 2)) for y, h in zip(ys, yhats, strict=True))
    den = sum(float(np.sum((y - y.mean()) ** 2)) for y in ys if y.size)
    if den == 0:
        return -math.inf
    return float(100.0 * (1.0 - math.sqrt(num / den)))


# ------------------------------------------------------------ one candidate
class _Candidate:
    """One fitted model of one output: scores, band, what is wrong with it."""

    def __init__(self, fit: OEFit, data: _AxisData, dt: float, holdout: float):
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
        self.fit_est = _fit_percent([a for a, _ in est], [b for _, b in est])
        self.fit_held = _fit_percent([a for a, _ in held], [b for _, b in held])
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
        (lo, hi), f, snr, rel = _band.trusted_band(
            fit.contributions[0], errors, dt, lambda fr: fit.response_rel_std(0, fr)
        )
        self.band = (lo, hi)
        self.excited = _band.excited_band([s.u[:, data.i] for s in segs], dt)
        self.freq, self.snr, self.rel = f, snr, rel
        self.pole_std = fit.pole_std(0)
        self.nyquist = 0.5 / dt
        self.resonance = quality.resonance(direct.poles, direct.num, direct.den, self.nyquist)
        self.underdamped = quality.resonance(direct.poles, None, None, self.nyquist)
        # a first-order loop whose pole wants to be faster than the log resolves
        self.fast_limit = bool(
            direct.at_bound
            and direct.spec.order == 1
            and abs(direct.poles[0]) > 0.5 * (0.9 * math.pi / dt)
        )
        self.fast = quality.fast_poles(direct.poles, self.excited)
        self.peak_db, self.peak_f = quality.peak_gain_db(direct.num, direct.den, self.nyquist)

    def problem(self, allow_resonance: bool, check_loose: bool) -> str | None:
        d = self.fit.paths[0]
        if not (np.all(np.isfinite(d.den)) and np.all(np.isfinite(d.num))):
            return "non-finite coefficients"
        if not all(np.all(np.isfinite(h)) for h in self.yhat):
            return "the simulated output is not finite"
        if d.at_bound and not self.fast_limit:
            return (
                f"a pole at the limit of the identifiable range (poles {_fmt_poles(d.poles)} "
                "rad/s): the record does not determine it"
            )
        if check_loose:
            loose = self.pole_std > 0.5 * np.abs(d.poles)
            if np.any(loose):
                p, e = d.poles[loose][0], self.pole_std[loose][0]
                return f"pole {complex(p):.4g} +- {e:.2g} rad/s is not determined by the data"
        why = quality.unsupported_poles(d.poles, self.excited, self.band)
        if why is not None:
            return why
        if self.underdamped is not None and not allow_resonance:
            return self.underdamped + " (allow_resonance=True keeps it with a warning)"
        return None


def _fmt_poles(p: NDArray) -> str:
    return "[" + ", ".join(f"{complex(x):.4g}" for x in np.sort_complex(p)) + "]"


# ---------------------------------------------------------------- fitting
@dataclass
class _Ctx:
    dt: float
    method: str
    holdout: float
    free_dc: bool
    offset: bool
    allow_resonance: bool
    w_min: float
    w_max: float
    delay: int


def _direct_spec(i: int, n: int, ctx: _Ctx) -> PathSpec:
    return PathSpec(i, n, None if ctx.free_dc else 1.0)


def _coupling_spec(j: int, ctx: _Ctx) -> PathSpec:
    return PathSpec(j, COUPLING_ORDER, None if ctx.free_dc else 0.0)


def _n_params(paths: list[PathSpec], n_segs: int, offset: bool) -> int:
    n = sum(2 * p.order - (p.dc is not None) for p in paths)
    return n + n_segs * (sum(p.order for p in paths) + int(offset))


def _direct_starts(data: _AxisData, n: int, ctx: _Ctx, extra, others) -> list[list[NDArray]]:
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


def _fit_direct(data: _AxisData, n: int, ctx: _Ctx, extra=(), others=()) -> OEFit:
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
        raise ModelError(f"unstable: poles {_fmt_poles(poles)} rad/s")
    return evaluate_poles(
        data.segs, ctx.dt, spec, [poles], w_min=ctx.w_min, w_max=ctx.w_max, offset=ctx.offset
    )


def _try(fun, *args, **kwargs):
    try:
        return fun(*args, **kwargs), None
    except ModelError as exc:
        return None, str(exc)
    except (np.linalg.LinAlgError, ValueError, FloatingPointError) as exc:
        return None, f"the fit failed: {exc}"


def _scan_orders(data: _AxisData, orders: list[int], ctx: _Ctx, others=()):
    """Fit the direct path for increasing orders; pick one (see the module doc).

    ``others``: (spec, poles) of coupling paths fitted along (none in the first pass).
    """
    scan: dict[int, Any] = {}
    cands: dict[int, _Candidate] = {}
    prev = None
    best = math.inf
    for n in orders:
        need = SAMPLES_PER_PARAMETER * _n_params(
            [_direct_spec(data.i, n, ctx)] + [sp for sp, _ in others], len(data.segs), ctx.offset
        )
        if data.n_est < need:
            scan[n] = f"needs {need} estimation samples, the segments have {data.n_est}"
            break
        extra = []
        if prev is not None:  # continue from the previous order with a faster pole
            p = prev.fit.paths[0].poles
            extra.append(np.concatenate([p, [-3.0 * float(np.abs(p).max())] * (n - prev.n)]))
        fit, why = _try(_fit_direct, data, n, ctx, extra, others)
        cand = None if fit is None else _Candidate(fit, data, ctx.dt, ctx.holdout)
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


def _score(c: _Candidate, holdout: float) -> float:
    return c.rms_held if holdout > 0 else c.bic


def _margin(best: float, holdout: float) -> float:
    if not math.isfinite(best):
        return 0.0
    return best * ORDER_TOLERANCE / (1 + ORDER_TOLERANCE) if holdout > 0 else 0.0


def _choose(cands: dict[int, _Candidate], holdout: float) -> int:
    if len(cands) == 1:
        return next(iter(cands))
    if holdout > 0:
        best = min(c.rms_held for c in cands.values())
        return min(n for n, c in cands.items() if c.rms_held <= best * (1 + ORDER_TOLERANCE))
    return min(cands, key=lambda n: cands[n].bic)


def _wald(fit: OEFit, k: int) -> float:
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


def _increment_corr(data: _AxisData, j: int, others: list[int]) -> tuple[float, int]:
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


def _add_couplings(base: _Candidate, data: _AxisData, cands: list[int], ctx: _Ctx, thresh):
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
            p = _wald(cand.fit, k_path)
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
            res = quality.resonance(pr.poles, None, None, 0.5 / ctx.dt)
            if p >= COUPLING_P:
                why = f"not significant (Wald p = {p:.2g}, {how})"
            elif contrib < thresh:
                why = f"too small ({100 * contrib:.2g} % of the output < {100 * thresh:g} %)"
            elif not better:
                why = (
                    f"does not improve the held-out data ({how}, needs -{100 * COUPLING_GAIN:g} %)"
                )
            elif pr.at_bound:
                why = f"its poles {_fmt_poles(pr.poles)} rad/s sit at the identifiable limit"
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


def _try_coupling(base: _Candidate, data: _AxisData, j: int, ctx: _Ctx):
    specs = [p.spec for p in base.fit.paths] + [_coupling_spec(j, ctx)]
    need = SAMPLES_PER_PARAMETER * _n_params(specs, len(data.segs), ctx.offset)
    if data.n_est < need:
        return None, f"too few samples for the path ({data.n_est} < {need})"
    known = [p.poles for p in base.fit.paths]
    wn = float(np.exp(np.mean(np.log(np.abs(base.fit.paths[0].poles)))))
    starts = []
    for r in (0.3 * wn, wn, 3.0 * wn):
        r = float(np.clip(r, ctx.w_min * 2, ctx.w_max / 2))
        starts.append(known + [butterworth_poles(COUPLING_ORDER, r)])
    fit, why = _try(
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
    return (_Candidate(fit, data, ctx.dt, ctx.holdout), len(specs) - 1), None


def _prune_zeros(cand: _Candidate, data: _AxisData, ctx: _Ctx) -> _Candidate:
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
        refit, _ = _try(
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
        c2 = _Candidate(refit, data, ctx.dt, ctx.holdout)
        worse = ctx.holdout > 0 and c2.rms_held > cand.rms_held * (1 + ORDER_TOLERANCE)
        if worse or c2.problem(ctx.allow_resonance, False) is not None:
            return cand
        cand = c2


def _with_dead_time(num, den, tau):
    if tau <= 0:
        return num, den
    pn, pd = pade1(tau)
    num, den = np.convolve(num, pn), np.convolve(den, pd)
    return num / den[0], den / den[0]


def _identify_axis(
    i, seg: AxisSegments, u, ud, y, t, ctx: _Ctx, orders, coupling, thresh, min_fit, dc_range
):
    ax = AXES[i]
    times = tuple((float(t[a]), float(t[b - 1])) for a, b in seg.segments)
    if seg.reason is not None or not seg.segments:
        return AxisStatus(ax, False, seg.reason or "no segment", times), None, None
    data = _axis_data(i, seg.segments, u, ud, y, ctx.holdout)
    if ctx.holdout > 0 and any(s.y.size - s.n_est < 2 for s in data.segs):
        return AxisStatus(ax, False, "segments too short to hold data out", times), None, None
    scan, cand = _scan_orders(data, orders, ctx)
    if cand is None:
        reasons = "; ".join(f"order {n}: {why}" for n, why in scan.items())
        return AxisStatus(ax, False, f"no acceptable model ({reasons})", times), None, None
    cands = []
    dropped: dict[str, str] = {}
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
    kept: dict[int, dict] = {}
    if cands:
        cand, kept, more = _add_couplings(cand, data, cands, ctx, thresh)
        dropped.update(more)
    if kept:  # the order of the direct path again, now with the couplings in the model
        others = [(p.spec, p.poles) for p in cand.fit.paths[1:]]
        scan2, cand2 = _scan_orders(data, orders, ctx, others)
        if cand2 is not None:
            scan = {n: (v, scan2.get(n, "not tried")) for n, v in scan.items()} | {
                n: ("not tried", v) for n, v in scan2.items() if n not in scan
            }
            cand = cand2
    cand = _prune_zeros(cand, data, ctx)
    for info in kept.values():
        info["p"] = _wald(cand.fit, info["k"])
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
    tau = (ctx.delay - 1) * ctx.dt
    num, den = _with_dead_time(direct.num, direct.den, tau)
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


def _held_motion_share(data: _AxisData) -> float:
    tot = sum(float(np.sum(np.abs(np.diff(s.u[:, data.i])))) for s in data.segs)
    held = sum(float(np.sum(np.abs(np.diff(s.u[s.n_est :, data.i])))) for s in data.segs)
    return held / tot if tot > 0 else 0.0


def _delayed(u: NDArray, samples: int) -> NDArray:
    if samples <= 0:
        return u
    out = np.empty_like(u)
    out[samples:] = u[:-samples]
    out[:samples] = u[0]
    return out


# -------------------------------------------------------------- the driver
def identify(
    u: Any,
    y: Any,
    dt: float,
    *,
    order: int | str = "auto",
    coupling: bool = True,
    holdout: float = 0.3,
    method: str = "oe",
    delay: int = 1,
    axes: str | None = None,
    coupling_threshold: float = 0.01,
    min_fit: float = 50.0,
    free_dc: bool = False,
    offset: bool = True,
    dc_gain_range: tuple[float, float] | None = (0.5, 2.0),
    allow_resonance: bool = False,
    segments: Any = "auto",
    controlled: Any = None,
    ground: Any = None,
    t: Any = None,
    source: str = "",
) -> IdentifiedModel:
    """Identify the closed loop from position setpoints ``u`` to positions ``y``.

    Parameters
    ----------
    u
        ``(N, 3)`` commanded position setpoint (m); NaN where not defined.
    y
        ``(N, 3)`` measured position (m), in the same frame and origin as
        ``u`` (any common origin: each segment is taken relative to its first
        setpoint, and its initial state is estimated).
    dt
        Sample period (s).
    order
        ``"auto"`` (1..4, see the module doc) or the number of poles of each direct path.
    coupling
        Try coupling paths from the other excited setpoint axes (kept only when
        significant on held-out data).
    holdout
        Fraction of every segment, at its end, held out: the model is fitted on
        the rest and its fit is reported on these (the simulation runs through
        the whole segment). 0 reports the fit on the estimation samples.
    method
        ``"oe"`` (default), ``"arx"``, or with optional packages ``"n4sid"``,
        ``"moesp"`` (sippy_unipi) and ``"nfoursid"``.
    delay
        Samples from a setpoint change to its first effect on the position: 1
        is the zero-order hold alone; ``d > 1`` adds a dead time of ``(d - 1)
        dt``, exported as a first-order Padé factor.
    axes
        Output axes to look at, e.g. ``"z"``; default ``"xyz"``.
    coupling_threshold
        Smallest RMS of a kept coupling path's contribution, relative to the
        RMS deviation of the output.
    min_fit
        Axes whose fit (%) is below this are not identified.
    free_dc
        Fit the DC gains instead of ``P(0) = I``.
    offset
        Estimate a constant per segment: a steady disturbance between setpoint
        and position (an estimator bias, wind). The initial state of every
        segment is estimated in any case.
    dc_gain_range
        With ``free_dc``: accepted DC gains of the direct paths; ``None`` accepts any.
    allow_resonance
        Keep models that resonate (damping below 0.2 or a gain peak above
        6 dB) with a warning instead of refusing that order.
    segments
        ``"auto"`` (:func:`~pmol.identification.segments.pick_segments`),
        ``None`` (the whole record is one segment) or a list of
        ``(start, stop)`` sample ranges.
    controlled
        ``(N, 3)`` bool: the position loop of that axis tracked the setpoint
        (flight modes); used by ``segments="auto"``.
    ground
        ``(N,)`` bool: the vehicle was on the ground (a land detector); added to
        the ground contact found in the data; used by ``segments="auto"``.
    t
        ``(N,)`` sample times (s) for the reports; default ``k dt``.
    source
        Where the data came from, written into the metadata.

    Returns
    -------
    IdentifiedModel
        The identified axes in ``axes`` and, in ``status``, every axis looked
        at with the reason when it was not identified.

    Raises
    ------
    InputError
        Bad arguments (named), too few samples.
    ModelError
        When no axis could be identified; the message gives every axis' reason.
    """
    u, y, dt, order, holdout, delay = _check_args(
        u, y, dt, order, holdout, method, delay, coupling_threshold, min_fit
    )
    outputs = _axes_arg(axes)
    N = u.shape[0]
    tt = np.arange(N) * dt if t is None else np.asarray(t, dtype=float)
    if tt.shape != (N,):
        raise InputError("t", f"shape ({N},)", tt.shape)
    if dc_gain_range is not None and not (
        len(dc_gain_range) == 2 and 0 < dc_gain_range[0] < dc_gain_range[1]
    ):
        raise InputError("dc_gain_range", "(low, high) with 0 < low < high, or None", dc_gain_range)
    seginfo = _segments_arg(segments, u, y, dt, controlled, ground, outputs)
    longest = max((b - a for s in seginfo.values() for a, b in s.segments), default=N)
    ctx = _Ctx(
        dt=dt,
        method=method,
        holdout=holdout,
        free_dc=bool(free_dc),
        offset=bool(offset),
        allow_resonance=bool(allow_resonance),
        w_min=1.0 / (longest * dt),
        w_max=0.9 * math.pi / dt,
        delay=delay,
    )
    orders = list(range(1, MAX_ORDER + 1)) if order == "auto" else [order]
    ud = _delayed(u, delay - 1)
    status: dict[str, AxisStatus] = {}
    results: dict[str, AxisModel] = {}
    yhat = np.full_like(y, np.nan)
    for i in outputs:
        st, m, yh = _identify_axis(
            i,
            seginfo[AXES[i]],
            u,
            ud,
            y,
            tt,
            ctx,
            orders,
            coupling,
            coupling_threshold,
            min_fit,
            dc_gain_range,
        )
        status[AXES[i]] = st
        if m is not None:
            results[AXES[i]] = m
            yhat[:, i] = yh
    if not results:
        why = "; ".join(f"{a}: {s.reason}" for a, s in status.items())
        raise ModelError(f"no axis could be identified ({why})")
    return IdentifiedModel(
        axes=results,
        status=status,
        dt=dt,
        method=method,
        holdout=holdout,
        n_samples=N,
        delay=delay,
        source=source,
        free_dc=bool(free_dc),
        t=tt,
        u=u,
        y=y,
        yhat=yhat,
    )


def identify_record(record: Any, **kwargs: Any) -> IdentifiedModel:
    """Identify from a :class:`pmol.io.records.FlightRecord`.

    ``u`` is the record's setpoint and ``y`` its position (one frame, one
    origin), ``t`` its times. A record imported from a log carries, per sample
    and axis, why the position loop did not track there (``record.drop``):
    samples on the ground (``LANDED``) count as ground contact, every other
    reason as "not position-controlled". Keyword arguments go to
    :func:`identify` (``controlled`` and ``ground`` override the record's);
    ``source`` defaults to the record's source file or vehicle.
    """
    from pmol.io.records import FlightRecord
    from pmol.io.segments import Drop

    if not isinstance(record, FlightRecord):
        raise InputError("record", "a FlightRecord", type(record).__name__)
    if record.n_samples < MIN_SAMPLES:
        raise InputError("record", f"at least {MIN_SAMPLES} samples", f"{record.n_samples} samples")
    kwargs.setdefault("source", str(record.meta.get("source", record.vehicle)))
    kwargs.setdefault("t", np.asarray(record.t, dtype=float))
    if record.drop is not None:
        drop = np.asarray(record.drop, dtype=np.int64)
        kwargs.setdefault("controlled", (drop & ~int(Drop.LANDED)) == 0)
        kwargs.setdefault("ground", np.any(drop & int(Drop.LANDED), axis=1))
    sp = np.asarray(record.setpoint, dtype=float)
    pos = np.asarray(record.pos, dtype=float)
    return identify(sp, pos, float(record.dt), **kwargs)
