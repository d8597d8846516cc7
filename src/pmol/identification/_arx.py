"""Least-squares ARX fit of one output and its exact ZOH inverse to continuous time.

Model (``q^-1`` the one-sample delay, ``d`` the delay in samples)::

    A(q) y[k] = sum_j B_j(q) u_j[k - d] + c + e[k]
    A = 1 + a_1 q^-1 + ... + a_n q^-n,   B_j = b_j0 + ... + b_j(n-1) q^-(n-1)

The equation error is linear in the coefficients, so one least-squares solve
gives them. With measurement noise on ``y`` the estimate is biased (the
regressors contain the noise), the more so the faster the sampling; pmol uses
it to start the output-error fit and as the plain ``method="arx"``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from pmol.errors import ModelError
from pmol.identification._zoh import d2c_zoh, shift


def fit_arx(
    u: NDArray, y: NDArray, n: int, inputs: list[int], *, delay: int = 1, n_est: int | None = None
) -> tuple[NDArray, dict[int, NDArray], float]:
    """Least-squares ARX coefficients.

    Returns
    -------
    a : ndarray
        ``[1, a_1, ..., a_n]``.
    b : dict
        Input index -> ``[b_0, ..., b_(n-1)]`` (coefficients of ``q^-d .. q^-(d+n-1)``).
    c : float
        Equation-error constant.
    """
    n_est = y.size if n_est is None else n_est
    ue = shift(np.asarray(u, dtype=float)[:n_est][:, inputs], delay)
    ye = np.asarray(y, dtype=float)[:n_est]
    cols = [shift(ye[:, None], k)[:, 0] for k in range(1, n + 1)]
    for jj in range(len(inputs)):
        cols += [shift(ue[:, jj : jj + 1], k)[:, 0] for k in range(n)]
    cols.append(np.ones(n_est))
    phi = np.column_stack(cols)
    start = n + delay
    theta, *_ = np.linalg.lstsq(phi[start:], ye[start:], rcond=None)
    a = np.concatenate([[1.0], -theta[:n]])
    b = {j: theta[n + k * n : n + (k + 1) * n] for k, j in enumerate(inputs)}
    return a, b, float(theta[-1])


def discrete_to_continuous(
    Ad: NDArray, Bd: NDArray, Cd: NDArray, dt: float, inputs: list[int]
) -> tuple[NDArray, dict[int, NDArray]]:
    """A discrete single-output state-space model (D = 0) -> continuous (den, nums).

    The continuous model is the exact ZOH inverse (matrix logarithm).
    """
    Ac, Bc = d2c_zoh(Ad, Bd, dt)
    n = Ac.shape[0]
    den = np.real(np.poly(Ac))
    nums = {}
    for k, j in enumerate(inputs):
        num, _ = signal.ss2tf(Ac, Bc[:, k : k + 1], Cd, np.zeros((1, 1)))
        num = np.ravel(num)[-n:]
        nums[j] = num
    return den, nums


def arx_continuous(
    a: NDArray, b: dict[int, NDArray], dt: float
) -> tuple[NDArray, dict[int, NDArray]]:
    """Continuous model whose ZOH discretisation is the ARX model (delay 1).

    Raises
    ------
    ModelError
        If a discrete pole is at zero or on the negative real axis (no
        continuous equivalent).
    """
    n = a.size - 1
    inputs = list(b)
    # observable canonical form of sum_j (b_j0 z^(n-1) + ... + b_j(n-1)) / (z^n + a_1 z^(n-1) ...)
    Ad = np.zeros((n, n))
    Ad[:, 0] = -a[1:]
    Ad[: n - 1, 1:] = np.eye(n - 1)
    Bd = np.column_stack([np.asarray(b[j], dtype=float) for j in inputs])
    Cd = np.zeros((1, n))
    Cd[0, 0] = 1.0
    if not np.all(np.isfinite(Ad)) or not np.all(np.isfinite(Bd)):
        raise ModelError("the ARX fit has non-finite coefficients")
    return discrete_to_continuous(Ad, Bd, Cd, dt, inputs)
