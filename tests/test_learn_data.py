"""The data-driven learner (pmol.learn): alignment, light models, what repeats, the flyable
shift, against independent truth (known offsets and laps, simulated loops with known
parameters, analytic repeating signals) and on the shared real Crazyflie flights."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import cont2discrete, lfilter

from pmol import Flight
from pmol.errors import InputError
from pmol.learn import (
    DataOptions,
    LightModel,
    align_route,
    fit_light,
    learn_from_data,
    learn_shift,
    repeating_error,
)
from pmol.limits import AIRFRAMES, FlightEnvelope, airframe_envelope

DT = 0.01


@pytest.fixture
def rng():
    """A seeded generator (random numbers only through a Generator passed in)."""
    return np.random.default_rng(20261225)


def circle(t, radius=1.0, omega=1.0, z=1.0):
    return np.column_stack([radius * np.cos(omega * t), radius * np.sin(omega * t), z + 0 * t])


# -- alignment ---------------------------------------------------------------------------


def test_alignment_finds_a_fractional_offset():
    t = np.arange(3000) * DT
    src = circle(t)
    true = 2.37  # s: the route starts 237 samples into the source
    rt = np.arange(1500) * DT + true
    route = circle(rt)
    al = align_route(src, route, DT, warp=False)
    assert al.laps >= 1
    best = min(al.placements, key=lambda p: p.residual)
    assert best.offset == pytest.approx(true, abs=0.002)  # a fifth of a sample
    assert best.residual < 1e-3
    a, b = best.covered
    assert (a, b) == (0, 1500)


def test_alignment_of_one_lap_finds_every_lap():
    period = 2 * np.pi  # s at omega = 1
    t = np.arange(int(4.5 * period / DT)) * DT
    src = circle(t)
    lap = circle(np.arange(int(period / DT)) * DT + 1.0)
    al = align_route(src, lap, DT, warp=False)
    offsets = sorted(p.offset for p in al.placements if p.n_covered == lap.shape[0])
    assert len(offsets) == 4
    assert np.allclose(np.diff(offsets), period, atol=0.02)
    assert offsets[0] == pytest.approx(1.0, abs=0.01)


def test_alignment_covers_part_of_a_longer_route_and_refuses_another():
    t = np.arange(2000) * DT
    src = circle(t)
    route = circle(np.arange(3000) * DT - 5.0)  # starts 5 s before the source, longer
    al = align_route(src, route, DT, warp=False)
    best = al.best
    assert best.offset == pytest.approx(-5.0, abs=0.01)
    assert best.covered == (500, 2500)
    other = np.column_stack([np.linspace(0, 3, 800), np.zeros(800), np.ones(800)])
    with pytest.raises(InputError, match="route"):
        align_route(src, other, DT)


def test_alignment_follows_a_slow_time_drift():
    t = np.arange(4000) * DT
    warp = t + 0.004 * t  # the source runs 0.4 % slow: 16 samples over 40 s
    src = circle(warp * 1.0)
    route = circle(t)
    fixed = align_route(src, route, DT, warp=False).best
    warped = align_route(src, route, DT, warp=True).best
    assert warped.warped and warped.residual < 0.5 * fixed.residual


# -- light models ----------------------------------------------------------------------------


def _lag2(u, tau, w, z, K, dt=DT, y0=None):
    b, a, _ = cont2discrete(([K * w * w], [1, 2 * z * w, w * w]), dt, method="zoh")
    b, a = np.ravel(b), np.ravel(a)
    t = np.arange(u.size) * dt
    pre = u[0] if y0 is None else y0 / K
    ud = np.interp(t - tau, t, u, left=pre)
    return lfilter(b, a, ud - pre) + K * pre


def _excitation(n=4000):
    """Two sines after 1 s at rest (m)."""
    t = np.arange(n) * DT
    u = 0.5 * np.sin(0.9 * t) + 0.3 * np.sin(2.3 * t + 1.0)
    u[:100] = 0.0
    return u


def test_fit_light_recovers_a_known_loop(rng):
    u = _excitation()
    y = _lag2(u, 0.12, 2.4, 0.55, 1.0) + rng.normal(0.0, 0.002, u.size)
    m = fit_light("lag2", [(u, y)], DT, at_rest=[True])
    p = m.p
    assert p["tau"] == pytest.approx(0.12, abs=0.02)
    assert p["w"] == pytest.approx(2.4, rel=0.05)
    assert p["zeta"] == pytest.approx(0.55, rel=0.08)
    assert p["K"] == pytest.approx(1.0, abs=0.02)
    assert m.fit > 95.0


def test_a_fit_on_a_bound_of_its_family_says_so(rng):
    u = _excitation()
    # a resonance lighter than the family's lightest damping (0.05)
    y = _lag2(u, 0.05, 3.0, 0.01, 1.0) + rng.normal(0.0, 0.001, u.size)
    m = fit_light("lag2", [(u, y)], DT, at_rest=[True])
    assert m.at_bound == ("zeta",) and m.p["zeta"] == pytest.approx(0.05, abs=1e-3)
    assert "at its bound: zeta" in m.describe()
    # a loop the family describes: no flag (no dead time is no bound of note)
    y = _lag2(u, 0.0, 2.4, 0.55, 1.0) + rng.normal(0.0, 0.001, u.size)
    assert fit_light("lag2", [(u, y)], DT, at_rest=[True]).at_bound == ()


def test_light_model_state_space_equals_its_recursion():
    m = LightModel("lag2", (("tau", 0.137), ("K", 1.02), ("w", 2.2), ("zeta", 0.6)), DT)
    u = np.sin(np.arange(1500) * DT * 1.3)
    u[0] = 0.0
    y_tf = m.run(u)
    y_ss = m.discrete().run(u[:, None])[:, 0]
    assert np.max(np.abs(y_tf - y_ss)) < 1e-12
    # against scipy's ZOH of the same loop, with the dead time as an interpolated input
    assert np.max(np.abs(y_tf - _lag2(u, 0.137, 2.2, 0.6, 1.02))) < 1e-9


@pytest.mark.parametrize("tau", [0.3, 0.7 - 0.4, 0.1 * 3, 0.29999999999999, 0.0])
def test_a_dead_time_of_whole_samples_in_rounding_is_those_samples(tau):
    """0.7 - 0.4 s is 29.999999999999993 samples of 0.01 s: 30 states, no fraction."""
    m = LightModel("lag1", (("tau", tau), ("K", 1.0), ("T", 0.2)), DT)
    G = m.discrete()
    assert G.A.shape == (1 + round(tau / DT),) * 2
    u = np.sin(np.arange(400) * DT * 2.0)
    u[0] = 0.0
    assert np.max(np.abs(G.run(u[:, None])[:, 0] - m.run(u))) < 1e-12


# -- what repeats ------------------------------------------------------------------------


def test_all_laps_beat_one_lap(rng):
    n = 1200
    t = np.arange(n) * DT
    repeating = 0.2 * np.sin(2 * np.pi * 0.3 * t) + 0.05 * np.sin(2 * np.pi * 1.1 * t)
    laps = [repeating + rng.normal(0.0, 0.03, n) for _ in range(5)]
    nxt = repeating + rng.normal(0.0, 0.03, n)
    one = repeating_error(laps[-1:], DT, 0.3)
    many = repeating_error(laps, DT, 0.3)
    err_one = np.sqrt(np.mean((nxt - one.error) ** 2))
    err_many = np.sqrt(np.mean((nxt - many.error) ** 2))
    assert err_many < err_one
    # the estimate of the repeating part: the mean of 5 laps has 1/5 of the noise power
    assert np.sqrt(np.mean((many.error - repeating) ** 2)) < 0.6 * np.sqrt(
        np.mean((laps[-1] - repeating) ** 2)
    )
    assert many.placements == 5 and 0.0 < many.repeat_fraction <= 1.0


# -- the learner on a simulated "real" vehicle ---------------------------------------------


def _fly(route, shift, dist, rng, noise=0.001):
    """A vehicle with a known lag2 loop per axis, a repeating disturbance and noise; it
    starts at rest on the ground at the route's first point."""
    sp = route + shift
    pos = np.column_stack([_lag2(sp[:, i], 0.05, 2.5, 0.6, 1.0, y0=route[0, i])
                           for i in range(3)])  # fmt: skip
    pos = pos + dist + rng.normal(0.0, noise, pos.shape)
    return Flight.from_arrays(route=route, setpoint=sp, pos=pos, dt=DT, vehicle="cf")


def _route(n=3600):
    """On the ground for 0.5 s, a 1 m take-off step, 2 s of hover, then circles; and a
    disturbance that repeats (zero on the ground)."""
    t = np.arange(n) * DT
    tc = np.clip(t - 2.5, 0.0, None)
    r = circle(tc, radius=0.8, omega=0.8)
    r[:, 2] = np.where(t < 0.5, 0.05, 1.0)
    on = np.clip((t - 0.5) / 1.0, 0.0, 1.0)
    dist = 0.08 * np.column_stack([np.sin(0.8 * t), np.cos(1.6 * t), np.sin(2.4 * t)])
    return r, dist * on[:, None]


def env_speed_with_noise():
    """The Crazyflie's speed limit plus what 1 mm of position noise adds to a difference."""
    return airframe_envelope("crazyflie").speed + 2 * 4 * 0.001 / DT


def test_learning_removes_what_repeats_and_keeps_the_envelope(rng):
    route, dist = _route()
    f1 = _fly(route, np.zeros_like(route), dist, rng)
    learned = learn_from_data(None, [f1], route=route, envelope="crazyflie")
    assert learned.ok and learned.dt == DT and learned.shift.shape == route.shape
    assert np.all(np.isfinite(learned.shift))
    f2 = _fly(route, learned.shift, dist, rng)
    before = np.sqrt(np.mean(f1.error[300:] ** 2, axis=0))
    after = np.sqrt(np.mean(f2.error[300:] ** 2, axis=0))
    assert np.all(after < 0.35 * before), (before, after)
    # and inside the envelope on the flight it produced (speed, horizontal acceleration)
    v2 = np.abs(np.diff(f2.pos[300:], axis=0)) / DT
    assert v2[:, :2].max() < env_speed_with_noise(), v2.max()
    # flyable: the shift's own speed and acceleration within the Crazyflie envelope
    env = airframe_envelope("crazyflie")
    v = np.abs(np.diff(learned.shift, axis=0)) / DT
    a = np.abs(np.diff(learned.shift, 2, axis=0)) / DT**2
    assert v.max() <= env.shift_speed * (1 + 1e-6)
    assert a.max() <= env.shift_accel * (1 + 1e-3)
    # predicted by a model that did not produce the shift: an improvement on every axis
    for ax in learned.axes:
        assert ax.learned, ax.reason
        assert ax.predicted_ratio < 0.95


def test_a_10_hz_log_with_noise_learns_as_a_100_hz_one(rng):
    """An autopilot's 10 Hz log (ArduPilot, many PX4 topics): the position noise
    differentiated twice is no acceleration of the vehicle's, and must not scale the shift
    back (it did, to a fifth, before the route's-grid check smoothed as the QP does)."""
    dt = 0.1
    step = int(round(dt / DT))
    route, dist = _route(3600)
    route, dist = route[::step], dist[::step]

    def fly(shift):
        sp = route + shift
        pos = np.column_stack([_lag2(sp[:, i], 0.1, 2.5, 0.6, 1.0, dt=dt, y0=route[0, i])
                               for i in range(3)])  # fmt: skip
        pos = pos + dist + rng.normal(0.0, 0.01, pos.shape)
        return Flight.from_arrays(route=route, setpoint=sp, pos=pos, dt=dt, vehicle="ap")

    f1 = fly(np.zeros_like(route))
    learned = learn_from_data(None, [f1], route=route, envelope="ardupilot")
    assert learned.ok and learned.dt == dt
    f2 = fly(learned.shift)
    before = np.sqrt(np.mean(f1.error[30:, :2] ** 2, axis=0))
    after = np.sqrt(np.mean(f2.error[30:, :2] ** 2, axis=0))
    assert np.all(after < 0.5 * before), (before, after)
    for ax in learned.axes[:2]:
        assert ax.learned, ax.reason
        assert not any(k.startswith("scaled to") for k in ax.binding), ax.binding


def test_a_pure_dead_time_is_learned_in_full(rng):
    """A loop that is a 0.3 s dead time (30 samples, the learner's light model exactly):
    on its QP PIQP and Clarabel stop "inaccurate" at a quarter of the shift; the learner
    goes on to a solver that solves it, and the next flight tracks."""
    n = 2000
    t = np.arange(n) * DT
    route = np.column_stack([np.sin(t), np.cos(t), 1.0 + 0 * t])

    def fly(shift):
        sp = route + shift
        pos = np.vstack([np.tile(sp[0], (30, 1)), sp[:-30]]) + rng.normal(0, 0.002, sp.shape)
        return Flight.from_arrays(route=route, setpoint=sp, pos=pos, dt=DT, vehicle="d")

    f1 = fly(np.zeros_like(route))
    learned = learn_from_data(None, [f1], route=route, axes="x")
    x = learned.axes[0]
    assert x.learned and x.model.startswith("delay"), x.reason
    ideal = np.sin(t + 0.3) - np.sin(t)
    assert np.abs(learned.shift[:, 0]).max() == pytest.approx(np.abs(ideal).max(), rel=0.05)
    f2 = fly(learned.shift)
    late = t > 3.0  # after the ramp-in from the flown (zero) shift
    e1 = np.sqrt(np.mean(f1.error[late, 0] ** 2))
    e2 = np.sqrt(np.mean(f2.error[late, 0] ** 2))
    assert e2 < 0.1 * e1, (e1, e2)


def _csv_flight(tmp_path, name, t, sp, pos):
    """The arrays as a CSV log, imported (what the import finds is in its report)."""
    import warnings

    from pmol.io import ImportOptions, LogImportWarning, import_log

    path = tmp_path / name
    rows = ["t,sx,sy,sz,px,py,pz"] + [
        ",".join("" if not np.isfinite(v) else f"{v:.6f}" for v in (t[k], *sp[k], *pos[k]))
        for k in range(t.size)
    ]
    path.write_text("\n".join(rows) + "\n")
    cmap = "t=t,setpoint_x=sx,setpoint_y=sy,setpoint_z=sz,pos_x=px,pos_y=py,pos_z=pz"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LogImportWarning)
        return import_log(path, ImportOptions(columns=cmap)).flight


def _delayed_circle(rng, n=3000):
    t = np.arange(n) * DT
    sp = np.column_stack([np.sin(t), np.cos(t), 1.0 + 0 * t])
    pos = np.vstack([np.tile(sp[0], (30, 1)), sp[:-30]]) + rng.normal(0, 0.002, sp.shape)
    return t, sp, pos


def test_a_gap_in_the_data_is_no_landing(tmp_path, rng):
    """2 s without positions in the middle of a flight (the setpoint still flying): one
    flight with missing samples, learned from both sides, not two flights."""
    t, sp, pos = _delayed_circle(rng)
    pos[500:700] = np.nan
    f = _csv_flight(tmp_path, "gap.csv", t, sp, pos)
    learned = learn_from_data(None, [f], route=f.route, axes="y")
    assert not any("left out" in w for w in learned.warnings), learned.warnings
    y = learned.axes[1]
    assert y.learned and y.predicted_ratio < 0.2, y.reason


def test_what_the_import_said_is_said_once(tmp_path, rng):
    """Two flights in one log, a landing between them: the import says which it left out,
    and the learner (which finds the same window) does not say it again."""
    t, sp, pos = _delayed_circle(rng, 4000)
    ground = (t < 1.0) | ((t > 12.0) & (t < 20.0))
    sp[ground] = [0.0, 1.0, 0.0]  # on the ground: the setpoint below the vehicle
    pos = np.vstack([np.tile(sp[0], (30, 1)), sp[:-30]])
    pos[:, 2] = np.maximum(pos[:, 2], 0.05)  # it sits on its skids
    pos = pos + rng.normal(0, 0.001, sp.shape)
    f = _csv_flight(tmp_path, "two.csv", t, sp, pos)
    learned = learn_from_data(None, [f], route=f.route, axes="y")
    said = [w.replace("as imported: ", "") for w in learned.warnings]
    assert any("left out" in w for w in said), said
    assert len(said) == len(set(said)), said


def test_an_update_is_never_more_than_twice_the_error_it_cancels(rng):
    """A vehicle far too slow for its route (a 0.8 s lag on a 0.8 Hz sine): its inverse asks
    for about four times the error; without a trusted model that is the sign of a wrong
    one (pmol.transfer.EXPLAIN_FACTOR), so the update is scaled back to twice the error,
    said, and still helps."""
    from pmol.transfer import EXPLAIN_FACTOR

    n = 3000
    t = np.arange(n) * DT
    route = np.column_stack([0.2 * np.sin(2 * np.pi * 0.8 * t), 0 * t, 1.0 + 0 * t])
    b, a, _ = cont2discrete(([1.0], [0.8, 1.0]), DT, method="zoh")

    def fly(shift):
        sp = route + shift
        x = lfilter(np.ravel(b), np.ravel(a), sp[:, 0])
        pos = np.column_stack([x, sp[:, 1], sp[:, 2]]) + rng.normal(0, 0.001, sp.shape)
        return Flight.from_arrays(route=route, setpoint=sp, pos=pos, dt=DT, vehicle="slow")

    f1 = fly(np.zeros_like(route))
    learned = learn_from_data(None, [f1], route=route, axes="x",
                              envelope="rotorpy-crazyflie")  # fmt: skip
    x = learned.axes[0]
    assert x.learned, x.reason
    peak_e = np.abs(x.repeat.error[x.repeat.covered]).max()
    assert np.abs(learned.shift[:, 0]).max() <= EXPLAIN_FACTOR * peak_e * (1 + 1e-9)
    assert any("x the largest error it cancels" in k for k in x.binding), x.binding
    f2 = fly(learned.shift)
    late = t > 5.0
    assert np.sqrt(np.mean(f2.error[late, 0] ** 2)) < 0.8 * np.sqrt(np.mean(f1.error[late, 0] ** 2))


def test_iterating_builds_on_the_flown_shift(rng):
    route, dist = _route()
    f1 = _fly(route, np.zeros_like(route), dist, rng)
    s1 = learn_from_data(None, [f1], route=route).shift
    f2 = _fly(route, s1, dist * 1.3, rng)  # the disturbance grew: one update is not enough
    s2 = learn_from_data(None, [f2], route=route)
    # the flown shift placed on the route (to a fraction of a sample: its slope x 4e-5 s)
    assert np.allclose(s2.previous, s1, atol=1e-5)
    f3 = _fly(route, s2.shift, dist * 1.3, rng)
    e2 = np.sqrt(np.mean(f2.error[300:] ** 2))
    e3 = np.sqrt(np.mean(f3.error[300:] ** 2))
    assert e3 < 0.8 * e2


def test_learn_shift_sends_real_flights_to_the_data_learner(rng):
    route, dist = _route(2400)
    f1 = _fly(route, np.zeros_like(route), dist, rng)
    out = learn_shift(None, [f1], route=route)
    assert type(out).__name__ == "DataShift" and out.ok


def test_a_vehicle_that_holds_a_steady_error_is_not_learned_on_that_axis(rng):
    route, dist = _route()
    dist = dist.copy()
    dist[:, 2] = 0.0
    f1 = _fly(route, np.zeros_like(route), dist, rng)
    pos = f1.pos.copy()
    pos[400:, 2] -= 0.1  # stuck 10 cm low with a constant height setpoint
    f1 = Flight.from_arrays(route=f1.route, setpoint=f1.setpoint, pos=pos, dt=DT, vehicle="cf")
    out = learn_from_data(None, [f1], route=route)
    z = out.axes[2]
    assert not z.learned and "steady error" in z.reason
    assert np.all(out.shift[:, 2] == 0.0)


def test_an_axis_the_route_does_not_move_is_not_learned_from_one_flight(rng):
    # learned from the circles only (after the take-off): z's route is constant there, and
    # its error a disturbance that one flight cannot show to repeat
    route, dist = _route()
    dist = dist.copy()
    dist[:, 2] = 0.03 * rng.standard_normal(dist.shape[0]).cumsum() / 30  # a random walk
    f1 = _fly(route, np.zeros_like(route), dist, rng)
    out = learn_from_data(None, [f1], route=route[400:], window=(4.0, None))
    z = out.axes[2]
    assert not z.learned and "does not move z" in z.reason, z.reason
    assert np.all(out.shift[:, 2] == 0.0)
    assert out.axes[0].learned and out.axes[1].learned


def test_flight_for_predicts_the_other_vehicles_flight_exactly(rng):
    import control

    from pmol import VehicleModel
    from pmol.learn import flight_for

    route, dist = _route(1500)
    ga, gb = ([4.0], [1.0, 2.8, 4.0]), ([9.0], [1.0, 4.2, 9.0])
    A = VehicleModel.from_control("A", control.tf(*ga), DT)
    B = VehicleModel.from_control("B", control.tf(*gb), DT)

    def fly(g):  # scipy's ZOH discretisation, from rest at the first setpoint
        num, den, _ = cont2discrete(g, DT, "zoh")
        return np.column_stack([lfilter(np.ravel(num), den, route[:, i] - route[0, i])
                                for i in range(3)]) + route[0] + dist  # fmt: skip

    fa = Flight.from_arrays(route=route, pos=fly(ga), dt=DT, vehicle="A")
    fb = flight_for(B, fa, A)
    assert fb.vehicle == "B" and fb.meta["across"]["from"] == "A"
    assert np.allclose(fb.pos, fly(gb), atol=1e-9)  # B's flight with A's disturbance
    assert np.allclose(flight_for(A, fa, A).pos, fa.pos, atol=1e-12)
    with pytest.raises(InputError, match="dt"):
        flight_for(VehicleModel.from_control("C", control.tf(*gb), 0.02), fa, A)
    # A's loop explains its x, y errors (a repeating disturbance on top: explained > 0.5 on
    # x, y by construction of the sizes) but not a 0.2 m offset it holds on z: across
    # vehicles z is not learned, and the learner says why
    off = dist.copy()
    off[:, 2] += 0.2 * (np.arange(off.shape[0]) > 100)
    fa2 = Flight.from_arrays(route=route, pos=fly(ga) - dist + off, dt=DT, vehicle="A")
    fb2 = flight_for(B, fa2, A)
    ex = fb2.meta["across"]["explained"]
    assert ex[2] < 0.5, ex
    out = learn_from_data(B, [fb2], route=route)
    assert not out.axes[2].learned and "across vehicles" in out.axes[2].reason
    assert np.all(out.shift[:, 2] == 0.0)


def test_bad_input_names_the_argument():
    with pytest.raises(InputError, match="flights"):
        learn_from_data(None, [], route=np.zeros((10, 3)))
    with pytest.raises(InputError, match="envelope"):
        DataOptions(envelope="jumbo-jet")
    with pytest.raises(InputError, match="folds"):
        DataOptions(folds=1)
    with pytest.raises(InputError, match="axes"):
        DataOptions(axes="xw")
    assert DataOptions(axes="ZX").axes == "xz"
    with pytest.raises(InputError, match="tilt"):
        FlightEnvelope(tilt=95.0)
    assert set(AIRFRAMES) >= {"crazyflie", "px4", "ardupilot", "multirotor"}


# -- the shared real Crazyflie flights ----------------------------------------------------


def _judge(u, y, dt):
    """An independent judge: 2nd order + dead time, output error, from rest (scipy only)."""
    from scipy.optimize import least_squares

    def sim(th, uu, y0):
        return _lag2(uu, th[0], th[1], th[2], th[3], dt, y0=y0)

    best = None
    for tau in (0.0, 0.2):
        for w in (1.5, 3.0):
            r = least_squares(lambda th: sim(th, u, y[0]) - y, [tau, w, 0.6, 1.0],
                              bounds=([0, 0.1, 0.05, 0.3], [2, 60, 4, 3]))  # fmt: skip
            if best is None or r.cost < best.cost:
                best = r
    return lambda s: sim(best.x, s, 0.0)


def test_a_real_crazyflie_pair_learns_what_repeats(shared_data):
    from pmol import load_flight

    folder = shared_data / "crazyflie"
    last = load_flight(folder / "B2_circle_fast_rep2.csv")
    nxt = load_flight(folder / "B2_circle_fast_rep3.csv")
    learned = learn_from_data(None, [last], route=nxt.route)
    fly = np.flatnonzero(nxt.setpoint[:, 2] > 0.45)
    w = slice(fly[0] + 200, fly[-1] + 1)  # the window of the data's ceiling.py
    e = nxt.route - nxt.pos
    ceilings = (0.116, 0.136, 0.234)  # the data's README
    for i in range(3):
        pred = e[:, i] - _judge(nxt.setpoint[:, i], nxt.pos[:, i], nxt.dt)(learned.shift[:, i])
        ratio = math.sqrt(np.mean(pred[w] ** 2) / np.mean(e[w, i] ** 2))
        # x: the route's 1 m step at its start is no flyable shift's (its flyable optimum
        # measured 0.18): within 0.05 of it; y, z within 0.05 of the ceiling
        bound = 0.18 + 0.06 if i == 0 else ceilings[i] + 0.05
        assert ratio <= bound, (i, ratio)


def test_the_crash_is_not_learned_from(shared_data):
    from pmol import load_flight

    folder = shared_data / "crazyflie"
    crash = load_flight(folder / "B2_circle_medium_rep3.csv")
    other = load_flight(folder / "B2_circle_medium_rep2.csv")
    learned = learn_from_data(None, [crash], route=other.route)
    assert any("does not" in w and "track" in w for w in learned.warnings), learned.warnings
    fly = np.flatnonzero(other.setpoint[:, 2] > 0.45)
    w = slice(fly[0] + 200, fly[-1] + 1)
    e = other.route - other.pos
    for i in range(3):
        pred = e[:, i] - _judge(other.setpoint[:, i], other.pos[:, i], other.dt)(
            learned.shift[:, i]
        )
        assert math.sqrt(np.mean(pred[w] ** 2) / np.mean(e[w, i] ** 2)) <= 1.02


def test_a_flight_whose_height_does_not_repeat_is_refused_on_z(shared_data):
    from pmol import load_flight

    folder = shared_data / "crazyflie"
    low = load_flight(folder / "B3_figure8_medium_rep3.csv")  # flies 0.1 m low all along
    learned = learn_from_data(None, [low], route=low.route)
    assert not learned.axes[2].learned and "steady error" in learned.axes[2].reason
    assert learned.axes[0].learned and learned.axes[1].learned


def test_a_flight_as_the_route_is_its_flown_part_as_without_a_route(shared_data):
    """A log's route is NaN where it was not flown (here a gap and the landing): passing the
    flight as ``route`` takes its flown part, as ``route=None`` does; a raw array with NaN is
    refused in one line that says so."""
    pytest.importorskip("pymavlink")
    from pmol.io import import_log

    f = import_log(shared_data / "ardupilot" / "dkla_log171.bin").flight
    flown = np.all(np.isfinite(f.route), axis=1)
    assert 0 < flown.sum() < len(flown)
    own = learn_from_data(None, [f])
    given = learn_from_data(None, [f], route=f)
    assert given.route.shape == (int(flown.sum()), 3)
    np.testing.assert_array_equal(given.route, f.route[flown])
    np.testing.assert_array_equal(given.shift, own.shift)
    bad = f"found 'NaN or inf in {int((~flown).sum())} of {len(flown)} rows'"
    want = r"route: expected finite positions.*pass the flight.*"
    with pytest.raises(InputError, match=want + bad):
        learn_from_data(None, [f], route=f.route)


def test_a_solver_that_stopped_short_is_not_run_again_as_a_fallback(rng, monkeypatch):
    """``"auto"`` first: the solver it picked is not tried a second time from the fallback
    list when it stops short of its tolerance (every other one is tried once)."""
    import dataclasses

    from pmol.limits import SOLVERS

    made = []  # the adapters made (one per QP the learner asks a solver for)

    def short(base):
        class Short(base):  # every solve stops "inaccurate": all the fallbacks are tried
            def __init__(self, qp, options):
                super().__init__(qp, options)
                made.append(base.name)

            def solve(self, data, warm=None):
                return dataclasses.replace(super().solve(data, warm), status="solved inaccurate")

        Short.name = base.name
        return Short

    for name in ("ocp", "piqp", "clarabel"):
        monkeypatch.setitem(SOLVERS, name, short(SOLVERS[name]))
    n = 600
    t = np.arange(n) * DT
    route = np.column_stack([np.sin(t), np.cos(t), 1.0 + 0 * t])
    sp = route.copy()
    pos = np.vstack([np.tile(sp[0], (30, 1)), sp[:-30]]) + rng.normal(0, 0.002, sp.shape)
    f1 = Flight.from_arrays(route=route, setpoint=sp, pos=pos, dt=DT, vehicle="d")
    learn_from_data(None, [f1], route=route, axes="x", solver="auto")
    assert sorted(made) == ["clarabel", "ocp", "piqp"], made  # none twice
