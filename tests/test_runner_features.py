"""Runner features: identified vehicles, ILC trials, bounded inverses, RotorPy truth."""

from __future__ import annotations

import json

import numpy as np
import pytest
import tomli_w

from pmol.cli import main
from pmol.scenario import parse_scenario, run_scenario
from pmol.signals import rms_error
from pmol.transfer import ShiftRefusedError

from conftest import SEED_A, SEED_B


def lagged(wn, zeta, lag):
    e = {"num": [wn**2 * lag], "den": list(np.polymul([1.0, 2 * zeta * wn, wn**2], [1.0, lag]))}
    return {"x": e, "y": e, "z": e}


def base(**over):
    data = {
        "name": "features",
        "dt": 0.01,
        "reference": {
            "waypoints": [[0, 0, 0], [1, 0, 0], [1, 1, 0.5], [0, 0, 0]],
            "shape": "minjerk",
            "segment_time": 1.2,
            "final_hold": 1.0,
        },
        "vehicles": {"A": SEED_A, "B": SEED_B},
        "target": {"vehicle": "B"},
        "sources": [
            {"vehicle": "A", "scale": [2.0, 0.5, 0.5], "start": [3, 0, 0], "lead": 1, "weight": 1.0}
        ],
        "learning": {"law": "exact"},
        "truth": {"seed": 0},
    }
    data.update(over)
    return data


def test_identified_vehicles_replace_missing_models_and_learning_still_works():
    truth = {"A": lagged(4.0, 0.37, 12.0), "B": SEED_B}
    data = base(
        vehicles={
            "A": {
                "identify": True,
                "identification": {"duration": 30.0, "amplitude": 0.5, "band_hz": [0.05, 3.0]},
            },
            "B": SEED_B,
        },
        truth={"seed": 1, "noise_std": 0.0005, "vehicles": truth},
        learning={"law": "exact", "robust_filter": {"kind": "lowpass", "cutoff_hz": 5.0}},
    )
    data["sources"][0]["lead"] = "all"
    res = run_scenario(parse_scenario(data))
    ident = res.identified["A"]
    assert min(ident.fit.values()) > 95.0
    # the identified model has unit DC gain, as a loop with integral action must
    np.testing.assert_allclose(
        res.scenario.vehicles["A"].continuous_dcgain(), np.eye(3), atol=1e-12
    )
    assert rms_error(res.target.error) < 0.05 * rms_error(res.target_nolearn.error)
    assert res.metrics()["identified"]["A"]["fit_percent"]["x"] > 95.0


def test_trials_improve_on_the_transfer_and_are_reported():
    data = base(
        vehicles={"A": SEED_A, "B": SEED_B},
        truth={"seed": 2, "noise_std": 0.001, "vehicles": {"B": lagged(6.0, 0.6, 20.0)}},
        iterations={"trials": 3, "law": "norm-optimal", "gains": {"lam": 1e-4}},
        learning={
            "law": "exact",
            "uncertainty": {"kind": "multiplicative", "bound": 0.3, "above_hz": 2.0},
        },
    )
    res = run_scenario(parse_scenario(data))
    m = res.metrics()
    rms = m["trials"]["rms_error_m"]
    assert len(rms) == 4  # the transfer flight and three trials
    assert all(b < a for a, b in zip(rms, rms[1:], strict=False))  # monotonic here
    assert rms[-1] < 0.05 * m["target"]["rms_error_without_learning_m"]
    assert m["target"]["rms_error_m"] == pytest.approx(rms[-1])  # series show the last trial
    assert m["trials"]["convergence"]["monotonic"] in (True, False)
    assert m["convergence"]["robust"] is True


def test_non_minimum_phase_target_uses_a_bounded_inverse_and_reports_it(tmp_path):
    import tomli_w

    data = base(vehicles={"A": lagged(4.0, 0.37, 25.0), "B": lagged(6.0, 0.6, 20.0)})
    p = tmp_path / "nmp.toml"
    p.write_text(tomli_w.dumps(data))
    assert main(["run", str(p), "--out", str(tmp_path / "o"), "--no-figures"]) == 0
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["inverse"] == ["norm-optimal"]
    src = m["sources"][0]
    assert src["preview_available"] == 1 and src["preview_needed"] > 1
    assert m["target"]["rms_error_from_t1_m"] < 0.05 * m["target"]["rms_error_without_learning_m"]
    data["learning"]["inverse"] = "causal"
    p.write_text(tomli_w.dumps(data))
    assert main(["run", str(p), "--out", str(tmp_path / "o2"), "--no-figures"]) == 2
    assert not (tmp_path / "o2").exists()


@pytest.mark.rotorpy
def test_rotorpy_vehicles_identified_transfer_and_one_trial():
    pytest.importorskip("rotorpy", reason='needs the "rotorpy" extra: pip install "pmol[rotorpy]"')
    data = base(
        reference={
            "waypoints": [[0, 0, 1], [1, 0, 1], [1, 1, 1.3], [0, 0, 1]],
            "shape": "minjerk",
            "segment_time": 1.5,
            "final_hold": 1.0,
        },
        vehicles={
            "A": {"identify": True, "identification": {"duration": 25.0}},
            "B": {"identify": True, "identification": {"duration": 25.0}},
        },
        truth={
            "seed": 0,
            "noise_std": 0.001,
            "vehicles": {
                "A": {"rotorpy": "crazyflie"},
                "B": {
                    "rotorpy": "crazyflie",
                    "mass": 0.0387,
                    "controller_overrides": {"mass": 0.03},
                },
            },
        },
        learning={"law": "exact", "robust_filter": {"kind": "lowpass", "cutoff_hz": 4.0}},
        limits={"max_shift": 1.0},
        iterations={"trials": 1},
    )
    data["sources"][0].update(lead="all", scale=[1.5, 1.5, 1.0], start=[3.0, 0.0, 1.0])
    res = run_scenario(parse_scenario(data))
    rms = res.metrics()["trials"]["rms_error_m"]
    base_rms = rms_error(res.target_nolearn.error)
    assert rms[0] < 0.5 * base_rms  # one-shot transfer: at least 50 % less error
    assert rms[1] < 0.2 * base_rms  # plus one ILC trial: at least 80 % less


@pytest.mark.parametrize("shape", ["minjerk", "step"])
def test_speed_and_acceleration_limits_hold_on_the_commanded_setpoint(shape):
    data = base(limits={"max_shift": 1.2, "max_speed": 1.5, "max_accel": 8.0})
    data["reference"]["shape"] = shape
    res = run_scenario(parse_scenario(data))
    c = res.target.setpoint
    dt = res.scenario.dt
    r0 = res.target.start[None, :]  # at rest at the start point before the flight
    ext = np.vstack([r0, r0, c])
    v = np.diff(ext, axis=0)[1:] / dt
    a = np.diff(ext, n=2, axis=0) / dt**2
    assert np.abs(res.target.shift).max() <= 1.2 * (1 + 1e-9)
    assert np.abs(v).max() <= 1.5 * (1 + 1e-9)
    assert np.abs(a).max() <= 8.0 * (1 + 1e-9)
    m = res.metrics()["limits"]
    assert m["method"] == "qp" and m["cost_constrained_m2"] >= m["cost_unconstrained_m2"]
    # the limits cost accuracy, and the constrained shift still helps a lot
    assert rms_error(res.target.error) > 1e-6
    # a step route cannot be followed at 1.5 m/s: there the limits leave little to gain
    bound = 0.2 if shape == "minjerk" else 1.0
    assert rms_error(res.target.error) < bound * rms_error(res.target_nolearn.error)
    assert any(a["active_samples"] > 0 for a in m["activity"])


def test_inverse_weights_trade_accuracy_for_smaller_noisy_shifts():
    peaks, ratios, chatter = [], [], []
    for w in ([1e-8, 0.0], [1e-6, 0.0], [1e-4, 0.0]):
        data = base(
            vehicles={"A": lagged(4.0, 0.37, 25.0), "B": lagged(6.0, 0.6, 20.0)},
            truth={"seed": 0, "noise_std": 0.001},
        )
        data["learning"]["inverse_weights"] = w
        data["learning"]["robust_filter"] = {"kind": "none"}  # the weights alone
        res = run_scenario(parse_scenario(data), guard="warn")  # measure even unflyable ones
        assert res.learned.filters[0].inverse.describe()["weights"] == w
        peaks.append(np.abs(res.target.shift).max())
        ratios.append(rms_error(res.target.error) / rms_error(res.target_nolearn.error))
        chatter.append(res.guard["target"].chatter_rms_m)
    assert peaks[0] > 5 * peaks[1] and peaks[1] > 4 * peaks[2]  # less and less noise passes
    assert ratios[0] < ratios[1] < ratios[2] < 0.3  # at some cost in accuracy
    assert chatter[0] > chatter[1] > chatter[2]
    # the guard judges the noisiest one unflyable, and says so in the warnings it was flown with
    first = run_scenario(
        parse_scenario({**data, "learning": {**data["learning"], "inverse_weights": [1e-8, 0.0]}}),
        guard="warn",
    )
    assert not first.guard["target"].ok
    assert any("flown although" in w for w in first.warnings)


def _hover_table():
    from pmol.sim import RotorPySimulator

    return RotorPySimulator("B", 0.01).linearised().to_table()


def _ltv_case(law: str, segment_time: float) -> dict:
    tab = _hover_table()
    return base(
        reference={
            "waypoints": [[0, 0, 1], [1.5, 0, 1], [1.5, 1.5, 1.3], [0, 0, 1]],
            "shape": "minjerk",
            "segment_time": segment_time,
            "final_hold": 0.5 if segment_time < 1.5 else 1.0,
        },
        vehicles={"A": tab, "B": tab},
        truth={"seed": 0, "noise_std": 0.001, "vehicles": {"B": {"rotorpy": "crazyflie"}}},
        iterations={"trials": 3, "law": law, "start": "zero"},
    )


@pytest.mark.rotorpy
def test_ltv_law_in_a_scenario_learns_on_a_rotorpy_target():
    """``[iterations] law = "norm-optimal-ltv"``: re-linearised about every trial's flight.

    On a 1.4 m/s, 2.2 m/s^2 min-jerk route the LTV law is below the LTI
    norm-optimal law on the same nominal (hover) model after 2 and 3 trials.
    """
    pytest.importorskip("rotorpy", reason='needs the "rotorpy" extra: pip install "pmol[rotorpy]"')
    rms = {}
    for law in ("norm-optimal", "norm-optimal-ltv"):
        res = run_scenario(parse_scenario(_ltv_case(law, 2.0)))
        rms[law] = np.array(res.metrics()["trials"]["rms_error_m"])
    ltv, lti = rms["norm-optimal-ltv"], rms["norm-optimal"]
    # measured (mm): LTV 567, 2.55, 0.53, 0.61; LTI 567, 2.55, 0.78, 0.80
    assert ltv[0] == lti[0]  # the same no-learning flight
    assert ltv[1] == pytest.approx(lti[1], rel=1e-9)  # its first update is on the nominal
    assert ltv[1] < 0.01 * ltv[0] and ltv[2] < ltv[1]
    assert ltv[2] < 0.8 * lti[2] and ltv[3] < lti[3]


@pytest.mark.rotorpy
def test_ilc_trials_are_guarded_a_runaway_shift_never_flies():
    """On a route the vehicle cannot fly (2.8 m/s, 8.7 m/s^2: its rotors saturate), the
    trials learn shifts of metres; the physics guard repairs each to the constrained
    optimum, or keeps the last safe shift: no flown shift's predicted flight breaks the
    envelope (issue 18: repair, not refusal)."""
    pytest.importorskip("rotorpy", reason='needs the "rotorpy" extra: pip install "pmol[rotorpy]"')
    from pmol.limits import check_flight

    sc = parse_scenario(_ltv_case("norm-optimal", 1.0))
    env = sc.envelope_of(sc.target)
    assert env.name == "rotorpy-crazyflie"
    res = run_scenario(sc)
    ref = sc.route.sample(sc.dt)
    model = sc.vehicles[sc.target].discrete
    for s in res.trials.shifts:
        assert check_flight(model, ref.positions, s, env, start=ref.start).ok
    assert any("ILC trial" in w and ("repaired" in w or "not applied" in w)
               for w in res.trials.warnings)  # fmt: skip
    res = run_scenario(sc, guard="warn")  # pmol run --force: flown, and said
    assert any("ILC trial" in w and "guard = warn" in w for w in res.trials.warnings)


def test_ltv_law_is_refused_for_a_linear_truth(tmp_path, capsys):
    data = base(iterations={"trials": 1, "law": "norm-optimal-ltv"})
    p = tmp_path / "s.toml"
    p.write_text(tomli_w.dumps(data))
    assert main(["run", str(p), "--out", str(tmp_path / "o"), "--no-figures"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "iterations.law" in err[0] and "RotorPy" in err[0]
    assert not (tmp_path / "o").exists()


def test_model_free_probe_flights_pass_the_trial_guard():
    """A model-free law's probe flights (alpha J h + s) are flights: the guard sees them."""
    data = base(
        iterations={"trials": 1, "law": "model-free", "start": "zero", "gains": {"alpha": 10.0}}
    )
    data["envelope"] = {"airframe": "multirotor"}
    # alpha 10 on a 0.55 m error: a probe of about 5 m, far beyond the multirotor's envelope
    with pytest.raises(ShiftRefusedError, match=r"ILC trial 0 probe: the shift is not flyable: "
                       r"its predicted flight breaks"):  # fmt: skip
        run_scenario(parse_scenario(data))
    data["iterations"]["gains"] = {"alpha": 1.0}
    data.pop("envelope")  # an abstract vehicle: no envelope, the probes fly
    res = run_scenario(parse_scenario(data))
    assert res.trials.probe_flights == 2  # 2 per update; none after the last flight
