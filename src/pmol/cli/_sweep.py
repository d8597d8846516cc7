"""``pmol sweep SWEEP.toml --out DIR [--workers N | --scheduler ADDRESS]``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pmol.cli._args import add_input, count
from pmol.studies import METRICS, column_orders, load_sweep, run_sweep, store_for, write_summary

COMMAND = "sweep"
HELP = "Run a sweep of a scenario (grids, zipped lists, Monte Carlo draws), on Dask"


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_input(p, "sweep", metavar="SWEEP.toml", help="Sweep file (TOML)")
    # not add_output: a sweep's directory is resumed, never replaced (its results survive)
    p.add_argument(
        "--out",
        required=True,
        metavar="DIR",
        help="Output directory: results/ (Parquet), summary.md and figures; a rerun with "
        "the same DIR runs only the cases not yet in it",
    )
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=count(0),
        default=None,
        metavar="N",
        help="Start a local Dask cluster of N worker processes, 0 to run in this process "
        "(default: one worker per CPU)",
    )
    where.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="Address of a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (default: none, "
        "a local cluster)",
    )
    p.add_argument(
        "--chunk",
        type=count(1),
        default=None,
        metavar="CASES",
        help="Cases per task (default: [run] chunk of the sweep file, else 8)",
    )
    p.add_argument(
        "--metric", default="rms_ratio", choices=sorted(METRICS), help="The summary's metric"
    )
    p.add_argument("--no-figures", action="store_true", help="Skip the summary figures")
    p.add_argument("--no-progress", action="store_true", help="No progress lines on stderr")
    p.add_argument(
        "--check", action="store_true", help="Validate every case and exit without running"
    )


def run(args: argparse.Namespace) -> int:
    spec = load_sweep(args.sweep)
    if args.check:
        n = spec.validate()
        print(f"pmol sweep: {spec.name!r}: {spec.n_cases} cases, {n} distinct scenarios, all valid")
        return 0
    text = Path(args.sweep).read_text()
    outcome = run_sweep(
        spec,
        args.out,
        workers=args.workers,
        scheduler=args.scheduler,
        chunk=args.chunk,
        progress=not args.no_progress,
        texts={"sweep.toml": text},
    )
    df = store_for(spec, args.out).read()
    random = _random_columns(spec)
    extra = [
        f"This run: {outcome.ran} cases in {outcome.seconds:.1f} s ({outcome.mode}, "
        f"{outcome.workers} worker(s)), {outcome.skipped} already done."
    ]
    s = write_summary(
        df,
        args.out,
        name=spec.name,
        params=spec.columns(),
        random=random,
        metric=args.metric,
        orders=column_orders(spec),
        figures=not args.no_figures,
        extra=extra,
    )
    print(
        f"pmol sweep: {spec.name!r}: {s.cases_ok} ok, {s.failed} failed of {spec.n_cases}; "
        f"ran {outcome.ran} in {outcome.seconds:.1f} s; wrote {Path(args.out) / 'results'}/ "
        "and summary.md"
    )
    if outcome.lost:
        print(
            f"pmol sweep: {outcome.lost} cases were lost with their workers: run again to retry",
            file=sys.stderr,
        )
        return 1
    return 0


def _random_columns(spec) -> list[str]:
    from pmol.studies import column_name

    return [column_name(k, v) for k, v in spec.random.items()]
