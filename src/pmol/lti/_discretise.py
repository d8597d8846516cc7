"""Zero-order-hold discretisation, done one way.

A position setpoint is held between samples, so every continuous model in pmol
is sampled with a zero-order hold: ``expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]``,
``Cd = C``, ``Dd = D``. :func:`zoh` returns the sampled system;
:func:`zoh_matrices` the pair ``(Ad, Bd)`` for callers that build their own
output maps (a companion form whose states are the basis responses), by scipy's
``cont2discrete``. Fits that sample thousands of candidate models use
:func:`expm_small` (scaling and squaring of a Taylor series, pure numpy:
:func:`scipy.linalg.expm` costs about 30 times more on a 3 x 3).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

from pmol.lti._statespace import DiscreteSS
from pmol.validate import sample_period

#: Taylor degree of :func:`expm_small` (after scaling to a norm of at most 1/2: the
#: truncation is below 1e-15 relative).
EXPM_DEGREE = 13


def expm_small(M: ArrayLike) -> NDArray:
    """The matrix exponential of a small square matrix (module doc)."""
    M = np.asarray(M, dtype=float)
    norm = float(np.abs(M).sum(axis=0).max()) if M.size else 0.0
    s = max(0, int(np.ceil(np.log2(norm / 0.5)))) if norm > 0.5 else 0
    X = M / 2.0**s
    eye = np.eye(M.shape[0])
    E = eye + X / EXPM_DEGREE
    for k in range(EXPM_DEGREE - 1, 0, -1):
        E = eye + (X @ E) / k
    for _ in range(s):
        E = E @ E
    return E


def zoh_matrices(A: ArrayLike, B: ArrayLike, dt: float) -> tuple[NDArray, NDArray]:
    """``(Ad, Bd)`` of the zero-order-hold sampling of ``x' = A x + B u`` at ``dt`` (s)."""
    dt = sample_period("dt", dt)
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    n, m = B.shape
    Ad, Bd, _, _, _ = signal.cont2discrete(
        (A, B, np.zeros((1, n)), np.zeros((1, m))), dt, method="zoh"
    )
    return Ad, Bd


def zoh(
    A: ArrayLike, B: ArrayLike, C: ArrayLike, D: ArrayLike, dt: float, name: str = "system"
) -> DiscreteSS:
    """The continuous ``(A, B, C, D)`` sampled with a zero-order hold at ``dt`` (s)."""
    Ad, Bd = zoh_matrices(A, B, dt)
    return DiscreteSS(Ad, Bd, C, D, dt, name)
