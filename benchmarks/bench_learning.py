"""Learning + simulation of long flights: recursions versus lifted matrices.

A 10-minute flight at 100 Hz (60 001 samples) with 4 sources: fly the sources,
learn the target's shift with the exact law and fly the target, all as
recursions. The baseline is the same computation with lifted (Toeplitz)
matrices, run in the same process on flights cut to what it can handle; both are
timed on the same cut flights, and the recursions also at growing lengths to
show linear scaling.

Run: ``python benchmarks/bench_learning.py [--quick]``; writes
``benchmarks/results/learning.md`` and ``learning.json``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from _common import best_time, second_order_table
from pmol.models import VehicleModel
from pmol.references import Route
from pmol.transfer import SourceTerm, combine_terms

DT = 0.01
OUT = Path(__file__).resolve().parent / "results"


MODELS = {
    "target": second_order_table(6.0, 0.6),
    "s0": second_order_table(4.0, 0.37),
    "s1": second_order_table(5.0, 0.5),
    "s2": second_order_table(3.5, 0.45),
    "s3": {
        **second_order_table(4.5, 0.4),
        "coupling": {"zy": {"num": [0.5, 0.0], "den": [1.0, 6.0, 9.0]}},
    },
}
SCALES = [[2.0, 0.5, 0.5], [1.0, 1.0, 1.0], [0.5, 2.0, 1.0], [1.5, 1.5, 0.8]]
LEADS = [1, 2, 5, 10]


def route(duration: float) -> np.ndarray:
    """A long minimum-jerk route through pseudo-random waypoints (deviation)."""
    rng = np.random.default_rng(0)
    seg = 1.5
    m = max(2, int(duration / seg))
    w = np.cumsum(rng.uniform(-1, 1, size=(m, 3)), axis=0)
    w[0] = 0
    r = Route(w, "minjerk", seg, 0.0).sample(DT).deviation()
    n = int(round(duration / DT)) + 1
    return r[:n] if r.shape[0] >= n else np.vstack([r, np.repeat(r[-1:], n - r.shape[0], 0)])


def recursive(models, rd):
    """Fly the sources, learn and fly the target, as recursions."""
    terms = []
    for k in range(4):
        P = models[f"s{k}"]
        lam = np.asarray(SCALES[k])
        h = rd * lam - P.discrete.run(rd * lam)
        terms.append(SourceTerm(P, lam, h, np.zeros_like(rd), 0.25, LEADS[k], f"s{k}"))
    res = combine_terms("exact", models["target"], terms)
    y = models["target"].discrete.run(rd + res.shift)
    return res.shift, rd - y


def _toeplitz(H):
    n = H.shape[0]
    L = np.zeros((3 * n, 3 * n))
    for k in range(n):
        idx = np.arange(n - k)
        for i in range(3):
            for j in range(3):
                L[3 * (idx + k) + i, 3 * idx + j] = H[k, i, j]
    return L


def lifted(models, rd):
    """The same computation with lifted matrices and dense solves."""
    n = rd.shape[0]
    eye = np.eye(3 * n)
    tgt = models["target"].discrete
    Pt = _toeplitz(tgt.markov(n))
    Pa = _toeplitz(tgt.advanced().markov(n))
    total = np.zeros(3 * n)
    for k in range(4):
        Pk = _toeplitz(models[f"s{k}"].discrete.markov(n))
        lam = np.tile(SCALES[k], n)
        rk = (rd * SCALES[k]).ravel()
        h = rk - Pk @ rk
        w = (eye - Pt) @ (np.linalg.solve(eye - Pk, h) / lam)
        adv = np.concatenate([w[3:], w[-3:]])
        total += 0.25 * np.linalg.solve(Pa, adv)
    total[-3:] = total[-6:-3]  # the law holds the last sample (it moves no output inside)
    y = Pt @ (rd.ravel() + total)
    return total.reshape(n, 3), rd - y.reshape(n, 3)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="smaller sizes (for a smoke run)")
    args = ap.parse_args()
    models = {k: VehicleModel.from_table(k, v, DT) for k, v in MODELS.items()}
    cut = [2.0, 5.0] if args.quick else [2.0, 5.0, 10.0]
    rows = []
    for dur in cut:
        rd = route(dur)
        t_rec, (s_rec, e_rec) = best_time(lambda rd=rd: recursive(models, rd))
        t_lift, (s_lift, e_lift) = best_time(lambda rd=rd: lifted(models, rd), 1)
        diff = float(np.abs(s_rec - s_lift).max() / np.abs(s_lift).max())
        rows.append(
            {
                "duration_s": dur,
                "samples": rd.shape[0],
                "recursive_s": t_rec,
                "lifted_s": t_lift,
                "ratio_lifted_over_recursive": t_lift / t_rec,
                "relative_shift_difference": diff,
                "max_error_from_t1_recursive_m": float(np.abs(e_rec[1:]).max()),
            }
        )
        print(
            f"{dur:6.1f} s  N={rd.shape[0]:6d}  recursive {t_rec * 1e3:8.1f} ms  "
            f"lifted {t_lift * 1e3:9.1f} ms  ratio {t_lift / t_rec:8.1f}  "
            f"shift diff {diff:.1e}"
        )
    scaling = []
    for dur in [60.0, 150.0] if args.quick else [60.0, 150.0, 300.0, 600.0]:
        rd = route(dur)
        t_rec, (_, e_rec) = best_time(lambda rd=rd: recursive(models, rd), 2)
        scaling.append(
            {
                "duration_s": dur,
                "samples": rd.shape[0],
                "recursive_s": t_rec,
                "us_per_sample": 1e6 * t_rec / rd.shape[0],
                "max_error_from_t1_m": float(np.abs(e_rec[1:]).max()),
            }
        )
        print(
            f"{dur:6.1f} s  N={rd.shape[0]:6d}  recursive {t_rec:7.3f} s  "
            f"{1e6 * t_rec / rd.shape[0]:6.2f} us/sample  max error {np.abs(e_rec[1:]).max():.1e}"
        )
    # the lifted cost grows like N^3: extrapolate from its largest measured size
    big = rows[-1]
    full = scaling[-1]
    extrap = big["lifted_s"] * (full["samples"] / big["samples"]) ** 3
    summary = {
        "rows": rows,
        "scaling": scaling,
        "lifted_extrapolated_full_flight_s": extrap,
        "ratio_lifted_extrapolated_over_recursive_full_flight": extrap / full["recursive_s"],
        "us_per_sample_spread": [
            min(r["us_per_sample"] for r in scaling),
            max(r["us_per_sample"] for r in scaling),
        ],
        # slope and intercept of a straight-line fit: the cost is fixed + linear in N
        "fit_fixed_s_and_us_per_sample": list(
            np.polyfit([r["samples"] for r in scaling], [r["recursive_s"] for r in scaling], 1)[
                ::-1
            ]
            * [1.0, 1e6]
        ),
    }
    OUT.mkdir(parents=True, exist_ok=True)
    if not args.quick:
        (OUT / "learning.json").write_text(json.dumps(summary, indent=2) + "\n")
        lines = [
            "# Learning + simulation: recursions vs lifted matrices",
            "",
            "4 sources, exact law, dt = 0.01 s, same process, best of repeats.",
            "",
            "| flight (s) | samples | recursive (ms) | lifted (ms) | lifted / recursive | "
            "shift difference (rel.) |",
            "|---|---|---|---|---|---|",
        ]
        for r in rows:
            lines.append(
                f"| {r['duration_s']:g} | {r['samples']} | {1e3 * r['recursive_s']:.1f} | "
                f"{1e3 * r['lifted_s']:.0f} | {r['ratio_lifted_over_recursive']:.0f} | "
                f"{r['relative_shift_difference']:.1e} |"
            )
        lines += [
            "",
            "| flight (s) | samples | recursive (s) | us per sample | max error from t1 (m) |",
            "|---|---|---|---|---|",
        ]
        for r in scaling:
            lines.append(
                f"| {r['duration_s']:g} | {r['samples']} | {r['recursive_s']:.3f} | "
                f"{r['us_per_sample']:.2f} | {r['max_error_from_t1_m']:.1e} |"
            )
        fixed, slope = summary["fit_fixed_s_and_us_per_sample"]
        lines += [
            "",
            f"Straight-line fit of the recursion: {1e3 * fixed:.0f} ms fixed (filter "
            f"design) + {slope:.2f} us per sample (linear in N).",
        ]
        lines += [
            "",
            f"Lifted, extrapolated (N^3) to the 10-minute flight: {extrap:.3g} s, "
            f"{summary['ratio_lifted_extrapolated_over_recursive_full_flight']:.3g} x the "
            "recursion.",
        ]
        (OUT / "learning.md").write_text("\n".join(lines) + "\n")
        print("\n".join(lines))


if __name__ == "__main__":
    main()
