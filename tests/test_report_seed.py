"""The seed's figure data: extraction, packaging, distances and the comparison table."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest

from pmol.studies.seed import (
    load_seed_figures,
    parse_seed_figures,
    path_distance,
    seed_numbers,
    verdict,
)

from conftest import shared_data_dir


def test_packaged_data_is_what_the_seed_source_holds():
    data = shared_data_dir()
    src = None if data is None else data.parent / "seed" / "DSCC2019LearningFinal.txt"
    if src is None or not src.exists():
        pytest.skip("shared/seed not found")
    assert parse_seed_figures(src.read_text()) == load_seed_figures()
    readme = resources.files("pmol.studies").joinpath("data/README.md").read_text()
    assert "DSCC2019LearningFinal.txt" in readme and "Fig. 5" in readme


def test_seed_figure_data_content():
    figs = load_seed_figures()
    assert {k: v["figure"] for k, v in figs.items()} == {"Reference2": 2, "DifferentModel": 5}
    f5 = {s["legend"]: np.asarray(s["points"]) for s in figs["DifferentModel"]["series"]}
    assert [len(f5[k]) for k in ("Training UAV", "Target UAV")] == [140, 41]
    # the references are the boxes of the studies, exactly
    box = f5["Reference for Training UAV"]
    np.testing.assert_array_equal(f5["Reference for Target UAV"], box + [2.5, 0, 0])
    sn = seed_numbers(figs)
    assert sn["training_peak_per_m"] == pytest.approx(1.28608413102975)
    assert sn["target_overshoot_m"] == pytest.approx(0.01550860492625)
    json.dumps(figs)  # plain data


def test_path_distance_against_geometry():
    path = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0]])
    pts = np.array([[0.5, 0.1, 0], [1.2, 0.5, 0], [1, 1, 0.3]])
    rms, mx = path_distance(pts, path)
    d = np.array([0.1, 0.2, 0.3])  # to the first leg, the second leg, the end point
    assert rms == pytest.approx(np.sqrt(np.mean(d**2))) and mx == pytest.approx(0.3)
    # distances do not depend on how finely the path is sampled
    fine = np.vstack([np.linspace(path[0], path[1], 101), np.linspace(path[1], path[2], 101)])
    assert path_distance(pts, fine) == pytest.approx((rms, mx))
    assert verdict(0.001) == "matches" and verdict(0.03) == "close"
    assert verdict(0.2) == "does not match"
