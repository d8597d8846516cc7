"""``pmol report PATH``: rebuild the HTML report of an output folder or file from its files."""

from __future__ import annotations

import argparse

COMMAND = "report"
HELP = "Rebuild report.html of an output folder (run, demo, reproduce) or file (identify, learn)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "path",
        metavar="PATH",
        help="Output folder (metrics.json or reproduce.json), MODEL.toml or SHIFT.csv",
    )


def run(args: argparse.Namespace) -> int:
    from pmol.reports import write_report

    path = write_report(args.path)
    print(f"wrote {path}")
    return 0
