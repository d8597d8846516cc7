"""Transfer between nonlinear quadrotors flown in RotorPy: one shot, and one ILC trial.

Each case identifies both vehicles from excitation flights of their RotorPy
truth, learns the target's shift from the source's recorded flight (exact law,
bounded inverse, 4 Hz robust low pass), flies it, then improves once from the
target's own first flight (norm-optimal ILC). Several noise seeds per case.

Cases:

* ``payload``: ``examples/rotorpy_transfer.toml``: a Crazyflie teaches a
  Crazyflie carrying a 30 % payload its controller does not know about.
* ``hummingbird``: a Crazyflie teaches a Hummingbird (another airframe and
  controller) on the same scaled route.

Published anchors on real quadrotors (error reduction against no learning):
about 43 % for learned DNN reference adjustment on unseen routes (Li, Zhou,
Schoellig 2017), 60 to 70 % lower transfer error than direct transfer (Helwa,
Schoellig 2017), 74 % first-iteration reduction (Pereida, Helwa, Schoellig 2018).

Run: ``python benchmarks/bench_rotorpy.py [--seeds 3]``; writes
``benchmarks/results/rotorpy/rotorpy.md``, ``.json`` and ``.png``.
"""

from __future__ import annotations

import argparse
import copy
import json
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from pmol.scenario import parse_scenario, run_scenario
from pmol.signals import rms_error
from pmol.validate import read_toml

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(__file__).resolve().parent / "results" / "rotorpy"


def cases() -> dict[str, dict]:
    payload = read_toml(ROOT / "examples" / "rotorpy_transfer.toml")
    humming = copy.deepcopy(payload)
    humming["name"] = "rotorpy-crazyflie-to-hummingbird"
    humming["truth"]["vehicles"]["B"] = {"rotorpy": "hummingbird"}
    return {"payload": payload, "hummingbird": humming}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    rows = []
    keep = {}
    for name, data in cases().items():
        for seed in range(args.seeds):
            d = copy.deepcopy(data)
            d["truth"]["seed"] = seed
            t0 = time.perf_counter()
            res = run_scenario(parse_scenario(d))
            wall = time.perf_counter() - t0
            rms = res.metrics()["trials"]["rms_error_m"]
            base = rms_error(res.target_nolearn.error)
            row = {
                "case": name,
                "seed": seed,
                "no_learning_rms_m": base,
                "transfer_rms_m": rms[0],
                "one_trial_rms_m": rms[1],
                "transfer_reduction": 1 - rms[0] / base,
                "one_trial_reduction": 1 - rms[1] / base,
                "source_rms_m": rms_error(res.sources[0].error),
                "identified_fit_percent": {
                    v: {a: round(f, 2) for a, f in m.fit.items()} for v, m in res.identified.items()
                },
                "wall_s": wall,
            }
            rows.append(row)
            keep.setdefault(name, res)
            print(
                f"{name:12s} seed {seed}: no learning {1e3 * base:7.1f} mm, transfer "
                f"{1e3 * rms[0]:6.1f} mm ({100 * row['transfer_reduction']:5.1f} % less), "
                f"+1 trial {1e3 * rms[1]:6.1f} mm ({100 * row['one_trial_reduction']:5.1f} % "
                f"less)  [{wall:.0f} s]"
            )
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "rotorpy.json").write_text(json.dumps(rows, indent=2) + "\n")
    lines = [
        "# Transfer between RotorPy quadrotors",
        "",
        "Both vehicles identified from 40 s excitation flights; exact law, bounded inverse, "
        "4 Hz robust low pass, `max_shift` 1 m, 1 mm position noise; RMS over the whole "
        "flight (3-D). Reduction = 1 - RMS / RMS without learning.",
        "",
        "| case | seeds | no learning (mm) | transfer (mm) | reduction | + 1 ILC trial (mm) | "
        "reduction |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in cases():
        r = [x for x in rows if x["case"] == name]

        def f(k, r=r):
            return np.array([x[k] for x in r])

        lines.append(
            f"| {name} | {len(r)} | {1e3 * f('no_learning_rms_m').mean():.1f} | "
            f"{1e3 * f('transfer_rms_m').mean():.1f} | "
            f"{100 * f('transfer_reduction').min():.1f}-{100 * f('transfer_reduction').max():.1f} %"
            f" | {1e3 * f('one_trial_rms_m').mean():.1f} | "
            f"{100 * f('one_trial_reduction').min():.1f}-"
            f"{100 * f('one_trial_reduction').max():.1f} % |"
        )
    lines += [
        "",
        "Published anchors (real quadrotors): 43 % (Li, Zhou, Schoellig 2017, DNN reference "
        "adjustment, unseen routes); 60-70 % lower than direct transfer (Helwa, Schoellig "
        "2017); 74 % first-iteration reduction (Pereida, Helwa, Schoellig 2018).",
    ]
    (OUT / "rotorpy.md").write_text("\n".join(lines) + "\n")
    fig = Figure(figsize=(11, 3.8 * len(keep)), constrained_layout=True)
    axs = fig.subplots(len(keep), 1, squeeze=False)[:, 0]
    for ax, res in zip(axs, keep.values(), strict=True):
        t = res.target.t
        tr = res.trials
        ax.plot(
            t,
            np.linalg.norm(res.target_nolearn.error, axis=1),
            "--",
            color="#d1495b",
            label="no learning",
        )
        ax.plot(t, np.linalg.norm(tr.errors[0], axis=1), color="#e08a00", label="transfer")
        ax.plot(t, np.linalg.norm(tr.errors[1], axis=1), color="#1f5fbf", label="+ 1 ILC trial")
        ax.set_ylabel("|error| (m)")
        ax.set_title(res.scenario.name, fontsize=10)
        ax.grid(True, color="0.9")
        ax.legend(fontsize=8, frameon=False)
    axs[-1].set_xlabel("time (s)")
    fig.savefig(OUT / "rotorpy.png", dpi=120)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
