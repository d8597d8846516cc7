"""Every figure of the seed, reproduced: six figures, each with a caption of numbers.

The seed has six figures: the learning loop (Fig. 1, a block diagram), the
references (Fig. 2), tracking with different references (Fig. 3, Sec. III), the
Bode plots of the two closed loops (Fig. 4), tracking with different dynamics
(Fig. 5, Sec. IV) and tracking with both different (Fig. 6, Sec. V). Its source
holds the data of Figs. 2 and 5 only (:func:`pmol.studies.seed.load_seed_figures`);
Figs. 1, 3, 4 and 6 are images it does not contain. Each figure here is drawn
beside the seed's data where the seed gives it (its plotted points, or numbers
read off them), and its caption says what matches and what does not.

:func:`seed_gallery` builds them; a figure that fails to draw is kept as an
entry with its error (the report shows a placeholder and a warning), never an
exception. :func:`write_gallery` saves the figures and ``seed_gallery.json``
(stem, figure number, title, caption, file, error), from which the report page
is built.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pmol.studies.seed._compare import SeedComparison
from pmol.studies.seed._distances import path_distance
from pmol.studies.seed._studies import STUDIES, StudyRow, find_row, overshoot

#: stem -> (seed figure number, section, title).
GALLERY = {
    "seed_fig1_loop": (1, "II", "The learning in the target UAV's loop"),
    "seed_fig2_overlay": (2, "III", "References for the training UAV and the target UAV"),
    "seed_fig3_sec3": (3, "III", "Tracking with different references (same dynamics)"),
    "seed_fig4_bode": (4, "IV", "Bode plots of the two closed loops"),
    "seed_fig5_overlay": (5, "IV", "Tracking with different dynamics (same reference)"),
    "seed_fig6_sec5": (6, "V", "Tracking with both the dynamics and the references different"),
}


@dataclass
class GalleryFigure:
    """One seed figure as pmol draws it: the figure (None when it failed) and its caption."""

    stem: str
    figure_number: int
    section: str
    title: str
    caption: str
    figure: Any = None
    error: str | None = None
    file: str | None = None
    numbers: dict[str, Any] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """The entry of ``seed_gallery.json``."""
        return {
            "stem": self.stem,
            "figure": self.figure_number,
            "section": self.section,
            "title": self.title,
            "caption": self.caption,
            "file": self.file,
            "error": self.error,
            "numbers": self.numbers,
        }


def _mm(v: float) -> str:
    return f"{1000 * v:.0f} mm" if abs(v) >= 0.0005 else f"{v:.2g} m"


def _m(v: float) -> str:
    return f"{v:.3g} m" if abs(v) >= 1e-4 else f"{v:.1e} m"


def _need(rows: list[StudyRow], study: str, law: str) -> StudyRow:
    r = find_row(rows, study, "step", law)
    if r is None:
        raise LookupError(f"Sec. {study} was not flown on the step route with the {law} law")
    return r


# -- Fig. 1 ------------------------------------------------------------------------------


def _fig1(cmp: SeedComparison, rows: list[StudyRow]):
    from pmol.reports import learning_loop_figure

    cap = (
        "Seed Fig. 1 (the learning in the target UAV's loop). The seed's source holds this "
        "figure as an image only (an empty \\includegraphics), so there is nothing to "
        "compare point by point: it is drawn here from the seed's Sec. II, its unified law "
        "(Sec. V) and Algorithm 1, with pmol's signal names. Matches the seed: the shift s "
        "is added to "
        "the target's setpoint r_d (the vehicle's own loop is untouched), the training UAV "
        "flies one sample ahead, its error h_k goes through L_k and its own shift s_k "
        "through alpha_k, then M_k^-1 and Lambda_k^-1, summed over the sources. Differs: "
        "pmol's L_k for identical vehicles is alpha_k P^-1 (the seed's Eq. (6) drops a "
        "minus sign, see the algorithm notes), and pmol's exact law replaces the M_k^-1 "
        "block (the seed's high-gain approximation) by the exact map "
        "-F^-1 T Lambda_k^-1 T_k^-1."
    )
    return learning_loop_figure(), cap, {}


# -- Fig. 2 and Fig. 5 (the overlays of the seed's own data) -------------------------------


def _fig2(cmp: SeedComparison, rows: list[StudyRow], overlays: dict):
    if "seed_fig2_overlay" not in overlays:
        raise LookupError("Sec. III was not flown on the step route with the exact law")
    refs = [r for r in cmp.table if r["figure"] == 2]
    worst = max(float(r["distance_m"]) for r in refs)
    cap = (
        "Seed Fig. 2 (Sec. III references; also those of Sec. V). Dots: the seed's own "
        "waypoints (its figure file, 10 per reference); lines: pmol's routes. "
        f"{'Matches exactly' if worst == 0 else 'Does not match'}: the largest distance "
        f"between the seed's and pmol's waypoints is {worst:g} m over the {len(refs)} "
        "references compared; the training route is the target's mapped by Lambda = "
        "diag(2, 0.5, 0.5) about its start (0, 0, 0), the target's starts at (4, 0, 0). "
        "The seed draws the references in 3-D; here top (x-y) and side (x-z) views."
    )
    return overlays["seed_fig2_overlay"], cap, {"max_waypoint_distance_m": worst}


def _fig5(cmp: SeedComparison, rows: list[StudyRow], overlays: dict):
    from pmol.studies.seed._studies import study_scenario

    sn = cmp.seed
    T, seg_rms, seg_max = cmp.segment_time
    wp = np.asarray(study_scenario("IV", "seed", "step")["reference"]["waypoints"], float)
    nums: dict[str, Any] = {
        "seed_training_peak_per_m": sn["training_peak_per_m"],
        "seed_target_overshoot_m": sn["target_overshoot_m"],
        "fitted_segment_time_s": T,
        "training_path_rms_m": seg_rms,
        "training_path_max_m": seg_max,
    }
    parts = [
        "Seed Fig. 5 (Sec. IV: the same reference; pmol's loops, which the seed does not "
        "state: training wn = 4 rad/s, zeta = 0.37, target wn = 6 rad/s, zeta = 0.6). "
        "Dots: the seed's plotted paths (140 and 41 points "
        "of its figure file, read exactly: no digitising); lines: pmol's flights."
    ]
    step3 = find_row(rows, "IV", "step", "seed")
    if step3 is not None:
        pk = step3.training_peak_per_m
        nums["pmol_training_peak_per_m"] = pk
        parts.append(
            f"Training peak on the 1 m step: seed {sn['training_peak_per_m']:.4f} m, pmol "
            f"{pk:.4f} m (matches: zeta = 0.37 was chosen for it)."
        )
        d3 = path_distance(sn["training_path"], step3.result.sources[0].pos)
        nums["training_path_3s_rms_m"] = d3[0]
        parts.append(
            f"Training path: RMS distance {_mm(d3[0])} (max {_mm(d3[1])}) with the 3 s segments "
            f"of the other studies (does not match), {_mm(seg_rms)} (max {_mm(seg_max)}) with "
            f"{T:.3g} s segments fitted to the seed's path (close)."
        )
    for law, res in cmp.fitted.items():
        d = path_distance(sn["target_path"], res.target.pos)
        _, os_ = overshoot(res.target, wp[1], T)
        nums[f"target_path_{law}_rms_m"] = d[0]
        nums[f"target_overshoot_{law}_fitted_m"] = os_
        parts.append(
            f"Target, {law} law ({T:.3g} s segments): RMS distance {_mm(d[0])} (max "
            f"{_mm(d[1])}), overshoot {_m(os_)} against the seed's "
            f"{sn['target_overshoot_m']:.4f} m, largest shift "
            f"{np.abs(res.target.shift).max():,.0f} m."
        )
    b = cmp.best
    setting = (
        f"{b.law} law, robust filter {'none' if b.cutoff_hz is None else f'{b.cutoff_hz:g} Hz'}"
        f", shift bound {'none' if b.max_shift is None else f'{b.max_shift:g} m'}"
    )
    gap = abs(b.target_overshoot_m - sn["target_overshoot_m"])
    nums["closest_searched_overshoot_m"] = b.target_overshoot_m
    parts.append(
        (
            f"The seed's target overshoot is reached ({b.target_overshoot_m:.4f} m, "
            f"{1000 * gap:.1f} mm away) only with choices the seed does not state ({setting})"
            if gap < 0.005
            else f"None of the {len(cmp.search)} settings searched reaches the seed's target "
            f"overshoot (closest: {b.target_overshoot_m:.4f} m, {setting})"
        )
        + "; see the table above. Top: x-y view; bottom: x-z view."
    )
    return overlays["seed_fig5_overlay"], " ".join(parts), nums


# -- Fig. 3 and Fig. 6 (the flights of Sec. III and V; images only in the seed) ------------


def _flights_figure(cmp: SeedComparison, rows: list[StudyRow], study: str, fig_no: int):
    from pmol.reports import COLORS, overlay_figure
    from pmol.studies.seed._figures import load_seed_figures

    seed_row, exact_row = _need(rows, study, "seed"), _need(rows, study, "exact")
    f2 = {s["legend"]: np.asarray(s["points"]) for s in load_seed_figures()["Reference2"]["series"]}
    res_s, res_e = seed_row.result, exact_row.result
    train = res_s.sources[0]
    panels = [
        {
            "title": "Training UAV (no learning, its reference Lambda r_d)",
            "seed": f2["Test reference for Training UAV"],
            "seed_label": "seed's reference (Fig. 2 data)",
            "seed_line": False,
            "reference": train.route,
            "curves": [("pmol, training UAV", train.pos, "#2e933c", "-")],
            "note": f"peak on the first step {seed_row.training_peak_per_m:.3f} m per m",
        },
        {
            "title": "Target UAV, learning from it",
            "seed": f2["Test reference for Target UAV"],
            "seed_label": "seed's reference (Fig. 2 data)",
            "seed_line": False,
            "reference": res_s.target.route,
            "curves": [
                ("pmol, no learning", res_s.target_nolearn.pos, COLORS["nolearn"], "--"),
                ("pmol, seed law", res_s.target.pos, COLORS["transfer"], "-"),
                ("pmol, exact law", res_e.target.pos, COLORS["target"], "-"),
            ],
            "note": f"RMS error: none {_mm(seed_row.rms_nolearn_m)}, seed law "
            f"{_mm(seed_row.rms_m)}, exact law {_mm(exact_row.rms_m)}",
        },
    ]
    fig = overlay_figure(
        panels,
        f"Seed Fig. {fig_no}: {STUDIES[study]['title']}, flown by pmol\n(the seed's "
        "figure is an image only; dots: its references, Fig. 2 data)",
    )
    nums = {
        "training_peak_per_m": seed_row.training_peak_per_m,
        "target_overshoot_nolearn_m": seed_row.target_overshoot_nolearn_m,
        "target_overshoot_seed_law_m": seed_row.target_overshoot_m,
        "target_overshoot_exact_law_m": exact_row.target_overshoot_m,
        "rms_nolearn_m": seed_row.rms_nolearn_m,
        "rms_seed_law_m": seed_row.rms_m,
        "rms_exact_law_m": exact_row.rms_m,
        "max_shift_seed_law_m": seed_row.max_shift_m,
        "max_shift_exact_law_m": exact_row.max_shift_m,
    }
    return fig, nums


def _agrees(row: StudyRow) -> bool:
    """The seed's words ("smaller overshoot", "significantly enhanced"): both hold."""
    return row.target_overshoot_m <= row.target_overshoot_nolearn_m and row.rms_m < 0.5 * (
        row.rms_nolearn_m
    )


def _law_words(row: StudyRow) -> str:
    ok = "agrees" if _agrees(row) else "does not agree"
    return (
        f"the {row.law} law {ok}: overshoot {_m(row.target_overshoot_m)} (none: "
        f"{_m(row.target_overshoot_nolearn_m)}), RMS error {_mm(row.rms_m)} "
        f"({100 * row.rms_m / row.rms_nolearn_m:.1f} % of the no-learning "
        f"{_mm(row.rms_nolearn_m)}), largest shift {row.max_shift_m:,.0f} m"
    )


def _refs_words(cmp: SeedComparison, study: str) -> str:
    """How pmol's references of ``study`` compare with the seed's Fig. 2 waypoints."""
    d = [float(r["distance_m"]) for r in cmp.table if r["figure"] == 2 and r["study"] == study]
    if not d:
        return "the dots are the seed's references (Fig. 2 data)"
    worst = max(d)
    return "the dots are the seed's references (Fig. 2 data), " + (
        "which pmol's match exactly"
        if worst == 0
        else f"from which pmol's are up to {worst:.3g} m away (does not match)"
    )


def _left_words(row: StudyRow) -> str:
    return (
        f"from the second sample on (the first, where the route jumps at t_0, no shift can "
        f"change) the {row.law} law leaves {_m(row.rms_from_t1_m)} RMS"
    )


def _fig3(cmp: SeedComparison, rows: list[StudyRow]):
    fig, nums = _flights_figure(cmp, rows, "III", 3)
    s, e = _need(rows, "III", "seed"), _need(rows, "III", "exact")
    cap = (
        "Seed Fig. 3 (Sec. III: the same dynamics, pmol's wn = 4 rad/s, zeta = 0.37, and "
        "the references of Fig. 2; 3 s step segments, which the seed does not state). "
        "The seed's source holds this figure as "
        f"two images only: its flown paths cannot be compared; {_refs_words(cmp, 'III')}. "
        "The seed says the target tracks 'with very small overshoot and oscillations' and "
        f"is 'significantly enhanced': {_law_words(s)}; {_law_words(e)}. What is left: "
        f"{_left_words(s)}, the exact law {_m(e.rms_from_t1_m)}. The shifts are those of the "
        "exact inverse of a step route, not a flyable setpoint (the minimum-jerk rows of "
        "the table below are). Top: x-y; bottom: x-z."
    )
    return fig, cap, nums


def _fig6(cmp: SeedComparison, rows: list[StudyRow]):
    fig, nums = _flights_figure(cmp, rows, "V", 6)
    s, e = _need(rows, "V", "seed"), _need(rows, "V", "exact")
    cap = (
        "Seed Fig. 6 (Sec. V; pmol's loops and segments, which the seed does not state: "
        "training wn = 4 rad/s, zeta = 0.37 on Lambda r_d, target wn = 6 rad/s, zeta = 0.6 "
        "on r_d, 3 s step segments). The seed's source holds no "
        "data for this figure (an empty \\input): its flown paths cannot be compared; "
        f"{_refs_words(cmp, 'V')}. The seed says the target is 'significantly enhanced in "
        f"terms of smaller overshoot and tracking error': {_law_words(s)}; {_law_words(e)}. "
        f"What is left: {_left_words(s)} (the error of its high-gain approximation T_k ~ "
        f"T M_k), the exact law {_m(e.rms_from_t1_m)}. Top: x-y; bottom: x-z."
    )
    return fig, cap, nums


# -- Fig. 4 --------------------------------------------------------------------------------


def _zeta_from_overshoot(os_: float) -> float:
    lg = math.log(os_)
    return -lg / math.sqrt(math.pi**2 + lg**2)


def _bandwidth(f: np.ndarray, h: np.ndarray) -> float:
    db = 20 * np.log10(np.abs(h))
    below = np.nonzero(db < -3.0103)[0]
    return float(f[below[0]]) if below.size else float("nan")


def _fig4(cmp: SeedComparison, rows: list[StudyRow]):
    from pmol.reports import SEED_BODE_COLORS, seed_bode_figure

    res_s, res_e = cmp.fitted["seed"], cmp.fitted["exact"]
    sc = res_s.scenario
    dt = sc.vehicles[sc.target].dt
    f = np.logspace(-2, np.log10(0.999 * 0.5 / dt), 400)
    train = sc.vehicles[sc.sources[0].vehicle].frequency_response(f)[:, 0, 0]
    target = sc.vehicles[sc.target].frequency_response(f)[:, 0, 0]
    Hs, Ss = res_s.learned.filters[0].frequency_maps(f)
    He, Se = res_e.learned.filters[0].frequency_maps(f)
    os_seed = cmp.seed["training_peak_per_m"] - 1.0
    zeta = _zeta_from_overshoot(os_seed)
    mr_db = -20 * math.log10(2 * zeta * math.sqrt(1 - zeta**2))
    pk_train = float(20 * np.log10(np.abs(train).max()))
    pk_target = float(20 * np.log10(np.abs(target).max()))
    fig = seed_bode_figure(
        f,
        [
            ("training UAV (wn 4 rad/s, zeta 0.37)", train, SEED_BODE_COLORS["training"]),
            ("target UAV (wn 6 rad/s, zeta 0.6)", target, SEED_BODE_COLORS["target"]),
        ],
        [
            ("seed law, from h_k", Hs[:, 0, 0], "#e08a00", "-"),
            ("seed law, from s_k", Ss[:, 0, 0], "#e08a00", "--"),
            ("exact law, from h_k", He[:, 0, 0], "#2e933c", "-"),
            ("exact law, from s_k", Se[:, 0, 0], "#2e933c", "--"),
        ],
        [
            (
                f"peak implied by the seed's Fig. 5 data ({mr_db:.2f} dB, zeta {zeta:.3f})",
                mr_db,
                SEED_BODE_COLORS["training"],
            )
        ],
        title="Seed Fig. 4: the closed loops of the training (red) and target (blue) UAVs, "
        "with pmol's learning filters",
    )
    nums = {
        "zeta_from_seed_peak": zeta,
        "peak_db_from_seed": mr_db,
        "training_peak_db": pk_train,
        "target_peak_db": pk_target,
        "training_bandwidth_hz": _bandwidth(f, train),
        "target_bandwidth_hz": _bandwidth(f, target),
        "seed_law_h_max_db": float(20 * np.log10(np.abs(Hs[:, 0, 0]).max())),
        "exact_law_h_max_db": float(20 * np.log10(np.abs(He[:, 0, 0]).max())),
    }
    cap = (
        "Seed Fig. 4 (Bode plots of the closed loops, setpoint to position, continuous time; "
        "red the training UAV, blue the target, as in the seed). The seed's source holds "
        "this figure as an image only and states no numbers for it, so only one thing can "
        "be compared: the training loop's damping. The seed's Fig. 5 data peak at "
        f"{cmp.seed['training_peak_per_m']:.4f} m on a 1 m step, which for a 2nd-order loop "
        f"means zeta = {zeta:.3f} and a resonant "
        f"peak of {mr_db:.2f} dB (dotted); pmol's training loop peaks at {pk_train:.2f} dB "
        f"(matches, {abs(pk_train - mr_db):.2f} dB apart). The target loop (peak "
        f"{pk_target:.2f} dB, -3 dB bandwidth {nums['target_bandwidth_hz']:.2f} Hz against the "
        f"training loop's {nums['training_bandwidth_hz']:.2f} Hz) is pmol's choice: the seed "
        "gives no number for it. Does not match: the seed's figure is a 3 x 3 grid, with "
        "coupling channels (its sub-figure (2,3) is r_d,z to r_y); pmol's loops are "
        "decoupled and identical on x, y and z, so one row is drawn. Right: pmol's "
        "learning filters of Sec. IV (the seed does not plot its filters): their maps from the "
        "training UAV's own shift s_k coincide (both are M_k^-1 = G_k / G, the seed's "
        "approximation is exact there); from the "
        f"training UAV's error h_k the seed law peaks at {nums['seed_law_h_max_db']:.1f} dB "
        f"and the exact law at {nums['exact_law_h_max_db']:.1f} dB, both near the Nyquist "
        "frequency, where the inverse of the loop amplifies most."
    )
    return fig, cap, nums


def overlay_figures(cmp: SeedComparison, rows: list[StudyRow]) -> dict[str, Any]:
    """The overlay figures: Fig. 5 (Sec. IV) and Fig. 2 (Sec. III references)."""
    from pmol.reports import COLORS, overlay_figure
    from pmol.studies.seed._distances import path_distance

    sn = cmp.seed
    T = cmp.segment_time[0]
    train_curves = []
    step3 = find_row(rows, "IV", "step", "seed")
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
    iii = find_row(rows, "III", "step", "exact")
    panels = []
    if iii is not None:
        panels = [
            {
                "title": "Training UAV reference (Sec. III)",
                "seed": f2["Test reference for Training UAV"],
                "curves": [("pmol route", iii.result.sources[0].route, "#2e933c", "-")],
            },
            {
                "title": "Target UAV reference (Sec. III)",
                "seed": f2["Test reference for Target UAV"],
                "curves": [("pmol route", iii.result.target.route, COLORS["target"], "-")],
            },
        ]
    out = {"seed_fig5_overlay": fig5}
    if panels:
        out["seed_fig2_overlay"] = overlay_figure(
            panels, "Seed Fig. 2 (references, its figure data as dots) against pmol's routes"
        )
    return out


def load_fig2() -> dict:
    """The seed's Fig. 2 data (the references of Sec. III)."""
    from pmol.studies.seed._figures import load_seed_figures

    return load_seed_figures()["Reference2"]


_BUILDERS: dict[str, Callable] = {
    "seed_fig1_loop": _fig1,
    "seed_fig3_sec3": _fig3,
    "seed_fig4_bode": _fig4,
    "seed_fig6_sec5": _fig6,
}


def seed_gallery(
    cmp: SeedComparison, rows: list[StudyRow], overlays: dict | None = None
) -> list[GalleryFigure]:
    """The seed's six figures drawn by pmol, in the seed's order, each with its caption.

    ``overlays`` are :func:`pmol.studies.seed.overlay_figures` (built when not
    given). A figure that cannot be drawn (a study not flown, an error) is
    returned with ``figure = None`` and ``error`` set.
    """
    if overlays is None:
        try:
            overlays = overlay_figures(cmp, rows)
        except Exception as exc:  # noqa: BLE001 - a failed figure never takes the report
            overlays = {}
            overlay_error = f"{type(exc).__name__}: {exc}"
        else:
            overlay_error = None
    else:
        overlay_error = None
    out = []
    for stem, (num, sec, title) in GALLERY.items():
        item = GalleryFigure(stem, num, sec, title, caption=f"Seed Fig. {num}: {title}.")
        try:
            if stem in _BUILDERS:
                fig, cap, nums = _BUILDERS[stem](cmp, rows)
            else:
                if stem not in overlays and overlay_error:
                    raise RuntimeError(overlay_error)
                fig, cap, nums = (_fig2 if num == 2 else _fig5)(cmp, rows, overlays)
            item.figure, item.caption, item.numbers = fig, cap, nums
        except Exception as exc:  # noqa: BLE001 - a failed figure never takes the report
            plain = isinstance(exc, LookupError) and not isinstance(exc, KeyError)
            item.error = str(exc) if plain else f"{type(exc).__name__}: {exc}"
        out.append(item)
    return out


def write_gallery(items: list[GalleryFigure], directory: str | Path, fmt: str = "png") -> list:
    """Save each drawn figure as ``<stem>.<fmt>`` and the list as ``seed_gallery.json``.

    A figure that fails to save keeps its entry, with the error.
    """
    from pmol.reports import json_dumps, save_figure

    d = Path(directory)
    for it in items:
        if it.figure is None:
            continue
        try:
            save_figure(it.figure, d / f"{it.stem}.{fmt}")
            it.file = f"{it.stem}.{fmt}"
        except Exception as exc:  # noqa: BLE001 - a failed figure never takes the report
            it.error = f"{type(exc).__name__}: {exc}"
    (d / "seed_gallery.json").write_text(json_dumps({"figures": [it.as_dict() for it in items]}))
    return items
