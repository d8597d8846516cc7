"""Sweeps: overrides, distributions, cases and seeds, validation, rows against single runs."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import tomli_w

from pmol.cli import main
from pmol.errors import InputError, ModelError
from pmol.scenario import parse_scenario, run_scenario
from pmol.studies import (
    apply_overrides,
    check_value,
    metrics_row,
    parse_sweep,
    resolve,
    run_sweep,
    store_for,
)

from conftest import SEED_A, SEED_B

pytest.importorskip("pyarrow")
pytest.importorskip("pandas")

BASE = {
    "name": "small",
    "dt": 0.01,
    "reference": {
        "waypoints": [[0, 0, 0], [1, 0, 0], [1, 1, 0.5]],
        "shape": "minjerk",
        "segment_time": 1.0,
        "final_hold": 1.0,
    },
    "vehicles": {"A": copy.deepcopy(SEED_A), "B": copy.deepcopy(SEED_B)},
    "target": {"vehicle": "B"},
    "sources": [{"vehicle": "A", "scale": [2.0, 0.5, 0.5], "start": [3, 0, 0], "lead": 1}],
    "learning": {"law": "exact", "robust_filter": {"kind": "lowpass", "cutoff_hz": 5.0}},
    "limits": {"max_shift": 2.0},
}


def sweep(**tables) -> dict:
    return {"base": copy.deepcopy(BASE), "seed": 7, **tables}


# -- overrides and distributions -----------------------------------------------------------------
def test_dotted_keys_index_lists_and_create_optional_fields():
    out = apply_overrides(BASE, {"sources.0.lead": 5, "truth.noise_std": 0.002})
    assert out["sources"][0]["lead"] == 5 and out["truth"] == {"noise_std": 0.002}
    assert BASE["sources"][0]["lead"] == 1  # the base is not touched
    # a truth coefficient starts from the nominal model
    out = apply_overrides(BASE, {"truth.vehicles.B.x.den.2": 30.0})
    assert out["truth"]["vehicles"]["B"]["x"]["den"] == [*SEED_B["x"]["den"][:2], 30.0]
    assert out["truth"]["vehicles"]["B"]["y"] == SEED_B["y"]
    with pytest.raises(InputError, match="sources.3.lead"):
        apply_overrides(BASE, {"sources.3.lead": 5})
    with pytest.raises(InputError, match="den.7"):
        apply_overrides(BASE, {"vehicles.B.x.den.7": 1.0})
    with pytest.raises(InputError, match="missing"):
        apply_overrides(BASE, {"vehicles.Q.x.den.0": 1.0})


def test_wn_scale_scales_every_pole_and_keeps_the_dc_gain():
    k = 1.3
    out = apply_overrides(BASE, {"truth.vehicles.B": {"wn_scale": k}})
    e = out["truth"]["vehicles"]["B"]["x"]
    p0 = np.sort_complex(np.roots(SEED_B["x"]["den"]))
    np.testing.assert_allclose(np.sort_complex(np.roots(e["den"])), k * p0, rtol=1e-12)
    assert e["num"][-1] / e["den"][-1] == pytest.approx(1.0, rel=1e-14)


def test_extra_pole_adds_a_unit_gain_lag():
    out = apply_overrides(BASE, {"truth.vehicles.A.y": {"extra_pole": 20.0}})
    e = out["truth"]["vehicles"]["A"]["y"]
    assert len(e["den"]) == 4 and np.any(np.isclose(np.roots(e["den"]), -20.0))
    assert e["num"][-1] / e["den"][-1] == pytest.approx(1.0, rel=1e-14)
    assert out["truth"]["vehicles"]["A"]["x"] == SEED_A["x"]  # only y


def test_distributions_draw_from_the_passed_generator():
    rng = np.random.default_rng(3)
    v = [resolve({"log_uniform": [10, 40]}, rng) for _ in range(2000)]
    assert 10 <= min(v) and max(v) < 40
    assert np.median(np.log(v)) == pytest.approx(np.log(20.0), abs=0.05)
    per = resolve({"relative": 0.2}, np.random.default_rng(1), base=[1.0, 2.0, 3.0])
    assert len(per["times"]) == 3 and all(0.8 <= f <= 1.2 for f in per["times"])
    assert resolve({"integers": [1, 3]}, rng) in (1, 2, 3)
    for bad in ({"normal": [1.0]}, {"log_uniform": [0, 1]}, {"uniform": [2, 1]}, 5.0):
        with pytest.raises(InputError):
            check_value("random.k", bad, random=True)


def test_case_numbering_seeds_and_reproducibility():
    spec = parse_sweep(
        sweep(
            grid={"sources.0.lead": [1, 5, "all"], "truth.noise_std": [0.0, 0.001]},
            random={"samples": 4, "truth.vehicles.B.x.den.2": {"normal": [36.0, 3.6]}},
        )
    )
    assert spec.n_cases == 24
    c = spec.case(13)  # grid point 3 (lead 5, noise 0.001), sample 1
    assert (c.sample, c.params["sources.0.lead"], c.params["truth.noise_std"]) == (1, 5, 0.001)
    ss = np.random.SeedSequence(7, spawn_key=(13,))
    assert c.seed == int(ss.generate_state(1)[0]) == c.overrides["truth.seed"]
    assert c.params["truth.vehicles.B.x.den.2"] == np.random.default_rng(ss).normal(36.0, 3.6)
    assert parse_sweep(
        spec_data := sweep(random={"samples": 4, "truth.noise_std": {"uniform": [0, 1]}})
    ).case(2) == parse_sweep(spec_data).case(2)  # noqa: E501
    assert len({spec.case(i).seed for i in range(24)}) == 24
    paired = parse_sweep(
        sweep(
            paired=True,
            grid={"sources.0.lead": [1, 5]},
            random={"samples": 3, "truth.noise_std": {"uniform": [0, 1e-3]}},
        )  # noqa: E501
    )
    a, b = paired.case(1), paired.case(4)  # sample 1 at both grid points
    assert a.params["truth.noise_std"] == b.params["truth.noise_std"] and a.seed == b.seed


@pytest.mark.parametrize(
    ("tables", "match"),
    [
        ({"grid": {"sources.0.lead": [1, -1]}}, r"sweep case 1 \(\"sources.0.lead\" = -1\)"),
        ({"grid": {"learning.inverze": ["causal"]}}, "learning"),
        ({"grid": {"sources.2.lead": [1]}}, "sources.2.lead"),
        ({"random": {"samples": 2, "truth.vehicles.B.x.den.5": {"normal": [1, 1]}}}, "den.5"),
        ({"random": {"samples": 2, "truth.noise_std": {"normal": [1]}}}, "truth.noise_std"),
        ({"zip": {"sources.0.lead": [1, 2], "truth.noise_std": [0.0]}}, "one length"),
    ],
)
def test_a_bad_override_is_one_line_exit_2_before_anything_runs(tmp_path, capsys, tables, match):
    f = tmp_path / "bad.toml"
    f.write_text(tomli_w.dumps(sweep(**tables)))
    out = tmp_path / "out"
    assert main(["sweep", str(f), "--out", str(out), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("pmol sweep: error: ")
    import re

    assert re.search(match, err), err
    assert not out.exists()  # nothing ran, nothing was written


def test_an_unstable_perturbation_names_its_case_and_key():
    spec = parse_sweep(sweep(grid={"truth.vehicles.B.x.den.1": [7.2, -1.0]}))
    with pytest.raises(ModelError, match=r'sweep case 1 \("truth.vehicles.B.x.den.1" = -1.0\)'):
        spec.validate()


# -- rows against single runs ----------------------------------------------------------------------
def _close(row: dict, ref: dict) -> None:
    for k, v in ref.items():
        if isinstance(v, float):
            assert row[k] == pytest.approx(v, rel=1e-12, abs=1e-12), k
        elif v is None:  # a null in Parquet reads as NaN
            assert row[k] is None or np.isnan(row[k]), k
        else:
            assert row[k] == v, k


def test_rows_equal_single_runs(tmp_path):
    """Every row equals run_scenario on the case's scenario; two equal `pmol run` too."""
    spec = parse_sweep(
        sweep(
            grid={"sources.0.lead": [1, "all"]},
            random={
                "samples": 3,
                "truth.noise_std": {"uniform": [0.0, 0.002]},
                "truth.vehicles.B": {"wn_scale": {"uniform": [0.8, 1.2]}},
                "truth.vehicles.A.x": {"extra_pole": {"log_uniform": [10, 40]}},
            },
            run={"chunk": 3, "guard": "warn"},  # noisy shifts are flown, as pmol run --force
        )
    )
    outcome = run_sweep(spec, tmp_path / "out", workers=0, progress=False, log=lambda s: None)
    assert (outcome.ran, outcome.failed) == (6, 0)
    df = store_for(spec, tmp_path / "out").read()
    assert list(df["case"]) == list(range(6)) and bool(df["batched"].all())
    for case in spec.cases():
        row = df.iloc[case.index].to_dict()
        res = run_scenario(parse_scenario(apply_overrides(spec.base, case.overrides)), guard="warn")
        _close(row, metrics_row(res.metrics()))
        assert row["truth.vehicles.B:wn_scale"] == case.params["truth.vehicles.B:wn_scale"]
    for i in (1, 4):  # through the command line, from the case's scenario file
        f = tmp_path / f"case{i}.toml"
        f.write_text(tomli_w.dumps(spec.scenario_data(spec.case(i))))
        out = str(tmp_path / f"run{i}")
        assert main(["run", str(f), "--out", out, "--no-figures", "--force"]) == 0
        m = json.loads((tmp_path / f"run{i}" / "metrics.json").read_text())
        _close(df.iloc[i].to_dict(), metrics_row(m))


def test_a_refused_shift_fails_its_case_only(tmp_path):
    # 0.3 m of position noise: the learned shift is noise through an inverse, and even its
    # nearest flyable version does not beat no shift (a mere chatter is repaired, issue 18)
    spec = parse_sweep(sweep(grid={"truth.noise_std": [0.0, 0.3]},
                             set={"limits.max_shift": 200.0}))  # fmt: skip
    run_sweep(spec, tmp_path / "o", workers=0, progress=False, log=lambda s: None)
    df = store_for(spec, tmp_path / "o").read()
    assert list(df["status"]) == ["ok", "failed"]
    assert df["error"][1].startswith("ShiftRefusedError: target: the shift is not flyable")


def test_a_failing_case_is_recorded_and_the_sweep_goes_on(tmp_path):
    # a causal inverse of a non-minimum-phase target fails at run time, not when parsed
    nmp = {"num": [-0.5, 20.0], "den": [1.0, 8.0, 20.0]}
    spec = parse_sweep(
        sweep(
            grid={"vehicles.B.x": [SEED_B["x"], nmp]},
            set={"learning.inverse": "causal"},
        )
    )
    outcome = run_sweep(spec, tmp_path / "o", workers=0, progress=False, log=lambda s: None)
    df = store_for(spec, tmp_path / "o").read()
    assert outcome.failed == 1 and list(df["status"]) == ["ok", "failed"]
    assert "non-minimum phase" in df["error"][1] and np.isnan(df["rms_error_m"][1])
    md = (tmp_path / "o").joinpath("results").exists()
    assert md


def test_summary_bands_and_worst_cases(tmp_path):
    import pandas as pd

    from pmol.studies import write_summary

    rng = np.random.default_rng(0)
    n = 60
    df = pd.DataFrame(
        {
            "case": np.arange(n),
            "lead": np.repeat([1, 5, 20], n // 3),
            "noise": rng.uniform(0, 1e-3, n),
            "status": ["ok"] * (n - 2) + ["failed"] * 2,
            "error": [None] * (n - 2) + ["LearningError: boom"] * 2,
            "rms_ratio": rng.uniform(0, 1, n),
            "rms_error_m": rng.uniform(0, 1, n),
        }
    )
    s = write_summary(df, tmp_path, name="t", params=["lead", "noise"], random=["noise"])
    ok = df[df.status == "ok"]
    med = ok.groupby("lead")["rms_ratio"].median()
    assert [r["median"] for r in s.per_parameter["lead"]] == pytest.approx(list(med))
    assert sum(r["n"] for r in s.per_parameter["noise"]) == len(ok)  # ten bins of the draws
    assert s.worst[0]["rms_ratio"] == ok["rms_ratio"].max()
    assert s.failures == [("LearningError: boom", 2)]
    text = (tmp_path / "summary.md").read_text()
    assert "| 5 | 20 |" in text and "2 x `LearningError: boom`" in text
    assert (tmp_path / "parameters.png").stat().st_size > 10_000
