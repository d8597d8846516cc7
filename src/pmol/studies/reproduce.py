"""The seed's three numerical studies (Sections III, IV and V), run and compared.

The seed (Zheng, Chen, Liang, DSCC 2019) reports its results as figures. What
can be read off its figure data is compared here with our numbers:

* the training vehicle's peak on a 1 m step: 1.286 m (Fig. 6 data), which a
  2nd-order closed loop with ``wn = 4 rad/s, zeta = 0.37`` reproduces;
* the target's overshoot with learning on the same route: about 0.015 m
  (Fig. 6 data: 3.513 m on a step to 3.5 m, i.e. 0.013 m).

Each study is flown with the seed's law (its high-gain approximations) and with
the exact law, on the seed's step routes (sharp turns, 3 s per segment) and on
minimum-jerk routes of the same waypoints.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pmol.scenario.result import RunResult
from pmol.scenario.runner import run_scenario
from pmol.scenario.schema import parse_scenario

__all__ = ["STUDIES", "StudyRow", "study_scenario", "reproduce_seed", "overshoot"]

_A = {"num": [16.0], "den": [1.0, 2.96, 16.0]}  # training: wn 4, zeta 0.37
_B = {"num": [36.0], "den": [1.0, 7.2, 36.0]}  # target: wn 6, zeta 0.6
_UNIT_BOX = [
    [0, 0, 0],
    [1, 0, 0],
    [1, 1, 0],
    [0, 1, 0],
    [0, 0, 0],
    [0, 0, 1],
    [-1, 0, 1],
    [-1, -1, 1],
    [0, -1, 1],
    [0, 0, 1],
]
_TARGET_BOX = [
    [4, 0, 0],
    [5, 0, 0],
    [5, 2, 0],
    [4, 2, 0],
    [4, 0, 0],
    [4, 0, 2],
    [3, 0, 2],
    [3, -2, 2],
    [4, -2, 2],
    [4, 0, 2],
]

STUDIES: dict[str, dict[str, Any]] = {
    "III": {
        "title": "Sec. III, heterogeneous scenarios (same dynamics, scaled route)",
        "target": "A",
        "source": "A",
        "waypoints": _TARGET_BOX,
        "scale": [2.0, 0.5, 0.5],
        "start": [0.0, 0.0, 0.0],
    },
    "IV": {
        "title": "Sec. IV, heterogeneous agents (other dynamics, same route)",
        "target": "B",
        "source": "A",
        "waypoints": (np.asarray(_UNIT_BOX, float) + [2.5, 0, 0]).tolist(),
        "scale": [1.0, 1.0, 1.0],
        "start": [0.0, 0.0, 0.0],
    },
    "V": {
        "title": "Sec. V, unified (other dynamics and a scaled route)",
        "target": "B",
        "source": "A",
        "waypoints": _TARGET_BOX,
        "scale": [2.0, 0.5, 0.5],
        "start": [0.0, 0.0, 0.0],
    },
}

SEED_TRAINING_PEAK = 1.286  # m, on a 1 m step (figure data of Fig. 6)
SEED_TARGET_OVERSHOOT = 0.015  # m, about (figure data of Fig. 6: 0.013 m)


def study_scenario(study: str, law: str, shape: str) -> dict[str, Any]:
    """The scenario (as TOML data) of one study."""
    s = STUDIES[study]
    veh = {"A": {"x": _A, "y": _A, "z": _A}, "B": {"x": _B, "y": _B, "z": _B}}
    return {
        "name": f"seed-{study}-{law}-{shape}",
        "dt": 0.01,
        "reference": {
            "waypoints": copy.deepcopy(s["waypoints"]),
            "shape": shape,
            "segment_time": 3.0 if shape == "step" else 1.5,
            "final_hold": 3.0,
        },
        "vehicles": {k: veh[k] for k in sorted({s["target"], s["source"]})},
        "target": {"vehicle": s["target"]},
        "sources": [
            {
                "vehicle": s["source"],
                "scale": s["scale"],
                "start": s["start"],
                "lead": 1,
                "weight": 1.0,
            }
        ],
        "learning": {"law": law, "robust_filter": {"kind": "none"}},
    }


def overshoot(flight, first_waypoint, segment_time: float) -> tuple[float, float]:
    """``(peak / step, overshoot in m)`` of a flight's first segment.

    The step is the first waypoint minus the start point; the peak is the
    largest position along it within the first two segments (the response of a
    step overshoots after the segment ends on a smooth route).
    """
    d = np.asarray(first_waypoint, dtype=float) - flight.origin
    step = float(np.linalg.norm(d))
    n = min(int(round(2 * segment_time / flight.dt)), flight.pos.shape[0])
    along = (flight.pos[:n] - flight.origin) @ (d / step)
    peak = float(along.max())
    return peak / step, peak - step


@dataclass(frozen=True)
class StudyRow:
    """One line of the comparison table."""

    study: str
    shape: str
    law: str
    training_peak_per_m: float
    target_overshoot_m: float
    target_overshoot_nolearn_m: float
    rms_m: float
    rms_from_t1_m: float
    rms_nolearn_m: float
    max_shift_m: float
    convergence: float
    result: RunResult

    def as_dict(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k != "result"}


def reproduce_seed(shapes=("step", "minjerk"), laws=("seed", "exact")) -> list[StudyRow]:
    """Fly every study with each route shape and law."""
    rows = []
    for study in STUDIES:
        for shape in shapes:
            for law in laws:
                data = study_scenario(study, law, shape)
                res = run_scenario(parse_scenario(data))
                seg = data["reference"]["segment_time"]
                wp = np.asarray(data["reference"]["waypoints"], dtype=float)
                src = res.scenario.sources[0]
                w1_src = src.start + src.scale * (wp[1] - wp[0])
                src_peak, _ = overshoot(res.sources[0], w1_src, seg)
                _, tgt_os = overshoot(res.target, wp[1], seg)
                _, tgt_os0 = overshoot(res.target_nolearn, wp[1], seg)
                rows.append(
                    StudyRow(
                        study,
                        shape,
                        law,
                        src_peak,
                        tgt_os,
                        tgt_os0,
                        res.target.rms_error,
                        res.target.rms_error_from_t1,
                        res.target_nolearn.rms_error,
                        float(np.abs(res.target.shift).max()),
                        res.convergence.value,
                        res,
                    )
                )
    return rows


def comparison_table(rows: list[StudyRow]) -> str:
    """The comparison with the seed as a Markdown table."""
    head = (
        "| study | route | law | training peak (m per m step) | target overshoot, no "
        "learning (m) | target overshoot, learning (m) | target RMS, no learning (m) | "
        "target RMS, learning (m) | same from t_1 (m) | ratio | max shift (m) | convergence |"
    )
    lines = [head, "|" + "---|" * 12]
    for r in rows:
        lines.append(
            f"| {r.study} | {r.shape} | {r.law} | {r.training_peak_per_m:.4f} | "
            f"{r.target_overshoot_nolearn_m:.4f} | {r.target_overshoot_m:.2e} | "
            f"{r.rms_nolearn_m:.4f} | {r.rms_m:.2e} | {r.rms_from_t1_m:.2e} | "
            f"{100 * r.rms_m / r.rms_nolearn_m:.2f} % | "
            f"{r.max_shift_m:.3g} | {r.convergence:.3g} |"
        )
    lines.append("")
    lines.append(
        f"Seed (read off its figure data): training peak {SEED_TRAINING_PEAK} m per m step; "
        f"target overshoot with learning about {SEED_TARGET_OVERSHOOT} m (Sec. IV, Fig. 6)."
    )
    return "\n".join(lines) + "\n"


def write_reproduction(
    rows: list[StudyRow], out: str | Path, figures: bool = True, overwrite: bool = False
) -> None:
    """Write ``reproduce.md``, ``reproduce.json`` and one run directory per study."""
    from pmol.io.atomic import staged_directory
    from pmol.reports.output import json_dumps, write_run

    out = Path(out)
    with staged_directory(out, overwrite=overwrite) as stage:
        for r in rows:
            write_run(
                r.result,
                stage / f"{r.study}-{r.shape}-{r.law}",
                figures=figures and r.shape == "step",
            )
        (stage / "reproduce.json").write_text(json_dumps([r.as_dict() for r in rows]))
        (stage / "reproduce.md").write_text(comparison_table(rows))
