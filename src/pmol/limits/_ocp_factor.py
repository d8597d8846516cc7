"""The two backends of the interior point's Newton step (module doc of :mod:`pmol.limits._ocp`).

:class:`RiccatiFactor`: a backward Riccati recursion and a forward pass, compiled
(:mod:`pmol.limits._ocp_kernels`, numba); it is the KKT system's block LDL' in stage order.
:class:`SchurFactor`: numpy and LAPACK only: every stage Hessian factorised at once, then
the Schur complement in the dynamics multipliers by LAPACK's banded Cholesky.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

from pmol.limits._ocp_kernels import compiled
from pmol.limits._ocp_stages import (
    Factor,
    Stages,
    e_mul,
    et_mul,
    g_mul,
    gt_mul,
    h_mul,
    hessian_runs,
    row_products,
    sparse_entries,
    sparse_rows,
)

__all__ = ["RiccatiFactor", "SchurFactor", "chol_inv"]


def chol_inv(M: NDArray) -> NDArray:
    """``L^-1`` of the Cholesky factor of each SPD ``M[i]`` (``(m, nw, nw)``).

    Small blocks (the decoupled case) are done entry by entry over the whole stack, which
    is many times faster than numpy's batched LAPACK for 5 x 5; larger ones use numpy.
    """
    m, nw, _ = M.shape
    if nw > 8:
        try:
            L = np.linalg.cholesky(M)
        except np.linalg.LinAlgError:
            dg = np.abs(np.einsum("kii->ki", M))
            M = M + (1e-14 * dg.max(axis=1) + 1e-300)[:, None, None] * np.eye(nw)
            L = np.linalg.cholesky(M)
        return np.linalg.inv(L)
    A = np.ascontiguousarray(M.transpose(1, 2, 0))  # (nw, nw, m)
    L = np.zeros_like(A)
    tiny = 1e-14 * np.abs(np.einsum("iik->ik", A)).max(axis=0) + 1e-300
    for j in range(nw):
        d = A[j, j] - np.einsum("kx,kx->x", L[j, :j], L[j, :j])
        L[j, j] = np.sqrt(np.maximum(d, tiny))
        if j + 1 < nw:
            L[j + 1 :, j] = (A[j + 1 :, j] - np.einsum("ikx,kx->ix", L[j + 1 :, :j], L[j, :j])) / L[
                j, j
            ]
    Li = np.zeros_like(A)
    for i in range(nw):
        Li[i, i] = 1.0 / L[i, i]
        for j in range(i):
            Li[i, j] = -np.einsum("kx,kx->x", L[i, j:i], Li[j:i, j]) * Li[i, i]
    return np.ascontiguousarray(Li.transpose(2, 0, 1))


class SchurFactor(Factor):
    """The reduced Newton system by the Schur complement in the dynamics multipliers."""

    def __init__(self, st: Stages, sigma: NDArray) -> None:
        self.st = st
        b, K, nw = st.f.shape
        na = st.na
        # Phi = H + G' Sigma G: one product with the rows' outer products
        Phi = np.empty((b, K, nw, nw))
        for i in range(b):
            Phi[i] = (sigma[i] @ st.GG[i]).reshape(K, nw, nw)
        Phi += st.H
        self.Phi = Phi  # the exact reduced Hessian (b, K, nw, nw)
        Phr = Phi
        if st.has_reg:
            Phr = Phi.copy()
            idx = np.arange(nw)
            Phr[:, :, idx, idx] += st.reg
        # Phi = L L'; with Li = L^-1, every product with Phi^-1 is a product of Li's: the
        # blocks of Y are sums of V'V (positive semidefinite as computed)
        Li = chol_inv(Phr.reshape(b * K, nw, nw)).reshape(b, K, nw, nw)
        self.Li = Li
        VP = Li[:, :, :, :na]  # Li P'
        VF = np.empty((b, K - 1, nw, na))  # Li F'
        for i in range(b):
            VF[i] = (Li[i, :-1].reshape(-1, nw) @ st.F[i].T).reshape(K - 1, nw, na)
        VPt = VP.transpose(0, 1, 3, 2)
        Dg = VPt @ VP
        Dg[:, 1:] += VF.transpose(0, 1, 3, 2) @ VF
        S = np.zeros((b, K, na, na))  # S[:, j] = Y_{j+1, j}
        S[:, :-1] = -(VF.transpose(0, 1, 3, 2) @ VP[:, :-1])
        # a relative shift of the diagonal (1e-14) keeps the factorisation definite at
        # rounding; the refinement solves the exact system
        jj = np.arange(na)
        diag = Dg[:, :, jj, jj].copy()
        T = np.concatenate([Dg, S], axis=2)  # (b, K, 2 na, na)
        kd = 2 * na - 1
        qq, dd = np.meshgrid(np.arange(na), np.arange(kd + 1), indexing="ij")
        rr = qq + dd
        ok = (rr < 2 * na).ravel()
        flat = np.where(ok, rr.ravel() * na + qq.ravel(), 0)
        abT = T.reshape(b * K, 2 * na * na)[:, flat]  # (b K, na (kd+1))
        abT[:, ~ok] = 0.0
        abT = abT.reshape(b, K, na, kd + 1)
        for shift in (1e-14, 1e-12, 1e-10):
            abT[:, :, :, 0] = diag * (1.0 + shift)
            ab = abT.reshape(-1, kd + 1).T
            c, info = lapack.dpbtrf(ab, lower=1)
            if info == 0:
                break
        self.shift = shift
        self.last = 0.0
        if info != 0:
            raise np.linalg.LinAlgError(f"banded Cholesky failed at row {info}")
        self.cb = c
        self.shape = (b, K, na)

    def q(self, r: NDArray) -> NDArray:
        """``Phi^-1 r`` (the factorised ``Phi``) per stage."""
        t = np.einsum("bkij,bkj->bki", self.Li, r)
        return np.einsum("bkji,bkj->bki", self.Li, t)

    def solve(self, rw: NDArray, re: NDArray) -> tuple[NDArray, NDArray]:
        """``(dw, dy)`` with ``Phi dw + E' dy = rw``, ``E dw = -re`` (factorised system)."""
        st = self.st
        rhs = e_mul(st, self.q(rw)) + re
        x, info = lapack.dpbtrs(self.cb, rhs.ravel(), lower=1)
        dy = x.reshape(self.shape)
        dw = self.q(rw - et_mul(st, dy))
        return dw, dy

    def phi(self, w: NDArray) -> NDArray:
        return np.einsum("bkij,bkj->bki", self.Phi, w)


class RiccatiFactor(Factor):
    """The Newton system factorised by a Riccati recursion (compiled; stage order)."""

    def __init__(self, st: Stages, sigma: NDArray) -> None:
        if st.kernels is None:
            st.kernels = compiled()
        factor = st.kernels["factor"]
        self.st = st
        self.sigma = sigma
        b, K, nw = st.f.shape
        na = st.na
        if st.sparse is None:
            st.sparse = (sparse_rows(st.G), sparse_entries(st.F))
        if st.work is None:  # one set of buffers per problem, reused by every iteration
            st.work = (np.empty((b, K, na, na)), np.zeros((b, K, nw - na, nw - na)),
                       np.empty((b, K, nw - na, na)))  # fmt: skip
            st.scratch = (np.empty((b, K, na)), np.empty((b, K, nw - na)))
        self.P, self.Luu, self.Kxi = st.work
        H = st.H
        if st.has_reg:
            H = H.copy()
            idx = np.arange(nw)
            H[:, :, idx, idx] += st.reg
        if H is st.H and st.runs is None:
            st.runs = hessian_runs(H)
        runs = st.runs if H is st.H else hessian_runs(H)
        hess = (*runs, *st.weights)
        if st.products is None:
            st.products = row_products(st.G)
        self.floored = factor(hess, st.products, sigma, st.sparse[1], na, st.work)
        self.shift = 0.0
        self.last = 0.0

    def phi(self, w: NDArray) -> NDArray:
        """``Phi w`` (the exact reduced Hessian)."""
        st = self.st
        sp = st.sparse[0]
        return h_mul(st.H, w, True) + gt_mul(st.G, self.sigma * g_mul(st.G, w, sp), sp)

    def solve(self, rw: NDArray, re: NDArray) -> tuple[NDArray, NDArray]:
        st = self.st
        dw = np.empty_like(rw)
        dy = np.empty(re.shape)
        st.kernels["solve"](np.ascontiguousarray(rw), np.ascontiguousarray(re), st.sparse[1],
                            st.na, st.work, st.scratch, (dw, dy), True)  # fmt: skip
        return dw, dy
