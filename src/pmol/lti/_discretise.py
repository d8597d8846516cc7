"""Zero-order-hold discretisation, done one way.

A position setpoint is held between samples, so every continuous model in pmol
is sampled with a zero-order hold: ``expm([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]``,
``Cd = C``, ``Dd = D``. :func:`zoh` returns the sampled system;
:func:`zoh_matrices` the pair ``(Ad, Bd)`` for callers that build their own
output maps (a companion form whose states are the basis responses). The matrix
exponential is :func:`expm_small` (scaling and squaring of a Taylor series, pure numpy:
:func:`scipy.linalg.expm` costs about 30 times more on a 3 x 3, and fits call it
thousands of times) up to :data:`SMALL` states, :func:`scipy.linalg.expm` above.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg

from pmol.lti._statespace import DiscreteSS
from pmol.validate import sample_period

#: Taylor degree of :func:`expm_small` (after scaling to a norm of at most 1/2: the
#: truncation is below 1e-15 relative).
EXPM_DEGREE = 13
#: Up to this many rows, :func:`zoh_matrices` uses :func:`expm_small`.
SMALL = 16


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
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A * dt
    M[:n, n:] = B * dt
    E = expm_small(M) if n + m <= SMALL else linalg.expm(M)
    return E[:n, :n], E[:n, n:]


def zoh(
    A: ArrayLike, B: ArrayLike, C: ArrayLike, D: ArrayLike, dt: float, name: str = "system"
) -> DiscreteSS:
    """The continuous ``(A, B, C, D)`` sampled with a zero-order hold at ``dt`` (s)."""
    Ad, Bd = zoh_matrices(A, B, dt)
    return DiscreteSS(Ad, Bd, C, D, dt, name)
