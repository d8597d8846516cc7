"""The real-repeats benchmark runs in a plain clone (its quick mode: the first shared pair,
both directions), and on that pair the learner meets the issue's criteria: every axis
within its ceiling + 0.05 or its flyable oracle + 0.05, none above 1.02."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_quick_run_meets_the_criteria_on_the_first_pair(shared_data, tmp_path):
    pytest.importorskip("clarabel", reason='the oracle needs the "qp" extra')
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import bench_real_repeats as bench
    finally:
        sys.path.pop(0)
    assert bench.main(["--quick", "--out", str(tmp_path), "--data",
                       str(shared_data / "crazyflie")]) == 0  # fmt: skip
    result = json.loads((tmp_path / "quick.json").read_text())
    rows = result["pairs"]
    assert len(rows) == 2 and {r["last"] for r in rows} == {r["next"] for r in rows}
    verdicts = [a["verdict"] for r in rows for a in r["axes"]]
    assert verdicts.count("ok") == 6, verdicts
    for r in rows:
        for a in r["axes"]:
            assert a["ratio"] <= 1.02 and a["oracle"] <= a["ratio"] + 1e-9  # the oracle is best
    assert (tmp_path / "quick.md").read_text().startswith("# Learning from real repeated")
