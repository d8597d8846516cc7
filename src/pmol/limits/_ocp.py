r"""An O(N) interior point for the stage-wise limits QP (one optimal control problem).

The problem (:class:`StageQP`). A decision ``u_k`` (``nu``, the shift's deviation)
drives ``x_{k+1} = A x_k + B u_k + c_k`` from a given ``x_0`` (``c_k`` defaults to 0),
``y_k = C x_k + D u_k``, ``k = 0..N-1``; the two values before the horizon,
``u_{-2}, u_{-1}``, are given. Minimise

.. math::

    \sum_k m_k |W (q_k - y_k)|^2 + |R^{1/2} (u_k - p_k)|^2 + g_{x,k}' x_k + g_{u,k}' u_k

subject to, per sample and channel (any bound may be infinite),
``u_lo <= u_k <= u_hi``, ``du_lo <= u_k - u_{k-1} <= du_hi``,
``ddu_lo <= u_k - 2 u_{k-1} + u_{k-2} <= ddu_hi`` and ``y_lo <= y_k <= y_hi``.

Method: Mehrotra's predictor-corrector primal-dual interior point on the stage-wise form,
with one Gondzio centrality corrector per iteration.

* The state is augmented with the two previous decisions, ``xi_k = (x_k, u_{k-1},
  u_{k-2})`` (only the memory a bound needs), so that every bound is a row on one stage's
  ``w_k = (xi_k, u_k)``: the inequality Jacobian is one small constant matrix ``G``, the
  objective is block-diagonal over stages, and the only coupling is the dynamics.
* Each Newton step eliminates the slacks and the inequality duals (the barrier adds
  ``G' Sigma_k G`` to stage ``k``'s Hessian ``Phi_k``) and solves the remaining
  equality-constrained LQ problem in ``O(N)``, by one of two backends:

  - ``"riccati"`` (default when numba is installed): a backward Riccati recursion and a
    forward pass, compiled with numba (the stage loop fused, ``F = [A B]`` used through
    its nonzeros). It is the KKT system's block LDL' in stage order: it needs only
    ``M_uu = Phi_uu + B' P B`` definite, never the normal equations.
  - ``"schur"`` (numpy and LAPACK only): every ``Phi_k`` factorised at once (batched
    numpy), then the Schur complement in the dynamics multipliers, ``Y = E Phi^-1 E'``,
    block-tridiagonal and SPD, by LAPACK's banded Cholesky (``dpbtrf``/``dpbtrs``,
    bandwidth ``2 n_xi - 1``), with iterative refinement on the exact Newton system.
    It squares the conditioning (normal equations): at tight tolerances its solution is
    exact to about 1e-4 where the Riccati one is to 1e-6 (``tests/test_limits_ocp.py``).

* ``Phi_k`` must be positive definite for the Schur path, while the objective is only
  semidefinite in the model's states (it sees ``C x``). Two changes of the objective that
  vanish on the feasible set make it definite without changing the optimum: the input
  weight ``R`` of ``u_j`` is split between ``u_j`` and its copies in the memory of stages
  ``j+1, j+2``; and a telescoping sum ``sum_k (x_{k+1}' P x_{k+1} - x_k' P x_k) -
  x_N' P x_N + x_0' P x_0 = 0`` with ``P = -rho P_l`` (``P_l - A' P_l A = I``, a Lyapunov
  matrix, so ``A`` must be stable) adds ``2 rho I`` on the states at the cost of
  ``2 rho B' P_l B`` on the input; ``rho`` maximises the smallest eigenvalue of the worst
  stage. A model that is not stable, or a zero input weight, falls back to a small
  diagonal regularisation whose error the refinement removes.
* Independent blocks (decoupled axes: connected components of the graph of ``A, B, C,
  D, W``) are solved as one batch (one kernel call, or one LAPACK band, for all axes).
* Infeasibility: the iterates' multipliers are tested every iteration against Farkas'
  lemma (``E' y - G' z_lo + G' z_hi = 0`` with ``-e' y + lo' z_lo - hi' z_hi > 0``);
  a problem without a feasible point stops with ``"primal infeasible"``, and an iteration
  limit and a stall test bound every run. Bounds that are empty (``lo > hi``), NaN, or
  that no first value meets together (from ``u_prev``) are refused at construction.
* Termination: primal residual and duality gap relative ``eps``, dual residual 1e-8 (on
  the badly conditioned limits QP, weight 1e-6 on the shift, the dual residual's
  rounding floor is 1e-9 relative; the objective then agrees with Clarabel's to 1e-10).
  ``eps`` follows the size as PIQP's gap tolerance does (``pmol.limits._solve``): the
  gap an interior point reaches is bound by rounding in the objective's ``O(n)`` terms,
  so ``eps = min(1e-10, max(1e-12, 2e-15 n))`` for ``n`` variables (1e-12 on small
  problems, where 1e-10 leaves weakly active bounds settled to only about 1e-5).
* Polish: a solved run's active rows (``z > s``) are taken as equalities and that QP is
  solved by the method of multipliers on the same Riccati factorisation (rows the result
  breaks added, wrong-signed multipliers dropped, twice at most); the result replaces the
  interior point's iterate if it is primal and dual feasible with the KKT residuals within
  the tolerances (``info["polished"]``). On degenerate active sets (dependent rows) it is
  often refused; the interior point's iterate is then returned. It is not started where
  more than 1 % of the active rows are unsettled (slack and multiplier within a factor 100),
  and gives up after its first step where more than 1 % of the rows would change
  (``POLISH_FEW`` in :mod:`~pmol.limits._ocp_ipm`): the benchmark's limits QPs have 4-11 %
  unsettled and break 14-26 % of their rows after one step; the polish was refused on them
  every time, at 1.1-1.7 s of the 6-11 s at N = 60,000.

Why this linear algebra (measured on this machine, ``benchmarks/bench_limits.py``): a
banded LU of the interleaved KKT (``solve_banded``) needs the accelerations' bandwidth
twice over and pivots: several times the flops of the Cholesky. Block cyclic reduction
with batched numpy solves costs two to three times the flops of the sequential Cholesky
and numpy's batched small inverses run at about 1 GFlop/s; ``dpbtrf`` itself is bound by
its per-column overhead at these bandwidths (0.1 s for 720,000 rows at bandwidth 7, 0.5 s
at 31). With numpy and LAPACK only, the whole interior point came to about 3 times
Clarabel's time at N = 10,000: the per-stage numpy passes, not the flops, dominate. A
Python loop over 60,000 stages costs about a second per factorisation. Hence the
compiled Riccati recursion (numba, optional), the one measured reason for a compiled
loop; the numpy path stays for installations without numba.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.limits._ocp_ipm import ipm, resolve_backend
from pmol.limits._ocp_stages import build_stages, components, sub_block

__all__ = ["StageQP", "OCPResult", "OCP_OPTIONS", "solve_stage_qp", "BandedOCP"]

OCP_OPTIONS: dict[str, Any] = {
    "eps": None,  # relative primal residual and gap tolerance (None: from the size, module doc)
    "eps_dual": 1e-8,  # relative dual residual tolerance (its rounding floor, module doc)
    "max_iter": 100,
    "eps_infeasible": 1e-9,  # Farkas certificate tolerance
    "refine": None,  # refinement steps per Newton solve (None: 0 Riccati, 2 Schur)
    "correctors": 1,  # most Gondzio centrality correctors per iteration
    "eps_inaccurate": 1e-7,  # a run that stops short of eps but within this: inaccurate
    "backend": "auto",  # "riccati" (compiled, needs numba), "schur" (numpy + LAPACK), "auto"
    "polish": 10,  # most steps of the active-set polish after a solve (0: none)
    "specialise": 20000,  # stages (all blocks) from which the kernels are size-specialised
}
"""Settings of the interior point unless ``options`` overrides them."""


# -- the problem ------------------------------------------------------------------------------


def _array(name: str, value: ArrayLike, shape: tuple[int, ...], *, allow_inf: bool = False):
    a = np.asarray(value, dtype=float)
    try:
        a = np.broadcast_to(a, shape)
    except ValueError:
        raise InputError(name, f"an array broadcastable to {shape}", a.shape) from None
    bad = np.isnan(a) if allow_inf else ~np.isfinite(a)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        what = "numbers or +-inf" if allow_inf else "finite numbers"
        raise InputError(name, what, f"{a[idx]} at {idx}")
    return a


@dataclass(frozen=True)
class StageQP:
    """The stage-wise QP of the module doc; validated at construction.

    Parameters
    ----------
    A, B, C, D
        The model (``(n, n)``, ``(n, nu)``, ``(ny, n)``, ``(ny, nu)``).
    N
        Horizon (samples).
    R
        ``(nu,)`` diagonal input weight (``>= 0``).
    W
        ``(ny, ny)`` output weight (or ``(ny,)`` diagonal).
    mask
        ``(N,)`` weight of the output term per sample (``>= 0``, default 1), or ``(N, ny)``
        per sample and channel of ``W (q_k - y_k)`` (``|diag(m_k)^(1/2) W (q_k - y_k)|^2``).
    q, p
        ``(N, ny)`` output and ``(N, nu)`` input targets (default 0).
    gx, gu
        Linear terms ``(N, n)`` on ``x_k`` and ``(N, nu)`` on ``u_k`` (default 0).
    x0, c
        Initial state ``(n,)`` and dynamics offsets ``(N, n)`` (default 0).
    u_prev
        ``(2, nu)``: ``u_{-2}, u_{-1}`` (default 0).
    u_lo, u_hi, du_lo, du_hi, ddu_lo, ddu_hi, y_lo, y_hi
        Bounds (module doc), broadcastable to ``(N, nu)`` or ``(N, ny)``; ``None``: none.
    """

    A: NDArray
    B: NDArray
    C: NDArray
    D: NDArray
    N: int
    R: NDArray
    W: NDArray | None = None
    mask: NDArray | None = None
    q: NDArray | None = None
    p: NDArray | None = None
    gx: NDArray | None = None
    gu: NDArray | None = None
    x0: NDArray | None = None
    c: NDArray | None = None
    u_prev: NDArray | None = None
    u_lo: NDArray | None = None
    u_hi: NDArray | None = None
    du_lo: NDArray | None = None
    du_hi: NDArray | None = None
    ddu_lo: NDArray | None = None
    ddu_hi: NDArray | None = None
    y_lo: NDArray | None = None
    y_hi: NDArray | None = None

    def __post_init__(self) -> None:
        A = np.atleast_2d(np.asarray(self.A, dtype=float))
        n = A.shape[0]
        if A.shape != (n, n):
            raise InputError("A", "a square matrix", A.shape)
        B = np.asarray(self.B, dtype=float).reshape(n, -1)
        nu = B.shape[1]
        C = np.atleast_2d(np.asarray(self.C, dtype=float))
        ny = C.shape[0]
        if C.shape != (ny, n):
            raise InputError("C", f"shape ({ny}, {n})", C.shape)
        N = int(self.N)
        if N < 1:
            raise InputError("N", "at least 1 sample", self.N)
        set_ = object.__setattr__
        set_(self, "N", N)
        set_(self, "A", _array("A", A, (n, n)))
        set_(self, "B", _array("B", B, (n, nu)))
        set_(self, "C", _array("C", C, (ny, n)))
        set_(self, "D", _array("D", 0.0 if self.D is None else self.D, (ny, nu)))
        R = _array("R", self.R, (nu,))
        if np.any(R < 0):
            raise InputError("R", "input weights >= 0", R.tolist())
        set_(self, "R", R)
        W = np.eye(ny) if self.W is None else np.asarray(self.W, dtype=float)
        W = np.diag(W) if W.ndim == 1 else W
        set_(self, "W", _array("W", W, (ny, ny)))
        mask = 1.0 if self.mask is None else np.asarray(self.mask, dtype=float)
        mask = _array("mask", mask, (N, ny) if np.ndim(mask) == 2 else (N,))
        if np.any(mask < 0):
            raise InputError("mask", "output weights >= 0", float(mask.min()))
        set_(self, "mask", mask)
        for name, shape in (("q", (N, ny)), ("p", (N, nu)), ("gx", (N, n)), ("gu", (N, nu)),
                            ("x0", (n,)), ("c", (N, n)), ("u_prev", (2, nu))):  # fmt: skip
            v = getattr(self, name)
            set_(self, name, _array(name, 0.0 if v is None else v, shape))
        for kind, shape in (("u", (N, nu)), ("du", (N, nu)), ("ddu", (N, nu)), ("y", (N, ny))):
            lo, hi = getattr(self, f"{kind}_lo"), getattr(self, f"{kind}_hi")
            if lo is None and hi is None:
                continue
            lo = _array(f"{kind}_lo", -np.inf if lo is None else lo, shape, allow_inf=True)
            hi = _array(f"{kind}_hi", np.inf if hi is None else hi, shape, allow_inf=True)
            bad = lo > hi
            if bad.any():
                i = tuple(int(v) for v in np.argwhere(bad)[0])
                raise InputError(
                    f"{kind}_lo, {kind}_hi", f"{kind}_lo <= {kind}_hi",
                    f"{lo[i]} > {hi[i]} at {i}",
                )  # fmt: skip
            if np.any(lo == np.inf) or np.any(hi == -np.inf):
                raise InputError(f"{kind}_lo, {kind}_hi", "a bound that some value meets",
                                 "+inf lower or -inf upper bound")  # fmt: skip
            set_(self, f"{kind}_lo", lo)
            set_(self, f"{kind}_hi", hi)
        self._first_sample()

    def _first_sample(self) -> None:
        """Refuse bounds that no ``u_0`` meets together (from the two previous values)."""
        u1, u2 = self.u_prev[1], self.u_prev[0]
        lo = np.full(u1.shape, -np.inf)
        hi = np.full(u1.shape, np.inf)
        names = []
        for kind, off in (("u", 0.0), ("du", u1), ("ddu", 2 * u1 - u2)):
            blo = getattr(self, f"{kind}_lo")
            if blo is None:
                continue
            lo = np.maximum(lo, blo[0] + off)
            hi = np.minimum(hi, getattr(self, f"{kind}_hi")[0] + off)
            names.append(kind)
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            i = int(bad[0])
            raise InputError(
                " and ".join(f"{k}_lo/{k}_hi" for k in names) + f" at sample 0, channel {i}",
                "bounds that some first value meets together (given u_prev)",
                f"an empty interval [{lo[i]:.6g}, {hi[i]:.6g}]",
            )

    @property
    def dims(self) -> tuple[int, int, int]:
        """``(n, nu, ny)``."""
        return self.A.shape[0], self.B.shape[1], self.C.shape[0]

    def simulate(self, u: ArrayLike) -> tuple[NDArray, NDArray]:
        """States ``(N + 1, n)`` and outputs ``(N, ny)`` driven by ``u`` ``(N, nu)``."""
        u = np.asarray(u, dtype=float)
        x = np.empty((self.N + 1, self.A.shape[0]))
        x[0] = self.x0
        for k in range(self.N):  # only for checks and tests
            x[k + 1] = self.A @ x[k] + self.B @ u[k] + self.c[k]
        return x, x[:-1] @ self.C.T + u @ self.D.T

    def objective(self, u: ArrayLike, x: ArrayLike | None = None) -> float:
        """The objective of the module doc at ``u`` (states from ``x`` or simulated)."""
        u = np.asarray(u, dtype=float)
        if x is None:
            x, _ = self.simulate(u)
        x = np.asarray(x, dtype=float)[: self.N]
        y = x @ self.C.T + u @ self.D.T
        e = (self.q - y) @ self.W.T
        m = self.mask if self.mask.ndim == 2 else self.mask[:, None]
        val = np.sum(m * e**2) + np.sum(self.R * (u - self.p) ** 2)
        return float(val + np.sum(self.gx * x) + np.sum(self.gu * u))


@dataclass
class OCPResult:
    """One solve: ``u`` ``(N, nu)``, ``x`` ``(N + 1, n)`` (``None`` without a solution)."""

    status: str
    u: NDArray | None
    x: NDArray | None
    iterations: int
    time: float
    objective: float = float("nan")
    info: dict = field(default_factory=dict)


def solve_stage_qp(qp: StageQP, options: Mapping[str, Any] | None = None) -> OCPResult:
    """Solve ``qp`` (module doc): independent blocks batched, one interior point per batch.

    Raises
    ------
    InputError
        An option that is not in :data:`OCP_OPTIONS`.
    """
    opts = dict(OCP_OPTIONS)
    for key, value in (options or {}).items():
        if key not in OCP_OPTIONS:
            raise InputError(
                "solver_options", f"settings of the ocp solver {sorted(OCP_OPTIONS)}", key
            )
        opts[key] = value
    t0 = time.perf_counter()
    n, nu, ny = qp.dims
    N = qp.N
    comps = components(qp)
    # the fused Riccati kernels read a weight per sample and channel as weighted rows
    split = resolve_backend(opts["backend"]) == "riccati" and opts["refine"] in (None, 0)
    groups: dict[tuple, list] = {}
    for comp in comps:
        ins, sts, outs = comp
        key = (ins.size, sts.size, outs.size)
        groups.setdefault(key, []).append(comp)
    u = np.zeros((N, nu))
    x = np.zeros((N + 1, n))
    statuses, iters, infos = [], 0, []
    for members in groups.values():
        blocks = [sub_block(qp, *m) for m in members]
        st = build_stages(blocks, split=split)
        status, w, it, info = ipm(st, opts)
        statuses.append(status)
        iters = max(iters, it)
        infos.append(info)
        nb = len(blocks)
        na, nsub = st.na, members[0][1].size
        for bi in range(nb):
            ins, sts, _ = members[bi]
            u[:, ins] = w[bi, :N, na:]
            x[:, sts] = w[bi, :, :nsub]
    # states no decision moves
    moved = np.zeros(n, dtype=bool)
    for _, sts, _ in comps:
        moved[sts] = True
    if not moved.all():
        xs, _ = qp.simulate(u)
        x[:, ~moved] = xs[:, ~moved]
    order = ["primal infeasible", "numerical error", "stalled", "maximum iterations reached",
             "solved inaccurate", "solved"]  # fmt: skip
    status = min(statuses, key=order.index) if statuses else "solved"
    elapsed = time.perf_counter() - t0
    ok = status in ("solved", "solved inaccurate") and bool(np.all(np.isfinite(u)))
    obj = qp.objective(u, x) if ok else float("nan")
    return OCPResult(status, u if ok else None, x if ok else None, iters, elapsed, obj,
                     {"blocks": len(comps), "batches": len(groups), "parts": infos})  # fmt: skip


# -- the adapter to the banded form of pmol.limits.BandedQP -----------------------------------


class BandedOCP:
    """This solver behind the banded form (:class:`pmol.limits.BandedQP`, duck-typed).

    The stacked variables ``z = (d_0, x_1, d_1, x_2, ...)``, the dynamics' right-hand side
    ``e`` and the normalised bound rows are mapped back to the stage-wise problem; the
    result is returned as ``z``.
    """

    def __init__(self, qp: Any, options: Mapping[str, Any] | None = None) -> None:
        self.qp = qp
        self.options = dict(options or {})
        for key in self.options:
            if key not in OCP_OPTIONS:
                raise InputError(
                    "solver_options", f"settings of the ocp solver {sorted(OCP_OPTIONS)}", key
                )

    def stage_qp(self, data: Any) -> StageQP:
        """The stage-wise problem of one set of vectors (``QPData``)."""
        qp = self.qp
        L, n, nu = qp.L, qp.n, qp.nu
        f = np.asarray(data.f, dtype=float).reshape(L, nu + n)
        gx = np.zeros((L, n))
        gx[1:] = f[:-1, nu:]
        bounds: dict[str, Any] = {}
        names = {"max_shift": "u", "max_speed": "du", "max_accel": "ddu"}
        for blk in qp.blocks:
            lo = np.asarray(data.lo[blk.start : blk.stop], dtype=float)
            hi = np.asarray(data.hi[blk.start : blk.stop], dtype=float)
            if blk.name == "outputs":
                ch = qp.y_channels
                ylo = np.full((L, qp.ny), -np.inf)
                yhi = np.full((L, qp.ny), np.inf)
                ylo[blk.first :, ch] = lo.reshape(L - blk.first, ch.size) * blk.scale
                yhi[blk.first :, ch] = hi.reshape(L - blk.first, ch.size) * blk.scale
                bounds.update(y_lo=ylo, y_hi=yhi)
                continue
            kind = names[blk.name]
            bounds[f"{kind}_lo"] = lo.reshape(L, nu) * blk.scale[0]
            bounds[f"{kind}_hi"] = hi.reshape(L, nu) * blk.scale[0]
        return StageQP(
            A=qp.A, B=qp.B, C=qp.C, D=qp.D, N=L, R=np.asarray(qp.Rd.diagonal()[:nu]),
            W=qp.W, mask=qp.mask, gx=gx, gu=f[:, :nu], c=np.asarray(data.e).reshape(L, n),
            **bounds,
        )  # fmt: skip

    def solve(self, data: Any, warm: Any = None) -> OCPResult:
        """Solve for one set of vectors; ``z`` (stacked) is in ``result.info["z"]``."""
        t0 = time.perf_counter()
        res = solve_stage_qp(self.stage_qp(data), self.options)
        if res.u is not None:
            qp = self.qp
            z = np.empty((qp.L, qp.nu + qp.n))
            z[:, : qp.nu] = res.u
            z[:, qp.nu :] = res.x[1:]
            res.info["z"] = z.ravel()
        res.time = time.perf_counter() - t0
        return res
