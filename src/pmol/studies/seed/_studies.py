"""The seed's three numerical studies (Sections III, IV and V): their scenarios and runs.

The training vehicle ``A`` (``wn = 4 rad/s, zeta = 0.37``, which reproduces the
seed's 1.286 m peak on a 1 m step) teaches the target (``A`` again in Sec. III, ``B``
with ``wn = 6 rad/s, zeta = 0.6`` in Secs. IV and V). :func:`study_scenario` gives one
study's scenario; :func:`reproduce_seed` flies every study with each route shape and
law and returns one :class:`StudyRow` each. :mod:`pmol.studies.seed` gathers the
whole reproduction.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np

from pmol.results import ResultBase
from pmol.scenario import RunResult, parse_scenario, run_scenario
from pmol.signals import rms_error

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

SEED_TRAINING_PEAK = 1.286  # m, on a 1 m step (figure data of Fig. 5)
SEED_TARGET_OVERSHOOT = 0.0155  # m (figure data of Fig. 5: x reaches 3.5155 on a step to 3.5)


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
    d = np.asarray(first_waypoint, dtype=float) - flight.start
    step = float(np.linalg.norm(d))
    n = min(int(round(2 * segment_time / flight.dt)), flight.pos.shape[0])
    along = (flight.pos[:n] - flight.start) @ (d / step)
    peak = float(along.max())
    return peak / step, peak - step


@dataclass(frozen=True)
class StudyRow(ResultBase):
    """One line of the comparison table: one study, route shape and law, and its run
    (:class:`pmol.Result`: the run's ``dt``, ``warnings``, ``ok`` and figure)."""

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
        """The row's numbers (without the run)."""
        return {k: v for k, v in self.__dict__.items() if k != "result"}

    def _columns(self) -> dict[str, Any]:
        return {k: [v] for k, v in self.as_dict().items()}

    @property
    def dt(self) -> float:
        """The run's sample period (s)."""
        return self.result.dt

    @property
    def warnings(self) -> tuple[str, ...]:
        """The run's warnings."""
        return self.result.warnings

    @property
    def ok(self) -> bool:
        """Whether the run is ok (:attr:`pmol.scenario.RunResult.ok`)."""
        return self.result.ok

    @property
    def message(self) -> str:
        """One line: the study, shape, law and the target's error with and without."""
        text = (
            f"study {self.study}, {self.shape} route, {self.law} law: target RMS error "
            f"{self.rms_m:.4g} m ({self.rms_nolearn_m:.4g} m without), overshoot "
            f"{self.target_overshoot_m:.4g} m"
        )
        refused = [name for name, g in self.result.guard.items() if not g.ok]
        if refused:
            text += f"; flown past the flyability guard: {', '.join(refused)}"
        return text

    def _figure(self):
        return self.result.plot()


def reproduce_seed(
    shapes=("step", "minjerk"), laws=("seed", "exact"), studies=tuple(STUDIES)
) -> list[StudyRow]:
    """Fly every study (of ``studies``) with each route shape and law."""
    rows = []
    for study in studies:
        for shape in shapes:
            for law in laws:
                data = study_scenario(study, law, shape)
                res = run_scenario(parse_scenario(data), guard="warn")  # show, do not refuse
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
                        rms_error(res.target.error),
                        rms_error(res.target.error, 1),
                        rms_error(res.target_nolearn.error),
                        float(np.abs(res.target.shift).max()),
                        res.convergence.value,
                        res,
                    )
                )
    return rows


def find_row(rows: list[StudyRow], study: str, shape: str, law: str) -> StudyRow | None:
    """The row of ``study`` flown on a ``shape`` route with ``law``, or ``None``."""
    return next((r for r in rows if (r.study, r.shape, r.law) == (study, shape, law)), None)
