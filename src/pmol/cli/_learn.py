"""``pmol learn --from RECORD... --models M.toml --target NAME --route ROUTE --out SHIFT.csv``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from pmol.cli._args import add_input, add_output, add_quiet, positive
from pmol.cli._learn_data import (
    add_data_options,
    finish,
    learn_on_route,
    route_from,
)
from pmol.errors import InputError
from pmol.io import is_record_file, write_shift
from pmol.learn import LAWS, flight_for
from pmol.models import load_vehicle_models
from pmol.progress import cli_progress
from pmol.references import load_route
from pmol.scenario import ROBUST_FILTERS, lowpass_cutoff
from pmol.signals import rms_error
from pmol.transfer import ROUTE_TOLERANCE, learn_from_records, tracked_part
from pmol.validate import AXES, empty_axes

COMMAND = "learn"
HELP = "Compute a vehicle's shift from stored flights of others and write its setpoint as CSV"
#: library argument names -> options, for the errors the library raises
WHERE = {"records": "--from", "cutoff_hz": "--lowpass-hz", "axes": "--axes"}
#: the limits layer's field names -> this command's options (in its messages)
BOUND_OPTIONS = {
    "geofence_min": "--geofence-min",
    "geofence_max": "--geofence-max",
    "max_overshoot": "--max-overshoot",
    "max_shift": "--max-shift",
}
#: what a refused shift's message proposes, as this command's options
CLI_FIXES = (
    "a lower --lowpass-hz",
    "larger --inverse-weights (e.g. 1e-4,1e-3)",
    "--max-shift",
    "--force to write it anyway",
)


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


def inverse_weights(text: str) -> tuple[float, float]:
    """``W_S,W_D``: two numbers >= 0, not both 0."""
    try:
        iw = tuple(float(w) for w in text.split(","))
    except ValueError:
        iw = ()
    if len(iw) != 2 or not all(np.isfinite(w) and w >= 0 for w in iw) or sum(iw) == 0:
        raise argparse.ArgumentTypeError(
            f"expected two numbers W_S,W_D >= 0, not both 0, found {text!r}"
        )
    return iw


def point(text: str) -> np.ndarray:
    """``X,Y,Z``: three finite numbers (m)."""
    try:
        out = np.array([float(v) for v in text.split(",")])
    except ValueError:
        out = np.zeros(0)
    if out.shape != (3,) or not np.all(np.isfinite(out)):
        raise argparse.ArgumentTypeError(f"expected three numbers X,Y,Z in m, found {text!r}")
    return out


def overshoot(text: str) -> np.ndarray:
    """``M`` or ``MX,MY,MZ``: numbers > 0 (m), one for every axis or one per axis."""
    try:
        out = np.array([float(v) for v in text.split(",")])
    except ValueError:
        out = np.zeros(0)
    if out.shape not in ((1,), (3,)) or not np.all(np.isfinite(out) & (out > 0)):
        raise argparse.ArgumentTypeError(
            f"expected a number > 0 in m or three MX,MY,MZ, found {text!r}"
        )
    return np.broadcast_to(out, (3,)).copy()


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
        help="The target's route: TOML with dt and [reference], CSV t, ref_x, ref_y, ref_z, "
        "or a flight record (its tracked part)",
    )
    add_output(
        p,
        kind="file",
        required=True,
        metavar="SHIFT.csv",
        help="CSV to write: t, ref_*, setpoint_*, shift_*",
    )
    _add_learning_options(p)


def _add_learning_options(p: argparse.ArgumentParser):
    """The options of pmol learn after its inputs and outputs: the law, filters, limits."""
    p.add_argument(
        "--law",
        choices=LAWS,
        default="auto",
        help="Learning law: data (learn from the flights' own data, for real flights), "
        "exact, or the seed's approximate law; auto: data when a record was imported from "
        "a log, else exact",
    )
    p.add_argument(
        "--weights",
        type=weights,
        default="auto",
        help="Weights: 'auto' (inverse-variance, from the data) or one per record, summing to 1",
    )
    p.add_argument(
        "--robust-filter",
        choices=ROBUST_FILTERS,
        default=None,
        help="Robust filter (default: auto, chosen from the records' noise; lowpass with "
        "--lowpass-hz is zero phase)",
    )
    p.add_argument(
        "--lowpass-hz",
        type=positive,
        default=None,
        metavar="HZ",
        help="Cutoff of the robust low pass (Hz, below Nyquist; implies --robust-filter "
        "lowpass; default: none)",
    )
    p.add_argument(
        "--inverse-weights",
        type=inverse_weights,
        default=(1e-8, 0.0),
        metavar="W_S,W_D",
        help="Weights of the norm-optimal inverse, e.g. 1e-4,1e-3",
    )
    p.add_argument(
        "--max-shift",
        type=positive,
        default=None,
        metavar="M",
        help="Saturation of the shift (m, per axis; a bound of the QP with the geofence "
        "options; default: none)",
    )
    p.add_argument(
        "--geofence-min",
        type=point,
        default=None,
        metavar="X,Y,Z",
        help="Lower corner of the geofence box (m, in the route's coordinates): the shift "
        "keeps the target's predicted flight inside (a limits QP; default: none)",
    )
    p.add_argument(
        "--geofence-max",
        type=point,
        default=None,
        metavar="X,Y,Z",
        help="Upper corner of the geofence box (m; default: none)",
    )
    p.add_argument(
        "--max-overshoot",
        type=overshoot,
        default=None,
        metavar="M",
        help="How far (m, one or three values) the predicted flight may leave the range of "
        "the route on each axis (a limits QP; default: none)",
    )
    p.add_argument(
        "--route-tolerance",
        type=positive,
        default=ROUTE_TOLERANCE,
        help="Relative residual up to which a record's route is a scaled copy of the target's",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="Model-based laws: write the learned shift as it is when the physics guard "
        "finds it unflyable (its predicted flight breaks the envelope, it chatters or it "
        "makes the predicted error worse), with a warning, instead of the repaired one",
    )
    p.add_argument(
        "--format",
        dest="fig_format",
        choices=("png", "svg", "pdf"),
        default="png",
        help="Format of the figure written beside SHIFT.csv",
    )
    p.add_argument("--no-figures", action="store_true", help="Write no figure")
    add_quiet(p)
    add_data_options(p)


def _route_of(path: str) -> tuple[np.ndarray, float, list[str]]:
    """The target's route: a route file, or the tracked part of a flight record's ``ref``."""
    if not is_record_file(path):
        route, dt = load_route(path)
        return route, dt, []
    from pmol.io import read_record

    part, note = tracked_part(read_record(path), where="--route")
    route = part.route.copy()
    notes = [] if note is None else [note]
    for i in np.flatnonzero(~np.all(np.isfinite(route), axis=0)):
        route[:, i] = 0.0
        notes.append(f"--route: axis {AXES[i]} is not tracked in the record: no motion there")
    return route, part.dt, notes


def _refuse(args: argparse.Namespace, given: tuple, expected: str) -> None:
    """Exit 2 on the first option of ``given`` (``(flag, value)``) that was set."""
    for flag, value in given:
        if value is not None:
            raise InputError(flag, expected, value)


def _data_law(args: argparse.Namespace, records: list) -> bool:
    """Whether the data learner takes the records (``--law data``, or ``auto`` with a record
    imported from a log); else ``auto`` becomes ``exact`` and the data options are refused."""
    if args.law == "data" or (args.law == "auto" and any(_is_real(r) for r in records)):
        return True
    if args.law == "auto":
        args.law = "exact"
    _refuse(args, (("--offset", args.offset), ("--window", args.window),
                   ("--applied", args.applied)),
            "--law data (real flights) for this option")  # fmt: skip
    return False


def _models_and_target(args: argparse.Namespace, dt: float) -> tuple[dict, str, Any]:
    """The vehicles of ``--models`` (at ``dt``), the target's name and model: ``--target``
    names one of them or is a model file of its own (then left out of the others)."""
    target_path = Path(args.target)
    if target_path.suffix.lower() == ".toml" and target_path.exists():
        own = load_vehicle_models([target_path], dt)
        if len(own) != 1:
            raise InputError("--target", "a model file with one vehicle", sorted(own))
        models = load_vehicle_models([f for f in args.models if Path(f) != target_path], dt)
        return models, *next(iter(own.items()))
    models = load_vehicle_models(list(args.models), dt)
    if args.target not in models:
        raise InputError("--target", f"one of the vehicles {sorted(models)}", args.target)
    return models, args.target, models[args.target]


def _is_real(rec) -> bool:
    """Whether a record is a real flight (imported from a log) rather than a simulated one."""
    return "import" in (rec.meta or {})


def _run_data(args: argparse.Namespace, records: list) -> int:
    """``--law data``: :func:`pmol.learn.learn_from_data` on the records (real flights)."""
    _refuse(args, (("--max-shift", args.max_shift), ("--geofence-min", args.geofence_min),
                   ("--geofence-max", args.geofence_max), ("--max-overshoot", args.max_overshoot),
                   ("--lowpass-hz", args.lowpass_hz), ("--robust-filter", args.robust_filter)),
            "no such bound with --law data (the shift keeps the vehicle's flight envelope: "
            "--envelope)")  # fmt: skip
    route, dt_route = route_from(args.route)
    models, target_name, vehicle = _models_and_target(args, records[-1].dt)
    notes = []
    others = sorted({r.vehicle for r in records if r.vehicle != target_name})
    if others:
        # another vehicle's flight: the flight the target would have flown in its place
        missing = [v for v in others if v not in models]
        if missing:
            raise InputError("--models", "a model of every flight's vehicle (to predict the "
                             f"target's flight from it), missing {missing}",
                             sorted(models))  # fmt: skip
        records = [r if r.vehicle == target_name else flight_for(vehicle, r, models[r.vehicle])
                   for r in records]  # fmt: skip
        notes.append(f"--target {target_name}: learned from the flight(s) of "
                     f"{', '.join(others)} as {target_name} would have flown them: their "
                     "positions plus the difference of the two identified closed loops' "
                     "responses to the setpoint flown (pmol.learn.flight_for)")  # fmt: skip
    progress = cli_progress(args.quiet)
    if progress is not None:
        progress(f"learning from {len(records)} real flight(s), {route.shape[0]} samples")
    try:
        res, shift, more = learn_on_route(vehicle, records, route, dt_route, args)
    finally:
        if progress is not None:
            progress.close()
    notes += more
    return finish(args, res, route, shift, dt_route, [str(f) for f in args.records], notes)


def run(args: argparse.Namespace) -> int:
    from pmol.io import read_record

    full = [read_record(p) for p in args.records]
    if _data_law(args, full):
        return _run_data(args, full)
    route, dt, notes = _route_of(args.route)
    kind = args.robust_filter or ("lowpass" if args.lowpass_hz is not None else "auto")
    if kind in ("lowpass", "causal-lowpass") and args.lowpass_hz is None:
        raise InputError("--lowpass-hz", f"a cutoff in Hz with --robust-filter {kind}", None)
    if args.lowpass_hz is not None:
        lowpass_cutoff("--lowpass-hz", args.lowpass_hz, dt, route.shape[0])
    gmin, gmax = args.geofence_min, args.geofence_max
    if gmin is not None and gmax is not None and empty_axes(gmin, gmax).size:
        raise InputError(
            "--geofence-max",
            "a box: --geofence-max above --geofence-min on every axis",
            ",".join(f"{v:g}" for v in gmax),
        )
    models, _, target = _models_and_target(args, dt)
    records = []
    for k, rec in enumerate(full):
        part, note = tracked_part(rec, where=f"record {k}")
        records.append(part)
        if note:
            notes.append(note)
    progress = cli_progress(args.quiet)
    if progress is not None:
        progress(f"learning from {len(records)} record(s), {route.shape[0]} samples")
    try:
        res = learn_from_records(
            records,
            models,
            target,
            route,
            law=args.law,
            weights=args.weights,
            robust_filter=kind,
            cutoff_hz=args.lowpass_hz,
            max_shift=args.max_shift,
            inverse_weights=args.inverse_weights,
            route_tolerance=args.route_tolerance,
            guard="warn" if args.force else "refuse",
            envelope=args.envelope,  # the physics guard: repaired to the constrained optimum
            fixes=CLI_FIXES,
            geofence_min=gmin,
            geofence_max=gmax,
            max_overshoot=args.max_overshoot,
            names=BOUND_OPTIONS,
        )
    finally:
        if progress is not None:
            progress.close()
    t = np.arange(route.shape[0]) * dt
    write_shift(args.out, res.learned, route, dt=dt)
    report = _write_report(args, records, res, route, t, dt, notes)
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
    rf = res.robust
    print(
        f"robust filter: {rf.kind}"
        + (f" at {rf.cutoff_hz:.3g} Hz" if rf.cutoff_hz else "")
        + (" (auto: the reason is in the warnings)" if rf.requested == "auto" else "")
    )
    g = res.guard
    physics = "no envelope" if g.flight is None else g.flight.message
    if g.repair is not None and g.repair.status == "repaired":
        physics += (f" (repaired: {', '.join(g.repair.binding)} bind)" if g.repair.binding
                    else " (repaired)")  # fmt: skip
    print(
        f"flyability: {'passed' if g.ok else 'FAILED (--force)'}; {physics}; max |shift| "
        f"{g.max_abs_shift_m:.4g} m, chatter {g.chatter_rms_m:.3g} m of {g.chatter_limit_m:.3g} m"
    )
    for a in res.constrained.outputs if res.constrained is not None else ():
        print(
            f"bound {a.field} ({a.bound}) on {a.axis}: predicted {a.peak_before:.4g} m -> "
            f"{a.peak_after:.4g} m against {a.value:.4g} m, {a.active_samples} active samples"
        )
    for w in [*notes, *res.warnings]:
        print(f"warning: {w}")
    print(f"wrote {args.out} and {report}")
    return 0


def _write_report(args, records, res, route, t, dt, notes) -> Path:
    """``SHIFT.json`` (what was learned), the figure and ``SHIFT.html`` beside ``SHIFT.csv``."""
    from pmol.io import atomic_write_text
    from pmol.reports import json_dumps, learn_report

    out = Path(args.out)
    meta = {
        "target": args.target,
        "law": args.law,
        "dt": dt,
        "samples": int(route.shape[0]),
        "robust_filter": res.robust.kind,
        "lowpass_hz": res.robust.cutoff_hz,
        "max_shift_m": args.max_shift,
        "geofence_min_m": None if args.geofence_min is None else args.geofence_min.tolist(),
        "geofence_max_m": None if args.geofence_max is None else args.geofence_max.tolist(),
        "max_overshoot_m": None if args.max_overshoot is None else args.max_overshoot.tolist(),
        "output_activity": [
            {**a.__dict__, "excess_after_m": a.excess_after} for a in res.constrained.outputs
        ]
        if res.constrained is not None
        else [],
        "flyability": {
            "passed": bool(res.guard.ok),
            "max_abs_shift_m": res.guard.max_abs_shift_m,
            "bound_m": res.guard.bound_m,
            "chatter_rms_m": res.guard.chatter_rms_m,
            "chatter_limit_m": res.guard.chatter_limit_m,
            "geofence_excess_m": res.guard.geofence_excess_m,
        },
        "records": [
            {"file": str(f), "vehicle": r.vehicle, "scale": list(lam), "weight": w}
            for f, r, lam, w in zip(args.records, records, res.scales, res.weights, strict=True)
        ],
        "predicted_rms_without_m": rms_error(res.predicted_error_without),
        "predicted_rms_with_m": rms_error(res.predicted_error),
        "max_abs_shift_m": float(np.abs(res.shift).max()),
        "warnings": list(notes) + list(res.warnings),
    }
    atomic_write_text(out.with_suffix(".json"), json_dumps(meta))
    if not args.no_figures:
        from pmol.reports import learn_figure, save_figure

        fig = learn_figure(
            t, route, res.shift, res.predicted_error, res.predicted_error_without, res.guard
        )
        save_figure(fig, out.with_suffix(f".{args.fig_format}"))
    return learn_report(out).write(out.with_suffix(".html"))
