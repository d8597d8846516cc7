"""The seed's three numerical studies (Sections III, IV and V), run and compared.

The seed (Zheng, Chen, Liang, DSCC 2019) reports its results as figures. Its
source holds the data of two of them (:mod:`pmol.studies.seed_figures`): the
references of Sec. III (Fig. 2) and the references and flown paths of Sec. IV
(Fig. 5). Read off them:

* the training vehicle's peak on a 1 m step: 1.286 m, which a 2nd-order closed
  loop with ``wn = 4 rad/s, zeta = 0.37`` reproduces;
* the target's overshoot with learning on the same route: 0.0155 m (its path
  reaches x = 3.5155 m on the step to 3.5 m).

Each study is flown with the seed's law (its high-gain approximations) and with
the exact law, on the seed's step routes (sharp turns, 3 s per segment) and on
minimum-jerk routes of the same waypoints. :func:`compare_with_seed` then puts
the seed's own curves beside pmol's (:mod:`pmol.studies.seed_compare`): distances,
the step routes' segment time fitted to the seed's training path, and a search of
the choices the seed does not state for its target overshoot.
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

__all__ = [
    "STUDIES",
    "StudyRow",
    "SeedComparison",
    "study_scenario",
    "reproduce_seed",
    "compare_with_seed",
    "overshoot",
    "comparison_table",
    "seed_table",
    "write_reproduction",
]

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
        f"target overshoot with learning {SEED_TARGET_OVERSHOOT} m (Sec. IV, Fig. 5)."
    )
    return "\n".join(lines) + "\n"


@dataclass
class SeedComparison:
    """pmol against the seed's figure data (see :mod:`pmol.studies.seed_compare`).

    Attributes
    ----------
    seed
        What the seed's data say (:func:`pmol.studies.seed_compare.seed_numbers`).
    segment_time
        ``(T, rms, max)``: the step routes' segment time (s) fitted to the seed's
        training path and the path distance there (m).
    fitted
        Law -> the Sec. IV step study flown with the fitted segment time.
    search
        Every setting of the unstated choices tried, with its target overshoot.
    best
        The setting whose target overshoot is closest to the seed's.
    table
        One dict per comparison: study, figure, quantity, seed, pmol, distance,
        verdict and why.
    """

    seed: dict[str, Any]
    segment_time: tuple[float, float, float]
    fitted: dict[str, RunResult]
    search: list[Any]
    best: Any
    table: list[dict[str, Any]]

    def to_dict(self) -> dict[str, Any]:
        """JSON-able content (``seed_comparison.json``)."""
        return {
            "seed": {
                "training_peak_per_m": self.seed["training_peak_per_m"],
                "target_overshoot_m": self.seed["target_overshoot_m"],
            },
            "segment_time_s": self.segment_time[0],
            "distance": "RMS and max over the seed's plotted points of the distance (m) to "
            "the nearest point of pmol's path; the seed's paths carry no time stamps",
            "table": self.table,
            "search": [p.as_dict() for p in self.search],
            "best": self.best.as_dict(),
        }


def _row(study, figure, what, seed, pmol, dist, verdict, why) -> dict[str, Any]:
    return {
        "study": study,
        "figure": figure,
        "what": what,
        "seed": seed,
        "pmol": pmol,
        "distance_m": dist,
        "verdict": verdict,
        "why": why,
    }


def _find(rows: list[StudyRow], study: str, shape: str, law: str) -> StudyRow | None:
    return next((r for r in rows if (r.study, r.shape, r.law) == (study, shape, law)), None)


def compare_with_seed(rows: list[StudyRow], grid: dict | None = None) -> SeedComparison:
    """Distances and verdicts against the seed's figure data; search its unstated choices.

    ``rows`` are :func:`reproduce_seed` rows (the Sec. IV step rows are used when
    present); ``grid`` is the search grid
    (:data:`pmol.studies.seed_compare.DEFAULT_GRID` by default).
    """
    from pmol.studies.seed_compare import (
        configure,
        fit_segment_time,
        path_distance,
        search_choices,
        seed_numbers,
        verdict,
    )
    from pmol.studies.seed_figures import load_seed_figures

    figs = load_seed_figures()
    sn = seed_numbers(figs)
    table = []
    # Fig. 2: the references of Sec. III (and V, which reuses them)
    f2 = figs["Reference2"]
    refs = {s["legend"]: np.asarray(s["points"]) for s in f2["series"]}
    for study in ("III", "V"):
        sc = study_scenario(study, "exact", "step")
        wp = np.asarray(sc["reference"]["waypoints"], float)
        src = sc["sources"][0]
        src_wp = np.asarray(src["start"]) + np.asarray(src["scale"]) * (wp - wp[0])
        for legend, ours in (
            ("Test reference for Training UAV", src_wp),
            ("Test reference for Target UAV", wp),
        ):
            d = float(np.abs(refs[legend] - ours).max())
            table.append(
                _row(
                    study,
                    2,
                    legend.replace("Test reference", "reference"),
                    "10 waypoints",
                    "10 waypoints",
                    d,
                    verdict(d),
                    "the same waypoints: Lambda = diag(2, 0.5, 0.5), starts (0, 0, 0) and (4, 0, 0)"
                    if d == 0
                    else "the waypoints differ",
                )
            )
        table.append(
            _row(
                study,
                3 if study == "III" else 6,
                "flown paths",
                "no data",
                "-",
                None,
                "not comparable",
                "the seed's source holds this figure as an image only",
            )
        )
    # Fig. 5: Sec. IV
    base = study_scenario("IV", "seed", "step")
    wp = np.asarray(base["reference"]["waypoints"], float)
    for legend, ours in (("training_reference", wp - wp[0]), ("target_reference", wp)):
        d = float(np.abs(sn[legend] - ours).max())
        table.append(
            _row(
                "IV",
                5,
                legend.replace("_", " "),
                "10 waypoints",
                "10 waypoints",
                d,
                verdict(d),
                "the same waypoints",
            )
        )
    seg = fit_segment_time(base, sn["training_path"])
    step3 = _find(rows, "IV", "step", "seed")
    if step3 is not None:
        d = path_distance(sn["training_path"], step3.result.sources[0].pos)
        table.append(
            _row(
                "IV",
                5,
                "training path, 3 s segments",
                "140 points",
                "flight",
                d[0],
                verdict(d[0]),
                f"max {d[1]:.3f} m: with 3 s per segment the vehicle settles at each corner, while "
                "the seed's path turns before its first peak (the seed used shorter segments)",
            )
        )
    table.append(
        _row(
            "IV",
            5,
            f"training path, {seg[0]:.3g} s segments (fitted)",
            "140 points",
            "flight",
            seg[1],
            verdict(seg[1]),
            f"max {seg[2]:.3f} m: the best segment time for a wn = 4 rad/s, zeta = 0.37 loop on "
            "every axis; what is left is the seed's unknown per-axis dynamics (its Fig. 4, "
            "which the source lacks)",
        )
    )
    pk = step3.training_peak_per_m if step3 is not None else float("nan")
    table.append(
        _row(
            "IV",
            5,
            "training peak on the 1 m step (m)",
            sn["training_peak_per_m"],
            pk,
            abs(pk - sn["training_peak_per_m"]),
            verdict(abs(pk - sn["training_peak_per_m"])),
            "zeta = 0.37 was chosen to reproduce it",
        )
    )
    fitted_sc = dict(base)
    fitted_sc["reference"] = dict(base["reference"], segment_time=seg[0])
    fitted = {
        law: run_scenario(parse_scenario(configure(fitted_sc, law, None, None, 1)), guard="warn")
        for law in ("seed", "exact")
    }
    for law, res in fitted.items():
        d = path_distance(sn["target_path"], res.target.pos)
        table.append(
            _row(
                "IV",
                5,
                f"target path, {law} law, fitted segments",
                "41 points",
                "flight",
                d[0],
                verdict(d[0]),
                f"max {d[1]:.3f} m; largest shift {np.abs(res.target.shift).max():.3g} m",
            )
        )
    search = search_choices(fitted_sc, sn["target_path"], grid)
    target_os = sn["target_overshoot_m"]
    best = min(search, key=lambda p: (abs(p.target_overshoot_m - target_os), p.target_path_rms_m))
    for law in ("seed", "exact"):
        r = _find(rows, "IV", "step", law)
        if r is not None:
            table.append(
                _row(
                    "IV",
                    5,
                    f"target overshoot (m), {law} law, 3 s segments",
                    target_os,
                    r.target_overshoot_m,
                    abs(r.target_overshoot_m - target_os),
                    "matches"
                    if abs(r.target_overshoot_m - target_os) < 0.005
                    else "does not match",
                    "the seed's law keeps its high-gain approximation error"
                    if law == "seed"
                    else f"zero error from t_1, with shifts up to {r.max_shift_m:.3g} m",
                )
            )
    setting = (
        f"{best.law} law, robust filter "
        f"{'none' if best.cutoff_hz is None else f'{best.cutoff_hz:g} Hz'}, shift bound "
        f"{'none' if best.max_shift is None else f'{best.max_shift:g} m'}, lead {best.lead}"
    )
    gap = abs(best.target_overshoot_m - target_os)
    tamed = [p.target_overshoot_m for p in search if p.cutoff_hz is not None or p.max_shift]
    floor = min(tamed) if tamed else float("nan")
    table.append(
        _row(
            "IV",
            5,
            "target overshoot (m), closest searched setting",
            target_os,
            best.target_overshoot_m,
            gap,
            "matches" if gap < 0.005 else "does not match",
            f"{setting} ({len(search)} settings tried); largest shift "
            f"{best.max_abs_shift_m:.3g} m, target path RMS distance "
            f"{best.target_path_rms_m:.3g} m. "
            + (
                _near_text(search, target_os)
                if gap < 0.005
                else f"Unfiltered, unbounded inversion reaches 0 m with huge shifts; every "
                f"filtered or bounded setting leaves at least {floor:.3g} m at the step's first "
                "corner, so the seed's figure cannot come from these choices alone"
            ),
        )
    )
    return SeedComparison(sn, seg, fitted, search, best, table)


def _near_text(search: list, target_os: float, tol: float = 0.005, flyable_m: float = 5.0) -> str:
    """What the settings within ``tol`` of the seed's overshoot do to the whole flight."""
    near = [p for p in search if abs(p.target_overshoot_m - target_os) < tol]
    fly = [p for p in near if p.max_abs_shift_m <= flyable_m]
    out = f"{len(near)} settings land within {1000 * tol:.0f} mm of the seed's overshoot"
    if fly:
        lo = min(p.rms_ratio for p in fly)
        hi = max(p.rms_ratio for p in fly)
        out += (
            f"; those with shifts up to {flyable_m:g} m leave {100 * lo:.0f}-{100 * hi:.0f} % "
            "of the no-learning RMS error"
        )
    big = [p for p in near if p.max_abs_shift_m > flyable_m]
    if big:
        b = min(big, key=lambda p: p.rms_ratio)
        out += (
            f", the one that improves most ({100 * b.rms_ratio:.0f} %) needs shifts of "
            f"{b.max_abs_shift_m:,.0f} m"
        )
    good = [p for p in fly if p.rms_ratio < 0.5]
    out += ". The overshoot alone does not pin the seed's choices down" + (
        ", and no flyable setting also halves the RMS error as the seed's 'significantly "
        "enhanced' tracking suggests"
        if not good
        else ""
    )
    return out


def seed_table(cmp: SeedComparison) -> str:
    """The seed-versus-pmol table as Markdown."""
    lines = [
        "| study | fig. | what | seed | pmol | distance (m) | verdict | why |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in cmp.table:
        cells = [
            r["study"],
            str(r["figure"]),
            r["what"],
            _fmt(r["seed"]),
            _fmt(r["pmol"]),
            _fmt(r["distance_m"]),
            r["verdict"],
            r["why"],
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(
        "Distance: RMS over the seed's plotted points of the distance to the nearest point "
        "of pmol's path (the seed's paths carry no time stamps, so no common time grid "
        "exists); for numbers, the absolute difference."
    )
    return "\n".join(lines) + "\n"


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"
    return str(v)


def overlay_figures(cmp: SeedComparison, rows: list[StudyRow]) -> dict[str, Any]:
    """The overlay figures: Fig. 5 (Sec. IV) and Fig. 2 (Sec. III references)."""
    from pmol.reports.fig_seed import overlay_figure
    from pmol.reports.style import COLORS
    from pmol.studies.seed_compare import path_distance

    sn = cmp.seed
    T = cmp.segment_time[0]
    train_curves = []
    step3 = _find(rows, "IV", "step", "seed")
    if step3 is not None:
        train_curves.append(("pmol, 3 s segments", step3.result.sources[0].pos, "0.55", "--"))
    train_curves.append(
        (f"pmol, {T:.3g} s segments (fitted)", cmp.fitted["seed"].sources[0].pos, "#2e933c", "-")
    )
    tgt_curves = [
        ("pmol, seed law", cmp.fitted["seed"].target.pos, COLORS["nolearn"], "--"),
        ("pmol, exact law", cmp.fitted["exact"].target.pos, COLORS["target"], "-"),
    ]
    d_seed = path_distance(sn["target_path"], cmp.fitted["seed"].target.pos)[0]
    d_exact = path_distance(sn["target_path"], cmp.fitted["exact"].target.pos)[0]
    fig5 = overlay_figure(
        [
            {
                "title": "Training UAV (no learning)",
                "seed": sn["training_path"],
                "reference": sn["training_reference"],
                "curves": train_curves,
                "note": f"RMS distance {1000 * cmp.segment_time[1]:.0f} mm at {T:.3g} s",
            },
            {
                "title": f"Target UAV, learning from it ({T:.3g} s segments)",
                "seed": sn["target_path"],
                "reference": sn["target_reference"],
                "curves": tgt_curves,
                "note": f"RMS distance: seed law {1000 * d_seed:.0f} mm, "
                f"exact law {1000 * d_exact:.0f} mm",
            },
        ],
        "Seed Fig. 5 (Sec. IV, its figure data as dots) against pmol",
    )
    f2 = {s["legend"]: np.asarray(s["points"]) for s in load_fig2()["series"]}
    iii = _find(rows, "III", "step", "exact")
    panels = []
    if iii is not None:
        panels = [
            {
                "title": "Training UAV reference (Sec. III)",
                "seed": f2["Test reference for Training UAV"],
                "curves": [("pmol route", iii.result.sources[0].ref, "#2e933c", "-")],
            },
            {
                "title": "Target UAV reference (Sec. III)",
                "seed": f2["Test reference for Target UAV"],
                "curves": [("pmol route", iii.result.target.ref, COLORS["target"], "-")],
            },
        ]
    out = {"seed_fig5_overlay": fig5}
    if panels:
        out["seed_fig2_overlay"] = overlay_figure(
            panels, "Seed Fig. 2 (references, its figure data as dots) against pmol's routes"
        )
    return out


def load_fig2() -> dict:
    from pmol.studies.seed_figures import load_seed_figures

    return load_seed_figures()["Reference2"]


def write_reproduction(
    rows: list[StudyRow],
    out: str | Path,
    figures: bool = True,
    comparison: SeedComparison | None = None,
    fmt: str = "png",
    overwrite: bool = False,
) -> None:
    """Write the study folders, the comparison with the seed, the figures and the report.

    Files: ``reproduce.md`` (both tables), ``reproduce.json`` (the study rows),
    ``seed_comparison.json``, the overlay figures ``seed_fig5_overlay`` and
    ``seed_fig2_overlay``, ``report.html``, and one run folder per study (figures
    for the step routes).
    """
    from pmol.io.atomic import staged_directory
    from pmol.reports.output import json_dumps, write_run

    out = Path(out)
    with staged_directory(out, overwrite=overwrite) as stage:
        for r in rows:
            write_run(
                r.result,
                stage / f"{r.study}-{r.shape}-{r.law}",
                figures=figures and r.shape == "step",
                fmt=fmt,
            )
        md = "# The seed's studies, reproduced by pmol\n\n" + comparison_table(rows)
        if comparison is not None:
            (stage / "seed_comparison.json").write_text(json_dumps(comparison.to_dict()))
            md += "\n## Seed against pmol\n\n" + seed_table(comparison)
            if figures:
                from pmol.reports.figures import save_figures

                save_figures(overlay_figures(comparison, rows), stage, fmt=fmt)
        (stage / "reproduce.md").write_text(md)
        (stage / "reproduce.json").write_text(json_dumps([r.as_dict() for r in rows]))
        from pmol.reports.pages import write_report

        write_report(stage)
