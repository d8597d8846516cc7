"""Shared fixtures: vehicle tables of the seed and a coupled loop."""

from __future__ import annotations

import os
from pathlib import Path

# one BLAS thread: on a 2-core machine threaded small eig/SVD calls are many times slower
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import matplotlib
import pytest
from hypothesis import settings

# property tests draw the same examples on every run: a failure is reproducible
settings.register_profile("pmol", derandomize=True, deadline=None)
settings.load_profile("pmol")

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")


def second_order(wn: float, zeta: float) -> dict:
    e = {"num": [wn**2], "den": [1.0, 2 * zeta * wn, wn**2]}
    return {"x": e, "y": e, "z": e}


SEED_A = second_order(4.0, 0.37)  # the seed's training vehicle: 28.6 % overshoot
SEED_B = second_order(6.0, 0.6)
COUPLED = {
    "x": {"num": [25.0], "den": [1.0, 6.0, 25.0]},
    "y": {"num": [16.0], "den": [1.0, 4.8, 16.0]},
    "z": {"num": [36.0], "den": [1.0, 8.4, 36.0]},
    # z setpoint moves y a little (zero DC gain), x setpoint moves z
    "coupling": {
        "zy": {"num": [0.8, 0.0], "den": [1.0, 6.0, 9.0]},
        "xz": {"num": [-0.5, 0.0], "den": [1.0, 5.0, 6.0]},
    },
}
COUPLED_B = {
    "x": {"num": [36.0], "den": [1.0, 7.2, 36.0]},
    "y": {"num": [30.0], "den": [1.0, 7.0, 30.0]},
    "z": {"num": [20.0], "den": [1.0, 6.0, 20.0]},
    "coupling": {"yx": {"num": [0.6, 0.0], "den": [1.0, 7.0, 12.0]}},
}


@pytest.fixture
def tables():
    return {"A": SEED_A, "B": SEED_B, "C": COUPLED, "D": COUPLED_B}


def shared_data_dir() -> Path | None:
    """``shared/data`` (real flight logs flown by others): ``$PMOL_SHARED/data`` or beside the repo.

    Only that folder: the tests read no other flights.
    """
    repo = Path(__file__).resolve().parents[1]
    cands = []
    if os.environ.get("PMOL_SHARED"):
        cands.append(Path(os.environ["PMOL_SHARED"]) / "data")
    cands += [repo.parent / "shared" / "data", repo / "shared" / "data"]
    return next((c for c in cands if c.is_dir()), None)


@pytest.fixture
def shared_data() -> Path:
    """The shared real-log folder; the test is skipped where it is absent."""
    d = shared_data_dir()
    if d is None:
        pytest.skip("shared/data not found (set PMOL_SHARED or put shared/ beside the repo)")
    return d
