r"""Norm-optimal ILC update by a backward Riccati recursion (linear in the trial length).

The norm-optimal update of a trial of ``N`` samples is the minimiser ::

    du = argmin  ||e - Pa du||^2 + lam ||du||^2 + mu ||D du||^2
       = (Pa' Pa + lam I + mu D' D)^-1 Pa' e

with ``Pa`` the lifted one-sample-advanced closed loop ``z P`` (lower block
Toeplitz, ``Pa[t, s] = C A^(t-s) B``), ``e`` the advanced error and ``D`` the
lifted first difference ``(D du)[t] = du[t] - du[t-1]`` with ``du[-1] = 0``
(dimensionless: it penalises the sample-to-sample change of the update).

``Pa`` is dense, so the lifted solve costs ``O(N^3)``. The same minimiser is a
finite-horizon LQ tracking problem for the state-space realisation of ``z P``::

    x[t+1] = A x[t] + B du[t],   y[t] = C A x[t] + C B du[t],   x[0] = 0,

(augmented with ``du[t-1]`` when ``mu > 0``), solved exactly by a backward
Riccati recursion for the feedback gains (once per trial length), then per
trial one backward pass for the co-state and one forward pass. Both passes are
one small matrix-vector product per sample. No approximation is made: the
result equals the lifted solve to rounding (the tests compare both, and check
the normal-equation residual at ``N = 60 000``).

Once the Riccati matrix stops changing (to within 4 ulp, relative) the gains of
the remaining earlier samples are the stationary ones and are copied instead of
recomputed.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.lti.statespace import DiscreteSS

__all__ = ["NormOptimalSolver"]


class NormOptimalSolver:
    """Exact norm-optimal update for one advanced loop, weights and trial length.

    Parameters
    ----------
    advanced
        ``z P``: the one-sample-advanced closed loop (``D = C B``), ``m`` inputs,
        ``p`` outputs.
    samples
        Trial length ``N``.
    lam
        Weight of ``||du||^2`` (dimensionless, > 0 unless ``C B`` has full
        column rank).
    mu
        Weight of ``||D du||^2`` (dimensionless, >= 0).
    """

    def __init__(self, advanced: DiscreteSS, samples: int, lam: float, mu: float = 0.0) -> None:
        if samples < 1:
            raise InputError("samples", "a positive number of samples", samples)
        self.samples = int(samples)
        self.lam = float(lam)
        self.mu = float(mu)
        A, B, Cz, Dz = advanced.A, advanced.B, advanced.C, advanced.D
        n, m = B.shape
        self.n_inputs = m
        self.n_outputs = Cz.shape[0]
        if self.mu > 0:
            na = n + m
            Ab = np.zeros((na, na))
            Ab[:n, :n] = A
            Bb = np.vstack([B, np.eye(m)])
            Cx = np.hstack([Cz, np.zeros((Cz.shape[0], m))])
            E = np.hstack([np.zeros((m, n)), np.eye(m)])
        else:
            na = n
            Ab, Bb, Cx = A, B, Cz
            E = np.zeros((m, n))
        Qx = Cx.T @ Cx + self.mu * (E.T @ E)
        S = Cx.T @ Dz - self.mu * E.T
        R = Dz.T @ Dz + (self.lam + self.mu) * np.eye(m)
        self._Ab, self._Bb, self._Cx, self._Dz = Ab, Bb, Cx, Dz
        N = self.samples
        K = np.empty((N, m, na))
        Gi = np.empty((N, m, m))
        P = np.zeros((na, na))
        t_stationary = None
        for t in range(N - 1, -1, -1):
            PB = P @ Bb
            G = R + Bb.T @ PB
            M = S + Ab.T @ PB
            Ginv = np.linalg.inv(0.5 * (G + G.T))
            Kt = Ginv @ M.T
            K[t] = Kt
            Gi[t] = Ginv
            P_new = Qx + Ab.T @ P @ Ab - M @ Kt
            P_new = 0.5 * (P_new + P_new.T)
            scale = np.abs(P_new).max()
            if t < N - 1 and np.abs(P_new - P).max() <= 4 * np.finfo(float).eps * scale:
                t_stationary = t
                P = P_new
                break
            P = P_new
        if t_stationary is not None and t_stationary > 0:
            # the Riccati matrix is stationary: every earlier gain equals this one
            PB = P @ Bb
            G = R + Bb.T @ PB
            Ginv = np.linalg.inv(0.5 * (G + G.T))
            Kt = Ginv @ (S + Ab.T @ PB).T
            K[:t_stationary] = Kt
            Gi[:t_stationary] = Ginv
        self.stationary_from = t_stationary
        self._K = K
        self._Gi = Gi
        # closed loop Ab - Bb K_t, stored transposed for the co-state pass
        Fcl = Ab[None] - np.einsum("ij,tjk->tik", Bb, K)
        self._Fcl = np.ascontiguousarray(Fcl)
        self._FclT = np.ascontiguousarray(np.transpose(Fcl, (0, 2, 1)))

    def solve(self, e: ArrayLike) -> NDArray[np.float64]:
        """The minimiser ``du`` ``(N, m)`` for the advanced error ``e`` ``(N, p)``."""
        e = np.asarray(e, dtype=float)
        N = self.samples
        if e.shape != (N, self.n_outputs):
            raise InputError("e", f"an array of shape ({N}, {self.n_outputs})", e.shape)
        q = e @ self._Cx  # (N, na): Cx' e_t
        r = e @ self._Dz  # (N, m): Dz' e_t
        w = q - np.einsum("tij,ti->tj", self._K, r)  # q_t - K_t' r_t
        na = q.shape[1]
        ts = self.stationary_from or 0  # samples 0 .. ts-1 have the stationary gains
        p = np.zeros((N + 1, na))
        FclT = self._FclT
        for t in range(N - 1, ts - 1, -1):
            p[t] = FclT[t] @ p[t + 1] + w[t]
        if ts:
            # p[t] = F' p[t+1] + w[t] for t < ts: one LTI recursion backwards in time
            back = self._stationary("back")
            p[ts - 1 :: -1][:ts] = back.run(w[ts - 1 :: -1], x0=p[ts])
        k = np.einsum("tij,tj->ti", self._Gi, r + p[1:] @ self._Bb)
        bk = k @ self._Bb.T
        xi = np.zeros((N + 1, na))
        if ts:
            xi[1 : ts + 1] = self._stationary("forward").run(bk[:ts])
        Fcl = self._Fcl
        for t in range(ts, N):
            xi[t + 1] = Fcl[t] @ xi[t] + bk[t]
        return k - np.einsum("tij,tj->ti", self._K, xi[:-1])

    def _stationary(self, which: str) -> DiscreteSS:
        """``x+ = F x + v, y = x+`` with the stationary closed loop (or its transpose)."""
        key = "_ss_" + which
        if not hasattr(self, key):
            F = self._Fcl[0] if which == "forward" else self._FclT[0]
            eye = np.eye(F.shape[0])
            setattr(self, key, DiscreteSS(F, eye, F, eye, 1.0, f"riccati-{which}"))
        return getattr(self, key)
