"""The flyability guard and the data-driven robust filter: shifts a pilot would fly.

The issue's measurement: on the demo with 1 mm of position noise and no robust
filter the largest shift was 81 m (1 cm: 811 m), with no warning. With the defaults,
1 mm and 1 cm of noise must give shifts within the route's excursion and a true
error below no learning; an unflyable shift is refused with the fix in the message.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import tomli_w

from pmol.cli import main
from pmol.scenario import builtin_text, parse_scenario, run_scenario
from pmol.signals import rms_error
from pmol.transfer import (
    CHATTER_FRACTION,
    CausalLowpass,
    ShiftRefusedError,
    assess_shift,
    noise_level,
    route_excursion,
)
from pmol.validate import tomllib

from conftest import SEED_B


def demo(noise: float, lead=1, robust=None, limits=True) -> dict:
    d = tomllib.loads(builtin_text("seed_unified"))
    d["truth"] = {"noise_std": noise, "seed": 1}
    d["sources"][0]["lead"] = lead
    if robust is not None:
        d["learning"]["robust_filter"] = robust
    if not limits:
        d.pop("limits")
    return d


@pytest.fixture(scope="module")
def model_b():
    from pmol.models import VehicleModel

    return VehicleModel.from_table("B", SEED_B, 0.01)


def _route(n=400, dt=0.01):
    t = np.arange(n) * dt
    tau = np.clip(t / 2.0, 0, 1)
    b = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    return np.column_stack([b, 0.5 * b, 0 * b])


# ---------------------------------------------------------------- the guard's measures
def test_excursion_is_the_largest_distance_from_the_start():
    r = np.array([[1.0, 1.0, 0.0], [4.0, 5.0, 0.0], [2.0, 1.0, 0.0]])
    assert route_excursion(r) == pytest.approx(5.0)


def test_alternating_shift_chatters_and_a_smooth_one_does_not(model_b):
    r = _route()
    smooth = 0.05 * np.sin(np.linspace(0, np.pi, len(r)))[:, None] * np.ones(3)
    a = assess_shift(r, smooth, model_b)
    assert a.chatter_rms_m < 1e-6 and a.ok is (a.predicted_rms_with_m <= a.predicted_rms_without_m)
    alt = smooth + 0.03 * (-1.0) ** np.arange(len(r))[:, None] * np.array([1.0, 0, 0])
    b = assess_shift(r, alt, model_b)
    # a +-3 cm alternation is 3 cm RMS at Nyquist, all of it above a quarter of the rate
    assert b.chatter_rms_m == pytest.approx(0.03, rel=0.05)
    assert b.chatter_limit_m == pytest.approx(CHATTER_FRACTION * route_excursion(r))
    assert not b.ok and any("chatters" in p for p in b.problems)
    assert b.sign_flip_fraction > 0.95


def test_a_shift_that_smooths_the_routes_own_jump_is_not_chatter(model_b):
    r = _route()
    r[50:] += np.array([0.5, 0.0, 0.0])  # the route jumps (a step route)
    s = np.zeros_like(r)
    s[50:60, 0] = -0.5 * (1 - np.linspace(0, 1, 10))  # the shift spreads the jump over 10 samples
    s[60:, 0] = 0.0
    a = assess_shift(r, s, model_b)
    assert a.chatter_rms_m == 0.0


def test_the_route_excursion_is_no_rule_any_more_max_shift_is(model_b):
    """A shift beyond the route's excursion is not refused for that (issue 18: the proxy
    refused good shifts); the user's max_shift still bounds it."""
    r = _route()
    big = np.zeros_like(r)
    big[100:300, 1] = 1.5 * np.sin(np.linspace(0, np.pi, 200))  # smooth but 1.5 m > 1.118 m
    a = assess_shift(r, big, model_b)
    assert a.bound_from == "excursion" and a.bound_m == pytest.approx(route_excursion(r))
    assert not any("beyond" in p for p in a.problems)
    b = assess_shift(r, big, model_b, max_shift=1.0)
    assert b.bound_m == 1.0 and any("beyond max_shift" in p for p in b.problems)


def test_a_shift_that_makes_the_predicted_error_worse_is_refused(model_b):
    r = _route()
    dev = r - r[0]
    err = dev - model_b.discrete.run(dev)
    a = assess_shift(r, -2.0 * err, model_b)  # pushes the wrong way
    assert a.predicted_rms_with_m > a.predicted_rms_without_m
    with pytest.raises(ShiftRefusedError, match="makes the predicted RMS error worse.*fix: x"):
        a.enforce(fixes=["x"])
    good = assess_shift(r, 0.5 * err, model_b)
    assert good.predicted_rms_with_m < good.predicted_rms_without_m


def test_saturated_most_of_the_time_is_refused(model_b):
    r = _route()
    a = assess_shift(r, np.zeros_like(r), model_b, max_shift=1.0, saturated_samples=200)
    assert a.saturated_fraction == pytest.approx(0.5)
    assert any("sits on max_shift" in p for p in a.problems)


# ---------------------------------------------------------------- the robust filter
def test_noise_level_is_zero_for_smooth_data_and_right_for_white_noise():
    rng = np.random.default_rng(0)
    r = _route(4000)
    assert noise_level(r, 0.01).max() < 1e-6
    got = noise_level(r + 0.002 * rng.standard_normal(r.shape), 0.01)
    np.testing.assert_allclose(got, 0.002, rtol=0.1)


def test_causal_lowpass_is_butterworth_with_unit_dc_gain():
    lp = CausalLowpass(5.0, 0.01, 2)
    assert abs(lp.response([0.0])[0]) == pytest.approx(1.0)
    assert abs(lp.response([5.0])[0]) == pytest.approx(2**-0.5, rel=1e-6)
    step = lp.apply(np.ones((500, 3)))
    np.testing.assert_allclose(step[-1], 1.0, atol=1e-6)


@pytest.mark.parametrize("noise", [0.001, 0.01])
@pytest.mark.parametrize("lead", [1, "all"])
def test_defaults_make_noisy_demo_shifts_flyable_and_better_than_no_learning(noise, lead):
    res = run_scenario(parse_scenario(demo(noise, lead=lead, limits=False)))
    g = res.guard["target"]
    assert g.ok
    assert g.max_abs_shift_m <= route_excursion(res.target.route)
    assert rms_error(res.target.error) < rms_error(res.target_nolearn.error)
    rf = res.metrics()["robust_filter"]
    # recorded sources get a zero-phase low pass, a source one sample ahead a causal one
    assert rf["kind"] == ("lowpass" if lead == "all" else "causal-lowpass")
    assert 0.1 <= rf["cutoff_hz"] < 25.0
    assert any("robust filter" in w for w in res.warnings)


def test_without_noise_the_exact_law_stays_exact():
    res = run_scenario(parse_scenario(demo(0.0)))
    assert res.metrics()["robust_filter"]["kind"] == "none"
    assert rms_error(res.target.error, 1) < 1e-12


def test_no_filter_on_noisy_data_is_repaired_not_refused(tmp_path, capsys):
    """Noise through the unfiltered inverse: a shift saturated at max_shift on almost every
    sample that chatters. The guard flies the constrained optimum of the raw shift instead
    (issue 18: repair, not refusal); --force flies it as learned, with the warning."""
    path = tmp_path / "noisy.toml"
    path.write_text(tomli_w.dumps(demo(0.001, robust={"kind": "none"})))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--no-figures"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["guard"]["target"]["ok"]
    assert any("repaired to the constrained optimum" in w for w in m["warnings"])
    assert m["guard"]["target"]["max_abs_shift_m"] < 1.0  # measured 0.68 m (5 m clipped)
    # --force flies it, and the warning says what the guard found
    capsys.readouterr()
    assert main(["run", str(path), "--out", str(out), "--no-figures", "--force",
                 "--overwrite"]) == 0  # fmt: skip
    m = json.loads((out / "metrics.json").read_text())
    assert not m["guard"]["target"]["ok"]
    assert any("flown although" in w and "chatters" in w for w in m["warnings"])


def test_learn_repairs_a_chattering_shift_and_says_so(tmp_path, capsys):
    data = demo(0.002, lead="all", limits=False)
    sc = tmp_path / "sc.toml"
    sc.write_text(tomli_w.dumps(data))
    run_dir = tmp_path / "run"
    assert main(["run", str(sc), "--out", str(run_dir), "--records", "--no-figures"]) == 0
    capsys.readouterr()
    base = [
        "learn",
        "--from",
        str(run_dir / "records" / "source0.csv"),
        "--models",
        str(sc),
        "--target",
        "B",
        "--route",
        str(sc),
        "--weights",
        "1",
    ]
    out = tmp_path / "shift.csv"
    # noise through the exact inverse, unfiltered: tens of metres of chatter; repaired to the
    # constrained optimum (the repair weighs the shift's rate), not refused (issue 18)
    assert main([*base, "--out", str(out), "--robust-filter", "none"]) == 0
    printed = capsys.readouterr()
    assert "flyability: passed" in printed.out and "(repaired" in printed.out
    assert "repaired to the constrained optimum" in printed.out + printed.err
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    shift, route = rows[:, 7:10], rows[:, 1:4]
    assert np.abs(shift).max() <= route_excursion(route)

    # no chatter by the guard's measure, computed here with an FFT: the content of the
    # setpoint above a quarter of the sample rate, less the route's, within 1 % of the bound
    def high(x):
        f = np.fft.rfftfreq(x.shape[0], 0.01)
        X = np.fft.rfft(x - x.mean(axis=0), axis=0)
        return np.sqrt(np.sum(np.abs(X[f > 25.0]) ** 2) * 2 / x.shape[0] ** 2)

    assert high(route + shift) - high(route) < 0.01 * route_excursion(route)
    # the default (auto) learns a flyable shift from the same record, and says what it chose
    assert main([*base, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "flyability: passed" in printed and "robust filter: lowpass" in printed
    shift = np.loadtxt(out, delimiter=",", skiprows=1)[:, 7:10]
    route = np.loadtxt(out, delimiter=",", skiprows=1)[:, 1:4]
    assert np.abs(shift).max() <= route_excursion(route)


def test_a_route_that_is_not_a_scaled_copy_names_both_extents_and_the_option(tmp_path, capsys):
    data = demo(0.0, lead="all", limits=False)
    sc = tmp_path / "sc.toml"
    sc.write_text(tomli_w.dumps(data))
    run_dir = tmp_path / "run"
    assert main(["run", str(sc), "--out", str(run_dir), "--records", "--no-figures"]) == 0
    other = copy.deepcopy(data)
    other["reference"]["waypoints"][1] = [5.02, 0.0, 0.0]  # 2 % off on x in one segment
    route = tmp_path / "route.toml"
    route.write_text(tomli_w.dumps(other))
    capsys.readouterr()
    argv = [
        "learn",
        "--from",
        str(run_dir / "records" / "source0.csv"),
        "--models",
        str(sc),
        "--target",
        "B",
        "--route",
        str(route),
        "--weights",
        "1",
        "--out",
        str(tmp_path / "s.csv"),
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "route x" in err and "the record's x spans" in err and "the target's [3, 5.02] m" in err
    assert "--route-tolerance" in err
    assert main([*argv, "--route-tolerance", "0.05", "--force"]) == 0


def test_explained_error_is_the_fit_of_the_measured_error_by_the_model():
    """100 % when the error is the model's; 1 - 1/sqrt(2) with as much independent noise."""
    from pmol.models import VehicleModel
    from pmol.transfer import explained_error

    dt = 0.01
    model = VehicleModel.from_table("B", SEED_B, dt)
    t = np.arange(3000)[:, None] * dt
    ref = np.hstack([np.sin(0.5 * t), np.sin(t) * np.cos(0.5 * t), 0.2 * np.sin(0.3 * t)])
    dev = ref - ref[0]
    zero = np.zeros_like(ref)
    e = dev - model.discrete.run(dev)
    assert explained_error(model, ref, e, zero) == pytest.approx(100.0, abs=1e-9)
    rng = np.random.default_rng(3)
    m = model.learned_axes
    a = e[1:, m]
    sigma = np.linalg.norm(a - a.mean(axis=0)) / np.sqrt(a.size)
    noisy = e + rng.normal(0.0, sigma, e.shape)
    # ||noise|| / ||e + noise - mean|| -> 1 / sqrt(2) for independent noise of e's spread
    expected = 100 * (1 - 1 / np.sqrt(2))
    assert explained_error(model, ref, noisy, zero) == pytest.approx(expected, abs=2.0)
    assert explained_error(model, ref, rng.normal(0.0, sigma, e.shape), zero) < 0.0
