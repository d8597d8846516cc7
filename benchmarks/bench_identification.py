"""Compare identification methods on simulated flights of known closed loops.

Run: ``python benchmarks/bench_identification.py [--seeds 10] [--out DIR]``
(results: ``benchmarks/results/identification/``)

Each case is one output axis of a known continuous closed loop, simulated with
python-control (ZOH at 100 Hz) from the default multisine excitation of
:func:`pmol.identification.design_excitation` (60 s, 0.1-5 Hz, 0.5 m, 2 m/s,
8 m/s^2), with 2 mm white measurement noise. Every method fits the true order;
the last 30 % is held out. Scores: NRMSE fit (%) on the held-out part, the
largest relative error of a pole (nearest found pole to each true pole) and
the wall time (median over seeds). The subspace methods need the optional
packages sippy_unipi and nfoursid.

"Mid-flight" cases start the record with the setpoint 0.44 m away from the
position, each signal taken from its first sample (as ``identify(flight)``
does with a log cut from a flight; issue 7: an offset-fitting output error
returned -22.8 instead of -12 rad/s there). The pmol 0.1 figures (same cases,
seeds 0-9, its ``oe``) are quoted in the results for comparison.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import control
import numpy as np

from pmol.errors import PmolError
from pmol.identification import design_excitation, identify

DT = 0.01
D2 = [1.0, 2.96, 16.0]
D3 = np.convolve([1.0, 7.2, 36.0], [1.0, 12.0])  # the loop: -12, -3.6 +- 4.8j
# case: (truth {(out, in): (num, den)}, output axis, order, coupling, setpoint offset at t0)
CASES = {
    "2nd order": ({(0, 0): ([16.0], D2)}, "x", 2, False, 0.0),
    "3rd, lag 20 rad/s": ({(0, 0): ([320.0], np.convolve(D2, [1, 20.0]))}, "x", 3, False, 0.0),
    "3rd, lag 12 rad/s": ({(0, 0): ([192.0], np.convolve(D2, [1, 12.0]))}, "x", 3, False, 0.0),
    "coupled zy": ({(1, 1): ([16.0], D2), (1, 2): ([0.8, 0.0], D2)}, "y", 2, True, 0.0),
    "3rd mid-flight 0.44 m": ({(0, 0): ([D3[-1]], D3)}, "x", 3, False, 0.44),
    "3rd + zy mid-flight": (
        {(1, 1): ([D3[-1]], D3), (1, 2): ([0.5, 0.0], [1.0, 3.0, 4.0])},
        "y",
        3,
        True,
        0.44,
    ),
}
METHODS = ("oe", "arx", "n4sid", "moesp", "nfoursid")
#: pmol 0.1 (common-denominator MISO output error with a fitted offset, no initial
#: state), same cases, seeds 0-9: fit %, pole error % median and max.
PMOL_01 = {
    "2nd order": "fit 97.9-98.1 %, pole error median 0.06 %, mean 0.05 %, max 0.08 %",
    "3rd, lag 20 rad/s": "fit 97.9-98.1 %, pole error median 10.1 %, mean 15.8 %, max 38.4 %",
    "3rd, lag 12 rad/s": "fit 97.9-98.0 %, pole error median 3.27 %, mean 4.54 %, max 11.3 %",
    "coupled zy": "fit 98.1-98.2 %, pole error median 0.04 %, mean 0.04 %, max 0.07 %",
    "3rd mid-flight 0.44 m": "fit 95.5-95.7 %, pole error median 4.15 %, mean 4.37 %, max 12.4 %",
    "3rd + zy mid-flight": "fit 94.9-95.0 %, pole error median 79.5 %, mean 79.5 %, max 79.6 %",
}


def simulate(entries, u, dt, noise, rng):
    y = np.zeros_like(u)
    t = np.arange(u.shape[0]) * dt
    for (i, j), (num, den) in entries.items():
        sysd = control.sample_system(control.tf(num, den), dt, method="zoh")
        y[:, i] += control.forced_response(sysd, T=t, U=u[:, j]).outputs
    return y + noise * rng.standard_normal(y.shape)


def pole_error(found, true):
    found = np.asarray(found, complex)
    return max(np.min(np.abs(found - p)) / abs(p) for p in np.asarray(true, complex))


def run_case(ex, truth, ax, order, coupling, offset, method, seeds, noise):
    i = "xyz".index(ax)
    true_poles = np.roots(truth[(i, i)][1])
    fits, errs, times, fails = [], [], [], []
    for seed in range(seeds):
        u = ex.route.copy()
        u[:, i] += offset  # at rest at 0, the record's setpoint starts `offset` away
        y = simulate(truth, u, DT, noise, np.random.default_rng(seed))
        if offset:  # as a log cut from a flight: each signal from its first sample
            u, y = u - u[0], y - y[0]
        t0 = time.perf_counter()
        try:
            m = identify(
                u,
                y,
                DT,
                method=method,
                order=order,
                axes=ax,
                coupling=coupling,
                min_fit=-1e9,
                dc_gain_range=None,
            )
        except (PmolError, ImportError) as exc:
            fails.append(type(exc).__name__ + ": " + str(exc)[:90])
            continue
        times.append(time.perf_counter() - t0)
        fits.append(m.axes[ax].fit)
        errs.append(100 * pole_error(m.axes[ax].poles, true_poles))
    return fits, errs, times, fails


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--noise", type=float, default=0.002)
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--out", default=None, help="directory for identification.md/.json")
    args = parser.parse_args()
    ex = design_excitation(
        DT, 60.0, band_hz=(0.1, 5.0), amplitude=0.5, max_speed=2.0, max_accel=8.0
    )
    rows = []
    print(f"{'case':22s} {'method':9s} {'fit %':>13s} {'pole err % median, max':>26s} time s")
    for case, (truth, ax, order, coupling, offset) in CASES.items():
        for method in args.methods.split(","):
            fits, errs, times, fails = run_case(
                ex, truth, ax, order, coupling, offset, method, args.seeds, args.noise
            )
            row = {"case": case, "method": method, "seeds": args.seeds, "refused": len(fails)}
            if fits:
                row.update(
                    fit_min=float(np.min(fits)),
                    fit_max=float(np.max(fits)),
                    pole_err_median=float(np.median(errs)),
                    pole_err_mean=float(np.mean(errs)),
                    pole_err_max=float(np.max(errs)),
                    time_median_s=float(np.median(times)),
                )
                line = (
                    f"{case:22s} {method:9s} {row['fit_min']:6.1f}-{row['fit_max']:6.1f} "
                    f"{row['pole_err_median']:12.1f} {row['pole_err_max']:12.1f} "
                    f"{row['time_median_s']:7.2f}" + (f"  ({len(fails)} refused)" if fails else "")
                )
            else:
                row["why"] = fails[0]
                line = f"{case:22s} {method:9s} refused: {fails[0]}"
            print(line)
            rows.append(row)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "identification.json").write_text(
            json.dumps(
                {"noise_m": args.noise, "dt": DT, "rows": rows, "pmol_0.1": PMOL_01}, indent=1
            )
        )
        lines = [
            "# Identification methods on known closed loops",
            "",
            f"`python benchmarks/bench_identification.py --seeds {args.seeds} --out {args.out}`: "
            f"60 s multisine at dt = {DT} s, {1000 * args.noise:g} mm noise, true order given, "
            "last 30 % held out, seeds 0..{}.".format(args.seeds - 1),
            "",
            "| case | method | held-out fit % | pole error % median | mean | max | time s "
            "| refused |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            if "fit_min" in r:
                lines.append(
                    f"| {r['case']} | {r['method']} | {r['fit_min']:.1f}-{r['fit_max']:.1f} | "
                    f"{r['pole_err_median']:.2f} | {r['pole_err_mean']:.2f} | "
                    f"{r['pole_err_max']:.2f} | "
                    f"{r['time_median_s']:.2f} | {r['refused']} |"
                )
            else:
                lines.append(
                    f"| {r['case']} | {r['method']} | - | - | - | - | - | all: {r['why'][:60]} |"
                )
        lines += ["", "pmol 0.1 on the same cases (`oe`):", ""]
        lines += [f"- {k}: {v}" for k, v in PMOL_01.items()]
        (out / "identification.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
