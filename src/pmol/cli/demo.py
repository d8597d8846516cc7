"""``pmol demo [--out DIR]``: the seed's unified study, built in."""

from __future__ import annotations

import argparse

from pmol.cli._common import add_format_argument, fly_and_write
from pmol.scenario.builtin import builtin_names, builtin_text, load_builtin

COMMAND = "demo"
HELP = "run a built-in scenario (default: the seed's unified study) and write its report"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="pmol-demo", help="output directory (default: pmol-demo)")
    p.add_argument(
        "--scenario",
        default="seed_unified",
        choices=builtin_names(),
        help="built-in scenario (default: seed_unified)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    add_format_argument(p)
    p.add_argument(
        "--print-scenario",
        action="store_true",
        help="print the scenario file and exit (a starting point for your own)",
    )


def run(args: argparse.Namespace) -> int:
    if args.print_scenario:
        print(builtin_text(args.scenario), end="")
        return 0
    sc = load_builtin(args.scenario)
    return fly_and_write(
        sc,
        args.out,
        figures=not args.no_figures,
        fmt=args.fig_format,
        scenario_text=builtin_text(args.scenario),
    )
