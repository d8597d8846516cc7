"""``pmol select --scenario S.toml [--candidates C1.toml,C2.toml] [--top K] [--out DIR]``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import tomli_w

from pmol.errors import InputError
from pmol.io.atomic import atomic_write_text
from pmol.studies.select import select_sources
from pmol.validate import read_toml

COMMAND = "select"
HELP = "rank candidate sources for a target from their models, before anyone flies"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", required=True, help="the target's scenario (TOML)")
    p.add_argument(
        "--candidates",
        default=None,
        help="comma-separated model files with [vehicles.NAME] tables (default: every "
        "vehicle of the scenario but the target)",
    )
    p.add_argument("--top", type=int, default=3, help="how many sources share the weights")
    p.add_argument(
        "--out",
        default=None,
        help="write selection.json and selected.toml (the scenario "
        "with the proposed sources and weights) into this directory",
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
        atomic_write_text(out / "selection.json", json.dumps(sel.to_dict(), indent=2) + "\n")
        if sel.scenario is not None:
            atomic_write_text(out / "selected.toml", tomli_w.dumps(sel.scenario))
        print(f"wrote {out / 'selection.json'} and selected.toml")
    return 0
