"""Infeasible limits are found before any QP and answered with the field and a value that works.

Independent truth: the exact interval recursion for shift + speed limits, and a dense LP
(scipy's HiGHS, rows written out here) over the whole flight for the smallest feasible
value of a limit, with the limit itself as a variable.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog

from pmol.errors import InputError
from pmol.limits import LimitsInfeasibleError, constrain_shift, setpoint_quantities, smallest_limits
from pmol.models import VehicleModel
from pmol.references import Route

from conftest import SEED_B

DT = 0.01


def model(dt=DT):
    return VehicleModel.from_table("B", SEED_B, dt).discrete


def dense_smallest(r, r0, lim, free, dt=DT):
    """Smallest value of limit ``free`` (others fixed) on one axis by a dense LP (None: none)."""
    n = r.size
    D1 = np.eye(n) - np.eye(n, k=-1)
    D2 = D1 @ D1
    k1 = np.zeros(n)
    k1[0] = r0  # D1 c - k1 = c[t] - c[t-1] with c[-1] = r0
    k2 = np.zeros(n)
    k2[0], k2[1] = r0, -r0  # with c[-1] = c[-2] = r0
    rows, rhs = [], []  # A [c; theta] <= b
    for D, k, name, o in ((np.eye(n), r, "max_shift", 0), (D1, k1, "max_speed", 1),
                          (D2, k2, "max_accel", 2)):  # fmt: skip
        if name not in lim and name != free:
            continue
        col = -np.full((n, 1), dt**o) if name == free else np.zeros((n, 1))
        b = np.zeros(n) if name == free else np.full(n, lim[name] * dt**o)
        rows += [np.hstack([D, col]), np.hstack([-D, col])]
        rhs += [b + k, b - k]
    cost = np.zeros(n + 1)
    cost[-1] = 1.0
    res = linprog(cost, A_ub=np.vstack(rows), b_ub=np.concatenate(rhs),
                  bounds=[(None, None)] * n + [(0, None)], method="highs")  # fmt: skip
    return float(res.x[-1]) if res.status == 0 else None


def raises(ref, s_hat, start=None, **lim):
    with pytest.raises(LimitsInfeasibleError) as info:
        constrain_shift(model(), ref, s_hat, DT, start=start, **lim)
    err = info.value
    assert isinstance(err, InputError) and err.where == f"limits.{err.limit}"
    return err


def step(n=300, at=100):
    ref = np.zeros((n, 3))
    ref[at:, 0] = 1.0
    return ref + np.array([4.0, 0.0, 1.0])


def test_speed_limit_smallest_values_are_exact():
    """A 2 m/s ramp against 1.5 m/s: closed forms; both alternatives checked independently."""
    n = 300
    t = np.arange(n) * DT
    ref = np.zeros((n, 3))
    ref[:, 1] = 2.0 * t
    s_hat = np.zeros((n, 3))
    s_hat[100, 0] = 1.0
    err = raises(ref, s_hat, max_shift=0.1, max_speed=1.5)
    r = ref[:, 1]
    assert err.needed == pytest.approx(dense_smallest(r, 0.0, {"max_speed": 1.5}, "max_shift"))
    v = dense_smallest(r, 0.0, {"max_shift": 0.1}, "max_speed")
    assert err.smallest["max_speed"] == pytest.approx(v, rel=1e-6)
    assert "limits.max_shift >= 1.48 m" in str(err)
    assert f"limits.max_speed >= {v * (1 + 1e-9):.4g}"[:24] in str(err)
    # what is named works, and a little less does not
    constrain_shift(model(), ref, s_hat, DT, max_shift=err.needed * (1 + 1e-6), max_speed=1.5)
    with pytest.raises(LimitsInfeasibleError):
        constrain_shift(model(), ref, s_hat, DT, max_shift=err.needed * 0.999, max_speed=1.5)


def test_acceleration_limit_on_a_step_route():
    """A 1 m step with |a| <= 10 m/s^2 cannot stay within 0.2 m: LPs on a window around it."""
    ref = step()
    s_hat = np.zeros_like(ref)
    s_hat[50, 1] = 1.0
    lim = {"max_shift": 0.2, "max_accel": 10.0}
    err = raises(ref, s_hat, **lim)
    assert (err.limit, err.axis) == ("max_shift", "x")
    assert 0 < err.sample <= 100
    assert err.conflicts == ("max_accel = 10 m/s^2",)
    r, r0 = ref[:, 0], ref[0, 0]
    truth_a = dense_smallest(r, r0, {"max_accel": 10.0}, "max_shift")
    truth_acc = dense_smallest(r, r0, {"max_shift": 0.2}, "max_accel")
    assert err.needed == pytest.approx(truth_a, rel=1e-6)
    assert err.smallest["max_accel"] == pytest.approx(truth_acc, rel=1e-6)
    assert "limits.max_shift >= " in str(err) and "limits.max_accel >= " in str(err)
    ok = constrain_shift(model(), ref, s_hat, DT, max_shift=truth_a * (1 + 1e-6), max_accel=10.0)
    q = setpoint_quantities(ref, ok.shift, DT)
    assert np.max(np.abs(q["max_accel"])) <= 10.0


def test_first_infeasible_sample_is_where_no_setpoint_is_left():
    """Three limits: the reported sample's prefix is infeasible, the one before is not."""
    ref = step(400, 150)
    s_hat = np.zeros_like(ref)
    s_hat[20, 2] = 1.0
    lim = {"max_shift": 0.3, "max_speed": 2.0, "max_accel": 12.0}
    err = raises(ref, s_hat, **lim)
    k = err.sample
    r, r0 = ref[:, 0], ref[0, 0]
    sub = {n: v for n, v in lim.items() if n != "max_shift"}
    assert dense_smallest(r[: k + 1], r0, sub, "max_shift") > 0.3
    assert dense_smallest(r[:k], r0, sub, "max_shift") <= 0.3 * (1 + 1e-9)


def test_a_start_point_out_of_reach_is_sample_zero():
    """The vehicle rests 3 m from the route's first sample: nothing it can do at t_0."""
    n = 200
    ref = np.tile([4.0, 0.0, 1.0], (n, 1))
    s_hat = np.full((n, 3), 0.5)
    err = raises(ref, s_hat, start=np.array([1.0, 0.0, 1.0]), max_shift=0.5, max_speed=1.0)
    assert (err.axis, err.sample) == ("x", 0)
    assert err.needed == pytest.approx(3.0 - 1.0 * DT)  # c[0] moves at most v dt from rest


def test_tiny_acceleration_limit_is_refused_with_values_that_work():
    wp = np.array([[0.0, 0.0, 1.0], [2.0, 1.0, 1.5], [0.0, 2.0, 1.0]])
    ref = Route(wp, "minjerk", 1.5, 0.5).sample(DT).positions
    s_hat = np.zeros_like(ref)
    s_hat[10] = 1.0
    lim = {"max_shift": 0.15, "max_speed": 2.0, "max_accel": 1e-3}
    err = raises(ref, s_hat, **lim)
    assert "limits.max_accel >= " in str(err) and "limits.max_shift >= " in str(err)
    ax = "xyz".index(err.axis)
    r, r0 = ref[:, ax], ref[0, ax]
    truth = dense_smallest(r, r0, {"max_shift": 0.15, "max_speed": 2.0}, "max_accel")
    assert err.smallest["max_accel"] == pytest.approx(truth, rel=1e-6)


def test_long_flights_get_a_bracket_whose_upper_value_is_feasible(monkeypatch):
    """Beyond the exact budget: a lower bound and a value that works (checked by the dense LP)."""
    monkeypatch.setattr(
        "pmol.limits._feasible._EXACT", 200
    )  # the same code path as a 60,000-sample flight
    wp = np.array([[0.0, 0.0, 1.0], [2.0, 1.0, 1.5], [0.0, 2.0, 1.0], [1.0, -1.0, 1.0]])
    ref = Route(wp, "minjerk", 1.5, 0.5).sample(DT).positions
    lim = {"max_shift": 0.05, "max_speed": 2.0, "max_accel": 0.5}
    r, r0 = ref[:, 0], ref[0, 0]
    out = smallest_limits(r, r0, lim, DT, [(0, 200)])
    truth = dense_smallest(r, r0, {"max_speed": 2.0, "max_accel": 0.5}, "max_shift")
    lo, hi = out["max_shift"]
    assert lo <= truth * (1 + 1e-6) and hi >= truth * (1 - 1e-6)
    assert dense_smallest(r, r0, {"max_shift": hi, "max_speed": 2.0}, "max_accel") <= 0.5 + 1e-9


def test_tiny_but_feasible_limits_are_solved():
    """max_shift 1e-6 m on a route that keeps the speed and acceleration limits itself."""
    wp = np.array([[0.0, 0.0, 1.0], [1.0, 0.5, 1.2]])
    ref = Route(wp, "minjerk", 2.0, 0.5).sample(DT).positions
    s_hat = 0.3 * np.sin(np.arange(ref.shape[0]) * DT * 6.0)[:, None] * np.ones(3)
    res = constrain_shift(model(), ref, s_hat, DT, max_shift=1e-6, max_speed=3.0, max_accel=50.0)
    q = setpoint_quantities(ref, res.shift, DT)
    assert np.max(np.abs(res.shift)) <= 1e-6
    assert np.max(np.abs(q["max_speed"])) <= 3.0 and np.max(np.abs(q["max_accel"])) <= 50.0
