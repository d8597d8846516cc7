"""Causal-plus-anticausal operators under the preview rule (the causal, stable, ZPETC inverses).

An operator ``F`` from ``x`` ``(N, m)`` to ``u`` ``(N, p)`` is held as ::

    u[t] = (F_c x)[t] + sum_{k >= 0} G_k x[t + k]

with ``F_c`` a *stable causal* :class:`~pmol.lti.DiscreteSS` and the
anticausal taps ``G_k`` an :class:`~pmol.lti.AntiCausal` (a few
explicit matrices followed by a geometric sequence with a stable ``M``). Nothing
is ever run as an unstable recursion: ``F_c`` forwards, the geometric tail as a
stable *backward* recursion (or as an FIR truncated at the preview).

The preview rule (as in :func:`pmol.lti.apply_with_preview`): the output
at ``t`` is ``F`` applied to ``x_t``, the record with every sample after
``t + available`` replaced by ``x[t + available]``; after the end of the record the
last sample is held; before its start the signal is at rest (zero deviation), the
state a causal recursion starts from. The output at ``t`` therefore depends on
``x[.. t + available]`` only, for any integer ``available`` (negative: the data
arrive late). :meth:`SplitOperator.stepper` gives the same numbers sample by
sample in fixed memory (:class:`~pmol.lti.AnticausalStepper`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from pmol.errors import ModelError
from pmol.lti import (
    AntiCausal,
    AnticausalStepper,
    DiscreteSS,
    HeldStage,
    WholeRecord,
    impulse_l1,
    needed_preview,
    split_zeros,
)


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

    def stepper(self, available: int | None) -> HeldStage:
        """:meth:`apply` sample by sample (``None``: the record is kept, applied at the end)."""
        if available is None:
            return WholeRecord(lambda x: self.apply(x, None))
        return AnticausalStepper(self.anti, available, self.causal.n_inputs, parallel=self.causal)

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
    _, on, outside = split_zeros(eig)
    if on.size:
        raise ModelError(
            f"{inv.name}: eigenvalues {np.round(on, 6).tolist()} on the unit circle: "
            "no bounded inverse exists"
        )
    if not outside.size:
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
