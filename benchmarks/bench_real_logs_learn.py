"""What ``pmol learn`` does with the shared real flight logs: a flyable shift or a refusal.

Run: ``python benchmarks/bench_real_logs_learn.py [--out benchmarks/results/real-logs]``

For every shared log with at least one identified axis (``pmol.import_log``, then
``identify(flight)`` with the defaults, as ``pmol identify`` does), and for pairs of
logs (the target's model flying the source's route):

* ``self``: the vehicle learns from its own flight, on the same route, with its
  own model (the seed's trial-to-trial use of a stored flight);
* ``A -> B``: vehicle B's model learns from vehicle A's flight on A's route.

Each is run as ``pmol learn`` runs it (defaults: exact law, ``robust_filter``
auto, flyability guard), recording the guard's verdict, the predicted RMS error on
the target's nominal model with and without the shift (from ``t_1``, learned axes),
the largest shift, its chatter, the robust filter chosen, and, for refusals, the
reason. A refusal is an honest outcome: it says that the data do not carry a
shift that the model predicts would help. Never reads ``holdout/``.
"""

from __future__ import annotations

import argparse
import json
import os
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from bench_real_logs_ident import shared_data  # noqa: E402
from pmol.errors import PmolError  # noqa: E402

LOGS = (
    "px4/offboard_step_gps_interference.ulg",
    "px4/sample_px4_events.ulg",
    "px4/mission_motor_failure.ulg",
    "ardupilot/dkla_log171.bin",
    "ardupilot/jd_2014-10-18_20-44-05.bin",
    "ardupilot/bag_sample.bin",
)
PAIRS = (
    ("ardupilot/dkla_log171.bin", "ardupilot/jd_2014-10-18_20-44-05.bin"),
    ("ardupilot/jd_2014-10-18_20-44-05.bin", "ardupilot/dkla_log171.bin"),
    ("px4/offboard_step_gps_interference.ulg", "ardupilot/dkla_log171.bin"),
)


def prepare(path: Path):
    """(tracked record, vehicle model at its dt) of one log, or the reason there is none."""
    from pmol.identification import identify
    from pmol.io.logs import import_log
    from pmol.transfer import tracked_part

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        rec = import_log(path).flight
        model = identify(rec, source=path.name)
    vm = model.vehicle_model(rec.vehicle, rec.dt)
    part, _ = tracked_part(rec)
    return part, vm


def learn(source, source_model, target_model) -> dict:
    from pmol.transfer import ShiftRefusedError, learn_from_records

    route = source.ref.copy()
    blank = ~(route == route).all(axis=0)  # NaN on an axis not tracked in the run
    route[:, blank] = 0.0
    models = {source.vehicle: source_model}
    try:
        res = learn_from_records([source], models, target_model, route, weights=[1.0], guard="warn")
    except (PmolError, ShiftRefusedError) as exc:
        return {"outcome": "error", "reason": str(exc)}
    g = res.guard
    rf = res.robust
    return {
        "outcome": "written" if g.ok else "refused",
        "reason": "; ".join(g.problems),
        "axes": list(g.axes),
        "samples": g.samples,
        "dt_s": g.dt,
        "predicted_rms_without_m": g.predicted_rms_without_m,
        "predicted_rms_with_m": g.predicted_rms_with_m,
        "predicted_ratio": g.predicted_ratio,
        "max_abs_shift_m": g.max_abs_shift_m,
        "bound_m": g.bound_m,
        "chatter_rms_m": g.chatter_rms_m,
        "robust_filter": rf.kind,
        "cutoff_hz": rf.cutoff_hz,
        "explained_pct": list(res.explained),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "real-logs"))
    args = ap.parse_args()
    data = shared_data()
    prepared = {}
    for name in LOGS:
        try:
            prepared[name] = prepare(data / name)
        except PmolError as exc:
            prepared[name] = exc
    rows = []
    for name in LOGS:
        got = prepared[name]
        if isinstance(got, Exception):
            rows.append(
                {"case": f"{Path(name).name} self", "outcome": "no model", "reason": str(got)}
            )
            continue
        rec, vm = got
        rows.append({"case": f"{Path(name).name} self", **learn(rec, vm, vm)})
        print(rows[-1])
    for a, b in PAIRS:
        ga, gb = prepared[a], prepared[b]
        case = f"{Path(a).name} -> {Path(b).name}"
        if isinstance(ga, Exception) or isinstance(gb, Exception):
            rows.append({"case": case, "outcome": "no model", "reason": "a log has no model"})
            continue
        (rec_a, vm_a), (_, vm_b) = ga, gb
        from pmol.models import VehicleModel

        # the target's model at the source's sample period (both logs are at 10 Hz)
        vm_b = VehicleModel.from_table(vm_b.name, vm_b.to_table(), rec_a.dt)
        rows.append({"case": case, **learn(rec_a, vm_a, vm_b)})
        print(rows[-1])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "learn.json").write_text(json.dumps(rows, indent=1))
    lines = [
        "# `pmol learn` on the shared real logs",
        "",
        "`python benchmarks/bench_real_logs_learn.py`: each log's longest position-tracked "
        "run, its identified model (defaults), the defaults of `pmol learn` (exact law, "
        "`robust_filter` auto, flyability guard). Predicted: RMS error on the target's "
        "nominal model from `t_1`, over the learned axes. *model explains*: the fit (%) "
        "of the source's measured tracking error by its model's prediction "
        "(`transfer.offline.explained_error`); below 50 % the shift is driven by error no "
        "model predicts. *refused* is what `pmol learn` does (exit 2, the reason and the "
        "fix named) unless `--force`.",
        "",
        "| case | outcome | axes | predicted RMS without / with (m) | max shift (m) | "
        "bound (m) | filter | model explains (%) | reason |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if r["outcome"] in ("no model", "error"):
            lines.append(f"| {r['case']} | {r['outcome']} | | | | | | | {r['reason']} |")
            continue
        cut = f" {r['cutoff_hz']:.3g} Hz" if r["cutoff_hz"] else ""
        lines.append(
            f"| {r['case']} | {r['outcome']} | {''.join(r['axes'])} | "
            f"{r['predicted_rms_without_m']:.3g} / {r['predicted_rms_with_m']:.3g} "
            f"({100 * r['predicted_ratio']:.0f} %) | {r['max_abs_shift_m']:.3g} | "
            f"{r['bound_m']:.3g} | {r['robust_filter']}{cut} | "
            f"{', '.join(f'{x:.0f}' for x in r['explained_pct'])} | {r['reason'] or '-'} |"
        )
    (out / "learn.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
