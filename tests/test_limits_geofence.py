"""Output bounds on the transfer's shift (pmol.limits): a geofence and an overshoot bound.

Independent truths: the flown target (a linear truth equal to the nominal model, no noise)
against the bounds; the same QP in dense lifted form (impulse responses by scipy.signal)
solved by scipy's SLSQP; the smallest feasible value reported for an infeasible bound
checked by solving with it (feasible) and just below it (refused).
"""

from __future__ import annotations

import contextlib
import json

import numpy as np
import pytest
from scipy import optimize

from pmol.errors import InputError
from pmol.limits import OutputBoundsInfeasibleError, constrain_shift, predicted_outputs
from pmol.models import VehicleModel
from pmol.references import Route
from pmol.scenario import parse_scenario, run_scenario
from test_limits_tracking import lifted_dense

from conftest import COUPLED, SEED_A, SEED_B

DT = 0.01
#: the flown target may leave the geofence by rounding only (m): the QP meets the bounds
#: with zero tolerance on its prediction, and the truth is the nominal model
FLOWN_TOL = 1e-9


def _scenario(limits: dict) -> dict:
    return {
        "name": "geofence",
        "dt": DT,
        "reference": {
            "waypoints": [[0, 0, 1], [1, 0, 1], [1, 1, 1.2]],
            "shape": "minjerk",
            "segment_time": 1.0,
            "final_hold": 0.5,
        },
        "vehicles": {"A": SEED_A, "B": SEED_B},
        "target": {"vehicle": "B"},
        "sources": [{"vehicle": "A", "scale": [2.0, 0.5, 0.5], "start": [4, 0, 0], "lead": 1}],
        "learning": {"law": "exact", "robust_filter": {"kind": "none"}},
        "limits": limits,
        "truth": {"noise_std": 0.0, "seed": 0},
    }


def test_flown_target_stays_inside_the_geofence_that_the_unconstrained_shift_breaks():
    free = run_scenario(parse_scenario(_scenario({"max_shift": 2.0})))
    # the exact law makes the target follow the route: it reaches x = 1, y = 1, z = 1.2
    assert free.target.pos[:, 0].max() > 0.999
    lim = {"max_shift": 2.0, "geofence_max": [0.97, 5.0, 1.19], "geofence_min": [-1, -0.01, 0]}
    res = run_scenario(parse_scenario(_scenario(lim)))
    pos = res.target.pos
    assert pos[:, 0].max() <= 0.97 + FLOWN_TOL
    assert pos[:, 2].max() <= 1.19 + FLOWN_TOL
    assert pos[:, 1].min() >= -0.01 - FLOWN_TOL
    assert pos[:, 0].max() > 0.97 - 1e-6  # the bound is used, not overshot by a margin
    # the nominal prediction the guard judged and the flight agree (linear truth = model)
    m = res.metrics()
    acts = {(a["field"], a["axis"]): a for a in m["limits"]["output_activity"]}
    gx = acts[("geofence_max", "x")]
    assert gx["peak_before"] > 0.999 and gx["peak_after"] <= 0.97 and gx["active_samples"] > 0
    assert abs(gx["peak_after"] - pos[1:, 0].max()) < 1e-9
    assert m["guard"]["target"]["ok"] and m["guard"]["target"]["geofence_excess_m"] <= 0
    # the unconstrained shift, judged against the same box, is a guard problem
    from pmol.limits import output_box
    from pmol.transfer import assess_shift

    sc = parse_scenario(_scenario(lim))
    ref = sc.route.sample(DT)
    box = output_box(ref.positions, ref.start, geofence_max=[0.97, 5.0, 1.19])
    a = assess_shift(ref.positions, free.learned.shift, sc.vehicles["B"], max_shift=2.0,
                     start=ref.start, output_box=box)  # fmt: skip
    assert not a.ok and any("limits.geofence_max on x" in p for p in a.problems)
    # max_overshoot: the same with the band around the route's range (start included)
    res = run_scenario(parse_scenario(_scenario({"max_shift": 2.0, "max_overshoot": 0.002})))
    r = res.target.route
    assert np.all(res.target.pos[1:] <= r.max(axis=0) + 0.002 + FLOWN_TOL)


@pytest.mark.parametrize("table", [SEED_B, COUPLED])
def test_the_qp_equals_a_dense_slsqp_solution(table):
    n, dt = 30, 0.02
    P = VehicleModel.from_table("P", table, dt).discrete
    ref = Route([[0, 0, 0], [0.5, 0.3, 0.2]], "minjerk", 0.3, 0.3).sample(dt).positions[:n]
    start = ref[0]
    s_hat = 0.4 * (ref - start) + 0.02 * np.sin(np.arange(n) / 3.0)[:, None]
    w, a, v = 1e-4, 0.15, 3.0
    gmax = np.array([0.5, 0.31, 0.5])
    kw = dict(max_shift=a, max_speed=v, geofence_max=gmax, max_overshoot=0.03, start=start)
    c = constrain_shift(P, ref, s_hat, dt, weight_shift=w, **kw)
    L = lifted_dense(P, n)
    y_free = (start + P.run(ref - start)).ravel()
    hi = np.minimum(gmax, ref.max(axis=0) + 0.03)
    lo = ref.min(axis=0) - 0.03
    sh = s_hat.ravel()

    def obj(x):
        d = x - sh
        return float(np.sum((L @ d) ** 2) + w * d @ d)

    def jac(x):
        d = x - sh
        return 2 * L.T @ (L @ d) + 2 * w * d

    rows = slice(3, None)  # outputs from t_1
    ext = lambda x: np.vstack([start, ref + x.reshape(n, 3)])  # noqa: E731
    cons = [
        {"type": "ineq", "fun": lambda x: (np.tile(hi, n) - y_free - L @ x)[rows]},
        {"type": "ineq", "fun": lambda x: (y_free + L @ x - np.tile(lo, n))[rows]},
        {"type": "ineq", "fun": lambda x: a - np.abs(x)},
        {"type": "ineq", "fun": lambda x: v * dt - np.abs(np.diff(ext(x), axis=0)).ravel()},
    ]
    opts = {"maxiter": 500, "ftol": 1e-14}
    x0 = c.shift.ravel() * 0.9
    ref_sol = optimize.minimize(obj, x0, jac=jac, constraints=cons, method="SLSQP", options=opts)
    assert ref_sol.success, ref_sol.message
    f_dense = ref_sol.fun
    assert abs(c.solver.objective - f_dense) <= 1e-6 * f_dense + 1e-12
    np.testing.assert_allclose(c.shift.ravel(), ref_sol.x, atol=2e-4)
    # and the banded result meets every bound exactly
    y = predicted_outputs(P, ref, c.shift, start)
    assert np.all(y[1:] <= hi) and np.all(y[1:] >= lo)
    assert np.all(np.abs(c.shift) <= a)
    assert np.all(np.abs(np.diff(np.vstack([start, ref + c.shift]), axis=0)) <= v * dt)
    assert any(o.active_samples for o in c.outputs)


def test_an_infeasible_geofence_is_refused_naming_the_field_and_the_smallest_value():
    P = VehicleModel.from_table("B", SEED_B, DT)
    ref = Route([[0, 0, 1], [1, 0, 1], [1, 1, 1.2]], "minjerk", 1.0, 0.5).sample(DT)
    r, st = ref.positions, ref.start
    kw = dict(max_shift=0.02, start=st)
    with pytest.raises(OutputBoundsInfeasibleError) as exc:
        constrain_shift(P, r, np.zeros_like(r), DT, geofence_max=[0.9, 5, 5], **kw)
    e = exc.value
    msg = str(e)
    assert "\n" not in msg and msg.startswith("limits.geofence_max:")
    assert e.axis == "x" and "limits.max_shift = 0.02 m" in msg
    g = e.smallest["geofence_max"]
    assert f">= {g:.4g} m" in msg
    # the value given is feasible (rounded up), a little below it is refused
    c = constrain_shift(P, r, np.zeros_like(r), DT, geofence_max=[g, 5, 5], **kw)
    assert predicted_outputs(P.discrete, r, c.shift, st)[1:, 0].max() <= g
    with pytest.raises(OutputBoundsInfeasibleError):
        constrain_shift(P, r, np.zeros_like(r), DT, geofence_max=[g - 2e-3, 5, 5], **kw)
    # the 2 cm shift pulls the no-learning flight's peak back, by at most the BIBO gain
    # (the l1 norm of the x impulse response) times 2 cm
    peak = predicted_outputs(P.discrete, r, np.zeros_like(r), st)[1:, 0].max()
    imp = np.zeros((2000, 3))
    imp[0, 0] = 1.0
    l1 = np.abs(P.discrete.run(imp)[:, 0]).sum()
    assert peak - l1 * 0.02 - 1e-4 < g < peak - 1e-3
    # the overshoot bound: named and its smallest value given
    with pytest.raises(OutputBoundsInfeasibleError, match=r"^limits\.max_overshoot:") as exc:
        constrain_shift(P, r, 0.5 * (r - st), DT, max_overshoot=1e-4, **kw)
    # a start outside the box: refused in closed form, before any QP
    with pytest.raises(InputError, match=r"^limits\.geofence_min: .*start point on axis z"):
        constrain_shift(P, r, np.zeros_like(r), DT, geofence_min=[-1, -1, 1.05], **kw)
    # through the scenario: refused before any flight, with the same one line
    bad = _scenario({"max_shift": 0.02, "geofence_max": [0.9, 5.0, 5.0]})
    with pytest.raises(OutputBoundsInfeasibleError, match=r"^limits\.geofence_max:"):
        run_scenario(parse_scenario(bad))


def test_pmol_learn_with_the_geofence_options(tmp_path, capsys):
    import tomli_w

    from pmol.cli import main

    sc = _scenario({"max_shift": 5.0})
    (tmp_path / "sc.toml").write_text(tomli_w.dumps(sc))
    (tmp_path / "models.toml").write_text(tomli_w.dumps({"vehicles": sc["vehicles"]}))
    (tmp_path / "route.toml").write_text(tomli_w.dumps({"dt": DT, "reference": sc["reference"]}))
    with contextlib.redirect_stdout(None):
        argv = ["run", str(tmp_path / "sc.toml"), "--out", str(tmp_path / "run"), "--records"]
        assert main([*argv, "--no-figures"]) == 0
    base = ["learn", "--from", str(tmp_path / "run" / "records" / "source0.csv"), "--models",
            str(tmp_path / "models.toml"), "--target", "B", "--route",
            str(tmp_path / "route.toml"), "--no-figures"]  # fmt: skip
    B = VehicleModel.from_table("B", SEED_B, DT)

    def flight(name):
        data = np.loadtxt(tmp_path / name, delimiter=",", skiprows=1)
        head = (tmp_path / name).read_text().splitlines()[0].split(",")
        cols = lambda g: [head.index(f"{g}_{a}") for a in "xyz"]  # noqa: E731
        ref, sp = data[:, cols("ref")], data[:, cols("setpoint")]
        return ref[0] + B.discrete.run(sp - ref[0])

    assert main([*base, "--out", str(tmp_path / "free.csv")]) == 0
    assert flight("free.csv")[:, 0].max() > 0.99
    out = tmp_path / "fenced.csv"
    argv = [*base, "--out", str(out), "--geofence-max", "0.97,5,5", "--max-overshoot", "0.01"]
    assert main(argv) == 0
    y = flight("fenced.csv")
    assert y[1:, 0].max() <= 0.97 + 1e-6  # the CSV's 6-digit rounding of the setpoint
    assert np.all(y[1:, 2] <= 1.2 + 0.01 + 1e-6)
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["geofence_max_m"] == [0.97, 5.0, 5.0]
    acts = {(a["field"], a["axis"]): a for a in meta["output_activity"]}
    assert acts[("geofence_max", "x")]["active_samples"] > 0
    assert "bound geofence_max (y_max) on x" in capsys.readouterr().out
    # bad values: exit 2, one line naming the option as written
    for opt, val in (("--geofence-min", "1,2"), ("--max-overshoot", "0"),
                     ("--geofence-max", "nan,1,1")):  # fmt: skip
        assert main([*base, "--out", str(tmp_path / "x.csv"), opt, val]) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and err.startswith(f"pmol learn: error: {opt}: expected")
    # infeasible with the shift bound: refused naming the option, with the smallest value
    argv = [*base, "--out", str(tmp_path / "y.csv"), "--max-shift", "0.01",
            "--geofence-max", "0.9,5,5"]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--geofence-max" in err and "--geofence-max on x >=" in err
    assert "--max-shift = 0.01 m" in err


def test_a_geofence_that_cuts_the_route_is_flown_although_the_error_grows():
    # the route reaches x = 1; the box stops the flight at 0.5: the tracking error with the
    # shift is larger than without, but the flight without it leaves the geofence
    res = run_scenario(parse_scenario(_scenario({"max_shift": 5.0, "geofence_max": [0.5, 5, 5]})))
    g = res.guard["target"]
    assert g.ok and g.predicted_rms_with_m > g.predicted_rms_without_m
    assert res.target.pos[:, 0].max() <= 0.5 + FLOWN_TOL
    assert res.target_nolearn.pos[:, 0].max() > 0.99


def test_the_report_shows_the_output_bounds_of_the_transfer(tmp_path):
    import tomli_w

    from pmol.cli import main

    sc = _scenario({"max_shift": 2.0, "geofence_max": [0.97, 5.0, 5.0]})
    (tmp_path / "sc.toml").write_text(tomli_w.dumps(sc))
    with contextlib.redirect_stdout(None):
        assert main(["run", str(tmp_path / "sc.toml"), "--out", str(tmp_path / "o"),
                     "--no-figures"]) == 0  # fmt: skip
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    row = next(a for a in m["limits"]["output_activity"] if a["axis"] == "x")
    assert row["field"] == "geofence_max" and row["excess_after_m"] <= 0
    html = (tmp_path / "o" / "report.html").read_text()
    assert "predicted, transfer shift (m)" in html and "geofence_max (max)" in html
