"""Zero-order-hold tools: continuous transfer functions to sampled responses and back.

Everything here works on one output at a time with a common denominator (a MISO
model): ``y = sum_j b_j(s) / a(s) u_j``, sampled with a zero-order hold on the
inputs, as pmol discretises vehicle models.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import linalg, signal

from pmol.errors import ModelError
from pmol.lti import expm_small


def shift(u: NDArray, samples: int) -> NDArray:
    """Delay the rows of ``u`` by ``samples`` (zeros shifted in)."""
    if samples <= 0:
        return u
    out = np.zeros_like(u)
    out[samples:] = u[:-samples]
    return out


def companion_zoh(den: NDArray, dt: float) -> tuple[NDArray, NDArray]:
    """ZOH discretisation of the controllable companion form of ``1 / den(s)``.

    State ``k`` (0-based) of the realisation is ``s^k / den(s)`` times the input,
    so every strictly proper numerator is a row vector ``C`` on these states.

    Parameters
    ----------
    den
        Monic denominator, highest power first, degree ``n >= 1``.
    dt
        Sample period (s, or normalised time).

    Returns
    -------
    Ad, Bd
        ``(n, n)`` and ``(n, 1)`` discrete matrices.
    """
    den = np.asarray(den, dtype=float)
    n = den.size - 1
    A = np.zeros((n, n))
    A[: n - 1, 1:n] = np.eye(n - 1)
    A[n - 1, :] = -den[1:][::-1]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A * dt
    M[n - 1, n] = dt
    E = expm_small(M)
    return E[:n, :n], E[:n, n:]


def basis_responses(den: NDArray, dt: float, u: NDArray, poles: NDArray | None = None) -> NDArray:
    """Sampled responses of ``s^k / den(s)`` (k = 0..n-1) to each column of ``u``.

    Parameters
    ----------
    den
        Monic continuous denominator of degree ``n`` (highest power first).
    dt
        Sample period.
    u
        ``(N, m)`` inputs, held constant over each sample (ZOH), zero initial state.
    poles
        The roots of ``den`` if known (e.g. for a squared polynomial, whose
        repeated roots ``np.roots`` finds only to about 1e-8).

    Returns
    -------
    ndarray
        ``(N, m * n)``: for input ``j`` the columns ``j*n .. j*n + n - 1`` hold
        ``s^0/den .. s^(n-1)/den`` applied to ``u[:, j]``.

    Notes
    -----
    Every state ``k`` of the ZOH-discretised companion form has the transfer
    function ``num_k(z) / det(zI - Ad)``. ``det(zI - Ad)`` has the roots
    ``exp(p dt)``; the numerators come from the Faddeev-LeVerrier recursion
    ``adj(zI - Ad) = sum_k z^(n-1-k) E_k``, ``E_0 = I``, ``E_k = Ad E_(k-1) + c_k I``
    (no eigenvalues of non-normal matrices). Each input is filtered once by
    ``1 / det`` and the numerators are applied as FIR filters.
    """
    n = len(den) - 1
    Ad, Bd = companion_zoh(den, dt)
    p = np.roots(den) if poles is None else np.asarray(poles)
    dend = np.real(np.poly(np.exp(p * dt)))
    nums = np.zeros((n, n + 1))
    E = np.eye(n)
    nums[:, 1] = Bd[:, 0]
    for k in range(1, n):
        E = Ad @ E + dend[k] * np.eye(n)
        nums[:, k + 1] = (E @ Bd)[:, 0]
    N, m = u.shape
    w = signal.lfilter([1.0], dend, u, axis=0)
    out = np.empty((N, m * n))
    lagged = np.zeros((N, n + 1))
    for j in range(m):
        for q in range(n + 1):
            lagged[q:, q] = w[: N - q, j]
        out[:, j * n : (j + 1) * n] = lagged @ nums.T
    return out


def free_responses(
    den: NDArray, dt: float, n_samples: int, poles: NDArray | None = None
) -> NDArray:
    """Sampled free responses (zero input) of ``1 / den(s)`` from each unit initial state.

    Column ``m`` is the first state (the output of ``1 / den``) of the
    controllable companion form started at ``x(0) = e_m``. The ``n`` columns
    span every free response of any output of a system with these poles
    (the pair (companion ``A``, first state) is observable), so a linear
    combination of them is the effect of an unknown initial state.

    Parameters
    ----------
    den
        Monic continuous denominator of degree ``n`` (highest power first).
    dt
        Sample period (same time unit as ``den``).
    n_samples
        Samples ``N`` (``k = 0 .. N - 1``).
    poles
        The roots of ``den`` when known.

    Returns
    -------
    ndarray
        ``(N, n)``.

    Notes
    -----
    The first ``n`` samples come from powers of the discrete companion matrix;
    the sequence continues with the recursion of the discrete characteristic
    polynomial ``d(z)``: a sequence ``v`` that satisfies it is the impulse
    response of ``c(z) / d(z)`` with ``c = (d * v)[:n]``, i.e. the FIR ``c``
    applied to the impulse response of ``1 / d(z)`` (one recursion for all columns).
    """
    n = len(den) - 1
    Ad, _ = companion_zoh(den, dt)
    p = np.roots(den) if poles is None else np.asarray(poles)
    dend = np.real(np.poly(np.exp(p * dt)))
    first = np.empty((n, n))
    row = np.zeros(n)
    row[0] = 1.0
    for k in range(n):
        first[k] = row
        row = row @ Ad
    impulse = np.zeros(n_samples)
    if n_samples:
        impulse[0] = 1.0
    h = signal.lfilter([1.0], dend, impulse)  # impulse response of 1 / d(z)
    lagged = np.zeros((n_samples, n))
    for q in range(n):
        lagged[q:, q] = h[: n_samples - q]
    C = np.column_stack([np.convolve(dend, first[:, m])[:n] for m in range(n)])
    return lagged @ C


def _fir(w: NDArray, taps: NDArray) -> NDArray:
    """``(N, rows)``: each row of ``taps`` applied to ``w`` as a causal FIR filter."""
    N = w.size
    return np.column_stack([np.convolve(w, t)[:N] for t in taps])


def path_responses(
    den: NDArray, dt: float, u: NDArray, poles: NDArray | None = None
) -> tuple[NDArray, NDArray]:
    """:func:`basis_responses` of one input and :func:`free_responses`, in one pass.

    Parameters
    ----------
    den
        Monic continuous denominator of degree ``n``.
    dt
        Sample period.
    u
        ``(N,)`` input.
    poles
        The roots of ``den`` when known.

    Returns
    -------
    forced, free : ndarray
        ``(N, n)`` each: the responses of ``s^k / den`` to ``u`` from rest, and
        the free responses from each unit initial state.
    """
    n = len(den) - 1
    Ad, Bd = companion_zoh(den, dt)
    p = np.roots(den) if poles is None else np.asarray(poles)
    dend = np.real(np.poly(np.exp(p * dt)))
    nums = np.zeros((n, n + 1))
    E = np.eye(n)
    nums[:, 1] = Bd[:, 0]
    for k in range(1, n):
        E = Ad @ E + dend[k] * np.eye(n)
        nums[:, k + 1] = (E @ Bd)[:, 0]
    first = np.empty((n, n))
    row = np.zeros(n)
    row[0] = 1.0
    for k in range(n):
        first[k] = row
        row = row @ Ad
    C = np.column_stack([np.convolve(dend, first[:, m])[:n] for m in range(n)])
    N = u.shape[0]
    x = np.zeros((N, 2))
    x[:, 0] = u
    if N:
        x[0, 1] = 1.0
    w = signal.lfilter([1.0], dend, x, axis=0)
    forced = _fir(w[:, 0], nums)
    free = _fir(w[:, 1], C.T)
    return forced, free


def simulate_tf(num: NDArray, den: NDArray, dt: float, u: NDArray) -> NDArray:
    """ZOH simulation of the continuous ``num(s)/den(s)`` (strictly proper), zero state.

    ``u`` is ``(N,)``; returns ``(N,)``.
    """
    numd, dend, _ = signal.cont2discrete((np.atleast_1d(num), den), dt, method="zoh")
    return signal.lfilter(np.ravel(numd), dend, u)


def d2c_zoh(Ad: NDArray, Bd: NDArray, dt: float) -> tuple[NDArray, NDArray]:
    """Exact inverse of the ZOH discretisation by the matrix logarithm.

    ``expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]``, so ``[[A, B], [0, 0]] =
    logm([[Ad, Bd], [0, I]]) / dt``.

    Raises
    ------
    ModelError
        If ``Ad`` has an eigenvalue at zero or on the negative real axis: no
        real continuous model has that ZOH discretisation (a pole at or above
        the Nyquist frequency).
    """
    n, m = Bd.shape
    eig = np.linalg.eigvals(Ad)
    bad = (np.abs(eig) < 1e-9) | ((eig.real <= 0) & (np.abs(eig.imag) < 1e-9))
    if np.any(bad):
        raise ModelError(
            f"discrete poles {np.round(eig[bad], 6).tolist()} lie at zero or on the negative "
            "real axis: no continuous model has this zero-order-hold discretisation "
            "(the model needs a pole at or beyond the Nyquist frequency)"
        )
    M = np.zeros((n + m, n + m))
    M[:n, :n] = Ad
    M[:n, n:] = Bd
    M[n:, n:] = np.eye(m)
    L = linalg.logm(M)
    L = np.real_if_close(L, tol=1e6)
    if np.iscomplexobj(L):
        raise ModelError("the matrix logarithm of the ZOH block is not real")
    L = L / dt
    return L[:n, :n], L[:n, n:]


def pade1(tau: float) -> tuple[NDArray, NDArray]:
    """First-order Padé approximant of ``exp(-s tau)``: ``(1 - s tau/2) / (1 + s tau/2)``."""
    return np.array([-tau / 2.0, 1.0]), np.array([tau / 2.0, 1.0])
