"""Benchmark: time per constrained ILC update against the unconstrained norm-optimal one.

One update after a flown trial, at N = 472, 2,000, 5,000 and 20,000 samples (dt = 0.02 s),
on a decoupled 3-axis loop (2nd order, wn = 6 rad/s, zeta = 0.7; the truth flown is
wn = 5 rad/s, so the error is a model error) along a figure-eight (x: 1.5 sin, y: 0.75 sin
of twice the rate, z at rest) whose speed 2.1 m/s and acceleration 3.5 m/s^2 peak above
the limits below. Per N, in one run:

* ``riccati``: the unconstrained norm-optimal update, ``IlcLaw.update`` (Riccati, O(N));
* ``dense``: the same update by a dense lifted solve ``(P'P + lam I)^-1 P' e`` per axis
  (the peer's approach; up to N = 5,000, one repeat at 5,000);
* ``qp, no bound active``: :func:`pmol.ilc.constrained_update` with a wide
  ``max_shift`` only (the QP's overhead);
* ``qp, binding``: the same with ``max_shift`` 0.3 m, ``max_speed`` 2.0 m/s,
  ``max_accel`` 3.2 m/s^2, a geofence box on x (|x| <= 1.52 m) and an overshoot of
  0.02 m, all active.

Recorded: wall time (median of ``--repeats``), QP status and iterations (PIQP, the
default), active bound-samples, and the largest violation of any bound by the update
(setpoint quantities, and outputs on the prediction), relative to the bound (<= 0: met).
Run ``python benchmarks/bench_ilc_constrained.py [--quick]``; writes
``benchmarks/results/trials/constrained.{md,json}``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from _common import median_time, second_order_table
from pmol.ilc import IlcLaw, TrialBounds, block_toeplitz, constrained_update  # noqa: E402  # noqa: E402
from pmol.io import atomic_write_text  # noqa: E402
from pmol.limits import setpoint_quantities  # noqa: E402
from pmol.models import VehicleModel  # noqa: E402

DT = 0.02
LAM = 1e-4
OUT = Path(__file__).resolve().parent / "results" / "trials"
NS = (472, 2000, 5000, 20000)
DENSE_MAX = 5000
BINDING = TrialBounds(
    max_shift=0.3,
    max_speed=2.0,
    max_accel=3.2,
    geofence_min=[-1.52, -10.0, -10.0],
    geofence_max=[1.52, 10.0, 10.0],
    max_overshoot=0.02,
)
WIDE = TrialBounds(max_shift=100.0)


def loop(name: str, wn: float, zeta: float) -> VehicleModel:
    return VehicleModel.from_table(name, second_order_table(wn, zeta), DT)


def route(n: int) -> np.ndarray:
    t = np.arange(n) * DT
    w = 1.4  # rad/s: 2.1 m/s peak on x at 1.5 m
    ramp = np.clip(t / 2.0, 0, 1) ** 2  # start from rest
    return np.column_stack(
        [1.5 * ramp * np.sin(w * t), 0.75 * ramp * np.sin(2 * w * t), np.zeros(n)]
    )


def dense_update(P: VehicleModel, s: np.ndarray, h: np.ndarray) -> np.ndarray:
    """``s + (Pa'Pa + lam I)^-1 Pa' h[1:]`` per axis on the N - 1 reachable samples."""
    m = h.shape[0] - 1
    Pa = block_toeplitz(P.discrete.advanced().markov(m)[:, :1, :1])
    K = np.linalg.solve(Pa.T @ Pa + LAM * np.eye(m), Pa.T)
    u = s[:-1] + (K @ h[1:])
    return np.vstack([u, u[-1:]])


def worst_violation(P, r, s_next, sol, b: TrialBounds) -> float:
    q = setpoint_quantities(r, s_next, DT)
    worst = max(float(np.max(np.abs(q[k])) / v - 1) for k, v in b.setpoint_limits.items())
    if b.bounds_outputs:
        lo, hi = b.output_box(r)
        y = sol.outputs[1:]
        over = np.maximum(y - hi, lo - y) / np.maximum(np.abs(np.r_[lo, hi]).max(), 1.0)
        worst = max(worst, float(over.max()))
    return worst


def bench(n: int, repeats: int) -> list[dict]:
    P, T = loop("P", 6.0, 0.7), loop("T", 5.0, 0.7)
    r = route(n)
    s = np.zeros((n, 3))
    h = r - T.discrete.run(r)
    law = IlcLaw.design("norm-optimal", P, lam=LAM)
    rows = []
    t, s_ric = median_time(lambda: law.update(s, h), repeats)
    rows.append({"N": n, "method": "riccati (unconstrained)", "time_s": t})
    if n <= DENSE_MAX:
        t, s_den = median_time(lambda: dense_update(P, s, h), 1 if n > 2000 else repeats)
        err = float(np.max(np.abs(s_den[:-1] - s_ric[:-1])))
        rows.append({"N": n, "method": "dense lifted (unconstrained)", "time_s": t,
                     "max_diff_to_riccati_m": err})  # fmt: skip
    for label, b in (("qp, no bound active", WIDE), ("qp, binding", BINDING)):
        t, sol = median_time(
            lambda b=b: constrained_update(P.discrete, r, h, s, b, lam=LAM), repeats
        )
        row = {
            "N": n,
            "method": label,
            "time_s": t,
            "qp_status": str(sol.solver.status),
            "qp_iterations": int(sol.solver.iterations),
            "qp_solve_time_s": float(sol.solver.solve_time),
            "active_samples": int(sol.active_samples),
            "worst_violation_rel": worst_violation(P, r, sol.shift, sol, b),
        }
        if b is WIDE:
            row["max_diff_to_riccati_m"] = float(np.max(np.abs(sol.shift[:-1] - s_ric[:-1])))
        rows.append(row)
    return rows


def markdown(rows: list[dict]) -> str:
    lines = [
        "# Constrained ILC: time per update",
        "",
        "`python benchmarks/bench_ilc_constrained.py` (see its docstring). One update of a "
        "3-axis decoupled loop (axis by axis), dt = 0.02 s, lam = 1e-4; median wall time; "
        "PIQP. `worst violation` is relative to the bound (<= 0: every bound met by the "
        "update, outputs on its prediction).",
        "",
        "| N | method | time (s) | per sample (us) | QP status (iters) | active samples | "
        "worst violation | max diff to Riccati (m) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        qp = f"{r['qp_status']} ({r['qp_iterations']})" if "qp_status" in r else ""
        lines.append(
            f"| {r['N']} | {r['method']} | {r['time_s']:.4g} | {1e6 * r['time_s'] / r['N']:.3g} | "
            f"{qp} | {r.get('active_samples', '')} | "
            f"{'' if 'worst_violation_rel' not in r else format(r['worst_violation_rel'], '.2g')}"
            f" | {'' if 'max_diff_to_riccati_m' not in r else format(r['max_diff_to_riccati_m'], '.2g')} |"  # noqa: E501
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 472 only, no files written")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    rows = []
    for n in (472,) if args.quick else NS:
        rows += bench(n, args.repeats)
        print(markdown([r for r in rows if r["N"] == n]).splitlines()[-4:], flush=True)
    md = markdown(rows)
    print(md)
    if not args.quick:
        OUT.mkdir(parents=True, exist_ok=True)
        atomic_write_text(OUT / "constrained.md", md)
        atomic_write_text(OUT / "constrained.json", json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
