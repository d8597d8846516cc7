"""Noisy demo flights through the default robust filter and the flyability guard.

The demo scenario (the seed's unified study) without ``[limits]``, the truth equal
to the models, position noise of 0, 1 mm and 1 cm (seeds 1..5), the source one
sample ahead (``lead = 1``: a causal low pass) or recorded (``lead = "all"``: zero
phase), and, for comparison, no robust filter. Writes
``benchmarks/results/guard/noise.{md,json}``: the target's RMS error as a share of
no learning, the largest shift, its chatter, the filter chosen, the guard's verdict.

Run: ``python benchmarks/bench_guard.py``.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from pmol.scenario import (
    builtin_text,  # noqa: E402
    parse_scenario,  # noqa: E402
    run_scenario,  # noqa: E402
)
from pmol.signals import rms_error
from pmol.validate import tomllib  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "guard"
SEEDS = (1, 2, 3, 4, 5)


def case(noise: float, lead, robust: str, seed: int) -> dict:
    d = tomllib.loads(builtin_text("seed_unified"))
    d.pop("limits")
    d["truth"] = {"noise_std": noise, "seed": seed}
    d["sources"][0]["lead"] = lead
    d["learning"]["robust_filter"] = {"kind": robust}
    res = run_scenario(parse_scenario(d), guard="warn")
    g = res.guard["target"]
    rf = res.metrics()["robust_filter"]
    return {
        "ratio": rms_error(res.target.error) / rms_error(res.target_nolearn.error),
        "max_shift_m": g.max_abs_shift_m,
        "chatter_m": g.chatter_rms_m,
        "ok": g.ok,
        "filter": rf["kind"],
        "cutoff_hz": rf["cutoff_hz"],
    }


def main() -> None:
    rows = []
    for robust in ("auto", "none"):
        for lead in (1, "all"):
            for noise in (0.0, 0.001, 0.01):
                runs = [case(noise, lead, robust, s) for s in SEEDS]
                rows.append(
                    {
                        "robust_filter": robust,
                        "lead": lead,
                        "noise_m": noise,
                        "ratio_median": float(np.median([r["ratio"] for r in runs])),
                        "ratio_max": float(np.max([r["ratio"] for r in runs])),
                        "max_shift_m": float(np.max([r["max_shift_m"] for r in runs])),
                        "chatter_m": float(np.max([r["chatter_m"] for r in runs])),
                        "guard_ok": sum(r["ok"] for r in runs),
                        "filters": sorted({r["filter"] for r in runs}),
                        "cutoff_hz": [r["cutoff_hz"] for r in runs],
                        "seeds": len(runs),
                    }
                )
                print(rows[-1])
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "noise.json").write_text(json.dumps(rows, indent=1))
    lines = [
        "# Noisy demo flights: robust filter and flyability guard",
        "",
        "Demo scenario without `[limits]`, truth = models, seeds 1-5 "
        "(`python benchmarks/bench_guard.py`). Ratio: target RMS error with learning / "
        "without (true error, all samples). Max shift and chatter: the worst seed. "
        "Guard: seeds whose shift the flyability guard accepts.",
        "",
        "| robust filter | lead | noise | ratio (median, worst) | max shift (m) | "
        "chatter (m) | guard | filter chosen | cutoff (Hz) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        cut = [c for c in r["cutoff_hz"] if c is not None]
        cuts = f"{min(cut):.3g}-{max(cut):.3g}" if cut else "-"
        lines.append(
            f"| {r['robust_filter']} | {r['lead']} | {1000 * r['noise_m']:g} mm | "
            f"{100 * r['ratio_median']:.3g} %, {100 * r['ratio_max']:.3g} % | "
            f"{r['max_shift_m']:.3g} | {r['chatter_m']:.3g} | {r['guard_ok']}/{r['seeds']} | "
            f"{', '.join(r['filters'])} | {cuts} |"
        )
    (OUT / "noise.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
