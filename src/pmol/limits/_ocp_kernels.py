"""The compiled kernels of the stage-wise interior point's Riccati path (numba, optional).

Plain Python functions over the batched stage arrays of :class:`~pmol.limits._ocp_stages.Stages`
(leading batch axis ``b``, stage axis ``K``), compiled with numba by :func:`compiled` on first
use; without numba they are never called (the Schur path, numpy and LAPACK only, is used).
Sparse matrices are passed as tuples: ``gsp = (cols, vals, row pointers)`` of the rows ``G``,
``fsp = (rows, cols, vals)`` of the dynamics ``F = [A B]``; ``work = (P, Luu, Kxi)`` is the
Riccati factor (cost-to-go, Cholesky factor of ``M_uu``, gain), reused across iterations.

Why compiled: a Python loop over 60,000 stages costs about a second per factorisation, and
numpy's batched passes over small blocks are overhead-bound (about 1 GFlop/s on 5 x 5).

Measured at N = 60,000 (the benchmark's problems, ``benchmarks/bench_limits.py``): the
interior point's vector work as kernels on preallocated buffers (numpy's temporaries cost
page faults on every iteration: up to 5 s of system time per solve), one backward and one
forward pass per direction (the right-hand side and the recovery of the slack and dual
steps fused into them), numba's numpy error model (no zero-division branch per division:
the factor 35 -> 22 ms decoupled) and the sizes as constants (:func:`specialised`: the solve
1.3-1.5 times faster). Stage helpers (``_backward_stage`` ...) are inlined: a call per
stage with arrays costs their reference counts, and so does a view of a stage
(``w[bi, k]``): the kernels index the batched arrays directly (residuals 28 -> 17 ms
decoupled). A test at run time in a stage's body can cost the whole pass its speed: the
backward pass's check for a zero dynamics residual (a loop with an early exit) made it
3.6 times slower (37 -> 10 ms decoupled without it); that case is now a ``None`` argument,
a branch numba removes when it compiles (the coupled direction 52 -> 32 ms: no read of
``P``). Per call, one kernel timed alone on a quiet core (min of repeats): decoupled
factor 16 ms, direction 16 ms, residuals 17 ms; coupled factor 80 ms, direction 32 ms,
residuals 16 ms; the generic (unspecialised) coupled factor 92 ms (103 ms before).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
from pathlib import Path

import numpy as np

__all__ = ["KERNELS", "compiled"]

KERNELS = ("add_rows", "add_product", "factor", "_backward_stage", "_forward_stage",
           "_multiplier", "backward", "solve", "gmul", "gtmul", "hmul", "emul",
           "etmul", "step", "residuals", "direction", "barrier", "centring", "affine_mu",
           "trial_length", "accumulate", "update", "band")  # fmt: skip
"""The kernels :func:`compiled` returns, in this order."""

_STATE: dict = {}


def compiled(dims: tuple[int, ...] | None = None) -> dict | None:
    """``{name: compiled kernel}`` (compiled once per process; ``None`` without numba).

    ``dims = (na, nu, nr, nz)`` (augmented state, decisions, rows per stage, nonzeros of
    ``F``): the kernels specialised to these sizes (:func:`specialised`), or the generic
    ones where that is not possible.
    """
    if dims is not None and compiled() is not None:
        return specialised(tuple(int(v) for v in dims))
    if "kernels" not in _STATE:
        try:
            import numba
        except ImportError:
            _STATE["kernels"] = None
            return None
        jit = numba.njit(cache=True, fastmath=True, nogil=True, error_model="numpy")
        space = globals()
        # replaced in the module's namespace, so that kernels calling kernels (direction
        # calls solve) find the compiled one when they are compiled
        inline = numba.njit(cache=True, fastmath=True, nogil=True, error_model="numpy",
                            inline="always")  # fmt: skip
        for name in KERNELS:
            if not hasattr(space[name], "py_func"):
                space[name] = (inline if name.startswith("_") else jit)(space[name])
        _STATE["kernels"] = {name: space[name] for name in KERNELS}
    return _STATE["kernels"]


def _cache_dir() -> Path:
    root = os.environ.get("PMOL_KERNEL_CACHE")
    if root:
        return Path(root)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "pmol" / "kernels"


def specialised(dims: tuple[int, ...]) -> dict:
    """The kernels with the stage sizes ``dims = (na, nu, nr, nz)`` as constants.

    This module's source, its size lines (marked ``# dims``) replaced by constants, is
    written once to a cache directory (``$PMOL_KERNEL_CACHE``, else ``~/.cache/pmol``) and
    imported, so that numba compiles loops of known trip counts (unrolled, vectorised) and
    caches them on disk like the generic ones. Without a writable cache: the generic ones.
    """
    key = ("special", dims)
    if key in _STATE:
        return _STATE[key]
    na, nu, nr, nz = dims
    src = Path(__file__).read_text()
    tag = hashlib.sha1(src.encode()).hexdigest()[:10]
    consts = f"na = {na}\nnu = {nu}\nnw = {na + nu}\nnr = {nr}\nnz = {nz}\n"
    lines = [ln for ln in src.splitlines() if not ln.endswith("# dims")]
    at = lines.index("import numpy as np") + 1
    text = "\n".join(lines[:at] + [consts] + lines[at:]) + "\n"
    name = f"ocp_kernels_{tag}_{na}_{nu}_{nr}_{nz}"
    path = _cache_dir() / f"{name}.py"
    try:
        if not path.exists() or path.read_text() != text:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(text)
            os.replace(tmp, path)
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module  # numba's cache finds its module by name
        spec.loader.exec_module(module)
        kernels = module.compiled()
    except OSError:
        kernels = compiled()
    _STATE[key] = kernels
    return kernels


def add_rows(M, cols, vals, ptr, weights):
    """``M += sum_r weights_r g_r g_r'`` for the sparse rows ``g_r`` (``cols, vals, ptr``)."""
    for r in range(weights.shape[0]):
        s = weights[r]
        if s == 0.0:
            continue
        for a in range(ptr[r], ptr[r + 1]):
            ca, va = cols[a], vals[a] * s
            for c in range(ptr[r], ptr[r + 1]):
                M[ca, cols[c]] += va * vals[c]


def add_product(out, w, cols, vals, ptr, weights):
    """``out += sum_r weights_r g_r (g_r' w)`` for the sparse rows ``g_r``."""
    for r in range(weights.shape[0]):
        s = weights[r]
        if s == 0.0:
            continue
        g = 0.0
        for a in range(ptr[r], ptr[r + 1]):
            g += vals[a] * w[cols[a]]
        g *= s
        for a in range(ptr[r], ptr[r + 1]):
            out[cols[a]] += vals[a] * g


def factor(hess, gpr, sigma, fsp, na_, work):
    """Riccati factor of the Newton system (backward pass); the count of floored pivots.

    ``hess = (Hu, hidx, wc, wv, wp, wm)``: the stage Hessians as their runs, plus the
    weighted output rows ``sum_c wm_kc v_c v_c'`` (sparse ``v_c``; none when ``wm`` has no
    columns), kept apart so that per-sample weights do not make every stage's block new.
    ``gpr``: the rows' outer products as one list (``row_products`` of
    :mod:`pmol.limits._ocp_stages`). Arrays are indexed directly (no views in the stage
    loop: a view costs reference counts).
    """
    Hu, hidx, Wc, Wv, Wp, Wm = hess
    Ga, Gb, Gr, Gw = gpr
    Fi, Fj, Fv = fsp
    P, Luu, Kxi = work
    b, K = hidx.shape
    na = na_  # dims
    nw = Hu.shape[2]  # dims
    nu = nw - na  # dims
    nz = Fi.shape[1]  # dims
    ng = Ga.shape[1]
    nwr = Wm.shape[2]
    N = K - 1
    PF = np.empty((na, nw))
    X = np.empty((nw, na))
    M = np.empty((nw, nw))
    bad = 0
    for bi in range(b):
        for k in range(N, -1, -1):
            h = hidx[bi, k]
            for i in range(nw):
                for j in range(nw):
                    M[i, j] = Hu[bi, h, i, j]
            # M = H_k + sum_r sigma_r g_r g_r' (+ F' P_{k+1} F below)
            for e in range(ng):
                M[Ga[bi, e], Gb[bi, e]] += Gw[bi, e] * sigma[bi, k, Gr[bi, e]]
            for r in range(nwr):  # the weighted output rows (no view of a stage: no call)
                sr = Wm[bi, k, r]
                for a in range(Wp[bi, r], Wp[bi, r + 1]):
                    ca, va = Wc[bi, a], Wv[bi, a] * sr
                    for c in range(Wp[bi, r], Wp[bi, r + 1]):
                        M[ca, Wc[bi, c]] += va * Wv[bi, c]
            if k == N:
                for i in range(na):
                    for j in range(na):
                        P[bi, k, i, j] = M[i, j]
                continue
            # X = F' P (rows of P contiguous), then PF = X'
            for j in range(nw):
                for i in range(na):
                    X[j, i] = 0.0
            for t in range(nz):
                fi, fj, fv = Fi[bi, t], Fj[bi, t], Fv[bi, t]
                for i in range(na):
                    X[fj, i] += fv * P[bi, k + 1, fi, i]
            for i in range(na):
                for j in range(nw):
                    PF[i, j] = X[j, i]
            for t in range(nz):
                fi, fj, fv = Fi[bi, t], Fj[bi, t], Fv[bi, t]
                for j in range(nw):
                    M[fj, j] += fv * PF[fi, j]
            scale = 0.0
            for i in range(nu):
                scale = max(scale, abs(M[na + i, na + i]))
            tiny = 1e-14 * scale + 1e-300
            for j in range(nu):
                d = M[na + j, na + j]
                for c in range(j):
                    d -= Luu[bi, k, j, c] * Luu[bi, k, j, c]
                if d <= tiny:
                    d = tiny
                    bad += 1
                ljj = np.sqrt(d)
                Luu[bi, k, j, j] = ljj
                for i in range(j + 1, nu):
                    v = M[na + i, na + j]
                    for c in range(j):
                        v -= Luu[bi, k, i, c] * Luu[bi, k, j, c]
                    Luu[bi, k, i, j] = v / ljj
            # Kxi = M_uu^-1 M_u,xi (rows of M_u,xi are contiguous)
            for i in range(nu):  # forward, row-wise
                inv = 1.0 / Luu[bi, k, i, i]
                for col in range(na):
                    v = M[na + i, col]
                    for c in range(i):
                        v -= Luu[bi, k, i, c] * Kxi[bi, k, c, col]
                    Kxi[bi, k, i, col] = v * inv
            for i in range(nu - 1, -1, -1):  # backward
                inv = 1.0 / Luu[bi, k, i, i]
                for col in range(na):
                    v = Kxi[bi, k, i, col]
                    for c in range(i + 1, nu):
                        v -= Luu[bi, k, c, i] * Kxi[bi, k, c, col]
                    Kxi[bi, k, i, col] = v * inv
            # P_k = M_xixi - M_xi,u Kxi (all of it, rows contiguous), then made symmetric
            for i in range(na):
                for j in range(na):
                    v = M[i, j]
                    for c in range(nu):
                        v -= M[na + c, i] * Kxi[bi, k, c, j]
                    P[bi, k, i, j] = v
            for i in range(na):
                for j in range(i):
                    v = 0.5 * (P[bi, k, i, j] + P[bi, k, j, i])
                    P[bi, k, i, j] = v
                    P[bi, k, j, i] = v
    return bad


def backward(rw, re, fsp, na_, work, scratch):
    """The backward pass of a solve of right-hand side ``rw``: ``p_k``, ``kappa_k``."""
    p = scratch[0]
    b, K = rw.shape[:2]
    na = na_  # dims
    nw = rw.shape[2]  # dims
    N = K - 1
    v = np.empty(na)
    m = np.empty(nw)
    for bi in range(b):
        for i in range(na):
            p[bi, N, i] = -rw[bi, N, i]
        for k in range(N - 1, -1, -1):
            for j in range(nw):
                m[j] = -rw[bi, k, j]
            _backward_stage(bi, k, re, fsp, work, scratch, v, m)
    return 0


def _backward_stage(bi, k, re, fsp, work, scratch, v, m):
    """One stage of the backward pass, ``m = -rw_k`` given; ``re`` ``None``: zero."""
    Fi, Fj, Fv = fsp
    P, Luu, Kxi = work
    p, kap = scratch
    na = v.shape[0]  # dims
    nu = m.shape[0] - na  # dims
    nz = Fi.shape[1]  # dims
    # re = 0 (the dynamics hold, most iterations) is None, a branch numba prunes when it
    # compiles: no read of P_{k+1} (the coupled direction 52 -> 32 ms at N = 60,000). A test
    # at run time, per stage or per pass, made the whole decoupled backward pass 2-3.6 times
    # slower (10 -> 37 ms)
    if re is None:
        for i in range(na):
            v[i] = p[bi, k + 1, i]
    else:
        for i in range(na):
            s = p[bi, k + 1, i]
            for j in range(na):
                s -= P[bi, k + 1, i, j] * re[bi, k + 1, j]
            v[i] = s
    for t in range(nz):
        m[Fj[bi, t]] += Fv[bi, t] * v[Fi[bi, t]]
    for i in range(nu):
        s = -m[na + i]
        for c in range(i):
            s -= Luu[bi, k, i, c] * kap[bi, k, c]
        kap[bi, k, i] = s / Luu[bi, k, i, i]
    for i in range(nu - 1, -1, -1):
        s = kap[bi, k, i]
        for c in range(i + 1, nu):
            s -= Luu[bi, k, c, i] * kap[bi, k, c]
        kap[bi, k, i] = s / Luu[bi, k, i, i]
    for i in range(na):
        s = m[i]
        for c in range(nu):
            s -= Kxi[bi, k, c, i] * m[na + c]
        p[bi, k, i] = s


def _forward_stage(bi, k, re, fsp, work, scratch, dw):
    """``u_k`` of stage ``k`` and the state part of stage ``k + 1`` (forward pass)."""
    Fi, Fj, Fv = fsp
    P, Luu, Kxi = work
    p, kap = scratch
    na = P.shape[2]  # dims
    nu = kap.shape[2]  # dims
    nz = Fi.shape[1]  # dims
    for i in range(nu):
        s = kap[bi, k, i]
        for j in range(na):
            s -= Kxi[bi, k, i, j] * dw[bi, k, j]
        dw[bi, k, na + i] = s
    for i in range(na):
        dw[bi, k + 1, i] = -re[bi, k + 1, i]
    for t in range(nz):
        dw[bi, k + 1, Fi[bi, t]] += Fv[bi, t] * dw[bi, k, Fj[bi, t]]


def _multiplier(bi, k, work, scratch, dw, dy):
    """``dy_k = -(p_k + P_k dw_k)``."""
    P = work[0]
    p = scratch[0]
    na = P.shape[2]  # dims
    for i in range(na):
        s = p[bi, k, i]
        for j in range(na):
            s += P[bi, k, i, j] * dw[bi, k, j]
        dy[bi, k, i] = -s


def solve(rw, re, fsp, na_, work, scratch, out, want_dy):
    """``(dw, dy)`` (into ``out``) of the factorised Newton system (backward and forward)."""
    dw, dy = out
    b, K = rw.shape[:2]
    na = na_  # dims
    nw = rw.shape[2]  # dims
    nu = nw - na  # dims
    N = K - 1
    backward(rw, re, fsp, na, work, scratch)
    for bi in range(b):
        for i in range(na):
            dw[bi, 0, i] = -re[bi, 0, i]
        for k in range(N):
            _forward_stage(bi, k, re, fsp, work, scratch, dw)
            if want_dy:
                _multiplier(bi, k, work, scratch, dw, dy)
        for i in range(nu):
            dw[bi, N, na + i] = rw[bi, N, na + i]  # the dummy decision (unit weight)
        if want_dy:
            _multiplier(bi, N, work, scratch, dw, dy)


def gmul(gsp, w, out):
    """``G w`` per stage."""
    gc, gv, gp = gsp
    b, K, _ = w.shape
    nr = out.shape[2]
    for bi in range(b):
        for k in range(K):
            wk = w[bi, k]
            for r in range(nr):
                s = 0.0
                for a in range(gp[bi, r], gp[bi, r + 1]):
                    s += gv[bi, a] * wk[gc[bi, a]]
                out[bi, k, r] = s


def gtmul(gsp, v, out):
    """``G' v`` per stage."""
    gc, gv, gp = gsp
    b, K, nr = v.shape
    out[:] = 0.0
    for bi in range(b):
        for k in range(K):
            vk = v[bi, k]
            ok = out[bi, k]
            for r in range(nr):
                x = vk[r]
                for a in range(gp[bi, r], gp[bi, r + 1]):
                    ok[gc[bi, a]] += gv[bi, a] * x


def hmul(H, w, out):
    """``H_k w_k`` per stage."""
    b, K, nw = w.shape
    for bi in range(b):
        for k in range(K):
            Hk = H[bi, k]
            wk = w[bi, k]
            for i in range(nw):
                s = 0.0
                for j in range(nw):
                    s += Hk[i, j] * wk[j]
                out[bi, k, i] = s


def emul(fsp, na, w, out):
    """``E w``."""
    fi, fj, fv = fsp
    b, K, _ = w.shape
    for bi in range(b):
        for k in range(K):
            for i in range(na):
                out[bi, k, i] = w[bi, k, i]
        for k in range(K - 1):
            wk = w[bi, k]
            on = out[bi, k + 1]
            for t in range(fi.shape[1]):
                on[fi[bi, t]] -= fv[bi, t] * wk[fj[bi, t]]


def etmul(fsp, na, y, out):
    """``E' y``."""
    fi, fj, fv = fsp
    b, K, _ = y.shape
    out[:] = 0.0
    for bi in range(b):
        for k in range(K):
            for i in range(na):
                out[bi, k, i] = y[bi, k, i]
        for k in range(K - 1):
            yn = y[bi, k + 1]
            ok = out[bi, k]
            for t in range(fi.shape[1]):
                ok[fj[bi, t]] -= fv[bi, t] * yn[fi[bi, t]]


def step(v, dv, mask):
    """Largest step in ``(0, 1]`` keeping ``v + a dv >= 0`` where ``mask``."""
    a = 1.0
    vf, df, mf = v.ravel(), dv.ravel(), mask.ravel()
    for i in range(vf.size):
        if mf[i] and df[i] < 0.0:
            r = -vf[i] / df[i]
            if r < a:
                a = r
    return a


def residuals(hess, gsp, fsp, na_, prim, bnd, out):
    """The residuals (into ``out``), their norms, the gap, the objective and Farkas' beta.

    Arrays indexed directly, no views of a stage (``w[bi, k]``): a view per stage costs
    its reference counts."""
    Hu, hidx, f, Wc, Wv, Wp, Wm = hess
    gc, gv, gp = gsp
    fi, fj, fv = fsp
    w, y, sl, sh, zl, zh = prim
    lo, hi, ml, mh, ev = bnd
    rl, rh, re, rd = out
    b, K = w.shape[:2]
    na = na_  # dims
    nw = w.shape[2]  # dims
    nr = sl.shape[2]  # dims
    nz = fi.shape[1]  # dims
    nwr = Wm.shape[2]
    m_re = m_rl = m_rh = m_rd = m_lin = m_dual = 0.0
    gap = pobj = beta = 0.0
    dual = np.zeros(nw)
    for bi in range(b):
        for k in range(K):
            h = hidx[bi, k]
            # lin = H w + f (+ the weighted output rows), and the objective
            for i in range(nw):
                s = f[bi, k, i]
                for j in range(nw):
                    s += Hu[bi, h, i, j] * w[bi, k, j]
                rd[bi, k, i] = s
            for r in range(nwr):
                g = 0.0
                for a in range(Wp[bi, r], Wp[bi, r + 1]):
                    g += Wv[bi, a] * w[bi, k, Wc[bi, a]]
                g *= Wm[bi, k, r]
                for a in range(Wp[bi, r], Wp[bi, r + 1]):
                    rd[bi, k, Wc[bi, a]] += Wv[bi, a] * g
            for i in range(nw):
                wi, fi_ = w[bi, k, i], f[bi, k, i]
                pobj += 0.5 * wi * (rd[bi, k, i] - fi_) + fi_ * wi
                m_lin = max(m_lin, abs(rd[bi, k, i]))
            # dual = E' y + G' (zh - zl)
            for i in range(nw):
                dual[i] = 0.0
            for i in range(na):
                dual[i] = y[bi, k, i]
            if k < K - 1:
                for t in range(nz):
                    dual[fj[bi, t]] -= fv[bi, t] * y[bi, k + 1, fi[bi, t]]
            for r in range(nr):
                g = 0.0
                for a in range(gp[bi, r], gp[bi, r + 1]):
                    g += gv[bi, a] * w[bi, k, gc[bi, a]]
                zz = zh[bi, k, r] - zl[bi, k, r]
                for a in range(gp[bi, r], gp[bi, r + 1]):
                    dual[gc[bi, a]] += gv[bi, a] * zz
                if ml[bi, k, r]:
                    v = g - sl[bi, k, r] - lo[bi, k, r]
                    rl[bi, k, r] = v
                    m_rl = max(m_rl, abs(v))
                    gap += sl[bi, k, r] * zl[bi, k, r]
                    beta += lo[bi, k, r] * zl[bi, k, r]
                else:
                    rl[bi, k, r] = 0.0
                if mh[bi, k, r]:
                    v = g + sh[bi, k, r] - hi[bi, k, r]
                    rh[bi, k, r] = v
                    m_rh = max(m_rh, abs(v))
                    gap += sh[bi, k, r] * zh[bi, k, r]
                    beta -= hi[bi, k, r] * zh[bi, k, r]
                else:
                    rh[bi, k, r] = 0.0
            for i in range(nw):
                m_dual = max(m_dual, abs(dual[i]))
                v = rd[bi, k, i] + dual[i]
                rd[bi, k, i] = v
                m_rd = max(m_rd, abs(v))
            # re = E w - e
            for i in range(na):
                re[bi, k, i] = w[bi, k, i] - ev[bi, k, i]
                beta -= ev[bi, k, i] * y[bi, k, i]
            if k > 0:
                for t in range(nz):
                    re[bi, k, fi[bi, t]] -= fv[bi, t] * w[bi, k - 1, fj[bi, t]]
            for i in range(na):
                m_re = max(m_re, abs(re[bi, k, i]))
    return m_re, m_rl, m_rh, m_rd, m_lin, m_dual, gap, pobj, beta


def direction(gsp, fsp, na_, work, scratch, masks, prim, res, out, want_dy, re_p, inv):
    """A Newton direction (into ``out``) and its primal and dual step lengths.

    One backward pass (the right-hand side of each stage formed on the way) and one
    forward pass (each stage's slack and dual steps recovered on the way). ``re_p``: ``re``
    of ``res``, or ``None`` where it is zero (:func:`_backward_stage`); ``inv``: the slacks'
    inverses (:func:`barrier`).
    """
    gc, gv, gp = gsp
    ml, mh = masks
    sl, sh, zl, zh = prim
    il, ih = inv
    rd, re, rl, rh, rcl, rch = res
    dw, dy, dsl, dsh, dzl, dzh = out
    p, kap = scratch
    b, K = rd.shape[:2]
    na = na_  # dims
    nw = rd.shape[2]  # dims
    nu = nw - na  # dims
    nr = sl.shape[2]  # dims
    N = K - 1
    v = np.empty(na)
    m = np.empty(nw)
    for bi in range(b):
        for k in range(N, -1, -1):
            for i in range(nw):
                m[i] = rd[bi, k, i]  # m = -rw, rw = -rd + G' v
            for r in range(nr):
                x = 0.0
                if ml[bi, k, r]:
                    x -= (rcl[bi, k, r] + zl[bi, k, r] * rl[bi, k, r]) * il[bi, k, r]
                if mh[bi, k, r]:
                    x += (rch[bi, k, r] - zh[bi, k, r] * rh[bi, k, r]) * ih[bi, k, r]
                if x != 0.0:
                    for a in range(gp[bi, r], gp[bi, r + 1]):
                        m[gc[bi, a]] -= gv[bi, a] * x
            if k == N:
                for i in range(na):
                    p[bi, N, i] = m[i]
                for i in range(nu):
                    dw[bi, N, na + i] = -m[na + i]  # the dummy decision (unit weight)
            else:
                _backward_stage(bi, k, re_p, fsp, work, scratch, v, m)
    a_p = 1.0
    a_d = 1.0
    for bi in range(b):
        for i in range(na):
            dw[bi, 0, i] = -re[bi, 0, i]
        for k in range(K):
            if k < N:
                _forward_stage(bi, k, re, fsp, work, scratch, dw)
            if want_dy:
                _multiplier(bi, k, work, scratch, dw, dy)
            for r in range(nr):
                g = 0.0
                for a in range(gp[bi, r], gp[bi, r + 1]):
                    g += gv[bi, a] * dw[bi, k, gc[bi, a]]
                # a step ratio is divided out only where it shortens the step
                if ml[bi, k, r]:
                    s_, z_ = sl[bi, k, r], zl[bi, k, r]
                    ds = g + rl[bi, k, r]
                    dz = (-rcl[bi, k, r] - z_ * ds) * il[bi, k, r]
                    dsl[bi, k, r], dzl[bi, k, r] = ds, dz
                    if ds * a_p < -s_:
                        a_p = -s_ / ds
                    if dz * a_d < -z_:
                        a_d = -z_ / dz
                else:
                    dsl[bi, k, r] = dzl[bi, k, r] = 0.0
                if mh[bi, k, r]:
                    s_, z_ = sh[bi, k, r], zh[bi, k, r]
                    ds = -rh[bi, k, r] - g
                    dz = (-rch[bi, k, r] - z_ * ds) * ih[bi, k, r]
                    dsh[bi, k, r], dzh[bi, k, r] = ds, dz
                    if ds * a_p < -s_:
                        a_p = -s_ / ds
                    if dz * a_d < -z_:
                        a_d = -z_ / dz
                else:
                    dsh[bi, k, r] = dzh[bi, k, r] = 0.0
    return a_p, a_d


# -- the interior point's vector work, fused (no numpy temporaries per iteration) ------------


def barrier(masks, prim, out, inv):
    """``out = ml zl / sl + mh zh / sh`` (the barrier weights of the rows) and ``inv = (ml /
    sl, mh / sh)`` (the directions multiply by them: no division per row and direction)."""
    ml, mh = masks[0].ravel(), masks[1].ravel()
    sl, sh, zl, zh = prim[0].ravel(), prim[1].ravel(), prim[2].ravel(), prim[3].ravel()
    il, ih = inv[0].ravel(), inv[1].ravel()
    o = out.ravel()
    for i in range(o.size):
        v = 0.0
        il[i] = ih[i] = 0.0
        if ml[i]:
            il[i] = 1.0 / sl[i]
            v += zl[i] * il[i]
        if mh[i]:
            ih[i] = 1.0 / sh[i]
            v += zh[i] * ih[i]
        o[i] = v


def centring(masks, prim, d, target, second, out):
    """``rc = m (s z - target)`` (``+ ds dz`` if ``second``) for both sides, into ``out``."""
    for side in range(2):
        m = masks[side].ravel()
        s, z = prim[side].ravel(), prim[2 + side].ravel()
        ds, dz = d[2 + side].ravel(), d[4 + side].ravel()
        o = out[side].ravel()
        for i in range(o.size):
            if m[i]:
                v = s[i] * z[i] - target
                if second:
                    v += ds[i] * dz[i]
                o[i] = v
            else:
                o[i] = 0.0


def affine_mu(masks, prim, d, a_p, a_d):
    """``sum m (s + a_p ds) (z + a_d dz)`` over both sides."""
    tot = 0.0
    for side in range(2):
        m = masks[side].ravel()
        s, z = prim[side].ravel(), prim[2 + side].ravel()
        ds, dz = d[2 + side].ravel(), d[4 + side].ravel()
        for i in range(m.size):
            if m[i]:
                tot += (s[i] + a_p * ds[i]) * (z[i] + a_d * dz[i])
    return tot


def band(masks, prim, d, at, target, out):
    """Gondzio's targets: ``-m max(clip(v, 0.1 t, 10 t) - v, -10 t)`` at the trial point."""
    for side in range(2):
        m = masks[side].ravel()
        s, z = prim[side].ravel(), prim[2 + side].ravel()
        ds, dz = d[2 + side].ravel(), d[4 + side].ravel()
        o = out[side].ravel()
        for i in range(o.size):
            if m[i]:
                v = (s[i] + at * ds[i]) * (z[i] + at * dz[i])
                t = min(max(v, 0.1 * target), 10.0 * target) - v
                o[i] = -max(t, -10.0 * target)
            else:
                o[i] = 0.0


def trial_length(masks, prim, d, c):
    """The common primal-dual step length of the direction ``d + c``."""
    a = 1.0
    for side in range(2):
        m = masks[side].ravel()
        for part in range(2):  # slack, then dual
            v = prim[2 * part + side].ravel()
            x, y = d[2 + 2 * part + side].ravel(), c[2 + 2 * part + side].ravel()
            for i in range(m.size):
                if m[i]:
                    dv = x[i] + y[i]
                    if dv < 0.0:
                        a = min(a, -v[i] / dv)
    return a


def accumulate(d, c):
    """``d += c`` for every part of a direction."""
    for j in range(len(d)):
        x, y = d[j].ravel(), c[j].ravel()
        for i in range(x.size):
            x[i] += y[i]


def update(state, d, a, masks):
    """The step in place: ``v += a dv``; slacks of absent rows 1, their duals 0."""
    for j in range(2):
        x, y = state[j].ravel(), d[j].ravel()
        for i in range(x.size):
            x[i] += a * y[i]
    for side in range(2):
        m = masks[side].ravel()
        s, z = state[2 + side].ravel(), state[4 + side].ravel()
        ds, dz = d[2 + side].ravel(), d[4 + side].ravel()
        for i in range(m.size):
            if m[i]:
                s[i] += a * ds[i]
                z[i] += a * dz[i]
            else:
                s[i] = 1.0
                z[i] = 0.0
