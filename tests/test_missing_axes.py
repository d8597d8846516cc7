"""Models with axes that were not identified: usable, and no shift where there is no model."""

from __future__ import annotations

import numpy as np
import pytest
import tomli_w

from pmol.cli import main
from pmol.errors import InputError
from pmol.models import VehicleModel, load_vehicle_models
from pmol.scenario import parse_scenario, run_scenario

from conftest import SEED_A, SEED_B

DT = 0.01


def partial(table: dict, missing: list[str], reasons: bool = False) -> dict:
    out = {k: v for k, v in table.items() if k not in missing}
    note = {a: "no excitation" for a in missing} if reasons else list(missing)
    out["identification"] = {"not_identified": note}
    return out


@pytest.mark.parametrize("reasons", [False, True])
def test_a_model_file_with_missing_axes_loads_and_says_which(tmp_path, reasons):
    path = tmp_path / "m.toml"
    path.write_text(tomli_w.dumps({"vehicles": {"A": partial(SEED_A, ["x"], reasons)}}))
    m = load_vehicle_models([path], DT)["A"]
    assert m.missing_axes == ("x",)
    assert m.learned_axes.tolist() == [False, True, True]
    # the present axes are exactly the given model
    full = VehicleModel.from_table("A", SEED_A, DT)
    u = np.random.default_rng(0).standard_normal((200, 3))
    np.testing.assert_allclose(m.discrete.run(u)[:, 1:], full.discrete.run(u)[:, 1:], atol=1e-12)
    # the placeholder is decoupled: the x setpoint moves nothing else
    ux = np.zeros((200, 3))
    ux[:, 0] = 1.0
    np.testing.assert_allclose(m.discrete.run(ux)[:, 1:], 0.0, atol=1e-15)
    assert m.to_table()["identification"]["not_identified"] == ["x"]


def test_a_silently_missing_axis_is_still_an_error():
    table = {k: v for k, v in SEED_A.items() if k != "y"}
    with pytest.raises(InputError, match=r"vehicles\.A\.y.*not_identified"):
        VehicleModel.from_table("A", table, DT)


def test_an_entry_for_an_axis_listed_as_missing_is_an_error():
    table = dict(SEED_A, identification={"not_identified": ["x"]})
    with pytest.raises(InputError, match=r"vehicles\.A\.x"):
        VehicleModel.from_table("A", table, DT)
    with pytest.raises(InputError, match="at least one identified axis"):
        VehicleModel.from_table("A", partial(SEED_A, ["x", "y", "z"]), DT)


def _scenario(target_missing=(), source_missing=()):
    return {
        "name": "partial",
        "dt": DT,
        "reference": {
            "waypoints": [[0, 0, 0], [1, 0.5, 0.2], [0, 1, 0.4]],
            "shape": "minjerk",
            "segment_time": 1.5,
            "final_hold": 1.0,
        },
        "vehicles": {
            "A": partial(SEED_A, list(source_missing)) if source_missing else SEED_A,
            "B": partial(SEED_B, list(target_missing)) if target_missing else SEED_B,
        },
        "target": {"vehicle": "B"},
        "sources": [{"vehicle": "A", "scale": [2.0, 0.5, 0.5], "start": [3, 0, 0], "lead": 1}],
        "learning": {"law": "exact"},
        "truth": {"seed": 0, "vehicles": {"A": SEED_A, "B": SEED_B}},
    }


@pytest.mark.parametrize("who", ["target", "source"])
def test_run_gives_no_shift_on_an_axis_without_a_model_and_learns_the_others(who):
    kw = {"target_missing": ("y",)} if who == "target" else {"source_missing": ("y",)}
    res = run_scenario(parse_scenario(_scenario(**kw)))
    full = run_scenario(parse_scenario(_scenario()))
    assert np.all(res.target.shift[:, 1] == 0.0)
    # the decoupled axes are learned exactly as with the full models
    np.testing.assert_allclose(res.target.shift[:, [0, 2]], full.target.shift[:, [0, 2]], atol=1e-9)
    assert any("no shift on axis y" in w for w in res.warnings)
    err = res.target.error
    assert np.sqrt(np.mean(err[1:, [0, 2]] ** 2)) < 1e-9  # exact on the learned axes
    assert res.guard["target"].axes == ("x", "z")


def test_learn_with_a_partial_model_file(tmp_path, capsys):
    sc = tmp_path / "sc.toml"
    data = _scenario()
    data["sources"][0]["lead"] = "all"
    sc.write_text(tomli_w.dumps(data))
    run = tmp_path / "run"
    assert main(["run", str(sc), "--out", str(run), "--records", "--no-figures"]) == 0
    models = tmp_path / "models.toml"
    models.write_text(tomli_w.dumps({"vehicles": {"A": partial(SEED_A, ["z"]), "B": SEED_B}}))
    out = tmp_path / "shift.csv"
    argv = [
        "learn",
        "--from",
        str(run / "records" / "source0.csv"),
        "--models",
        str(models),
        "--target",
        "B",
        "--route",
        str(sc),
        "--out",
        str(out),
        "--weights",
        "1",
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "no shift on axis z" in printed
    shift = np.loadtxt(out, delimiter=",", skiprows=1)[:, 7:10]
    assert np.all(shift[:, 2] == 0.0) and np.abs(shift[:, :2]).max() > 0.01
