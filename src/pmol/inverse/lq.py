"""Norm-optimal inversion as LQ tracking with preview (helper of :mod:`pmol.inverse.inversion`).

The problem, for the advanced loop ``zP = (A, B, CA, CB)`` from rest::

    min_u  sum_t |x[t] - (zP u)[t]|^2 + w_s |u[t]|^2 + w_d |u[t] - u[t-1]|^2,   u[-1] = 0

is solved with the state ``z = [xi; u[t-1]]`` (``u[t-1]`` only when ``w_d > 0``) by
the backward Riccati recursion and the backward recursion of the co-state
``v`` (Tomizuka 1975; Bryson and Ho): with ``P_N = 0``, ``v_N = 0``,

    M_uu = R + B'P B,  K = M_uu^-1 (S' + B'P A),  P <- Q + A'P A - (S + A'P B) K
    v_t = (A - B K_t)' v_{t+1} + (C_z - D_z K_t)' x_t
    u_t = -K_t z_t + M_uu^-1 (D_z' x_t + B' v_{t+1})

Over the whole record this is exactly the lifted solution
``(P'P + w_s I + w_d D'D)^-1 P' x``. The Riccati recursion converges within a few
hundred steps; from there on the stationary gains are used and both recursions
run as chunked linear systems, so the cost is linear in ``N``.

With a finite preview ``a`` the law is the receding-horizon one: at ``t`` the
problem from the model state ``z_t`` (driven by the shift already output) over an
infinite horizon with ``x`` held at ``x[t + a]`` beyond the preview. Its solution
is time invariant, ``u_t = -K z_t + sum_{j<a} F_j x[t+j] + (sum_{j>=a} F_j) x[t+a]``
with ``F_0 = M_uu^-1 D_z'`` and ``F_j = M_uu^-1 B' (A_cl')^(j-1) C_cl'``, and the
closed loop ``A_cl = A - B K`` is stable: it never blows up, whatever the preview.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import linalg as sla

from pmol.inverse.split import AntiCausal
from pmol.lti.statespace import DiscreteSS

__all__ = ["PreviewLQ"]

_RICCATI_RTOL = 1e-15
_RICCATI_MAX = 20_000


class PreviewLQ:
    """Gains of the norm-optimal inverse of ``z P`` (see the module doc).

    Parameters
    ----------
    P
        Strictly proper square closed loop.
    w_s, w_d
        Weights on ``|u|^2`` and ``|u[t] - u[t-1]|^2`` (not both zero).
    """

    def __init__(self, P: DiscreteSS, w_s: float, w_d: float) -> None:
        A, B, C = P.A, P.B, P.C
        n, m = P.n_states, P.n_inputs
        self.dt = P.dt
        self.m = m
        self.w_s, self.w_d = float(w_s), float(w_d)
        Ca, Da = C @ A, C @ B
        if w_d > 0:
            Az = np.block([[A, np.zeros((n, m))], [np.zeros((m, n + m))]])
            Bz = np.vstack([B, np.eye(m)])
            Cz = np.hstack([Ca, np.zeros((m, m))])
            Ez = np.hstack([np.zeros((m, n)), np.eye(m)])
        else:
            Az, Bz, Cz, Ez = A, B, Ca, np.zeros((m, n))
        Q = Cz.T @ Cz + w_d * Ez.T @ Ez
        S = Cz.T @ Da - w_d * Ez.T
        R = Da.T @ Da + (w_s + w_d) * np.eye(m)
        self.Az, self.Bz, self.Cz, self.Dz = Az, Bz, Cz, Da
        self.Q, self.S, self.R = Q, S, R
        self._riccati()

    @property
    def nz(self) -> int:
        return self.Az.shape[0]

    def _step(self, Pn: NDArray) -> tuple[NDArray, ...]:
        Az, Bz = self.Az, self.Bz
        BtP = Bz.T @ Pn
        Muu = self.R + BtP @ Bz
        Muz = self.S.T + BtP @ Az
        Gm = np.linalg.inv(Muu)
        Gm = 0.5 * (Gm + Gm.T)
        K = Gm @ Muz
        Pk = self.Q + Az.T @ Pn @ Az - Muz.T @ K
        return 0.5 * (Pk + Pk.T), K, Gm

    def _riccati(self) -> None:
        """Iterate from ``P = 0`` (the last step of a horizon) until stationary."""
        Pn = np.zeros((self.nz, self.nz))
        Ks, Gs = [], []
        converged = False
        for _ in range(_RICCATI_MAX):
            Pk, K, Gm = self._step(Pn)
            Ks.append(K)
            Gs.append(Gm)
            change = np.abs(Pk - Pn).max()
            Pn = Pk
            if change <= _RICCATI_RTOL * max(np.abs(Pk).max(), 1e-300):
                converged = True
                break
        if not converged:  # pragma: no cover - only for loops with poles at the unit circle
            Pn = sla.solve_discrete_are(self.Az, self.Bz, self.Q, self.R, s=self.S)
        Pk, K, Gm = self._step(Pn)
        self.P_inf = Pn
        self.K, self.Gm = K, Gm
        self.Acl = self.Az - self.Bz @ K
        self.Ccl = self.Cz - self.Dz @ K
        # time-varying gains, index k - 1 for k steps to go (k = 1: the last sample)
        self._Ks, self._Gs = Ks, Gs
        self.anti = AntiCausal(
            taps=(Gm @ self.Dz.T)[None],
            Ca=Gm @ self.Bz.T,
            M=self.Acl.T.copy(),
            Ba=self.Ccl.T.copy(),
        )
        self.closed_loop = DiscreteSS(self.Acl, self.Bz, -K, np.eye(self.m), self.dt, "LQ loop")

    @property
    def riccati_steps(self) -> int:
        """Steps of the Riccati recursion until stationary."""
        return len(self._Ks)

    # -- the whole record: exactly the lifted solution ----------------------------------
    def full_horizon(self, x: NDArray) -> NDArray:
        """Minimiser over the whole record of ``x`` ``(N, m)``."""
        N, m = x.shape
        Kc = len(self._Ks)
        ts = max(N - Kc, 0)  # t < ts: stationary gains
        Az, Bz, Dz = self.Az, self.Bz, self.Dz
        nz = self.nz
        # backward: co-state over the time-varying end, then the stationary part
        vnext = np.zeros((N, nz))  # v_{t+1}
        v = np.zeros(nz)
        for t in range(N - 1, ts - 1, -1):
            k = N - t
            K = self._Ks[k - 1]
            vnext[t] = v
            v = (Az - Bz @ K).T @ v + (self.Cz - Dz @ K).T @ x[t]
        if ts:
            back = DiscreteSS(self.Acl.T, self.Ccl.T, np.eye(nz), np.zeros((nz, m)), self.dt)
            # states v_ts, v_{ts-1}, ..., v_1 from the reversed record
            vnext[:ts] = back.run(x[ts - 1 :: -1], x0=v)[::-1]
        u = np.zeros((N, m))
        z = np.zeros(nz)
        if ts:
            f = (x[:ts] @ Dz + vnext[:ts] @ Bz) @ self.Gm.T
            u[:ts], z = self.closed_loop.run(f, return_state=True)
        for t in range(ts, N):
            k = N - t
            K, Gm = self._Ks[k - 1], self._Gs[k - 1]
            u[t] = -K @ z + Gm @ (Dz.T @ x[t] + Bz.T @ vnext[t])
            z = Az @ z + Bz @ u[t]
        return u

    # -- receding window ----------------------------------------------------------------
    def receding(self, x: NDArray, a: int) -> NDArray:
        """Receding-horizon law with ``a`` samples of preview (``x`` held beyond)."""
        N, m = x.shape
        if a >= 0:
            f = self.anti.window(x, a)
        else:
            d = -a
            f = np.zeros((N, m))
            if d < N:
                f[d:] = x[: N - d] @ self.anti.tail_sum(0).T
        return self.closed_loop.run(f)

    def response(self, f_hz: NDArray, a: int | None) -> NDArray:
        """Stationary frequency response ``(nf, m, m)`` (``a = None``: infinite preview)."""
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        z = np.exp(2j * np.pi * f * self.dt)
        if a is not None and a < 0:
            ff = self.anti.tail_sum(0)[None] * (z ** float(a))[:, None, None]  # held x[t + a]
        else:
            ff = self.anti.response(z, a)
        return self.closed_loop.evaluate(z) @ ff
