"""Identify a vehicle's closed loop (position setpoint -> position) from a flight.

Per output axis the model is a continuous MISO transfer function with a common
denominator, ``y_i = (b_ii u_i + sum_j b_ij u_j) / a_i + c_i``, sampled with a
zero-order hold, as pmol uses it. The default method, ``"oe"``, fits the
continuous coefficients directly by output error on that ZOH simulation (see
:mod:`pmol.identification.oe`), started from a least-squares ARX fit and from
Butterworth pole sets.

Why output error by default
---------------------------
``benchmarks/bench_identification.py`` fits one axis of known loops simulated at
100 Hz (python-control ZOH), 60 s of the default multisine (0.1-5 Hz, 0.5 m,
2 m/s, 8 m/s^2), 2 mm white measurement noise, true order given, scored on the
last 30 %:

* 2nd order: ``oe`` fit 98.0 %, pole error 0.1 %, 0.5 s. ARX and sippy N4SID:
  no continuous ZOH equivalent; MOESP: unstable; nfoursid: fit -37000 %.
* 3rd order, lag pole 12 rad/s: ``oe`` fit 98.0 %, pole error 0.7-11 %. ARX,
  nfoursid: no equivalent; N4SID: fit 38 %, pole error 1700 %; MOESP: unstable.
* 3rd order, lag pole 20 rad/s: ``oe`` fit 98.0 %, pole error 4.5-38 %. ARX,
  nfoursid: no equivalent; N4SID: fit 42 %; MOESP: unstable.
* coupled (z setpoint -> y): ``oe`` fit 98.2 %, pole error 0.0 %. ARX: fit 57 %,
  pole error 97 %; N4SID: 44-54 %, 83-445 %; MOESP: 61 %, 12-30 %; nfoursid:
  unstable.

(poles: largest relative error; ranges over 2 noise seeds.) Equation-error ARX
and the subspace methods weight the high frequencies, where at 100 Hz there is
only noise: their discrete poles land near ``z = 0`` or on the negative real
axis (no continuous model has that ZOH discretisation), or outside the unit
circle. On noise-free data ARX with the matrix-log ZOH inverse and nfoursid are
exact, sippy's N4SID/MOESP are not (13-21 % pole error with 20 block rows). The
output-error fit is the maximum-likelihood estimate for white measurement noise,
fits the continuous coefficients directly and is stable by construction; its
errors match its own reported pole uncertainty (the attitude-lag pole above
the loop bandwidth is the least determined: a 20 rad/s lag behind a 4 rad/s
loop is worth a flight with more acceleration, see
:func:`~pmol.identification.excitation.design_excitation`). Hence ``"oe"`` is
the default; ``"arx"`` and, with their optional packages, ``"n4sid"``,
``"moesp"`` (sippy_unipi) and ``"nfoursid"`` remain available and are checked
and scored the same way.

Order selection (``order="auto"``)
----------------------------------
The axis is fitted alone (its own setpoint only) for orders 1, 2, ... up to
:data:`MAX_ORDER`, each started from the previous order's poles plus a faster
one; orders whose model is unstable, has a pole at the limit of the
identifiable range (slower than ``1 / T`` or faster than 0.9 x Nyquist, i.e.
not determined by the record) or has no continuous equivalent are refused. The
scan stops at the first order that does not lower the held-out RMS error by more
than :data:`ORDER_TOLERANCE` (relative); of the orders fitted, the lowest whose
error is within that tolerance of the best is chosen. With ``holdout=0`` the
criterion is BIC (``N log(RSS / N) + p log N`` on the estimation samples).
Orders with a pole whose reported 1-sigma uncertainty exceeds half its
magnitude (typically a pole cancelled by a zero: more poles than the data
support) are refused in the scan.

Cross terms
-----------
With ``coupling=True`` every other excited setpoint axis is then added at the
chosen order (common denominator). A cross term is kept only when it is
statistically significant (Wald test of its coefficients, p < :data:`COUPLING_P`)
*and* its simulated contribution has an RMS of at least ``coupling_threshold``
of the output's RMS deviation, and only if the cross terms do not worsen the
held-out fit; the others are dropped, the axis is refitted without them and the
reason is reported in :attr:`AxisModel.dropped`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from pmol.errors import InputError, ModelError
from pmol.identification import band as _band
from pmol.identification.arx import arx_continuous, fit_arx
from pmol.identification.model import AXES, AxisModel, IdentifiedModel, nrmse_fit
from pmol.identification.oe import OEFit, butterworth_poles, evaluate_fixed, fit_oe
from pmol.identification.subspace import SUBSPACE_METHODS, fit_subspace
from pmol.identification.zoh import pade1, simulate_tf
from pmol.validate import sample_period

__all__ = [
    "identify",
    "identify_record",
    "METHODS",
    "MAX_ORDER",
    "ORDER_TOLERANCE",
    "COUPLING_P",
    "MIN_EXCITATION",
    "MIN_SAMPLES",
]

METHODS = ("oe", "arx", *SUBSPACE_METHODS)
#: Highest order tried by ``order="auto"`` (and accepted as an int).
MAX_ORDER = 4
#: Relative slack on the held-out RMS error when choosing the lowest order.
ORDER_TOLERANCE = 0.02
#: Significance level of the Wald test that keeps a cross term.
COUPLING_P = 1e-3
#: An axis whose setpoint deviation moves less than this (m, peak to peak) is not excited.
MIN_EXCITATION = 0.01
#: Fewest samples accepted (before the hold-out split).
MIN_SAMPLES = 40
#: Samples per estimated parameter needed on the estimation part.
SAMPLES_PER_PARAMETER = 8
#: Butterworth radii (rad/s) that start the output-error search besides ARX.
START_RADII = (1.5, 6.0)


# ------------------------------------------------------------------ checks
def _as_signal(name: str, value: Any) -> NDArray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(name, "an (N, 3) array of numbers (m)", type(value).__name__) from None
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(name, "shape (N, 3) (x, y, z columns, m)", a.shape)
    bad = ~np.isfinite(a)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise InputError(f"{name}[{k}, {j}]", "finite values", a[k, j])
    return a


def _check_args(u, y, dt, order, holdout, method, delay, coupling_threshold, min_fit):
    u = _as_signal("u", u)
    y = _as_signal("y", y)
    if u.shape[0] != y.shape[0]:
        raise InputError("y", f"as many samples as u ({u.shape[0]})", y.shape[0])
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


def _axes_arg(axes: Any, u: NDArray) -> tuple[list[int], list[int]]:
    """Requested output axes and the excited inputs."""
    ptp = np.ptp(u, axis=0)
    excited = [j for j in range(3) if ptp[j] >= MIN_EXCITATION]
    if axes is None:
        if not excited:
            raise InputError(
                "u",
                f"at least one setpoint axis moving by {MIN_EXCITATION * 100:g} cm or more",
                f"peak-to-peak {np.round(ptp, 4).tolist()} m",
            )
        return excited, excited
    if (
        not isinstance(axes, str)
        or not axes
        or any(a not in AXES for a in axes)
        or len(set(axes)) != len(axes)
    ):
        raise InputError("axes", "distinct letters among 'xyz', e.g. 'xyz' or 'z'", axes)
    out = [AXES.index(a) for a in axes]
    for j in out:
        if j not in excited:
            raise InputError(
                f"u[:, {j}] ({AXES[j]} setpoint)",
                f"an excited axis (peak to peak >= {MIN_EXCITATION:g} m) to identify {AXES[j]}",
                f"{ptp[j]:.4g} m",
                hint=f"leave {AXES[j]!r} out of axes=",
            )
    return out, excited


# ------------------------------------------------------------ one candidate
class _Candidate:
    """One fitted model of one output: coefficients, export, simulation, score."""

    def __init__(self, fit: OEFit, u, y, dt, delay, n_est):
        self.fit = fit
        self.n = fit.order
        self.tau = (delay - 1) * dt
        den, nums = fit.den, dict(fit.nums)
        if self.tau > 0:
            pn, pd = pade1(self.tau)
            nums = {j: np.convolve(b, pn) for j, b in nums.items()}
            den = np.convolve(den, pd)
            den, nums = den / den[0], {j: b / pd[0] for j, b in nums.items()}
        self.den, self.nums = den, nums
        yhat = np.full(y.size, fit.offset)
        self.contrib = {}
        for j, b in nums.items():
            c = simulate_tf(b, den, dt, u[:, j])
            self.contrib[j] = c
            yhat += c
        self.yhat = yhat
        self.n_est = n_est
        held = slice(n_est, None) if n_est < y.size else slice(0, n_est)
        self.fit_held = nrmse_fit(y[held], yhat[held])
        self.fit_est = nrmse_fit(y[:n_est], yhat[:n_est])
        self.rms_held = float(np.sqrt(np.mean((y[held] - yhat[held]) ** 2)))
        r = y[:n_est] - yhat[:n_est]
        p = self.n + len(nums) * self.n + 1
        self.bic = n_est * math.log(max(float(r @ r) / n_est, 1e-300)) + p * math.log(n_est)
        self.problem = self._problem(dt)

    def _problem(self, dt) -> str | None:
        poles = self.fit.poles
        if not np.all(np.isfinite(self.den)) or not all(
            np.all(np.isfinite(b)) for b in self.nums.values()
        ):
            return "non-finite coefficients"
        if np.any(poles.real >= 0):
            return f"unstable: poles {_fmt_poles(poles)} rad/s"
        if self.fit.at_bound:
            return (
                f"a pole at the limit of the identifiable range (poles {_fmt_poles(poles)} "
                "rad/s): the record does not determine it"
            )
        if not np.all(np.isfinite(self.yhat)):
            return "the simulated output is not finite"
        return None


def _fmt_poles(p: NDArray) -> str:
    return "[" + ", ".join(f"{complex(x):.4g}" for x in np.sort_complex(p)) + "]"


def _fit_one(
    method, u, y, dt, n, inputs, delay, n_est, w_min, w_max, extra_starts=(), only_extra=False
):
    if method == "oe":
        starts = list(extra_starts)
        if only_extra and starts:
            return fit_oe(
                u,
                y,
                dt,
                n,
                inputs,
                delay=delay,
                n_est=n_est,
                starts=starts,
                w_min=w_min,
                w_max=w_max,
            )
        try:
            a, _, _ = fit_arx(u, y, n, inputs, delay=delay, n_est=n_est)
            z = np.roots(a).astype(complex)
            z = np.where(np.abs(z) < 1e-6, 1e-6, z)
            starts.append(np.log(z) / dt)
        except (np.linalg.LinAlgError, ValueError):
            pass
        for r in START_RADII:
            starts.append(butterworth_poles(n, float(np.clip(r, w_min * 2, w_max / 2))))
        return fit_oe(
            u, y, dt, n, inputs, delay=delay, n_est=n_est, starts=starts, w_min=w_min, w_max=w_max
        )
    if method == "arx":
        a, b, _ = fit_arx(u, y, n, inputs, delay=delay, n_est=n_est)
        den, nums = arx_continuous(a, b, dt)
    else:
        den, nums = fit_subspace(u, y, dt, n, inputs, method=method, delay=delay, n_est=n_est)
    poles = np.roots(den)
    if not (np.all(np.isfinite(den)) and all(np.all(np.isfinite(b)) for b in nums.values())):
        raise ModelError(f"{method}: non-finite coefficients")
    if np.any(poles.real >= 0):
        raise ModelError(f"unstable: poles {_fmt_poles(poles)} rad/s")
    return evaluate_fixed(u, y, dt, den, nums, delay=delay, n_est=n_est)


def _try(method, u, y, dt, n, inputs, delay, n_est, w_min, w_max, extra=(), only_extra=False):
    try:
        fit = _fit_one(method, u, y, dt, n, inputs, delay, n_est, w_min, w_max, extra, only_extra)
    except ModelError as exc:
        return None, str(exc)
    except (np.linalg.LinAlgError, ValueError, FloatingPointError) as exc:
        return None, f"{method} failed: {exc}"
    cand = _Candidate(fit, u, y, dt, delay, n_est)
    return cand, cand.problem


def _wald(cand: _Candidate, k: int, n: int) -> float:
    """p-value of 'the coefficients of input number k are zero'."""
    cov = cand.fit.cov
    if cov is None:
        return 0.0
    sl = slice(n + k * n, n + (k + 1) * n)
    w0 = cand.fit.w0
    j = list(cand.fit.nums)[k]
    beta = np.asarray(cand.fit.nums[j], dtype=float)[::-1][:n] / w0 ** (n - np.arange(n))
    C = cov[sl, sl]
    try:
        chi2 = float(beta @ np.linalg.solve(C, beta))
    except np.linalg.LinAlgError:
        chi2 = float(beta @ np.linalg.pinv(C) @ beta)
    return float(stats.chi2.sf(chi2, n))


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
    dc_gain_range: tuple[float, float] | None = (0.5, 2.0),
    source: str = "",
) -> IdentifiedModel:
    """Identify the closed loop from setpoint deviations ``u`` to position deviations ``y``.

    Parameters
    ----------
    u
        ``(N, 3)`` commanded position setpoint minus its start value (m).
    y
        ``(N, 3)`` measured position minus its start value (m). A constant
        offset (e.g. the noise of the first sample) is estimated with the model.
    dt
        Sample period (s).
    order
        ``"auto"`` (1..4, see the module doc) or the number of poles per axis.
    coupling
        Fit cross terms from the other excited setpoint axes (kept only when
        significant).
    holdout
        Fraction of the samples, at the end, held out: the model is fitted on
        the rest and its fit is reported on these (the simulation runs through
        the whole record). 0 reports the fit on the estimation samples.
    method
        ``"oe"`` (default), ``"arx"``, or with optional packages ``"n4sid"``,
        ``"moesp"`` (sippy_unipi) and ``"nfoursid"``.
    delay
        Samples from a setpoint change to its first effect on the position: 1
        is the zero-order hold alone; ``d > 1`` adds a dead time of ``(d - 1)
        dt``, exported as a first-order Padé factor.
    axes
        Output axes to identify, e.g. ``"z"``; default: every excited axis
        (setpoint moving by at least :data:`MIN_EXCITATION` peak to peak).
    coupling_threshold
        Smallest RMS of a kept cross term's contribution, relative to the RMS
        deviation of the output.
    min_fit
        Fits (%) below this are refused as garbage.
    dc_gain_range
        Accepted DC gains of the diagonal entries (a position loop is near 1);
        ``None`` accepts any.
    source
        Where the data came from, written into the metadata.

    Returns
    -------
    IdentifiedModel

    Raises
    ------
    InputError
        Bad arguments (named), an axis to identify that is not excited, too few samples.
    ModelError
        When no acceptable model is found: unstable, a pole the record does not
        determine, no continuous equivalent, a fit below ``min_fit`` or a DC
        gain outside ``dc_gain_range``; the message says which and why.
    """
    u, y, dt, order, holdout, delay = _check_args(
        u, y, dt, order, holdout, method, delay, coupling_threshold, min_fit
    )
    outputs, excited = _axes_arg(axes, u)
    N = u.shape[0]
    n_held = int(round(holdout * N))
    n_est = N - n_held
    m_max = len(excited) if coupling else 1
    orders = list(range(1, MAX_ORDER + 1)) if order == "auto" else [order]
    need = {n: max(MIN_SAMPLES, SAMPLES_PER_PARAMETER * (n + m_max * n + 1)) for n in orders}
    orders_ok = [n for n in orders if n_est >= need[n]]
    if holdout > 0 and n_held < 10 and N >= MIN_SAMPLES and orders_ok:
        raise InputError(
            "holdout", f"0, or a fraction holding out at least 10 of the {N} samples", holdout
        )
    if N < MIN_SAMPLES or not orders_ok or (holdout > 0 and n_held < 10):
        n0 = orders[0]
        want = max(need[n0], MIN_SAMPLES)
        total = int(math.ceil(want / max(1 - holdout, 1e-9)))
        if holdout > 0:
            total = max(total, int(math.ceil(10 / holdout)))
        raise InputError(
            "u",
            f"at least {total} samples for order {n0} with holdout={holdout:g}",
            f"{N} samples",
        )
    T = N * dt
    w_min, w_max = 1.0 / T, 0.9 * math.pi / dt
    y0 = y.copy()
    yhat_all = np.zeros_like(y0)
    results: dict[str, AxisModel] = {}
    for i in outputs:
        ax = AXES[i]
        inputs = [i] + ([j for j in excited if j != i] if coupling else [])
        yi = y0[:, i]
        scan, cand = _scan_orders(
            method, u, yi, dt, i, orders_ok, delay, n_est, w_min, w_max, holdout
        )
        if cand is None:
            reasons = "; ".join(f"order {n}: {why}" for n, why in scan.items())
            raise ModelError(f"axis {ax}: no acceptable model ({reasons})")
        dropped: dict[str, str] = {}
        if len(inputs) > 1:
            cand, dropped = _add_coupling(
                cand,
                inputs,
                i,
                u,
                yi,
                dt,
                delay,
                n_est,
                w_min,
                w_max,
                method,
                coupling_threshold,
                holdout,
            )
        _final_checks(ax, cand, min_fit, dc_gain_range, i, holdout)
        fit = cand.fit
        (lo, hi), f, db, rel = _band.trusted_band(cand.contrib[i], yi - cand.yhat, dt, fit, i)
        results[ax] = AxisModel(
            axis=ax,
            order=cand.n,
            den=cand.den,
            pole_std=_pole_std(fit),
            nums={AXES[j]: b for j, b in cand.nums.items()},
            poles=fit.poles,
            dc_gain=float(cand.nums[i][-1] / cand.den[-1]),
            fit=cand.fit_held,
            fit_estimation=cand.fit_est,
            band_hz=(lo, hi),
            offset=fit.offset,
            dead_time=cand.tau,
            residual_rms=fit.sigma,
            dropped=dropped,
            order_scan=scan,
            _freq=f,
            _snr_db=db,
            _rel_std=rel,
        )
        yhat_all[:, i] = cand.yhat
    return IdentifiedModel(
        axes=results,
        dt=dt,
        method=method,
        holdout=holdout,
        n_samples=N,
        n_estimation=n_est,
        delay=delay,
        source=source,
        u=u,
        y=y0,
        yhat=yhat_all,
    )


def _scan_orders(method, u, yi, dt, i, orders, delay, n_est, w_min, w_max, holdout):
    """Fit the axis alone (no cross terms) for increasing orders; pick one.

    The scan stops at the first order that does not lower the score (held-out
    RMS error, or AIC with ``holdout=0``) by more than :data:`ORDER_TOLERANCE`.
    """
    scan: dict[int, Any] = {}
    cands: dict[int, _Candidate] = {}
    prev = None
    best = math.inf
    for n in orders:
        extra = []
        if prev is not None:  # continue from the previous order with a faster pole
            fastest = float(np.abs(prev.fit.poles).max())
            extra.append(np.concatenate([prev.fit.poles, [-3.0 * fastest] * (n - prev.n)]))
        cand, problem = _try(method, u, yi, dt, n, [i], delay, n_est, w_min, w_max, extra)
        if problem is None and len(orders) > 1:
            sd = _pole_std(cand.fit)
            loose = sd > 0.5 * np.abs(cand.fit.poles)
            if np.any(loose):
                p, e = cand.fit.poles[loose][0], sd[loose][0]
                problem = f"pole {complex(p):.4g} +- {e:.2g} rad/s is not determined by the data"
        if problem is not None:
            scan[n] = problem
            if cands:
                break
            continue
        scan[n] = round(cand.fit_held, 3)
        cands[n] = cand
        prev = cand
        score = _score(cand, holdout)
        improved = score < best - _margin(best, holdout)
        best = min(best, score)
        if len(cands) > 1 and not improved:
            break
    if not cands:
        return scan, None
    return scan, cands[_choose(cands, holdout)]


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


def _add_coupling(siso, inputs, i, u, yi, dt, delay, n_est, w_min, w_max, method, thresh, holdout):
    """Fit the cross terms at the chosen order; drop the insignificant ones and refit.

    With held-out data the cross terms must also not worsen the held-out fit.
    """
    n = siso.n
    full, problem = _try(
        method, u, yi, dt, n, inputs, delay, n_est, w_min, w_max, [siso.fit.poles], only_extra=True
    )
    if full is None or problem is not None:
        why = f"the model with cross terms failed ({problem})"
        return siso, {AXES[j]: why for j in inputs if j != i}
    scale = float(np.sqrt(np.mean((yi - yi[:n_est].mean()) ** 2)))
    dropped = {}
    keep = [i]
    for k, j in enumerate(inputs):
        if j == i:
            continue
        p = _wald(full, k, n)
        rel = float(np.sqrt(np.mean(full.contrib[j] ** 2))) / max(scale, 1e-12)
        if p >= COUPLING_P:
            dropped[AXES[j]] = f"not significant (Wald p = {p:.2g}, contribution {100 * rel:.2g} %)"
        elif rel < thresh:
            dropped[AXES[j]] = (
                f"too small (contribution {100 * rel:.2g} % of the output < {100 * thresh:g} %)"
            )
        else:
            keep.append(j)
    if keep == [i]:
        return siso, dropped
    reduced = full
    if dropped:
        reduced, problem = _try(
            method,
            u,
            yi,
            dt,
            n,
            keep,
            delay,
            n_est,
            w_min,
            w_max,
            [full.fit.poles],
            only_extra=True,
        )
        if reduced is None or problem is not None:
            reduced = full
            dropped = {j: why + "; kept, the model without it failed" for j, why in dropped.items()}
    if holdout > 0 and reduced.rms_held > siso.rms_held:
        why = (
            f"significant but worsens the held-out fit ({reduced.fit_held:.2f} % with it, "
            f"{siso.fit_held:.2f} % without)"
        )
        dropped.update({AXES[j]: why for j in keep if j != i})
        return siso, dropped
    return reduced, dropped


def _pole_std(fit: OEFit) -> NDArray:
    """1-sigma uncertainty (rad/s) of each pole, from the denominator covariance.

    First order: ``dp = -sum_k da_k p^(n-k) / a'(p)``; ``nan`` without a covariance.
    """
    p = fit.poles
    n = fit.order
    if fit.cov is None:
        return np.full(n, np.nan)
    w0 = fit.w0
    den_n = fit.den / w0 ** np.arange(n + 1)
    pn = p / w0
    d = np.polyval(np.polyder(den_n), pn)
    G = np.array(
        [[-(q ** (n - k)) / dq for k in range(1, n + 1)] for q, dq in zip(pn, d, strict=True)]
    )
    C = fit.cov[:n, :n]
    var = np.einsum("pi,ij,pj->p", G.conj(), C, G).real
    return np.sqrt(np.maximum(var, 0.0)) * w0


def _final_checks(ax, cand, min_fit, dc_gain_range, i, holdout):
    on = "held-out" if holdout > 0 else "estimation"
    if not (cand.fit_held >= min_fit):
        raise ModelError(
            f"axis {ax}: the model explains only {cand.fit_held:.1f} % of the {on} data "
            f"(min_fit = {min_fit:g} %): refused; the record may not be a closed loop driven "
            "by its setpoint, or the setpoint does not excite it enough"
        )
    dc = float(cand.nums[i][-1] / cand.den[-1])
    if dc_gain_range is not None and not (dc_gain_range[0] <= dc <= dc_gain_range[1]):
        raise ModelError(
            f"axis {ax}: DC gain {dc:.3g} outside {list(dc_gain_range)}: not a position closed "
            "loop (pass dc_gain_range=None to accept it)"
        )


def identify_record(record: Any, **kwargs: Any) -> IdentifiedModel:
    """Identify from a :class:`pmol.io.records.FlightRecord` (or anything like it).

    ``u = setpoint - setpoint[0]`` and ``y = pos - pos[0]``; the constant
    offset between them at the start (initial tracking error, noise of the
    first sample) is estimated with the model. Keyword arguments go to
    :func:`identify`; ``source`` defaults to the record's source file or vehicle.
    """
    for attr in ("setpoint", "pos", "dt"):
        if not hasattr(record, attr):
            raise InputError("record", "a FlightRecord (setpoint, pos, dt)", type(record).__name__)
    sp = np.asarray(record.setpoint, dtype=float)
    pos = np.asarray(record.pos, dtype=float)
    if sp.ndim != 2 or sp.shape[0] < 1 or pos.shape != sp.shape:
        raise InputError("record", "setpoint and pos of shape (N, 3)", (sp.shape, pos.shape))
    if sp.shape[0] < MIN_SAMPLES:
        raise InputError("record", f"at least {MIN_SAMPLES} samples", f"{sp.shape[0]} samples")
    meta = getattr(record, "meta", {}) or {}
    kwargs.setdefault("source", str(meta.get("source", getattr(record, "vehicle", ""))))
    return identify(sp - sp[0], pos - pos[0], float(record.dt), **kwargs)
