"""``pmol demo [--out DIR]``: the seed's unified study, built in."""

from __future__ import annotations

import argparse

from pmol.cli._args import add_output, add_quiet
from pmol.cli._common import add_format_argument, fly_and_write
from pmol.scenario import builtin_names, builtin_text, load_builtin

COMMAND = "demo"
HELP = "Run a built-in scenario (default: the seed's unified study) and write its outputs"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_output(p, kind="dir", default="pmol-demo", metavar="DIR", help="Output directory")
    p.add_argument(
        "--scenario",
        default="seed_unified",
        choices=builtin_names(),
        help="Built-in scenario",
    )
    p.add_argument("--no-figures", action="store_true", help="Skip the figures")
    add_format_argument(p)
    add_quiet(p)
    p.add_argument(
        "--print-scenario",
        action="store_true",
        help="Print the scenario file and exit (a starting point for your own)",
    )


def writes(args: argparse.Namespace) -> bool:
    """``--print-scenario`` writes nothing (so ``--out`` is not checked)."""
    return not args.print_scenario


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
        overwrite=args.overwrite,
        quiet=args.quiet,
    )
