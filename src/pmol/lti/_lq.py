r"""LQ tracking with preview: the one Riccati solver (norm-optimal inversion and ILC).

For a biproper system ``y = G u`` from rest, ``G = (A, B, C, D)`` (in pmol the
advanced closed loop ``z P = (A, B, C A, C B)``), the problem over a record of
``N`` samples is ::

    min_u  sum_t |x_t - y_t|^2_Wy + |u_t|^2_Wu + |u_t - u_{t-1}|^2_Wd + |u_t - p_t|^2_Wc

with ``u_{-1} = 0``, ``|v|^2_W = v' W v`` and symmetric weights ``Wy`` (output,
``p x p``), ``Wu`` (input), ``Wd`` (its sample-to-sample change) and ``Wc`` (the
change from a given previous input ``p``, e.g. the last trial's in ILC), each a
number, one number per channel or a matrix. The norm-optimal inverse is
``Wu = w_s``, ``Wd = w_d``; norm-optimal ILC (the update ``du`` of a trial) is
``Wu = lam``, ``Wd = mu``; an ILC law on the input itself, ``|e|^2 + w |u|^2 +
rho |u - u_j|^2``, is ``Wu = w``, ``Wc = rho``, ``p = u_j``.

It is solved with the state ``z = [xi; u_{t-1}]`` (``u_{t-1}`` only when
``Wd != 0``) by the backward Riccati recursion and the backward recursion of the
co-state ``v`` (Tomizuka 1975; Bryson and Ho): with ``P_N = 0``, ``v_N = 0``, the
stage cost ``z'Qz/2 + z'S u + u'R u/2 - q_t'z - r_t'u``, ::

    M = R + B'P B,  K = M^-1 (S' + B'P A),  P <- Q + A'P A - (S + A'P B) K
    v_t = (A - B K_t)' v_{t+1} + q_t - K_t' r_t
    u_t = -K_t z_t + M_t^-1 (r_t + B' v_{t+1})

with ``q_t = C_z' Wy x_t``, ``r_t = D' Wy x_t + Wc p_t``. Over the whole record
(:meth:`LQTracking.solve`) this is exactly the lifted solution, e.g.
``(G'G + w_s I + w_d D'D)^-1 G' x``. The gains depend on the number of steps to go
only: the recursion is run once, from the end, until the Riccati matrix is
stationary (a few hundred steps), so any record length costs the same design and
a solve linear in ``N`` (the stationary part runs as chunked linear systems).

With a finite preview ``a`` (:meth:`LQTracking.receding`, :meth:`LQTracking.stepper`)
the law is the receding-horizon one: at ``t`` the infinite-horizon problem from the
model state ``z_t`` (driven by the inputs already output) with ``x`` held at
``x[t + a]`` beyond the preview. Its solution is time invariant,
``u_t = -K z_t + sum_{j<a} F_j x[t+j] + (sum_{j>=a} F_j) x[t+a]``, with
``F_0 = M^-1 D' Wy`` and ``F_j = M^-1 B' (A_cl')^(j-1) C_cl' Wy``, and the closed
loop ``A_cl = A - B K`` is stable: it never blows up, whatever the preview. One
sample costs ``O(a)`` products, whatever the record length.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg as sla

from pmol.errors import InputError
from pmol.lti._anticausal import AntiCausal, AnticausalStepper
from pmol.lti._statespace import DiscreteSS
from pmol.lti._stream import HeldStage, WholeRecord

_RICCATI_RTOL = 1e-15
_RICCATI_MAX = 20_000
_STALL = 32  # steps without a smaller change ...
_FLOOR = 1e-12  # ... below this relative change: stationary to rounding


def weight_matrix(where: str, w: ArrayLike, size: int) -> NDArray[np.float64]:
    """A symmetric weight ``(size, size)`` from a number, ``size`` numbers or a matrix (>= 0)."""
    try:
        arr = np.asarray(w, dtype=float)
    except (TypeError, ValueError):
        raise InputError(
            where, f"a number, {size} numbers or a {size} x {size} matrix", w
        ) from None
    if arr.ndim == 0:
        arr = float(arr) * np.eye(size)
    elif arr.shape == (size,):
        arr = np.diag(arr)
    elif arr.shape != (size, size):
        raise InputError(where, f"a number, {size} numbers or a {size} x {size} matrix", arr.shape)
    if not np.all(np.isfinite(arr)) or not np.allclose(arr, arr.T, rtol=1e-12, atol=0):
        raise InputError(where, "a finite symmetric weight", arr.tolist())
    arr = 0.5 * (arr + arr.T)
    if np.linalg.eigvalsh(arr).min() < -1e-12 * max(1.0, np.abs(arr).max()):
        raise InputError(where, "weights >= 0 (a positive semi-definite matrix)", arr.tolist())
    return arr


class LQTracking:
    """The LQ tracking problem of one system and weights (see the module doc).

    Parameters
    ----------
    G
        Biproper system ``y = G u`` (``m`` inputs, ``p`` outputs), from rest.
    input_weight, rate_weight, change_weight
        ``Wu``, ``Wd``, ``Wc``: a number, ``m`` numbers (per channel) or ``m x m``.
    output_weight
        ``Wy``: a number, ``p`` numbers or ``p x p`` (default 1).

    Raises
    ------
    InputError
        A weight that is not symmetric positive semi-definite, or weights that leave
        ``R = D' Wy D + Wu + Wd + Wc`` singular (the input is not determined).
    """

    def __init__(
        self,
        G: DiscreteSS,
        *,
        input_weight: ArrayLike = 0.0,
        rate_weight: ArrayLike = 0.0,
        change_weight: ArrayLike = 0.0,
        output_weight: ArrayLike = 1.0,
    ) -> None:
        A, B, C, D = G.A, G.B, G.C, G.D
        n, m = B.shape
        p = C.shape[0]
        self.system = G
        self.dt = G.dt
        self.m, self.p = m, p
        Wy = weight_matrix("output_weight", output_weight, p)
        Wu = weight_matrix("input_weight", input_weight, m)
        Wd = weight_matrix("rate_weight", rate_weight, m)
        Wc = weight_matrix("change_weight", change_weight, m)
        self.Wy, self.Wu, self.Wd, self.Wc = Wy, Wu, Wd, Wc
        self.rate = bool(np.any(Wd != 0))
        if self.rate:
            Az = np.block([[A, np.zeros((n, m))], [np.zeros((m, n + m))]])
            Bz = np.vstack([B, np.eye(m)])
            Cz = np.hstack([C, np.zeros((p, m))])
            Ez = np.hstack([np.zeros((m, n)), np.eye(m)])
        else:
            Az, Bz, Cz, Ez = A, B, C, np.zeros((m, n))
        R = D.T @ Wy @ D + Wu + Wd + Wc
        if np.linalg.eigvalsh(0.5 * (R + R.T)).min() <= 1e-14 * max(1.0, np.abs(R).max()):
            raise InputError(
                "input_weight",
                "weights that determine the input (D' Wy D + Wu + Wd + Wc positive definite)",
                np.round(np.diag(R), 15).tolist(),
            )
        self.Az, self.Bz, self.Cz, self.Dz = Az, Bz, Cz, D
        self.Q = Cz.T @ Wy @ Cz + Ez.T @ Wd @ Ez
        self.S = Cz.T @ Wy @ D - Ez.T @ Wd
        self.R = R
        self.Lq = Cz.T @ Wy  # q_t = Lq x_t
        self.Lr = D.T @ Wy  # r_t = Lr x_t + Wc p_t
        self._riccati()

    @property
    def nz(self) -> int:
        """States of the recursion (the system's, and ``m`` more with a rate weight)."""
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
        """Iterate from ``P = 0`` (the last step of a horizon) until stationary.

        Stationary: the relative change of ``P`` below 1e-15, or below 1e-12 and no
        longer decreasing for 32 steps (the rounding floor of an ill-conditioned ``P``).
        """
        Pn = np.zeros((self.nz, self.nz))
        Ks, Gs = [], []
        converged = False
        best, since = np.inf, 0
        for _ in range(_RICCATI_MAX):
            Pk, K, Gm = self._step(Pn)
            Ks.append(K)
            Gs.append(Gm)
            scale = max(np.abs(Pk).max(), 1e-300)
            change = np.abs(Pk - Pn).max() / scale
            Pn = Pk
            if change <= _RICCATI_RTOL:
                converged = True
                break
            # at the rounding floor the change wanders around 1e-14 instead of reaching 1e-15
            best, since = (change, 0) if change < best else (best, since + 1)
            if since >= _STALL and best <= _FLOOR:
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
        self._Ks, self._Gs = np.array(Ks), np.array(Gs)
        self._Fs = self.Az[None] - np.einsum("ij,kjl->kil", self.Bz, self._Ks)  # A - B K_k
        self.anti = AntiCausal(
            taps=(Gm @ self.Lr)[None],
            Ca=Gm @ self.Bz.T,
            M=self.Acl.T.copy(),
            Ba=self.Ccl.T @ self.Wy,
        )
        self.closed_loop = DiscreteSS(self.Acl, self.Bz, -K, np.eye(self.m), self.dt, "LQ loop")
        self._systems: dict[str, DiscreteSS] = {}

    @property
    def riccati_steps(self) -> int:
        """Steps of the Riccati recursion until stationary."""
        return len(self._Ks)

    # -- the whole record: exactly the lifted solution ----------------------------------
    def solve(self, x: ArrayLike, previous: ArrayLike | None = None) -> NDArray[np.float64]:
        """Minimiser ``u`` ``(N, m)`` over the whole record of ``x`` ``(N, p)``.

        ``previous`` is ``p`` ``(N, m)`` of the ``change_weight`` term (default zeros).
        """
        x = np.asarray(x, dtype=float)
        if x.ndim != 2 or x.shape[1] != self.p:
            raise InputError("x", f"an array of shape (N, {self.p})", x.shape)
        N, m = x.shape[0], self.m
        r = x @ self.Lr.T  # (N, m)
        xi, Bxi = x, self.Ccl.T @ self.Wy  # the stationary co-state is driven by Bxi xi_t
        if previous is not None:
            prev = np.asarray(previous, dtype=float)
            if prev.shape != (N, m):
                raise InputError("previous", f"an array of shape ({N}, {m})", prev.shape)
            r = r + prev @ self.Wc.T
            xi, Bxi = np.hstack([x, prev]), np.hstack([Bxi, -self.K.T @ self.Wc])
        q = x @ self.Lq.T  # (N, nz)
        Kc = len(self._Ks)
        ts = max(N - Kc, 0)  # t < ts: stationary gains
        Bz = self.Bz
        nz = self.nz
        # the time-varying end, t = ts .. N-1, with k = N - t steps to go (gain index k - 1)
        idx = np.arange(N - ts - 1, -1, -1)
        Ke, Ge, Fe = self._Ks[idx], self._Gs[idx], self._Fs[idx]
        we = q[ts:] - np.einsum("tij,ti->tj", Ke, r[ts:])  # q_t - K_t' r_t
        # backward: co-state over the time-varying end, then the stationary part
        vnext = np.zeros((N, nz))  # v_{t+1}
        v = np.zeros(nz)
        for i in range(N - ts - 1, -1, -1):
            vnext[ts + i] = v
            v = v @ Fe[i] + we[i]  # (A - B K_t)' v + w_t
        if ts:
            # v_t = Acl' v_{t+1} + q_t - K' r_t = Acl' v_{t+1} + Bxi xi_t: states v_ts, ..., v_1
            # from the reversed record
            key = "back" if previous is None else "back+previous"
            if key not in self._systems:  # kept: a system caches its chunk operators
                self._systems[key] = DiscreteSS(
                    self.Acl.T, Bxi, np.eye(nz), np.zeros((nz, Bxi.shape[1])), self.dt, key
                )
            vnext[:ts] = self._systems[key].run(xi[ts - 1 :: -1], x0=v)[::-1]
        u = np.zeros((N, m))
        z = np.zeros(nz)
        if ts:
            f = (r[:ts] + vnext[:ts] @ Bz) @ self.Gm.T
            u[:ts], z = self.closed_loop.run(f, return_state=True)
        fe = np.einsum("tij,tj->ti", Ge, r[ts:] + vnext[ts:] @ Bz)  # M_t^-1 (r_t + B' v_{t+1})
        bf = fe @ Bz.T
        for i in range(N - ts):
            u[ts + i] = fe[i] - Ke[i] @ z
            z = Fe[i] @ z + bf[i]  # A z + B u = (A - B K_t) z + B f_t
        return u

    # -- receding window ----------------------------------------------------------------
    def receding(self, x: ArrayLike, a: int) -> NDArray[np.float64]:
        """Receding-horizon law with ``a`` samples of preview (``x`` held beyond)."""
        x = np.asarray(x, dtype=float)
        N, m = x.shape[0], self.m
        if a >= 0:
            f = self.anti.window(x, a)
        else:
            d = -a
            f = np.zeros((N, m))
            if d < N:
                f[d:] = x[: N - d] @ self.anti.tail_sum(0).T
        return self.closed_loop.run(f)

    def stepper(self, a: int | None) -> HeldStage:
        """The law sample by sample: :meth:`receding` for an integer ``a``, :meth:`solve` for None.

        With a finite preview the memory is fixed (a ring of ``min(a, taps) + 1``
        samples and the model state) and a sample costs ``O(a)``; with ``None``
        the record is kept and solved at ``finish()``.
        """
        if a is None:
            return WholeRecord(self.solve)
        return AnticausalStepper(self.anti, a, self.p, series=self.closed_loop)

    def response(self, f_hz: ArrayLike, a: int | None) -> NDArray[np.complex128]:
        """Stationary frequency response ``(nf, m, p)`` (``a = None``: infinite preview)."""
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        z = np.exp(2j * np.pi * f * self.dt)
        if a is not None and a < 0:
            ff = self.anti.tail_sum(0)[None] * (z ** float(a))[:, None, None]  # held x[t + a]
        else:
            ff = self.anti.response(z, a)
        return self.closed_loop.evaluate(z) @ ff
