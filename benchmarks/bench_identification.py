"""Compare identification methods on simulated flights of known closed loops.

Run: ``python benchmarks/bench_identification.py [--seeds 3]``

Each case is one output axis of a known continuous closed loop, simulated with
python-control (ZOH at 100 Hz) from the default multisine excitation of
:func:`pmol.identification.design_excitation` (60 s, 0.1-5 Hz, 0.5 m, 2 m/s,
8 m/s^2), with 2 mm white measurement noise. Every method fits the true order
on the first 70 % and is scored on the last 30 %: NRMSE fit (%), the largest
relative error of a pole (nearest found pole to each true pole) and the wall
time. The subspace methods need the optional packages sippy_unipi and nfoursid.
"""

from __future__ import annotations

import argparse
import time

import control
import numpy as np

from pmol.errors import PmolError
from pmol.identification import design_excitation, identify

DT = 0.01
D2 = [1.0, 2.96, 16.0]
CASES = {
    "2nd order": ({(0, 0): ([16.0], D2)}, "x", 2, False),
    "3rd, lag 20 rad/s": ({(0, 0): ([320.0], np.convolve(D2, [1, 20.0]))}, "x", 3, False),
    "3rd, lag 12 rad/s": ({(0, 0): ([192.0], np.convolve(D2, [1, 12.0]))}, "x", 3, False),
    "coupled zy": ({(1, 1): ([16.0], D2), (1, 2): ([0.8, 0.0], D2)}, "y", 2, True),
}
METHODS = ("oe", "arx", "n4sid", "moesp", "nfoursid")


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--noise", type=float, default=0.002)
    args = parser.parse_args()
    ex = design_excitation(
        DT, 60.0, band_hz=(0.1, 5.0), amplitude=0.5, max_speed=2.0, max_accel=8.0
    )
    print(f"{'case':20s} {'method':9s} {'fit %':>14s} {'pole err %':>16s} {'time s':>8s}")
    for case, (truth, ax, order, coupling) in CASES.items():
        i = "xyz".index(ax)
        true_poles = np.roots(truth[(i, i)][1])
        for method in METHODS:
            fits, errs, times, fails = [], [], [], []
            for seed in range(args.seeds):
                y = simulate(truth, ex.route, DT, args.noise, np.random.default_rng(seed))
                t0 = time.perf_counter()
                try:
                    m = identify(
                        ex.route,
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
                    fails.append(type(exc).__name__ + ": " + str(exc)[:70])
                    continue
                times.append(time.perf_counter() - t0)
                fits.append(m.axes[ax].fit)
                errs.append(100 * pole_error(m.axes[ax].poles, true_poles))
            if fits:
                print(
                    f"{case:20s} {method:9s} {np.min(fits):6.1f}-{np.max(fits):6.1f} "
                    f"{np.min(errs):7.1f}-{np.max(errs):7.1f} {np.mean(times):8.2f}"
                    + (f"  ({len(fails)} refused)" if fails else "")
                )
            else:
                print(f"{case:20s} {method:9s} refused: {fails[0]}")


if __name__ == "__main__":
    main()
