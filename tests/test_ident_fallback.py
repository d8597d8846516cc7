"""Identification always answers: named fallbacks, the model before the figure (issue 16, 5).

Truth is independent of pmol: python-control simulates the known loops (as in
``test_ident_known.py``), 2 mm white measurement noise unless said otherwise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from pmol.cli import main
from pmol.errors import InputError
from pmol.identification import (
    delay_entry,
    design_excitation,
    empirical_response,
    identify,
    measured_delay,
)
from pmol.models import VehicleModel, load_vehicle_models
from test_ident_known import DT, LOOP, simulate

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib


@pytest.fixture(scope="module")
def y_held():
    """x and z excited, the y setpoint held: y cannot be identified."""
    rng = np.random.default_rng(6)
    ex = design_excitation(DT, 30.0, band_hz=(0.1, 3.0), amplitude=0.5, axes="xz")
    truth = {(0, 0): LOOP, (1, 1): LOOP, (2, 2): LOOP}
    y = simulate(truth, ex.route, rng)
    return ex.route, y, identify(ex.route, y, DT, coupling=False)


def test_a_held_axis_gets_the_best_axis_model_flagged(y_held):
    u, y, model = y_held
    assert set(model.axes) == {"x", "z"} and model.not_identified["y"].startswith("no excitation")
    f = model.assumed["y"]
    best = max(model.axes.values(), key=lambda m: m.fit)
    assert f.source == f"model of {best.axis}" and math.isnan(f.fit)  # no data to judge it
    np.testing.assert_array_equal(f.num, best.num)
    assert "ASSUMED instead: model of" in model.summary()
    text = model.to_toml("v")
    table = tomllib.loads(text)["vehicles"]["v"]
    assert table["y"]["den"] == list(best.den)
    meta = table["identification"]
    assert meta["assumed"] == {"y": f.source} and meta["not_identified"] == []
    assert meta["y"]["status"] == "assumed" and meta["y"]["reason"].startswith("no excitation")
    # the loader takes it and says what was assumed; every axis has a loop
    vm = VehicleModel.from_table("v", table, DT)
    assert vm.assumed == {"y": f.source} and vm.missing_axes == ()
    assert vm.to_table()["identification"]["assumed"] == {"y": f.source}


def test_no_fallback_keeps_the_axis_out(y_held):
    u, y, _ = y_held
    model = identify(u, y, DT, coupling=False, fallback=False)
    assert model.assumed == {}
    table = tomllib.loads(model.to_toml("v"))["vehicles"]["v"]
    assert "y" not in table and table["identification"]["not_identified"] == ["y"]


def test_an_axis_below_the_threshold_gets_the_fallback_that_fits_its_data():
    """z is the same loop drowned in 0.3 m of noise: its fit is below 50 %; the model of
    x (the same loop) explains its data better than the delay model."""
    rng = np.random.default_rng(1)
    ex = design_excitation(DT, 40.0, band_hz=(0.1, 2.0), amplitude=0.5, rng=rng)
    truth = {(0, 0): LOOP, (1, 1): LOOP, (2, 2): LOOP}
    y = simulate(truth, ex.route, rng)
    y[:, 2] += 0.3 * rng.standard_normal(y.shape[0])
    model = identify(ex.route, y, DT, coupling=False, axes="xz", order=3)
    assert "z" not in model.axes and model.not_identified["z"].startswith("fit below")
    f = model.assumed["z"]
    assert set(f.scores) == {"model of x", "delay model"}
    assert f.source == max(f.scores, key=f.scores.get) == "model of x"
    assert f.fit == pytest.approx(f.scores["model of x"], abs=1e-3)
    assert 0.05 < f.delay_s < 0.6  # the loop's lag (poles -3.6 +- 4.8j, -12 rad/s)
    meta = tomllib.loads(model.to_toml("v"))["vehicles"]["v"]["identification"]["z"]
    assert meta["assumed"] == "model of x" and set(meta["candidates_fit_percent"]) == set(f.scores)


def test_measured_delay_of_a_delayed_route():
    rng = np.random.default_rng(0)
    ex = design_excitation(DT, 30.0, band_hz=(0.05, 1.0), amplitude=0.5, rng=rng)
    u = ex.route
    k = 37
    y = np.vstack([np.repeat(u[:1], k, axis=0), u[:-k]]) + 0.002 * rng.standard_normal(u.shape)
    for i in range(3):
        assert measured_delay(i, [(0, u.shape[0])], u, y, DT) == pytest.approx(k * DT, abs=0.005)
    assert math.isnan(measured_delay(0, [], u, y, DT))


def test_delay_model_has_unit_gain_and_the_delay_at_low_frequency():
    num, den = delay_entry(0.5, DT)
    assert num[-1] / den[-1] == pytest.approx(1.0)
    w = 2 * np.pi * 0.01
    phase = np.angle(np.polyval(num, 1j * w) / np.polyval(den, 1j * w))
    assert -phase / w == pytest.approx(0.5, rel=1e-3)
    assert np.all(np.roots(den).real < 0)
    assert delay_entry(0.0, DT)[1][1] == pytest.approx(2 * 2 / (2 * DT))  # at least 2 samples


def test_the_measured_response_of_inputs_that_move_together_is_finite():
    """The oval flight: x and y setpoints in a fixed ratio made S_uu singular and the
    figure's np.linalg.solve raised 'Singular matrix'."""
    t = np.arange(4000) * DT
    u = np.column_stack([np.cos(0.5 * t), 2 * np.cos(0.5 * t), np.ones_like(t)])
    f, H, coh = empirical_response(u, u, DT)
    assert H is not None and np.all(np.isfinite(H)) and np.all(np.isfinite(coh))


def test_loader_checks_the_assumed_flag():
    table = {"x": {"num": [4.0], "den": [1.0, 4.0]}, "y": {"num": [4.0], "den": [1.0, 4.0]}}
    table["z"] = table["x"]
    ok = dict(table, identification={"assumed": {"z": "model of x"}})
    assert VehicleModel.from_table("v", ok, DT).assumed == {"z": "model of x"}
    with pytest.raises(InputError, match=r"identification\.assumed"):
        VehicleModel.from_table("v", dict(table, identification={"assumed": ["z"]}), DT)
    gone = {k: v for k, v in ok.items() if k != "z"}
    gone["identification"] = {"assumed": {"z": "model of x"}, "not_identified": ["z"]}
    with pytest.raises(InputError, match=r"vehicles\.v\.z"):
        VehicleModel.from_table("v", gone, DT)


def test_cli_writes_the_model_when_the_figure_fails(y_held, tmp_path, monkeypatch, capsys):
    from pmol.identification import IdentifiedModel
    from pmol.io import Flight, write_record

    u, y, _ = y_held
    rec = write_record(Flight.from_arrays(route=u, pos=y, dt=DT, vehicle="v"), tmp_path / "r.csv")

    def broken(self, path=None):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(IdentifiedModel, "plot", broken)
    out = tmp_path / "m.toml"
    rc = main(["identify", str(rec), "--out", str(out), "--no-coupling"])
    assert rc == 0
    cap = capsys.readouterr()
    assert "warning: the figure" in cap.err and "could not be written (LinAlgError" in cap.err
    assert "assumed y (model of" in cap.out
    models = load_vehicle_models([out], DT)
    assert models["v"].assumed["y"].startswith("model of")
    assert not (tmp_path / "m.png").exists()


def test_no_axis_identified_still_answers_with_delay_models_that_explain_the_data():
    """Every axis refused (``min_fit`` 99.9 %), but the data show a delay: the answer is a
    delay model per axis, flagged; a record whose positions do not follow the setpoint
    stays an error (test_identification.py)."""
    rng = np.random.default_rng(5)
    ex = design_excitation(DT, 30.0, band_hz=(0.05, 1.0), amplitude=0.5, rng=rng)
    u = ex.route
    k = 30
    y = np.vstack([np.repeat(u[:1], k, axis=0), u[:-k]]) + 0.002 * rng.standard_normal(u.shape)
    model = identify(u, y, DT, coupling=False, min_fit=99.9, order=1)
    assert model.axes == {} and set(model.assumed) == {"x", "y", "z"}
    for f in model.assumed.values():
        assert f.source == "delay model" and f.delay_s == pytest.approx(k * DT, abs=0.01)
        assert f.fit > 50.0
    table = tomllib.loads(model.to_toml("v"))["vehicles"]["v"]
    assert VehicleModel.from_table("v", table, DT).assumed == dict.fromkeys("xyz", "delay model")


def test_learning_says_what_was_assumed():
    from pmol.transfer import learned_axes

    entry = {"num": [4.0], "den": [1.0, 4.0]}
    table = {
        "x": entry,
        "y": entry,
        "z": entry,
        "identification": {"assumed": {"z": "delay model"}},
    }
    target = VehicleModel.from_table("T", table, DT)
    mask, notes = learned_axes(target, [])
    assert mask.tolist() == [True, True, True]
    assert any("axis z was not identified" in n and "delay model" in n for n in notes)
