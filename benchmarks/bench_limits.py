"""Benchmark: the limits QP on pmol's stage-wise interior point against Clarabel, one run.

Run ``python benchmarks/bench_limits.py`` (``--quick``: N = 1,000 only). It needs no git
history: every solver runs in this process, in this run, on the same problem.

The problem (the one :func:`pmol.limits.constrain_shift` solves): for N =
1,000, 10,000 and 60,000 samples at 100 Hz, on a decoupled loop (the seed's target
vehicle on three axes) and a coupled one (``tests/conftest.py`` ``COUPLED``), the learned
shift ``s_hat`` is the exact inverse of a random min-jerk route, which asks for about
100 m/s^2, so ``max_shift`` 0.15 m, ``max_speed`` 1.3 m/s and ``max_accel`` 10 m/s^2 all
bind. The QP is ``min sum_{k>=1} |P d|^2 + w |d|^2`` over ``d = s - s_hat`` with the
three limits on the commanded setpoint ``c = r + s`` (at rest at ``r_0`` before the
flight), ``w = 1e-6``.

Solvers (all given the same stage-wise data):

* **clarabel** (the baseline): Clarabel on a sparse state-space form of the QP written in
  this file (variables ``(d, x)``, the dynamics as equality rows, the limits as rows), at
  pmol's tolerances (1e-10);
* **ocp**: :func:`pmol.limits.solve_stage_qp`, compiled Riccati backend (numba);
  its one-off compilation (or cache load) is timed apart, on a 50-sample problem;
* **ocp-schur**: the same interior point on its numpy + LAPACK backend (no numba), at
  N <= 10,000 unless ``--schur-all``;
* **piqp**: today's default path (PIQP on pmol's general sparse form,
  ``pmol.limits.make_solver``), for reference.

Recorded per run: wall time and CPU time of this process (median of ``--repeats`` below
N = 60,000, one run at 60,000), both as a ratio to Clarabel's in the same run, the
iterations, the objective relative to Clarabel's, the largest difference of the shift
relative to Clarabel's, and the largest limit excess of the returned shift (relative to
the limit; <= 0: none). The machine is shared (2 cores, other jobs): the load average is
recorded, and the CPU-time ratio is the fairer one. Results:
``benchmarks/results/limits/limits.{md,json}``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy import sparse  # noqa: E402

from pmol.limits import BandedQP, StageQP, make_solver, solve_stage_qp  # noqa: E402
from pmol.models import VehicleModel  # noqa: E402
from pmol.references import Route  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "limits"
DT = 0.01
W_SHIFT = 1e-6
LIMITS = {"max_shift": 0.15, "max_speed": 1.3, "max_accel": 10.0}
VEHICLES = {
    "decoupled": {ax: {"num": [36.0], "den": [1.0, 7.2, 36.0]} for ax in "xyz"},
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
SOLVERS = ["clarabel", "ocp", "ocp-schur", "piqp"]
TARGET = {"time_s": 2.0, "ratio": 0.10, "N": 60000}


# -- the problem ----------------------------------------------------------------------------


def route(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    segments = int(np.ceil(n * DT / 1.5)) + 1
    wp = np.cumsum(rng.uniform(-1.0, 1.0, (segments + 1, 3)), axis=0)
    return Route(wp, "minjerk", 1.5, 0.0).sample(DT).positions[:n]


def exact_shift(P, ref) -> np.ndarray:
    """The unconstrained shift of the exact inverse (the learner's one-sample-advanced inverse)."""
    rd = ref - ref[:1]
    return P.advanced().inverse().run(np.vstack([rd[1:], rd[-1:]])) - rd


def stage_problem(P, ref, s_hat) -> StageQP:
    """The limits QP in the stage-wise form: ``u = d = s - s_hat``, ``u_{-1} = u_{-2} = 0``."""
    n = ref.shape[0]
    c = ref + s_hat
    ext = np.vstack([ref[:1], ref[:1], c])  # at rest at r_0 before the flight
    d1 = np.diff(ext, axis=0)
    v, a = LIMITS["max_speed"] * DT, LIMITS["max_accel"] * DT**2
    mask = np.ones(n)
    mask[0] = 0.0  # y_0 = C x_0: no shift moves it (D = 0)
    return StageQP(
        A=P.A, B=P.B, C=P.C, D=P.D, N=n, R=np.full(P.n_inputs, W_SHIFT), mask=mask,
        u_lo=-LIMITS["max_shift"] - s_hat, u_hi=LIMITS["max_shift"] - s_hat,
        du_lo=-v - d1[1:], du_hi=v - d1[1:],
        ddu_lo=-a - np.diff(d1, axis=0), ddu_hi=a - np.diff(d1, axis=0),
    )  # fmt: skip


def problem(vehicle: str, n: int, seed: int = 7):
    P = VehicleModel.from_table(vehicle, VEHICLES[vehicle], DT).discrete
    ref = route(n, seed)
    s_hat = exact_shift(P, ref)
    return P, ref, s_hat, stage_problem(P, ref, s_hat)


def excess(ref, shift) -> float:
    """Largest limit excess of ``ref + shift``, relative to the limit (<= 0: none)."""
    c = ref + shift
    ext = np.vstack([ref[:1], ref[:1], c])
    d1 = np.diff(ext, axis=0)
    vals = {
        "max_shift": np.abs(shift),
        "max_speed": np.abs(d1[1:]) / DT,
        "max_accel": np.abs(np.diff(d1, axis=0)) / DT**2,
    }
    return max(float(np.max(vals[k]) / v - 1.0) for k, v in LIMITS.items())


def objective(qp: StageQP, u: np.ndarray) -> float:
    """The QP's objective at ``u``, from a simulation written here."""
    y = _simulate(qp, u)
    return float(np.sum(qp.mask[:, None] * y**2) + np.sum(qp.R * u**2))


def _simulate(qp: StageQP, u: np.ndarray) -> np.ndarray:
    x = np.zeros(qp.A.shape[0])
    y = np.empty((qp.N, qp.C.shape[0]))
    A, B, C, D = qp.A, qp.B, qp.C, qp.D
    for k in range(qp.N):
        y[k] = C @ x + D @ u[k]
        x = A @ x + B @ u[k]
    return y


# -- the baseline: Clarabel on a sparse state-space form written here ------------------------


def clarabel_solve(qp: StageQP) -> dict:
    """Variables ``(u_0..u_{N-1}, x_0..x_N)``; dynamics as a zero cone, limits as rows."""
    import clarabel

    n, nu, _ = qp.dims
    N = qp.N
    nU, nX = N * nu, (N + 1) * n
    I_N = sparse.identity(N, format="csr")
    U = sparse.hstack([sparse.identity(nU), sparse.csr_matrix((nU, nX))], format="csr")
    Xk = sparse.hstack([sparse.csr_matrix((N * n, nU)), sparse.identity(N * n),
                        sparse.csr_matrix((N * n, n))], format="csr")  # fmt: skip
    Y = (
        sparse.kron(I_N, sparse.csr_matrix(qp.C)) @ Xk
        + sparse.kron(I_N, sparse.csr_matrix(qp.D)) @ U
    )
    M = sparse.kron(sparse.diags(qp.mask), sparse.identity(qp.C.shape[0]))
    P = 2.0 * (Y.T @ M @ Y + U.T @ sparse.kron(I_N, sparse.diags(qp.R)) @ U)
    q = np.zeros(nU + nX)
    X0 = sparse.hstack([sparse.csr_matrix((n, nU)), sparse.identity(n),
                        sparse.csr_matrix((n, N * n))], format="csr")  # fmt: skip
    Xn = sparse.hstack([sparse.csr_matrix((N * n, nU + n)), sparse.identity(N * n)], format="csr")
    dyn = Xn - sparse.kron(I_N, sparse.csr_matrix(qp.A)) @ Xk
    dyn = dyn - sparse.kron(I_N, sparse.csr_matrix(qp.B)) @ U
    Aeq = sparse.vstack([X0, dyn], format="csr")
    beq = np.zeros(Aeq.shape[0])
    D1 = sparse.kron(sparse.identity(N) - sparse.eye(N, k=-1), sparse.identity(nu))
    rows = [U, D1 @ U, D1 @ D1 @ U]
    lo = np.concatenate([qp.u_lo.ravel(), qp.du_lo.ravel(), qp.ddu_lo.ravel()])
    hi = np.concatenate([qp.u_hi.ravel(), qp.du_hi.ravel(), qp.ddu_hi.ravel()])
    G = sparse.vstack(rows, format="csr")
    A = sparse.vstack([Aeq, G, -G], format="csc")
    b = np.concatenate([beq, hi, -lo])
    cones = [clarabel.ZeroConeT(Aeq.shape[0]), clarabel.NonnegativeConeT(2 * G.shape[0])]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.tol_gap_abs = settings.tol_gap_rel = settings.tol_feas = 1e-10
    Pu = sparse.triu(P, format="csc")
    sol = clarabel.DefaultSolver(Pu, q, A, b, cones, settings).solve()
    z = np.asarray(sol.x)
    return {"status": str(sol.status).split(".")[-1], "iterations": int(sol.iterations),
            "u": z[:nU].reshape(N, nu)}  # fmt: skip


# -- the solvers ------------------------------------------------------------------------------


def run(solver: str, P, ref, s_hat, qp: StageQP) -> dict:
    """One solve; wall and CPU time of the solve alone (the set-up of the data excluded)."""
    if solver == "piqp":
        bq = BandedQP(P, qp.N, dt=DT, limits=LIMITS, input_weight=W_SHIFT)
        data = bq.vectors(x0=np.zeros(P.n_states), centre=s_hat, c_known=ref + s_hat,
                          cp=np.vstack([ref[:1], ref[:1]]))  # fmt: skip
        t0, c0 = time.perf_counter(), time.process_time()
        r = make_solver("piqp", bq).solve(data)
        t, c = time.perf_counter() - t0, time.process_time() - c0
        u = bq.decision(r.z) if r.z is not None else None
        return {"time_s": t, "cpu_s": c, "status": r.status, "iterations": r.iterations, "u": u}
    t0, c0 = time.perf_counter(), time.process_time()
    if solver == "clarabel":
        out = clarabel_solve(qp)
    else:
        backend = "riccati" if solver == "ocp" else "schur"
        r = solve_stage_qp(qp, {"backend": backend})
        out = {"status": r.status, "iterations": r.iterations, "u": r.u}
    out["time_s"], out["cpu_s"] = time.perf_counter() - t0, time.process_time() - c0
    return out


def warm_up() -> float:
    """Compile (or load from the cache) the Riccati kernels: the one-off cost, in s.

    Both the generic kernels and the ones specialised to the benchmark's stage sizes (which
    the large problems use), on 50-sample problems of the same models.
    """
    if not _have_numba():
        return float("nan")
    t0 = time.perf_counter()
    for vehicle in VEHICLES:
        _, _, _, qp = problem(vehicle, 50)
        solve_stage_qp(qp)
        solve_stage_qp(qp, {"specialise": 0})
    return time.perf_counter() - t0


def bench(sizes, repeats, solvers, schur_all) -> list[dict]:
    rows = []
    for vehicle in VEHICLES:
        for n in sizes:
            P, ref, s_hat, qp = problem(vehicle, n)
            reps = 1 if n >= 60000 else repeats
            runs: dict[str, list] = {s: [] for s in solvers}
            for _ in range(reps):  # round-robin: the machine's load falls on all alike
                for s in solvers:
                    if s == "ocp" and not _have_numba():
                        continue
                    if s == "ocp-schur" and n > 10000 and not schur_all:
                        continue
                    runs[s].append(run(s, P, ref, s_hat, qp))
            base = runs["clarabel"]
            t_base = statistics.median(r["time_s"] for r in base)
            c_base = statistics.median(r["cpu_s"] for r in base)
            u_base = base[0]["u"]
            o_base = objective(qp, u_base)
            for s in solvers:
                if not runs[s]:
                    continue
                r0 = runs[s][0]
                t = statistics.median(r["time_s"] for r in runs[s])
                c = statistics.median(r["cpu_s"] for r in runs[s])
                u = r0["u"]
                row = {
                    "vehicle": vehicle, "N": n, "solver": s, "runs": len(runs[s]),
                    "time_s": t, "cpu_s": c, "time_ratio": t / t_base, "cpu_ratio": c / c_base,
                    "iterations": r0["iterations"], "status": r0["status"],
                    "load": os.getloadavg()[0],
                }  # fmt: skip
                if u is not None:
                    o = objective(qp, u)
                    row["objective"] = o
                    row["objective_rel"] = (o - o_base) / abs(o_base)
                    row["shift_diff_rel"] = float(
                        np.max(np.abs(u - u_base)) / np.max(np.abs(u_base))
                    )
                    row["excess"] = excess(ref, s_hat + u)
                rows.append(row)
                print(_line(row), flush=True)
    return rows


def _fmt(v, spec):
    return "" if v is None or (isinstance(v, float) and not np.isfinite(v)) else format(v, spec)


def _line(r) -> str:
    return (
        f"| {r['vehicle']} | {r['N']:,} | {r['solver']} | {_fmt(r['time_s'], '.3g')} | "
        f"{_fmt(r['cpu_s'], '.3g')} | {_fmt(r['time_ratio'], '.3f')} | "
        f"{_fmt(r['cpu_ratio'], '.3f')} | {r['iterations']} | "
        f"{_fmt(r.get('objective_rel'), '+.1e')} | {_fmt(r.get('shift_diff_rel'), '.1e')} | "
        f"{_fmt(r.get('excess'), '.1e')} | {r['status']} | {r['load']:.1f} |"
    )


def write(rows, compile_s, sizes) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    meta = {
        "limits": LIMITS, "dt": DT, "weight_shift": W_SHIFT, "sizes": sizes,
        "numba": _numba_version(), "compile_or_cache_load_s": compile_s,
        "cpu_count": os.cpu_count(), "python": sys.version.split()[0], "target": TARGET,
    }  # fmt: skip
    (OUT / "limits.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1) + "\n")
    head = (
        "| loop | N | solver | wall (s) | CPU (s) | wall / Clarabel | CPU / Clarabel | "
        "iterations | objective - Clarabel (rel.) | shift diff. (rel.) | excess | status | load |\n"
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|\n"
    )
    lines = [
        "# Limits QP: pmol's stage-wise interior point against Clarabel\n",
        f"Limits {LIMITS}, dt = {DT} s, shift weight {W_SHIFT}, random min-jerk route, "
        "s_hat = exact inverse (all three limits bind). Each solver gets the same stage-wise "
        "problem; Clarabel (the baseline) solves a sparse state-space form written in the "
        "benchmark; times are of the solve alone, medians of the runs (one run at N = 60,000), "
        "the solvers taking turns. Ratios are to Clarabel in the same run. The machine has "
        f"{os.cpu_count()} cores shared with other jobs (load average in the last column): "
        "wall times include waiting for a core, the CPU-time ratio is the fairer one. "
        "Excess: the largest limit violation of the returned shift relative to the limit "
        "(<= 0: none).\n",
        f"numba {meta['numba']}; the kernels' one-off compilation or cache load: "
        f"{_fmt(compile_s, '.2f')} s (not in the times).\n",
        head + "\n".join(_line(r) for r in rows) + "\n",
        "## Against the target (issue 18: N = 60,000 in at most 2 s, at most 0.10 of Clarabel)\n",
    ]
    for r in rows:
        if r["solver"] == "ocp" and r["N"] == TARGET["N"]:
            ok_t = r["time_s"] <= TARGET["time_s"]
            ok_r = r["time_ratio"] <= TARGET["ratio"]
            lines.append(
                f"- {r['vehicle']}: {r['time_s']:.2f} s wall ({'met' if ok_t else 'not met'}), "
                f"{r['time_ratio']:.3f} of Clarabel's wall time and {r['cpu_ratio']:.3f} of its "
                f"CPU time ({'met' if ok_r else 'not met'}); objective "
                f"{r.get('objective_rel', float('nan')):+.1e} relative to Clarabel's."
            )
    (OUT / "limits.md").write_text("\n".join(lines) + "\n")


def _have_numba() -> bool:
    import importlib.util

    return importlib.util.find_spec("numba") is not None


def _numba_version() -> str | None:
    try:
        import numba

        return numba.__version__
    except ImportError:
        return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 60000])
    ap.add_argument("--quick", action="store_true", help="N = 1,000 only")
    ap.add_argument("--repeats", type=int, default=3, help="repeats below N = 60,000")
    ap.add_argument("--solvers", default=",".join(SOLVERS), help="comma-separated subset")
    ap.add_argument("--schur-all", action="store_true", help="ocp-schur at every N")
    ap.add_argument("--no-write", action="store_true", help="print only")
    args = ap.parse_args()
    sizes = [1000] if args.quick else args.sizes
    solvers = args.solvers.split(",")
    if "clarabel" not in solvers:
        solvers = ["clarabel", *solvers]
    compile_s = warm_up()
    print(f"kernels: {compile_s:.2f} s to compile or load")
    rows = bench(sizes, args.repeats, solvers, args.schur_all)
    if not args.no_write:
        write(rows, compile_s, sizes)


if __name__ == "__main__":
    main()
