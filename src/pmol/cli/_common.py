"""Shared pieces of the sub-commands."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from pmol.progress import cli_progress
from pmol.reports import write_run
from pmol.scenario import Scenario, run_scenario


def add_format_argument(p: argparse.ArgumentParser) -> None:
    """``--format png|svg|pdf`` for the commands that write figures."""
    p.add_argument(
        "--format",
        dest="fig_format",
        choices=("png", "svg", "pdf"),
        default="png",
        help="Figure format: png, svg or pdf (vector, for papers; a pdf "
        "figure gets a png beside it for the HTML report)",
    )


def fly_and_write(
    sc: Scenario,
    out: str | Path,
    *,
    figures: bool = True,
    scenario_text: str | None = None,
    records: bool = False,
    fmt: str = "png",
    guard: str = "refuse",
    overwrite: bool = False,
    quiet: bool = False,
) -> int:
    """Run ``sc``, write its files (and ``report.html``) into ``out``, print the summary.

    With ILC trials, every trial is appended to ``out.trials.jsonl`` as soon as it ends
    (:class:`pmol.ilc.TrialsFile`), moved to ``out/trials.jsonl`` when the run succeeds.

    A progress line is drawn on stderr while it runs, when stderr is a terminal
    and not ``quiet``.
    """
    progress = cli_progress(quiet)
    # every ILC trial is appended here as it ends (kept there if the run fails; moved into
    # DIR as trials.jsonl when it succeeds)
    trials = Path(str(out).rstrip("/\\") + ".trials.jsonl") if sc.iterations.trials else None
    try:
        result = run_scenario(sc, guard=guard, progress=progress, trials_file=trials)
    finally:
        if progress is not None:
            progress.close()
    extra = {"scenario.toml": scenario_text} if scenario_text else None
    write_run(
        result, out, figures=figures, extra=extra, records=records, fmt=fmt, overwrite=overwrite
    )
    if trials is not None and trials.exists():
        os.replace(trials, Path(out) / "trials.jsonl")
    print(f"pmol: scenario {sc.name!r}, {result.target.n_samples} samples at dt = {sc.dt} s")
    print(result.summary())
    print(
        f"wrote {Path(out) / 'report.html'}, metrics.json, series.csv"
        + (" and figures" if figures else "")
    )
    return 0
