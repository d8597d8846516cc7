"""Benchmark: solve time of :func:`pmol.limits.constraints.constrain_shift` versus N.

Run ``python benchmarks/bench_constraints.py`` (options: ``--sizes``, ``--vehicle``,
``--window``, ``--osqp``). For each flight length N (3 axes, all three limits
active) it reports the wall time of the constrained QP, the interior-point
iterations, and the time as a ratio against a baseline measured in the same
process: the unconstrained causal computation of the shift (the learner's
one-sample-advanced inverse run over the route, plus one run of ``P`` for the
tracking cost), which is what the learner pays without limits. A log-log slope
of the solve time against N near 1 means linear scaling.

The route is a random min-jerk waypoint route (seeded generator) sampled at
100 Hz; ``s_hat`` is the exact inverse shift, which asks for setpoint
accelerations of ~100 m/s^2, so the limits are active on every segment.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pmol.limits.constraints import constrain_shift, setpoint_quantities, tracking_cost
from pmol.models.vehicle import VehicleModel
from pmol.references.routes import Route

DT = 0.01
LIMITS = {"max_shift": 0.15, "max_speed": 1.3, "max_accel": 10.0}
VEHICLES = {
    # the seed's target vehicle: decoupled second-order loops (solved axis by axis)
    "decoupled": {ax: {"num": [36.0], "den": [1.0, 7.2, 36.0]} for ax in "xyz"},
    # a coupled loop (z setpoint moves y, x setpoint moves z): one 3-axis QP
    "coupled": {
        "x": {"num": [25.0], "den": [1.0, 6.0, 25.0]},
        "y": {"num": [16.0], "den": [1.0, 4.8, 16.0]},
        "z": {"num": [36.0], "den": [1.0, 8.4, 36.0]},
        "coupling": {
            "zy": {"num": [0.8, 0.0], "den": [1.0, 6.0, 9.0]},
            "xz": {"num": [-0.5, 0.0], "den": [1.0, 5.0, 6.0]},
        },
    },
}


def route(n: int, rng: np.random.Generator) -> np.ndarray:
    segments = int(np.ceil(n * DT / 1.5)) + 1
    wp = np.cumsum(rng.uniform(-1.0, 1.0, (segments + 1, 3)), axis=0)
    return Route(wp, "minjerk", 1.5, 0.0).sample(DT).positions[:n]


def baseline(P, ref) -> tuple[np.ndarray, float]:
    """The unconstrained causal shift and the time it takes (best of 3)."""
    inv = P.advanced().inverse()
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        rd = ref - ref[:1]
        s_hat = inv.run(np.vstack([rd[1:], rd[-1:]])) - rd
        P.run(rd + s_hat)  # its nominal tracking
        best = min(best, time.perf_counter() - t0)
    return s_hat, best


def check(ref, shift) -> None:
    q = setpoint_quantities(ref, shift, DT)
    for name, lim in LIMITS.items():
        peak = np.max(np.abs(q[name]))
        assert peak <= lim, f"{name}: {peak} > {lim}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 3000, 10000, 30000, 60000])
    ap.add_argument("--vehicle", choices=sorted(VEHICLES) + ["both"], default="both")
    ap.add_argument("--window", type=int, default=0, help="also run receding windows of W")
    ap.add_argument("--osqp", type=int, default=0, help="also run OSQP for N up to this")
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    names = sorted(VEHICLES) if args.vehicle == "both" else [args.vehicle]
    for name in names:
        P = VehicleModel.from_table(name, VEHICLES[name], DT).discrete
        print(f"\nvehicle {name!r} ({P.n_states} states), limits {LIMITS}")
        head = (
            f"{'N':>7} {'solver':>15} {'time s':>8} {'us/sample':>9} {'iters':>6} {'QPs':>4} "
            f"{'baseline ms':>11} {'ratio':>8} {'active':>7} {'cost: clipped*  QP (m^2)':>24}"
        )
        print(head)
        print("  (* s_hat clipped to max_shift only, which still breaks the speed/accel limits)")
        rng = np.random.default_rng(args.seed)
        rows = []
        for n in args.sizes:
            ref = route(n, rng)
            s_hat, t_base = baseline(P, ref)
            runs = [("interior-point", {})]
            if args.window:
                runs.append((f"window {args.window}", {"window": args.window}))
            if args.osqp and n <= args.osqp:
                runs.append(("osqp", {"solver": "osqp"}))
            for label, kw in runs:
                t0 = time.perf_counter()
                res = constrain_shift(P, ref, s_hat, DT, **LIMITS, **kw)
                elapsed = time.perf_counter() - t0
                check(ref, res.shift)
                clip = np.clip(s_hat, -LIMITS["max_shift"], LIMITS["max_shift"])
                c_clip = tracking_cost(P, ref, clip)
                print(
                    f"{n:>7} {label:>15} {elapsed:>8.3f} {1e6 * elapsed / n:>9.1f} "
                    f"{res.solver.iterations:>6} {res.solver.windows:>4} {1e3 * t_base:>11.3f} "
                    f"{elapsed / t_base:>8.0f} {res.active_samples:>7} "
                    f"{c_clip:>14.2f} {res.cost_constrained:>9.2f}",
                    flush=True,
                )
                if label == "interior-point":
                    rows.append((n, elapsed))
        if len(rows) >= 2:
            n_arr, t_arr = np.array(rows).T
            slope = np.polyfit(np.log(n_arr), np.log(t_arr), 1)[0]
            print(f"log-log slope of the interior-point time against N: {slope:.2f}")


if __name__ == "__main__":
    main()
