"""Time per ILC update of every law: pmol's recursions against dense lifted matrices.

Model: the peer's (IterativeLearningControl2.jl) double-mass servo under its PID,
reference to position ``Gr``, on x, y and z (18 states), ``dt = 0.02`` s; the
error is its ``funnysin`` route run on x for ``N`` samples through the truth
(``Jl = 1.5``). For each law (``p``, ``pd``, ``inverse``, ``norm-optimal``,
``gradient``, ``model-free``; no ``Q``) and ``N`` in 472, 5,000 and 60,000:

* pmol: :meth:`IlcLaw.update` (the model-free law's two probe flights are the
  linear truth run by :meth:`DiscreteSS.run`, so its time includes them); the
  design (:meth:`IlcLaw.design`, and the Riccati gains of norm-optimal) separately;
* dense: the same law as the peer computes it, on lifted ``(N - 1) x (N - 1)``
  matrices of one axis (the loop is decoupled) applied to the three channels:
  build ``L`` once (norm-optimal: ``(Pa'Pa + lam I)^-1 Pa'``, ``O(N^3)``; the
  peer rebuilds it on every update), then each update is ``u + L e`` (model-free:
  two lifted truth products for the probes). Dense is skipped where its matrices
  would not fit in memory: 60,000 samples need 28.8 GB per matrix.

The two results are compared (largest difference of the updates). OpenBLAS runs
on one thread. Median of ``--repeats`` updates (fewer at 60,000).

Also the noise recipe of norm-optimal ILC (``--recipe``): the error floor against lam,
rho and Q on the peer's reference case with measurement noise.

Run: ``python benchmarks/bench_ilc.py [--quick] [--recipe]``; writes
``benchmarks/results/ilc/bench.md``, ``bench.json`` (and ``recipe.md``, ``recipe.json``).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from scipy import linalg  # noqa: E402

from _common import median_time
from pmol.ilc import IlcLaw  # noqa: E402
from pmol.io import atomic_write_text  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import ilc_peer as peer  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "ilc"
#: dense matrices above this size (bytes, one matrix) are not built
DENSE_LIMIT = 2.5e9
LAWS = [
    ("p", {"kp": 0.5}),
    ("pd", {"kp": 0.5, "kd": 0.01}),
    ("inverse", {"gamma": 0.5}),
    ("norm-optimal", {"lam": 1e-4}),
    ("gradient", {"beta": 0.5}),
    ("model-free", {"alpha": 1.0, "beta": 0.5}),
]


def route(n: int) -> np.ndarray:
    r = np.zeros((n, 3))
    r[:, 0] = peer.funnysin(np.arange(n) * peer.TS)
    return r


def dense_update(kind: str, g: dict, L: np.ndarray, s: np.ndarray, h: np.ndarray):
    """One dense update of the reachable samples, ``u + L e``; model-free by its probes."""
    if kind == "model-free":  # y~ - y^ = Pt (alpha J h), time reversed, times beta / alpha
        y = L @ (g["alpha"] * h[::-1][:-1])
        return s[:-1] + (g["beta"] / g["alpha"]) * y[::-1]
    return s[:-1] + L @ h[1:]


def dense_gain(kind: str, g: dict, h1: np.ndarray) -> np.ndarray:
    """The law's lifted ``L`` on ``m`` reachable samples, one axis, built densely."""
    m = h1.size
    Pa = peer.toeplitz(h1)
    if kind == "p":
        return g["kp"] * np.eye(m)
    if kind == "pd":
        d = np.zeros(m)
        d[0], d[1] = g["kp"] + g["kd"] / peer.TS, -g["kd"] / peer.TS
        return peer.toeplitz(d)
    if kind == "inverse":
        return g["gamma"] * linalg.solve_triangular(Pa, np.eye(m), lower=True)
    if kind == "norm-optimal":
        return np.linalg.solve(Pa.T @ Pa + g["lam"] * np.eye(m), Pa.T)
    return g["beta"] * Pa.T  # gradient


def bench(sizes: list[int], repeats: int) -> list[dict]:
    model, truth = peer.vehicle("Gr"), peer.vehicle("Gr", True)
    rows = []
    for n in sizes:
        r = route(n)
        h = r - truth.discrete.run(r)
        s = np.zeros((n, 3))
        probe = truth.discrete.run  # the probe flights of model-free: the linear truth
        rep = repeats if n <= 5000 else max(1, repeats // 3)
        m = n - 1
        dense_bytes = 8.0 * m * m
        mk = peer.markov(peer.discrete("Gr"), n + 1)[1 : m + 1]  # z Gr, one axis
        mk_t = peer.markov(peer.discrete("Gr", True), n + 1)[1 : m + 1]
        for kind, g in LAWS:
            t0 = time.perf_counter()
            law = IlcLaw.design(kind, model, **g)
            if kind == "norm-optimal":
                law.solver(m)
            t_design = time.perf_counter() - t0
            law.update(s, h, probe)  # warm the caches (chunk operators)
            t_upd, u = median_time(partial(law.update, s, h, probe), rep)
            row = {
                "law": kind,
                "N": n,
                "pmol_design_s": t_design,
                "pmol_update_s": t_upd,
                "pmol_us_per_sample": 1e6 * t_upd / n,
            }
            if dense_bytes * (3 if kind == "norm-optimal" else 1) > DENSE_LIMIT:
                need = dense_bytes * (3 if kind == "norm-optimal" else 1) / 1e9
                row["dense"] = f"skipped: {need:.1f} GB of dense matrices (limit 2.5 GB)"
            else:
                t0 = time.perf_counter()
                # model-free: the truth lifted, for the probes' flights
                L = peer.toeplitz(mk_t) if kind == "model-free" else dense_gain(kind, g, mk)
                t_build = time.perf_counter() - t0
                upd = partial(dense_update, kind, g, L, s, h)
                t_dense, ud = median_time(upd, rep)
                row |= {
                    "dense_build_s": t_build,
                    "dense_update_s": t_dense,
                    "dense_us_per_sample": 1e6 * t_dense / n,
                    "max_abs_diff": float(np.abs(u[:-1] - ud).max()),
                    "scale": float(np.abs(ud).max()),
                }
                del L
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def fmt(x: float) -> str:
    if x >= 1:
        return f"{x:.2f} s"
    if x >= 1e-3:
        return f"{1e3 * x:.2f} ms"
    return f"{1e6 * x:.0f} us"


def write_bench(rows: list[dict]) -> None:
    lines = [
        "# ILC: time per update, pmol's recursions vs dense lifted matrices",
        "",
        f"Model: the peer's Gr (double-mass servo + PID), 3 axes, 18 states, dt = {peer.TS} s.",
        "No Q. Dense: one axis lifted (N-1)x(N-1), applied to the 3 channels; its build",
        "(norm-optimal: the O(N^3) solve the peer repeats at every update) is separate.",
        f"OpenBLAS 1 thread; {platform.processor() or platform.machine()}, numpy {np.__version__}.",
        "",
        "| law | N | pmol update | pmol design | dense update | dense build | max diff |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        if "dense" in r:
            dense = f"{r['dense']} | - | -"
        else:
            rel = r["max_abs_diff"] / max(r["scale"], 1e-300)
            dense = f"{fmt(r['dense_update_s'])} | {fmt(r['dense_build_s'])} | {rel:.1e} (rel)"
        lines.append(
            f"| {r['law']} | {r['N']} | {fmt(r['pmol_update_s'])} | "
            f"{fmt(r['pmol_design_s'])} | {dense} |"
        )
    lines.append("")
    OUT.mkdir(parents=True, exist_ok=True)
    atomic_write_text(OUT / "bench.md", "\n".join(lines))
    atomic_write_text(OUT / "bench.json", json.dumps(rows, indent=1))


def recipe() -> list[dict]:
    """Norm-optimal ILC at the setpoint with noise: the error floor against lam, rho and Q.

    The peer's reference case (nominal Gr, truth Jl = 1.5), 25 trials; the floor is
    the RMS true error (x, from t_1) over trials 20-24, mean of 3 noise seeds. The
    predicted noise floor of a mode learned with gain g = |P|^2 / (|P|^2 + lam) is
    sigma sqrt(g / (2 - g)) (e_{j+1} = (1 - g) e_j - g n_j); |Gr| is about 1 in band.
    """
    from pmol.ilc import run_trials

    gr, truth = peer.vehicle("Gr"), peer.vehicle("Gr", True)
    r = peer.reference3()
    rows = []
    for noise in (0.0, 0.005, 0.02):
        for lam, rho, q in [
            (1e-4, 0.0, None),
            (1e-2, 0.0, None),
            (1.0, 0.0, None),
            (4.0, 0.0, None),
            (1.0, 1e-2, None),
            (1.0, 1e-1, None),
            (1e-4, 0.0, 2.0),
            (1.0, 0.0, 2.0),
        ]:
            floors, shifts = [], []
            for seed in range(3 if noise else 1):
                res = run_trials(
                    truth,
                    gr,
                    r,
                    law="norm-optimal",
                    lam=lam,
                    rho=rho,
                    q=q,
                    trials=25,
                    noise_std=noise,
                    rng=np.random.default_rng(seed),
                    check="off",
                )
                e = res.errors[20:, 1:, 0]
                floors.append(float(np.sqrt(np.mean(e**2))))
                shifts.append(float(np.abs(res.shifts[20:]).max()))
            g = 1.0 / (1.0 + lam)
            row = {
                "noise": noise,
                "lam": lam,
                "rho": rho,
                "q_hz": q,
                "rms_error_trials_20_24": float(np.mean(floors)),
                "predicted_noise_floor": noise * float(np.sqrt(g / (2 - g))),
                "max_shift": float(np.mean(shifts)),
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
    lines = [
        "# Norm-optimal ILC: lam, rho and Q against measurement noise",
        "",
        "The peer's reference case (nominal Gr, truth Jl = 1.5, funnysin, 472 samples,",
        "shift at the setpoint), 25 trials, white noise on the measured position (std, m).",
        "Floor: RMS of the true x error from t_1 over trials 20-24, mean of 3 noise seeds.",
        "Predicted noise floor: sigma sqrt(g / (2 - g)), g = 1 / (1 + lam) (|Gr| ~ 1 in band).",
        "",
        "| noise (m) | lam | rho | Q | RMS error, trials 20-24 (m) | predicted noise floor (m) "
        "| max abs shift (m) |",
        "|---|---|---|---|---|---|---|",
    ]
    for x in rows:
        qs = "-" if x["q_hz"] is None else f"{x['q_hz']:g} Hz"
        lines.append(
            f"| {x['noise']:g} | {x['lam']:g} | {x['rho']:g} | {qs} | "
            f"{x['rms_error_trials_20_24']:.5f} | {x['predicted_noise_floor']:.5f} | "
            f"{x['max_shift']:.3f} |"
        )
    lines.append("")
    OUT.mkdir(parents=True, exist_ok=True)
    atomic_write_text(OUT / "recipe.md", "\n".join(lines))
    atomic_write_text(OUT / "recipe.json", json.dumps(rows, indent=1))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 472 and 5,000 only")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--recipe", action="store_true", help="also the noise recipe table")
    ap.add_argument("--only-recipe", action="store_true")
    a = ap.parse_args()
    if not a.only_recipe:
        sizes = [472, 5000] if a.quick else [472, 5000, 60000]
        write_bench(bench(sizes, a.repeats))
    if a.recipe or a.only_recipe:
        recipe()


if __name__ == "__main__":
    main()
