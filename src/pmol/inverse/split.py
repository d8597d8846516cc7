"""Causal-plus-anticausal operators under the preview rule.

Helpers of :mod:`pmol.inverse.inversion`.

An operator ``F`` from ``x`` ``(N, m)`` to ``u`` ``(N, p)`` is held as ::

    u[t] = (F_c x)[t] + sum_{k >= 0} G_k x[t + k]

with ``F_c`` a *stable causal* :class:`~pmol.lti.statespace.DiscreteSS` and the
anticausal taps ``G_k`` given by a few explicit matrices followed by a
geometric sequence ``G_k = C_a M^(k - L) B_a`` (``k >= L``) with ``M`` stable.
Nothing is ever run as an unstable recursion: ``F_c`` forwards, the geometric
tail as a stable *backward* recursion (or as an FIR truncated at the preview).

The preview rule (as in :func:`pmol.lti.zerophase.apply_with_preview`): the output
at ``t`` is ``F`` applied to ``x_t``, the record with every sample after
``t + available`` replaced by ``x[t + available]``; after the end of the record the
last sample is held; before its start the signal is at rest (zero deviation), the
state a causal recursion starts from. The output at ``t`` therefore depends on
``x[.. t + available]`` only, for any integer ``available`` (negative: the data
arrive late).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray
from scipy import signal

from pmol.errors import ModelError
from pmol.lti.statespace import DiscreteSS

__all__ = [
    "AntiCausal",
    "SplitOperator",
    "stable_split",
    "impulse_l1",
    "needed_preview",
    "UNIT_TOL",
]

#: Eigenvalues within this distance of the unit circle count as on it.
UNIT_TOL = 1e-9
#: Tap norms are computed until the rest is this small relative to their sum.
_NEGLIGIBLE = 1e-22
#: Relative tail below which a longer preview changes nothing (below rounding).
_ROUNDING = 1e-16
_MAX_TERMS = 200_000
_DIRECT_TAPS = 48  # up to this many taps, a direct product beats FFT convolution


def _norms_geometric(C: NDArray, M: NDArray, B: NDArray, scale: float) -> NDArray:
    """Frobenius norms ``|C M^j B|`` for ``j = 0, 1, ...`` until the rest is negligible.

    Stops when the bound ``|C| |M^j B| / (1 - rho)`` on everything that follows is
    below ``_NEGLIGIBLE * max(scale, running sum)``.
    """
    rho = float(np.max(np.abs(np.linalg.eigvals(M)))) if M.size else 0.0
    cn = float(np.linalg.norm(C))
    X = B.copy()
    out = []
    total = 0.0
    for _ in range(_MAX_TERMS):
        g = float(np.linalg.norm(C @ X))
        out.append(g)
        total += g
        X = M @ X
        rest = cn * float(np.linalg.norm(X)) / max(1.0 - rho, 1e-12)
        if rest <= _NEGLIGIBLE * max(total, scale) or not np.isfinite(rest):
            break
    return np.asarray(out)


def impulse_l1(sys: DiscreteSS) -> NDArray:
    """Frobenius norms of the Markov parameters of a stable system until negligible."""
    head = [float(np.linalg.norm(sys.D))]
    if sys.n_states == 0:
        return np.asarray(head)
    tail = _norms_geometric(sys.C, sys.A, sys.B, head[0])
    return np.concatenate([head, tail])


@dataclass(frozen=True, eq=False)
class AntiCausal:
    """Anticausal taps ``G_k``: ``taps[k]`` for ``k < L``, ``Ca M^(k-L) Ba`` after.

    Parameters
    ----------
    taps
        ``(L, p, m)`` explicit taps (``L`` may be 0).
    Ca, M, Ba
        The geometric tail (``M`` with spectral radius < 1), or ``None`` for a
        finite (FIR) anticausal part.
    """

    taps: NDArray[np.float64]
    Ca: NDArray[np.float64] | None = None
    M: NDArray[np.float64] | None = None
    Ba: NDArray[np.float64] | None = None
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def L(self) -> int:
        return self.taps.shape[0]

    @property
    def shape(self) -> tuple[int, int]:
        return self.taps.shape[1], self.taps.shape[2]

    @property
    def geometric(self) -> bool:
        return self.M is not None and self.M.size > 0

    # -- taps and their sizes -------------------------------------------------------
    def tap_norms(self) -> NDArray:
        """``|G_k|`` (Frobenius) for ``k = 0, 1, ...`` until the rest is negligible."""
        if "norms" not in self._cache:
            head = np.array([np.linalg.norm(t) for t in self.taps])
            if self.geometric:
                tail = _norms_geometric(self.Ca, self.M, self.Ba, float(head.sum()))
                head = np.concatenate([head, tail])
            self._cache["norms"] = head
        return self._cache["norms"]

    def length(self) -> int:
        """Number of taps that matter (below it, the rest is below rounding)."""
        norms = self.tap_norms()
        if norms.size == 0:
            return 0
        total = norms.sum()
        if total == 0:
            return 0
        rest = np.cumsum(norms[::-1])[::-1]  # rest[k] = sum_{j >= k}
        big = np.nonzero(rest > _ROUNDING * total)[0]
        return int(big[-1] + 1) if big.size else 0

    def taps_upto(self, K: int) -> NDArray:
        """``G_0 .. G_{K-1}``, shape ``(K, p, m)``."""
        p, m = self.shape
        out = np.zeros((K, p, m))
        k0 = min(K, self.L)
        out[:k0] = self.taps[:k0]
        if self.geometric and K > self.L:
            X = self.Ba.copy()
            for k in range(self.L, K):
                out[k] = self.Ca @ X
                X = self.M @ X
        return out

    def tail_sum(self, a: int) -> NDArray:
        """``H_a = sum_{k >= a} G_k`` (``a >= 0``)."""
        H = self.taps[a:].sum(axis=0) if a < self.L else np.zeros(self.shape)
        if self.geometric:
            r = self.M.shape[0]
            j = max(a - self.L, 0)
            X = np.linalg.matrix_power(self.M, j) @ np.linalg.solve(np.eye(r) - self.M, self.Ba)
            H = H + self.Ca @ X
        return H

    # -- running --------------------------------------------------------------------
    def window(self, x: NDArray, a: int) -> NDArray:
        """``sum_{k<a} G_k x[t+k] + H_a x[t+a]`` (indices past the end held), ``a >= 0``.

        ``a`` beyond :meth:`length` is cut to it: the taps that follow are below
        rounding, and the output then uses even fewer samples than allowed.
        """
        N = x.shape[0]
        a = min(a, self.length())
        xp = np.vstack([x, np.repeat(x[-1:], a, axis=0)]) if a else x
        out = xp[a : a + N] @ self.tail_sum(a).T
        if a == 0:
            return out
        G = self.taps_upto(a)
        if a <= _DIRECT_TAPS:
            # one product over the windows xp[t .. t + a - 1], (N, a m) @ (a m, p)
            win = sliding_window_view(xp, (a, xp.shape[1]))[:N, 0].reshape(N, -1)
            out += win @ G.transpose(0, 2, 1).reshape(-1, G.shape[1])
        else:
            p, m = self.shape
            for i in range(p):
                for j in range(m):
                    g = G[:, i, j]
                    if np.any(g):
                        out[:, i] += signal.oaconvolve(xp[:, j], g[::-1], mode="valid")[:N]
        return out

    def full(self, x: NDArray) -> NDArray:
        """The whole (infinite) anticausal sum, the record's last sample held after it."""
        N = x.shape[0]
        L = self.L
        if not self.geometric:
            return self.window(x, L)
        out = np.zeros((N, self.shape[0]))
        xp = np.vstack([x, np.repeat(x[-1:], L, axis=0)]) if L else x
        G = self.taps
        for k in range(L):
            out += xp[k : k + N] @ G[k].T
        xs = xp[L : L + N]  # the input of the geometric part, x[t + L]
        M, Ba, Ca = self.M, self.Ba, self.Ca
        r = M.shape[0]
        # eta[t] = Ba xs[t] + M eta[t+1], eta[N] = (I - M)^-1 Ba xs[N-1]: a stable backward
        # recursion, run forwards on the reversed record
        eta_end = np.linalg.solve(np.eye(r) - M, Ba @ xs[-1])
        back = DiscreteSS(M, Ba, Ca @ M, Ca @ Ba, 1.0, "anticausal tail")
        out += back.run(xs[::-1], x0=eta_end)[::-1]
        return out

    def response(self, z: NDArray, a: int | None) -> NDArray:
        """``sum_k G_k z^k`` at points ``z`` on the unit circle; truncated at ``a`` with hold."""
        p, m = self.shape
        z = np.asarray(z, dtype=complex)
        out = np.zeros((z.size, p, m), dtype=complex)
        if a is not None:
            a = min(max(a, 0), self.length())  # as :meth:`window` does
            G = self.taps_upto(a)
            for k in range(a):
                out += G[k][None] * (z**k)[:, None, None]
            out += self.tail_sum(a)[None] * (z**a)[:, None, None]
            return out
        for k in range(self.L):
            out += self.taps[k][None] * (z**k)[:, None, None]
        if self.geometric:
            r = self.M.shape[0]
            for i, zi in enumerate(z):
                # sum_{k >= L} Ca M^(k-L) Ba z^k = z^L Ca (I - z M)^-1 Ba
                out[i] += zi**self.L * (self.Ca @ np.linalg.solve(np.eye(r) - zi * self.M, self.Ba))
        return out


@dataclass(frozen=True, eq=False)
class SplitOperator:
    """``u = F_c x + sum_k G_k x[t + k]`` with the preview rule (see the module doc)."""

    causal: DiscreteSS
    anti: AntiCausal | None = None
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def n_out(self) -> int:
        return self.causal.n_outputs

    def anti_length(self) -> int:
        return 0 if self.anti is None else self.anti.length()

    def apply(self, x: NDArray, available: int | None) -> NDArray:
        """Run on ``x`` ``(N, m)``; ``available`` samples beyond ``t`` known at ``t``."""
        if available is None or available >= 0:
            u = self.causal.run(x)
            if self.anti is not None:
                u = u + (self.anti.full(x) if available is None else self.anti.window(x, available))
            return u
        return self._late(x, -available)

    def _late(self, x: NDArray, d: int) -> NDArray:
        """Output for data ``d >= 1`` samples late: ``x[t-d+1 .. t]`` held at ``x[t-d]``.

        ``u[t] = sum_{j >= d} h_j x[t-j] + (sum_{j < d} h_j + H_0) x[t-d]``; the first
        sum is ``C A^(d-1) xi[t-d+1]`` with ``xi`` the state of ``F_c``.
        """
        N = x.shape[0]
        sys = self.causal
        p = sys.n_outputs
        u = np.zeros((N, p))
        if d >= N:
            return u
        gain = sys.D.copy()
        if self.anti is not None:
            gain = gain + self.anti.tail_sum(0)
        n = sys.n_states
        if n:
            states = DiscreteSS(sys.A, sys.B, np.eye(n), np.zeros((n, sys.n_inputs)), sys.dt)
            xi = states.run(x)  # xi[tau] from x[.. tau - 1]
            X = sys.B.copy()
            for _ in range(d - 1):
                gain = gain + sys.C @ X
                X = sys.A @ X
            Cd = sys.C @ np.linalg.matrix_power(sys.A, d - 1)
            u[d - 1 :] += xi[: N - d + 1] @ Cd.T
        u[d:] += x[: N - d] @ gain.T
        return u

    def response(self, f_hz: NDArray, available: int | None) -> NDArray:
        """Frequency response ``(nf, p, m)`` of the operator (with the given preview)."""
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        z = np.exp(2j * np.pi * f * self.causal.dt)
        if available is not None and available < 0:
            d = -available
            # (sum_{j>=d} h_j z^-j) + (sum_{j<d} h_j + H_0) z^-d
            full = self.causal.evaluate(z)
            head = np.zeros_like(full)
            H = self.causal.markov(d)
            for j in range(d):
                head += H[j][None] * (z ** (-j))[:, None, None]
            gain = H.sum(axis=0)
            if self.anti is not None:
                gain = gain + self.anti.tail_sum(0)
            return full - head + gain[None] * (z ** (-d))[:, None, None]
        out = self.causal.evaluate(z)
        if self.anti is not None:
            out = out + self.anti.response(z, available)
        return out

    # -- sizes for the truncation estimates --------------------------------------------
    def l1_parts(self) -> tuple[NDArray, NDArray, float]:
        """Norms of the causal Markov parameters, of the anticausal taps, and ``|F(1)|``."""
        if "l1" not in self._cache:
            c = impulse_l1(self.causal)
            a = np.zeros(0) if self.anti is None else self.anti.tap_norms()
            dc = float(np.linalg.norm(self.response(np.zeros(1), None)[0]))
            self._cache["l1"] = (c, a, dc if dc > 0 else float(c.sum() + a.sum()))
        return self._cache["l1"]

    def truncation_error(self, available: int | None) -> float:
        """Truncation-error bound for ``available`` samples of preview, relative.

        With ``available = a`` the taps ``G_k``, ``k > a``, act on samples held at
        ``x[t + a]``, so ``|u_a[t] - u[t]| <= e(a) |F(1)| max_k |x[t+k] - x[t+a]|`` with
        ``e(a) = sum_{k>a} |G_k| / |F(1)|`` (``F(1)``: the steady-state gain, which
        is what a smooth ``x`` sees). For data late by ``d`` samples the mass on
        the ``d`` missing samples counts too. It decays like ``|zeta|^-a``.
        """
        c, a_norms, dc = self.l1_parts()
        if available is None:
            return 0.0
        if available >= 0:
            return float(a_norms[available + 1 :].sum() / dc)
        d = -available
        return float((c[:d].sum() + a_norms.sum()) / dc)

    def preview_needed(self, tol: float) -> int:
        """Smallest ``a >= 0`` with :meth:`truncation_error` ``<= tol``."""
        _, a_norms, dc = self.l1_parts()
        return needed_preview(a_norms, tol * dc)


def needed_preview(norms: NDArray, bound: float) -> int:
    """Smallest ``a >= 0`` with ``sum_{k > a} norms[k] <= bound``."""
    if norms.size == 0:
        return 0
    rest = np.append(np.cumsum(norms[::-1])[::-1][1:], 0.0)  # rest[a] = sum_{k > a}
    return int(np.nonzero(rest <= bound)[0][0])


def stable_split(inv: DiscreteSS) -> tuple[SplitOperator, NDArray]:
    """Split a (possibly unstable) system into a stable causal and a stable anticausal part.

    Ordered real Schur form ``A = Z T Z'`` with the stable eigenvalues first, then a
    Sylvester equation block-diagonalises ``T``: ``T11 X - X T22 + T12 = 0``. The
    anti-stable block ``xi_u[t+1] = T22 xi_u[t] + B_u x[t]`` is given its bounded
    solution ``xi_u[t] = -sum_{k>=0} T22^-(k+1) B_u x[t+k]``, i.e. geometric taps
    ``G_k = -C_u T22^-(k+1) B_u``.

    Returns
    -------
    (SplitOperator, eigenvalues)
        The split (no anticausal part when every eigenvalue is stable) and ``eig(A)``.

    Raises
    ------
    ModelError
        Where an eigenvalue lies on the unit circle (no bounded inverse).
    """
    n = inv.n_states
    if n == 0:
        return SplitOperator(inv), np.zeros(0, dtype=complex)
    eig = np.linalg.eigvals(inv.A)
    on = np.abs(np.abs(eig) - 1.0) <= UNIT_TOL
    if np.any(on):
        raise ModelError(
            f"{inv.name}: eigenvalues {np.round(eig[on], 6).tolist()} on the unit circle: "
            "no bounded inverse exists"
        )
    if np.all(np.abs(eig) < 1.0):
        return SplitOperator(inv), eig
    T, Z, sdim = sla.schur(inv.A, output="real", sort=lambda re, im: re * re + im * im < 1.0)
    ns = int(sdim)
    T11, T12, T22 = T[:ns, :ns], T[:ns, ns:], T[ns:, ns:]
    X = sla.solve_sylvester(T11, -T22, -T12) if ns else np.zeros((0, n))
    nu = n - ns
    W = Z @ np.block([[np.eye(ns), X], [np.zeros((nu, ns)), np.eye(nu)]])
    Winv = np.block([[np.eye(ns), -X], [np.zeros((nu, ns)), np.eye(nu)]]) @ Z.T
    Bt = Winv @ inv.B
    Ct = inv.C @ W
    causal = DiscreteSS(T11, Bt[:ns], Ct[:, :ns], inv.D, inv.dt, f"{inv.name} (stable part)")
    Minv = np.linalg.inv(T22)
    anti = AntiCausal(
        taps=np.zeros((0, inv.n_outputs, inv.n_inputs)),
        Ca=-Ct[:, ns:],
        M=Minv,
        Ba=Minv @ Bt[ns:],
    )
    return SplitOperator(causal, anti), eig
