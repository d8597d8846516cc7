"""The stage-wise interior point (``solver="ocp"``) against an independent solve.

Independent truth: the QP written here from its definition (the stage-wise problem of
:class:`pmol.limits.StageQP`) as one sparse problem in ``(u, x)``, built with
scipy.sparse (not pmol's ``BandedQP`` matrices) and solved by Clarabel at tight
tolerances. Models: three decoupled 2nd-order loops discretised here with scipy, and
the coupled test vehicle. Tolerances: 1e-6 relative in objective and solution, with
the interior point's gap tolerance at 1e-12 (at the default 1e-10 the objective agrees
to about 1e-10 but the solution only to about 1e-5 on weakly active bounds: an
interior point's error there goes as the square root of the gap).
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from scipy import signal, sparse

from pmol.errors import InputError
from pmol.limits import StageQP, constrain_shift, solve_stage_qp, tracking_cost
from pmol.models import VehicleModel
from pmol.references import Route

from conftest import COUPLED

clarabel = pytest.importorskip("clarabel")

RTOL = 1e-6


def decoupled_model(dt):
    """Three 2nd-order loops (wn, zeta) discretised (ZOH) by scipy, block-diagonal."""
    blocks = []
    for wn, z in ((4.0, 0.37), (6.0, 0.6), (5.0, 0.8)):
        A, B, C, D, _ = signal.cont2discrete(signal.tf2ss([wn**2], [1.0, 2 * z * wn, wn**2]), dt)
        blocks.append((A, B, C, D))
    A = np.zeros((6, 6))
    B = np.zeros((6, 3))
    C = np.zeros((3, 6))
    for i, (a, b, c, _) in enumerate(blocks):
        A[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = a
        B[2 * i : 2 * i + 2, i] = b[:, 0]
        C[i, 2 * i : 2 * i + 2] = c[0]
    return A, B, C, np.zeros((3, 3))


def coupled_model(dt):
    P = VehicleModel.from_table("C", COUPLED, dt).discrete
    return P.A, P.B, P.C, P.D


def reference_solve(qp: StageQP):
    """The QP of the module doc as one sparse problem, solved by Clarabel."""
    n, nu, ny = qp.dims
    N = qp.N
    nU, nX = N * nu, (N + 1) * n
    I_N = sparse.identity(N, format="csr")
    U = sparse.hstack([sparse.identity(nU), sparse.csr_matrix((nU, nX))], format="csr")
    Xk = sparse.hstack([sparse.csr_matrix((N * n, nU)), sparse.identity(N * n),
                        sparse.csr_matrix((N * n, n))], format="csr")  # fmt: skip
    Y = sparse.kron(I_N, qp.C) @ Xk + sparse.kron(I_N, qp.D) @ U
    if qp.mask.ndim == 2:  # per sample and channel of W r_k
        M = sparse.block_diag([qp.W.T @ (m[:, None] * qp.W) for m in qp.mask])
    else:
        M = sparse.kron(sparse.diags(qp.mask), qp.W.T @ qp.W)
    Rb = sparse.kron(I_N, sparse.diags(qp.R))
    P = 2.0 * (Y.T @ M @ Y + U.T @ Rb @ U)
    c = -2.0 * (Y.T @ (M @ qp.q.ravel()) + U.T @ (Rb @ qp.p.ravel()))
    c = c + Xk.T @ qp.gx.ravel() + U.T @ qp.gu.ravel()
    # dynamics: x_0 = x0, x_{k+1} - A x_k - B u_k = c_k
    X0 = sparse.hstack([sparse.csr_matrix((n, nU)), sparse.identity(n),
                        sparse.csr_matrix((n, N * n))], format="csr")  # fmt: skip
    Xn = sparse.hstack([sparse.csr_matrix((N * n, nU + n)), sparse.identity(N * n)], format="csr")
    Aeq = sparse.vstack([X0, Xn - sparse.kron(I_N, qp.A) @ Xk - sparse.kron(I_N, qp.B) @ U])
    beq = np.concatenate([qp.x0, qp.c.ravel()])
    # bounds on u, its differences (u_{-1}, u_{-2} given) and the outputs
    D1 = sparse.identity(N) - sparse.eye(N, k=-1)
    rows, lo, hi = [], [], []
    prev1 = np.zeros((N, nu))
    prev1[0] = qp.u_prev[1]
    prev2 = np.zeros((N, nu))
    prev2[0] = 2 * qp.u_prev[1] - qp.u_prev[0]
    prev2[1] = -qp.u_prev[1]
    for kind, op, known in (
        ("u", sparse.identity(N), 0.0),
        ("du", D1, -prev1),  # u_k - u_{k-1} = (D1 u)_k - u_{-1} [k = 0]
        ("ddu", D1 @ D1, -prev2),
    ):
        if getattr(qp, f"{kind}_lo") is None:
            continue
        rows.append(sparse.kron(op, sparse.identity(nu)) @ U)
        lo.append((getattr(qp, f"{kind}_lo") - known).ravel())
        hi.append((getattr(qp, f"{kind}_hi") - known).ravel())
    if qp.y_lo is not None:
        rows.append(Y)
        lo.append(qp.y_lo.ravel())
        hi.append(qp.y_hi.ravel())
    G = sparse.vstack(rows, format="csr")
    lo, hi = np.concatenate(lo), np.concatenate(hi)
    up, dn = np.isfinite(hi), np.isfinite(lo)
    A = sparse.vstack([Aeq, G[up], -G[dn]], format="csc")
    b = np.concatenate([beq, hi[up], -lo[dn]])
    cones = [clarabel.ZeroConeT(Aeq.shape[0]), clarabel.NonnegativeConeT(int(up.sum() + dn.sum()))]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-12
    settings.max_iter = 400
    sol = clarabel.DefaultSolver(sparse.triu(P, format="csc"), c, A, b, cones, settings).solve()
    z = np.asarray(sol.x)
    return str(sol.status), z[:nU].reshape(N, nu), z[nU:].reshape(N + 1, n)


def make_problem(model, *, outputs=False, N=160, dt=0.05, R=0.1):
    A, B, C, D = model(dt)
    t = np.arange(N) * dt
    q = np.stack([np.sin(1.7 * t), 0.8 * np.cos(1.1 * t) - 0.8, 1.2 * np.sin(0.9 * t) ** 3], 1)
    kw = dict(u_lo=-1.0, u_hi=1.1, du_lo=-0.12, du_hi=0.12, ddu_lo=-0.04, ddu_hi=0.04)
    if outputs:
        kw.update(y_lo=np.array([-0.8, -1.2, -0.9]), y_hi=np.array([0.7, np.inf, 0.85]))
    mask = np.ones(N)
    mask[0] = 0.0
    return StageQP(A=A, B=B, C=C, D=D, N=N, R=np.full(3, R), mask=mask, q=q,
                   u_prev=np.array([[0.02, -0.01, 0.0], [0.03, 0.0, 0.01]]), **kw)  # fmt: skip


def active(qp, u, y):
    """Which kinds of bound the solution meets (within 1e-6 relative)."""
    ext = np.vstack([qp.u_prev, u])
    vals = {"u": u, "du": np.diff(ext, axis=0)[1:], "ddu": np.diff(ext, n=2, axis=0), "y": y}
    out = set()
    for kind, v in vals.items():
        lo, hi = getattr(qp, f"{kind}_lo"), getattr(qp, f"{kind}_hi")
        if lo is None:
            continue
        tol = 1e-6 * np.maximum(1.0, np.abs(np.where(np.isfinite(hi), hi, 0.0)))
        if np.any(np.isfinite(hi) & (v >= hi - tol)) or np.any(np.isfinite(lo) & (v <= lo + tol)):
            out.add(kind)
    return out


BACKENDS = ["schur"] + (["riccati"] if importlib.util.find_spec("numba") else [])


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("outputs", [False, True], ids=["limits", "limits+outputs"])
@pytest.mark.parametrize("model", [decoupled_model, coupled_model], ids=["decoupled", "coupled"])
def test_same_optimum_as_an_independent_solve_with_every_limit_active(model, outputs, backend):
    qp = make_problem(model, outputs=outputs)
    status, u_ref, x_ref = reference_solve(qp)
    assert status == "Solved"
    res = solve_stage_qp(qp, {"backend": backend, "eps": 1e-12})
    assert res.status in ("solved", "solved inaccurate")  # inaccurate: short of 1e-12
    y_ref = x_ref[:-1] @ qp.C.T + u_ref @ qp.D.T
    expected = {"u", "du", "ddu"} | ({"y"} if outputs else set())
    assert active(qp, u_ref, y_ref) == expected  # every limit binds somewhere
    assert res.objective == pytest.approx(qp.objective(u_ref, x_ref), rel=RTOL)
    # the Schur fallback (normal equations: squared conditioning) is exact to 1e-4 only
    tol = RTOL if backend == "riccati" else 1e-4
    assert np.max(np.abs(res.u - u_ref)) <= tol * np.max(np.abs(u_ref))
    # the limits hold on the returned solution (to the interior point's tolerance)
    _, y = qp.simulate(res.u)
    assert active(qp, res.u, y) == expected
    ext = np.vstack([qp.u_prev, res.u])
    assert np.all(np.diff(ext, n=2, axis=0) <= qp.ddu_hi + 1e-9)
    assert np.all(np.diff(ext, axis=0)[1:] >= qp.du_lo - 1e-9)
    if outputs:
        assert np.all(y[1:] <= qp.y_hi[1:] + 1e-9) and np.all(y[1:] >= qp.y_lo[1:] - 1e-9)


def test_decoupled_axes_are_solved_as_one_batch():
    qp = make_problem(decoupled_model)
    res = solve_stage_qp(qp)
    assert res.info["blocks"] == 3 and res.info["batches"] == 1
    qc = make_problem(coupled_model)
    assert solve_stage_qp(qc).info["blocks"] == 1


def test_an_infeasible_problem_is_reported_not_looped_on():
    # the outputs cannot reach 2 m with |u| <= 0.5 and unit DC gain
    qp = make_problem(decoupled_model, N=80)
    far = np.array([-np.inf, -np.inf, 2.0])
    fields = {**qp.__dict__, "u_lo": -0.5, "u_hi": 0.5, "y_lo": far, "y_hi": np.inf}
    bad = StageQP(**fields)
    res = solve_stage_qp(bad)
    assert res.status == "primal infeasible"
    assert res.u is None and res.iterations < 100


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"du_hi": np.nan}, "du_hi: expected numbers or"),
        ({"u_lo": 0.5, "u_hi": 0.2}, "u_lo, u_hi: expected u_lo <= u_hi, found"),
        ({"ddu_lo": 0.1, "ddu_hi": -0.1}, "ddu_lo, ddu_hi: expected ddu_lo <= ddu_hi"),
        ({"R": [1e-3, -1.0, 1e-3]}, "R: expected input weights >= 0"),
        # the previous values move at 1 per sample; the speed bound cannot stop that at once
        ({"u_prev": [[0.0] * 3, [1.0] * 3], "ddu_lo": -0.04, "du_hi": 0.12, "u_hi": 2.0},
         "at sample 0, channel 0: expected bounds that some first value meets together"),
    ],
)  # fmt: skip
def test_bad_bounds_are_refused_in_one_line_before_any_solve(change, match):
    qp = make_problem(decoupled_model, N=20)
    fields = {**qp.__dict__, **change}
    with pytest.raises(InputError, match=match) as err:
        StageQP(**fields)
    assert "\n" not in str(err.value)


def test_both_backends_agree():
    if "riccati" not in BACKENDS:
        pytest.skip("numba not installed: the Riccati backend is not available")
    qp = make_problem(coupled_model, outputs=True, N=120)
    a = solve_stage_qp(qp, {"backend": "riccati"})
    b = solve_stage_qp(qp, {"backend": "schur"})
    assert a.objective == pytest.approx(b.objective, rel=1e-9)
    assert np.max(np.abs(a.u - b.u)) <= 1e-6 * np.max(np.abs(a.u))


def test_unknown_option_is_named():
    with pytest.raises(InputError, match="solver_options"):
        solve_stage_qp(make_problem(decoupled_model, N=10), {"no_such": 1})


def test_min_jerk_box_route_at_rest_matches_the_other_solvers():
    """The algorithm notes' constrained-shift case: box route, max_speed 2, max_accel 8.

    The vehicle is at rest before t_0; the learned shift is the exact inverse. The ocp
    solver reaches the objective of PIQP and Clarabel (pmol's adapters) to 1e-6 and the
    tracking cost that is left, relative to flying the route without a shift, agrees.
    """
    dt = 0.01
    wp = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [0, 1, 0], [0, 0, 0],
                   [0, 0, 1], [2, 0, 1], [2, 1, 1], [0, 1, 1], [0, 0, 1]], float)  # fmt: skip
    ref = Route(wp, "minjerk", 1.5, 0.0).sample(dt).positions
    P = VehicleModel.from_table("B", {a: {"num": [36.0], "den": [1.0, 7.2, 36.0]} for a in "xyz"},
                                dt).discrete  # fmt: skip
    rd = ref - ref[:1]
    s_hat = P.advanced().inverse().run(np.vstack([rd[1:], rd[-1:]])) - rd
    none = tracking_cost(P, ref, np.zeros_like(ref))
    out = {}
    for name in ("ocp", "piqp", "clarabel"):
        r = constrain_shift(P, ref, s_hat, dt, max_speed=2.0, max_accel=8.0, solver=name)
        out[name] = (r.solver.objective, tracking_cost(P, ref, r.shift) / none)
    assert out["ocp"][0] == pytest.approx(out["clarabel"][0], rel=RTOL)
    assert out["ocp"][0] == pytest.approx(out["piqp"][0], rel=RTOL)
    assert out["ocp"][1] == pytest.approx(out["clarabel"][1], rel=RTOL)


def test_kernels_are_optional():
    # without numba the Schur path is used; with it, the Riccati path by default
    res = solve_stage_qp(make_problem(decoupled_model, N=30))
    expected = "riccati" if importlib.util.find_spec("numba") else "schur"
    assert res.info["parts"][0]["backend"] == expected


def test_every_caller_reaches_piqps_optimum_through_the_registry():
    """Receding windows and the tracking QP (zero input weight, an output bound) on 'ocp'."""
    from pmol.limits import solve_tracking_qp

    dt = 0.01
    P = VehicleModel.from_table("C", COUPLED, dt).discrete
    t = np.arange(600) * dt
    ref = np.stack([np.sin(2.0 * t), 0.5 * np.cos(3.0 * t), 0.3 * t], 1)
    rd = ref - ref[:1]
    s_hat = P.advanced().inverse().run(np.vstack([rd[1:], rd[-1:]])) - rd
    lim = {"max_shift": 0.3, "max_speed": 2.5, "max_accel": 8.0}
    a = constrain_shift(P, ref, s_hat, dt, window=400, solver="ocp", **lim)
    b = constrain_shift(P, ref, s_hat, dt, window=400, solver="piqp", **lim)
    assert a.solver.objective == pytest.approx(b.solver.objective, rel=1e-8)
    y_max = np.array([np.inf, np.inf, 0.9 * rd[:, 2].max()])
    for kw in ({"rho": 0.0, "lam": 0.0}, {"rho": 1e-4, "lam": 0.0, "y_max": y_max}):
        ta = solve_tracking_qp(P, rd, dt, ref=ref, solver="ocp", **lim, **kw)
        tb = solve_tracking_qp(P, rd, dt, ref=ref, solver="piqp", **lim, **kw)
        assert ta.objective == pytest.approx(tb.objective, rel=1e-8)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("model", [decoupled_model, coupled_model], ids=["decoupled", "coupled"])
def test_a_weight_per_sample_and_channel_gives_the_independent_optimum(model, backend):
    """The learner's form: ``mask`` ``(N, ny)``, some channels unweighted on some samples."""
    base = make_problem(model, outputs=True)
    N = base.N
    rng = np.random.default_rng(3)
    mask = rng.uniform(0.2, 2.0, (N, 3))
    mask[0] = 0.0
    mask[40:70, 1] = 0.0  # a channel without weight on a stretch
    qp = StageQP(**{**base.__dict__, "mask": mask})
    status, u_ref, x_ref = reference_solve(qp)
    assert status == "Solved"
    res = solve_stage_qp(qp, {"backend": backend, "eps": 1e-12})
    assert res.status in ("solved", "solved inaccurate")
    assert res.objective == pytest.approx(qp.objective(u_ref, x_ref), rel=RTOL)


@pytest.mark.skipif(not importlib.util.find_spec("numba"), reason="the Riccati path needs numba")
@pytest.mark.parametrize("outputs", [False, True], ids=["limits", "limits+outputs"])
@pytest.mark.parametrize("model", [decoupled_model, coupled_model], ids=["decoupled", "coupled"])
def test_the_polish_settles_weakly_active_bounds_at_the_default_tolerance(model, outputs):
    """Default options: the active-set polish is accepted and the solution agrees with
    Clarabel's to 2e-7 of its largest value (without it: 1e-7 to 6e-7, measured)."""
    qp = make_problem(model, outputs=outputs)
    _, u_ref, x_ref = reference_solve(qp)
    res = solve_stage_qp(qp)
    assert res.status == "solved" and all(p["polished"] for p in res.info["parts"])
    assert np.max(np.abs(res.u - u_ref)) <= 2e-7 * np.max(np.abs(u_ref))
    assert res.objective == pytest.approx(qp.objective(u_ref, x_ref), rel=1e-9)


@pytest.mark.skipif(not importlib.util.find_spec("numba"), reason="the Riccati path needs numba")
@pytest.mark.parametrize("model", [decoupled_model, coupled_model], ids=["decoupled", "coupled"])
def test_the_size_specialised_kernels_give_the_generic_kernels_result(model):
    """Two implementations of the same kernels: sizes as constants (``specialise: 0``, a
    generated module) and read from the arrays; the same iterates to rounding (1e-9)."""
    qp = make_problem(model, outputs=True)
    generic = solve_stage_qp(qp, {"specialise": 10**9})
    special = solve_stage_qp(qp, {"specialise": 0})
    assert special.iterations == generic.iterations
    assert np.max(np.abs(special.u - generic.u)) <= 1e-9 * np.max(np.abs(generic.u))
