"""The live benchmark's quick mode runs in a plain checkout and writes its results.

Speed is the benchmark's business (its criteria table), never this test's: here the
run must complete, write markdown and JSON, and the properties that do not depend on
the machine hold (every shift received, live equal to batch with faults).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("zenoh")
pytestmark = [pytest.mark.live, pytest.mark.slow]

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_live.py"


def test_quick_benchmark_writes_its_results_and_live_equals_batch(tmp_path):
    out = subprocess.run(
        [sys.executable, str(BENCH), "--quick", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads((tmp_path / "live_quick.json").read_text())
    md = (tmp_path / "live_quick.md").read_text()
    assert "## Done criteria" in md and "echo" in md
    for config in res["grid"]:
        for run in config["runs"]:
            assert run["received"] == run["samples"]
            assert run["max_diff_batch_m"] <= 1e-9 or run["shed_sources"]
            assert run["stages_us"]["round"]["count"] > 0
            assert run["echo"]["count"] > 0
    f, v = res["faults"], res["virtual_faults"]
    assert f["received"] == f["samples"] and f["max_diff_batch_m"] <= 1e-9
    assert f["requests"] > 0 and f["resent_by_client"] > 0
    assert v["shifts"] == v["samples"] and v["max_diff_batch_m"] <= 1e-9
    assert [s["sources"] for s in res["streaming"]] == [1, 16, 64]
