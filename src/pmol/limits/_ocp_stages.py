"""The stage-wise problem in its augmented form: blocks, stages, their products.

:func:`build_stages` turns a batch of independent blocks of equal dimensions
(:class:`~pmol.limits._ocp.StageQP`, one per decoupled axis; :func:`components` finds them)
into :class:`Stages`: the state augmented with the previous decisions, every bound a row
on one stage, the objective block-diagonal and made definite without moving the optimum
(the module doc of :mod:`pmol.limits._ocp`). :class:`Factor` is what a factorised Newton
system offers the interior point (:mod:`pmol.limits._ocp_factor` has the two backends).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import linalg
from scipy.sparse import csgraph, csr_matrix

from pmol.limits._ocp_kernels import compiled

StageQP = Any  # a pmol.limits._ocp.StageQP (not imported: that module imports this one)

__all__ = ["Stages", "Factor", "build_stages", "components", "sub_block", "memory",
           "telescoping", "g_mul", "gt_mul", "h_mul", "e_mul", "et_mul", "hessian_runs",
           "sparse_rows", "sparse_entries", "row_products"]  # fmt: skip


def components(qp: StageQP) -> list[tuple[NDArray, NDArray, NDArray]]:
    """Independent blocks ``(inputs, states, outputs)``: components of the coupling graph."""
    n, nu, ny = qp.dims
    # nodes: inputs 0..nu-1, states nu..nu+n-1, outputs nu+n..
    size = nu + n + ny
    rows, cols = [], []

    def link(M, r0, c0):
        i, j = np.nonzero(M)
        rows.extend(i + r0)
        cols.extend(j + c0)

    link(qp.A, nu, nu)
    link(qp.B, nu, 0)
    link(qp.C, nu + n, nu)
    link(qp.D, nu + n, 0)
    link(qp.W.T @ qp.W, nu + n, nu + n)
    graph = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(size, size))
    k, labels = csgraph.connected_components(graph, directed=False)
    out = []
    for c in range(k):
        idx = np.flatnonzero(labels == c)
        ins = idx[idx < nu]
        sts = idx[(idx >= nu) & (idx < nu + n)] - nu
        outs = idx[idx >= nu + n] - nu - n
        if ins.size == 0:
            continue  # states or outputs no decision moves: constants of the objective
        out.append((ins, sts, outs))
    return out


def sub_block(qp: StageQP, ins: NDArray, sts: NDArray, outs: NDArray) -> StageQP:
    """The block of ``qp`` on the given inputs, states and outputs."""

    def pick(v, cols):
        return None if v is None else v[:, cols]

    return type(qp)(
        A=qp.A[np.ix_(sts, sts)], B=qp.B[np.ix_(sts, ins)], C=qp.C[np.ix_(outs, sts)],
        D=qp.D[np.ix_(outs, ins)], N=qp.N, R=qp.R[ins], W=qp.W[np.ix_(outs, outs)],
        mask=qp.mask if qp.mask.ndim == 1 else qp.mask[:, outs], q=qp.q[:, outs],
        p=qp.p[:, ins], gx=qp.gx[:, sts], gu=qp.gu[:, ins],
        x0=qp.x0[sts], c=qp.c[:, sts], u_prev=qp.u_prev[:, ins],
        u_lo=pick(qp.u_lo, ins), u_hi=pick(qp.u_hi, ins), du_lo=pick(qp.du_lo, ins),
        du_hi=pick(qp.du_hi, ins), ddu_lo=pick(qp.ddu_lo, ins), ddu_hi=pick(qp.ddu_hi, ins),
        y_lo=pick(qp.y_lo, outs), y_hi=pick(qp.y_hi, outs),
    )  # fmt: skip


def memory(qp: StageQP) -> int:
    """How many previous decisions a bound needs (0, 1 or 2)."""
    if qp.ddu_lo is not None:
        return 2
    return 1 if qp.du_lo is not None else 0


@dataclass
class Stages:
    """One batch of blocks of equal dimensions, in the augmented stage form (module doc).

    Arrays carry a leading batch axis ``b`` and a stage axis ``K = N + 1`` (stage ``N``
    holds the final state and a dummy decision with a unit weight and no rows).
    """

    H: NDArray  # (b, K, nw, nw) objective Hessian (the definite form)
    f: NDArray  # (b, K, nw)
    F: NDArray  # (b, na, nw): xi_{k+1} = F w_k + c_k
    c: NDArray  # (b, N, na)
    xi0: NDArray  # (b, na)
    G: NDArray  # (b, nr, nw)
    lo: NDArray  # (b, K, nr)
    hi: NDArray  # (b, K, nr)
    na: int
    nu: int
    reg: NDArray  # (b, K, nw) diagonal regularisation in the factorised system (0: exact)
    GG: NDArray = None  # (b, nr, nw * nw) outer products of the rows
    has_reg: bool = False
    sparse: tuple | None = None  # nonzeros of G and F (the Riccati path)
    runs: tuple | None = None  # H as its distinct consecutive blocks and an index per stage
    work: tuple | None = None  # the Riccati factor's buffers
    scratch: tuple | None = None  # the Riccati solves' buffers (p, kappa)
    # weighted output rows kept out of H (Riccati path, a weight per sample and channel):
    # (cols, vals, ptr) of the rows v_c = sqrt(2) (W [C D])_c and their weights (b, K, ny)
    weights: tuple | None = None
    kernels: dict | None = None  # the compiled kernels of this batch (sizes specialised)
    products: tuple | None = None  # the rows' outer products (:func:`row_products` of G)

    def finish(self) -> None:
        """The rows' outer products and the regularisation flag, once filled."""
        nw = self.G.shape[2]
        self.GG = np.einsum("bri,brj->brij", self.G, self.G).reshape(self.G.shape[0], -1, nw * nw)
        self.has_reg = bool(np.any(self.reg))
        if self.weights is None:  # none: empty rows
            b, K = self.f.shape[:2]
            none = np.zeros((b, 1), dtype=np.int64)
            self.weights = (none, np.zeros((b, 1)), none, np.zeros((b, K, 0)))


def telescoping(A: NDArray, B: NDArray, Ru: NDArray) -> tuple[float, NDArray]:
    """``rho`` and ``P_l`` of the telescoping term (module doc); ``rho = 0`` if not possible."""
    n = A.shape[0]
    if n == 0 or np.max(np.abs(np.linalg.eigvals(A))) >= 1.0 - 1e-9 or np.any(Ru <= 0):
        return 0.0, np.zeros((n, n))
    Pl = linalg.solve_discrete_lyapunov(A.T, np.eye(n))
    Pl = 0.5 * (Pl + Pl.T)
    X = A.T @ Pl @ B
    Y = B.T @ Pl @ B

    def lam(rho):
        M = np.block(
            [[2 * rho * np.eye(n), -2 * rho * X], [-2 * rho * X.T, np.diag(Ru) - 2 * rho * Y]]
        )
        return float(np.linalg.eigvalsh(M)[0])

    top = float(np.min(Ru)) / max(2.0 * float(np.linalg.eigvalsh(Y)[-1]), 1e-300)
    grid = top * np.logspace(-4, 0, 41)
    vals = np.array([lam(r) for r in grid])
    best = int(np.argmax(vals))
    if vals[best] <= 0:
        return 0.0, np.zeros((n, n))
    return float(grid[best]), Pl


def _bound_rows(qp0: StageQP, blocks: list[StageQP]) -> tuple[list, list, NDArray]:
    """The rows of ``G`` on ``w_k``: shift, first and second difference; the output channels."""
    n, nu, ny = qp0.dims
    mem = memory(qp0)
    na, nw = n + mem * nu, n + mem * nu + nu
    iu, im1, im2 = slice(na, nw), slice(n, n + nu), slice(n + nu, n + 2 * nu)
    eye = np.eye(nu)
    rows, kinds = [], []
    for kind, parts in (("u", ((iu, 1.0),)), ("du", ((iu, 1.0), (im1, -1.0))),
                        ("ddu", ((iu, 1.0), (im1, -2.0), (im2, 1.0)))):  # fmt: skip
        if getattr(qp0, f"{kind}_lo") is None:
            continue
        g = np.zeros((nu, nw))
        for cols, v in parts:
            g[:, cols] = v * eye
        rows.append(g)
        kinds.append(kind)
    ych = np.zeros(0, dtype=int)
    if qp0.y_lo is not None:
        fin = np.zeros(ny, dtype=bool)
        for b in blocks:
            fin |= np.any(np.isfinite(b.y_lo) | np.isfinite(b.y_hi), axis=0)
        ych = np.flatnonzero(fin)
    return rows, kinds, ych


def _fill_rows(st: Stages, bi: int, qp: StageQP, rows: tuple) -> None:
    """Block ``bi``'s rows of ``G`` and their bounds (an output bound at sample 0 checked)."""
    G_rows, kinds, ych = rows
    n, nu, _ = qp.dims
    N, iu = qp.N, slice(st.na, st.na + nu)
    at = 0
    for g, kind in zip(G_rows, kinds, strict=True):
        st.G[bi, at : at + nu] = g
        st.lo[bi, :N, at : at + nu] = getattr(qp, f"{kind}_lo")
        st.hi[bi, :N, at : at + nu] = getattr(qp, f"{kind}_hi")
        at += nu
    if ych.size:
        st.G[bi, at:, :n] = qp.C[ych]
        st.G[bi, at:, iu] = qp.D[ych]
        st.lo[bi, :N, at:] = qp.y_lo[:, ych]
        st.hi[bi, :N, at:] = qp.y_hi[:, ych]
        if not np.any(qp.D[ych]):
            # y_0 = C x0 is data: check it here and drop the rows
            y0 = qp.C[ych] @ qp.x0
            st.lo[bi, 0, at:] = np.where(y0 >= st.lo[bi, 0, at:] - 1e-12, -np.inf, np.inf)
            st.hi[bi, 0, at:] = np.where(y0 <= st.hi[bi, 0, at:] + 1e-12, np.inf, -np.inf)


def _dynamics(st: Stages, bi: int, qp: StageQP, mem: int) -> None:
    """The augmented dynamics ``xi_{k+1} = F w_k + c_k`` and ``xi_0`` of block ``bi``."""
    n, nu, _ = qp.dims
    iu, im1, im2 = slice(st.na, st.na + nu), slice(n, n + nu), slice(n + nu, n + 2 * nu)
    eye = np.eye(nu)
    st.F[bi, :n, :n] = qp.A
    st.F[bi, :n, iu] = qp.B
    st.c[bi, :, :n] = qp.c
    st.xi0[bi, :n] = qp.x0
    if mem >= 1:
        st.F[bi, im1, iu] = eye
        st.xi0[bi, im1] = qp.u_prev[1]
    if mem >= 2:
        st.F[bi, im2, im1] = eye
        st.xi0[bi, im2] = qp.u_prev[0]


def _objective(st: Stages, bi: int, qp: StageQP, mem: int, rows: NDArray | None) -> float:
    """Block ``bi``'s stage Hessians and linear terms, made definite (module doc of
    :mod:`pmol.limits._ocp`); returns the telescoping term's ``rho``.

    ``rows`` (``(b, ny, nw)``, a weight per sample and channel on the Riccati path): the
    output term's rows go there, not into ``H`` (:attr:`Stages.weights`)."""
    n, nu, ny = qp.dims
    N, K, na = qp.N, qp.N + 1, st.na
    nw = na + nu
    iu, im1, im2 = slice(na, nw), slice(n, n + nu), slice(n + nu, n + 2 * nu)
    H, f = st.H[bi], st.f[bi]
    # output term on (x_k, u_k), k < N: |diag(m_k)^(1/2) W (q_k - y_k)|^2
    CD = np.zeros((ny, nw))
    CD[:, :n] = qp.C
    CD[:, iu] = qp.D
    WCD = qp.W @ CD
    if qp.mask.ndim == 1:
        H[:N] += qp.mask[:, None, None] * (2.0 * WCD.T @ WCD)
        f[:N] += -2.0 * qp.mask[:, None] * ((qp.q @ qp.W.T) @ WCD)
    else:  # a weight per sample and output channel
        if rows is None:
            H[:N] += 2.0 * np.einsum("kc,ca,cb->kab", qp.mask, WCD, WCD)
        else:
            rows[bi] = np.sqrt(2.0) * WCD
        f[:N] += -2.0 * ((qp.q @ qp.W.T) * qp.mask) @ WCD
    f[:N, :n] += qp.gx
    f[:N, iu] += qp.gu
    # the input weight, split between u_j and its copies (exact: the copies equal u_j)
    R, p = qp.R, qp.p
    share = np.zeros((K, 3))  # share of u_j on stages j, j+1, j+2
    share[:N, 0] = 1.0
    if mem >= 1:
        share[:N, 1] = 1.0
    if mem >= 2:
        share[: N - 1, 2] = 1.0
    share /= np.maximum(share.sum(axis=1, keepdims=True), 1.0)
    d = np.arange(nu)
    H[:N, iu.start + d, iu.start + d] += 2.0 * share[:N, :1] * R
    f[:N, iu] += -2.0 * share[:N, :1] * R * p
    if mem >= 1:
        H[1:, n + d, n + d] += 2.0 * share[:N, 1:2] * R
        f[1:, im1] += -2.0 * share[:N, 1:2] * R * p
    if mem >= 2:
        H[2:, n + nu + d, n + nu + d] += 2.0 * share[: N - 1, 2:3] * R
        f[2:, im2] += -2.0 * share[: N - 1, 2:3] * R * p[: N - 1]
    H[N, iu.start + d, iu.start + d] += 1.0  # the dummy decision of stage N
    # telescoping term on the states (exact on the feasible set)
    rho, Pl = telescoping(qp.A, qp.B, 2.0 * share[0, 0] * R)
    if rho > 0:
        Pn = -rho * Pl  # P of the module doc
        Fx = st.F[bi, :n]  # x_{k+1} = Fx w_k + c_k
        H[:N] += 2.0 * Fx.T @ Pn @ Fx  # + (x_{k+1}' P x_{k+1}) on stage k
        H[1:N, :n, :n] -= 2.0 * Pn  # - x_k' P x_k on stages 1..N-1
        H[N, :n, :n] -= 2.0 * Pn  # - x_N' P x_N
        f[:N] += 2.0 * (qp.c @ Pn) @ Fx
    # pinned xi_0: any definite term on it is exact; make stage 0 definite
    scale0 = 1.0 + float(np.max(np.abs(H[0])))
    H[0, :na, :na] += scale0 * np.eye(na)
    f[0, :na] -= scale0 * st.xi0[bi]
    if mem >= 2 and N >= 1:  # m2 of stage 1 is u_{-1}, data: pin it as xi_0 is
        H[1, im2, im2] += scale0 * np.eye(nu)
        f[1, im2] -= scale0 * qp.u_prev[1]
    return rho


def _regularise(st: Stages, bi: int, qp: StageQP, mem: int, rho: float) -> None:
    """A zero input weight or a model that is not stable: a small regularisation of the
    factorised system only (iterative refinement solves the exact one)."""
    n, nu, _ = qp.dims
    N, iu0 = qp.N, st.na
    floor = 1e-9 * (1.0 + float(np.max(np.abs(st.H[bi]))))
    reg = st.reg[bi]
    if rho == 0:
        reg[1:, :n] = floor
    if np.any(qp.R <= 0):
        zero = np.flatnonzero(qp.R <= 0)
        reg[:N, iu0 + zero] = floor
        if mem >= 1:
            reg[1:, n + zero] = floor
        if mem >= 2:
            reg[2:, n + nu + zero] = floor


def build_stages(blocks: list[StageQP], split: bool = False) -> Stages:
    """The augmented, definite stage form of a batch of blocks of equal dimensions.

    ``split``: a weight per sample and channel is kept out of ``H``, as weighted rows
    (:attr:`Stages.weights`; only the fused Riccati kernels read them).
    """
    qp0 = blocks[0]
    n, nu, _ = qp0.dims
    N, K = qp0.N, qp0.N + 1
    mem = memory(qp0)
    na, nw = n + mem * nu, n + mem * nu + nu
    rows = _bound_rows(qp0, blocks)
    nr = sum(g.shape[0] for g in rows[0]) + rows[2].size
    bsz = len(blocks)
    st = Stages(
        H=np.zeros((bsz, K, nw, nw)), f=np.zeros((bsz, K, nw)), F=np.zeros((bsz, na, nw)),
        c=np.zeros((bsz, N, na)), xi0=np.zeros((bsz, na)),
        G=np.zeros((bsz, nr, nw)),  # the output rows may differ between blocks
        lo=np.full((bsz, K, nr), -np.inf), hi=np.full((bsz, K, nr), np.inf),
        na=na, nu=nu, reg=np.zeros((bsz, K, nw)),
    )  # fmt: skip
    wrows = None
    if split and qp0.mask.ndim == 2:
        wrows = np.zeros((bsz, qp0.dims[2], nw))
    for bi, qp in enumerate(blocks):
        _fill_rows(st, bi, qp, rows)
        _dynamics(st, bi, qp, mem)
        rho = _objective(st, bi, qp, mem, wrows)
        _regularise(st, bi, qp, mem, rho)
    if wrows is not None:
        wm = np.zeros((bsz, K, wrows.shape[1]))
        for bi, qp in enumerate(blocks):
            wm[bi, :N] = qp.mask
        st.weights = (*sparse_rows(wrows), wm)
    st.finish()
    return st


# -- products per stage (compiled on the Riccati path) ------------------------------


def g_mul(G: NDArray, w: NDArray, sp: tuple | None = None) -> NDArray:
    """``G w`` per stage: ``(b, nr, nw)`` by ``(b, K, nw)`` (compiled with ``sp``)."""
    out = np.empty(w.shape[:2] + (G.shape[1],))
    if sp is not None:
        compiled()["gmul"](sp, np.ascontiguousarray(w), out)
        return out
    for i in range(w.shape[0]):
        np.matmul(w[i], np.ascontiguousarray(G[i].T), out=out[i])
    return out


def gt_mul(G: NDArray, v: NDArray, sp: tuple | None = None) -> NDArray:
    """``G' v`` per stage."""
    out = np.empty(v.shape[:2] + (G.shape[2],))
    if sp is not None:
        compiled()["gtmul"](sp, np.ascontiguousarray(v), out)
        return out
    for i in range(v.shape[0]):
        np.matmul(v[i], G[i], out=out[i])
    return out


def h_mul(H: NDArray, w: NDArray, fast: bool = False) -> NDArray:
    """``H_k w_k`` for every stage."""
    if fast:
        out = np.empty(w.shape)
        compiled()["hmul"](H, np.ascontiguousarray(w), out)
        return out
    return (H @ w[..., None])[..., 0]


def e_mul(st: Stages, w: NDArray) -> NDArray:
    """``E w``: ``xi_0`` and ``xi_{k+1} - F w_k`` (b, K, na)."""
    if st.sparse is not None:
        out = np.empty(w.shape[:2] + (st.na,))
        compiled()["emul"](st.sparse[1], st.na, np.ascontiguousarray(w), out)
        return out
    out = w[..., : st.na].copy()
    for i in range(w.shape[0]):
        out[i, 1:] -= w[i, :-1] @ st.F[i].T
    return out


def et_mul(st: Stages, y: NDArray) -> NDArray:
    """``E' y`` (b, K, nw)."""
    if st.sparse is not None:
        out = np.empty(y.shape[:2] + (st.f.shape[2],))
        compiled()["etmul"](st.sparse[1], st.na, np.ascontiguousarray(y), out)
        return out
    out = np.zeros(y.shape[:2] + (st.f.shape[2],))
    out[..., : st.na] = y
    for i in range(y.shape[0]):
        out[i, :-1] -= y[i, 1:] @ st.F[i]
    return out


# -- the compiled Riccati factorisation (optional: numba) ------------------------------------


class Factor:
    """A factorised reduced Newton system: ``solve`` and the exact ``phi`` product."""

    st: Stages
    last: float = 0.0

    def solve(self, rw: NDArray, re: NDArray) -> tuple[NDArray, NDArray]:
        raise NotImplementedError

    def phi(self, w: NDArray) -> NDArray:
        raise NotImplementedError

    def refined(self, rw: NDArray, re: NDArray, steps: int) -> tuple[NDArray, NDArray]:
        """:meth:`solve`, refined against the exact system (regularisation removed)."""
        dw, dy = self.solve(rw, re)
        st = self.st
        self.last = 0.0
        scale = 1.0 + max(np.max(np.abs(rw)), np.max(np.abs(re)))
        prev = np.inf
        for _ in range(steps):
            ew = rw - self.phi(dw) - et_mul(st, dy)
            ee = -re - e_mul(st, dw)
            self.last = max(np.max(np.abs(ew)), np.max(np.abs(ee))) / scale
            if self.last <= 1e-13 or self.last > 0.1 * prev:
                break  # accurate, or at the rounding floor
            prev = self.last
            cw, cy = self.solve(ew, -ee)
            dw += cw
            dy += cy
        return dw, dy


def hessian_runs(H: NDArray) -> tuple[NDArray, NDArray]:
    """``H`` ``(b, K, nw, nw)`` as its distinct consecutive blocks and an index per stage.

    Most stages share one Hessian: the kernels then read a few blocks, not ``K``.
    """
    b, K = H.shape[:2]
    new = np.ones((b, K), dtype=bool)
    new[:, 1:] = np.any(H[:, 1:] != H[:, :-1], axis=(2, 3))
    idx = np.cumsum(new, axis=1) - 1
    nu_ = int(idx[:, -1].max()) + 1
    Hu = np.zeros((b, nu_) + H.shape[2:])
    for i in range(b):
        Hu[i, : int(idx[i, -1]) + 1] = H[i, new[i]]
    return Hu, np.ascontiguousarray(idx, dtype=np.int64)


def sparse_rows(M: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Row-wise nonzeros of ``M`` ``(b, r, c)``: column indices, values, row pointers."""
    b, r, _ = M.shape
    counts = np.count_nonzero(M, axis=2)  # (b, r)
    width = max(int(counts.sum(axis=1).max()), 1)
    cols = np.zeros((b, width), dtype=np.int64)
    vals = np.zeros((b, width))
    ptr = np.zeros((b, r + 1), dtype=np.int64)
    for i in range(b):
        at = 0
        for j in range(r):
            nz = np.flatnonzero(M[i, j])
            cols[i, at : at + nz.size] = nz
            vals[i, at : at + nz.size] = M[i, j, nz]
            at += nz.size
            ptr[i, j + 1] = at
    return cols, vals, ptr


def row_products(M: NDArray) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """The nonzeros of the rows' outer products ``m_r m_r'`` of ``M`` ``(b, r, c)`` as one
    list per batch: ``(i, j, r, v)``, entry ``(i, j)`` of row ``r``'s product is ``v``
    (the factor's ``sum_r sigma_r m_r m_r'`` in one loop of known length, not two nested
    loops per row: 30 % of the decoupled factor's time)."""
    b = M.shape[0]
    lists = []
    for i in range(b):
        ent = []
        for r in range(M.shape[1]):
            nz = np.flatnonzero(M[i, r])
            ent += [(a, c, r, M[i, r, a] * M[i, r, c]) for a in nz for c in nz]
        lists.append(ent)
    width = max(max(len(e) for e in lists), 1)
    ia = np.zeros((b, width), dtype=np.int64)
    ic = np.zeros((b, width), dtype=np.int64)
    ir = np.zeros((b, width), dtype=np.int64)
    v = np.zeros((b, width))
    for i, ent in enumerate(lists):
        for e, (a, c, r, x) in enumerate(ent):
            ia[i, e], ic[i, e], ir[i, e], v[i, e] = a, c, r, x
    return ia, ic, ir, v


def sparse_entries(M: NDArray) -> tuple[NDArray, NDArray, NDArray]:
    """Nonzeros of ``M`` ``(b, r, c)`` as ``(rows, cols, vals)`` padded with zeros."""
    b = M.shape[0]
    width = max(int(np.count_nonzero(M, axis=(1, 2)).max()), 1)
    ri = np.zeros((b, width), dtype=np.int64)
    ci = np.zeros((b, width), dtype=np.int64)
    vv = np.zeros((b, width))
    for i in range(b):
        r, c = np.nonzero(M[i])
        ri[i, : r.size], ci[i, : r.size], vv[i, : r.size] = r, c, M[i, r, c]
    return ri, ci, vv
