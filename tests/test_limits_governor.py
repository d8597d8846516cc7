"""The live setpoint governor (pmol.limits): limits at every sample, zero tolerance.

Truth: the limits are re-evaluated here with numpy differences on the commanded setpoint
``c = ref + shift`` (``c[-1] = c[-2] = start``), with no tolerance at all.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pmol.errors import InputError
from pmol.limits import SetpointGovernor
from pmol.references import Route

DT = 0.01
LIM = {"max_shift": 0.3, "max_speed": 2.5, "max_accel": 8.0}
WP = np.array([[0, 0, 1], [2, 0, 1], [2, 2, 1.5], [0, 2, 1], [0, 0, 1]], dtype=float)
ROUTE = Route(WP, "minjerk", 2.0, 1.0).sample(DT).positions  # 1.9 m/s, 2.9 m/s^2 at most


def worst_excess(ref, shift, start, lim=LIM):
    """Largest ``quantity - limit`` over every sample and axis (> 0: a limit is broken)."""
    c = ref + shift
    ext = np.vstack([start, start, c])
    d1 = np.diff(ext, axis=0)
    speed = np.abs(d1[1:] / DT)
    accel = np.abs(np.diff(d1, axis=0) / DT**2)
    return max(
        float(np.max(np.abs(shift)) - lim["max_shift"]),
        float(np.max(speed) - lim["max_speed"]),
        float(np.max(accel) - lim["max_accel"]),
    )


def fly(desired, ref=ROUTE, lim=LIM, **kw):
    gov = SetpointGovernor(DT, **lim, start=ref[0], route=ref, **kw)
    out = np.array([gov.step(ref[i], desired(i)) for i in range(ref.shape[0])])
    return out, gov


def test_smooth_feasible_desired_shift_passes_through_unchanged():
    t = np.arange(ROUTE.shape[0]) * DT
    des = 0.1 * (1.0 - np.cos(0.8 * t))[:, None] * np.array([1.0, -0.5, 0.8])
    out, gov = fly(lambda i: des[i])
    np.testing.assert_array_equal(out, des)  # bit for bit
    assert gov.counts.limited == 0 and worst_excess(ROUTE, out, ROUTE[0]) <= 0


def test_step_in_the_desired_shift_is_reached_exactly_without_overshoot():
    n = ROUTE.shape[0]
    goal = np.array([0.25, -0.25, 0.125])
    out, gov = fly(lambda i: goal if i >= 100 else np.zeros(3))
    assert worst_excess(ROUTE, out, ROUTE[0]) <= 0
    assert gov.counts.limited > 0  # the step cannot be taken at once
    for ax in range(3):
        s = out[100:, ax] * np.sign(goal[ax])
        assert np.all(np.diff(s) >= 0)  # monotone: no overshoot, no chatter
        assert np.max(s) <= abs(goal[ax])
    reached = np.flatnonzero(np.all(out == goal, axis=1))
    assert reached.size and reached[0] < 200 and np.all(out[reached[0] :] == goal)
    assert n - reached[0] > 100


def test_sudden_silence_ramps_the_shift_to_zero_within_the_limits():
    t = np.arange(ROUTE.shape[0]) * DT
    des = 0.28 * np.sin(1.5 * t)[:, None] * np.array([1.0, -1.0, 0.5]) * (1 - np.exp(-t))[:, None]
    k = 150  # the learner goes silent here, with the shift near its peak and moving
    out, gov = fly(lambda i: des[i] if i < k else None)
    assert worst_excess(ROUTE, out, ROUTE[0]) <= 0
    np.testing.assert_array_equal(out[:k], des[:k])  # feasible before: passed through
    assert np.max(np.abs(out[k] - out[k - 1])) < 0.05  # no jump (0.28 m would be one)
    zero = np.flatnonzero(np.all(out == 0.0, axis=1) & (np.arange(out.shape[0]) >= k))
    # braking from the largest relative speed, then the distance: well under a second
    assert zero.size and zero[0] - k < 100
    assert np.all(out[zero[0] :] == 0.0)
    assert gov.counts.unavailable == out.shape[0] - k


def test_nan_and_absurd_desired_shifts_never_break_a_limit():
    rng = np.random.default_rng(3)
    n = ROUTE.shape[0]
    des = rng.normal(0.0, 50.0, (n, 3))
    des[rng.random(n) < 0.2] = np.nan
    des[rng.random(n) < 0.05, 1] = np.inf
    out, gov = fly(lambda i: des[i])
    assert np.all(np.isfinite(out))
    assert worst_excess(ROUTE, out, ROUTE[0]) <= 0
    assert gov.counts.nonfinite == int(np.sum(~np.all(np.isfinite(des), axis=1)))


@settings(max_examples=250)
@given(
    seed=st.integers(0, 2**31 - 1),
    max_shift=st.floats(0.02, 1.0),
    speed_margin=st.floats(1.0, 3.0),
    accel_ratio=st.floats(1.05, 6.0),
    scale=st.floats(0.0, 20.0),
    p_none=st.floats(0.0, 0.5),
)
def test_limits_hold_for_any_desired_shift(
    seed, max_shift, speed_margin, accel_ratio, scale, p_none
):
    """Random limits just above the route's own, random desired shifts (jumps, gaps, NaN)."""
    rng = np.random.default_rng(seed)
    ref = ROUTE[::2][:250] * rng.uniform(0.5, 1.5)
    dt2 = DT * 2
    c = np.vstack([ref[:1], ref[:1], ref])
    d1 = np.diff(c, axis=0)
    v_r = float(np.max(np.abs(d1[1:]))) / dt2
    a_r = float(np.max(np.abs(np.diff(d1, axis=0)))) / dt2**2
    lim = {"max_shift": max_shift, "max_speed": v_r * speed_margin, "max_accel": a_r * accel_ratio}
    n = ref.shape[0]
    des = scale * rng.standard_normal((n, 3)) * (rng.random((n, 1)) < 0.3)
    des = np.cumsum(des, axis=0) * 0.1
    silent = rng.random(n) < p_none
    des[rng.random(n) < 0.05] = np.nan
    gov = SetpointGovernor(dt2, **lim, start=ref[0], route=ref)
    out = np.array([gov.step(ref[i], None if silent[i] else des[i]) for i in range(n)])
    c = np.vstack([ref[:1], ref[:1], ref + out])
    d1 = np.diff(c, axis=0)
    assert np.max(np.abs(out)) <= lim["max_shift"]
    assert np.max(np.abs(d1[1:] / dt2)) <= lim["max_speed"]
    assert np.max(np.abs(np.diff(d1, axis=0) / dt2**2)) <= lim["max_accel"]
    assert gov.counts.route_faults == 0


def test_a_route_outside_the_assumption_is_refused_naming_the_field():
    with pytest.raises(InputError, match=r"limits\.max_speed"):
        SetpointGovernor(DT, 0.3, 1.0, 8.0, ROUTE[0], route=ROUTE)  # the route flies 1.9 m/s
    with pytest.raises(InputError, match=r"limits\.max_accel"):
        SetpointGovernor(DT, 0.3, 2.5, 2.0, ROUTE[0], route=ROUTE)  # it accelerates at 2.9
    with pytest.raises(InputError, match=r"limits\.max_shift"):
        SetpointGovernor(DT, 0.0, 2.5, 8.0, ROUTE[0])
    with pytest.raises(InputError, match="route_accel"):
        SetpointGovernor(DT, 0.3, 2.5, 8.0, ROUTE[0], route_accel=8.0)
    gov = SetpointGovernor(DT, 0.3, 2.5, 8.0, ROUTE[0])
    with pytest.raises(InputError, match="ref_t"):
        gov.step([np.nan, 0.0, 1.0], np.zeros(3))


def test_without_the_route_its_acceleration_bound_is_checked_sample_by_sample():
    """Declared bound 4 m/s^2 on a route that keeps it: same guarantee, no route fault."""
    gov = SetpointGovernor(DT, **LIM, start=ROUTE[0], route_accel=4.0)
    rng = np.random.default_rng(0)
    out = np.array(
        [gov.step(ROUTE[i], rng.normal(0, 1, 3), ref_ahead=ROUTE[i + 1 : i + 6])
         for i in range(ROUTE.shape[0])]
    )  # fmt: skip
    assert worst_excess(ROUTE, out, ROUTE[0]) <= 0
    assert gov.counts.route_faults == 0 and not gov.counts.notes
