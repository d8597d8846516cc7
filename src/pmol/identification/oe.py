"""Output-error fit of a continuous MISO model through its ZOH simulation.

Model of one output (index ``i``) driven by inputs ``j`` in ``inputs``::

    y[k] = sum_j  ZOH{ b_j(s) / a(s) } u_j[k - (delay - 1)]  +  c  + noise

with ``a`` monic of degree ``n``, every ``b_j`` of degree ``n - 1`` (strictly
proper, as a position closed loop is) and a constant ``c`` that absorbs the
offset of the measured start point. The noise is taken as white measurement
noise, so the least-squares simulation error is the maximum-likelihood
criterion; unlike ARX it is not biased by measurement noise.

Numerics
--------
* Time is normalised by ``w0`` (rad/s), so the coefficients are of order 1.
* ``a`` is parametrised as a product of quadratic factors ``s^2 + e^p s + e^q``
  (and one ``s + e^r`` for odd ``n``): every value of the parameters is a
  stable polynomial, and a complex pair may turn into two real poles.
* Variable projection: for a given ``a`` the numerators and ``c`` enter
  linearly and are solved by linear least squares; the nonlinear search
  (``scipy.optimize.least_squares``, trust region) is over the ``n``
  denominator parameters only.
* The covariance of the plain coefficients (``a``, ``b_j``, ``c``) is
  ``sigma^2 (J^T J)^-1`` with the Jacobian of the simulated output at the
  optimum (Gauss-Newton approximation, white residuals assumed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import linalg, optimize

from pmol.identification.zoh import basis_responses, shift

#: Residual evaluations per start in the screening stage of :func:`fit_oe`.
SCREEN_NFEV = 12

__all__ = ["OEFit", "fit_oe", "evaluate_fixed", "factor_params", "butterworth_poles"]


@dataclass
class OEFit:
    """A continuous MISO model of one output, with its coefficient covariance.

    Attributes
    ----------
    den : ndarray
        Monic continuous denominator (s), highest power first, degree ``n``.
    nums : dict[int, ndarray]
        Input index -> continuous numerator (degree ``n - 1``, highest power first).
    offset : float
        Output offset ``c`` (m).
    w0 : float
        Time normalisation (rad/s) of ``cov``.
    cov : ndarray or None
        Covariance of the normalised coefficients ``[a'_1..a'_n, b'_j (ascending
        powers) for each input in order, c]``; ``a'(s') = a(s' w0) / w0^n``.
    sigma : float
        RMS of the residual on the estimation samples (m).
    n_est : int
        Number of estimation samples.
    at_bound : bool
        A denominator parameter ended at its bound (pole at the limit of the
        identifiable range).
    """

    den: NDArray
    nums: dict[int, NDArray]
    offset: float
    w0: float
    cov: NDArray | None
    sigma: float
    n_est: int
    at_bound: bool = False

    @property
    def order(self) -> int:
        return self.den.size - 1

    @property
    def poles(self) -> NDArray:
        return np.roots(self.den)


# ------------------------------------------------------------ parametrisation
#: The search variables are ``log(coefficient) + _SHIFT``: scipy's trust region starts
#: with a radius of ``|x0|``, which would be ~0 for log-coefficients near 0.
_SHIFT = 4.0


def _den_from_params(x: NDArray, n: int) -> NDArray:
    theta = np.asarray(x) - _SHIFT
    den = np.array([1.0])
    for q in range(n // 2):
        den = np.convolve(den, [1.0, np.exp(theta[2 * q]), np.exp(theta[2 * q + 1])])
    if n % 2:
        den = np.convolve(den, [1.0, np.exp(theta[-1])])
    return den


def _den_param_jacobian(x: NDArray, n: int) -> NDArray:
    """``d a'_k / d x_q`` (k = 1..n): ``(n, n)``."""
    theta = np.asarray(x) - _SHIFT
    factors = [
        np.array([1.0, np.exp(theta[2 * q]), np.exp(theta[2 * q + 1])]) for q in range(n // 2)
    ]
    if n % 2:
        factors.append(np.array([1.0, np.exp(theta[-1])]))
    J = np.zeros((n + 1, n))
    col = 0
    for f_idx, f in enumerate(factors):
        rest = np.array([1.0])
        for g_idx, g in enumerate(factors):
            if g_idx != f_idx:
                rest = np.convolve(rest, g)
        for c in range(1, f.size):  # d f / d theta = f[c] at position c
            df = np.zeros(f.size)
            df[c] = f[c]
            J[:, col] = np.convolve(rest, df)
            col += 1
    return J[1:]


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


# ------------------------------------------------------------------ the fit
class _Problem:
    def __init__(self, u, y, dt, n, inputs, delay, n_est, w0):
        self.n = n
        self.inputs = list(inputs)
        self.w0 = w0
        self.dtn = dt * w0
        self.u = shift(np.asarray(u, dtype=float)[:, self.inputs], delay - 1)
        self.y = np.asarray(y, dtype=float)
        self.n_est = n_est

    def regressors(self, den_n: NDArray, rows: int | None = None) -> NDArray:
        rows = self.y.size if rows is None else rows
        phi = basis_responses(den_n, self.dtn, self.u[:rows])
        return np.column_stack([phi, np.ones(rows)])

    def solve(self, den_n: NDArray):
        phi = self.regressors(den_n, self.n_est)
        beta = _linear_ls(phi, self.y[: self.n_est])
        return beta, self.y[: self.n_est] - phi @ beta

    def den_derivative(self, den_n: NDArray, beta: NDArray, rows: int) -> NDArray:
        """``d(Phi beta) / d a'_k`` for k = 1..n: ``(rows, n)``.

        ``d/da_k (s^m / a) = -s^(m+n-k) / a^2``: all of them are responses of
        the basis of ``a^2`` (degree 2n), weighted by the numerator coefficients.
        """
        n, m = self.n, len(self.inputs)
        p = np.roots(den_n)
        d2 = basis_responses(
            np.convolve(den_n, den_n), self.dtn, self.u[:rows], poles=np.concatenate([p, p])
        )
        out = np.zeros((rows, n))
        for j in range(m):
            b = beta[j * n : (j + 1) * n]  # ascending powers of s'
            blk = d2[:, j * 2 * n : (j + 1) * 2 * n]
            for k in range(1, n + 1):
                out[:, k - 1] -= blk[:, n - k : 2 * n - k] @ b
        return out

    def _eval(self, theta: NDArray):
        key = theta.tobytes()
        if getattr(self, "_key", None) != key:
            den_n = _den_from_params(theta, self.n)
            phi = self.regressors(den_n, self.n_est)
            beta = _linear_ls(phi, self.y[: self.n_est])
            self._key, self._cache = key, (den_n, phi, beta, self.y[: self.n_est] - phi @ beta)
        return self._cache

    def residual(self, theta: NDArray) -> NDArray:
        r = self._eval(theta)[3]
        if not np.all(np.isfinite(r)):
            return np.full(self.n_est, 1e3)
        return r

    def jacobian(self, theta: NDArray) -> NDArray:
        """Kaufman's variable-projection Jacobian ``-(I - P_Phi) dPhi/dtheta beta``."""
        den_n, phi, beta, r = self._eval(theta)
        if not np.all(np.isfinite(r)):
            return np.zeros((self.n_est, theta.size))
        D = self.den_derivative(den_n, beta, self.n_est) @ _den_param_jacobian(theta, self.n)
        D = D - phi @ _linear_ls(phi, D)
        return -D


def _linear_ls(phi: NDArray, y: NDArray) -> NDArray:
    """Least squares by column-scaled normal equations (Cholesky), SVD if ill-conditioned."""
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


def fit_oe(
    u: NDArray,
    y: NDArray,
    dt: float,
    n: int,
    inputs: list[int],
    *,
    delay: int = 1,
    n_est: int | None = None,
    starts: list[NDArray],
    w_min: float,
    w_max: float,
    max_nfev: int = 120,
) -> OEFit:
    """Fit the MISO output-error model from several starting pole sets; keep the best.

    Parameters
    ----------
    u
        ``(N, 3)`` input deviations (m).
    y
        ``(N,)`` output deviation (m).
    dt
        Sample period (s).
    n
        Model order (number of poles).
    inputs
        Indices of the columns of ``u`` that drive this output.
    delay
        Samples from an input change to its first effect; 1 is the ZOH of a
        strictly proper model, more adds a dead time of ``delay - 1`` samples.
    n_est
        Samples used for the fit (the first ``n_est``; the rest is held out).
    starts
        Initial continuous pole sets (rad/s), each of ``n`` poles.
    w_min, w_max
        Range of pole magnitudes (rad/s) the search may use.
    """
    n_est = y.size if n_est is None else n_est
    # stage 1: a few iterations from every start; stage 2: converge from the best
    trials = []
    for p0 in starts:
        p0 = np.asarray(p0, dtype=complex)
        if p0.size != n or not np.all(np.isfinite(p0)):
            continue
        w0 = float(np.exp(np.mean(np.log(np.clip(np.abs(p0), w_min, w_max)))))
        prob = _Problem(u, y, dt, n, inputs, delay, n_est, w0)
        lo, hi = _bounds(n, w0, w_min, w_max)
        x0 = np.clip(factor_params(p0 / w0, n), lo + 1e-9, hi - 1e-9)
        sol = _search(prob, x0, lo, hi, SCREEN_NFEV if len(starts) > 1 else max_nfev)
        trials.append((float(sol.fun @ sol.fun), prob, sol, lo, hi))
    if not trials:
        raise ValueError("no valid starting poles")
    cost, prob, sol, lo, hi = min(trials, key=lambda tr: tr[0])
    if len(starts) > 1 and sol.status == 0:  # stopped by the screening budget
        sol = _search(prob, sol.x, lo, hi, max_nfev)
    at_bound = bool(np.any(sol.x <= lo + 1e-3) or np.any(sol.x >= hi - 1e-3))
    return _finish(prob, sol.x, at_bound)


def _search(prob: _Problem, x0: NDArray, lo: NDArray, hi: NDArray, nfev: int):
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


def _finish(prob: _Problem, theta: NDArray, at_bound: bool) -> OEFit:
    n, w0 = prob.n, prob.w0
    den_n = _den_from_params(theta, n)
    beta, r = prob.solve(den_n)
    cov, sigma = _covariance(prob, den_n, beta, r)
    return OEFit(
        den=_den_phys(den_n, w0),
        nums={j: _num_phys(beta[k * n : (k + 1) * n], w0, n) for k, j in enumerate(prob.inputs)},
        offset=float(beta[-1]),
        w0=w0,
        cov=cov,
        sigma=sigma,
        n_est=prob.n_est,
        at_bound=at_bound,
    )


def _den_phys(den_n: NDArray, w0: float) -> NDArray:
    n = den_n.size - 1
    return den_n * w0 ** np.arange(n + 1)


def _num_phys(b_asc: NDArray, w0: float, n: int) -> NDArray:
    """Normalised ascending numerator coefficients -> physical, highest power first."""
    # b'(s') = sum_k b_k s'^k, times w0^n: coefficient of s^k is b_k w0^(n - k)
    k = np.arange(b_asc.size)
    return (b_asc * w0 ** (n - k))[::-1]


def _normalise(den: NDArray, nums: dict[int, NDArray], w0: float):
    n = den.size - 1
    den_n = den / w0 ** np.arange(n + 1)
    betas = []
    for j in nums:
        b = np.zeros(n)
        asc = np.asarray(nums[j], dtype=float)[::-1]
        b[: asc.size] = asc[:n]
        betas.append(b / w0 ** (n - np.arange(n)))
    return den_n, betas


def _covariance(prob: _Problem, den_n: NDArray, beta: NDArray, r: NDArray):
    n, ne = prob.n, prob.n_est
    p = n + beta.size
    dof = max(ne - p, 1)
    sigma = float(np.sqrt(r @ r / ne))
    s2 = float(r @ r / dof)
    phi0 = prob.regressors(den_n, ne)
    J = np.empty((ne, p))
    J[:, :n] = prob.den_derivative(den_n, beta, ne)
    J[:, n:] = phi0
    try:
        cov = s2 * np.linalg.pinv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = None
    return cov, sigma


def evaluate_fixed(
    u: NDArray,
    y: NDArray,
    dt: float,
    den: NDArray,
    nums: dict[int, NDArray],
    *,
    delay: int = 1,
    n_est: int | None = None,
) -> OEFit:
    """Covariance and offset of a given model (from another method) on the same data.

    The offset ``c`` is re-estimated; the coefficients are kept.
    """
    n = den.size - 1
    inputs = list(nums)
    w0 = float(np.exp(np.mean(np.log(np.maximum(np.abs(np.roots(den)), 1e-6)))))
    n_est = y.size if n_est is None else n_est
    prob = _Problem(u, y, dt, n, inputs, delay, n_est, w0)
    den_n, betas = _normalise(den, nums, w0)
    phi = prob.regressors(den_n, n_est)
    pred = phi[:, :-1] @ np.concatenate(betas)
    c = float(np.mean(y[:n_est] - pred))
    beta = np.concatenate(betas + [np.array([c])])
    r = y[:n_est] - phi @ beta
    cov, sigma = _covariance(prob, den_n, beta, r)
    return OEFit(
        den=np.asarray(den, dtype=float),
        nums={j: np.asarray(v, float) for j, v in nums.items()},
        offset=c,
        w0=w0,
        cov=cov,
        sigma=sigma,
        n_est=n_est,
    )
