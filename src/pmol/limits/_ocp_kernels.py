"""The compiled kernels of the stage-wise interior point's Riccati path (numba, optional).

Plain Python functions over the batched stage arrays of :class:`~pmol.limits._ocp_stages.Stages`
(leading batch axis ``b``, stage axis ``K``), compiled with numba by :func:`compiled` on first
use; without numba they are never called (the Schur path, numpy and LAPACK only, is used).
Sparse matrices are passed as tuples: ``gsp = (cols, vals, row pointers)`` of the rows ``G``,
``fsp = (rows, cols, vals)`` of the dynamics ``F = [A B]``; ``work = (P, Luu, Kxi)`` is the
Riccati factor (cost-to-go, Cholesky factor of ``M_uu``, gain), reused across iterations.

Why compiled: a Python loop over 60,000 stages costs about a second per factorisation, and
numpy's batched passes over small blocks are overhead-bound (about 1 GFlop/s on 5 x 5).
"""

from __future__ import annotations

import numpy as np

__all__ = ["KERNELS", "compiled"]

KERNELS = ("add_rows", "add_product", "factor", "solve", "gmul", "gtmul", "hmul", "emul",
           "etmul", "step", "residuals", "direction")  # fmt: skip
"""The kernels :func:`compiled` returns, in this order."""

_STATE: dict = {}


def compiled() -> dict | None:
    """``{name: compiled kernel}`` (compiled once per process; ``None`` without numba)."""
    if "kernels" not in _STATE:
        try:
            import numba
        except ImportError:
            _STATE["kernels"] = None
            return None
        jit = numba.njit(cache=True, fastmath=True, nogil=True)
        space = globals()
        # replaced in the module's namespace, so that kernels calling kernels (direction
        # calls solve) find the compiled one when they are compiled
        for name in KERNELS:
            if not hasattr(space[name], "py_func"):
                space[name] = jit(space[name])
        _STATE["kernels"] = {name: space[name] for name in KERNELS}
    return _STATE["kernels"]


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


def factor(hess, gsp, sigma, fsp, na, work):
    """Riccati factor of the Newton system (backward pass); the count of floored pivots.

    ``hess = (Hu, hidx, wc, wv, wp, wm)``: the stage Hessians as their runs, plus the
    weighted output rows ``sum_c wm_kc v_c v_c'`` (sparse ``v_c``; none when ``wm`` has no
    columns), kept apart so that per-sample weights do not make every stage's block new.
    """
    Hu, hidx, Wc, Wv, Wp, Wm = hess
    Gc, Gv, Gp = gsp
    Fi, Fj, Fv = fsp
    P, Luu, Kxi = work
    b, K = hidx.shape
    nw = Hu.shape[2]
    nu = nw - na
    N = K - 1
    PF = np.empty((na, nw))
    M = np.empty((nw, nw))
    bad = 0
    nz = Fi.shape[1]
    for bi in range(b):
        fi_, fj_, fv_ = Fi[bi], Fj[bi], Fv[bi]
        gc, gv, gp = Gc[bi], Gv[bi], Gp[bi]
        for k in range(N, -1, -1):
            Hk = Hu[bi, hidx[bi, k]]
            sk = sigma[bi, k]
            # M = H_k + sum_r sigma_r g_r g_r' (+ F' P_{k+1} F below)
            M[:, :] = Hk
            add_rows(M, gc, gv, gp, sk)
            add_rows(M, Wc[bi], Wv[bi], Wp[bi], Wm[bi, k])
            Pk = P[bi, k]
            if k == N:
                Pk[:, :] = M[:na, :na]
                continue
            Pn = P[bi, k + 1]
            PF[:, :] = 0.0
            for t in range(nz):
                fi, fj, fv = fi_[t], fj_[t], fv_[t]
                if fv != 0.0:
                    for i in range(na):
                        PF[i, fj] += Pn[fi, i] * fv  # P symmetric: row fi
            for t in range(nz):
                fi, fj, fv = fi_[t], fj_[t], fv_[t]
                if fv != 0.0:
                    for j in range(nw):
                        M[fj, j] += fv * PF[fi, j]
            L = Luu[bi, k]
            Kx = Kxi[bi, k]
            scale = 0.0
            for i in range(nu):
                scale = max(scale, abs(M[na + i, na + i]))
            tiny = 1e-14 * scale + 1e-300
            for j in range(nu):
                d = M[na + j, na + j]
                for c in range(j):
                    d -= L[j, c] * L[j, c]
                if d <= tiny:
                    d = tiny
                    bad += 1
                ljj = np.sqrt(d)
                L[j, j] = ljj
                for i in range(j + 1, nu):
                    v = M[na + i, na + j]
                    for c in range(j):
                        v -= L[i, c] * L[j, c]
                    L[i, j] = v / ljj
            # Kxi = M_uu^-1 M_u,xi (rows of M_u,xi are contiguous)
            for i in range(nu):
                for col in range(na):
                    Kx[i, col] = M[na + i, col]
            for i in range(nu):  # forward, row-wise
                for c in range(i):
                    lic = L[i, c]
                    for col in range(na):
                        Kx[i, col] -= lic * Kx[c, col]
                inv = 1.0 / L[i, i]
                for col in range(na):
                    Kx[i, col] *= inv
            for i in range(nu - 1, -1, -1):  # backward
                for c in range(i + 1, nu):
                    lci = L[c, i]
                    for col in range(na):
                        Kx[i, col] -= lci * Kx[c, col]
                inv = 1.0 / L[i, i]
                for col in range(na):
                    Kx[i, col] *= inv
            # P_k = M_xixi - M_xi,u Kxi
            for i in range(na):
                for j in range(na):
                    Pk[i, j] = M[i, j]
            for c in range(nu):
                for i in range(na):
                    mic = M[i, na + c]
                    for j in range(na):
                        Pk[i, j] -= mic * Kx[c, j]
            for i in range(na):  # symmetrise
                for j in range(i):
                    v = 0.5 * (Pk[i, j] + Pk[j, i])
                    Pk[i, j] = v
                    Pk[j, i] = v
    return bad


def solve(rw, re, fsp, na, work, dw, dy, want_dy):
    """``(dw, dy)`` of the factorised Newton system (backward and forward passes)."""
    Fi, Fj, Fv = fsp
    P, Luu, Kxi = work
    b, K, nw = rw.shape
    nu = nw - na
    N = K - 1
    p = np.empty((K, na))
    kap = np.empty((K, nu))
    v = np.empty(na)
    m = np.empty(nw)
    nz = Fi.shape[1]
    for bi in range(b):
        fi_, fj_, fv_ = Fi[bi], Fj[bi], Fv[bi]
        for i in range(na):
            p[N, i] = -rw[bi, N, i]
        for k in range(N - 1, -1, -1):
            Pn = P[bi, k + 1]
            rn = re[bi, k + 1]
            pn = p[k + 1]
            zero = True
            for j in range(na):
                if rn[j] != 0.0:
                    zero = False
                    break
            if zero:  # the dynamics hold: no P_{k+1} d term
                for i in range(na):
                    v[i] = pn[i]
            else:
                for i in range(na):
                    s = pn[i]
                    Pi = Pn[i]
                    for j in range(na):
                        s -= Pi[j] * rn[j]
                    v[i] = s
            rk = rw[bi, k]
            for j in range(nw):
                m[j] = -rk[j]
            for t in range(nz):
                m[fj_[t]] += fv_[t] * v[fi_[t]]
            L = Luu[bi, k]
            Kx = Kxi[bi, k]
            ka = kap[k]
            for i in range(nu):
                s = -m[na + i]
                for c in range(i):
                    s -= L[i, c] * ka[c]
                ka[i] = s / L[i, i]
            for i in range(nu - 1, -1, -1):
                s = ka[i]
                for c in range(i + 1, nu):
                    s -= L[c, i] * ka[c]
                ka[i] = s / L[i, i]
            pk = p[k]
            for i in range(na):
                pk[i] = m[i]
            for c in range(nu):
                mc = m[na + c]
                Kc = Kx[c]
                for i in range(na):
                    pk[i] -= Kc[i] * mc
        dwb, dyb, reb = dw[bi], dy[bi], re[bi]
        for i in range(na):
            dwb[0, i] = -reb[0, i]
        for k in range(N):
            Kx = Kxi[bi, k]
            wk = dwb[k]
            for i in range(nu):
                s = kap[k, i]
                Ki = Kx[i]
                for j in range(na):
                    s -= Ki[j] * wk[j]
                wk[na + i] = s
            wn = dwb[k + 1]
            for i in range(na):
                wn[i] = -reb[k + 1, i]
            for t in range(nz):
                wn[fi_[t]] += fv_[t] * wk[fj_[t]]
        for i in range(nu):
            dwb[N, na + i] = rw[bi, N, na + i]  # the dummy decision (unit weight)
        if not want_dy:
            continue
        for k in range(K):
            Pk = P[bi, k]
            wk = dwb[k]
            pk = p[k]
            yk = dyb[k]
            for i in range(na):
                s = pk[i]
                Pi = Pk[i]
                for j in range(na):
                    s += Pi[j] * wk[j]
                yk[i] = -s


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


def residuals(hess, gsp, fsp, na, prim, bnd, out):
    """The residuals (into ``out``), their norms, the gap, the objective and Farkas' beta."""
    Hu, hidx, f, Wc, Wv, Wp, Wm = hess
    gc, gv, gp = gsp
    fi, fj, fv = fsp
    w, y, sl, sh, zl, zh = prim
    lo, hi, ml, mh, ev = bnd
    rl, rh, re, rd = out
    b, K, nw = w.shape
    nr = sl.shape[2]
    m_re = m_rl = m_rh = m_rd = m_lin = m_dual = 0.0
    gap = pobj = beta = 0.0
    dual = np.zeros(nw)
    for bi in range(b):
        for k in range(K):
            wk, yk = w[bi, k], y[bi, k]
            rdk = rd[bi, k]
            Hk = Hu[bi, hidx[bi, k]]
            # lin = H w + f (+ the weighted output rows), and the objective
            for i in range(nw):
                s = f[bi, k, i]
                for j in range(nw):
                    s += Hk[i, j] * wk[j]
                rdk[i] = s
            add_product(rdk, wk, Wc[bi], Wv[bi], Wp[bi], Wm[bi, k])
            for i in range(nw):
                pobj += 0.5 * wk[i] * (rdk[i] - f[bi, k, i]) + f[bi, k, i] * wk[i]
                m_lin = max(m_lin, abs(rdk[i]))
            # dual = E' y + G' (zh - zl)
            dual[:] = 0.0
            for i in range(na):
                dual[i] += yk[i]
            if k < K - 1:
                yn = y[bi, k + 1]
                for t in range(fi.shape[1]):
                    dual[fj[bi, t]] -= fv[bi, t] * yn[fi[bi, t]]
            for r in range(nr):
                g = 0.0
                for a in range(gp[bi, r], gp[bi, r + 1]):
                    g += gv[bi, a] * wk[gc[bi, a]]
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
                rdk[i] += dual[i]
                m_rd = max(m_rd, abs(rdk[i]))
            # re = E w - e
            rek = re[bi, k]
            for i in range(na):
                rek[i] = wk[i] - ev[bi, k, i]
                beta -= ev[bi, k, i] * yk[i]
            if k > 0:
                wp = w[bi, k - 1]
                for t in range(fi.shape[1]):
                    rek[fi[bi, t]] -= fv[bi, t] * wp[fj[bi, t]]
            for i in range(na):
                m_re = max(m_re, abs(rek[i]))
    return m_re, m_rl, m_rh, m_rd, m_lin, m_dual, gap, pobj, beta


def direction(gsp, fsp, na, work, masks, prim, res, rw, out, want_dy):
    """A Newton direction (into ``out``) and its primal and dual step lengths."""
    gc, gv, gp = gsp
    ml, mh = masks
    sl, sh, zl, zh = prim
    rd, re, rl, rh, rcl, rch = res
    dw, dy, dsl, dsh, dzl, dzh = out
    b, K, nw = rd.shape
    nr = sl.shape[2]
    for bi in range(b):
        for k in range(K):
            rwk = rw[bi, k]
            for i in range(nw):
                rwk[i] = -rd[bi, k, i]
            for r in range(nr):
                v = 0.0
                if ml[bi, k, r]:
                    v -= (rcl[bi, k, r] + zl[bi, k, r] * rl[bi, k, r]) / sl[bi, k, r]
                if mh[bi, k, r]:
                    v += (rch[bi, k, r] - zh[bi, k, r] * rh[bi, k, r]) / sh[bi, k, r]
                if v != 0.0:
                    for a in range(gp[bi, r], gp[bi, r + 1]):
                        rwk[gc[bi, a]] += gv[bi, a] * v
    solve(rw, re, fsp, na, work, dw, dy, want_dy)
    a_p = 1.0
    a_d = 1.0
    for bi in range(b):
        for k in range(K):
            dwk = dw[bi, k]
            for r in range(nr):
                g = 0.0
                for a in range(gp[bi, r], gp[bi, r + 1]):
                    g += gv[bi, a] * dwk[gc[bi, a]]
                if ml[bi, k, r]:
                    ds = g + rl[bi, k, r]
                    dz = (-rcl[bi, k, r] - zl[bi, k, r] * ds) / sl[bi, k, r]
                    dsl[bi, k, r], dzl[bi, k, r] = ds, dz
                    if ds < 0.0:
                        a_p = min(a_p, -sl[bi, k, r] / ds)
                    if dz < 0.0:
                        a_d = min(a_d, -zl[bi, k, r] / dz)
                else:
                    dsl[bi, k, r] = dzl[bi, k, r] = 0.0
                if mh[bi, k, r]:
                    ds = -rh[bi, k, r] - g
                    dz = (-rch[bi, k, r] - zh[bi, k, r] * ds) / sh[bi, k, r]
                    dsh[bi, k, r], dzh[bi, k, r] = ds, dz
                    if ds < 0.0:
                        a_p = min(a_p, -sh[bi, k, r] / ds)
                    if dz < 0.0:
                        a_d = min(a_d, -zh[bi, k, r] / dz)
                else:
                    dsh[bi, k, r] = dzh[bi, k, r] = 0.0
    return a_p, a_d
