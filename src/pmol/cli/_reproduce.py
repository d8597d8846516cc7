"""``pmol reproduce [--out DIR]``: the seed's three studies against its own figure data.

Writes every one of the seed's six figures (unless ``--no-figures``), each beside
the seed's data where it exists, with a caption of what matches; a figure that
fails is a warning (and a placeholder in ``report.html``), never an error.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pmol.cli._args import add_output
from pmol.cli._common import add_format_argument
from pmol.studies.seed import (
    compare_with_seed,
    comparison_table,
    reproduce_seed,
    seed_table,
    write_reproduction,
)

COMMAND = "reproduce"
HELP = (
    "Run the seed's three numerical studies, compare them with the seed's figure data and "
    "draw all six of its figures"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_output(p, kind="dir", default="pmol-reproduce", metavar="DIR", help="Output directory")
    p.add_argument("--no-figures", action="store_true", help="Skip the figures")
    add_format_argument(p)


def run(args: argparse.Namespace) -> int:
    rows = reproduce_seed()
    cmp = compare_with_seed(rows)
    gallery = write_reproduction(
        rows,
        args.out,
        figures=not args.no_figures,
        comparison=cmp,
        fmt=args.fig_format,
        overwrite=args.overwrite,
    )
    print(comparison_table(rows), end="")
    print()
    print(seed_table(cmp), end="")
    drawn = [g for g in gallery if g.file and not g.error]
    for g in gallery:
        if g.error:
            print(f"warning: seed Fig. {g.figure_number} not drawn: {g.error}", file=sys.stderr)
    if gallery:
        print(
            f"the seed's figures: {len(drawn)} of {len(gallery)} drawn "
            f"({', '.join(g.file for g in drawn)})"
        )
    print(f"wrote {Path(args.out) / 'report.html'}, reproduce.md and one directory per study")
    return 0
