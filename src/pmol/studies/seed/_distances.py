"""pmol's curves against the seed's own figure data, with distances and verdicts.

What the seed's source holds (:mod:`pmol.studies.seed`): the references of
Sec. III (Fig. 2) and, for Sec. IV (Fig. 5), the references and the flown paths
of the training and the target UAV. Those paths are 3-D polylines without time
stamps (the plotting tool kept only the points needed to draw them), so the
distance used is geometric: for every point the seed plotted, the distance to
the nearest point of pmol's path (a polyline through every sample); the table
gives its RMS and its maximum over the seed's points.

The seed does not state several choices its numbers depend on. They are
searched here:

* the segment time of its step routes: fitted to the training path, which
  depends on nothing else (the training vehicle flies without learning);
* the law's robust filter cutoff, a bound on the shift and the preview (the
  seed says "one sampling time in advance"; more is tried for completeness):
  searched for the setting whose target overshoot is closest to the seed's.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from pmol.scenario import parse_scenario, run_scenario

#: The search grid: law, robust low-pass cutoff (Hz, None = no filter), shift bound (m,
#: None = none) and lead (samples of preview).
DEFAULT_GRID = {
    "law": ("seed", "exact"),
    "cutoff_hz": (None, 1.0, 2.0, 4.0, 8.0),
    "max_shift": (None, 0.1, 0.25, 0.5, 1.0),
    "lead": (1, 5),
}
#: Distances (m) below which a path "matches" and is "close".
MATCH_M, CLOSE_M = 0.005, 0.05


def path_distance(points: np.ndarray, path: np.ndarray) -> tuple[float, float]:
    """``(RMS, max)`` over ``points`` ``(M, 3)`` of the distance to the polyline ``path``."""
    p = np.asarray(points, dtype=float)
    a, b = path[:-1], path[1:]
    ab = b - a
    L2 = np.maximum((ab**2).sum(axis=1), 1e-300)
    d = np.empty(p.shape[0])
    block = max(1, 2_000_000 // max(a.shape[0], 1))  # points per block: ~2e6 pairs at a time
    for k in range(0, p.shape[0], block):
        q = p[k : k + block, None, :]  # (m, 1, 3)
        t = np.clip(((q - a) * ab).sum(axis=2) / L2, 0.0, 1.0)  # (m, S)
        foot = a + t[..., None] * ab
        d[k : k + block] = np.sqrt(((foot - q) ** 2).sum(axis=2)).min(axis=1)
    return float(np.sqrt(np.mean(d**2))), float(d.max())


def _series(fig: dict, legend: str) -> np.ndarray:
    for s in fig["series"]:
        if s["legend"] == legend:
            return np.asarray(s["points"], dtype=float)
    raise KeyError(legend)


def seed_numbers(figs: dict) -> dict[str, Any]:
    """What the seed's Fig. 5 data say: peaks on the first segment and the paths.

    The training UAV steps from ``(0, 0, 0)`` to ``(1, 0, 0)``, the target from
    ``(2.5, 0, 0)`` to ``(3.5, 0, 0)``; the peak is the largest x before the path
    reaches the next waypoint's y.
    """
    f5 = figs["DifferentModel"]
    train = _series(f5, "Training UAV")
    target = _series(f5, "Target UAV")

    def first_peak(path: np.ndarray, x0: float) -> float:
        n = int(np.argmax(path[:, 1] >= 0.99))  # reached the second waypoint's y
        return float(path[: n + 1, 0].max() - x0)

    return {
        "training_path": train,
        "target_path": target,
        "training_reference": _series(f5, "Reference for Training UAV"),
        "target_reference": _series(f5, "Reference for Target UAV"),
        "training_peak_per_m": first_peak(train, 0.0),
        "target_overshoot_m": first_peak(target, 2.5) - 1.0,
    }


def verdict(distance: float) -> str:
    """``"matches"``, ``"close"`` or ``"does not match"`` for a path distance (m)."""
    if distance <= MATCH_M:
        return "matches"
    return "close" if distance <= CLOSE_M else "does not match"


def fit_segment_time(
    scenario: dict, training_path: np.ndarray, grid: np.ndarray | None = None
) -> tuple[float, float, float]:
    """The step routes' segment time that brings the training flight closest to the seed's.

    ``scenario`` is a study scenario (TOML data); only the source flight is
    used. Returns ``(segment_time, rms, max)`` (s, m, m): the best on a 0.1 s
    grid from 0.3 s to 3 s, refined to 0.01 s and then 0.0025 s around it.
    """
    from pmol.references import Route

    src = scenario["sources"][0]
    model = parse_scenario(scenario).vehicles[src["vehicle"]]
    ref = scenario["reference"]
    wp = np.asarray(ref["waypoints"], dtype=float)
    start, scale = np.asarray(src["start"], float), np.asarray(src["scale"], float)
    src_wp = start + scale * (wp - wp[0])

    def dist(T: float) -> tuple[float, float]:
        r = Route(src_wp.tolist(), "step", float(T), ref.get("final_hold", 3.0)).sample(
            scenario["dt"]
        )
        pos = model.discrete.run(r.positions - r.start) + r.start
        return path_distance(training_path, pos)

    coarse = np.arange(0.3, 3.0001, 0.1) if grid is None else np.asarray(grid)
    best = float(min(coarse, key=lambda T: dist(T)[0]))
    if grid is None:
        for step in (0.01, 0.0025):
            fine = best + step * np.arange(-9, 10)
            best = float(min(fine[fine > 0], key=lambda T: dist(T)[0]))
    return (round(best, 4), *dist(best))


@dataclass(frozen=True)
class SearchPoint:
    """One setting of the seed's unstated choices and what it gives."""

    law: str
    cutoff_hz: float | None
    max_shift: float | None
    lead: int
    target_overshoot_m: float
    target_path_rms_m: float
    target_path_max_m: float
    rms_ratio: float
    max_abs_shift_m: float

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _overshoot(flight, step_to: np.ndarray, segment_time: float) -> float:
    d = step_to - flight.start
    n = min(int(round(2 * segment_time / flight.dt)), flight.pos.shape[0])
    along = (flight.pos[:n] - flight.start) @ (d / np.linalg.norm(d))
    return float(along.max() - np.linalg.norm(d))


def configure(
    scenario: dict, law: str, cutoff_hz: float | None, max_shift: float | None, lead: int
) -> dict:
    """A copy of a study scenario with the given unstated choices."""
    import copy

    d = copy.deepcopy(scenario)
    d["learning"]["law"] = law
    d["learning"]["robust_filter"] = (
        {"kind": "none"} if cutoff_hz is None else {"kind": "lowpass", "cutoff_hz": cutoff_hz}
    )
    d["limits"] = {} if max_shift is None else {"max_shift": max_shift}
    for s in d["sources"]:
        s["lead"] = lead
    return d


def search_choices(
    scenario: dict, target_path: np.ndarray, grid: dict | None = None
) -> list[SearchPoint]:
    """Fly ``scenario`` (a Sec. IV study) for every setting of ``grid`` (:data:`DEFAULT_GRID`)."""
    grid = dict(DEFAULT_GRID if grid is None else grid)
    seg = scenario["reference"]["segment_time"]
    wp1 = np.asarray(scenario["reference"]["waypoints"][1], dtype=float)
    out = []
    for law, cut, bound, lead in itertools.product(
        grid["law"], grid["cutoff_hz"], grid["max_shift"], grid["lead"]
    ):
        res = run_scenario(parse_scenario(configure(scenario, law, cut, bound, lead)), guard="warn")
        rms, mx = path_distance(target_path, res.target.pos)
        out.append(
            SearchPoint(
                law,
                cut,
                bound,
                lead,
                _overshoot(res.target, wp1, seg),
                rms,
                mx,
                res.improvement,
                float(np.abs(res.target.shift).max()),
            )
        )
    return out
