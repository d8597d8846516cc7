"""``pmol run SCENARIO.toml --out DIR``."""

from __future__ import annotations

import argparse
from pathlib import Path

from pmol.cli._args import add_input, add_output, add_quiet
from pmol.cli._common import add_format_argument, fly_and_write
from pmol.scenario import load_scenario

COMMAND = "run"
HELP = "Fly a scenario file (sources, learning, target) and write metrics, series and figures"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_input(p, "scenario", metavar="SCENARIO.toml", help="Scenario file (TOML)")
    add_output(p, kind="dir", required=True, metavar="DIR", help="Output directory")
    p.add_argument("--no-figures", action="store_true", help="Skip the figures")
    add_format_argument(p)
    add_quiet(p)
    p.add_argument(
        "--records",
        action="store_true",
        help="Also write every flight as a flight record (DIR/records/*.csv)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="Fly a learned shift as learned, with a warning where it fails the flyability "
        "guard (its predicted flight breaks the vehicle's envelope, it chatters, exceeds "
        "max_shift or makes the predicted error worse); without it such a shift flies its "
        "constrained optimum",
    )


def run(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario)
    text = Path(args.scenario).read_text()
    return fly_and_write(
        sc,
        args.out,
        figures=not args.no_figures,
        fmt=args.fig_format,
        scenario_text=text,
        records=args.records,
        guard="warn" if args.force else "refuse",
        overwrite=args.overwrite,
        quiet=args.quiet,
    )
