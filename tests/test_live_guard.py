"""The physics guard live (:class:`pmol.live.FlightPredictor`, :class:`pmol.live.FlightGuard`),
checked against the batch physics guard of :mod:`pmol.limits`: its streamed prediction is
the flight ``check_flight`` predicts, a shift within the envelope goes through unchanged,
one that breaks a limit is repaired so that ``check_flight`` passes on the whole flight,
with the binding limits named; the learner node uses it by default where the target has a
model and an envelope, and equals batch where it does not bind."""

from __future__ import annotations

import numpy as np
import pytest

from pmol.limits import FlightEnvelope, check_flight, flight_quantities, output_box
from pmol.live import (
    GUARD_LIMITS,
    BoundGuard,
    FlightGuard,
    FlightPredictor,
    LearnerNode,
    development_keys,
    live_names,
    node_guard,
    virtual_fleet,
)
from pmol.models import UncertaintyWeight
from pmol.scenario import parse_scenario, run_scenario

pytest.importorskip("msgpack")

DT = 0.01
LOOSE = dict(speed=50.0, accel=500.0, accel_z=500.0, tilt=85.0, lead=50.0, shift_speed=500.0,
             shift_accel=1e5)  # fmt: skip


def _tf(wn: float, zeta: float = 0.6) -> dict:
    return {"num": [wn**2], "den": [1.0, 2 * zeta * wn, wn**2]}


def scenario(envelope: dict | None = None, n: int = 3) -> dict:
    """``n`` sources, a 2nd-order target, a fast route (a learned shift of ~0.3 m)."""
    rng = np.random.default_rng(4)
    wp = np.cumsum(rng.uniform(-1, 1, (4, 3)), axis=0)
    vehicles = {"B": {a: _tf(6.0) for a in "xyz"}}
    sources = []
    for k in range(n):
        vehicles[f"A{k}"] = {a: _tf(3.5 + 3.0 * k / max(1, n - 1)) for a in "xyz"}
        sources.append({"vehicle": f"A{k}", "scale": [1.0, -1.0, 0.5],
                        "start": [float(x) for x in rng.uniform(-5, 5, 3)], "lead": 1,
                        "weight": 1.0 / n})  # fmt: skip
    d = {
        "name": "guarded",
        "dt": DT,
        "reference": {
            "waypoints": wp.tolist(),
            "shape": "minjerk",
            "segment_time": 1.0,
            "final_hold": 0.5,
        },  # fmt: skip
        "vehicles": vehicles,
        "target": {"vehicle": "B"},
        "sources": sources,
        "learning": {"robust_filter": {"kind": "none"}},
        "limits": {"max_shift": 5.0, "max_speed": 100.0, "max_accel": 1e5},
    }
    if envelope is not None:
        d["envelope"] = envelope
    return d


@pytest.fixture(scope="module")
def batch():
    sc = parse_scenario(scenario())
    res = run_scenario(sc, guard="warn")
    f = res.target
    return sc, sc.vehicles[sc.target].discrete, f.route, f.shift


def stream(model, route, shift, env, *, prepare=True, **options):
    """The guard run sample by sample over a whole flight: the predictor, the shifts sent
    and the predicted flight it streamed (``(N, 18)``); ``prepare``: as the node does
    between shifts (else every check is the full one)."""
    p = FlightPredictor(model, env, lambda i: tuple(route[i]), len(route), tuple(route[0]),
                        **options)  # fmt: skip
    out, now = [], []
    for i in range(len(route)):
        out.append(p.check(i, tuple(route[i]), tuple(shift[i])))
        now.append(p.now.copy())
        if prepare:
            p.prepare()
    return p, np.array(out), np.array(now)


#: The model uncertainty of the band's tests: 30 % from 3 Hz (the corner at 1 Hz).
BAND = UncertaintyWeight(0.3, 3.0)


def rms(model, route, shift):
    dev = route - route[0]
    e = (dev - model.run(dev + shift))[1:]
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


@pytest.mark.parametrize("prepare", [False, True])
def test_streamed_prediction_is_the_batch_flight(batch, prepare):
    sc, model, route, shift = batch
    env = FlightEnvelope(**LOOSE)
    p, out, now = stream(model, route, shift, env, prepare=prepare, max_shift=5.0)
    dev = route - route[0]
    y = model.run(dev + shift)  # the batch prediction, independently
    q = flight_quantities(y, dev + shift - y, shift, DT)
    np.testing.assert_allclose(now[:, 0:3], y, atol=1e-9)
    for k, name in enumerate(("speed", "accel", "lead", "shift_speed", "shift_accel"), 1):
        np.testing.assert_allclose(now[:, 3 * k : 3 * k + 3], q[name], atol=1e-6, err_msg=name)
    # within the envelope: every shift goes through as learned (live = batch)
    assert check_flight(model, route, shift, FlightEnvelope(**LOOSE)).ok
    np.testing.assert_array_equal(out, shift)
    st = p.status()
    assert st["checked"] == len(route) and st["repaired"] == 0 and st["breaches"] == 0
    # prepared, nearly every shift is taken by the box check (six comparisons)
    assert st["in_box"] > (0.9 * len(route) if prepare else -1)
    assert st["in_box"] == 0 or prepare


@pytest.mark.parametrize("prepare", [False, True])
@pytest.mark.parametrize("limit", ["speed", "accel", "tilt", "lead", "shift_speed", "shift_accel"])
def test_a_breaking_shift_is_repaired_so_that_check_flight_passes(batch, limit, prepare):
    sc, model, route, shift = batch

    # the learned shift with a sharp 30 cm bump added on x (up and down in 0.1 s each,
    # min-jerk): it asks for more speed, acceleration and tilt than the route does
    def step(k):
        tau = np.clip((np.arange(len(route)) - k) / 10.0, 0.0, 1.0)
        return 10 * tau**3 - 15 * tau**4 + 6 * tau**5

    shift = shift.copy()
    shift[:, 0] += 0.3 * (step(150) - step(170))
    given = check_flight(model, route, shift, FlightEnvelope(**LOOSE))
    kw = dict(LOOSE)
    kw[limit] = 0.8 * given.peaks[limit][0]
    if limit == "accel":
        kw["accel_z"] = kw["accel"]
    env = FlightEnvelope(**kw)
    assert not check_flight(model, route, shift, env).ok
    p, out, _ = stream(model, route, shift, env, prepare=prepare, max_shift=5.0)
    after = check_flight(model, route, out, env)
    assert after.ok, after.breaches
    st = p.status()
    assert st["repaired"] > 0 and st["infeasible"] == 0 and st["breaches"] == 0
    assert set(st["binding"]) == {limit}  # named: the limit that binds, nothing else
    assert np.all(np.isfinite(out))
    # never a jump: the shift changes no faster than the learned one does, or its limit
    step = np.abs(np.diff(out, axis=0)).max() / DT
    assert step <= max(np.abs(np.diff(shift, axis=0)).max() / DT, kw["shift_speed"]) * 1.01
    # repaired, not refused: still far better than no shift
    assert rms(model, route, out) < 0.5 * rms(model, route, 0 * shift)


def test_several_limits_and_a_geofence(batch):
    sc, model, route, shift = batch
    given = check_flight(model, route, shift, FlightEnvelope(**LOOSE))
    pk = given.peaks
    env = FlightEnvelope(speed=50.0, accel=500.0, accel_z=500.0, tilt=0.9 * pk["tilt"][0],
                         lead=0.85 * pk["lead"][0], shift_speed=0.9 * pk["shift_speed"][0],
                         shift_accel=1e5)  # fmt: skip
    # a geofence the learned flight breaks: 2 cm inside its farthest reach from the start
    dev = route - route[0]
    y = route[0] + model.run(dev + shift)
    j = int(np.argmax(y.max(axis=0) - route[0]))
    fence = np.full(3, np.inf)
    fence[j] = y[:, j].max() - 0.02
    box = output_box(route, route[0], geofence_max=fence)
    assert not check_flight(model, route, shift, env, box=box).ok
    p, out, _ = stream(model, route, shift, env, max_shift=5.0, box=box)
    after = check_flight(model, route, out, env, box=box)
    assert after.ok, after.breaches
    st = p.status()
    assert {"geofence", "lead"} <= set(st["binding"]) <= set(GUARD_LIMITS)
    assert st["breaches"] == 0


def test_non_finite_shifts_and_gaps(batch):
    sc, model, route, shift = batch
    env = FlightEnvelope(**LOOSE)
    p = FlightPredictor(model, env, lambda i: tuple(route[i]), len(route), tuple(route[0]))
    assert p.check(0, tuple(route[0]), tuple(shift[0])) == tuple(shift[0])
    s = p.check(1, tuple(route[1]), (float("nan"), 0.0, float("inf")))
    assert all(np.isfinite(s)) and p.status()["non_finite"] == 1
    p.check(5, tuple(route[5]), tuple(shift[5]))  # 2..4 withheld upstream: the fallback flown
    assert p.status()["gap_samples"] == 3
    p.check(0, tuple(route[0]), tuple(shift[0]))  # the learner's flight again from sample 0
    assert p.status()["restarts"] == 1


def test_the_node_guards_with_the_physics_guard_by_default():
    plain = parse_scenario(scenario())
    keys = development_keys("pmol", live_names(plain))
    assert isinstance(LearnerNode(plain, keys).guard, BoundGuard)  # no envelope known
    sc = parse_scenario(scenario({"airframe": "px4"}))
    node = LearnerNode(sc, keys)
    assert isinstance(node.guard, FlightGuard)
    assert set(node.guard.predictors) == {"target"}
    st = node.status(0.0)["guard"]
    assert st["kind"] == "flight" and "px4" in st["vehicles"]["target"]["envelope"]
    assert isinstance(node_guard(plain, {}, 10), BoundGuard)


def test_live_equals_batch_where_the_guard_does_not_bind():
    sc = parse_scenario(scenario(dict(LOOSE)))
    batch = run_scenario(sc, guard="warn")
    fleet = virtual_fleet(sc, max_speed=100.0, max_accel=1e5).run()
    tgt = fleet.target
    assert tgt._has.all()
    np.testing.assert_allclose(tgt.history()["shift"], batch.target.shift, rtol=0, atol=1e-9)
    st = fleet.learner.status(0.0)["guard"]["vehicles"]["target"]
    assert st["repaired"] == 0 and st["checked"] == len(batch.target.shift)


def test_live_repairs_to_the_envelope():
    loose = parse_scenario(scenario(dict(LOOSE)))
    batch = run_scenario(loose, guard="warn")
    model = loose.vehicles[loose.target].discrete
    peak = check_flight(model, batch.target.route, batch.target.shift,
                        FlightEnvelope(**LOOSE)).peaks["lead"][0]  # fmt: skip
    tight = dict(LOOSE, lead=0.8 * peak)
    sc = parse_scenario(scenario(tight))
    fleet = virtual_fleet(sc, max_speed=100.0, max_accel=1e5).run()
    sent = fleet.target.history()["shift"]
    assert fleet.target._has.all()
    after = check_flight(model, batch.target.route, sent, sc.envelope_of(sc.target))
    assert after.ok, after.breaches
    st = fleet.learner.status(0.0)["guard"]["vehicles"]["target"]
    assert st["repaired"] > 0 and "lead" in st["binding"] and st["breaches"] == 0


def _bumped(route, shift):
    """The learned shift with a sharp 30 cm bump on x (up and down in 0.1 s each)."""

    def step(k):
        tau = np.clip((np.arange(len(route)) - k) / 10.0, 0.0, 1.0)
        return 10 * tau**3 - 15 * tau**4 + 6 * tau**5

    shift = shift.copy()
    shift[:, 0] += 0.3 * (step(150) - step(170))
    return shift


def _envelope(limit: str, value: float) -> FlightEnvelope:
    kw = dict(LOOSE, **{limit: value})
    if limit == "accel":
        kw["accel_z"] = value
    return FlightEnvelope(**kw)


def _verdicts(model, route, shift, env, **options):
    """Per sample, whether the live guard (checking only) finds the flight broken there."""
    p = FlightPredictor(model, env, lambda i: tuple(route[i]), len(route), tuple(route[0]),
                        max_shift=5.0, repair=False, **options)  # fmt: skip
    out = []
    for i in range(len(route)):
        before = p.breaches
        assert p.check(i, tuple(route[i]), tuple(shift[i])) == tuple(shift[i])  # as given
        p.prepare()
        out.append(p.breaches > before)
    return np.array(out)


@pytest.mark.parametrize("limit", ["speed", "accel", "tilt", "lead"])
def test_the_band_verdict_per_sample_is_check_flights(batch, limit):
    sc, model, route, shift = batch
    # a limit 1 % above the learned flight's peak: kept without the band, broken with it
    peak = check_flight(model, route, shift, FlightEnvelope(**LOOSE)).peaks[limit][0]
    env = _envelope(limit, 1.01 * peak)
    assert check_flight(model, route, shift, env).ok
    assert not check_flight(model, route, shift, env, uncertainty=BAND).ok

    # the truth, per sample: does the flight up to it (batch, the same band) keep the limits
    def kept(n):
        return check_flight(model, route[:n], shift[:n], env, uncertainty=BAND).ok

    truth = np.array([not kept(i + 1) for i in range(len(route))])
    live = _verdicts(model, route, shift, env, uncertainty=BAND)
    np.testing.assert_array_equal(np.maximum.accumulate(live), truth)
    # without the band the live guard finds nothing broken: the band is what binds
    assert not _verdicts(model, route, shift, env).any()


@pytest.mark.parametrize("prepare", [False, True])
@pytest.mark.parametrize("case", ["band only", "bump"])
@pytest.mark.parametrize("limit", ["speed", "accel", "tilt", "lead"])
def test_a_shift_breaking_the_band_is_repaired_so_that_check_flight_passes(batch, limit, case,
                                                                            prepare):  # fmt: skip
    sc, model, route, shift = batch
    if case == "band only":  # the nominal flight keeps the limit, its band does not
        peak = check_flight(model, route, shift, FlightEnvelope(**LOOSE)).peaks[limit][0]
        env = _envelope(limit, 1.01 * peak)
        assert check_flight(model, route, shift, env).ok
    else:  # a bump well beyond the limit with its band
        shift = _bumped(route, shift)
        peak = check_flight(model, route, shift, FlightEnvelope(**LOOSE),
                            uncertainty=BAND).peaks[limit][0]  # fmt: skip
        env = _envelope(limit, 0.8 * peak)
    assert not check_flight(model, route, shift, env, uncertainty=BAND).ok
    p, out, _ = stream(model, route, shift, env, prepare=prepare, max_shift=5.0,
                       uncertainty=BAND)  # fmt: skip
    after = check_flight(model, route, out, env, uncertainty=BAND)
    assert after.ok, after.breaches
    st = p.status()
    assert st["repaired"] > 0 and st["infeasible"] == 0 and st["breaches"] == 0
    assert set(st["binding"]) == {limit}
    assert "band 0.3 above 3 Hz" in st["envelope"]
    assert np.all(np.isfinite(out))
    assert rms(model, route, out) < 0.5 * rms(model, route, 0 * shift)


def test_the_node_guard_checks_the_scenarios_band():
    d = scenario(dict(LOOSE))
    d["learning"]["uncertainty"] = {"kind": "multiplicative", "bound": 0.3, "above_hz": 3.0}
    sc = parse_scenario(d)
    guard = node_guard(sc, {"target": ("B", lambda i: (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), True)},
                       10)  # fmt: skip
    assert guard.predictors["target"].uncertainty == BAND
    assert node_guard(parse_scenario(scenario(dict(LOOSE))), {"t": ("B", lambda i: (0.0,) * 3,
                      (0.0,) * 3, True)}, 10).predictors["t"].uncertainty is None  # fmt: skip
    # where the guard does not bind (with the band), live equals batch
    batch = run_scenario(sc, guard="warn")
    fleet = virtual_fleet(sc, max_speed=100.0, max_accel=1e5).run()
    np.testing.assert_allclose(fleet.target.history()["shift"], batch.target.shift, rtol=0,
                               atol=1e-9)  # fmt: skip
    st = fleet.learner.status(0.0)["guard"]["vehicles"]["target"]
    assert st["repaired"] == 0 and "band 0.3 above 3 Hz" in st["envelope"]
    # a speed limit the learned flight keeps, but not with its band: the node repairs it
    model, route = sc.vehicles[sc.target].discrete, batch.target.route
    peak = check_flight(model, route, batch.target.shift, FlightEnvelope(**LOOSE)).peaks
    d["envelope"] = dict(LOOSE, speed=1.01 * peak["speed"][0])
    tight = parse_scenario(d)
    env = tight.envelope_of(tight.target)
    assert not check_flight(model, route, batch.target.shift, env, uncertainty=BAND).ok
    fleet = virtual_fleet(tight, max_speed=100.0, max_accel=1e5).run()
    sent = fleet.target.history()["shift"]
    after = check_flight(model, route, sent, env, uncertainty=BAND)
    assert after.ok, after.breaches
    st = fleet.learner.status(0.0)["guard"]["vehicles"]["target"]
    assert st["repaired"] > 0 and "speed" in st["binding"] and st["breaches"] == 0
