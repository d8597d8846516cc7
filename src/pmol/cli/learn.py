"""``pmol learn --from RECORD... --models M.toml --target NAME --route ROUTE --out SHIFT.csv``."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pmol.errors import InputError
from pmol.io.atomic import atomic_path
from pmol.lti.zerophase import IDENTITY, ZeroPhaseFIR
from pmol.models.files import load_vehicle_models
from pmol.references.files import load_route
from pmol.reports.output import write_series_csv
from pmol.signals import rms_error
from pmol.transfer.offline import learn_from_records

COMMAND = "learn"
HELP = "compute a vehicle's shift from stored flights of others and write its setpoint as CSV"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--from",
        dest="records",
        nargs="+",
        required=True,
        metavar="RECORD",
        help="flight records of the sources (Parquet or CSV)",
    )
    p.add_argument(
        "--models",
        nargs="+",
        required=True,
        metavar="MODELS.toml",
        help="files with the [vehicles.NAME] models of the sources and the target",
    )
    p.add_argument(
        "--target",
        required=True,
        help="the target's vehicle name in the model files, or a model file of its own",
    )
    p.add_argument(
        "--route",
        required=True,
        help="the target's route: TOML with dt and [reference], or CSV t, ref_x..",
    )
    p.add_argument("--out", required=True, help="CSV of t, ref_*, setpoint_*, shift_*")
    p.add_argument("--law", choices=["exact", "seed"], default="exact")
    p.add_argument(
        "--weights",
        default="auto",
        help='"auto" or comma-separated weights, one per record, summing to 1',
    )
    p.add_argument("--lowpass-hz", type=float, default=None, help="robust low pass (Hz)")
    p.add_argument("--max-shift", type=float, default=None, help="saturation (m, per axis)")
    p.add_argument(
        "--format",
        dest="fig_format",
        choices=("png", "svg", "pdf"),
        default="png",
        help="format of the figure written beside SHIFT.csv (default png)",
    )
    p.add_argument("--no-figures", action="store_true", help="write no figure")


def run(args: argparse.Namespace) -> int:
    from pmol.io.records import read_record

    route, dt = load_route(args.route)
    files = list(args.models)
    target_path = Path(args.target)
    if target_path.suffix.lower() == ".toml" and target_path.exists():
        target_models = load_vehicle_models([target_path], dt)
        if len(target_models) != 1:
            raise InputError("--target", "a model file with one vehicle", sorted(target_models))
        target = next(iter(target_models.values()))
        models = load_vehicle_models([f for f in files if Path(f) != target_path], dt)
    else:
        models = load_vehicle_models(files, dt)
        if args.target not in models:
            raise InputError("--target", f"one of the vehicles {sorted(models)}", args.target)
        target = models[args.target]
    records = [read_record(r) for r in args.records]
    if args.weights == "auto":
        weights = None
    else:
        try:
            weights = [float(w) for w in args.weights.split(",")]
        except ValueError:
            raise InputError(
                "--weights", '"auto" or numbers separated by commas', args.weights
            ) from None
    q = ZeroPhaseFIR.lowpass(args.lowpass_hz, dt) if args.lowpass_hz else IDENTITY
    res = learn_from_records(
        records, models, target, route, law=args.law, weights=weights, q=q, max_shift=args.max_shift
    )
    t = np.arange(route.shape[0]) * dt
    cols = {"t": t}
    for i, ax in enumerate("xyz"):
        cols[f"ref_{ax}"] = route[:, i]
    for i, ax in enumerate("xyz"):
        cols[f"setpoint_{ax}"] = route[:, i] + res.shift[:, i]
    for i, ax in enumerate("xyz"):
        cols[f"shift_{ax}"] = res.shift[:, i]
    with atomic_path(args.out) as tmp:
        write_series_csv(cols, tmp)
    report = _write_report(args, records, res, route, t, dt)
    print(
        f"pmol learn: {len(records)} record(s), {route.shape[0]} samples at dt = {dt} s, "
        f"{args.law} law, target {target.name!r}"
    )
    for k, (rec, lam, w) in enumerate(zip(records, res.scales, res.weights, strict=True)):
        print(f"  record {k}: {rec.vehicle}, scale {np.round(lam, 4).tolist()}, weight {w:.4f}")
    e1, e0 = rms_error(res.predicted_error), rms_error(res.predicted_error_without)
    print(
        f"predicted RMS error on the target's nominal model: {e0:.4g} m without, "
        f"{e1:.4g} m with the shift; max |shift| {np.abs(res.shift).max():.4g} m"
    )
    for w in res.warnings:
        print(f"warning: {w}")
    print(f"wrote {args.out} and {report}")
    return 0


def _write_report(args, records, res, route, t, dt) -> Path:
    """``SHIFT.json`` (what was learned), the figure and ``SHIFT.html`` beside ``SHIFT.csv``."""
    from pmol.io.atomic import atomic_write_text
    from pmol.reports.output import json_dumps
    from pmol.reports.pages_files import learn_report

    out = Path(args.out)
    meta = {
        "target": args.target,
        "law": args.law,
        "dt": dt,
        "samples": int(route.shape[0]),
        "lowpass_hz": args.lowpass_hz,
        "max_shift_m": args.max_shift,
        "records": [
            {"file": str(f), "vehicle": r.vehicle, "scale": list(lam), "weight": w}
            for f, r, lam, w in zip(args.records, records, res.scales, res.weights, strict=True)
        ],
        "predicted_rms_without_m": rms_error(res.predicted_error_without),
        "predicted_rms_with_m": rms_error(res.predicted_error),
        "max_abs_shift_m": float(np.abs(res.shift).max()),
        "warnings": list(res.warnings),
    }
    atomic_write_text(out.with_suffix(".json"), json_dumps(meta))
    if not args.no_figures:
        from pmol.reports.figures import learn_figure, save_figure

        fig = learn_figure(t, route, res.shift, res.predicted_error, res.predicted_error_without)
        save_figure(fig, out.with_suffix(f".{args.fig_format}"))
    return learn_report(out).write(out.with_suffix(".html"))
