"""Batched fleets equal one run at a time: the fleet recursion and whole scenario runs."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from pmol.lti import DiscreteSS
from pmol.scenario import parse_scenario, run_scenario
from pmol.studies import apply_overrides, batchable, fleet_run, run_fleet
from pmol.transfer import ShiftRefusedError
from test_sweep import BASE

from conftest import COUPLED, COUPLED_B, SEED_A, SEED_B


def _random_ss(rng, n, p=3, q=3):
    A = rng.normal(size=(n, n))
    if n:
        A *= 0.95 / np.abs(np.linalg.eigvals(A)).max()
    return DiscreteSS(
        A, rng.normal(size=(n, q)), rng.normal(size=(p, n)), rng.normal(size=(p, q)), 0.01
    )


@pytest.mark.parametrize("N", [1, 63, 64, 200, 517])
def test_fleet_run_equals_run_per_case(N):
    rng = np.random.default_rng(N)
    systems = [_random_ss(rng, n) for n in (2, 5, 0, 3)]
    u = rng.normal(size=(4, N, 3))
    y = fleet_run(systems, u)
    for k, s in enumerate(systems):
        np.testing.assert_allclose(y[k], s.run(u[k]), rtol=0, atol=1e-12)
    shared = fleet_run(systems[1], u)
    for k in range(4):
        np.testing.assert_allclose(shared[k], systems[1].run(u[k]), rtol=0, atol=1e-12)


def _worst(a, b, path=""):
    """Largest absolute difference between two metrics trees (which must match in shape)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        return max([_worst(a[k], b[k], f"{path}.{k}") for k in a] or [0.0])
    if isinstance(a, list):
        assert len(a) == len(b), path
        return max(
            [_worst(x, y, f"{path}[{i}]") for i, (x, y) in enumerate(zip(a, b, strict=True))]
            or [0.0]
        )
    if isinstance(a, float) and not isinstance(b, bool):
        if np.isnan(a) and np.isnan(b):
            return 0.0
        return abs(a - b)
    assert a == b, (path, a, b)
    return 0.0


def _cases(base, overrides_list):
    return [parse_scenario(apply_overrides(base, o)) for o in overrides_list]


def _check(cases):
    assert all(batchable(c) for c in cases)
    fleet = run_fleet(cases, guard="warn")  # fly what the guard would refuse, to compare it
    for c, got in zip(cases, fleet, strict=True):
        ref = run_scenario(c, guard="warn")
        assert _worst(got.metrics(), ref.metrics()) <= 1e-12
        for a, b in ((got.target, ref.target), (got.target_nolearn, ref.target_nolearn)):
            np.testing.assert_allclose(a.pos, b.pos, rtol=0, atol=1e-12)
            np.testing.assert_allclose(a.measured, b.measured, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.target.shift, ref.target.shift, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.learned.raw, ref.learned.raw, rtol=0, atol=1e-12)
        assert got.warnings == ref.warnings
    return fleet


TRUTHS = [
    {"truth.seed": 1, "truth.noise_std": 0.001, "truth.vehicles.B": {"wn_scale": 1.1}},
    {"truth.seed": 2, "truth.noise_std": 0.0, "truth.vehicles.A.x": {"extra_pole": 15.0}},
    {"truth.seed": 3, "truth.noise_std": 0.002},
]


@pytest.mark.parametrize(
    "setting",
    [
        {},
        {"learning.law": "seed", "learning.robust_filter": {"kind": "none"}},
        {"sources.0.lead": 0},
        {"sources.0.lead": "all", "limits.max_shift": 0.05},
        {"learning.inverse": "norm-optimal", "sources.0.lead": 8},
        {"learning.uncertainty": {"kind": "multiplicative", "bound": 0.3, "above_hz": 2.0}},
        {"learning.robust_filter": {"kind": "causal-lowpass", "cutoff_hz": 4.0}},
    ],
    ids=[
        "exact",
        "seed-law",
        "lead0-late",
        "recorded-saturated",
        "norm-optimal",
        "robust",
        "causal",
    ],
)
def test_fleet_runs_equal_single_runs(setting):
    truths = TRUTHS[:2] if "learning.inverse" in setting else TRUTHS  # its design is slow
    fleet = _check(_cases(BASE, [{**setting, **t} for t in truths]))
    if "limits.max_shift" in setting:
        assert any("saturated" in w for f in fleet for w in f.warnings)


def test_fleet_with_two_coupled_sources_and_source_noise():
    base = copy.deepcopy(BASE)
    base["vehicles"] = {"A": SEED_A, "C": COUPLED, "D": COUPLED_B, "B": SEED_B}
    base["target"] = {"vehicle": "D"}
    base["sources"] = [
        {"vehicle": "C", "scale": [1.0, 1.0, 1.0], "start": [0, 2, 0], "lead": 3, "weight": 0.7},
        {"vehicle": "A", "scale": [2.0, 1.0, 1.0], "start": [0, -2, 0], "lead": 2, "weight": 0.3},
    ]
    truths = [
        {"truth.seed": 5, "truth.source_noise_std": [0.001, 0.003]},
        {
            "truth.seed": 6,
            "truth.source_noise_std": [0.0, 0.001],
            "truth.vehicles.D": {"wn_scale": 0.9},
        },
    ]
    _check(_cases(base, truths))


def test_the_guard_refuses_the_same_cases_with_the_same_words():
    cases = _cases(  # 0.3 m of noise: not even the nearest flyable shift beats no shift
        BASE, [{**t, "truth.noise_std": n, "limits.max_shift": 200.0}
               for t, n in zip(TRUTHS, (0.0, 0.3, 0.0), strict=True)],
    )  # fmt: skip
    fleet = run_fleet(cases)
    refused = 0
    for c, got in zip(cases, fleet, strict=True):
        try:
            ref = run_scenario(c)
        except ShiftRefusedError as exc:
            assert isinstance(got, ShiftRefusedError) and str(got) == str(exc)
            refused += 1
        else:
            assert _worst(got.metrics(), ref.metrics()) <= 1e-12
    assert 0 < refused < len(cases)  # noise makes this shift harmful; clean data do not


def test_what_a_fleet_cannot_run_is_not_batched():
    sc = _cases(BASE, [{"sources.0.weight": "auto"}])[0]
    assert not batchable(sc)
    sc = _cases(BASE, [{"iterations.trials": 1}])[0]
    assert not batchable(sc)
    sc = _cases(BASE, [{"learning.robust_filter": {"kind": "auto"}}])[0]
    assert not batchable(sc)
