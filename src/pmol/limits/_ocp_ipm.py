"""Mehrotra's predictor-corrector interior point on the stage form (:func:`ipm`).

The method and its tolerances are in the module doc of :mod:`pmol.limits._ocp`: one
Gondzio centrality corrector per iteration, the Newton system by a Riccati recursion
(:class:`~pmol.limits._ocp_factor.RiccatiFactor`, compiled; residuals and directions then
fused into compiled kernels too) or by the Schur complement
(:class:`~pmol.limits._ocp_factor.SchurFactor`, numpy and LAPACK), infeasibility by a
Farkas certificate on the iterates' multipliers, a stall test and an iteration limit.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError
from pmol.limits._ocp_factor import RiccatiFactor, SchurFactor
from pmol.limits._ocp_kernels import compiled
from pmol.limits._ocp_stages import (
    Stages,
    e_mul,
    et_mul,
    g_mul,
    gt_mul,
    h_mul,
    hessian_runs,
    sparse_entries,
    sparse_rows,
)

__all__ = ["ipm", "step_length", "resolve_backend", "STALLED_FARKAS", "POLISH_FEW"]

POLISH_FEW, POLISH_FEW_ROWS = 0.01, 5
"""The polish changes at most this fraction of its active rows (or this many rows): more
rows broken or wrong-signed mean the interior point's active rows are not near the
optimum's, and the polish would be refused (measured on the benchmark's limits QPs, N =
3,000 and 60,000: 14-26 % of the rows broken after the first step, refused every time).
It is not started where more rows than that are unsettled (slack and multiplier within a
factor 100 of each other): 4-11 % of the active rows on the benchmark's QPs (N = 1,000
and 3,000), none on the tests' problems, where it is accepted."""

STALLED_FARKAS = 1e-6
"""Farkas tolerance of a run that stalls: the Schur path's multipliers, computed from the
normal equations, reach the certificate only to about 1e-9 relative (``eps_infeasible``)
while they grow without bound; a stall on such a ray is infeasibility, not rounding."""


def step_length(v: NDArray, dv: NDArray, mask: NDArray) -> float:
    """Largest step in ``(0, 1]`` that keeps ``v + a dv >= 0`` where ``mask``."""
    kernels = compiled()
    if kernels is not None:
        return float(kernels["step"](v, dv, mask))
    neg = mask & (dv < 0)
    if not neg.any():
        return 1.0
    return float(min(1.0, np.min(-v[neg] / dv[neg])))


def resolve_backend(backend: str) -> str:
    """``"riccati"`` or ``"schur"`` for the option ``backend`` (``"auto"``: riccati with numba)."""
    if backend not in ("auto", "riccati", "schur"):
        raise InputError("solver_options backend", "'auto', 'riccati' or 'schur'", backend)
    if backend == "auto":
        return "riccati" if compiled() is not None else "schur"
    if backend == "riccati" and compiled() is None:
        raise InputError(
            "solver_options backend", "'schur' or 'auto' (numba is not installed)", backend
        )
    return backend


@dataclass
class _Run:
    """What every iteration of one interior point shares."""

    st: Stages
    opts: Mapping[str, Any]
    backend: str
    refine: int
    ml: NDArray
    mh: NDArray
    lo: NDArray
    hi: NDArray
    e_vec: NDArray
    m_tot: int
    scale_p: float
    scale_d: float
    fused: bool
    sp: tuple | None = None
    buffers: tuple | None = None  # (rl, rh, re, rd, rw) of the fused kernels
    dirs: tuple | None = None  # the fused path's directions: predictor, corrector, Gondzio
    spare: tuple | None = None  # (rcl, rch, sigma, zero rd, zero re, zero rl) of the fused path
    inv: tuple | None = None  # the slacks' inverses (ml / sl, mh / sh) of the fused path

    def factor(self, sigma: NDArray):
        kind = RiccatiFactor if self.backend == "riccati" else SchurFactor
        return kind(self.st, sigma)

    def gmul(self, w: NDArray) -> NDArray:
        return g_mul(self.st.G, w, self.sp)

    def gtmul(self, v: NDArray) -> NDArray:
        return gt_mul(self.st.G, v, self.sp)


def _setup(st: Stages, opts: Mapping[str, Any]) -> _Run:
    b, K, nw = st.f.shape
    ml, mh = np.isfinite(st.lo), np.isfinite(st.hi)
    lo = np.where(ml, st.lo, 0.0)
    hi = np.where(mh, st.hi, 0.0)
    e_vec = np.zeros((b, K, st.na))
    e_vec[:, 0] = st.xi0
    e_vec[:, 1:] = st.c
    scale_p = 1.0 + max(np.max(np.abs(e_vec)), np.max(np.abs(lo)), np.max(np.abs(hi)))
    backend = resolve_backend(opts["backend"])
    refine = opts["refine"]
    refine = (0 if backend == "riccati" else 2) if refine is None else int(refine)
    run = _Run(
        st, opts, backend, refine, ml, mh, lo, hi, e_vec, max(int(ml.sum() + mh.sum()), 1),
        scale_p, 1.0 + float(np.max(np.abs(st.f))), backend == "riccati" and refine == 0,
    )  # fmt: skip
    if backend == "riccati":
        st.sparse = (sparse_rows(st.G), sparse_entries(st.F))
        st.runs = hessian_runs(st.H)
        run.sp = st.sparse[0]
        dims = (st.na, nw - st.na, st.G.shape[1], st.sparse[1][0].shape[1])
        st.kernels = compiled(dims if b * K >= int(opts["specialise"]) else None)
    if run.fused:
        run.buffers = (np.zeros(st.lo.shape), np.zeros(st.lo.shape), np.zeros((b, K, st.na)),
                       np.zeros((b, K, nw)), np.zeros((b, K, nw)))  # fmt: skip
        aff, d = (
            (np.zeros((b, K, nw)), np.zeros((b, K, st.na)))
            + tuple(np.zeros(st.lo.shape) for _ in range(4))
            for _ in range(2)
        )
        # Gondzio's correction in the predictor's buffers (not read after the corrector's
        # targets are formed): less memory to touch first (page faults, module doc)
        run.dirs = (aff, d, aff)
        rows = tuple(np.zeros(st.lo.shape) for _ in range(4))
        run.spare = (*rows[:3], np.zeros((b, K, nw)), np.zeros((b, K, st.na)), rows[3])
        run.inv = (np.zeros(st.lo.shape), np.zeros(st.lo.shape))
    return run


def _residuals(run: _Run, state: tuple) -> tuple:
    """``(rl, rh, re, rd)`` and ``(m_re, m_rl, m_rh, m_rd, m_lin, m_dual, gap, pobj, beta)``."""
    st, ml, mh, lo, hi, e_vec = run.st, run.ml, run.mh, run.lo, run.hi, run.e_vec
    w, y, sl, sh, zl, zh = state
    if run.fused:
        rl, rh, re, rd, _ = run.buffers
        norms = st.kernels["residuals"](
            (*st.runs, st.f, *st.weights), run.sp, st.sparse[1], st.na, state,
            (lo, hi, ml, mh, e_vec),
            (rl, rh, re, rd),
        )  # fmt: skip
        re[np.abs(re) <= 1e-15 * run.scale_p] = 0.0  # dynamics at rounding: no correction
        return (rl, rh, re, rd), norms
    gw = run.gmul(w)
    rl = ml * (gw - sl - lo)
    rh = mh * (gw + sh - hi)
    re = e_mul(st, w) - e_vec
    lin = h_mul(st.H, w, run.sp is not None) + st.f
    dual = et_mul(st, y) + run.gtmul(zh - zl)
    rd = lin + dual
    gap = float(np.sum(sl * zl * ml) + np.sum(sh * zh * mh))
    pobj = float(0.5 * np.sum(w * (lin - st.f)) + np.sum(st.f * w))
    beta = float(-np.sum(e_vec * y) + np.sum(lo * zl * ml) - np.sum(hi * zh * mh))
    norms = (np.max(np.abs(re)), np.max(np.abs(rl)), np.max(np.abs(rh)), np.max(np.abs(rd)),
             np.max(np.abs(lin)), np.max(np.abs(dual)), gap, pobj, beta)  # fmt: skip
    return (rl, rh, re, rd), norms


def _direction(run: _Run, nt, state: tuple, res: tuple, want_dy: bool = True) -> tuple:
    """``(dw, dy, dsl, dsh, dzl, dzh)`` for the complementarity targets ``rcl, rch``."""
    _, _, sl, sh, zl, zh = state
    rcl, rch, rd, re, rl, rh = res
    ml, mh, st = run.ml, run.mh, run.st
    if run.fused:
        b, K, nw = st.f.shape
        out = (np.empty((b, K, nw)), np.empty((b, K, st.na))) + tuple(
            np.empty(sl.shape) for _ in range(4)
        )
        st.kernels["direction"](
            run.sp, st.sparse[1], st.na, st.work, st.scratch, (ml, mh), (sl, sh, zl, zh),
            (rd, re, rl, rh, rcl, rch), out, want_dy, re if re.any() else None,
            (np.where(ml, 1.0 / sl, 0.0), np.where(mh, 1.0 / sh, 0.0)),
        )  # fmt: skip
        return out
    rw = -rd - run.gtmul(ml * (rcl + zl * rl) / sl) + run.gtmul(mh * (rch - zh * rh) / sh)
    dw, dy = nt.refined(rw, re, run.refine)
    gdw = run.gmul(dw)
    dsl = ml * (gdw + rl)
    dsh = mh * (-rh - gdw)
    dzl = ml * (-rcl - zl * dsl) / sl
    dzh = mh * (-rch - zh * dsh) / sh
    return dw, dy, dsl, dsh, dzl, dzh


def _length(run: _Run, d: tuple, state: tuple) -> float:
    _, _, sl, sh, zl, zh = state
    a_p = min(step_length(sl, d[2], run.ml), step_length(sh, d[3], run.mh))
    a_d = min(step_length(zl, d[4], run.ml), step_length(zh, d[5], run.mh))
    return min(a_p, a_d)


def _step(run: _Run, nt, state: tuple, resid: tuple, mu: float, pobj: float) -> tuple:
    """One predictor-corrector step (with Gondzio's correctors) from ``state``."""
    ml, mh, eps = run.ml, run.mh, float(run.opts["eps"])
    w, y, sl, sh, zl, zh = state
    rl, rh, re, rd = resid
    aff = _direction(run, nt, state, (ml * sl * zl, mh * sh * zh, rd, re, rl, rh), False)
    _, _, dsl, dsh, dzl, dzh = aff
    a_p = min(step_length(sl, dsl, ml), step_length(sh, dsh, mh))
    a_d = min(step_length(zl, dzl, ml), step_length(zh, dzh, mh))
    mu_aff = float(
        (np.sum(ml * (sl + a_p * dsl) * (zl + a_d * dzl))
         + np.sum(mh * (sh + a_p * dsh) * (zh + a_d * dzh))) / run.m_tot
    )  # fmt: skip
    sig = min(1.0, (mu_aff / mu) ** 3) if mu > 0 else 0.0
    # corrector; the target never below the tolerance (a smaller one only ill-conditions)
    target = max(sig * mu, 0.1 * eps * (1.0 + abs(pobj)) / run.m_tot)
    rcl = ml * (sl * zl + dsl * dzl - target)
    rch = mh * (sh * zh + dsh * dzh - target)
    d = _direction(run, nt, state, (rcl, rch, rd, re, rl, rh))
    a = _length(run, d, state)
    # Gondzio's centrality correctors: push the trial point's products into a band
    zero = (np.zeros_like(rd), np.zeros_like(re), np.zeros_like(rl), np.zeros_like(rl))
    for _ in range(int(run.opts["correctors"])):
        if a >= 0.999:
            break
        at = min(1.0, 1.5 * a + 0.1)
        vl = ml * (sl + at * d[2]) * (zl + at * d[4])
        vh = mh * (sh + at * d[3]) * (zh + at * d[5])
        tl = ml * np.maximum(np.clip(vl, 0.1 * target, 10.0 * target) - vl, -10.0 * target)
        th = mh * np.maximum(np.clip(vh, 0.1 * target, 10.0 * target) - vh, -10.0 * target)
        c = _direction(run, nt, state, (-tl, -th, *zero))
        d2 = tuple(x + v for x, v in zip(d, c, strict=True))
        a2 = _length(run, d2, state)
        if a2 < 1.01 * a:
            break
        d, a = d2, a2
    dw, dy, dsl, dsh, dzl, dzh = d
    a = min(1.0, 0.995 * a)
    return (w + a * dw, y + a * dy, np.where(ml, sl + a * dsl, 1.0),
            np.where(mh, sh + a * dsh, 1.0), ml * (zl + a * dzl), mh * (zh + a * dzh))  # fmt: skip


def _sigma(run: _Run, state: tuple) -> NDArray:
    """The barrier weights of the rows, ``ml zl / sl + mh zh / sh``."""
    _, _, sl, sh, zl, zh = state
    if not run.fused:
        return run.ml * zl / sl + run.mh * zh / sh
    out = run.spare[2]
    run.st.kernels["barrier"]((run.ml, run.mh), state[2:], out, run.inv)
    return out


def _fused_direction(run: _Run, out: tuple, prim: tuple, res: tuple, want_dy: bool,
                     live: bool = True) -> tuple:  # fmt: skip
    """A direction of the fused path into ``out``; its primal and dual step lengths
    (``live``: the dynamics residual ``res[1]`` is not zero)."""
    st = run.st
    a_p, a_d = st.kernels["direction"](
        run.sp, st.sparse[1], st.na, st.work, st.scratch, (run.ml, run.mh), prim, res, out,
        want_dy, res[1] if live else None, run.inv,
    )  # fmt: skip
    return a_p, a_d


def _fused_step(run: _Run, state: tuple, resid: tuple, mu: float, pobj: float) -> tuple:
    """:func:`_step` on the compiled path: preallocated buffers, vector work in kernels."""
    k = run.st.kernels
    masks, eps = (run.ml, run.mh), float(run.opts["eps"])
    prim = state[2:]
    rl, rh, re, rd = resid
    aff, d, c = run.dirs
    rcl, rch, _, zrd, zre, zrl = run.spare
    live = bool(re.any())
    k["centring"](masks, prim, aff, 0.0, False, (rcl, rch))
    a_p, a_d = _fused_direction(run, aff, prim, (rd, re, rl, rh, rcl, rch), False, live)
    mu_aff = k["affine_mu"](masks, prim, aff, a_p, a_d) / run.m_tot
    sig = min(1.0, (mu_aff / mu) ** 3) if mu > 0 else 0.0
    # corrector; the target never below the tolerance (a smaller one only ill-conditions)
    target = max(sig * mu, 0.1 * eps * (1.0 + abs(pobj)) / run.m_tot)
    k["centring"](masks, prim, aff, target, True, (rcl, rch))
    a = min(_fused_direction(run, d, prim, (rd, re, rl, rh, rcl, rch), True, live))
    for _ in range(int(run.opts["correctors"])):  # Gondzio's centrality correctors
        if a >= 0.999:
            break
        k["band"](masks, prim, d, min(1.0, 1.5 * a + 0.1), target, (rcl, rch))
        _fused_direction(run, c, prim, (zrd, zre, zrl, zrl, rcl, rch), True, False)
        a2 = k["trial_length"](masks, prim, d, c)
        if a2 < 1.01 * a:
            break
        k["accumulate"](d, c)
        a = a2
    k["update"](state, d, min(1.0, 0.995 * a), masks)
    return state


def _start(run: _Run) -> tuple:
    """The equality-constrained minimiser with a unit barrier weight, slacks at least 1."""
    st, ml, mh, lo, hi = run.st, run.ml, run.mh, run.lo, run.hi
    nt = run.factor(ml.astype(float) + mh.astype(float))
    rw0 = -st.f + run.gtmul(ml * lo + mh * hi)
    w, y = nt.refined(rw0, -run.e_vec, run.refine)
    gw = run.gmul(w)
    sl = np.where(ml, np.maximum(gw - lo, 1.0), 1.0)
    sh = np.where(mh, np.maximum(hi - gw, 1.0), 1.0)
    state = (w, y, sl, sh, ml * 1.0, mh * 1.0)
    return tuple(np.ascontiguousarray(v, dtype=float) for v in state)


def _active(run: _Run, state: tuple) -> tuple[NDArray, NDArray]:
    """The rows the interior point ends on: lower and upper bound (``z > s``), one side each."""
    _, _, sl, sh, zl, zh = state
    low = run.ml & (zl > sl)
    up = run.mh & (zh > sh)
    both = low & up
    low &= ~(both & (zh > zl))
    up &= ~(both & ~(zh > zl))
    return low, up


def _kkt(run: _Run, w: NDArray, y: NDArray, lam: NDArray, active: tuple) -> tuple:
    """The state of ``(w, y)`` with the row multipliers ``lam`` on the active rows."""
    low, up = active
    zl = np.where(low, -lam, 0.0)
    zh = np.where(up, lam, 0.0)
    gw = run.gmul(w)
    sl = np.where(run.ml, gw - run.lo, 1.0)
    sh = np.where(run.mh, run.hi - gw, 1.0)
    return tuple(np.ascontiguousarray(v, dtype=float) for v in (w, y, sl, sh, zl, zh))


def _polish(run: _Run, state: tuple, info: dict) -> tuple | None:
    """The active-set polish: the optimum of the equality-constrained QP on the active rows.

    The rows the interior point ends on are taken as equalities; the QP is solved by the
    method of multipliers from the interior point's iterate and multipliers, each step one
    solve of the Newton system with the penalty ``rho`` on those rows (factorised once per
    active set). Rows the result breaks are added, rows whose multiplier has the wrong sign
    dropped, and the QP solved again (at most ``polish_sets`` active sets). The result is
    accepted if it is primal feasible on every row (to ``eps`` relative), its multipliers
    have the right sign (to ``eps_dual`` of the largest) and its KKT residuals are within
    the tolerances: the optimum to rounding, where the interior point settles weakly active
    bounds only to about ``sqrt(eps)``. Otherwise ``None`` (the interior point's iterate).
    """
    st, eps, eps_dual = run.st, float(run.opts["eps"]), float(run.opts["eps_dual"])
    low, up = _active(run, state)
    w, y = state[0].copy(), state[1].copy()
    lam = np.where(up, state[5], 0.0) - np.where(low, state[4], 0.0)
    H = st.runs[0] if st.runs is not None else st.H
    rho = 1e4 * (1.0 + float(np.max(np.abs(H))))
    tol_p, ok = eps * run.scale_p, False
    # a guess with more rows to change than this is far from the optimum's active set
    few = max(POLISH_FEW_ROWS, POLISH_FEW * float(np.sum(low) + np.sum(up)))
    _, _, sl, sh, zl, zh = state
    unsettled = int(np.sum(run.ml & (zl > 0.01 * sl) & (zl < 100.0 * sl)))
    unsettled += int(np.sum(run.mh & (zh > 0.01 * sh) & (zh < 100.0 * sh)))
    if unsettled > few:  # the active rows are not identified: not even a first step
        info["polish_rows"] = ("unsettled rows", unsettled)
        info["polished"] = False
        return None
    for _ in range(2):
        got = _equality_qp(run, (w, y, lam), (low, up), rho, few)
        if got is None:
            info["polish_rows"] = ("many broken after one step", int(few))
            break
        w, y, lam = got
        new = _kkt(run, w, y, lam, (low, up))
        _, norms = _residuals(run, new)
        m_re, m_rl, m_rh, m_rd, m_lin = norms[:5]
        zmax = max(float(np.max(np.abs(lam))), 1.0)
        broken_l = run.ml & ~low & (new[2] < -tol_p)
        broken_h = run.mh & ~up & (new[3] < -tol_p)
        wrong_l = low & (new[4] < -eps_dual * zmax)
        wrong_h = up & (new[5] < -eps_dual * zmax)
        info["polish_rows"] = (int(np.sum(broken_l | broken_h)), int(np.sum(wrong_l | wrong_h)))
        if not (broken_l.any() or broken_h.any() or wrong_l.any() or wrong_h.any()):
            ok = max(m_re, m_rl, m_rh) <= tol_p and m_rd <= eps_dual * (run.scale_d + m_lin)
            break
        if sum(info["polish_rows"]) > few:
            break
        low = (low & ~wrong_l) | broken_l
        up = (up & ~wrong_h) | broken_h
        lam = np.where(low | up, lam, 0.0)
    info["polished"] = bool(ok)
    return new if ok else None


def _equality_qp(run: _Run, start: tuple, active: tuple, rho: float, few: float) -> tuple | None:
    """``(w, y, lam)``: the QP with the ``active`` rows as equalities (method of multipliers).

    ``None`` if after the first step more than ``few`` other rows are broken (by more than
    the primal tolerance): the rows are not the optimum's and the polish would be refused.
    """
    eps = float(run.opts["eps"])
    w, y, lam = start
    low, up = active
    rows = (low | up).astype(float)
    b = np.where(low, run.lo, 0.0) + np.where(up, run.hi, 0.0)
    nt = run.factor(rho * rows)
    for step in range(int(run.opts["polish"])):
        if step == 1:
            gw, tol = run.gmul(w), eps * run.scale_p
            broken = np.sum(run.ml & ~low & (gw - run.lo < -tol))
            broken += np.sum(run.mh & ~up & (run.hi - gw < -tol))
            if broken > few:
                return None
        (_, _, re, rd), norms = _residuals(run, _kkt(run, w, y, lam, active))
        viol = rows * (run.gmul(w) - b)
        small = max(float(np.max(np.abs(viol))), norms[0]) <= 1e-3 * eps * run.scale_p
        if small and norms[3] <= 1e-3 * eps * (run.scale_d + norms[4]):
            break
        dw, dy = nt.solve(-(rd + run.gtmul(rho * viol)), re.copy())
        w = w + dw
        y = y + dy
        lam = lam + rho * rows * (viol + run.gmul(dw))  # not G (w + dw) - b: w may be large
    return w, y, lam


def ipm(st: Stages, opts: Mapping[str, Any]) -> tuple[str, NDArray, int, dict]:
    """Mehrotra predictor-corrector on ``st``; returns ``(status, w, iterations, info)``."""
    if opts["eps"] is None:  # the size's tolerance (module doc of pmol.limits._ocp)
        opts = {**opts, "eps": float(min(1e-10, max(1e-12, 2e-15 * st.f.size)))}
    run = _setup(st, opts)
    eps, eps_dual = float(opts["eps"]), float(opts["eps_dual"])
    state = _start(run)
    status, it = "maximum iterations reached", 0
    info: dict = {}
    best: tuple = (np.inf, 0)  # the last 10 % improvement of the merit: the stall test
    lowest: tuple = (np.inf, state[0], info)
    keep = None
    for it in range(1, int(opts["max_iter"]) + 1):
        resid, norms = _residuals(run, state)
        m_re, m_rl, m_rh, m_rd, m_lin, m_dual, gap, pobj, beta = norms
        mu = gap / run.m_tot
        pres = max(m_re, m_rl, m_rh) / run.scale_p
        dres = m_rd / (run.scale_d + m_lin)
        rgap = gap / (1.0 + abs(pobj))
        info = {"primal_residual": pres, "dual_residual": dres, "gap": rgap}
        merit = max(pres, dres, rgap)
        if pres <= eps and rgap <= eps and dres <= eps_dual:
            status = "solved"
            break
        if beta > 0 and m_dual <= float(opts["eps_infeasible"]) * beta:
            status = "primal infeasible"  # the multipliers are a Farkas certificate
            break
        if merit < lowest[0]:  # returned if the run stops short of the tolerances
            if keep is None:
                keep = np.empty_like(state[0])
            np.copyto(keep, state[0])  # one buffer, not a new copy per iteration
            lowest = (merit, keep, info)
        if merit < 0.9 * best[0]:
            best = (merit, it)
        elif it - best[1] >= (2 if merit <= float(opts["eps_inaccurate"]) else 10):
            status = "stalled"  # at the rounding floor of the Newton steps, or lost
            if beta > 0 and m_dual <= STALLED_FARKAS * beta:
                status = "primal infeasible"  # stalled on a ray of growing multipliers
            break
        if not np.isfinite(mu):
            status = "numerical error"
            break
        try:
            nt = run.factor(_sigma(run, state))
        except np.linalg.LinAlgError:
            status = "numerical error"
            break
        if run.fused:
            state = _fused_step(run, state, resid, mu, pobj)
        else:
            state = _step(run, nt, state, resid, mu, pobj)
    w = state[0]
    if status == "solved" and int(opts["polish"]) > 0:
        polished = _polish(run, state, info)
        if polished is not None:
            w = polished[0]
    short = status in ("maximum iterations reached", "stalled", "numerical error")
    if short and lowest[0] < np.inf:
        merit, w, info = lowest
        if merit <= float(opts["eps_inaccurate"]):
            status = "solved inaccurate"
    info["iterations"] = it
    info["backend"] = run.backend
    return status, w, it, info
