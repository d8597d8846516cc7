"""The seed's reproduction written out: its Markdown tables, overlay figures and folder.

:func:`comparison_table` and :func:`seed_table` are the two tables of
``reproduce.md``; :func:`write_reproduction` writes the whole output folder and its report.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pmol.studies.seed._compare import SeedComparison
from pmol.studies.seed._gallery import GalleryFigure, seed_gallery, write_gallery
from pmol.studies.seed._studies import (
    SEED_TARGET_OVERSHOOT,
    SEED_TRAINING_PEAK,
    StudyRow,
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


def gallery_markdown(items: list[GalleryFigure]) -> str:
    """The seed's figures as Markdown: each image (or why it is missing) and its caption."""
    lines = []
    for it in items:
        lines.append(f"### Fig. {it.figure_number}: {it.title}\n")
        if it.file and not it.error:
            lines.append(f"![Seed Fig. {it.figure_number}]({it.file})\n")
        else:
            lines.append(f"*Not drawn: {it.error or 'no file'}.*\n")
        lines.append(it.caption + "\n")
    return "\n".join(lines)


def write_reproduction(
    rows: list[StudyRow],
    out: str | Path,
    figures: bool = True,
    comparison: SeedComparison | None = None,
    fmt: str = "png",
    overwrite: bool = False,
) -> list[GalleryFigure]:
    """Write the study folders, the comparison with the seed, the figures and the report.

    Returns the seed's figures (:func:`pmol.studies.seed.seed_gallery`; empty
    without ``comparison`` or ``figures``), each with its file or its error.

    Files: ``reproduce.md`` (both tables), ``reproduce.json`` (the study rows),
    ``seed_comparison.json``, the seed's six figures (``seed_fig1_loop`` to
    ``seed_fig6_sec5``, see :func:`pmol.studies.seed.seed_gallery`) and
    ``seed_gallery.json`` (their captions), ``report.html``, and one run folder per study (figures
    for the step routes).
    """
    from pmol.io import staged_directory
    from pmol.reports import json_dumps, write_run

    out = Path(out)
    gallery: list[GalleryFigure] = []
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
                gallery = write_gallery(seed_gallery(comparison, rows), stage, fmt=fmt)
                md += "\n## The seed's figures\n\n" + gallery_markdown(gallery)
        (stage / "reproduce.md").write_text(md)
        (stage / "reproduce.json").write_text(json_dumps([r.as_dict() for r in rows]))
        from pmol.reports import write_report

        write_report(stage)
    return gallery
