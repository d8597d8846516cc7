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
        metavar="RECORD",
        help="flight record (CSV or .parquet with t, setpoint_*, pos_*), or a PX4 .ulg log",
    )
    parser.add_argument("--out", required=True, metavar="MODEL.toml", help="model file to write")
    parser.add_argument("--name", default=None, help="vehicle name (default: the record's)")
    parser.add_argument(
        "--order", type=_order, default="auto", help="poles per axis, 1-4, or auto (default)"
    )
    parser.add_argument(
        "--no-coupling",
        action="store_true",
        help="fit no cross terms (z setpoint -> y position, ...)",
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
        help="fraction of samples at the end held out for the fit (default 0.3)",
    )
    parser.add_argument(
        "--delay",
        type=int,
        default=1,
        help="input-output delay in samples (default 1: zero-order hold only)",
    )
    parser.add_argument(
        "--axes", default=None, help="axes to identify, e.g. z (default: every excited axis)"
    )
    parser.add_argument(
        "--window",
        type=float,
        nargs=2,
        metavar=("T0", "T1"),
        default=None,
        help="use only the samples with T0 <= t <= T1 (s)",
    )
    parser.add_argument(
        "--setpoint-topic", default="auto", help="for a .ulg log: setpoint topic (default: auto)"
    )
    parser.add_argument(
        "--plot",
        default=None,
        metavar="FIG.png",
        help="also write measured vs model and Bode plots",
    )


def _load(args: argparse.Namespace):
    path = Path(args.record)
    if path.suffix.lower() == ".ulg":
        from pmol.io.ulog import import_ulog

        record = import_ulog(path, setpoint_topic=args.setpoint_topic).record
        segments = record.segments(by_mode=False)
        if not record.is_complete and segments:
            # until identification picks segments itself: the longest position-tracked run
            record = record.select(max(segments, key=lambda s: s.n_samples))
        return record
    from pmol.io.records import read_record

    return read_record(path)


def run(args: argparse.Namespace) -> int:
    """Identify, then write the model (and the plot) atomically; print the summary."""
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
    print(f"wrote {args.out}" + (f" and {args.plot}" if png is not None else ""))
    if png is not None:
        atomic_write_bytes(args.plot, png)
    return 0
