"""Constrained ILC (pmol.ilc, run_trials(bounds=...), [iterations] with [limits]).

Independent truths: the QP checked against a dense lifted solve (impulse responses by
scipy.signal, the KKT system for the equality-only case, scipy.optimize's SLSQP with the
bounds as dense rows otherwise) and against pmol's Riccati norm-optimal law when no bound
is active; every bound recomputed here from the flown or commanded signals; the peer's
constrained case (IterativeLearningControl2.jl, tests/ilc_peer.py) against its asserted
value.
"""

from __future__ import annotations

import contextlib
import json

import numpy as np
import pytest
from scipy import optimize, signal

import ilc_peer as peer
from pmol.errors import InputError
from pmol.ilc import IlcLaw, TrialBounds, constrained_update, run_trials
from pmol.limits import LimitsInfeasibleError
from pmol.models import VehicleModel
from pmol.scenario import parse_scenario, run_scenario

SECOND = {"num": [16.0], "den": [1.0, 5.6, 16.0]}
FAST = {"num": [36.0], "den": [1.0, 8.4, 36.0]}
SLOWER = {"num": [25.0], "den": [1.0, 6.0, 25.0]}


def lifted(G, n):
    """SISO lifted map ``(n, n)`` from scipy.signal's impulse response (no pmol code)."""
    _, h = signal.dimpulse((G.A, G.B, G.C, G.D, G.dt), n=n)
    return np.tril(np.array([[h[0][t - s, 0] if t >= s else 0.0 for s in range(n)]
                             for t in range(n)]))  # fmt: skip


def _siso(dt):
    from pmol.lti import zoh

    A = np.array([[0.0, 1.0], [-16.0, -5.6]])
    return zoh(A, np.array([[0.0], [16.0]]), np.array([[1.0, 0.0]]), np.zeros((1, 1)), dt)


def dense_objective(T, r, h, s, lam, rho, step):
    y = r - h
    target = y + step * (r - y)

    def f(x):
        e = target - (y + T @ (x - s))
        return e @ e + lam * (x - s) @ (x - s) + rho * x @ x

    return f


def test_equality_only_update_is_the_kkt_solution():
    """No bound active: the QP's shift solves the dense normal equations (KKT, no rows)."""
    G = _siso(0.05)
    n = 60
    t = np.arange(n) * 0.05
    r = np.sin(2 * t)
    T = lifted(G, n)
    rng = np.random.default_rng(0)
    s = 0.1 * rng.standard_normal(n)
    h = r - (T @ (r + s)) * 0.9  # a mismatched last trial
    lam, rho, step = 1e-3, 2e-3, 0.7
    sol = constrained_update(G, r[:, None], h[:, None], s[:, None], TrialBounds(max_shift=100.0),
                             lam=lam, rho=rho, step=step)  # fmt: skip
    y = r - h
    target = y + step * (r - y)
    # stationarity: T'(target - y - T(x - s)) = lam (x - s) + rho x
    K = T.T @ T + (lam + rho) * np.eye(n)
    x = np.linalg.solve(K, T.T @ (target - y + T @ s) + lam * s)
    np.testing.assert_allclose(sol.shift[:, 0], x, atol=1e-7)


def test_bounded_update_matches_a_dense_slsqp_solve():
    """Shift, speed and output bounds active: same objective as SLSQP on the dense problem."""
    dt, n = 0.05, 40
    G = _siso(dt)
    t = np.arange(n) * dt
    r = np.minimum(t, 1.0)
    T = lifted(G, n)
    s = np.zeros(n)
    h = r - T @ r
    b = TrialBounds(max_shift=0.3, max_speed=1.6, geofence_max=0.98)
    lam, rho, step = 1e-4, 0.0, 1.0
    sol = constrained_update(G, r[:, None], h[:, None], s[:, None], b, lam=lam, rho=rho, step=step)
    f = dense_objective(T, r, h, s, lam, rho, step)
    D1 = np.eye(n) - np.eye(n, k=-1)
    y = r - h
    cons = [
        {"type": "ineq", "fun": lambda x: 0.3 - np.abs(x)},
        {"type": "ineq", "fun": lambda x: 1.6 * dt - np.abs(D1 @ (r + x) - np.r_[r[0], 0 * r[1:]])},
        {"type": "ineq", "fun": lambda x: (0.98 - (y + T @ (x - s)))[1:]},
    ]
    ref = optimize.minimize(f, sol.shift[:, 0] * 0, constraints=cons, method="SLSQP",
                            options={"maxiter": 500, "ftol": 1e-14})  # fmt: skip
    assert ref.success, ref.message
    assert f(sol.shift[:, 0]) == pytest.approx(ref.fun, rel=1e-5, abs=1e-10)
    np.testing.assert_allclose(sol.shift[:-1, 0], ref.x[:-1], atol=2e-4)
    assert np.max(np.abs(sol.shift)) <= 0.3
    assert np.max((y + T @ (sol.shift[:, 0] - s))[1:]) <= 0.98
    assert {a.bound for a in sol.activity if a.active_samples} >= {"y_max"}


def test_inactive_bounds_give_the_riccati_norm_optimal_update():
    """step 1, wide bounds: the QP equals IlcLaw.update (norm-optimal) on the reachable samples."""
    dt, n = 0.02, 300
    P = VehicleModel.from_table("P", {"x": SECOND, "y": FAST, "z": SLOWER}, dt)
    T = VehicleModel.from_table("T", {"x": FAST, "y": SLOWER, "z": SECOND}, dt)
    t = np.arange(n) * dt
    r = np.column_stack([np.sin(t), np.minimum(t, 2.0), 0.3 * np.cos(3 * t) - 0.3])
    law = IlcLaw.design("norm-optimal", P, lam=1e-4)
    s = 0.01 * np.sin(5 * t)[:, None] * np.ones(3)
    h = r - T.discrete.run(r + s)
    sol = constrained_update(P.discrete, r, h, s, TrialBounds(max_shift=50.0), lam=1e-4)
    np.testing.assert_allclose(sol.shift[:-1], law.update(s, h)[:-1], atol=1e-7)


def _route(n=250, dt=0.02):
    t = np.arange(n) * dt
    x = 2.0 * np.clip((t - 0.5) / 1.5, 0, 1) ** 2 * (3 - 2 * np.clip((t - 0.5) / 1.5, 0, 1))
    return np.column_stack([x, 0.8 * np.sin(1.5 * t), np.zeros(n)]), dt


def _flown_outputs(res):
    return res.route - res.errors  # (trials, N, 3): the flown positions


@pytest.mark.parametrize("truth_is_model", [True, False], ids=["exact-model", "mismatched"])
def test_geofence_and_overshoot_hold_on_the_flown_trials(truth_is_model):
    """A linear truth: every output bound met on the flown trials from trial 2 (index 1)."""
    r, dt = _route()
    P = VehicleModel.from_table("P", {a: FAST for a in "xyz"}, dt)
    truth = P if truth_is_model else VehicleModel.from_table("T", {a: SLOWER for a in "xyz"}, dt)
    b = TrialBounds(max_shift=0.5, geofence_max=[2.01, 10.0, 10.0], max_overshoot=0.02)
    res = run_trials(truth, P, r, trials=5, law="norm-optimal", lam=1e-4, bounds=b)
    y = _flown_outputs(res)
    hi = np.minimum([2.01, 10.0, 10.0], r.max(axis=0) + 0.02)
    lo = r.min(axis=0) - 0.02
    first = 1 if truth_is_model else 2  # the mismatched truth's first QP predicts from trial 0
    for j in range(first, 5):
        assert np.all(y[j, 1:] <= hi) and np.all(y[j, 1:] >= lo), j
    assert res.constraints.worst_violation(first) <= 0
    # learning still works within the bounds
    assert res.rms_from_t1[-1] < 0.25 * res.rms_from_t1[0]
    frame = res.to_frame()
    assert list(frame["qp_status"][1:]) == ["solved"] * 4
    act = res.activity_frame()
    assert set(act["bound"]) == {"max_shift", "y_min", "y_max"}
    assert (act[act.trial >= first]["violation"] <= 0).all()


def _scenario(limits, trials=3, start="transfer"):
    return {
        "name": "constrained",
        "dt": 0.02,
        "reference": {
            "waypoints": [[0, 0, 1], [2, 0, 1], [2, 1.5, 1]],
            "shape": "minjerk",
            "segment_time": 1.5,
            "final_hold": 1.0,
        },  # fmt: skip
        "vehicles": {"A": {a: SECOND for a in "xyz"}, "B": {a: FAST for a in "xyz"}},
        "target": {"vehicle": "B"},
        "sources": [{"vehicle": "A", "lead": 1}],
        "learning": {"law": "exact", "robust_filter": {"kind": "none"}},
        "limits": limits,
        "truth": {"noise_std": 0.0005, "seed": 3, "vehicles": {"B": {a: SLOWER for a in "xyz"}}},
        "iterations": {
            "trials": trials,
            "law": "norm-optimal",
            "gains": {"lam": 1e-4},
            "start": start,
        },  # fmt: skip
    }


@pytest.mark.parametrize("start", ["transfer", "zero"])
def test_iterations_with_speed_and_accel_limits_meet_them_on_every_trial(start):
    """[iterations] + max_speed/max_accel: every trial's commanded setpoint within them.

    Measured here on ``c = ref + shift`` by finite differences from rest at the start
    point, tolerance 1e-9 of the limit (the QP tightens by its margin, 1e-9 relative).
    """
    lim = {"max_shift": 0.6, "max_speed": 2.6, "max_accel": 7.0}  # route: 2.5 m/s, 5.1 m/s^2
    res = run_scenario(parse_scenario(_scenario(lim, start=start)))
    tr = res.trials
    ref, origin = res.target.route, res.target.start
    for j in range(tr.trials):
        c = np.vstack([origin, origin, ref + tr.shifts[j]])
        v = np.diff(c, axis=0)[1:] / 0.02
        a = np.diff(c, n=2, axis=0) / 0.02**2
        assert np.max(np.abs(tr.shifts[j])) <= 0.6 * (1 + 1e-9), j
        assert np.max(np.abs(v)) <= 2.6 * (1 + 1e-9), j
        assert np.max(np.abs(a)) <= 7.0 * (1 + 1e-9), j
    # the limits bind and learning still helps
    m = res.metrics()
    cons = m["trials"]["constraints"]
    assert all(c["met"] for c in cons)
    assert any(k.startswith("max_accel") for c in cons[1:] for k in c["active"])
    rms = m["trials"]["rms_error_m"]
    assert rms[-1] < 0.3 * m["target"]["rms_error_without_learning_m"]
    assert rms[-1] < rms[0] and rms[-1] < rms[1]


def test_pmol_run_writes_the_trial_constraints_to_the_report(tmp_path):
    import tomli_w

    from pmol.cli import main

    lim = {"max_speed": 2.2, "max_accel": 8.0, "geofence_min": [-0.05, -0.3, 0.95],
           "geofence_max": [2.03, 1.53, 1.05], "max_overshoot": 0.05}  # fmt: skip
    p = tmp_path / "c.toml"
    p.write_text(tomli_w.dumps(_scenario(lim, trials=2)))
    with contextlib.redirect_stdout(None):
        assert main(["run", str(p), "--out", str(tmp_path / "o")]) == 0
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    cons = m["trials"]["constraints"]
    assert [c["trial"] for c in cons] == [0, 1, 2]
    # a mismatched truth with noise: the first QP predicts the change from trial 0 on the
    # model (measured: 3.2 mm over the geofence in trial 1), trial 2 meets every bound
    assert cons[1]["max_violation"] < 0.01 and cons[2]["met"]
    assert m["limits"]["geofence_max_m"] == [2.03, 1.53, 1.05]
    html = (tmp_path / "o" / "report.html").read_text()
    assert "active bounds (samples)" in html
    assert "trial_constraints" in html
    # [iterations] output_margin = 5 mm: the updates leave room for the model error
    data = _scenario(lim, trials=2)
    data["iterations"]["output_margin"] = 0.005
    cons = run_scenario(parse_scenario(data)).metrics()["trials"]["constraints"]
    assert cons[1]["met"] and cons[2]["met"]


def test_an_infeasible_combination_is_refused_naming_the_field():
    r, dt = _route()
    P = VehicleModel.from_table("P", {a: FAST for a in "xyz"}, dt)
    b = TrialBounds(max_shift=0.05, max_speed=0.5)  # the route moves at up to 2 m/s
    with pytest.raises(LimitsInfeasibleError) as exc:
        run_trials(P, P, r, trials=2, law="norm-optimal", bounds=b)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("limits.max_shift")
    # output bounds that no shift within max_shift meets: named as the scenario writes them
    b = TrialBounds(max_shift=0.05, geofence_max=[1.0, 5.0, 5.0], where="limits.")
    with pytest.raises(InputError) as exc:
        run_trials(P, P, r, trials=2, law="norm-optimal", bounds=b)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("limits.geofence_max")
    # through the scenario: the same one-line refusal
    bad = _scenario({"max_shift": 0.05, "max_speed": 0.5})
    with pytest.raises(LimitsInfeasibleError, match=r"^limits\.max_shift"):
        run_scenario(parse_scenario(bad))


def _peer_constrained():
    r = np.zeros((peer.N, 3))
    r[:, 0] = np.sign(peer.reference())  # the peer's hard-step reference sign(funnysin(t))
    Gr, Gu = peer.vehicle("Gr"), peer.vehicle("Gu")
    return r, Gr, Gu


PEER_BOUNDS = TrialBounds(max_shift=25.0, geofence_min=-1.1, geofence_max=1.1)


def _peer_checks(res):
    y = _flown_outputs(res)
    assert np.max(np.abs(res.shifts)) <= 25.0
    assert np.max(np.abs(y[1:])) <= 1.1  # every trial after the first
    assert np.max(np.abs(y[0])) > 1.2  # trial 1 flies before any QP, as the peer's
    assert res.constraints.worst_violation(1) <= 0
    return [peer.error_norm(e) for e in res.errors]


def test_peer_constrained_case_with_the_peers_parameters_reproduces_its_number():
    """ConstrainedILC(Q = 1000, R = 0.001, alpha = 1): step 1/2, lam = rho = 5e-7, at the input.

    The learned signal is the plant input ``a`` through ``Gu`` (``entry="input"``, the
    peer's :input); ``|a| <= 25`` is the shift bound, ``|y| <= 1.1`` the geofence; the
    model flies (the peer's test has no ``actual``).
    """
    r, Gr, Gu = _peer_constrained()
    law = IlcLaw.design("norm-optimal", Gu, lam=5e-7, rho=5e-7)
    res = run_trials((Gr, Gu), Gu, r, trials=5, law=law, bounds=PEER_BOUNDS, step=0.5,
                     entry="input", check="off")  # fmt: skip
    norms = _peer_checks(res)
    assert norms[-1] == pytest.approx(peer.PEER["constrained"], rel=1e-6)
    # the overshoot bound 0.1 on the +-1 route is the same box
    b = TrialBounds(max_shift=25.0, max_overshoot=0.1)
    res2 = run_trials((Gr, Gu), Gu, r, trials=5, law=law, bounds=b, step=0.5,
                      entry="input", check="off")  # fmt: skip
    np.testing.assert_allclose(res2.errors, res.errors, atol=1e-7)


def test_peer_constrained_case_pmol_meets_every_bound_from_trial_2_and_beats_the_peer():
    """pmol's norm-optimal law (lam 1e-6, step 1) on the same case, at the input."""
    r, Gr, Gu = _peer_constrained()
    law = IlcLaw.design("norm-optimal", Gu, lam=1e-6)
    res = run_trials((Gr, Gu), Gu, r, trials=5, law=law, bounds=PEER_BOUNDS, entry="input",
                     check="off")  # fmt: skip
    norms = _peer_checks(res)
    assert norms[-1] <= peer.PEER["constrained"]
    assert all(b < a for a, b in zip(norms, norms[1:], strict=False))


def test_other_laws_are_projected_onto_the_bounds():
    """p and gradient laws with bounds: every bound met on the flown trials (truth = model)."""
    r, dt = _route()
    P = VehicleModel.from_table("P", {a: FAST for a in "xyz"}, dt)
    b = TrialBounds(max_shift=0.3, max_speed=2.2, max_accel=9.0, max_overshoot=0.01)
    for law, gains in (("p", {"kp": 0.8}), ("gradient", {})):
        res = run_trials(P, P, r, trials=4, law=law, bounds=b, check="off", **gains)
        assert res.constraints.worst_violation(1) <= 0, law
        assert res.rms[-1] < res.rms[0], law


def test_an_output_margin_absorbs_the_model_error_of_the_peers_mismatched_truth():
    """The peer's truth (Jl = 1.5) flies: with a 5 mm margin |y| <= 1.1 holds from trial 4.

    Without it the flown peak approaches 1.1 from above (1.1143, 1.1005, 1.1001 in
    trials 3-5): the prediction about the last trial is only as good as the model's
    prediction of the change.
    """
    r, Gr, Gu = _peer_constrained()
    truth = (peer.vehicle("Gr", True), peer.vehicle("Gu", True))
    law = IlcLaw.design("norm-optimal", Gu, lam=1e-6)
    b = TrialBounds(max_shift=25.0, geofence_min=-1.1, geofence_max=1.1, output_margin=0.005)
    res = run_trials(truth, Gu, r, trials=5, law=law, bounds=b, entry="input", check="off")
    y = _flown_outputs(res)
    assert np.max(np.abs(y[3:])) <= 1.1
    assert res.constraints.worst_violation(3) <= 0
    sols = [s for s in res.constraints.solutions if s is not None]
    assert all(np.max(np.abs(s.outputs[1:])) <= 1.1 - 0.005 for s in sols)  # the QP's own
    with pytest.raises(InputError, match="output_margin"):
        TrialBounds(output_margin=-1.0)


def test_overshoot_band_includes_the_start_point_as_the_transfer_does():
    """A route that steps away from its start: the vehicle starts at 0, inside the band."""
    from pmol.limits import output_box

    r = np.zeros((50, 3))
    r[:, 0] = 1.0  # a 1 m step at t0 on x; y, z stay
    lo, hi = TrialBounds(max_overshoot=0.1).output_box(r)
    np.testing.assert_allclose(lo, [-0.1, -0.1, -0.1])
    np.testing.assert_allclose(hi, [1.1, 0.1, 0.1])
    box = output_box(r, start=np.zeros(3), max_overshoot=0.1)  # the transfer's
    np.testing.assert_allclose(box.lo, lo)
    np.testing.assert_allclose(box.hi, hi)


def test_relative_violation_of_a_bound_at_zero_stays_a_length():
    """A floor at the start height (0 m in deviations): 1 um over it is 1e-6, not 1e294."""
    from pmol.ilc import TrialActivity

    at_zero = TrialActivity(0, "geofence_min", 2, 0.0, 3, 0.0, 1e-6, "solved", 10)
    far = TrialActivity(0, "geofence_max", 0, 4.0, 3, 4.0, 0.02, "solved", 10)
    assert at_zero.relative == pytest.approx(1e-6)
    assert far.relative == pytest.approx(0.005)


def test_an_empty_or_misplaced_box_names_the_field_that_made_it():
    r = np.zeros((20, 3))
    r[:, 0] = np.linspace(0.0, 1.0, 20)
    with pytest.raises(InputError, match=r"^limits\.geofence_max: .*not empty.*geofence_min"):
        TrialBounds(geofence_min=0.5, geofence_max=0.2, where="limits.").output_box(r)
    with pytest.raises(InputError, match=r"^limits\.max_overshoot: .*not empty.*geofence_min"):
        TrialBounds(geofence_min=[1.2, -1, -1], max_overshoot=0.1, where="limits.").output_box(r)
    with pytest.raises(InputError, match=r"^limits\.geofence_min: .*start point"):
        TrialBounds(geofence_min=[0.1, -1, -1], where="limits.").output_box(r)
    with pytest.raises(InputError, match=r"^iterations\.output_margin"):
        b = TrialBounds(geofence_min=-0.1, geofence_max=0.1, output_margin=0.2, where="limits.")
        b.output_box(r[:, 1:], margin=True)
