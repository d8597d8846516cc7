"""``pmol import``: turn a flight log of any autopilot into a flight record."""

from __future__ import annotations

import argparse

from pmol.cli._args import add_input, add_output, positive, sample_period

COMMAND = "import"
#: ``pmol import-ulog`` (the old command) still works.
ALIASES = ("import-ulog",)
HELP = (
    "Import a flight log (PX4 ULog, ArduPilot DataFlash .bin, MAVLink .tlog, CSV with a "
    "column map) as a uniformly sampled flight record (ENU, m) with its flight modes"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``pmol import``."""
    from pmol.io.logs import FORMATS, LENGTH_UNITS, MAP_KEYS, SETPOINT_TOPICS, TIME_UNITS

    add_input(parser, "log", metavar="LOG", help="The flight log")
    add_output(
        parser,
        kind="file",
        required=True,
        metavar="RECORD",
        help="Record to write: Parquet if it ends in .parquet, CSV otherwise",
    )
    parser.add_argument(
        "--format",
        default="auto",
        choices=("auto", *FORMATS),
        help="Log format (auto: from the first bytes, then the extension)",
    )
    parser.add_argument(
        "--dt",
        type=sample_period,
        default=None,
        metavar="S",
        help="Sample period (s; default: the position rate)",
    )
    parser.add_argument(
        "--setpoint-topic",
        default="auto",
        choices=("auto", *SETPOINT_TOPICS),
        help="PX4: setpoint topic (auto: the one the position loop consumed at the higher rate)",
    )
    parser.add_argument(
        "--map",
        default=None,
        metavar="KEY=COLUMN,...",
        help=f"CSV: column map, keys {', '.join(MAP_KEYS)} "
        "(e.g. t=timestamp,setpoint_x=target_x,pos_x=otX,...; default: the pmol column names)",
    )
    parser.add_argument(
        "--time-unit", default="s", choices=tuple(TIME_UNITS), help="CSV: unit of t"
    )
    parser.add_argument(
        "--length-unit",
        default="m",
        choices=tuple(LENGTH_UNITS),
        help="CSV: unit of positions",
    )
    parser.add_argument(
        "--frame",
        default="enu",
        choices=("enu", "ned"),
        help="CSV: axes of the file (ned is converted)",
    )
    parser.add_argument(
        "--max-gap",
        type=positive,
        default=None,
        metavar="S",
        help="Longest interval bridged (s; default: 3 median periods of each stream)",
    )
    parser.add_argument(
        "--on-gap",
        choices=("mark", "cut", "raise"),
        default="mark",
        help="On a longer gap: drop its samples (mark), keep the longest gap-free span (cut) "
        "or fail (raise)",
    )
    parser.add_argument(
        "--keep-invalid",
        action="store_true",
        help="PX4: use positions flagged xy_valid/z_valid false as measurements",
    )
    parser.add_argument(
        "--vehicle", default=None, metavar="NAME", help="Vehicle name (default: the file stem)"
    )


def run(args: argparse.Namespace) -> int:
    """Import, write the record atomically, print the report."""
    import warnings

    from pmol.io import ImportOptions, LogImportWarning, import_log, write_record

    fmt = args.format
    if getattr(args, "command", None) == "import-ulog" and fmt == "auto":
        fmt = "ulog"
    with warnings.catch_warnings():
        # the warnings are part of the report printed below
        warnings.simplefilter("ignore", LogImportWarning)
        options = ImportOptions(
            dt=args.dt,
            setpoint_topic=args.setpoint_topic,
            columns=args.map,
            time_unit=args.time_unit,
            length_unit=args.length_unit,
            frame=args.frame,
            max_gap=args.max_gap,
            on_gap=args.on_gap,
            require_valid=not args.keep_invalid,
            vehicle=args.vehicle,
        )
        result = import_log(args.log, options, format=fmt)
    path = write_record(result.flight, args.out)
    print(result.report.summary())
    rec = result.flight
    print(f"wrote       {path} ({rec.n_samples} samples, vehicle {rec.vehicle!r})")
    return 0
