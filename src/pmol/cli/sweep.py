"""``pmol sweep SWEEP.toml --out DIR [--workers N | --scheduler ADDRESS]``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from pmol.errors import InputError
from pmol.studies.execute import column_orders, run_sweep, store_for
from pmol.studies.summary import METRICS, write_summary
from pmol.studies.sweep import load_sweep

COMMAND = "sweep"
HELP = "run a sweep (grids, zipped lists, Monte Carlo draws) of a scenario, on Dask"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("sweep", help="sweep file (TOML)")
    p.add_argument("--out", required=True, help="output directory (results/, summary.md)")
    where = p.add_mutually_exclusive_group()
    where.add_argument(
        "--workers",
        type=int,
        default=None,
        help="start a local Dask cluster of N worker processes (0: run in this process; "
        "default: one per CPU)",
    )
    where.add_argument("--scheduler", default=None, help="address of a running Dask scheduler")
    p.add_argument(
        "--chunk", type=int, default=None, help="cases per task (default: [run] chunk or 8)"
    )
    p.add_argument(
        "--metric",
        default="rms_ratio",
        choices=sorted(METRICS),
        help="the metric of the summary (default: rms_ratio)",
    )
    p.add_argument("--no-figures", action="store_true", help="skip the summary figures")
    p.add_argument("--no-progress", action="store_true", help="no progress output")
    p.add_argument(
        "--check", action="store_true", help="validate every case and exit without running"
    )


def run(args: argparse.Namespace) -> int:
    spec = load_sweep(args.sweep)
    if args.chunk is not None and args.chunk < 1:
        raise InputError("--chunk", "a number of cases >= 1", args.chunk)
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
        f"pmol sweep: {spec.name!r}: {s.ok} ok, {s.failed} failed of {spec.n_cases}; "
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
    from pmol.studies.overrides import column_name

    return [column_name(k, v) for k, v in spec.random.items()]
