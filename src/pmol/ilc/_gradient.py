r"""Gradient ILC: the steepest-descent step ``beta Pa' e``, by a backward recursion.

On the ``N - 1`` reachable samples (:mod:`pmol.ilc`) the error is
``e = d - Pa u`` and ``|e|^2 / 2`` has the gradient ``-Pa' e`` in ``u``. The
gradient law is ::

    u_{j+1} = Q (u_j + beta Pa' e_j)

``Pa'`` is never formed. For ``G = (A, B, C, D)``, ``y[k] = D u[k] + sum_{t<k}
C A^(k-1-t) B u[t]``, so ::

    (G' e)[t] = D' e[t] + B' p_t,    p_{N-1} = 0,   p_{t-1} = A' p_t + C' e[t]

which is the system ``(A', C', B', D')`` run on the time-reversed ``e`` and
reversed back (:func:`adjoint`): the same cost as one simulation, linear in ``N``.

The step size. Without ``Q`` and on the model, ``e_{j+1} = (I - beta Pa Pa') e_j``;
the eigenvalues of ``Pa Pa'`` are the squared singular values ``sigma_i^2`` of
``Pa``, so ``|1 - beta sigma_i^2| < 1`` for every nonzero ``sigma_i`` (monotonic
decrease of ``|e|``, and convergence to the error no shift can remove) iff
``0 < beta < 2 / sigma_max(Pa)^2``. The largest singular value of the lifted
(finite-trial) ``Pa`` never exceeds the H-infinity norm of the loop,
``sigma_max(Pa_N) <= ||z P||_inf = ||P||_inf = sup_w sigma_max(P(e^{j w dt}))``,
and tends to it as ``N`` grows (Toeplitz operators), so ::

    beta < 2 / ||P||_inf^2

converges for every trial length. The default step is half of it,
``beta = 1 / ||P||_inf^2``, which leaves a factor 2 of margin for a model
whose gain is low by up to 41 %. A given ``beta`` at or above the bound is refused
(:func:`check_step`). ``||P||_inf`` is the largest singular value over a
frequency grid (2001 linear and 400 log points to Nyquist) refined about the
peak by a bounded scalar search (:func:`hinf_norm`); :func:`lifted_norm` gives
``sigma_max(Pa_N)`` of a trial by power iteration with the recursion, for the
tests' check ``lifted_norm <= hinf_norm``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize

from pmol.errors import InputError, LearningError
from pmol.lti import DiscreteSS, frequency_grid


def adjoint(sys: DiscreteSS, e: ArrayLike) -> NDArray[np.float64]:
    """``G' e`` ``(N, m)`` over the record: the lifted transpose of ``sys``, by recursion.

    Parameters
    ----------
    sys
        ``G = (A, B, C, D)``, ``m`` inputs, ``p`` outputs.
    e
        ``(N, p)``.
    """
    e = np.asarray(e, dtype=float)
    if e.ndim != 2 or e.shape[1] != sys.n_outputs:
        raise InputError("e", f"an array of shape (N, {sys.n_outputs})", e.shape)
    key = "adjoint"
    if key not in sys._cache:  # cached: the transposed system keeps its chunk operators
        sys._cache[key] = DiscreteSS(sys.A.T, sys.C.T, sys.B.T, sys.D.T, sys.dt, f"{sys.name}'")
    # the adjoint's state after e[t] is p_{t-1}: run on reversed e, output D'e[t] + B' p_t
    return sys._cache[key].run(e[::-1])[::-1]


def _sigma_max(sys: DiscreteSS, f: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.linalg.svd(sys.freqresp(f), compute_uv=False)[:, 0]


def hinf_norm(sys: DiscreteSS) -> float:
    """``sup_w sigma_max(G(e^{j w dt}))``: grid to Nyquist, then a local search at the peak."""
    key = "hinf"
    if key in sys._cache:
        return sys._cache[key]
    nyq = 0.5 / sys.dt
    f = np.unique(np.r_[0.0, frequency_grid(sys.dt, linear_points=2001, highest=1.0), nyq])
    s = _sigma_max(sys, f)
    k = int(np.argmax(s))
    best = float(s[k])
    lo, hi = f[max(k - 1, 0)], f[min(k + 1, f.size - 1)]
    if hi > lo:
        res = optimize.minimize_scalar(
            lambda x: -_sigma_max(sys, np.array([x]))[0],
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-10 * nyq},
        )
        best = max(best, float(-res.fun))
    sys._cache[key] = best
    return best


def lifted_norm(sys: DiscreteSS, samples: int, iterations: int = 300) -> float:
    """``sigma_max`` of ``sys`` lifted over ``samples``, by power iteration on ``G' G``.

    Uses only :meth:`DiscreteSS.run` and :func:`adjoint` (linear in ``samples``);
    a lower estimate that increases to the value with the iterations.
    """
    rng = np.random.default_rng(0)
    x = rng.standard_normal((int(samples), sys.n_inputs))
    x /= np.linalg.norm(x)
    lam = 0.0
    for _ in range(iterations):
        y = adjoint(sys, sys.run(x))
        lam = float(np.linalg.norm(y))
        if lam == 0:
            return 0.0
        x = y / lam
    return float(np.sqrt(lam))


def step_bound(sys: DiscreteSS) -> float:
    """``2 / ||G||_inf^2``: every smaller positive step converges on the model (any ``N``)."""
    g = hinf_norm(sys)
    if g <= 0:
        raise LearningError(f"{sys.name}: the model has zero gain, no gradient step exists")
    return 2.0 / g**2


def check_step(where: str, beta: float | None, sys: DiscreteSS, law: str) -> float:
    """The step to use: ``1 / ||G||_inf^2`` for ``None``; a given one below the bound.

    Raises
    ------
    LearningError
        ``beta >= 2 / ||G||_inf^2`` (it diverges on the model for long trials).
    """
    bound = step_bound(sys)
    if beta is None:
        return bound / 2
    beta = float(beta)
    if beta >= bound:
        raise LearningError(
            f"law {law!r}: {where} = {beta:g} diverges on the model: a stable step is below "
            f"2 / ||P||_inf^2 = {bound:.6g} (||P||_inf = {hinf_norm(sys):.6g}); take "
            f"{where} < {bound:.6g} or leave it unset for {bound / 2:.6g}"
        )
    return beta
