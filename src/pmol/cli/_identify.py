"""``pmol identify``: identify a vehicle's closed loop from a flight and write a model file."""

from __future__ import annotations

import argparse
import io
import re
from pathlib import Path

from pmol.cli._args import add_input, add_output, add_quiet, axes, finite, name
from pmol.progress import cli_progress

COMMAND = "identify"
HELP = "Identify a vehicle's closed loop (setpoint to position) from a flight; write MODEL.toml"


def _order(text: str):
    if text == "auto":
        return "auto"
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'auto' or an integer, found {text!r}") from None


def _whole(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, found {text!r}") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``pmol identify``."""
    from pmol.identification import MAX_ORDER, METHODS
    from pmol.io.logs import SETPOINT_TOPICS

    add_input(
        parser,
        "record",
        metavar="LOG_OR_RECORD",
        help="A flight log (PX4 .ulg, ArduPilot .bin, MAVLink .tlog) or a pmol flight record "
        "(.csv or .parquet with t, setpoint_*, pos_*)",
    )
    add_output(parser, kind="file", required=True, metavar="MODEL.toml", help="Model file to write")
    parser.add_argument(
        "--name", type=name, default=None, help="Vehicle name (default: the record's)"
    )
    parser.add_argument(
        "--order", type=_order, default="auto", help=f"Poles per axis, 1-{MAX_ORDER}, or auto"
    )
    parser.add_argument(
        "--no-coupling",
        action="store_true",
        help="Try no coupling paths (z setpoint to y position, ...)",
    )
    parser.add_argument(
        "--free-dc",
        action="store_true",
        help="Fit the DC gains (default: 1, a position loop with integral action)",
    )
    parser.add_argument(
        "--no-offset",
        action="store_true",
        help="Fit no constant disturbance per segment (default: one, e.g. a GPS bias)",
    )
    parser.add_argument(
        "--allow-resonance",
        action="store_true",
        help="Keep a model with a pole pair damped below 0.2, with a warning "
        "(default: refuse that order)",
    )
    parser.add_argument(
        "--min-fit",
        type=finite,
        default=50.0,
        help="Axes whose held-out fit (%%) is below this are not identified",
    )
    parser.add_argument(
        "--method",
        default="oe",
        choices=METHODS,
        help="Identification method; oe is output error",
    )
    parser.add_argument(
        "--holdout",
        type=finite,
        default=0.3,
        help="Fraction of every segment, at its end, held out to measure the fit",
    )
    parser.add_argument(
        "--delay",
        type=_whole,
        default=1,
        help="Input-output delay in samples; 1 is the zero-order hold alone",
    )
    parser.add_argument(
        "--axes",
        type=axes,
        default=None,
        help="Axes to look at, e.g. z (default: xyz; those not excited are reported)",
    )
    parser.add_argument(
        "--window",
        type=finite,
        nargs=2,
        metavar=("T0", "T1"),
        default=None,
        help="Use only the samples with T0 <= t <= T1 (s; default: the whole record; "
        "segments are picked inside)",
    )
    parser.add_argument(
        "--setpoint-topic",
        default="auto",
        choices=("auto", *SETPOINT_TOPICS),
        help="For a .ulg log: the setpoint topic (auto: the one the position loop consumed)",
    )
    _add_plot_options(parser)


def _add_plot_options(parser: argparse.ArgumentParser):
    """The options of pmol identify about its plot and report."""
    add_output(
        parser,
        "--plot",
        kind="file",
        default=None,
        metavar="FIG",
        help="Where to write the figure (measured vs model, Bode plots; default: beside "
        "MODEL.toml as MODEL.png, or the --format given)",
    )
    parser.add_argument(
        "--format",
        dest="fig_format",
        choices=("png", "svg", "pdf"),
        default="png",
        help="Figure format when --plot is not given",
    )
    parser.add_argument(
        "--no-figures", action="store_true", help="Write no figure (the report has none)"
    )
    add_quiet(parser)


def _load(args: argparse.Namespace):
    """A pmol record as it is; a log of any autopilot through ``pmol.import_log``.

    ``.csv``, ``.txt`` and ``.parquet`` files are records (a raw CSV log goes
    through ``pmol import --map`` first). An imported record keeps the whole
    flight with its flight modes and drop masks; identification picks the
    segments itself.
    """
    from pmol.io import read_record

    path = Path(args.record)
    if not path.is_file():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    if path.suffix.lower() in (".csv", ".txt", ".parquet"):
        return read_record(path)
    from pmol.io import ImportOptions, import_log

    return import_log(path, ImportOptions(setpoint_topic=args.setpoint_topic)).flight


def run(args: argparse.Namespace) -> int:
    """Identify, then write the model (and the plot) atomically; print the summary.

    Exit 0 when at least one axis is identified (the others are listed with the
    reason); no axis identified is an error (exit 2, nothing written).
    """
    from pmol.errors import InputError
    from pmol.identification import identify
    from pmol.io import atomic_write_bytes, atomic_write_text

    if args.plot:  # before the identification, which takes seconds
        from matplotlib.figure import Figure

        kinds = Figure().canvas.get_supported_filetypes()
        if Path(args.plot).suffix.lstrip(".").lower() not in kinds:
            raise InputError("--plot", f"a figure file ending in one of {sorted(kinds)}", args.plot)
    record = _load(args)
    if args.window is not None:
        t0, t1 = args.window
        if not t0 < t1:
            raise InputError("--window", "T0 < T1", list(args.window))
        try:
            record = record.window(t0, t1)
        except InputError as exc:
            raise InputError(
                "--window",
                f"a window holding {exc.expected} of the record "
                f"({record.t[0]:.3f} .. {record.t[-1]:.3f} s)",
                list(args.window),
            ) from None
    name = args.name or re.sub(r"[^A-Za-z0-9_-]", "_", record.vehicle) or "vehicle"
    progress = cli_progress(args.quiet)
    if progress is not None:
        progress(f"identifying {Path(args.record).name} (segments, orders, couplings)")
    try:
        model = identify(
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
    except InputError as exc:
        if exc.where.split("[")[0] in ("u", "y"):  # about the data: name the record
            raise InputError(
                f"{args.record}: {exc.where}", exc.expected, exc.found, hint=exc.hint
            ) from None
        raise
    finally:
        if progress is not None:
            progress.close()
    text = model.to_toml(name)
    out = Path(args.out)
    fig_path = None
    figs: dict[Path, bytes] = {}
    if not args.no_figures:
        from pmol.reports import FORMATS

        fig_path = Path(args.plot) if args.plot else out.with_suffix(f".{args.fig_format}")
        fmt = fig_path.suffix.lstrip(".").lower() or "png"
        if fmt not in FORMATS:
            raise InputError("--plot", f"a file ending in one of {list(FORMATS)}", fig_path.name)
        fig = model.plot()  # on the record's own clock
        for p, f in [(fig_path, fmt)] + (
            [(fig_path.with_suffix(".png"), "png")] if fmt == "pdf" else []
        ):
            buf = io.BytesIO()
            fig.savefig(buf, format=f, dpi=110)
            figs[p] = buf.getvalue()
    atomic_write_text(out, text)
    for p, data in figs.items():
        atomic_write_bytes(p, data)
    from pmol.reports import identify_report

    shown = next((p for p in figs if p.suffix in (".svg", ".png")), None)
    report = identify_report(out, figure=shown).write(out.with_suffix(".html"))
    print(f"pmol identify: vehicle {name!r} from {args.record}")
    print(model.summary())
    missing = model.not_identified
    print(
        f"wrote {out}, {report}"
        + (f" and {fig_path}" if fig_path is not None else "")
        + f": axes {', '.join(model.axes)} identified"
        + (f"; {', '.join(missing)} not (see above)" if missing else "")
    )
    return 0
