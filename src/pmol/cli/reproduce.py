"""``pmol reproduce [--out DIR]``: the seed's three studies against its figure data."""

from __future__ import annotations

import argparse
from pathlib import Path

from pmol.cli._args import add_output
from pmol.studies.reproduce import comparison_table, reproduce_seed, write_reproduction

COMMAND = "reproduce"
HELP = "Run the seed's three numerical studies and compare with what the seed reports"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_output(p, kind="dir", default="pmol-reproduce", metavar="DIR", help="Output directory")
    p.add_argument("--no-figures", action="store_true", help="Skip the PNG figures")


def run(args: argparse.Namespace) -> int:
    rows = reproduce_seed()
    write_reproduction(rows, args.out, figures=not args.no_figures, overwrite=args.overwrite)
    print(comparison_table(rows), end="")
    print(f"wrote {Path(args.out) / 'reproduce.md'} and one directory per study")
    return 0
