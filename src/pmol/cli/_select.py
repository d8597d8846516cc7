"""``pmol select --scenario S.toml [--candidates C1.toml,C2.toml] [--top K] [--out DIR]``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import tomli_w

from pmol.cli._args import add_input, add_output, count
from pmol.errors import InputError
from pmol.io import staged_directory
from pmol.studies import select_sources
from pmol.validate import read_toml

COMMAND = "select"
HELP = "Rank candidate sources for a target from their models, before anyone flies"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_input(p, "--scenario", required=True, metavar="S.toml", help="The target's scenario (TOML)")
    p.add_argument(
        "--candidates",
        default=None,
        metavar="C1.toml,C2.toml",
        help="Comma-separated model files with [vehicles.NAME] tables (default: every "
        "vehicle of the scenario but the target)",
    )
    p.add_argument(
        "--top", type=count(1), default=3, help="How many of the best sources share the weights"
    )
    add_output(
        p,
        kind="dir",
        default=None,
        metavar="DIR",
        help="Write selection.json and selected.toml (the scenario with the proposed sources "
        "and weights) into this directory (default: print only)",
    )


def run(args: argparse.Namespace) -> int:
    data = read_toml(args.scenario)
    cands = None
    if args.candidates:
        cands = {}
        for path in [p for p in args.candidates.split(",") if p]:
            vehicles = read_toml(path).get("vehicles")
            if not isinstance(vehicles, dict) or not vehicles:
                raise InputError(f"--candidates {path}", "a file with [vehicles.NAME] tables")
            for name, table in vehicles.items():
                if name in cands:
                    raise InputError(f"--candidates {path}", "each vehicle name once", name)
                cands[name] = table
    sel = select_sources(data, cands, top=args.top, source_file=args.scenario)
    print(f"pmol select: sources for target {sel.target!r}, best first")
    print(sel.table())
    if args.out:
        out = Path(args.out)
        with staged_directory(out, overwrite=args.overwrite, where="--out") as stage:
            (stage / "selection.json").write_text(json.dumps(sel.to_dict(), indent=2) + "\n")
            if sel.scenario is not None:
                (stage / "selected.toml").write_text(tomli_w.dumps(sel.scenario))
        print(f"wrote {out / 'selection.json'} and selected.toml")
    return 0
