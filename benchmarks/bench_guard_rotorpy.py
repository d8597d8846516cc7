"""The physics guard on the RotorPy pair: a Crazyflie learns from a Hummingbird (issue 18).

The Hummingbird (source A) flies the route scaled beforehand; both vehicles are
identified from 40 s excitation flights of their RotorPy truth (``pmol run --records``);
``pmol learn`` then computes the Crazyflie's (target B) shift from A's record, once with
``--force`` (the shift as learned, no guard) and once per envelope with the physics guard
(``--envelope``): ``rotorpy-crazyflie`` (RotorPy's own vehicle: thrust / weight 1.95, no
velocity saturation) and ``crazyflie`` (the Crazyflie firmware's defaults: 1.1 m/s, 22 deg,
a 0.55 m lead, the shift's rates). Every shift is flown in RotorPy; the table gives the
flown RMS error, its ratio to the forced shift's, and whether the predicted and the flown
flights keep every limit of the envelope (the flown one judged with the same rules: a
limit the route or the flight without a shift already exceeds bounds the shift not to
make it worse).

Run: ``python benchmarks/bench_guard_rotorpy.py [--seeds 1]``; writes
``benchmarks/results/guard/rotorpy_pair.md`` and ``.json``.
"""

from __future__ import annotations

import argparse
import copy
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from pmol.cli import main as pmol
from pmol.io import read_shift
from pmol.limits import AIRFRAMES, check_flight, flight_quantities
from pmol.models import load_vehicle_models
from pmol.references import load_route
from pmol.sim.rotorpy import fly_rotorpy
from pmol.validate import read_toml

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(__file__).resolve().parent / "results" / "guard"
ENVELOPES = ("rotorpy-crazyflie", "crazyflie")


def pair(seed: int) -> dict:
    """``examples/rotorpy_transfer.toml`` with a Hummingbird source and a Crazyflie target."""
    d = read_toml(ROOT / "examples" / "rotorpy_transfer.toml")
    d = copy.deepcopy(d)
    d["name"] = "rotorpy-hummingbird-to-crazyflie"
    d.pop("iterations", None)
    d["truth"]["seed"] = seed
    d["truth"]["vehicles"] = {"A": {"rotorpy": "hummingbird"}, "B": {"rotorpy": "crazyflie"}}
    return d


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e[1:] ** 2, axis=1))))


def flown_check(route, pos, pos_free, shift, env, dt) -> list[str]:
    """The flown flight's breaches of ``env`` (the rules of :func:`pmol.limits.check_flight`,
    with the flown flight without a shift as the exemption)."""
    r0 = route[0]
    q = flight_quantities(pos - r0, route + shift - pos, shift, dt)
    qb = flight_quantities(pos_free - r0, route - pos_free, np.zeros_like(shift), dt)
    qr = flight_quantities(route - r0, np.zeros_like(route), np.zeros_like(route), dt)
    out = []
    for name in ("speed", "accel", "tilt", "lead", "shift_speed", "shift_accel"):
        if name == "accel":
            lim = np.array([env.axis_accel(i) or np.inf for i in range(3)])
        elif name == "tilt":
            lim = np.array([env.tilt or np.inf])
        else:
            lim = np.full(3, getattr(env, name) or np.inf)
        base = np.abs(qb[name])
        if name in ("speed", "accel", "tilt"):
            base = np.maximum(base, np.abs(qr[name]))
        allowed = np.where(base > lim, base * 1.02, lim)  # 2 %: the flown noise-free record
        worst = float(np.max(np.abs(q[name]) / allowed))
        if worst > 1.0:
            out.append(f"{name} {worst:.3g} x")
    return out


def run_case(seed: int, work: Path) -> dict:
    scen = work / "pair.toml"
    import tomli_w

    scen.write_text(tomli_w.dumps(pair(seed)))
    run_dir = work / "run"
    t0 = time.perf_counter()
    args = ["run", str(scen), "--out", str(run_dir), "--records", "--no-figures", "--quiet"]
    assert pmol(args) == 0
    wall_run = time.perf_counter() - t0
    learn = ["learn", "--from", str(run_dir / "records" / "source0.csv"), "--models",
             str(run_dir / "identified_A.toml"), str(run_dir / "identified_B.toml"),
             "--target", "B", "--route", str(scen), "--no-figures", "--quiet"]  # fmt: skip
    shifts: dict[str, np.ndarray] = {}
    codes: dict[str, int] = {}
    times: dict[str, float] = {}
    for label, extra in [("forced", ["--force"])] + [(e, ["--envelope", e]) for e in ENVELOPES]:
        out = work / label / "shift.csv"
        t0 = time.perf_counter()
        codes[label] = pmol([*learn, "--out", str(out), *extra])
        times[label] = time.perf_counter() - t0
        if codes[label] == 0:
            shifts[label] = read_shift(out).shift
    route, dt = load_route(scen)
    P = load_vehicle_models([run_dir / "identified_B.toml"], dt)["B"].discrete
    free = fly_rotorpy(route, dt, vehicle="crazyflie", start=route[0])
    rows = {"seed": seed, "run_s": wall_run, "no_shift_rms_m": _rms(route - free.pos)}
    forced = None
    for label, s in shifts.items():
        f = fly_rotorpy(route + s, dt, vehicle="crazyflie", start=route[0])  # at rest there
        e = _rms(route - f.pos)
        forced = e if label == "forced" else forced
        row = {"exit": codes[label], "flown_rms_m": e, "learn_s": times[label],
               "max_abs_shift_m": float(np.abs(s).max())}  # fmt: skip
        for env_name in ENVELOPES:
            env = AIRFRAMES[env_name]
            pred = check_flight(P, route, s, env)
            row[f"predicted_keeps_{env_name}"] = pred.ok
            row[f"flown_breaks_{env_name}"] = flown_check(route, f.pos, free.pos, s, env, dt)
        rows[label] = row
    for label in shifts:
        rows[label]["ratio_to_forced"] = rows[label]["flown_rms_m"] / forced if forced else None
    return rows


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=1)
    args = ap.parse_args()
    results = []
    for seed in range(args.seeds):
        with tempfile.TemporaryDirectory() as tmp:
            results.append(run_case(seed, Path(tmp)))
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "rotorpy_pair.json").write_text(json.dumps(results, indent=1))
    lines = [
        "# The physics guard on the RotorPy pair (Hummingbird -> Crazyflie)",
        "",
        "Flown in RotorPy; ratio = flown RMS error / the forced shift's. Predicted: the",
        "identified model's flight keeps the envelope; flown: RotorPy's flight does.",
        "",
        "| seed | shift | exit | flown RMS (m) | ratio | max shift (m) | predicted keeps "
        "rotorpy-crazyflie / crazyflie | flown breaks rotorpy-crazyflie / crazyflie |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(f"| {r['seed']} | no shift | | {r['no_shift_rms_m']:.4f} | | | | |")
        for label in ("forced", *ENVELOPES):
            if label not in r:
                continue
            x = r[label]
            lines.append(
                f"| {r['seed']} | {label} | {x['exit']} | {x['flown_rms_m']:.4f} | "
                f"{x['ratio_to_forced']:.3f} | {x['max_abs_shift_m']:.3f} | "
                f"{x['predicted_keeps_rotorpy-crazyflie']} / {x['predicted_keeps_crazyflie']} | "
                f"{', '.join(x['flown_breaks_rotorpy-crazyflie']) or 'none'} / "
                f"{', '.join(x['flown_breaks_crazyflie']) or 'none'} |"
            )
    (OUT / "rotorpy_pair.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
