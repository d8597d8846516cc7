"""``pmol live demo``: fly a built-in scenario live, one process per node, on loopback."""

from __future__ import annotations

import argparse
import tempfile

from pmol.cli._args import positive
from pmol.scenario import builtin_names, builtin_text, load_builtin

COMMAND = "live"
HELP = "Live flights: pmol live demo flies the demo with a learner and vehicles as processes"


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", help="What to do")
    sub.required = True
    d = sub.add_parser("demo", help="Fly the demo live on 127.0.0.1 and print its table")
    d.add_argument(
        "--out",
        default=None,
        help="Directory for the records, statuses and keys (default: a temporary one)",
    )
    d.add_argument(
        "--scenario", default="seed_unified", choices=builtin_names(), help="Built-in scenario"
    )
    d.add_argument(
        "--fast",
        action="store_true",
        help="A virtual clock: as fast as the messages go (else real time)",
    )
    d.add_argument("--timeout", type=positive, default=300.0, help="Seconds before giving up")
    d.add_argument(
        "--wait",
        type=positive,
        default=0.2,
        help="Real time: seconds a sample waits for its shift",
    )


def run(args: argparse.Namespace) -> int:
    from pmol.live import import_zenoh, live_demo

    import_zenoh()  # says which extra to install before anything starts
    sc = load_builtin(args.scenario)
    print(
        f"pmol live: scenario {sc.name!r}, {sc.route.sample(sc.dt).samples} samples at "
        f"dt = {sc.dt} s; a learner and {1 + len(sc.sources)} vehicles on 127.0.0.1"
        + (" (virtual clock)" if args.fast else " (real time)"),
        flush=True,
    )
    with tempfile.TemporaryDirectory(prefix="pmol-live-") as tmp:
        out = args.out or tmp
        demo = live_demo(sc, builtin_text(args.scenario), out, fast=args.fast, timeout=args.timeout)
        print(demo.summary())
        if args.out:
            print(f"wrote the records, statuses and keys in {args.out}")
    return 0
