"""Scenario files and the command line: end-to-end runs and every bad-input case."""

from __future__ import annotations

import copy
import csv
import json
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from pmol.cli import main
from pmol.scenario.builtin import builtin_names, builtin_text, load_builtin
from pmol.scenario.runner import run_scenario
from pmol.scenario.schema import parse_scenario
from pmol.validate import tomllib

SECOND = {"num": [16.0], "den": [1.0, 2.96, 16.0]}
FAST = {"num": [36.0], "den": [1.0, 7.2, 36.0]}


def example() -> dict:
    """The issue's example scenario, shortened."""
    return {
        "name": "example",
        "dt": 0.01,
        "reference": {
            "waypoints": [[0, 0, 0], [1, 0, 0], [1, 1, 0]],
            "shape": "minjerk",
            "segment_time": 1.0,
            "final_hold": 0.5,
        },
        "vehicles": {
            "A": {"x": SECOND, "y": SECOND, "z": SECOND},
            "B": {"x": FAST, "y": FAST, "z": FAST},
        },
        "target": {"vehicle": "B"},
        "sources": [
            {
                "vehicle": "A",
                "scale": [2.0, 0.5, 0.5],
                "start": [4.0, 0.0, 0.0],
                "lead": 1,
                "weight": 1.0,
            }
        ],
        "learning": {"law": "exact", "robust_filter": {"kind": "auto"}},
        "limits": {"max_shift": 5.0},
        "truth": {"noise_std": 0.0, "seed": 0},
    }


def _write(tmp_path: Path, data: dict, name="sc.toml") -> Path:
    p = tmp_path / name
    p.write_text(tomli_w.dumps(data))
    return p


def test_run_writes_files_with_the_documented_content(tmp_path, capsys):
    sc_path = _write(tmp_path, example())
    out = tmp_path / "out"
    assert main(["run", str(sc_path), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "target, exact law" in printed and "convergence quantity" in printed
    m = json.loads((out / "metrics.json").read_text())
    for key in ("dt", "samples"):
        assert key in m
    t = m["target"]
    assert t["rms_error_m"] < 1e-9 < t["rms_error_without_learning_m"]
    assert t["max_error_m"] < 1e-9
    assert m["convergence"]["holds"] is True and m["convergence"]["value"] < 1e-6
    assert m["sources"][0]["rms_error_m"] > 0.05
    with open(out / "series.csv") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert header[0] == "t" and len(rows) - 1 == m["samples"] == 251
    for grp in (
        "target_ref",
        "target_pos",
        "target_pos_nolearn",
        "target_shift",
        "source0_ref",
        "source0_pos",
        "source0_shift",
    ):
        for ax in "xyz":
            assert f"{grp}_{ax}" in header
    data = np.array(rows[1:], dtype=float)
    col = {h: data[:, i] for i, h in enumerate(header)}
    # absolute coordinates: the source flies start + Lambda (r - w0)
    np.testing.assert_allclose(col["source0_ref_x"], 4.0 + 2.0 * col["target_ref_x"])
    # the metrics agree with the series (RMS of the 3-D norm over all samples)
    e = np.stack([col[f"target_ref_{a}"] - col[f"target_pos_nolearn_{a}"] for a in "xyz"], 1)
    assert np.isclose(np.sqrt(np.mean((e**2).sum(1))), t["rms_error_without_learning_m"])
    for fig in ("routes", "timeseries", "bode", "convergence"):
        assert (out / f"{fig}.png").stat().st_size > 10_000


def test_builtin_scenarios_parse_and_demo_matches_the_seed_setup():
    assert "seed_unified" in builtin_names()
    sc = load_builtin("seed_unified")
    assert sc.target == "B" and sc.sources[0].vehicle == "A"
    np.testing.assert_array_equal(sc.sources[0].scale, [2.0, 0.5, 0.5])
    # the training vehicle overshoots a 1 m step by 28.6 % (the seed's figure data: 1.286 m)
    assert abs(sc.vehicles["A"].step_peak() - 1.286) < 0.002
    for name in builtin_names():
        parse_scenario(tomllib.loads(builtin_text(name)))


def test_noise_and_truth_mismatch_are_honoured():
    data = example()
    data["truth"] = {
        "noise_std": 0.002,
        "seed": 3,
        "vehicles": {"A": {"x": FAST, "y": SECOND, "z": SECOND}},
    }
    r1 = run_scenario(parse_scenario(data))
    r2 = run_scenario(parse_scenario(data))
    np.testing.assert_array_equal(r1.target.shift, r2.target.shift)  # seeded, repeatable
    assert 1e-4 < r1.target.rms_error < r1.target_nolearn.rms_error
    data["truth"]["seed"] = 4
    r3 = run_scenario(parse_scenario(data))
    assert not np.array_equal(r1.target.shift, r3.target.shift)


def _mutate(path: str, value):
    data = example()
    node = data
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    last = keys[-1]
    if value is KeyError:
        del node[last]
    elif isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return data


BAD = [
    ("missing-dt", _mutate("dt", KeyError), r"dt: expected a value \(missing\)"),
    ("missing-waypoints", _mutate("reference.waypoints", KeyError), r"reference\.waypoints"),
    ("wrong-type-dt", _mutate("dt", "fast"), r"dt: expected a number, found 'fast'"),
    ("wrong-type-scale", _mutate("sources.0.scale", "big"), r"sources\[0\]\.scale"),
    ("weights", _mutate("sources.0.weight", 0.7), r"sum to 1.*found 0\.7"),
    ("zero-scale", _mutate("sources.0.scale", [2.0, 0.0, 1.0]), r"sources\[0\]\.scale.*non-zero"),
    ("unknown-vehicle", _mutate("target.vehicle", "Q"), r"target\.vehicle.*found 'Q'"),
    ("unknown-source-vehicle", _mutate("sources.0.vehicle", "Z"), r"sources\[0\]\.vehicle"),
    (
        "unstable",
        _mutate("vehicles.A.x", {"num": [1.0], "den": [1.0, -1.0, 4.0]}),
        r"vehicles\.A\.x: unstable",
    ),
    (
        "improper",
        _mutate("vehicles.A.y", {"num": [1.0, 2.0, 3.0], "den": [1.0, 2.0]}),
        r"vehicles\.A\.y: improper",
    ),
    ("missing-axis", _mutate("vehicles.B.z", KeyError), r"vehicles\.B\.z"),
    ("bad-shape", _mutate("reference.shape", "spline"), r"reference\.shape.*'spline'"),
    ("bad-lead", _mutate("sources.0.lead", -2), r"sources\[0\]\.lead"),
    ("bad-law", _mutate("learning.law", "magic"), r"learning\.law"),
    (
        "bad-cutoff",
        _mutate("learning.robust_filter", {"kind": "lowpass", "cutoff_hz": 80.0}),
        r"cutoff_hz.*Nyquist",
    ),
    ("typo-key", _mutate("limits", {"max_shfit": 1.0}), r"limits.*max_shfit"),
    ("negative-noise", _mutate("truth.noise_std", -1.0), r"truth\.noise_std"),
    ("relay-order", _mutate("sources.0.learns_from", [0]), r"sources\[0\]\.learns_from"),
    ("bad-coupling", _mutate("vehicles.A.coupling", {"zz": SECOND}), r"coupling\.zz"),
]


@pytest.mark.parametrize("name,data,pattern", BAD, ids=[b[0] for b in BAD])
def test_bad_input_exits_2_with_one_line_and_no_output(tmp_path, capsys, name, data, pattern):
    sc_path = _write(tmp_path, data)
    out = tmp_path / "out"
    assert main(["run", str(sc_path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("pmol run: error: ")
    import re

    assert re.search(pattern, err), err
    assert not out.exists()
    assert not list(tmp_path.glob(".out*"))  # no staging directory left behind


def test_file_not_found_and_bad_toml(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "file not found" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("dt = = 1\n")
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.toml: expected a valid TOML file" in err and err.count("\n") == 1


def test_a_failed_run_leaves_an_existing_output_untouched(tmp_path, monkeypatch):
    sc_path = _write(tmp_path, example())
    out = tmp_path / "out"
    assert main(["run", str(sc_path), "--out", str(out), "--no-figures"]) == 0
    before = (out / "metrics.json").read_bytes()
    import pmol.reports.output as output

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(output, "write_series_csv", boom)
    with pytest.raises(RuntimeError):
        main(["run", str(sc_path), "--out", str(out), "--no-figures"])
    assert (out / "metrics.json").read_bytes() == before
    assert not list(tmp_path.glob(".out*"))


def test_auto_weights_beat_equal_weights_on_a_noisy_and_a_clean_source():
    base = example()
    base["sources"] = [
        {"vehicle": "A", "scale": [2.0, 0.5, 0.5], "start": [4.0, 0.0, 0.0], "lead": 1},
        {"vehicle": "A", "scale": [1.0, 1.0, 1.0], "start": [0.0, 3.0, 0.0], "lead": 2},
    ]
    base["truth"] = {"seed": 1, "source_noise_std": [0.005, 0.0002]}
    results = {}
    for mode in ("equal", "auto"):
        data = copy.deepcopy(base)
        for s in data["sources"]:
            s["weight"] = 0.5 if mode == "equal" else "auto"
        results[mode] = run_scenario(parse_scenario(data))
    auto, equal = results["auto"], results["equal"]
    assert auto.target.rms_error < 0.5 * equal.target.rms_error
    w = auto.fusion.weights
    assert w[1] > 0.95 and np.isclose(sum(w), 1.0)
    # the noise estimates recover the simulated noise levels (251 samples per axis: the MAD
    # estimator's standard error is about 8 %, a route's own jerk adds a little)
    est = np.array(auto.fusion.noise_std_m)
    np.testing.assert_allclose(est.mean(axis=1), [0.005, 0.0002], rtol=0.2)
    m = auto.metrics()
    assert m["sources"][1]["weight_auto"] and m["fusion"]["weights"] == list(w)


def test_learning_from_stored_flights_reproduces_the_live_result(tmp_path, capsys):
    data = example()
    data["sources"] = [
        {
            "vehicle": "A",
            "scale": [2.0, 0.5, 0.5],
            "start": [4.0, 0.0, 0.0],
            "lead": "all",
            "weight": 0.5,
        },
        {
            "vehicle": "B",
            "scale": [0.5, 1.0, 2.0],
            "start": [0.0, 2.0, 0.0],
            "lead": "all",
            "weight": 0.5,
        },
    ]
    data["truth"] = {"seed": 2, "noise_std": 0.001}
    sc_path = _write(tmp_path, data)
    out = tmp_path / "run"
    assert main(["run", str(sc_path), "--out", str(out), "--records", "--no-figures"]) == 0
    live = np.loadtxt(out / "series.csv", delimiter=",", skiprows=1)
    header = (out / "series.csv").read_text().splitlines()[0].split(",")
    live_shift = live[:, [header.index(f"target_shift_{a}") for a in "xyz"]]
    shift_csv = tmp_path / "shift.csv"
    argv = [
        "learn",
        "--from",
        str(out / "records" / "source0.csv"),
        str(out / "records" / "source1.csv"),
        "--models",
        str(sc_path),
        "--target",
        "B",
        "--route",
        str(sc_path),
        "--out",
        str(shift_csv),
        "--weights",
        "0.5,0.5",
        "--max-shift",
        "5",
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "scale [2.0, 0.5, 0.5]" in printed and "scale [0.5, 1.0, 2.0]" in printed
    got = np.loadtxt(shift_csv, delimiter=",", skiprows=1)
    cols = (shift_csv.read_text().splitlines()[0]).split(",")
    assert cols == [
        "t",
        "ref_x",
        "ref_y",
        "ref_z",
        "setpoint_x",
        "setpoint_y",
        "setpoint_z",
        "shift_x",
        "shift_y",
        "shift_z",
    ]
    # the scales are read off the records and the shift is the one the live run flew
    np.testing.assert_allclose(got[:, 7:10], live_shift, atol=1e-9)
    np.testing.assert_allclose(got[:, 4:7], got[:, 1:4] + got[:, 7:10], atol=1e-12)
    # a record whose route is not a scaled copy of the target's is refused, nothing written
    bad = tmp_path / "bad.toml"
    other = example()
    other["reference"]["waypoints"] = [[0, 0, 0], [1, 1, 0], [1, 1, 0]]
    bad.write_text(tomli_w.dumps(other))
    argv[argv.index("--route") + 1] = str(bad)
    argv[argv.index("--out") + 1] = str(tmp_path / "never.csv")
    assert main(argv) == 2
    assert "scaled copy of the target's route" in capsys.readouterr().err
    assert not (tmp_path / "never.csv").exists()
