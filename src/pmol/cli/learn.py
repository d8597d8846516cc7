"""``pmol learn --from RECORD... --models M.toml --target NAME --route ROUTE --out SHIFT.csv``."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pmol.cli._args import add_input, add_output, positive
from pmol.errors import InputError
from pmol.io.atomic import atomic_path
from pmol.lti.zerophase import IDENTITY, ZeroPhaseFIR
from pmol.models.files import load_vehicle_models
from pmol.references.files import load_route
from pmol.reports.output import write_series_csv
from pmol.scenario.choices import TRANSFER_LAWS
from pmol.signals import rms_error
from pmol.transfer.offline import learn_from_records
from pmol.validate import AXES

COMMAND = "learn"
HELP = "Compute a vehicle's shift from stored flights of others and write its setpoint as CSV"
#: library argument names -> options, for the errors the library raises
WHERE = {"records": "--from", "cutoff_hz": "--lowpass-hz"}


def weights(text: str) -> list[float] | None:
    """``"auto"`` or comma-separated weights >= 0 (their sum is checked against 1 later)."""
    if text == "auto":
        return None
    try:
        out = [float(w) for w in text.split(",")]
    except ValueError:
        out = []
    if not out or not all(np.isfinite(w) and w >= 0 for w in out):
        raise argparse.ArgumentTypeError(
            f"expected 'auto' or numbers >= 0 separated by commas, found {text!r}"
        )
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    add_input(
        p,
        "--from",
        dest="records",
        nargs="+",
        required=True,
        metavar="RECORD",
        help="Flight records of the sources (Parquet or CSV)",
    )
    add_input(
        p,
        "--models",
        nargs="+",
        required=True,
        metavar="MODELS.toml",
        help="Files with the [vehicles.NAME] models of the sources and the target",
    )
    p.add_argument(
        "--target",
        required=True,
        metavar="NAME",
        help="The target's vehicle name in the model files, or a model file of its own",
    )
    add_input(
        p,
        "--route",
        required=True,
        metavar="ROUTE",
        help="The target's route: TOML with dt and [reference], or CSV t, ref_x, ref_y, ref_z",
    )
    add_output(
        p,
        kind="file",
        required=True,
        metavar="SHIFT.csv",
        help="CSV to write: t, ref_*, setpoint_*, shift_*",
    )
    p.add_argument(
        "--law",
        choices=TRANSFER_LAWS,
        default="exact",
        help="Learning law: exact, or the seed's approximate law",
    )
    p.add_argument(
        "--weights",
        type=weights,
        default="auto",
        help="Weights: 'auto' (inverse-variance, from the data) or one per record, summing to 1",
    )
    p.add_argument(
        "--lowpass-hz",
        type=positive,
        default=None,
        metavar="HZ",
        help="Cutoff of the robust zero-phase low pass (Hz, below Nyquist; default: no filter)",
    )
    p.add_argument(
        "--max-shift",
        type=positive,
        default=None,
        metavar="M",
        help="Saturation of the shift (m, per axis; default: none)",
    )


def _lowpass(cutoff_hz: float | None, dt: float, samples: int) -> ZeroPhaseFIR:
    if cutoff_hz is None:
        return IDENTITY
    nyq = 0.5 / dt
    if cutoff_hz >= nyq:
        raise InputError("--lowpass-hz", f"a cutoff below Nyquist = {nyq:g} Hz", cutoff_hz)
    half = int(np.ceil(2.25 / (cutoff_hz * dt)))
    if half >= samples:
        raise InputError(
            "--lowpass-hz",
            f"a cutoff of at least {2.25 / ((samples - 1) * dt):.3g} Hz "
            f"(the filter spans 2.25 periods: no longer than the route's {samples} samples)",
            cutoff_hz,
        )
    return ZeroPhaseFIR.lowpass(cutoff_hz, dt)


def run(args: argparse.Namespace) -> int:
    from pmol.io.records import read_record

    route, dt = load_route(args.route)
    files = list(args.models)
    target_path = Path(args.target)
    if target_path.suffix.lower() == ".toml" and target_path.is_file():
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
    q = _lowpass(args.lowpass_hz, dt, route.shape[0])
    res = learn_from_records(
        records,
        models,
        target,
        route,
        law=args.law,
        weights=args.weights,
        q=q,
        max_shift=args.max_shift,
    )
    t = np.arange(route.shape[0]) * dt
    cols = {"t": t}
    for group, values in (("ref", route), ("setpoint", route + res.shift), ("shift", res.shift)):
        for i, ax in enumerate(AXES):
            cols[f"{group}_{ax}"] = values[:, i]
    with atomic_path(args.out) as tmp:
        write_series_csv(cols, tmp)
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
    print(f"wrote {args.out}")
    return 0
