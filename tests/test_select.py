"""Source selection: predictions against Monte Carlo flights, the robust bound, ranking, CLI."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import tomli_w

from pmol.cli import main
from pmol.scenario import parse_scenario, run_scenario
from pmol.signals import rms_error
from pmol.studies import apply_overrides, predict_scenario, run_fleet, select_sources
from pmol.validate import read_toml
from test_sweep import BASE

from conftest import SEED_A, SEED_B, second_order


def _base(**over):
    return apply_overrides(BASE, {"sources.0.lead": "all", **over})


@pytest.mark.parametrize("lead", ["all", 3])
def test_noise_prediction_matches_monte_carlo(lead):
    """E|e - e_nominal|^2 over 40 noisy flights equals the predicted noise part (10 %).

    With a lead of 3 samples the 45-sample robust filter holds what is not yet
    flown and the inverse amplifies the noise: the prediction must see that too.
    """
    sigma = 0.002
    over = {"sources.0.lead": lead, "limits.max_shift": 1000.0}  # no saturation: linear
    data = _base(**over, **{"truth.source_noise_std": [sigma], "truth.noise_std": 0.0})
    pred = predict_scenario(parse_scenario(data))
    nominal = run_scenario(parse_scenario(_base(**over)), guard="warn")
    assert pred.nominal_error_m == pytest.approx(rms_error(nominal.target.error), rel=1e-12)
    cases = [parse_scenario(apply_overrides(data, {"truth.seed": s})) for s in range(40)]
    runs = run_fleet(cases, guard="warn")
    ms = np.mean([rms_error(r.target.pos - nominal.target.pos) ** 2 for r in runs])
    assert np.sqrt(ms) == pytest.approx(pred.noise_error_m, rel=0.1)
    assert pred.noise_error_m > 0.1 * sigma  # not a vacuous number


def _perturbed(table, delta, bound, above_hz):
    """``(1 + delta W) P`` with ``W = bound s / (s + wc)``, ``wc = 2 pi above_hz / 3``: exact."""
    wc = 2 * np.pi * above_hz / 3.0
    out = {}
    for ax, e in table.items():
        num = np.convolve(e["num"], [1 + delta * bound, wc]).tolist()
        den = np.convolve(e["den"], [1.0, wc]).tolist()
        out[ax] = {"num": num, "den": den}
    return out


def test_the_uncertainty_bound_covers_the_extreme_model_errors():
    unc = {"kind": "multiplicative", "bound": 0.3, "above_hz": 2.0}
    data = _base(**{"learning.uncertainty": unc})
    pred = predict_scenario(parse_scenario(data))
    assert pred.uncertainty_error_m is not None and pred.convergence_holds
    extra = []
    for da in (-1.0, 1.0):
        for db in (-1.0, 0.0, 1.0):
            truth = {
                "truth.vehicles.A": _perturbed(SEED_A, da, 0.3, 2.0),
                "truth.vehicles.B": _perturbed(SEED_B, db, 0.3, 2.0),
            }
            flown = run_scenario(parse_scenario(apply_overrides(data, truth)))
            extra.append(rms_error(flown.target.error) - pred.nominal_error_m)
    assert max(extra) <= pred.uncertainty_error_m
    assert max(extra) >= 0.05 * pred.uncertainty_error_m  # and it is not vacuous


def _fleet_data():
    data = copy.deepcopy(BASE)
    data["vehicles"].update(
        {
            "C": second_order(5.0, 0.7),
            "D": second_order(2.5, 0.9),
            "E": second_order(9.0, 0.25),
            # DC gain 2, no integral action: T_k = 1 - P_k has a zero in the right half plane
            "U": {a: {"num": [2.0], "den": [1.0, 2.0, 1.0]} for a in "xyz"},
        }
    )
    data["truth"] = {"noise_std": 0.001}
    data["learning"]["uncertainty"] = {"kind": "multiplicative", "bound": 0.2, "above_hz": 2.0}
    return data


def test_select_ranks_candidates_and_proposes_weights():
    sel = select_sources(_fleet_data(), top=2)
    ranked = [c for c in sel.candidates if c.prediction is not None]
    preds = [c.prediction.predicted_error_m for c in ranked]
    holds = [c.prediction.convergence_holds for c in ranked]
    assert holds == sorted(holds, reverse=True)  # certified candidates first
    ok = [p for p, h in zip(preds, holds, strict=True) if h]
    assert ok == sorted(ok)
    unusable = [c for c in sel.candidates if c.prediction is None]
    assert [c.vehicle for c in unusable] == ["U"] and "unstable" in unusable[0].error
    w = sel.weights()
    assert len(w) == 2 and sum(w.values()) == pytest.approx(1.0, abs=1e-15)
    best, second = ranked[0], ranked[1]
    assert w[best.vehicle] / w[second.vehicle] == pytest.approx(
        (second.prediction.predicted_error_m / best.prediction.predicted_error_m) ** 2
    )
    # the proposed scenario is a valid scenario with those sources and weights
    sc = parse_scenario(sel.scenario)
    assert {s.vehicle: s.weight for s in sc.sources} == pytest.approx(w)
    assert sel.fused.predicted_error_m <= max(preds[:2])


def test_select_command(tmp_path, capsys):
    data = _fleet_data()
    cand = {"vehicles": {"K": data["vehicles"].pop("C"), "L": data["vehicles"].pop("E")}}
    data["vehicles"].pop("D"), data["vehicles"].pop("U")
    (tmp_path / "s.toml").write_text(tomli_w.dumps(data))
    (tmp_path / "c.toml").write_text(tomli_w.dumps(cand))
    rc = main(
        [
            "select",
            "--scenario",
            str(tmp_path / "s.toml"),
            "--candidates",
            str(tmp_path / "c.toml"),
            "--out",
            str(tmp_path / "o"),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "predicted (m)" in text and " K " in text and " L " in text
    blob = json.loads((tmp_path / "o" / "selection.json").read_text())
    assert {c["vehicle"] for c in blob["candidates"]} == {"K", "L"}
    sc = parse_scenario(read_toml(tmp_path / "o" / "selected.toml"))
    flown = run_scenario(sc, guard="warn")  # 1 mm of noise, lead 1: the guard would refuse
    assert np.isfinite(rms_error(flown.target.error))
    rc = main(
        ["select", "--scenario", str(tmp_path / "s.toml"), "--candidates", str(tmp_path / "s.toml")]
    )
    assert rc == 2  # A and B are already in the scenario
