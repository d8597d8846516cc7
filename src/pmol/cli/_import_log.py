"""``pmol import``: turn a flight log of any autopilot into a flight record."""

from __future__ import annotations

import argparse
from pathlib import Path

from pmol.cli._args import (
    add_input,
    add_output,
    input_file,
    positive,
    sample_period,
    time_span,
)

COMMAND = "import"
#: ``pmol import-ulog`` (the old command) still works.
ALIASES = ("import-ulog",)
HELP = (
    "Import a flight log (PX4 ULog, ArduPilot DataFlash .bin, MAVLink .tlog, a ROS bag, a "
    "Crazyflie log, CSV with a column map) as a uniformly sampled flight record (ENU, m) "
    "with its flight modes and its flying window"
)


def log_path(text: str) -> str:
    """An existing, readable log file, or a rosbag2 folder (with ``metadata.yaml``)."""
    p = Path(text)
    if p.is_dir():
        if (p / "metadata.yaml").is_file():
            return text
        raise argparse.ArgumentTypeError(
            f"expected a log file or a rosbag2 folder, found {text!r} (a folder without "
            "metadata.yaml)"
        )
    return input_file(text)


def window(text: str) -> tuple[float | None, float | None] | str:
    """``T0:T1`` (s since the log's start; either may be empty) or ``auto``."""
    return text if text == "auto" else time_span(text, also=" or auto")


def _add_bag_and_window_arguments(parser: argparse.ArgumentParser) -> None:
    """The ROS bag options and the flying window's."""
    parser.add_argument(
        "--pos-topic",
        default=None,
        metavar="TOPIC",
        help="ROS bag: the position topic (default: none; a bag needs it)",
    )
    parser.add_argument(
        "--ref-topic",
        default=None,
        metavar="TOPIC",
        help="ROS bag: the route's topic (default: the setpoint)",
    )
    parser.add_argument(
        "--time",
        dest="stamps",
        choices=("header", "record"),
        default="header",
        help="ROS bag: times from the header stamps or the record (receive) times",
    )
    parser.add_argument(
        "--window",
        type=window,
        default=None,
        metavar="T0:T1",
        help="Keep T0..T1 s (either may be empty), or auto: the flying window found in the "
        "data (default for CSV, Crazyflie logs and ROS bags)",
    )
    parser.add_argument(
        "--no-window",
        action="store_true",
        help="Keep the whole log (no flying window)",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``pmol import``."""
    from pmol.io.logs import FORMATS, LENGTH_UNITS, MAP_KEYS, SETPOINT_TOPICS, TIME_UNITS

    add_input(
        parser,
        "log",
        metavar="LOG",
        type=log_path,
        help="The flight log (a file, or a rosbag2 folder)",
    )
    add_output(
        parser,
        kind="file",
        required=False,
        metavar="RECORD",
        help="Record to write: Parquet if it ends in .parquet, CSV otherwise (default: none, "
        "which only --list allows)",
    )
    parser.add_argument(
        "--list",
        action="store_true",
        help="ROS bag: list its topics (types, messages, rates, TF frames) and stop",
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
        metavar="TOPIC",
        help=f"PX4: setpoint topic, auto or one of {', '.join(SETPOINT_TOPICS)} (auto: the "
        "one the position loop consumed at the higher rate); ROS bag: the setpoint topic",
    )
    _add_bag_and_window_arguments(parser)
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
        default=None,
        metavar="FRAME",
        help="CSV, Neural-Fly: axes of the file, enu (default) or ned (converted); ROS bag: the "
        "child frame of a TF topic",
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

    from pmol.errors import InputError
    from pmol.io import ImportOptions, LogImportWarning, import_log, write_record
    from pmol.io.logs import detect_format

    fmt = args.format
    if getattr(args, "command", None) == "import-ulog" and fmt == "auto":
        fmt = "ulog"
    resolved = detect_format(args.log) if fmt == "auto" else fmt
    if args.list:
        if resolved != "rosbag":
            raise InputError("--list", "a ROS bag", resolved)
        from pmol.io.logs import list_bag

        print("\n".join(list_bag(args.log).lines()))
        return 0
    if args.out is None:
        raise InputError(
            "--out",
            "the record to write (RECORD)",
            None,
            hint="only --list needs none; see pmol import --help",
        )
    if args.window is not None and args.no_window:
        raise InputError("--no-window", "either --window or --no-window", "both")
    frame, child = "enu", None
    if args.frame is not None:
        if resolved == "rosbag":
            child = args.frame
        elif args.frame.lower() in ("enu", "ned"):
            frame = args.frame.lower()
        else:
            raise InputError("--frame", "enu or ned (a CSV's axes)", args.frame)
    span = args.window if isinstance(args.window, tuple) else None
    flying = False if args.no_window else (True if args.window == "auto" else None)
    with warnings.catch_warnings():
        # the warnings are part of the report printed below
        warnings.simplefilter("ignore", LogImportWarning)
        options = ImportOptions(
            dt=args.dt,
            setpoint_topic=args.setpoint_topic,
            pos_topic=args.pos_topic,
            ref_topic=args.ref_topic,
            child_frame=child,
            stamps=args.stamps,
            window=span,
            flying_window=flying,
            columns=args.map,
            time_unit=args.time_unit,
            length_unit=args.length_unit,
            frame=frame,
            max_gap=args.max_gap,
            on_gap=args.on_gap,
            require_valid=not args.keep_invalid,
            vehicle=args.vehicle,
        )
        result = import_log(args.log, options, format=resolved)
    path = write_record(result.flight, args.out)
    print(result.report.summary())
    rec = result.flight
    print(f"wrote       {path} ({rec.n_samples} samples, vehicle {rec.vehicle!r})")
    return 0
