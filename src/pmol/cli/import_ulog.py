"""``pmol import-ulog``: turn a PX4 flight log into a flight record."""

from __future__ import annotations

import argparse

from pmol.cli._args import add_input, add_output, positive, sample_period

COMMAND = "import-ulog"
HELP = "Import a PX4 ULog flight log as a uniformly sampled flight record (ENU, m)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``pmol import-ulog``."""
    from pmol.io.ulog import SETPOINT_TOPICS

    add_input(parser, "flight", metavar="FLIGHT.ulg", help="PX4 ULog file")
    add_output(
        parser,
        kind="file",
        required=True,
        metavar="RECORD",
        help="Record to write: Parquet if it ends in .parquet, CSV otherwise",
    )
    parser.add_argument(
        "--dt",
        type=sample_period,
        default=None,
        metavar="S",
        help="Sample period (s; default: the position topic's rate)",
    )
    parser.add_argument(
        "--setpoint-topic",
        default="auto",
        choices=("auto", *SETPOINT_TOPICS),
        help="Setpoint topic (auto: trajectory_setpoint if it has positions)",
    )
    parser.add_argument(
        "--max-gap",
        type=positive,
        default=None,
        metavar="S",
        help="Longest interval bridged (s; default: 3 median periods of each topic)",
    )
    parser.add_argument(
        "--on-gap",
        choices=("cut", "raise"),
        default="cut",
        help="On a longer gap: keep the longest gap-free span (cut) or fail (raise)",
    )
    parser.add_argument(
        "--keep-invalid",
        action="store_true",
        help="Use positions flagged xy_valid/z_valid false as measurements",
    )
    parser.add_argument(
        "--vehicle", default=None, metavar="NAME", help="Vehicle name (default: the file stem)"
    )


def run(args: argparse.Namespace) -> int:
    """Import, write the record atomically, print the report."""
    from pmol.io.records import write_record
    from pmol.io.ulog import import_ulog

    result = import_ulog(
        args.flight,
        dt=args.dt,
        setpoint_topic=args.setpoint_topic,
        max_gap=args.max_gap,
        on_gap=args.on_gap,
        require_valid=not args.keep_invalid,
        vehicle=args.vehicle,
    )
    path = write_record(result.record, args.out)
    print(result.report.summary())
    rec = result.record
    print(f"wrote       {path} ({rec.n_samples} samples, vehicle {rec.vehicle!r})")
    return 0
