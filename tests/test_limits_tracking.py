"""Constrained tracking QP (pmol.limits): the ILC update with output bounds.

Independent truth: the same problem written in the dense lifted form (a lower-triangular
Toeplitz matrix from impulse responses computed by scipy.signal, differences and bounds
as dense rows) and solved by Clarabel at tight tolerances; the banded form is solved by
the default solver (PIQP). The peer's plant (IterativeLearningControl2.jl's double-mass
servo under a series PID) is built with python-control.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal, sparse

from pmol.errors import InputError
from pmol.limits import constrain_shift, solve_tracking_qp, tracking_objective
from pmol.lti import DiscreteSS
from pmol.models import VehicleModel

from conftest import COUPLED

clarabel = pytest.importorskip("clarabel", reason="needs clarabel (pip install 'pmol[qp]')")


def lifted_dense(G: DiscreteSS, n: int) -> np.ndarray:
    """``(n ny, n nu)`` sample-major lifted map by scipy.signal impulse responses."""
    ny, nu = G.n_outputs, G.n_inputs
    L = np.zeros((n * ny, n * nu))
    for j in range(nu):
        u = np.zeros((n, nu))
        u[0, j] = 1.0
        _, y, _ = signal.dlsim((G.A, G.B, G.C, G.D, G.dt), u)
        y = np.asarray(y).reshape(n, ny)
        for s in range(n):
            L[s * ny :, s * nu + j] = y[: n - s].ravel()
    return L


def dense_solve(
    G, target, dt, *, y0, s_prev, weight, rho, lam, ref=None, start=None,
    max_shift=None, max_speed=None, max_accel=None, y_min=None, y_max=None,
):  # fmt: skip
    """The same QP in the lifted form, by Clarabel (module doc)."""
    n, ny = target.shape
    nu = G.n_inputs
    L = lifted_dense(G, n)
    W = np.diag(np.broadcast_to(weight, (ny,)).astype(float))
    Wb = np.kron(np.eye(n), W)
    M = Wb @ L
    e = Wb @ (target - y0).ravel()
    Pq = 2 * (M.T @ M + (rho + lam) * np.eye(n * nu))
    q = -2 * (M.T @ e + rho * s_prev.ravel())
    rows, rhs = [], []
    if max_shift is not None:
        rows += [np.eye(n * nu), -np.eye(n * nu)]
        rhs += [np.full(n * nu, max_shift)] * 2
    if ref is not None:
        st = ref[0] if start is None else start
        D1 = np.kron(np.eye(n) - np.eye(n, k=-1), np.eye(nu))
        k1 = np.zeros(n * nu)
        k1[:nu] = st
        k2 = np.zeros(n * nu)
        k2[:nu], k2[nu : 2 * nu] = st, -st
        r = ref.ravel()
        for D, k, lim, o in ((D1, k1, max_speed, 1), (D1 @ D1, k2, max_accel, 2)):
            if lim is None:
                continue
            base = D @ r - k  # the difference of c = ref + s is base + D s
            rows += [D, -D]
            rhs += [lim * dt**o - base, lim * dt**o + base]
    for bound, sign in ((y_max, 1.0), (y_min, -1.0)):
        if bound is None:
            continue
        b = np.broadcast_to(bound, (n, ny)).ravel()
        keep = np.isfinite(b)
        keep[:ny] = False  # y[0] is not moved by any shift (D = 0)
        rows.append(sign * L[keep])
        rhs.append(sign * (b - y0.ravel())[keep])
    A = sparse.csc_matrix(np.vstack(rows))
    b = np.concatenate(rhs)
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.tol_gap_abs = s.tol_gap_rel = s.tol_feas = 1e-12
    s.max_iter = 500
    sol = clarabel.DefaultSolver(
        sparse.triu(sparse.csc_matrix(Pq), format="csc"), q, A, b,
        [clarabel.NonnegativeConeT(b.size)], s,
    ).solve()  # fmt: skip
    assert str(sol.status).endswith("Solved"), sol.status
    return np.asarray(sol.x).reshape(n, nu)


def peer_plants():
    """Gr (reference -> position) and Gu (plant input -> position), ZOH at 0.02 s."""
    ct = pytest.importorskip("control")

    def double_mass(Jm=1.0, Jl=1.0, k=100.0, c0=1.0, c1=1.0, c2=1.0):
        A = [[0, 1, 0, 0], [-k / Jm, -(c1 + c0) / Jm, k / Jm, c1 / Jm], [0, 0, 0, 1],
             [k / Jl, c1 / Jl, -k / Jl, -(c1 + c2) / Jl]]  # fmt: skip
        return ct.ss(A, [[0], [1 / Jm], [0], [0]], [[1, 0, 0, 0]], 0)

    s = ct.tf("s")
    pid = 10 * (1 + 1 / s) * (s + 1) / (0.02 * s + 1)  # series PID(10, 1, 1), 0.02 s low pass
    ts, G = 0.02, double_mass()
    Gr = ct.c2d(ct.ss(ct.feedback(G * pid)), ts, "zoh")
    Gu = ct.c2d(ct.ss(ct.feedback(G, pid)), ts, "zoh")
    mk = lambda g, name: DiscreteSS(g.A, g.B, g.C, g.D, ts, name)  # noqa: E731
    t = np.arange(0, 3 * np.pi + 1e-12, ts)
    x = np.sin(t)
    r = np.sign(np.sign(x) * ((np.abs(x) + 0.01) ** 0.2 - 0.01**0.2))[:, None]
    return mk(Gr, "Gr"), mk(Gu, "Gu"), r, ts


def test_peer_double_mass_with_only_a_shift_bound_solves_as_the_dense_qp():
    """|s| <= 25 on the 472-sample servo (the old interior point said "primal infeasible")."""
    Gr, Gu, r, ts = peer_plants()
    assert r.shape[0] == 472
    y0 = Gr.run(r)
    kw = dict(y0=y0, s_prev=np.zeros_like(r), weight=np.sqrt(1000.0), rho=0.0, lam=0.001)
    sol = solve_tracking_qp(Gu, r, ts, max_shift=25.0, **kw)
    assert sol.solver.status == "solved"
    truth = dense_solve(Gu, r, ts, max_shift=25.0, **kw)
    obj_truth = tracking_objective(Gu, truth, r, **kw)
    assert sol.objective == pytest.approx(obj_truth, rel=1e-6)
    np.testing.assert_allclose(sol.outputs, y0 + Gu.run(truth), atol=1e-6)
    assert np.max(np.abs(sol.shift)) <= 25.0
    assert any(a.bound == "max_shift" and a.active_samples > 0 for a in sol.activity)


def test_peer_output_bound_holds_exactly_and_matches_the_dense_qp():
    """The peer's constrained case: |a| <= 25 and |y| <= 1.1 on the predicted output."""
    Gr, Gu, r, ts = peer_plants()
    y0 = Gr.run(r)
    kw = dict(y0=y0, s_prev=np.zeros_like(r), weight=np.sqrt(1000.0), rho=0.0, lam=0.001)
    bounds = dict(max_shift=25.0, y_min=-1.1, y_max=1.1)
    sol = solve_tracking_qp(Gu, r, ts, **bounds, **kw)
    truth = dense_solve(Gu, r, ts, **bounds, **kw)
    assert sol.objective == pytest.approx(tracking_objective(Gu, truth, r, **kw), rel=1e-6)
    pred = y0 + Gu.run(sol.shift)  # the prediction, recomputed here
    assert np.max(np.abs(pred)) <= 1.1  # zero tolerance
    np.testing.assert_allclose(sol.outputs, pred, rtol=0, atol=1e-12)
    act = {a.bound: a.active_samples for a in sol.activity}
    assert act["y_max"] > 0 and act["y_min"] > 0


@pytest.mark.parametrize("decoupled", [True, False], ids=["decoupled", "coupled"])
def test_every_bound_and_the_adjustment_penalty_match_the_dense_qp(decoupled):
    """3 axes, rho and lambda, shift/speed/acceleration limits on c = ref + s, a geofence box."""
    dt, n = 0.05, 50
    table = {a: {"num": [16.0], "den": [1.0, 5.6, 16.0]} for a in "xyz"} if decoupled else COUPLED
    G = VehicleModel.from_table("G", table, dt).discrete
    t = np.arange(n) * dt
    ref = np.column_stack([np.sin(t), 0.5 * t, 0.2 * np.cos(2 * t)]) + [1.0, 0.0, 2.0]
    target = ref - ref[:1]
    rng = np.random.default_rng(2)
    y0 = 0.2 * G.run(target)
    s_prev = 0.3 * rng.standard_normal((n, 3)) * 0.1
    kw = dict(y0=y0, s_prev=s_prev, weight=np.array([1.0, 2.0, 0.5]), rho=0.05, lam=1e-3)
    bounds = dict(
        ref=ref, max_shift=0.6, max_speed=3.0, max_accel=25.0,
        y_min=np.array([-0.3, -np.inf, -0.1]), y_max=np.array([0.8, 0.9, np.inf]),
    )  # fmt: skip
    sol = solve_tracking_qp(G, target, dt, **bounds, **kw)
    truth = dense_solve(G, target, dt, **bounds, **kw)
    obj_truth = tracking_objective(G, truth, target, **kw)
    assert sol.objective == pytest.approx(obj_truth, rel=1e-6)
    np.testing.assert_allclose(sol.shift, truth, atol=1e-6)
    np.testing.assert_allclose(sol.outputs, y0 + G.run(truth), atol=1e-6)
    assert sol.solver.windows == (3 if decoupled else 1)  # decoupled: axis by axis
    # every bound, recomputed here with zero tolerance
    c = np.vstack([ref[:1], ref[:1], ref + sol.shift])
    d1 = np.diff(c, axis=0)
    assert np.max(np.abs(sol.shift)) <= 0.6
    assert np.max(np.abs(d1[1:] / dt)) <= 3.0
    assert np.max(np.abs(np.diff(d1, axis=0) / dt**2)) <= 25.0
    pred = y0 + G.run(sol.shift)
    assert np.all(pred >= bounds["y_min"]) and np.all(pred <= bounds["y_max"])
    assert sol.active_samples > 0


def test_the_limits_problem_is_one_case_of_the_tracking_qp():
    """constrain_shift == solve_tracking_qp with G = P, target P s_hat, centre s_hat (mask t0)."""
    dt, n, w = 0.05, 60, 1e-4
    P = VehicleModel.from_table("P", COUPLED, dt).discrete
    t = np.arange(n) * dt
    ref = np.column_stack([np.minimum(t, 1.5), 0.3 * np.sin(2 * t), np.zeros(n)]) + [4, 0, 1]
    s_hat = 0.8 * np.sin(5 * t)[:, None] * np.array([1.0, 0.5, 0.2])
    lim = dict(max_shift=0.5, max_speed=2.0, max_accel=30.0)
    a = constrain_shift(P, ref, s_hat, dt, weight_shift=w, **lim)
    b = solve_tracking_qp(P, P.run(s_hat), dt, s_prev=s_hat, rho=w, ref=ref, **lim)
    # the tracking objective also counts t_0, which no shift moves: the same minimiser
    np.testing.assert_allclose(b.shift, a.shift, atol=1e-6)


def test_bad_tracking_input_is_named():
    Gr, Gu, r, ts = peer_plants()
    with pytest.raises(InputError, match="target"):
        solve_tracking_qp(Gu, r[:, 0], ts)
    with pytest.raises(InputError, match="ref"):
        solve_tracking_qp(Gu, r, ts, max_speed=1.0)
    with pytest.raises(InputError, match="y_min"):
        solve_tracking_qp(Gu, r, ts, y_min=1.0, y_max=0.0)
    with pytest.raises(InputError, match="y_min/y_max"):  # y[0] = 0 cannot be moved
        solve_tracking_qp(Gu, r, ts, y_min=0.5)
    with pytest.raises(InputError, match="rho"):
        solve_tracking_qp(Gu, r, ts, rho=-1.0)
