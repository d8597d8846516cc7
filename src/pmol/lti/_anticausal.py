"""Anticausal operators: sums over the samples ahead, ``u[t] = sum_{k >= 0} G_k x[t + k]``.

The taps ``G_k`` are a few explicit matrices followed by a geometric sequence
``G_k = C_a M^(k - L) B_a`` (``k >= L``) with ``M`` stable. Nothing is ever run as
an unstable recursion: the geometric tail of the whole record runs as a stable
*backward* recursion, and with a finite preview ``a`` the sum is truncated at
``a`` with the sample ``x[t + a]`` held for every tap beyond it (the preview
rule, see :mod:`pmol.lti`). After the end of the record its last
sample is held.

Used by the stable and ZPETC inverses (:mod:`pmol.inverse`) and by the
LQ-tracking solver (:mod:`pmol.lti`), whose preview law is such a sum.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray
from scipy import signal

from pmol.lti._statespace import DiscreteSS
from pmol.lti._stream import HeldStage, Ring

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


def needed_preview(norms: NDArray, bound: float) -> int:
    """Smallest ``a >= 0`` with ``sum_{k > a} norms[k] <= bound``."""
    if norms.size == 0:
        return 0
    rest = np.append(np.cumsum(norms[::-1])[::-1][1:], 0.0)  # rest[a] = sum_{k > a}
    return int(np.nonzero(rest <= bound)[0][0])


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

    def effective(self, a: int) -> int:
        """The preview actually used for ``a >= 0``: ``min(a, length())``.

        The taps beyond :meth:`length` are below rounding; the output then uses
        even fewer samples than allowed.
        """
        return min(int(a), self.length())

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

    def stacked(self, a: int) -> tuple[int, NDArray]:
        """``(a', W)``: the preview used and ``W = [G_0, .., G_{a'-1}, H_a']`` ``(p, (a'+1) m)``.

        ``W @ [x[t]; ..; x[t + a']]`` is :meth:`window` at ``t``: what a
        sample-by-sample runner multiplies its ring buffer by.
        """
        key = ("stacked", int(a))
        if key not in self._cache:
            ae = self.effective(a)
            G = np.concatenate([self.taps_upto(ae), self.tail_sum(ae)[None]], axis=0)
            W = np.ascontiguousarray(G.transpose(1, 0, 2).reshape(G.shape[1], -1))
            self._cache[key] = (ae, W)
        return self._cache[key]

    # -- running --------------------------------------------------------------------
    def window(self, x: NDArray, a: int) -> NDArray:
        """``sum_{k<a'} G_k x[t+k] + H_a' x[t+a']`` (indices past the end held), ``a >= 0``.

        ``a' = min(a, length())`` (:meth:`effective`).
        """
        N = x.shape[0]
        a = self.effective(a)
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
            a = self.effective(max(a, 0))  # as :meth:`window` does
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


class AnticausalStepper(HeldStage):
    """``u = S(F_c x + A_a x)`` sample by sample, with ``A_a`` the anticausal sum at preview ``a``.

    ``F_c`` (``parallel``) and ``S`` (``series``) are optional causal systems, ``A_a``
    is :meth:`AntiCausal.window` (``anti`` may be ``None``: no anticausal part).
    With ``a >= 0`` a ring holds ``x[t .. t + a']`` (``a' = min(a, length())``) and
    output ``t`` is out once ``x[t + a']`` is in; with ``a = -d < 0`` (data ``d``
    samples late) the output at ``t`` is that of the record held at ``x[t - d]``,
    out as ``x[t]`` comes in, from a ring of ``d + 1`` samples. Memory: the ring
    and the two systems' states, whatever the length of the stream.
    """

    def __init__(
        self,
        anti: AntiCausal | None,
        a: int,
        channels: int,
        *,
        parallel: DiscreteSS | None = None,
        series: DiscreteSS | None = None,
    ) -> None:
        super().__init__()
        a = int(a)
        self.parallel, self.series, self.late = parallel, series, a < 0
        self._series = series.stepper().step if series is not None else None
        self._par = None
        self._late = a < 0
        if a >= 0:
            ae, W = anti.stacked(a) if anti is not None else (0, None)
            self.lookahead = ae
            self._W = W
            self._ring = Ring(ae + 1, channels)
            self._par = parallel.stepper().step if parallel is not None else None
            return
        d = -a
        self.lookahead = 0
        self._ring = Ring(d + 1, channels)
        gain = np.zeros((channels, channels)) if anti is None else anti.tail_sum(0)
        self._xi = None
        if parallel is not None:
            sys = parallel
            gain = gain + sys.D
            X = sys.B.copy()
            for _ in range(d - 1):
                gain = gain + sys.C @ X
                X = sys.A @ X
            self._Cd = sys.C @ np.linalg.matrix_power(sys.A, d - 1) if sys.n_states else None
            self._AB = np.hstack([sys.A, sys.B]) if sys.n_states else None
            self._xi = np.zeros(sys.n_states)
        self._gain = gain

    def _feed(self, x: NDArray) -> NDArray | None:
        ring = self._ring
        ring.append(x)
        if self._late:
            xo = ring.oldest()  # x[t - d], zero before the record
            u = self._gain @ xo
            if self._xi is not None and self._AB is not None:
                self._xi = self._AB @ np.concatenate([self._xi, xo])
                u = u + self._Cd @ self._xi
        else:
            if self.fed <= self.lookahead:
                return None
            u = self._W @ ring.flat() if self._W is not None else None
            if self._par is not None:
                c = self._par(ring.oldest())
                u = c if u is None else u + c
        return self._series(u) if self._series is not None else u

    @property
    def matrix(self) -> NDArray | None:
        """``W`` ``(p, (a' + 1) m)``: the one product per sample with the ring (None: late)."""
        return None if self._late else self._W

    def buffer_sizes(self) -> dict[str, int]:
        return {"ring": len(self._ring)}
