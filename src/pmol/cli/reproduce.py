"""``pmol reproduce [--out DIR]``: the seed's three studies against its own figure data."""

from __future__ import annotations

import argparse
from pathlib import Path

from pmol.studies.reproduce import (
    compare_with_seed,
    comparison_table,
    reproduce_seed,
    seed_table,
    write_reproduction,
)

COMMAND = "reproduce"
HELP = "run the seed's three numerical studies and compare them with the seed's figure data"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--out", default="pmol-reproduce", help="output directory (default: pmol-reproduce)"
    )
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument(
        "--format",
        dest="fig_format",
        choices=("png", "svg", "pdf"),
        default="png",
        help="figure format: png (default), svg or pdf (a pdf figure gets a png beside it)",
    )


def run(args: argparse.Namespace) -> int:
    rows = reproduce_seed()
    cmp = compare_with_seed(rows)
    write_reproduction(
        rows, args.out, figures=not args.no_figures, comparison=cmp, fmt=args.fig_format
    )
    print(comparison_table(rows), end="")
    print()
    print(seed_table(cmp), end="")
    print(f"wrote {Path(args.out) / 'report.html'}, reproduce.md and one directory per study")
    return 0
