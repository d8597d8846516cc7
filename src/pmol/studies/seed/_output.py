"""The seed's reproduction written out: its Markdown tables, overlay figures and folder.

:func:`comparison_table` and :func:`seed_table` are the two tables of
``reproduce.md``; :func:`overlay_figures` draws the seed's figure data over pmol's
curves; :func:`write_reproduction` writes the whole output folder and its report.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pmol.studies.seed._compare import SeedComparison
from pmol.studies.seed._studies import (
    SEED_TARGET_OVERSHOOT,
    SEED_TRAINING_PEAK,
    StudyRow,
    find_row,
)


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
    from pmol.io import staged_directory
    from pmol.reports import json_dumps, write_run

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
                from pmol.reports import save_figures

                save_figures(overlay_figures(comparison, rows), stage, fmt=fmt)
        (stage / "reproduce.md").write_text(md)
        (stage / "reproduce.json").write_text(json_dumps([r.as_dict() for r in rows]))
        from pmol.reports import write_report

        write_report(stage)
