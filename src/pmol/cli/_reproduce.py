"""``pmol reproduce [--out DIR]``: the seed's three studies against its own figure data."""

from __future__ import annotations

import argparse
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
HELP = "Run the seed's three numerical studies and compare them with the seed's figure data"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_output(p, kind="dir", default="pmol-reproduce", metavar="DIR", help="Output directory")
    p.add_argument("--no-figures", action="store_true", help="Skip the figures")
    add_format_argument(p)


def run(args: argparse.Namespace) -> int:
    rows = reproduce_seed()
    cmp = compare_with_seed(rows)
    write_reproduction(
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
    print(f"wrote {Path(args.out) / 'report.html'}, reproduce.md and one directory per study")
    return 0
