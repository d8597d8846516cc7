"""``pmol identify``: identify a vehicle's closed loop from a flight and write a model file."""

from __future__ import annotations

import argparse
import io
import re
from pathlib import Path

COMMAND = "identify"
HELP = "Identify a vehicle's closed loop (setpoint -> position) from a flight; write MODEL.toml."


def _order(text: str):
    if text == "auto":
        return "auto"
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'auto' or an integer, found {text!r}") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``pmol identify``."""
    from pmol.identification.fit import METHODS

    parser.add_argument(
        "record",
        metavar="LOG_OR_RECORD",
        help="a flight log (PX4 .ulg, ArduPilot .bin, MAVLink .tlog) or a pmol flight record "
        "(.csv / .parquet)",
    )
    parser.add_argument("--out", required=True, metavar="MODEL.toml", help="model file to write")
    parser.add_argument("--name", default=None, help="vehicle name (default: the record's)")
    parser.add_argument(
        "--order", type=_order, default="auto", help="poles per axis, 1-4, or auto (default)"
    )
    parser.add_argument(
        "--no-coupling",
        action="store_true",
        help="try no coupling paths (z setpoint -> y position, ...)",
    )
    parser.add_argument(
        "--free-dc",
        action="store_true",
        help="fit the DC gains (default: 1, a position loop with integral action)",
    )
    parser.add_argument(
        "--no-offset",
        action="store_true",
        help="no constant disturbance per segment (default: estimated, e.g. a GPS bias)",
    )
    parser.add_argument(
        "--allow-resonance",
        action="store_true",
        help="keep models with a pole pair damped below 0.2 (with a warning) instead of refusing",
    )
    parser.add_argument(
        "--method",
        default="oe",
        choices=METHODS,
        help="identification method (default: oe, output error)",
    )
    parser.add_argument(
        "--holdout",
        type=float,
        default=0.3,
        help="fraction of every segment, at its end, held out for the fit (default 0.3)",
    )
    parser.add_argument(
        "--delay",
        type=int,
        default=1,
        help="input-output delay in samples (default 1: zero-order hold only)",
    )
    parser.add_argument("--axes", default=None, help="axes to look at, e.g. z (default: xyz)")
    parser.add_argument(
        "--min-fit",
        type=float,
        default=50.0,
        help="axes whose held-out fit is below this (%%) are not identified (default 50)",
    )
    parser.add_argument(
        "--window",
        type=float,
        nargs=2,
        metavar=("T0", "T1"),
        default=None,
        help="use only the samples with T0 <= t <= T1 (s); segments are picked inside",
    )
    parser.add_argument(
        "--setpoint-topic",
        default="auto",
        help="PX4 log: setpoint topic (default: auto, the one the position loop consumed)",
    )
    parser.add_argument(
        "--plot",
        default=None,
        metavar="FIG.png",
        help="also write measured vs model and Bode plots",
    )


def _is_record(path: Path) -> bool:
    """A pmol flight record (Parquet, or CSV starting with its header), not a raw log."""
    from pmol.io.records import CSV_PREFIX

    if path.suffix.lower() == ".parquet":
        return True
    if path.suffix.lower() not in (".csv", ".txt"):
        return False
    with open(path, "rb") as fh:
        first = fh.readline(65536).decode("utf-8", "replace")
    return first.startswith(CSV_PREFIX) or ("setpoint_x" in first and "pos_x" in first)


def _load(args: argparse.Namespace):
    """The record: a pmol record as it is, a log (any autopilot) through ``pmol.import_log``.

    An imported record keeps the whole flight with its modes; identification
    picks the segments (``record.kept``, ground contact, excitation).
    """
    from pmol.io.records import read_record

    path = Path(args.record)
    if not path.is_file():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    if _is_record(path):
        return read_record(path)
    from pmol.io.logs import import_log

    return import_log(path, setpoint_topic=args.setpoint_topic).record


def run(args: argparse.Namespace) -> int:
    """Identify, then write the model (and the plot) atomically; print the summary.

    Exit 0 when at least one axis is identified (the others are listed with the
    reason); no axis identified is an error (exit 2, nothing written).
    """
    from pmol.identification import identify_record
    from pmol.io.atomic import atomic_write_bytes, atomic_write_text

    record = _load(args)
    if args.window is not None:
        record = record.window(*args.window)
    name = args.name or re.sub(r"[^A-Za-z0-9_-]", "_", record.vehicle) or "vehicle"
    model = identify_record(
        record,
        order=args.order,
        coupling=not args.no_coupling,
        holdout=args.holdout,
        method=args.method,
        delay=args.delay,
        axes=args.axes,
        min_fit=args.min_fit,
        free_dc=args.free_dc,
        offset=not args.no_offset,
        allow_resonance=args.allow_resonance,
        source=Path(args.record).name,
    )
    text = model.to_toml(name)
    png = None
    if args.plot:
        buf = io.BytesIO()
        fig = model.plot()
        fig.savefig(buf, format=Path(args.plot).suffix.lstrip(".") or "png", dpi=110)
        png = buf.getvalue()
    atomic_write_text(args.out, text)
    print(f"pmol identify: vehicle {name!r} from {args.record}")
    print(model.summary())
    ok = ", ".join(model.axes)
    missing = model.not_identified
    print(
        f"wrote {args.out}"
        + (f" and {args.plot}" if png is not None else "")
        + f": axes {ok} identified"
        + (f"; {', '.join(missing)} not (see above)" if missing else "")
    )
    if png is not None:
        atomic_write_bytes(args.plot, png)
    return 0
