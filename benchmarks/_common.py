"""Helpers every benchmark shares: where results go, how time is measured, test loops.

* :data:`RESULTS` / :func:`results_dir`: ``benchmarks/results/<name>``;
* :func:`median_time` and :func:`best_time`: wall-clock time of a call over repeats (the
  median, or the best), with the call's last result;
* :func:`second_order`: the ``{num, den}`` entry of a 2nd-order loop of unit DC gain, and
  :func:`second_order_table` the same on the three axes (a ``[vehicles.NAME]`` table).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"


def results_dir(name: str = "") -> Path:
    """``benchmarks/results/<name>`` (not created)."""
    return RESULTS / name if name else RESULTS


def median_time(fn: Callable[[], Any], repeats: int = 3) -> tuple[float, Any]:
    """Median wall-clock time (s) of ``fn()`` over ``repeats`` calls, and its last result."""
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return float(statistics.median(times)), out


def best_time(fn: Callable[[], Any], repeats: int = 3) -> tuple[float, Any]:
    """Best wall-clock time (s) of ``fn()`` over ``repeats`` calls, and its last result."""
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def second_order(wn: float, zeta: float) -> dict[str, list[float]]:
    """``wn^2 / (s^2 + 2 zeta wn s + wn^2)`` as a ``{num, den}`` entry."""
    return {"num": [wn**2], "den": [1.0, 2 * zeta * wn, wn**2]}


def second_order_table(wn: float, zeta: float) -> dict[str, dict[str, list[float]]]:
    """The same 2nd-order loop on x, y and z (a ``[vehicles.NAME]`` table)."""
    e = second_order(wn, zeta)
    return {"x": e, "y": e, "z": e}
