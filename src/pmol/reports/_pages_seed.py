"""The report page of ``pmol reproduce``: the seed's studies, and pmol against its figure data.

Built from the folder's files alone: ``reproduce.json`` (one row per study,
route shape and law), ``seed_comparison.json`` (distances, verdicts, the search
of the seed's unstated choices), the overlay figures and the study folders
(each with its own ``report.html``, linked), and ``seed_gallery.json``: the seed's six
figures with their captions (a figure that failed to draw, or whose file is missing,
gets a placeholder and a warning; the page is built all the same).
"""

from __future__ import annotations

from html import escape
from pathlib import Path
from typing import Any

from pmol.reports._html import Report, figure_files, load_json

_CAPTIONS = {
    "seed_fig5_overlay": "The seed's Fig. 5 (Sec. IV): its plotted paths (black dots: the "
    "points its figure file holds) against pmol's flights, top view (x-y) and side view (x-z).",
    "seed_fig2_overlay": "The seed's Fig. 2 (Sec. III references) against pmol's routes.",
}


def _e(v: Any) -> str:
    return escape(str(v))


def _fmt(v: Any) -> Any:
    return "-" if v is None else v


def reproduce_report(directory: str | Path) -> Report:
    """The page of a ``pmol reproduce`` folder."""
    d = Path(directory)
    rows = load_json(d / "reproduce.json")
    cmp = load_json(d / "seed_comparison.json") if (d / "seed_comparison.json").exists() else None
    rep = Report(
        "The seed's studies, reproduced",
        question=(
            "Does pmol reproduce what the seed (Zheng, Chen, Liang, DSCC 2019) shows for "
            "learning across scenarios (Sec. III), across vehicles (Sec. IV) and both (Sec. V), "
            "and where it does not, why?"
        ),
    )
    warnings = []
    _comparison_warnings(cmp, rep, rows, warnings)
    for r in rows:
        if r["shape"] == "step" and r["max_shift_m"] > 100:
            warnings.append(
                f"Sec. {r['study']}, step route, {r['law']} law: the shift reaches "
                f"{r['max_shift_m']:,.0f} m, alternating sample to sample. A step cannot be "
                "tracked; this is the exact inverse of the seed's sharp route, not a flyable "
                "setpoint (the minimum-jerk rows are)."
            )

    _seed_section(cmp, d, rep)
    _gallery_section(d, rep, warnings)
    rep.warnings(warnings)

    _studies_section(d, rep, rows)
    return rep


def _comparison_warnings(cmp, rep, rows, warnings):
    """The summary of the comparison with the seed, as the page's first warnings."""
    if cmp is not None:
        t = cmp["table"]
        n_match = sum(r["verdict"] == "matches" for r in t)
        n_close = sum(r["verdict"] == "close" for r in t)
        n_no = sum(r["verdict"] == "does not match" for r in t)
        best = cmp["best"]
        iv = {r["law"]: r for r in rows if r["study"] == "IV" and r["shape"] == "step"}
        laws = "; ".join(
            f"the {law} law gives {r['target_overshoot_m']:.3g} m (largest shift "
            f"{r['max_shift_m']:,.0f} m)"
            for law, r in iv.items()
        )
        gap = abs(best["target_overshoot_m"] - cmp["seed"]["target_overshoot_m"])
        cut = "none" if best["cutoff_hz"] is None else f"{best['cutoff_hz']:g} Hz"
        bound = "none" if best["max_shift"] is None else f"{best['max_shift']:g} m"
        setting = (
            f"{best['law']} law, robust filter {cut}, shift bound {bound}, lead {best['lead']}"
        )
        unstated = (
            " and ".join(
                w
                for w, on in (
                    ("a robust filter", best["cutoff_hz"] is not None),
                    ("a shift bound", best["max_shift"] is not None),
                    (f"a lead of {best['lead']} samples", best["lead"] != 1),
                )
                if on
            )
            or "choices"
        )
        closest = (
            f"the closest of {len(cmp['search'])} settings of its unstated choices ({setting}) "
            f"gives {best['target_overshoot_m']:.3g} m with shifts up to "
            f"{best['max_abs_shift_m']:.3g} m"
        )
        rep.set_answer(
            f"Of {len(t)} comparisons with the seed's figure data, {n_match} match, {n_close} "
            f"are close and {n_no} do not; the rest have no data in the seed's source. The "
            "references match exactly. The seed's target overshoot "
            f"({cmp['seed']['target_overshoot_m']:.4f} m) is not what either law gives as the "
            "seed states it"
            + (f" (on the 3 s step route {laws})" if laws else "")
            + f"; {closest}"
            + (
                f" ({100 * best['rms_ratio']:.0f} % of the no-learning RMS error): the number is "
                f"reached, with {unstated} the seed does not state; see the table for "
                "what the other settings near it do to the whole flight."
                if gap < 0.005
                else ", so the seed's figure is not reproduced."
            )
        )
        rep.headline(
            [
                ("seed target overshoot", f"{cmp['seed']['target_overshoot_m']:.4f} m"),
                ("closest pmol setting", f"{best['target_overshoot_m']:.3g} m"),
                ("fitted segment time", f"{cmp['segment_time_s']:.3g} s"),
                ("comparisons matching", f"{n_match} of {len(t)}"),
            ]
        )
        for r in t:
            if r["verdict"] == "does not match":
                warnings.append(f"Sec. {r['study']}, Fig. {r['figure']}, {r['what']}: {r['why']}")


def _seed_section(cmp, d, rep):
    """The seed's numbers against pmol's, and the search of its unstated choices."""
    if cmp is not None:
        sec = rep.section("Seed against pmol")
        sec.paragraph(cmp["distance"] + "; for single numbers, the absolute difference.")
        sec.table(
            ["study", "fig.", "what", "seed", "pmol", "distance (m)", "verdict", "why"],
            [
                [
                    r["study"],
                    r["figure"],
                    r["what"],
                    _fmt(r["seed"]),
                    _fmt(r["pmol"]),
                    _fmt(r["distance_m"]),
                    r["verdict"],
                    r["why"],
                ]
                for r in cmp["table"]
            ],
            digits=3,
        )
        if not (d / "seed_gallery.json").exists():  # a folder written before the gallery
            figs = figure_files(d)
            for stem, cap in _CAPTIONS.items():
                if stem in figs:
                    sec.figure(figs[stem], cap)
        sec.subheading("The seed's unstated choices, searched")
        search = sorted(
            cmp["search"],
            key=lambda p: abs(p["target_overshoot_m"] - cmp["seed"]["target_overshoot_m"]),
        )
        sec.paragraph(
            f"Sec. IV step study with the fitted segment time ({cmp['segment_time_s']:.3g} s); "
            f"the ten settings closest to the seed's target overshoot of "
            f"{cmp['seed']['target_overshoot_m']:.4f} m, of {len(search)} tried."
        )
        sec.table(
            [
                "law",
                "robust filter (Hz)",
                "shift bound (m)",
                "lead (samples)",
                "target overshoot (m)",
                "target path RMS distance (m)",
                "RMS / no learning",
                "largest shift (m)",
            ],
            [
                [
                    p["law"],
                    _fmt(p["cutoff_hz"]),
                    _fmt(p["max_shift"]),
                    p["lead"],
                    p["target_overshoot_m"],
                    p["target_path_rms_m"],
                    p["rms_ratio"],
                    p["max_abs_shift_m"],
                ]
                for p in search[:10]
            ],
            digits=3,
        )


def _studies_section(d, rep, rows):
    """The table of every study flown, with links to its folders."""
    sec = rep.section("Studies")
    sec.paragraph(
        "Each study flown with the seed's law and the exact law, on the seed's step routes "
        "(3 s per segment) and on minimum-jerk routes through the same waypoints. Overshoot "
        "is measured on the first step."
    )
    sec.table(
        [
            "study",
            "route",
            "law",
            "training peak (m per m)",
            "target overshoot, no learning (m)",
            "target overshoot, learning (m)",
            "target RMS, no learning (m)",
            "target RMS, learning (m)",
            "largest shift (m)",
            "convergence",
            "report",
        ],
        [
            [
                r["study"],
                r["shape"],
                r["law"],
                r["training_peak_per_m"],
                r["target_overshoot_nolearn_m"],
                r["target_overshoot_m"],
                r["rms_nolearn_m"],
                r["rms_m"],
                r["max_shift_m"],
                r["convergence"],
                f"{r['study']}-{r['shape']}-{r['law']}/report.html",
            ]
            for r in rows
        ],
        digits=3,
    )
    links = [
        f"{r['study']}-{r['shape']}-{r['law']}"
        for r in rows
        if (d / f"{r['study']}-{r['shape']}-{r['law']}" / "report.html").exists()
    ]
    if links:
        sec.html(
            "<p>Reports of the studies: "
            + ", ".join(f'<a href="{n}/report.html">{n}</a>' for n in links)
            + ".</p>"
        )


def _gallery_section(d: Path, rep: Report, warnings: list[str]) -> None:
    """The seed's six figures, in its order, each with its caption or a placeholder."""
    path = d / "seed_gallery.json"
    if not path.exists():
        return
    try:
        items = load_json(path)["figures"]
    except Exception as exc:  # noqa: BLE001 - a bad index never takes the page
        warnings.append(f"seed_gallery.json could not be read ({exc}): no seed figures shown")
        return
    figs = figure_files(d)
    sec = rep.section("The seed's figures")
    drawn = sum(1 for it in items if it.get("stem") in figs and not it.get("error"))
    sec.paragraph(
        f"The seed has {len(items)} figures; {drawn} are drawn here, each beside the seed's "
        "own data where its source holds them (Figs. 2 and 5: the points of its figure "
        "files; Figs. 3 and 6: the references of Fig. 2; Fig. 4: the damping its Fig. 5 "
        "data imply). Each caption says what matches and what does not."
    )
    for it in items:
        sec.subheading(f"Fig. {it.get('figure')}: {it.get('title', '')}")
        stem = it.get("stem", "")
        err = it.get("error")
        if stem in figs and not err:
            try:
                sec.figure(figs[stem], it.get("caption"))
                continue
            except Exception as exc:  # noqa: BLE001 - an unreadable file: a placeholder
                err = f"{type(exc).__name__}: {exc}"
        why = err or f"its file {stem}.* is missing from the folder"
        warnings.append(f"Seed Fig. {it.get('figure')} ({it.get('title', '')}) not drawn: {why}")
        sec.html(
            '<div class="placeholder" role="img" style="border:1px dashed #999;'
            'padding:1.5em;color:#555;text-align:center">'
            f"Seed Fig. {_e(it.get('figure'))} could not be drawn: {_e(why)}</div>"
        )
        if it.get("caption"):
            sec.paragraph(it["caption"])
