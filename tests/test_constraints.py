"""Limits on the commanded setpoint (pmol.limits, the QP).

Independent truth: lifted (Toeplitz) models from tests/lifted.py (scipy transfer
functions, no pmol code), dense QPs solved by scipy.optimize (lsq_linear, SLSQP),
limits re-evaluated here with numpy differences, and an exact interval
recursion for the feasibility of shift + speed limits.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from scipy.optimize import lsq_linear, minimize, nnls

from pmol.errors import InputError, LearningError, ModelError, OptionalDependencyError
from pmol.limits import (
    ConstrainedShift,
    LimitsInfeasibleError,
    constrain_shift,
    setpoint_quantities,
)
from pmol.lti import DiscreteSS
from pmol.models import VehicleModel
from pmol.references import Route

from conftest import COUPLED, SEED_B
from lifted import lifted, stack, unstack

RTOL = 1e-9  # the only slack allowed on a limit


def model(table, dt):
    return VehicleModel.from_table("V", table, dt).discrete


def exact_inverse_shift(table, dt, ref):
    """The shift that makes the lifted model's output equal the route from t_1 on."""
    n = ref.shape[0]
    rd = ref - ref[:1]
    L = lifted(table, dt, n + 1)  # one sample more: s[n-1] moves y[n]
    Pa = L[3:, :-3]  # Pa[t, k] = H[t + 1 - k]: s[k] -> y[t + 1]
    target = np.vstack([rd[1:], rd[-1:]])
    return unstack(np.linalg.solve(Pa, stack(target))) - rd


def limit_values(ref, shift, dt):
    """|s|, |dc|/dt, |d2c|/dt^2 with c[-1] = c[-2] = r[0], by numpy differences."""
    c = ref + shift
    ext = np.vstack([ref[:1], ref[:1], c])
    return (
        np.abs(shift),
        np.abs(np.diff(ext, axis=0)[1:]) / dt,
        np.abs(np.diff(ext, n=2, axis=0)) / dt**2,
    )


def assert_within(ref, shift, dt, max_shift=None, max_speed=None, max_accel=None):
    for val, lim in zip(
        limit_values(ref, shift, dt), (max_shift, max_speed, max_accel), strict=True
    ):
        if lim is not None:
            assert val.max() <= lim * (1 + RTOL), (val.max(), lim)


def dense_objective(table, dt, s, s_hat, w):
    n = s.shape[0]
    d = stack(s - s_hat)
    y = lifted(table, dt, n) @ d
    return float(y[3:] @ y[3:] + w * d @ d)


def step_route(n, at, dt):
    ref = np.zeros((n, 3))
    ref[at:, 0] = 1.0
    ref[2 * at :, 1] = -0.5
    ref[:, 2] = 0.1 * np.sin(2 * np.pi * 0.5 * np.arange(n) * dt)
    return ref + np.array([4.0, 0.0, 1.0])


# -- no limit active ------------------------------------------------------------------------


def test_feasible_s_hat_is_returned_unchanged():
    dt = 0.02
    ref = step_route(120, 30, dt)
    P = model(SEED_B, dt)
    s_hat = 0.01 * np.sin(np.arange(120)[:, None] * dt * np.array([1.0, 2.0, 3.0]))
    res = constrain_shift(P, ref, s_hat, dt, max_shift=1.0, max_speed=100.0, max_accel=1e5)
    assert res.solver.status == "not needed"
    np.testing.assert_array_equal(res.shift, s_hat)
    assert res.cost_constrained == res.cost_unconstrained
    assert res.active_samples == 0


def test_axes_without_active_limit_keep_s_hat():
    """Decoupled loop, only x exceeds max_shift: y and z are solved and stay at s_hat."""
    dt = 0.02
    n = 150
    ref = step_route(n, 40, dt)
    ref[:, 1:] = ref[:1, 1:]  # only x moves
    P = model(SEED_B, dt)
    s_hat = exact_inverse_shift(SEED_B, dt, ref)
    s_hat[:, 1:] = 0.05 * np.sin(np.arange(n)[:, None] * dt * np.array([2.0, 3.0]))
    res = constrain_shift(P, ref, s_hat, dt, max_shift=0.3)
    assert res.solver.windows == 3  # decoupled: one QP per axis
    np.testing.assert_allclose(res.shift[:, 1:], s_hat[:, 1:], atol=1e-8)
    assert res.activity_of("max_shift", "x").active_samples > 0
    assert res.activity_of("max_shift", "y").active_samples == 0


# -- against dense formulations -------------------------------------------------------------


def test_box_only_matches_bounded_least_squares():
    """max_shift alone is a bounded least-squares problem: scipy's lsq_linear (BVLS)."""
    dt, n, w = 0.05, 60, 1e-4
    ref = step_route(n, 15, dt)
    P = model(COUPLED, dt)
    s_hat = exact_inverse_shift(COUPLED, dt, ref)
    a = 0.4
    res = constrain_shift(P, ref, s_hat, dt, max_shift=a, weight_shift=w)
    L = lifted(COUPLED, dt, n)[3:]  # rows of y[1..n-1]
    M = np.vstack([L, np.sqrt(w) * np.eye(3 * n)])
    ref_sol = lsq_linear(M, M @ stack(s_hat), bounds=(-a, a), method="bvls", tol=1e-14)
    np.testing.assert_allclose(res.shift, unstack(ref_sol.x), atol=2e-6)
    obj_ref = dense_objective(COUPLED, dt, unstack(ref_sol.x), s_hat, w)
    assert res.solver.objective == pytest.approx(obj_ref, rel=1e-7)
    assert np.max(np.abs(res.shift)) <= a


def test_all_limits_match_slsqp():
    """All three limits on a coupled loop, against a dense QP solved by SLSQP."""
    dt, n, w = 0.05, 40, 1e-4
    wp = np.array([[4.0, 0.0, 1.0], [5.0, 0.0, 1.0], [5.0, -0.5, 1.3]])
    ref = Route(wp, "minjerk", 0.6, 1.0).sample(dt).positions[:n]
    P = model(COUPLED, dt)
    s_hat = exact_inverse_shift(COUPLED, dt, ref)
    lim = {"max_shift": 0.5, "max_speed": 4.0, "max_accel": 40.0}
    res = constrain_shift(P, ref, s_hat, dt, weight_shift=w, **lim)
    assert {a.limit for a in res.activity if a.active_samples} == set(lim)  # all three bind

    L = lifted(COUPLED, dt, n)[3:]
    Q = 2 * (L.T @ L + w * np.eye(3 * n))
    sh = stack(s_hat)
    r = stack(ref)
    I = np.eye(n)
    D1 = np.kron(I - np.eye(n, k=-1), np.eye(3))
    D2 = D1 @ D1
    known1 = np.zeros(3 * n)
    known1[:3] = ref[0]  # c[-1] = r0
    known2 = np.zeros(3 * n)
    known2[:3], known2[3:6] = ref[0], -ref[0]  # c[-1] = c[-2] = r0

    def rows(s):
        c = r + s
        return np.concatenate(
            [
                lim["max_shift"] - np.abs(s),
                lim["max_speed"] * dt - np.abs(D1 @ c - known1),
                lim["max_accel"] * dt**2 - np.abs(D2 @ c - known2),
            ]
        )

    # two-sided linear rows, written out for SLSQP
    G = np.vstack([np.eye(3 * n), -np.eye(3 * n), D1, -D1, D2, -D2])
    h = np.concatenate(
        [
            np.full(3 * n, lim["max_shift"]),
            np.full(3 * n, lim["max_shift"]),
            lim["max_speed"] * dt - (D1 @ r - known1),
            lim["max_speed"] * dt + (D1 @ r - known1),
            lim["max_accel"] * dt**2 - (D2 @ r - known2),
            lim["max_accel"] * dt**2 + (D2 @ r - known2),
        ]
    )
    x0 = np.clip(sh, -lim["max_shift"], lim["max_shift"])
    out = minimize(
        lambda s: 0.5 * (s - sh) @ Q @ (s - sh),
        x0,
        jac=lambda s: Q @ (s - sh),
        constraints=[{"type": "ineq", "fun": lambda s: h - G @ s, "jac": lambda s: -G}],
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 1000},
    )
    assert out.success, out.message
    assert np.min(rows(out.x)) > -1e-7  # SLSQP's own solution is (nearly) feasible
    obj_ref = dense_objective(COUPLED, dt, unstack(out.x), s_hat, w)
    assert res.solver.objective == pytest.approx(obj_ref, rel=1e-7)
    assert res.solver.objective <= obj_ref * (1 + 1e-7)  # never worse than SLSQP
    # SLSQP is looser along the flat directions of the objective (w is small): the shifts
    # agree to 1e-4 m; optimality is certified by the KKT conditions below
    np.testing.assert_allclose(res.shift, unstack(out.x), atol=1e-4)
    assert_within(ref, res.shift, dt, **lim)
    # KKT: grad f + G_act' mu = 0 with mu >= 0 on the rows at their bound (NNLS)
    x = stack(res.shift)
    grad = Q @ (x - sh)
    slack = h - G @ x
    act = slack <= 1e-6 * np.abs(h).max()
    assert act.any() and slack.min() >= -1e-12
    mu, resid = nnls(G[act].T, -grad, maxiter=5000)
    xs = out.x
    act_s = h - G @ xs <= 1e-6 * np.abs(h).max()
    resid_s = nnls(G[act_s].T, -Q @ (xs - sh), maxiter=5000)[1]
    print(
        f"\nKKT residual: ours {resid / np.linalg.norm(grad):.2e}, SLSQP's "
        f"{resid_s / np.linalg.norm(Q @ (xs - sh)):.2e}; max |shift difference| "
        f"{np.max(np.abs(res.shift - unstack(out.x))):.2e} m"
    )
    assert resid <= 1e-8 * np.linalg.norm(grad), (resid, np.linalg.norm(grad))


# -- a step route: huge shifts --------------------------------------------------------------


def causal_clip(ref, s_hat, dt, max_shift, max_speed, max_accel):
    """The naive alternative: clip the shift, then rate- and acceleration-limit c causally.

    Speed and acceleration are kept; where they conflict with the shift limit the
    shift limit gives way (a limiter cannot look ahead).
    """
    c_hat = ref + np.clip(s_hat, -max_shift, max_shift)
    c = np.empty_like(c_hat)
    p2 = p1 = ref[0].copy()
    for t in range(ref.shape[0]):
        lo = np.maximum(p1 - max_speed * dt, 2 * p1 - p2 - max_accel * dt**2)
        hi = np.minimum(p1 + max_speed * dt, 2 * p1 - p2 + max_accel * dt**2)
        box_lo = np.maximum(lo, ref[t] - max_shift)
        box_hi = np.minimum(hi, ref[t] + max_shift)
        ok = box_lo <= box_hi
        lo, hi = np.where(ok, box_lo, lo), np.where(ok, box_hi, hi)
        c[t] = np.clip(c_hat[t], lo, np.maximum(lo, hi))
        p2, p1 = p1, c[t]
    return c - ref


def lifted_tracking_cost(table, dt, ref, shift):
    rd = ref - ref[:1]
    y = unstack(lifted(table, dt, ref.shape[0]) @ stack(rd + shift))
    return float(np.sum((rd - y)[1:] ** 2))


@pytest.mark.parametrize(
    "limits",
    [
        {"max_shift": 0.6},
        {"max_shift": 0.7, "max_speed": 2.5, "max_accel": 10.0},
    ],
    ids=["shift-only", "all-three"],
)
def test_step_route_limits_hold_and_beat_clipping(limits):
    dt, n = 0.01, 500
    ref = step_route(n, 120, dt)
    P = model(SEED_B, dt)
    s_hat = exact_inverse_shift(SEED_B, dt, ref)
    assert np.max(np.abs(s_hat)) > 100  # the step asks for huge shifts
    res = constrain_shift(P, ref, s_hat, dt, **limits)
    assert_within(ref, res.shift, dt, **limits)
    if len(limits) == 1:
        clipped = np.clip(s_hat, -limits["max_shift"], limits["max_shift"])
    else:
        clipped = causal_clip(ref, s_hat, dt, **limits)
    cost_qp = lifted_tracking_cost(SEED_B, dt, ref, res.shift)
    cost_clip = lifted_tracking_cost(SEED_B, dt, ref, clipped)
    print(f"\n{limits}: tracking cost QP {cost_qp:.4f} m^2, clipped {cost_clip:.4f} m^2")
    assert cost_qp < 0.9 * cost_clip, (cost_qp, cost_clip)
    assert res.cost_constrained == pytest.approx(cost_qp, rel=1e-9, abs=1e-12)
    # activity: peaks match an independent evaluation, the limits are used
    before = limit_values(ref, s_hat, dt)
    after = limit_values(ref, res.shift, dt)
    for k, name in enumerate(("max_shift", "max_speed", "max_accel")):
        if name not in limits:
            continue
        for ax, axis in enumerate("xyz"):
            act = res.activity_of(name, axis)
            assert act.peak_before == pytest.approx(before[k][:, ax].max(), rel=1e-12)
            assert act.peak_after == pytest.approx(after[k][:, ax].max(), rel=1e-12)
            assert act.peak_after <= act.bound
    assert res.activity_of("max_shift", "x").active_samples > 0


def test_repair_keeps_limits_exact_with_a_loose_solver():
    """OSQP at a loose tolerance leaves violations: the repair step must remove them all."""
    pytest.importorskip("osqp", reason='needs the "qp" extra: pip install "pmol[qp]"')
    dt, n = 0.01, 200
    ref = step_route(n, 50, dt)
    P = model(SEED_B, dt)
    s_hat = exact_inverse_shift(SEED_B, dt, ref)
    lim = {"max_shift": 0.7, "max_speed": 2.5, "max_accel": 10.0}
    loose = {"eps_abs": 1e-3, "eps_rel": 1e-3, "polishing": False, "max_iter": 4000}
    res = constrain_shift(P, ref, s_hat, dt, solver="osqp", solver_options=loose, **lim)
    assert res.solver.repaired > 0
    assert_within(ref, res.shift, dt, **lim)
    best = constrain_shift(P, ref, s_hat, dt, **lim)
    assert best.solver.objective <= res.solver.objective * (1 + 1e-9)


# -- receding windows -------------------------------------------------------------------------


def test_receding_windows_approach_the_full_horizon():
    dt, n = 0.01, 600
    ref = step_route(n, 150, dt)
    P = model(SEED_B, dt)
    s_hat = exact_inverse_shift(SEED_B, dt, ref)
    lim = {"max_shift": 0.7, "max_speed": 2.5, "max_accel": 10.0}
    full = constrain_shift(P, ref, s_hat, dt, **lim)
    gaps, errs = [], []
    for window in (60, 150, 400):
        res = constrain_shift(P, ref, s_hat, dt, window=window, **lim)
        assert_within(ref, res.shift, dt, **lim)
        gaps.append(res.solver.objective - full.solver.objective)
        errs.append(np.max(np.abs(res.shift - full.shift)))
    assert min(gaps) >= -1e-8 * full.solver.objective  # a window cannot beat the full QP
    assert gaps[0] > gaps[1] > gaps[2]
    assert errs[0] > errs[2]
    assert gaps[2] < 1e-4 * full.solver.objective
    # a window as long as the flight is the full-horizon QP
    same = constrain_shift(P, ref, s_hat, dt, window=n, **lim)
    np.testing.assert_allclose(same.shift, full.shift, atol=1e-9)


def test_window_too_short_says_so():
    dt, n = 0.01, 400
    ref = step_route(n, 100, dt)
    s_hat = exact_inverse_shift(SEED_B, dt, ref)
    with pytest.raises(LearningError, match="too short"):
        constrain_shift(
            model(SEED_B, dt),
            ref,
            s_hat,
            dt,
            window=6,
            max_shift=0.55,
            max_speed=2.5,
            max_accel=10.0,
        )


# -- infeasible limits ------------------------------------------------------------------------


def first_infeasible_interval(r, a, v, dt):
    """Exact: the reachable interval of c[t] under |c - r| <= a, |dc| <= v dt, c[-1] = r0."""
    lo = hi = r[0]
    for t in range(r.size):
        lo, hi = max(lo - v * dt, r[t] - a), min(hi + v * dt, r[t] + a)
        if lo > hi:
            return t
    return None


def test_infeasible_limits_name_limit_axis_and_sample():
    dt, n = 0.01, 300
    t = np.arange(n) * dt
    ref = np.zeros((n, 3))
    ref[:, 1] = 2.0 * t  # y moves at 2 m/s
    ref[:, 0] = 0.5 * t  # x at 0.5 m/s: fine
    s_hat = np.zeros((n, 3))
    s_hat[100, 0] = 1.0  # some limit is active, so a QP is needed
    a, v = 0.1, 1.5
    expect = first_infeasible_interval(ref[:, 1], a, v, dt)
    assert expect is not None and first_infeasible_interval(ref[:, 0], a, v, dt) is None
    with pytest.raises(LimitsInfeasibleError) as info:
        constrain_shift(model(SEED_B, dt), ref, s_hat, dt, max_shift=a, max_speed=v)
    err = info.value
    assert isinstance(err, InputError)
    assert (err.limit, err.axis, err.sample) == ("max_shift", "y", expect)
    msg = str(err)
    assert "max_shift" in msg and "axis y" in msg and f"sample {expect}" in msg
    assert "max_speed = 1.5 m/s" in msg
    # the smallest feasible max_shift: lagging at 1.5 m/s behind a 2 m/s ramp for 3 s
    # (c[0] can lead the start point by v dt at most)
    assert err.needed == pytest.approx(0.5 * (n - 1) * dt - v * dt, rel=1e-6)


# -- options, errors --------------------------------------------------------------------------


def test_osqp_backend_agrees_on_an_easy_problem():
    pytest.importorskip("osqp", reason='needs the "qp" extra: pip install "pmol[qp]"')
    dt, n = 0.05, 60
    ref = step_route(n, 15, dt)
    P = model(SEED_B, dt)
    s_hat = exact_inverse_shift(SEED_B, dt, ref)
    ipm = constrain_shift(P, ref, s_hat, dt, max_shift=0.5, weight_shift=1e-3)
    osq = constrain_shift(P, ref, s_hat, dt, max_shift=0.5, weight_shift=1e-3, solver="osqp")
    assert osq.solver.solver == "osqp"
    assert np.max(np.abs(osq.shift)) <= 0.5
    assert osq.solver.objective == pytest.approx(ipm.solver.objective, rel=1e-4)
    np.testing.assert_allclose(osq.shift, ipm.shift, atol=1e-3)


def test_missing_osqp_raises_optional_dependency(monkeypatch):
    monkeypatch.setitem(sys.modules, "osqp", None)
    dt = 0.05
    ref = step_route(40, 10, dt)
    s_hat = exact_inverse_shift(SEED_B, dt, ref)
    with pytest.raises(OptionalDependencyError, match=r"pmol\[qp\]"):
        constrain_shift(model(SEED_B, dt), ref, s_hat, dt, max_shift=0.5, solver="osqp")


def test_bad_input_is_named():
    dt = 0.05
    P = model(SEED_B, dt)
    ref = np.zeros((20, 3))
    with pytest.raises(InputError, match="max_speed"):
        constrain_shift(P, ref, ref, dt, max_speed=-1.0)
    with pytest.raises(InputError, match="s_hat"):
        constrain_shift(P, ref, np.zeros((19, 3)), dt)
    with pytest.raises(InputError, match="window"):
        constrain_shift(P, ref, ref, dt, max_shift=1.0, window=1)
    with pytest.raises(InputError, match="solver"):
        constrain_shift(P, ref, ref, dt, solver="cvx")
    with pytest.raises(ModelError):
        constrain_shift(P, ref, ref, 0.01)  # dt differs from the model's
    biproper = DiscreteSS(P.A, P.B, P.C, np.eye(3), dt)
    with pytest.raises(ModelError, match="strictly proper"):
        constrain_shift(biproper, ref, ref, dt)


def test_result_frame_and_quantities():
    pytest.importorskip("pandas", reason='needs the "frame" extra: pip install "pmol[frame]"')
    dt, n = 0.01, 200
    ref = step_route(n, 50, dt)
    s_hat = exact_inverse_shift(SEED_B, dt, ref)
    res = constrain_shift(model(SEED_B, dt), ref, s_hat, dt, max_shift=0.6, max_speed=3.0)
    assert isinstance(res, ConstrainedShift)
    df = res.to_frame()
    assert list(df["limit"].unique()) == ["max_shift", "max_speed"]
    assert len(df) == 6 and (df["peak_after"] <= df["bound"]).all()
    q = setpoint_quantities(ref, res.shift, dt)
    ind = limit_values(ref, res.shift, dt)
    np.testing.assert_allclose(np.abs(q["max_speed"]), ind[1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.abs(q["max_accel"]), ind[2], rtol=0, atol=1e-9)


def test_clarabel_reaches_the_same_optimum_and_meets_the_limits():
    """Clarabel, an independent interior-point solver, as a check of the default (PIQP)."""
    pytest.importorskip("clarabel", reason='needs the "qp" extra: pip install "pmol[qp]"')
    dt, n, w = 0.05, 40, 1e-4
    wp = np.array([[4.0, 0.0, 1.0], [5.0, 0.0, 1.0], [5.0, -0.5, 1.3]])
    ref = Route(wp, "minjerk", 0.6, 1.0).sample(dt).positions[:n]
    P = model(COUPLED, dt)
    s_hat = exact_inverse_shift(COUPLED, dt, ref)
    lim = {"max_shift": 0.5, "max_speed": 4.0, "max_accel": 40.0}
    ours = constrain_shift(P, ref, s_hat, dt, weight_shift=w, **lim)
    theirs = constrain_shift(P, ref, s_hat, dt, weight_shift=w, solver="clarabel", **lim)
    assert theirs.solver.solver == "clarabel" and theirs.solver.status == "solved"
    assert theirs.solver.objective == pytest.approx(ours.solver.objective, rel=1e-6)
    assert ours.solver.objective <= theirs.solver.objective * (1 + 1e-9)
    assert_within(ref, theirs.shift, dt, **lim)
