"""Every example in ``examples/`` runs, as a user runs it (as RotorPy's tests/test_examples.py).

Each script is run in a fresh interpreter with matplotlib's Agg backend and an output
folder for its figures; it checks its own numbers (asserts) and must exit 0. The
ten-line path is checked to be the issue's ten lines as written, the same as the
README's, and to print a ratio under 0.05.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
SCRIPTS = sorted(p.name for p in EXAMPLES.glob("*.py"))
#: the ten-line path (issue 17), line by line
TEN_LINES = """\
import numpy as np, control, pmol
dt = 0.01
A = pmol.VehicleModel.from_control("A", control.tf([16], [1, 2.96, 16]), dt)
B = pmol.VehicleModel.from_control("B", control.tf([36], [1, 7.2, 36]), dt)
route = pmol.Route([[0, 0, 0], [1, 0, 0], [1, 1, 0.5]], shape="minjerk", segment_time=1.5).sample(dt)
src = pmol.fly(A, route.transformed(scale=[2, 0.5, 0.5], start=[4, 0, 0]))
learned = pmol.learn_shift(B, [src], law="exact", lead=1)
before, after = pmol.fly(B, route), pmol.fly(B, route, shift=learned)
assert type(src) is type(before) is type(after), (type(src), type(after))
assert abs(after.dt - dt) < 1e-12 and after.pos.shape[1] == 3
frame = after.to_frame()
fig = after.plot(compare=before)
ratio = after.rms_error / before.rms_error
print(f"{float(np.max(ratio)):.3e}")   # well under 0.05
"""


def _run(name: str, out: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run(
        [sys.executable, str(EXAMPLES / name), str(out)],
        capture_output=True,
        text=True,
        env=env,
        cwd=out,
        timeout=600,
    )


def test_the_examples_are_the_ones_ci_runs():
    assert SCRIPTS == [
        "limits.py",
        "live_loopback.py",
        "real_flights.py",
        "seed_study.py",
        "ten_line_path.py",
        "trial_ilc.py",
    ]


@pytest.mark.parametrize(
    "name", [s for s in SCRIPTS if s not in ("live_loopback.py", "ten_line_path.py")]
)
def test_example_runs(name, tmp_path, monkeypatch):
    if name == "real_flights.py":  # real Crazyflie flights: the shared data
        from conftest import shared_data_dir

        data = shared_data_dir()
        if data is None:
            pytest.skip("shared/data not found (set PMOL_SHARED or put shared/ beside the repo)")
        monkeypatch.setenv("PMOL_SHARED", str(data.parent))
    done = _run(name, tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert list(tmp_path.glob("*.png")), "the example writes its figures"


def test_the_ten_line_path_runs_exactly_as_written(tmp_path):
    text = (EXAMPLES / "ten_line_path.py").read_text()
    assert TEN_LINES in text
    readme = (ROOT / "README.md").read_text()
    assert f"```python\n{TEN_LINES}```" in readme, "the README shows the same ten lines"
    done = _run("ten_line_path.py", tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    ratio = float(done.stdout.strip().splitlines()[-1])
    assert re.fullmatch(r"\d\.\d{3}e[-+]\d+", done.stdout.strip().splitlines()[-1])
    assert ratio < 0.05


@pytest.mark.live
def test_live_loopback_example_runs(tmp_path):
    pytest.importorskip("zenoh")
    done = _run("live_loopback.py", tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "live - batch" in done.stdout
