"""The physics guard (issue 18): the flight a shift produces, checked, repaired, never refused
when a feasible shift helps; ILC that survives noise and writes every trial.

Each quantity is computed two ways (the augmented model's channels against differences
of the simulated flight); the repair is checked against every feasible scaled copy of the
learned shift (the constrained optimum is at least as close); bad limits exit 2 with one
line before anything is solved.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from pmol.cli import main
from pmol.errors import InputError
from pmol.ilc import choose_q, read_trials, run_trials
from pmol.limits import (
    AIRFRAMES,
    G_ACCEL,
    FlightEnvelope,
    check_flight,
    envelope_of,
    flight_channels,
    flight_quantities,
    repair_shift,
)
from pmol.models import UncertaintyWeight, VehicleModel
from pmol.references import Route
from pmol.scenario import builtin_text
from pmol.transfer import guard_shift
from pmol.validate import tomllib

from conftest import SEED_B

DT = 0.01


@pytest.fixture(scope="module")
def model_b():
    return VehicleModel.from_table("B", SEED_B, DT)


def _route(n=500):
    t = np.arange(n) * DT
    tau = np.clip(t / 2.0, 0, 1)
    b = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    return np.column_stack([b, 0.5 * b, 1.0 + 0 * b])


def _ideal(model, r):
    """A shift that cancels most of the nominal error: the error itself, advanced."""
    dev = r - r[0]
    e = dev - model.discrete.run(dev)
    return np.vstack([e[1:], e[-1:]]) * 1.5


# ------------------------------------------------------------- quantities, two ways
def test_flight_channels_match_the_differences_of_the_flight(model_b):
    rng = np.random.default_rng(0)
    s = np.cumsum(rng.normal(size=(200, 3)), axis=0) * 1e-3
    Ga = flight_channels(model_b.discrete, DT)
    out = Ga.run(s)
    y = model_b.discrete.run(s)
    q = flight_quantities(y, s - y, s, DT)
    m = 3
    np.testing.assert_allclose(out[:, :m], y, atol=1e-12)
    np.testing.assert_allclose(out[:, m : 2 * m], q["speed"], atol=1e-9)
    np.testing.assert_allclose(out[:, 2 * m : 3 * m], q["accel"], atol=1e-7)
    np.testing.assert_allclose(out[:, 3 * m : 4 * m], q["lead"], atol=1e-12)
    np.testing.assert_allclose(out[:, 4 * m : 5 * m], q["shift_speed"], atol=1e-9)
    np.testing.assert_allclose(out[:, 5 * m : 6 * m], q["shift_accel"], atol=1e-7)
    np.testing.assert_allclose(out[:, 6 * m :], s, atol=0)


def test_tilt_is_the_attitude_the_horizontal_acceleration_needs():
    n = 50
    acc = np.zeros((n, 3))
    acc[:, 0] = G_ACCEL  # 1 g sideways at hover: 45 deg
    y = np.cumsum(np.cumsum(acc, axis=0) * DT, axis=0) * DT
    q = flight_quantities(y, np.zeros_like(y), np.zeros_like(y), DT)
    assert q["tilt"][5:, 0] == pytest.approx(45.0, abs=1e-6)


# ------------------------------------------------------------------ the check
def test_a_gentle_shift_passes_and_a_wild_one_names_each_broken_limit(model_b):
    r = _route()
    env = AIRFRAMES["crazyflie"]
    ok = check_flight(model_b.discrete, r, np.zeros_like(r), env)
    assert ok.ok and "keeps the envelope" in ok.message
    wild = np.zeros_like(r)
    wild[100:, 0] = 2.0  # a 2 m setpoint jump
    bad = check_flight(model_b.discrete, r, wild, env)
    assert not bad.ok
    text = bad.message
    for name in ("speed on x", "accel on x", "tilt", "lead on x", "shift_speed on x"):
        assert name in text, text


def test_a_route_faster_than_the_vehicle_is_not_held_against_the_shift(model_b):
    r = _route() * 4.0  # 4 m in 2 s: faster than the Crazyflie's 1.1 m/s
    env = AIRFRAMES["crazyflie"]
    assert check_flight(model_b.discrete, r, np.zeros_like(r), env).ok


def test_the_uncertainty_band_tightens_the_check(model_b):
    r = _route()
    s = _ideal(model_b, r)
    env = FlightEnvelope(speed=None, tilt=None, lead=None, shift_speed=None, shift_accel=None,
                         accel_z=None, accel=None)  # fmt: skip
    q = check_flight(model_b.discrete, r, s, env.replace(speed=5.0))
    peak = q.peaks["speed"][0]
    env2 = env.replace(speed=1.01 * peak)
    assert check_flight(model_b.discrete, r, s, env2).ok
    band = UncertaintyWeight(bound=0.5, above_hz=0.5)
    assert not check_flight(model_b.discrete, r, s, env2, uncertainty=band).ok


# ------------------------------------------------------------------ the repair
def test_repair_keeps_every_limit_and_is_no_farther_than_any_scaled_shift(model_b):
    r = _route()
    s_hat = _ideal(model_b, r)
    env = AIRFRAMES["crazyflie"].replace(lead=0.05, shift_speed=0.3)
    P = model_b.discrete
    before = check_flight(P, r, s_hat, env)
    assert not before.ok
    rep = repair_shift(P, r, s_hat, env)
    assert rep.status == "repaired" and rep.check.ok
    assert check_flight(P, r, rep.shift, env).ok  # an independent check of the result
    assert rep.rms_repaired < rep.rms_without
    assert set(rep.binding) & {"lead", "shift_speed"}
    assert "binding" in rep.message and "repaired" in rep.message

    def dist(s):
        return float(np.sum((P.run(s - s_hat))[1:] ** 2))

    # the largest feasible scale of the learned shift (bisection): the optimum is closer
    lo, hi = 0.0, 1.0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if check_flight(P, r, mid * s_hat, env).ok else (lo, mid)
    assert dist(rep.shift) <= dist(lo * s_hat) * (1 + 1e-6)


def test_a_shift_within_the_limits_is_not_touched(model_b):
    r = _route()
    s = 0.1 * _ideal(model_b, r)
    rep = repair_shift(model_b.discrete, r, s, AIRFRAMES["px4"])
    assert rep.status == "not needed" and rep.shift is not None
    np.testing.assert_array_equal(rep.shift, s)


def test_refused_only_when_no_feasible_shift_beats_no_shift(model_b):
    r = _route()
    dev = r - r[0]
    harmful = -3.0 * (dev - model_b.discrete.run(dev))  # pushes the wrong way
    env = AIRFRAMES["crazyflie"].replace(lead=0.02)
    rep = repair_shift(model_b.discrete, r, harmful, env)
    assert rep.status == "refused" and not rep.ok
    assert "the nearest shift within the limits does not beat no shift" in rep.message
    assert "\n" not in rep.message
    np.testing.assert_array_equal(rep.shift, 0.0)


def test_guard_shift_returns_the_repair_and_an_ok_assessment(model_b):
    r = _route()
    env = AIRFRAMES["crazyflie"].replace(lead=0.05)
    shift, a = guard_shift(r, _ideal(model_b, r), model_b, env)
    assert a.ok and a.repair.status == "repaired" and a.flight.ok
    d = a.to_dict()
    json.dumps(d)
    assert d["repair"]["status"] == "repaired" and d["flight"]["ok"]


def test_a_chattering_shift_inside_the_envelope_is_repaired_not_refused(model_b):
    from pmol.transfer import assess_shift

    r = _route()
    clean = _ideal(model_b, r) * 0.8 / 1.5
    rng = np.random.default_rng(1)
    noise = 0.01 * rng.standard_normal(clean.shape) * (np.arange(len(r)) > 20)[:, None]
    rough = clean + noise
    env = AIRFRAMES["px4"].replace(shift_speed=50.0, shift_accel=1e5)  # rates do not bind
    assert check_flight(model_b.discrete, r, rough, env).ok
    given = assess_shift(r, rough, model_b)
    assert given.chatter_rms_m > given.chatter_limit_m  # the guard alone would refuse it
    shift, a = guard_shift(r, rough, model_b, env)
    assert a.ok and a.repair.status == "repaired", a.problems
    assert a.chatter_rms_m < 0.1 * a.chatter_limit_m
    assert a.repair.rms_repaired <= a.repair.rms_given * (1 + 1e-3)  # no tracking lost
    # an independent measure: the repaired shift is nearer the clean one than the noisy one
    rms = float(np.sqrt(np.mean((shift - clean) ** 2)))
    assert rms < 0.6 * float(np.sqrt(np.mean(noise**2)))


def test_more_than_the_measured_error_explains_is_a_problem(model_b):
    from pmol.transfer import assess_shift

    r = _route()
    dev = r - r[0]
    err = dev - model_b.discrete.run(dev)
    a = assess_shift(r, 5.0 * err, model_b, flight={"measured_error": err}, check_error=False)
    assert any("more than 2 x the largest measured error" in p for p in a.problems)
    b = assess_shift(r, 1.0 * err, model_b, flight={"measured_error": err}, check_error=False)
    assert not any("measured error" in p for p in b.problems)


# ------------------------------------------------------------------ bad limits
@pytest.mark.parametrize(
    "spec, match",
    [
        ({"speed": -1.0}, "envelope.speed"),
        ({"tilt": float("nan")}, "envelope.tilt"),
        ({"tilt": 95.0}, "envelope.tilt"),
        ({"airframe": "zeppelin"}, "envelope.airframe"),
        ({"speeed": 1.0}, "envelope.speeed"),
    ],
)
def test_bad_envelope_values_are_refused(spec, match):
    with pytest.raises(InputError, match=match):
        envelope_of(spec)


def test_envelope_tables_start_from_an_airframe():
    e = envelope_of({"airframe": "crazyflie", "lead": "none", "speed": 2.0})
    assert e.lead is None and e.speed == 2.0 and e.tilt == AIRFRAMES["crazyflie"].tilt


def _scenario(tmp_path, extra: str) -> str:
    text = builtin_text("seed_unified") + extra
    p = tmp_path / "s.toml"
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize(
    "extra",
    [
        '\n[envelope]\nairframe = "crazyflie"\nspeed = -1.0\n',
        "\n[envelope]\ntilt = nan\n",
        '\n[envelope]\nairframe = "blimp"\n',
    ],
)
def test_bad_limits_exit_2_with_one_line_before_any_flight(tmp_path, capsys, extra):
    code = main(["run", _scenario(tmp_path, extra), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "envelope" in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------ ILC and noise
def _ilc_case():
    nominal = VehicleModel.from_table("B", SEED_B, DT)
    import control

    truth = VehicleModel.from_control("B-true", control.tf([720.0], [1.0, 27.2, 180.0, 720.0]), DT)
    route = Route([[0, 0, 0], [1, 0, 0], [1, 1, 0.5]], segment_time=1.5).sample(DT)
    return nominal, truth, route


def test_noise_is_read_from_trial_to_trial_differences():
    nominal, truth, route = _ilc_case()
    r = route.deviation()
    rng = np.random.default_rng(4)
    s = np.zeros_like(r)
    y = truth.discrete.run(r)
    h = np.stack([r - (y + rng.normal(scale=0.002, size=y.shape)) for _ in range(2)])
    q = choose_q(h, np.stack([s, s]), nominal, DT)
    assert q.noise_m == pytest.approx(0.002, rel=0.2)
    assert q.cutoff_hz is not None and 0.2 <= q.cutoff_hz < 20.0
    clean = np.stack([r - y, r - y])
    assert choose_q(clean, np.stack([s, s]), nominal, DT).cutoff_hz is None


def test_noisy_norm_optimal_ilc_converges_and_writes_every_trial(tmp_path):
    """Issue 18: 5 trials of norm-optimal ILC with 2 mm of noise."""
    nominal, truth, route = _ilc_case()
    path = tmp_path / "trials.jsonl"
    res = run_trials(
        truth, nominal, route, trials=6, law="norm-optimal", noise_std=0.002,
        rng=np.random.default_rng(0), trials_file=path,
    )  # fmt: skip
    rel = res.relative()
    assert rel[-1] < 0.05 and np.all(np.diff(res.rms_from_t1)[:3] < 0)
    assert any(q.cutoff_hz is not None for q in res.q_choices)
    dt, rows = read_trials(path)
    assert dt == DT and [row["trial"] for row in rows] == list(range(6))
    np.testing.assert_allclose(rows[3]["shift"], res.shifts[3], atol=1e-8)
    np.testing.assert_allclose(rows[3]["measured_error"], res.measured_errors[3], atol=1e-8)


def test_the_trials_flown_are_kept_when_a_flight_fails(tmp_path):
    nominal, truth, route = _ilc_case()
    path = tmp_path / "trials.jsonl"
    flights = []

    def fly(sp):
        if len(flights) == 3:
            raise RuntimeError("the link dropped")
        flights.append(1)
        return truth.discrete.run(sp)

    with pytest.raises(RuntimeError, match="link"):
        run_trials(fly, nominal, route, trials=5, law="norm-optimal", trials_file=path)
    _, rows = read_trials(path)
    assert [row["trial"] for row in rows] == [0, 1, 2]


def test_the_noisy_scenario_does_not_abort_and_writes_trials(tmp_path, capsys):
    """The case that aborted at its second trial (the update chattered beyond the guard's
    limit with max_shift 0.5 m): the chattering update is not applied, the next ones are
    filtered from the data, and every trial is in DIR/trials.jsonl."""
    d = tomllib.loads(builtin_text("seed_unified"))
    d["limits"]["max_shift"] = 0.5
    d["iterations"] = {"trials": 5, "law": "norm-optimal"}
    den = [1.0, 27.2, 180.0, 720.0]
    d["truth"] = {"noise_std": 0.002, "seed": 0,
                  "vehicles": {"B": {a: {"num": [720.0], "den": den} for a in "xyz"}}}  # fmt: skip
    import tomli_w

    p = tmp_path / "s.toml"
    p.write_text(tomli_w.dumps(d))
    out = tmp_path / "o"
    assert main(["run", str(p), "--out", str(out), "--no-figures"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    rms = m["trials"]["rms_error_m"]
    assert rms[-1] < 0.5 * rms[0]
    _, rows = read_trials(out / "trials.jsonl")
    assert len(rows) == 6


def test_the_target_s_log_parameters_set_its_envelope(model_b):
    from types import SimpleNamespace

    from pmol.transfer import target_envelope

    params = {"MPC_XY_VEL_MAX": 3.0, "MPC_TILTMAX_AIR": 25.0, "MPC_XY_P": 1.5}
    rec = SimpleNamespace(vehicle="B", meta={"import": {"notes": {"parameters": params}}})
    env = target_envelope("auto", model_b, [rec])
    assert env.speed == 3.0 and env.tilt == 25.0 and env.lead == pytest.approx(2.0)
    assert "parameters" in env.source and env.accel == AIRFRAMES["px4"].accel
    assert target_envelope("auto", model_b, []) is None  # 'B' is no airframe: none
    other = SimpleNamespace(vehicle="A", meta=rec.meta)  # a source's log: not the target's
    assert target_envelope("crazyflie", model_b, [other]) == AIRFRAMES["crazyflie"]
