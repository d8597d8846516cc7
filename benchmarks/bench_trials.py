"""Trial-to-trial ILC on one vehicle: trials needed to reach 5 % of the no-learning error.

Nominal model: the seed's training vehicle (2nd order, wn = 4 rad/s, zeta = 0.37);
truth: the same loop with an extra (attitude) pole at 20 rad/s. Route: the seed's
box (5 waypoints) as minimum-jerk segments of 1.5 s plus 1.5 s hold, dt = 0.01 s
(751 samples). Measurement noise 2 mm (white, per axis), several noise seeds.

Two starts per law: zero shift, and a transferred shift, for which the exact
inverse of the NOMINAL model stands in: ``s0 = inv(zP) adv((I - P) r)`` (what a
perfect transfer from other vehicles would give if the nominal model were true).

Each law is also checked before flying, with the nominal model and a 30 %
multiplicative uncertainty above 2 Hz (the robust monotonic condition), and on
the lifted trial map of the true loop (which a user does not have).

Run: ``python benchmarks/bench_trials.py [--quick]``; writes
``benchmarks/results/trials/trials.csv``, ``trials.md``, ``trials.json`` and
``trials.png`` (not with ``--quick``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small dense LAPACK calls: no thread contention

import argparse  # noqa: E402
import csv  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from pmol.ilc import IlcLaw, ilc_convergence, run_trials  # noqa: E402
from pmol.io import atomic_path, atomic_write_text  # noqa: E402
from pmol.models import VehicleModel  # noqa: E402
from pmol.references import Route  # noqa: E402

DT = 0.01
OUT = Path(__file__).resolve().parent / "results" / "trials"
BOX = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.5], [0, 0, 1]]
NOISE = 0.002
TARGET = 0.05
UNCERTAINTY = {"kind": "multiplicative", "bound": 0.3, "above_hz": 2.0}

# (label, law, q cutoff in Hz or None, gains)
LAWS = [
    ("P, kp=1, Q 0.3 Hz", "p", 0.3, {"kp": 1.0}),
    ("P, kp=3, no Q", "p", None, {"kp": 3.0}),
    ("PD, kp=1, kd=0.1 s, Q 0.5 Hz", "pd", 0.5, {"kp": 1.0, "kd": 0.1}),
    ("inverse, gamma=1, no Q", "inverse", None, {"gamma": 1.0}),
    ("inverse, gamma=0.5, Q 1 Hz", "inverse", 1.0, {"gamma": 0.5}),
    ("inverse, gamma=1, Q 2 Hz", "inverse", 2.0, {"gamma": 1.0}),
    ("inverse, gamma=1, Q 8 Hz", "inverse", 8.0, {"gamma": 1.0}),
    ("norm-optimal, lam=1e-6", "norm-optimal", None, {"lam": 1e-6}),
    ("norm-optimal, lam=1e-4", "norm-optimal", None, {"lam": 1e-4}),
    ("norm-optimal, lam=1e-3", "norm-optimal", None, {"lam": 1e-3}),
    ("norm-optimal, lam=1e-4, Q 5 Hz", "norm-optimal", 5.0, {"lam": 1e-4}),
]


def second(wn: float, zeta: float, pole: float | None = None) -> dict:
    num, den = [wn**2], [1.0, 2 * zeta * wn, wn**2]
    if pole is not None:
        num, den = list(np.convolve(num, [pole])), list(np.convolve(den, [1.0, pole]))
    e = {"num": num, "den": den}
    return {"x": e, "y": e, "z": e}


def fmt_trials(j: float | None) -> str:
    return "never" if j is None else f"{j:g}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="fewer seeds and trials (smoke run)")
    args = ap.parse_args()
    seeds = [0, 1] if args.quick else [0, 1, 2, 3, 4]
    trials = 6 if args.quick else 15
    nominal = VehicleModel.from_table("nominal", second(4.0, 0.37), DT)
    truth = VehicleModel.from_table("truth", second(4.0, 0.37, pole=20.0), DT)
    r = Route(BOX, "minjerk", 1.5, 1.5).sample(DT).deviation()
    N = r.shape[0]
    s_transfer = IlcLaw.design("inverse", nominal).update(
        np.zeros_like(r), r - nominal.discrete.run(r)
    )
    base = r - truth.discrete.run(r)
    base_rms1 = float(np.sqrt(np.mean(np.sum(base[1:] ** 2, axis=1))))
    print(f"route: {N} samples, no-learning RMS error from t1 = {1e3 * base_rms1:.1f} mm")

    rows, curves = [], {}
    for label, kind, q, gains in LAWS:
        law = IlcLaw.design(kind, nominal, q=q, **gains)
        check = ilc_convergence(nominal, law, N, uncertainty=UNCERTAINTY)
        on_truth = ilc_convergence(nominal, law, N, plant=truth)
        for start, s0 in (("zero", None), ("transferred", s_transfer)):
            rel, t_upd = [], []
            for seed in seeds:
                t0 = time.perf_counter()
                res = run_trials(
                    truth,
                    nominal,
                    r,
                    trials=trials,
                    law=law,
                    s0=s0,
                    noise_std=NOISE,
                    rng=np.random.default_rng(seed),
                    check="off",
                )
                t_upd.append((time.perf_counter() - t0) / trials)
                rel.append(res.rms_from_t1 / base_rms1)
            rel = np.array(rel)  # (seeds, trials)
            hits = [np.flatnonzero(x <= TARGET) for x in rel]
            needed = [int(h[0]) if h.size else None for h in hits]
            reached = [n for n in needed if n is not None]
            median_needed = float(np.median(reached)) if reached else None
            med = np.median(rel, axis=0)
            row = {
                "law": label,
                "start": start,
                "trials_to_5pct_median": median_needed,
                "seeds_reaching_5pct": len(reached),
                "trials_to_5pct_per_seed": needed,
                "relative_error_trial_0": float(med[0]),
                "relative_error_trial_1": float(med[1]),
                "relative_error_trial_3": float(med[3]),
                "relative_error_trial_5": float(med[min(5, trials - 1)]),
                "relative_error_last": float(med[-1]),
                "relative_error_best": float(med.min()),
                "nominal_robust_condition": check.robust_holds,
                "nominal_robust_value": check.robust,
                "truth_spectral_radius": on_truth.spectral_radius,
                "truth_sigma_max": on_truth.sigma_max,
                "truth_space": on_truth.space,
                "ms_per_trial": 1e3 * float(np.median(t_upd)),
            }
            rows.append(row)
            curves[(label, start)] = med
            print(
                f"{label:32s} {start:11s} to 5 %: {fmt_trials(median_needed):>5s}"
                f" {needed}  rel after 1/3/last: {med[1]:.4f} {med[3]:.4f} {med[-1]:.4f}"
                f"  robust(nominal+W) {check.robust:.3f}  truth rho {on_truth.spectral_radius:.4f}"
                f" sigma {on_truth.sigma_max:.4f}"
            )

    # long trials: the norm-optimal Riccati solution at N = 60 001 (10 min at 100 Hz)
    law = IlcLaw.design("norm-optimal", nominal, lam=1e-4)
    long_r = np.tile(r, (80, 1))[:60_001]
    h = long_r - truth.discrete.run(long_r)
    t0 = time.perf_counter()
    law.update(np.zeros_like(long_r), h)
    t_first = time.perf_counter() - t0
    t0 = time.perf_counter()
    law.update(np.zeros_like(long_r), h)
    t_next = time.perf_counter() - t0
    print(f"norm-optimal update at N = 60001: first {t_first:.2f} s (Riccati), next {t_next:.2f} s")
    if args.quick:
        return
    write(rows, curves, trials, seeds, base_rms1, N, t_first, t_next)


def write(rows, curves, trials, seeds, base_rms1, N, t_first, t_next) -> None:
    from matplotlib.figure import Figure

    OUT.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    fields = [k for k in rows[0] if k != "trials_to_5pct_per_seed"]
    w = csv.DictWriter(buf, fieldnames=fields + ["trials_to_5pct_per_seed"])
    w.writeheader()
    for row in rows:
        w.writerow(
            {
                **row,
                "trials_to_5pct_per_seed": " ".join(
                    fmt_trials(n) for n in row["trials_to_5pct_per_seed"]
                ),
            }
        )
    atomic_write_text(OUT / "trials.csv", buf.getvalue())
    meta = {
        "samples": N,
        "dt_s": DT,
        "noise_std_m": NOISE,
        "seeds": seeds,
        "trials": trials,
        "no_learning_rms_from_t1_m": base_rms1,
        "uncertainty": UNCERTAINTY,
        "norm_optimal_update_60001_samples_s": {"first_with_riccati": t_first, "next": t_next},
        "rows": rows,
    }
    atomic_write_text(OUT / "trials.json", json.dumps(meta, indent=2) + "\n")

    lines = [
        "# Trial-to-trial ILC: trials to reach 5 % of the no-learning error",
        "",
        f"Nominal 2nd-order model (wn = 4 rad/s, zeta = 0.37), 3rd-order truth (extra pole at "
        f"20 rad/s), minimum-jerk box route, {N} samples at dt = {DT} s, {1e3 * NOISE:g} mm noise, "
        f"{len(seeds)} noise seeds, {trials} flights. No-learning RMS error (from t1): "
        f"{1e3 * base_rms1:.1f} mm. 'Trials to 5 %' is the index of the first flight at or below "
        "5 % (= learning updates it took; 0: the start shift alone), median over the seeds "
        "that got there (how many did, in brackets). Relative errors are medians over the seeds. "
        "Transferred start: `s0 = inv(zP) adv((I - P) r)` with the NOMINAL model.",
        "",
        "Checks: *robust* is sup |Q| (|1 - zPL| + |zPL W|) on the nominal model with 30 % "
        "uncertainty above 2 Hz (what a user can compute); *truth rho / sigma* are the spectral "
        "radius and largest singular value of the exact lifted trial map on the true loop "
        "(error space without Q, shift space with Q).",
        "",
        "| law | start | trials to 5 % (seeds) | trial 0 | after 1 | after 3 | last | best "
        "| robust (nominal + W) | truth rho | truth sigma |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        ok = "holds" if row["nominal_robust_condition"] else "fails"
        pct = [
            f"{100 * row[k]:.3g} %"
            for k in (
                "relative_error_trial_0",
                "relative_error_trial_1",
                "relative_error_trial_3",
                "relative_error_last",
                "relative_error_best",
            )
        ]
        reach = f"{fmt_trials(row['trials_to_5pct_median'])} ({row['seeds_reaching_5pct']}/"
        reach += f"{len(seeds)})"
        lines.append(
            f"| {row['law']} | {row['start']} | {reach} | {' | '.join(pct)} | "
            f"{row['nominal_robust_value']:.3f} ({ok}) | {row['truth_spectral_radius']:.4f} | "
            f"{row['truth_sigma_max']:.6f} |"
        )
    lines += [
        "",
        "Reading the checks. The weight (30 % above 2 Hz) does not cover this truth near "
        "Nyquist, where the sampled 3rd-order loop differs from the 2nd-order model by several "
        "hundred per cent (sampling zero near -3.7 against -0.99): the un-filtered inverse "
        "passes the nominal robust check and diverges, and its exact lifted map on the truth "
        "(sigma 7.25) says so. Norm-optimal without Q fails the strict condition on the truth "
        "by 4e-5 (lam = 1e-4) to 2e-3 (lam = 1e-6), in a band 45-50 Hz where the phase "
        "mismatch exceeds 90 degrees and the law barely learns: no growth is visible; with a "
        "5 Hz Q the condition holds outright. P and PD with the one-sample advance need Q at "
        "0.3-0.5 Hz to converge (the loop's phase lag passes 90 degrees near wn = 0.64 Hz) and "
        "then stall at 44-72 %; a Q-filtered law also filters the transferred start shift, so "
        "a low-bandwidth Q throws the transfer away (15 % at trial 0, 72 % after one update). "
        "The Q-filtered inverse stalls at 4-8 %: the causal inverse amplifies 2 mm of noise to "
        "tens of m near Nyquist (pole at -0.99) and Q lets a few mm through, mostly at the "
        "start of the trial.",
        "",
        f"Norm-optimal update (Riccati, exact) at N = 60 001 samples: {t_first:.2f} s for the "
        f"first (gains), {t_next:.2f} s for each next trial.",
        "",
    ]
    atomic_write_text(OUT / "trials.md", "\n".join(lines))

    fig = Figure(figsize=(11, 4.2), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    from matplotlib import colormaps

    colors = colormaps["turbo"]
    for ax, start in zip(axes, ("zero", "transferred"), strict=True):
        for i, (label, *_rest) in enumerate(LAWS):
            med = curves[(label, start)]
            style = "-" if "norm-optimal" in label else ("--" if "inverse" in label else ":")
            ax.semilogy(
                np.arange(trials),
                np.clip(med, 1e-4, 1e3),
                style,
                marker=".",
                color=colors(i / max(1, len(LAWS) - 1)),
                label=label,
            )
        ax.axhline(TARGET, color="k", lw=0.8)
        ax.set_title(f"{start} start shift")
        ax.set_xlabel("trial")
        ax.set_ylim(1e-3, 1e2)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_ylabel("RMS error from $t_1$ / no learning (median over seeds)")
    axes[1].legend(fontsize=7, loc="upper right")
    with atomic_path(OUT / "trials.png") as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    for name in ("trials.csv", "trials.json", "trials.md", "trials.png"):
        (OUT / name).chmod(0o644)  # the atomic temporary files are private


if __name__ == "__main__":
    main()
