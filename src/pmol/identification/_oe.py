"""Output-error fit of one output whose every input path has its own dynamics.

Model of one output on each segment ``s`` of the record (``p`` runs over the
paths: the output's own setpoint and any coupling inputs)::

    y_s[k] = sum_p ZOH{ b_p(s) / a_p(s) } u_{p,s}[k]  +  x_s[k]  (+ c_s)  +  noise

* every path has its own monic denominator ``a_p`` of degree ``n_p`` and a
  strictly proper numerator ``b_p`` (degree ``n_p - 1``), so a coupling never
  shares the poles of the direct path;
* ``b_p(0) = g_p a_p(0)`` when the path's DC gain ``g_p`` is fixed (1 for the
  direct path of a loop with integral action, 0 for a coupling into it);
* ``x_s`` is the free response of the model's state at the start of segment
  ``s``: a combination of the modes of every path
  (:func:`~pmol.identification.free_responses`), estimated with the
  model. A record cut from a flight starts mid-motion; fitting a constant
  offset instead biases the poles (a known 3rd-order loop started 0.44 m away
  from its setpoint came back with its lag pole at -22.8 instead of -12 rad/s);
* ``c_s``, a constant per segment with ``offset=True``: a steady disturbance
  (an estimator bias, wind), or the unknown equilibrium of a free DC gain.

The noise is taken as white measurement noise, so the least-squares
simulation error is the maximum-likelihood criterion.

Numerics
--------
* Time is normalised per path by ``w0`` (rad/s), so coefficients are of order 1.
* ``a_p`` is a product of quadratic factors ``s^2 + e^p s + e^q`` (and one
  ``s + e^r`` for odd ``n_p``): every parameter value is a stable polynomial.
* Variable projection: the numerators, initial states and offsets enter
  linearly and are solved by least squares; the nonlinear search
  (``scipy.optimize.least_squares``, trust region) is over the denominator
  parameters only, with Kaufman's Jacobian from finite differences of the
  simulated paths (forward in the search, central for the covariance).
* The covariance of all parameters is ``sigma^2 (J^T J)^-1`` with the
  Jacobian of the simulated output at the optimum (white residuals assumed).

Modules: the parametrisation in :mod:`pmol.identification`
(:func:`~pmol.identification.factor_params` and
:func:`~pmol.identification.butterworth_poles` are re-exported here), the
variable-projection problem in :mod:`pmol.identification`; here the
model's types (:class:`PathSpec`, :class:`SegmentData`, the fitted
:class:`OEFit` with its uncertainties) and the fits (:func:`fit_oe`,
:func:`evaluate_poles`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import linalg, optimize

from pmol.identification._zoh import path_responses

#: Residual evaluations per start in the screening stage of :func:`fit_oe`.
SCREEN_NFEV = 6


@dataclass(frozen=True)
class PathSpec:
    """One input-output path: input column, number of poles, fixed DC gain or ``None``,
    relative degree (poles minus zeros, 1 to ``order``)."""

    inp: int
    order: int
    dc: float | None = None
    rel_degree: int = 1

    @property
    def n_num(self) -> int:
        """Coefficients of the numerator (degree ``order - rel_degree``)."""
        return self.order - self.rel_degree + 1


@dataclass(frozen=True)
class SegmentData:
    """One contiguous piece of a record: inputs ``(N, m)``, output ``(N,)``, estimation rows.

    The first ``n_est`` samples are fitted; the rest are held out (simulated
    from the same initial state, scored separately).
    """

    u: NDArray
    y: NDArray
    n_est: int


@dataclass
class PathResult:
    """A fitted path: continuous ``num(s) / den(s)`` (highest power first)."""

    spec: PathSpec
    den: NDArray
    num: NDArray
    poles: NDArray
    w0: float
    at_bound: bool

    @property
    def dc_gain(self) -> float:
        """Gain at ``s = 0``."""
        return float(self.num[-1] / self.den[-1])


@dataclass
class OEFit:
    """A fitted output: its paths, the per-segment simulation, the parameter covariance.

    Attributes
    ----------
    paths : list of PathResult
    sigma : float
        RMS of the simulation error on the estimation samples (m).
    n_est : int
        Estimation samples (all segments).
    contributions : list of list of ndarray
        ``[path][segment]``: the path's forced response on the whole segment (m).
    transient : list of ndarray
        Per segment: the free response of the initial state (plus the offset) (m).
    offsets : list of float
        Per segment: the constant ``c_s`` (0 without ``offset``).
    cov : ndarray or None
        Covariance of ``[theta (every path), linear parameters]``.
    """

    paths: list[PathResult]
    sigma: float
    n_est: int
    contributions: list[list[NDArray]]
    transient: list[NDArray]
    offsets: list[float]
    cov: NDArray | None
    _theta: NDArray = field(repr=False)
    _th_slices: list[slice] = field(repr=False)
    _num_slices: list[slice] = field(repr=False)
    _beta: NDArray = field(repr=False)

    @property
    def yhat(self) -> list[NDArray]:
        """Per segment: the simulated output (m)."""
        return [
            self.transient[s] + sum(c[s] for c in self.contributions)
            for s in range(len(self.transient))
        ]

    @property
    def at_bound(self) -> bool:
        return any(p.at_bound for p in self.paths)

    def _grad_theta(self, k: int, fun) -> NDArray:
        th = self._theta[self._th_slices[k]]
        cols = []
        for q in range(th.size):
            e = np.zeros(th.size)
            e[q] = FD_STEP
            cols.append((fun(th + e) - fun(th - e)) / (2 * FD_STEP))
        return np.array(cols).T  # (outputs, n_theta)

    def pole_std(self, k: int) -> NDArray:
        """1-sigma uncertainty (rad/s) of each pole of path ``k`` (``nan`` without covariance)."""
        pr = self.paths[k]
        n = pr.spec.order
        if self.cov is None:
            return np.full(n, np.nan)
        ref = poles_from_params(self._theta[self._th_slices[k]], n)

        def poles(th):
            p = poles_from_params(th, n)
            return p[[int(np.argmin(np.abs(p - r))) for r in ref]]

        g = self._grad_theta(k, poles) * pr.w0  # (n, n_theta)
        sl = self._th_slices[k]
        C = self.cov[sl, sl]
        var = np.einsum("pi,ij,pj->p", g.conj(), C, g).real
        sd = np.sqrt(np.maximum(var, 0.0))
        order = [int(np.argmin(np.abs(pr.poles - r * pr.w0))) for r in ref]
        out = np.empty(n)
        out[order] = sd
        return out

    def response_rel_std(self, k: int, f_hz: NDArray) -> NDArray:
        """1-sigma relative uncertainty of path ``k``'s frequency response at ``f_hz``."""
        pr = self.paths[k]
        f = np.asarray(f_hz, dtype=float)
        if self.cov is None:
            return np.full(f.size, np.inf)
        n, dc, w0 = pr.spec.order, pr.spec.dc, pr.w0
        s = 2j * np.pi * f / w0
        nsl = self._num_slices[k]
        b_free = self._beta[nsl]

        def response(th):
            a_n = den_from_params(th, n)
            b = asc_numerator(b_free, a_n, dc, n)
            return np.polyval(b[::-1], s) / np.polyval(a_n, s)

        G = response(self._theta[self._th_slices[k]])
        a = np.polyval(den_from_params(self._theta[self._th_slices[k]], n), s)
        g_th = self._grad_theta(k, response)  # (f, n_theta)
        first = 0 if dc is None else 1
        m = pr.spec.n_num
        g_b = np.column_stack([s**q / a for q in range(first, m)]) if m > first else None
        idx = list(range(self._th_slices[k].start, self._th_slices[k].stop))
        grads = [g_th]
        if g_b is not None:
            idx += list(range(self._theta.size + nsl.start, self._theta.size + nsl.stop))
            grads.append(g_b)
        g = np.column_stack(grads)
        C = self.cov[np.ix_(idx, idx)]
        var = np.einsum("fi,ij,fj->f", g.conj(), C, g).real
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.sqrt(np.maximum(var, 0.0)) / np.abs(G)


def fit_oe(
    segs: list[SegmentData],
    dt: float,
    paths: list[PathSpec],
    *,
    starts: list[list[NDArray]],
    w_min: float,
    w_max: float,
    offset: bool = False,
    max_nfev: int = 120,
) -> OEFit:
    """Fit the paths from several starting pole sets; keep the best.

    Parameters
    ----------
    segs
        The segments (inputs already delayed by the dead time, if any).
    dt
        Sample period (s).
    paths
        The paths of this output (the direct one first, by convention).
    starts
        Starting points: each a list with one array of continuous poles
        (rad/s) per path.
    w_min, w_max
        Range of pole magnitudes (rad/s) the search may use.
    offset
        Fit a constant per segment.
    max_nfev
        Residual evaluations of the final search.
    """
    trials = []
    for start in starts:
        if len(start) != len(paths):
            continue
        start = [np.asarray(p0, dtype=complex) for p0 in start]
        if any(
            p0.size != ps.order or not np.all(np.isfinite(p0))
            for p0, ps in zip(start, paths, strict=True)
        ):
            continue
        w0s = [norm_radius(p0, w_min, w_max) for p0 in start]
        prob = OEProblem(segs, dt, paths, w0s, offset)
        lo, hi = all_bounds(paths, w0s, w_min, w_max)
        x0 = np.concatenate(
            [factor_params(p0 / w, ps.order) for p0, w, ps in zip(start, w0s, paths, strict=True)]
        )
        x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
        sol = _search(prob, x0, lo, hi, SCREEN_NFEV if len(starts) > 1 else max_nfev)
        trials.append((float(sol.fun @ sol.fun), prob, sol, lo, hi))
    if not trials:
        raise ValueError("no valid starting poles")
    _, prob, sol, lo, hi = min(trials, key=lambda tr: tr[0])
    if len(starts) > 1 and sol.status == 0:  # stopped by the screening budget
        sol = _search(prob, sol.x, lo, hi, max_nfev)
    near = (sol.x <= lo + 1e-3) | (sol.x >= hi - 1e-3)
    return _finish(prob, sol.x, [bool(np.any(near[sl])) for sl in prob.th_slices])


def evaluate_poles(
    segs: list[SegmentData],
    dt: float,
    paths: list[PathSpec],
    poles: list[NDArray],
    *,
    w_min: float,
    w_max: float,
    offset: bool = False,
) -> OEFit:
    """The model with the given (stable) poles: numerators and initial states by least squares.

    Used for the poles found by another method (ARX, subspace); a pole
    outside ``[w_min, w_max]`` in magnitude is flagged ``at_bound``.
    """
    w0s = [norm_radius(p, w_min, w_max) for p in poles]
    prob = OEProblem(segs, dt, paths, w0s, offset)
    x = np.concatenate(
        [
            factor_params(np.asarray(p) / w, ps.order)
            for p, w, ps in zip(poles, w0s, paths, strict=True)
        ]
    )
    out = [
        bool(np.any((np.abs(p) < w_min * (1 - 1e-9)) | (np.abs(p) > w_max * (1 + 1e-9))))
        for p in poles
    ]
    return _finish(prob, x, out)


def _search(prob: OEProblem, x0: NDArray, lo: NDArray, hi: NDArray, nfev: int):
    return optimize.least_squares(
        prob.residual,
        x0,
        jac=prob.jacobian,
        bounds=(lo, hi),
        method="trf",
        x_scale=1.0,
        max_nfev=nfev,
        xtol=1e-8,
        ftol=1e-10,
        gtol=1e-10,
    )


def _finish(prob: OEProblem, theta: NDArray, at_bound: list[bool]) -> OEFit:
    Phi, f, beta, r = prob._eval(theta)
    ne = prob.n_est
    p = prob.n_theta + prob.n_lin
    sigma = float(np.sqrt(r @ r / ne))
    s2 = float(r @ r / max(ne - p, 1))
    J = np.empty((ne, p))
    J[:, : prob.n_theta] = prob.raw_jacobian(theta, beta)
    J[:, prob.n_theta :] = Phi[prob.est]
    try:
        cov = s2 * np.linalg.pinv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = None
    results, contributions = [], []
    for k, ps in enumerate(prob.paths):
        th = theta[prob.th_slices[k]]
        w0 = prob.w0[k]
        den_n = den_from_params(th, ps.order)
        b_asc = asc_numerator(beta[prob.num_slices[k]], den_n, ps.dc, ps.order)
        results.append(
            PathResult(
                spec=ps,
                den=den_n * w0 ** np.arange(ps.order + 1),
                num=physical_numerator(b_asc, w0, ps.order),
                poles=poles_from_params(th, ps.order) * w0,
                w0=w0,
                at_bound=at_bound[k],
            )
        )
        cols, fixed, _free = prob.path_blocks(k, th)
        forced = cols @ beta[prob.num_slices[k]] + fixed
        contributions.append(
            [forced[prob.starts[s] : prob.starts[s + 1]] for s in range(len(prob.segs))]
        )
    yhat_all = Phi @ beta + f
    transient, offsets = [], []
    for s in range(len(prob.segs)):
        r_s = slice(prob.starts[s], prob.starts[s + 1])
        forced_s = sum(c[s] for c in contributions)
        transient.append(yhat_all[r_s] - forced_s)
        c = float(beta[prob.n_num + s * prob.per_seg + prob.n_modes]) if prob.offset else 0.0
        offsets.append(c)
    fit = OEFit(
        paths=results,
        sigma=sigma,
        n_est=ne,
        contributions=contributions,
        transient=transient,
        offsets=offsets,
        cov=cov,
        _theta=np.asarray(theta, dtype=float).copy(),
        _th_slices=prob.th_slices,
        _num_slices=prob.num_slices,
        _beta=beta,
    )
    return fit


# -- from oe_params -----------------------------------------------------------------------
#: Step of the central differences on the (log) denominator parameters.
FD_STEP = 1e-6


#: The search variables are ``log(coefficient) + _SHIFT``: scipy's trust region starts
#: with a radius of ``|x0|``, which would be ~0 for log-coefficients near 0.
_SHIFT = 4.0


def _factors(x: NDArray, n: int) -> list[NDArray]:
    theta = np.asarray(x) - _SHIFT
    out = [np.array([1.0, np.exp(theta[2 * q]), np.exp(theta[2 * q + 1])]) for q in range(n // 2)]
    if n % 2:
        out.append(np.array([1.0, np.exp(theta[-1])]))
    return out


def den_from_params(x: NDArray, n: int) -> NDArray:
    """The monic normalised denominator (highest power first) of parameters ``x``."""
    den = np.array([1.0])
    for f in _factors(x, n):
        den = np.convolve(den, f)
    return den


def poles_from_params(x: NDArray, n: int) -> NDArray:
    """Roots factor by factor (exact for repeated roots, unlike ``np.roots`` of the product)."""
    out = []
    for f in _factors(x, n):
        if f.size == 2:
            out.append(complex(-f[1]))
        else:
            disc = f[1] ** 2 - 4 * f[2]
            r = np.sqrt(complex(disc))
            out += [(-f[1] + r) / 2, (-f[1] - r) / 2]
    return np.array(out, dtype=complex)


def factor_params(poles: NDArray, n: int) -> NDArray:
    """Parameters of the stable factorisation closest to ``poles`` (normalised units).

    Unstable poles are reflected into the left half plane, complex pairs go
    into quadratic factors, real poles are paired slowest first (the fastest
    real pole is the linear factor for odd ``n``).
    """
    p = np.asarray(poles, dtype=complex)
    p = -np.abs(p.real) + 1j * p.imag
    p = np.where(np.abs(p.real) < 1e-6, -1e-6 + 1j * p.imag, p)
    cplx = p[p.imag > 1e-9]
    real = np.sort(np.abs(p[np.abs(p.imag) <= 1e-9].real))
    theta: list[float] = []
    quads = [(-2 * c.real, abs(c) ** 2) for c in cplx]
    linear = None
    if n % 2:
        if real.size:
            linear, real = real[-1], real[:-1]
        else:  # cannot happen for a real polynomial; be safe
            c1, c0 = quads.pop()
            linear = np.sqrt(c0)
    for k in range(0, real.size - 1, 2):
        quads.append((real[k] + real[k + 1], real[k] * real[k + 1]))
    if real.size % 2:
        quads.append((2 * real[-1], real[-1] ** 2))
    quads = quads[: n // 2]
    while len(quads) < n // 2:
        quads.append((np.sqrt(2.0), 1.0))
    for c1, c0 in quads:
        theta += [np.log(max(c1, 1e-12)), np.log(max(c0, 1e-12))]
    if n % 2:
        theta.append(np.log(max(linear, 1e-12)))
    return np.array(theta) + _SHIFT


def butterworth_poles(n: int, w: float) -> NDArray:
    """The ``n`` Butterworth poles of radius ``w``."""
    k = np.arange(n)
    return w * np.exp(1j * (np.pi / 2 + (2 * k + 1) * np.pi / (2 * n)))


def asc_numerator(b_free: NDArray, den_n: NDArray, dc: float | None, n: int) -> NDArray:
    """Normalised numerator, ascending powers (``n_num`` coefficients), with the DC constraint."""
    if dc is None:
        return np.asarray(b_free, dtype=float)
    return np.concatenate([[dc * den_n[-1]], b_free])


def _bounds(n: int, w0: float, w_min: float, w_max: float):
    lo_w, hi_w = w_min / w0, w_max / w0
    lo, hi = [], []
    for _ in range(n // 2):
        lo += [np.log(2 * 0.005 * lo_w), np.log(lo_w**2)]
        hi += [np.log(2 * hi_w), np.log(hi_w**2)]
    if n % 2:
        lo.append(np.log(lo_w))
        hi.append(np.log(hi_w))
    return np.array(lo) + _SHIFT, np.array(hi) + _SHIFT


def norm_radius(poles: NDArray, w_min: float, w_max: float) -> float:
    """A path's time normalisation ``w0`` (rad/s): the geometric mean of its pole
    magnitudes, each clipped to ``[w_min, w_max]``."""
    p = np.clip(np.abs(np.asarray(poles, dtype=complex)), w_min, w_max)
    return float(np.exp(np.mean(np.log(p))))


def all_bounds(paths, w0s, w_min, w_max):
    """Lower and upper bounds of every path's parameters for pole magnitudes in
    ``[w_min, w_max]`` (rad/s)."""
    b = [_bounds(p.order, w, w_min, w_max) for p, w in zip(paths, w0s, strict=True)]
    return np.concatenate([x[0] for x in b]), np.concatenate([x[1] for x in b])


def physical_numerator(b_asc: NDArray, w0: float, n: int) -> NDArray:
    """Normalised ascending numerator coefficients -> physical, highest power first."""
    # b'(s') = sum_k b_k s'^k, times w0^n: coefficient of s^k is b_k w0^(n - k)
    k = np.arange(b_asc.size)
    return (b_asc * w0 ** (n - k))[::-1]


# -- from oe_problem ----------------------------------------------------------------------
class OEProblem:
    """Stacked segments, the linear-parameter layout and the cached path simulations."""

    def __init__(self, segs, dt, paths, w0s, offset):
        self.segs = segs
        self.paths = list(paths)
        self.w0 = [float(w) for w in w0s]
        self.dtn = [dt * w for w in self.w0]
        self.offset = bool(offset)
        sizes = [s.y.size for s in segs]
        self.starts = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self.R = int(self.starts[-1])
        self.y = np.concatenate([s.y for s in segs])
        est = np.zeros(self.R, dtype=bool)
        for k, s in enumerate(segs):
            est[self.starts[k] : self.starts[k] + s.n_est] = True
        self.est = est
        self.n_est = int(est.sum())
        self.th_slices, k = [], 0
        for p in self.paths:
            self.th_slices.append(slice(k, k + p.order))
            k += p.order
        self.n_theta = k
        self.num_slices, k = [], 0
        for p in self.paths:
            m = p.n_num - (p.dc is not None)
            self.num_slices.append(slice(k, k + m))
            k += m
        self.n_num = k
        self.n_modes = sum(p.order for p in self.paths)
        self.per_seg = self.n_modes + int(self.offset)
        self.n_lin = self.n_num + len(segs) * self.per_seg
        self._cache: dict = {}
        self._key = None

    def path_blocks(self, k: int, th: NDArray):
        """Forced columns (R, m), fixed part (R,), free columns (R, n) of path ``k``."""
        key = (k, th.tobytes())
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        p = self.paths[k]
        n = p.order
        den_n = den_from_params(th, n)
        poles = poles_from_params(th, n)
        forced = np.empty((self.R, n))
        free = np.empty((self.R, n))
        for s, seg in enumerate(self.segs):
            r = slice(self.starts[s], self.starts[s + 1])
            forced[r], free[r] = path_responses(den_n, self.dtn[k], seg.u[:, p.inp], poles=poles)
        if p.dc is None:
            fixed = np.zeros(self.R)
            cols = forced[:, : p.n_num]
        else:
            fixed = p.dc * den_n[-1] * forced[:, 0]
            cols = forced[:, 1 : p.n_num]
        out = (cols, fixed, free)
        if len(self._cache) > 64:
            self._cache.clear()
        self._cache[key] = out
        return out

    def assemble(self, theta: NDArray):
        Phi = np.zeros((self.R, self.n_lin))
        f = np.zeros(self.R)
        mode0 = 0
        for k in range(len(self.paths)):
            cols, fixed, free = self.path_blocks(k, theta[self.th_slices[k]])
            Phi[:, self.num_slices[k]] = cols
            f += fixed
            n = self.paths[k].order
            for s in range(len(self.segs)):
                r = slice(self.starts[s], self.starts[s + 1])
                c0 = self.n_num + s * self.per_seg + mode0
                Phi[r, c0 : c0 + n] = free[r]
            mode0 += n
        if self.offset:
            for s in range(len(self.segs)):
                r = slice(self.starts[s], self.starts[s + 1])
                Phi[r, self.n_num + s * self.per_seg + self.n_modes] = 1.0
        return Phi, f

    def _eval(self, theta: NDArray):
        key = theta.tobytes()
        if self._key != key:
            Phi, f = self.assemble(theta)
            PhiE = Phi[self.est]
            beta = linear_ls(PhiE, self.y[self.est] - f[self.est])
            r = self.y[self.est] - f[self.est] - PhiE @ beta
            self._key, self._state = key, (Phi, f, beta, r)
        return self._state

    def contribution(self, k: int, th: NDArray, beta: NDArray) -> NDArray:
        """Path ``k``'s part of ``Phi beta + f`` (all rows), including its free response."""
        cols, fixed, free = self.path_blocks(k, th)
        out = cols @ beta[self.num_slices[k]] + fixed
        mode0 = sum(p.order for p in self.paths[:k])
        n = self.paths[k].order
        for s in range(len(self.segs)):
            r = slice(self.starts[s], self.starts[s + 1])
            c0 = self.n_num + s * self.per_seg + mode0
            out[r] += free[r] @ beta[c0 : c0 + n]
        return out

    def raw_jacobian(self, theta: NDArray, beta: NDArray, central: bool = True) -> NDArray:
        """``d(Phi beta + f) / d theta`` at fixed ``beta`` (estimation rows).

        Central differences, or forward ones (half the simulations) for the search.
        """
        D = np.empty((self.n_est, self.n_theta))
        for k in range(len(self.paths)):
            sl = self.th_slices[k]
            th = theta[sl]
            base = None if central else self.contribution(k, th, beta)[self.est]
            for q in range(th.size):
                e = np.zeros(th.size)
                e[q] = FD_STEP
                hi = self.contribution(k, th + e, beta)[self.est]
                if central:
                    lo = self.contribution(k, th - e, beta)[self.est]
                    D[:, sl.start + q] = (hi - lo) / (2 * FD_STEP)
                else:
                    D[:, sl.start + q] = (hi - base) / FD_STEP
        return D

    def residual(self, theta: NDArray) -> NDArray:
        r = self._eval(theta)[3]
        if not np.all(np.isfinite(r)):
            return np.full(self.n_est, 1e3)
        return r

    def jacobian(self, theta: NDArray) -> NDArray:
        """Kaufman's variable-projection Jacobian ``-(I - P_Phi) dPhi/dtheta beta``."""
        Phi, _, beta, r = self._eval(theta)
        if not np.all(np.isfinite(r)):
            return np.zeros((self.n_est, theta.size))
        D = self.raw_jacobian(theta, beta, central=False)
        PhiE = Phi[self.est]
        D = D - PhiE @ linear_ls(PhiE, D)
        return -D


def linear_ls(phi: NDArray, y: NDArray) -> NDArray:
    """Least squares by column-scaled normal equations (Cholesky), SVD if ill-conditioned."""
    if phi.shape[1] == 0:
        return np.zeros((0,) + y.shape[1:])
    scale = np.sqrt(np.einsum("ij,ij->j", phi, phi))
    scale[scale == 0] = 1.0
    ps = phi / scale
    G = ps.T @ ps
    try:
        c, low = linalg.cho_factor(G)
        if np.linalg.cond(G) < 1e10:
            beta = linalg.cho_solve((c, low), ps.T @ y)
            return beta / (scale if beta.ndim == 1 else scale[:, None])
    except linalg.LinAlgError:
        pass
    beta, *_ = np.linalg.lstsq(ps, y, rcond=None)
    return beta / (scale if beta.ndim == 1 else scale[:, None])
