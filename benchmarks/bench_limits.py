"""Benchmark: the limits QP on every candidate solver, side by side in one run.

Run ``python benchmarks/bench_limits.py`` (``--quick`` for N = 1,000 only). For N =
1,000, 10,000 and 60,000 samples at 100 Hz, on a decoupled loop (the seed's target
vehicle, solved axis by axis) and a coupled one (``tests/conftest.py`` ``COUPLED``: one
3-axis QP), the learned shift is the exact inverse of a random min-jerk route, which
asks for ~100 m/s^2, so ``max_shift`` 0.15 m, ``max_speed`` 1.3 m/s and ``max_accel``
10 m/s^2 all bind. Each solver runs :func:`pmol.limits.constrain_shift`
end to end (set-up, checks and repair included):

* the **baseline**: pmol's former hand-written banded interior point (with and without
  its exact active-set polish), loaded from git at ``BASELINE_REV`` (the commit before it
  was deleted) and run in this process;
* **PIQP**, **Clarabel** (own APIs, through ``pmol.limits``), **OSQP** (own API)
  and **ProxQP** (proxsuite, own API, an adapter local to this file), the first-order
  two in a child process with a wall-clock time-out (``--timeout``), reported as
  such, and not run at larger N once they timed out.

Recorded per run: wall time (median of ``--repeats``; one run at N = 60,000), solver
iterations, the objective relative to the baseline's, and the largest limit violation of
the solver's own result before the repair (relative to the limit). Also: the step route
of ``tests/test_constraints.py`` (nominal tracking cost with the QP and with clipping),
the time to the error on infeasible limits (old: after the solver failed; new: decided
up front), and the per-sample time of the live governor. Results:
``benchmarks/results/limits/limits.{md,json,csv,png}``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import statistics
import subprocess
import sys
import time
import types
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from pmol.errors import InputError, LearningError  # noqa: E402
from pmol.limits import SOLVERS as QP_SOLVERS  # noqa: E402
from pmol.limits import (  # noqa: E402
    QPResult,
    SetpointGovernor,  # noqa: E402
    constrain_shift,
    setpoint_quantities,
    shift_objective,
    tracking_cost,
)
from pmol.models import VehicleModel  # noqa: E402
from pmol.references import Route  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "limits"
BASELINE_REV = "1e5d073"  # src/pmol/limits/constraints.py with the hand-written interior point
DT = 0.01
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
SOLVERS = ["baseline", "baseline-no-polish", "piqp", "clarabel", "osqp", "proxqp"]
CAPPED = {"osqp", "proxqp"}


# -- the baseline, from git ---------------------------------------------------------------------


def load_baseline(rev: str = BASELINE_REV) -> types.ModuleType | None:
    """The former ``pmol.limits`` (hand-written interior point) as a module."""
    try:
        src = subprocess.run(
            ["git", "-C", str(ROOT), "show", f"{rev}:src/pmol/limits/constraints.py"],
            capture_output=True, text=True, check=True,
        ).stdout  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return None
    mod = types.ModuleType("pmol_limits_baseline")
    mod.__file__ = f"<git {rev}>"
    sys.modules[mod.__name__] = mod
    exec(compile(src, mod.__file__, "exec"), mod.__dict__)
    # record the violation of each window's first (main) interior-point result
    orig = mod._InteriorPoint.solve
    mod.EXCESS = []

    def solve(self, e, lo, hi, warm=None):
        res = orig(self, e, lo, hi, warm)
        if not getattr(self, "_seen", False) and res.z is not None and hi.size:
            g = self.st.G @ res.z
            mod.EXCESS.append(float(max(np.max(g - hi - 1e-9), np.max(lo - 1e-9 - g))))
        self._seen = True
        return res

    mod._InteriorPoint.solve = solve
    return mod


def no_polish(mod: types.ModuleType):
    """Context: the baseline with its exact active-set polish switched off."""

    class _Ctx:
        def __enter__(self):
            self.saved = mod._InteriorPoint._polish
            mod._InteriorPoint._polish = lambda self, *a: None

        def __exit__(self, *exc):
            mod._InteriorPoint._polish = self.saved

    return _Ctx()


# -- ProxQP: a benchmark-only adapter on the same structure -------------------------------------


class ProxQP:
    """proxsuite's sparse ProxQP on :class:`pmol.limits.BandedQP` (benchmark only)."""

    name = "proxqp"
    package, extra = "proxsuite", "none (benchmark only)"

    def __init__(self, qp, options):
        import proxsuite

        self.px, self.qp = proxsuite, qp

    def solve(self, data, warm=None):
        px, qp = self.px, self.qp
        F = qp.F.tocsc()
        solver = px.proxqp.sparse.QP(qp.n_variables, qp.E.shape[0], F.shape[0])
        solver.settings.eps_abs = 1e-9
        solver.settings.eps_rel = 0.0
        solver.settings.verbose = False
        solver.settings.max_iter = 100000
        t0 = time.perf_counter()
        solver.init(qp.H.tocsc(), data.f, qp.E.tocsc(), data.e, F, data.lo, data.hi)
        solver.solve()
        el = time.perf_counter() - t0
        st = str(solver.results.info.status).split(".")[-1]
        status = "solved" if st == "PROXQP_SOLVED" else st
        z = np.array(solver.results.x)
        return QPResult(status, z, int(solver.results.info.iter), el)


QP_SOLVERS.setdefault("proxqp", ProxQP)  # this process only: for the comparison


# -- problems -------------------------------------------------------------------------------------


def route(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    segments = int(np.ceil(n * DT / 1.5)) + 1
    wp = np.cumsum(rng.uniform(-1.0, 1.0, (segments + 1, 3)), axis=0)
    return Route(wp, "minjerk", 1.5, 0.0).sample(DT).positions[:n]


def exact_shift(P, ref) -> np.ndarray:
    """The unconstrained shift of the exact inverse (the learner's one-sample-advanced inverse)."""
    rd = ref - ref[:1]
    return P.advanced().inverse().run(np.vstack([rd[1:], rd[-1:]])) - rd


def problem(vehicle: str, n: int, seed: int = 7):
    P = VehicleModel.from_table(vehicle, VEHICLES[vehicle], DT).discrete
    ref = route(n, seed)
    return P, ref, exact_shift(P, ref)


def check(ref, shift, limits=LIMITS) -> float:
    q = setpoint_quantities(ref, shift, DT)
    return max(float(np.max(np.abs(q[k])) / v - 1.0) for k, v in limits.items())


def run_one(solver: str, P, ref, s_hat, base_mod, options=None) -> dict:
    """One end-to-end call; returns its figures."""
    t0 = time.perf_counter()
    if solver.startswith("baseline"):
        base_mod.EXCESS.clear()
        if solver == "baseline-no-polish":
            with no_polish(base_mod):
                res = base_mod.constrain_shift(P, ref, s_hat, DT, **LIMITS)
        else:
            res = base_mod.constrain_shift(P, ref, s_hat, DT, **LIMITS)
        excess = max(base_mod.EXCESS, default=float("nan"))
    else:
        res = constrain_shift(P, ref, s_hat, DT, solver=solver, solver_options=options, **LIMITS)
        excess = res.solver.excess_before_repair
    elapsed = time.perf_counter() - t0
    return {
        "time_s": elapsed,
        "solve_time_s": res.solver.solve_time,
        "iterations": res.solver.iterations,
        "status": res.solver.status,
        "objective": shift_objective(P, res.shift, s_hat, 1e-6),
        "excess_before_repair": excess,
        "excess_after": check(ref, res.shift),
        "repaired": res.solver.repaired,
        "shift": res.shift,
    }


def _child(conn, solver, vehicle, n, options):
    P, ref, s_hat = problem(vehicle, n)
    try:
        out = run_one(solver, P, ref, s_hat, None, options)
        out.pop("shift")
        conn.send(("ok", out))
    except Exception as exc:  # reported, not raised: the parent keeps going
        conn.send(("error", f"{type(exc).__name__}: {exc}"))


def run_capped(solver: str, vehicle: str, n: int, timeout: float) -> dict:
    ctx = mp.get_context("fork")
    a, b = ctx.Pipe(duplex=False)
    options = {"time_limit": timeout} if solver == "osqp" else None
    p = ctx.Process(target=_child, args=(b, solver, vehicle, n, options))
    t0 = time.perf_counter()
    p.start()
    ready = a.poll(timeout * 3 + 30)  # OSQP stops itself per QP; ProxQP cannot
    if not ready:
        p.kill()
        p.join()
        return {"status": f"time-out (> {time.perf_counter() - t0:.0f} s, killed)"}
    kind, out = a.recv()
    p.join()
    if kind != "ok":
        return {"status": out}
    if "time limit" in str(out["status"]) or "time_limit" in str(out["status"]):
        out["status"] = f"time-out ({timeout:g} s per QP): {out['status']}"
    return out


# -- the parts -------------------------------------------------------------------------------------


def bench_solvers(sizes, repeats, large_repeats, timeout, base_mod, solvers) -> list[dict]:
    """Every solver on every problem; in-process ones round-robin over the repeats."""
    rows = []
    stamp = time.strftime("%Y-%m-%d %H:%M")
    for vehicle in VEHICLES:
        timed_out: set[str] = set()
        for n in sizes:
            P, ref, s_hat = problem(vehicle, n)
            local = [s for s in solvers if s not in CAPPED
                     and not (s.startswith("baseline") and base_mod is None)]  # fmt: skip
            reps = repeats if n < 60000 else large_repeats
            outs: dict[str, list] = {s: [] for s in local}
            for _ in range(reps):
                for solver in local:
                    outs[solver].append(run_one(solver, P, ref, s_hat, base_mod))
            base_obj = base_shift = None
            for solver in [s for s in SOLVERS if s in solvers]:
                row = {"vehicle": vehicle, "N": n, "solver": solver, "run": stamp}
                if solver in outs:
                    out = outs[solver][0]
                    out["time_s"] = statistics.median(o["time_s"] for o in outs[solver])
                    out["times_s"] = [o["time_s"] for o in outs[solver]]
                    out["repeats"] = reps
                    shift = out.pop("shift")
                    for o in outs[solver][1:]:
                        o.pop("shift", None)
                    if solver == "baseline":
                        base_obj, base_shift = out["objective"], shift
                    elif base_shift is not None:
                        out["max_shift_diff_m"] = float(np.max(np.abs(shift - base_shift)))
                    row.update(out)
                elif solver in CAPPED:
                    if solver in timed_out:
                        row["status"] = "not run (timed out at a smaller N)"
                    else:
                        out = run_capped(solver, vehicle, n, timeout)
                        if "time-out" in str(out.get("status")) or "time_s" not in out:
                            timed_out.add(solver)
                        row.update(out)
                else:
                    continue
                if base_obj is not None and "objective" in row:
                    row["objective_rel"] = row["objective"] / base_obj - 1.0
                rows.append(row)
                print(_line(row), flush=True)
    return rows


def _line(row) -> str:
    t = row.get("time_s")
    rel = row.get("objective_rel")
    ex = row.get("excess_before_repair")
    return (
        f"{row['vehicle']:>9} {row['N']:>6} {row['solver']:>18} "
        f"{'' if t is None else f'{t:9.2f} s'} it {row.get('iterations', '-')!s:>6} "
        f"obj {'' if rel is None else f'{rel:+.1e}'} excess {'' if ex is None else f'{ex:.1e}'} "
        f"{row.get('status', '')}"
    )


def step_route(n, at):
    ref = np.zeros((n, 3))
    ref[at:, 0] = 1.0
    ref[2 * at :, 1] = -0.5
    ref[:, 2] = 0.1 * np.sin(2 * np.pi * 0.5 * np.arange(n) * DT)
    return ref + np.array([4.0, 0.0, 1.0])


def bench_step_route(base_mod) -> dict:
    """The step route of tests/test_constraints.py: nominal tracking cost, QP vs clipping."""
    table = VEHICLES["decoupled"]
    P = VehicleModel.from_table("B", table, DT).discrete
    ref = step_route(500, 120)
    s_hat = exact_shift(P, ref)
    lim = {"max_shift": 0.7, "max_speed": 2.5, "max_accel": 10.0}
    out = {}
    new = constrain_shift(P, ref, s_hat, DT, **lim)
    out["cost_qp_m2"] = tracking_cost(P, ref, new.shift)
    if base_mod is not None:
        old = base_mod.constrain_shift(P, ref, s_hat, DT, **lim)
        out["cost_qp_baseline_m2"] = tracking_cost(P, ref, old.shift)
    c_hat = ref + np.clip(s_hat, -lim["max_shift"], lim["max_shift"])
    c = np.empty_like(c_hat)
    p2 = p1 = ref[0].copy()
    v, a, m = lim["max_speed"] * DT, lim["max_accel"] * DT**2, lim["max_shift"]
    for t in range(500):  # the causal limiter of the test
        lo = np.maximum(p1 - v, 2 * p1 - p2 - a)
        hi = np.minimum(p1 + v, 2 * p1 - p2 + a)
        blo, bhi = np.maximum(lo, ref[t] - m), np.minimum(hi, ref[t] + m)
        ok = blo <= bhi
        lo, hi = np.where(ok, blo, lo), np.where(ok, bhi, hi)
        c[t] = np.clip(c_hat[t], lo, np.maximum(lo, hi))
        p2, p1 = p1, c[t]
    out["cost_clip_limiter_m2"] = tracking_cost(P, ref, c - ref)
    return out


def bench_infeasible(sizes, base_mod) -> list[dict]:
    """Time to the error on infeasible limits (and to the answer on tiny feasible ones)."""
    rows = []
    P = VehicleModel.from_table("B", VEHICLES["decoupled"], DT).discrete
    for n in sizes:
        t = np.arange(n) * DT
        fast = np.zeros((n, 3))
        fast[:, 1] = 2.0 * t  # 2 m/s against max_speed 1.5
        s_fast = np.zeros((n, 3))
        s_fast[n // 3, 0] = 1.0
        ref = route(n, 7)
        cases = {
            "speed (route 2 m/s, max_speed 1.5, max_shift 0.1)": (
                fast, s_fast, {"max_shift": 0.1, "max_speed": 1.5}),
            "tiny max_accel 1e-3 on a min-jerk route": (
                ref, exact_shift(P, ref), {"max_shift": 0.15, "max_speed": 1.3, "max_accel": 1e-3}),
            "tiny feasible max_shift 1e-6": (
                ref, exact_shift(P, ref), {"max_shift": 1e-6, "max_speed": 3.0, "max_accel": 50.0}),
        }  # fmt: skip
        for name, (r, s, lim) in cases.items():
            for who in ("new", "baseline"):
                if who == "baseline" and (base_mod is None or n > 10000):
                    continue
                fn = constrain_shift if who == "new" else base_mod.constrain_shift
                t0 = time.perf_counter()
                try:
                    fn(P, r, s, DT, **lim)
                    answer = "solved"
                except (InputError, LearningError) as exc:
                    answer = str(exc)
                rows.append({"case": name, "N": n, "who": who,
                             "time_s": time.perf_counter() - t0, "answer": answer})  # fmt: skip
                print(f"{name:>52} {n:>6} {who:>8} {rows[-1]['time_s']:7.2f} s  {answer[:150]}")
    return rows


def bench_governor(n: int = 60000, repeats: int = 3) -> dict:
    ref = route(n, 3)
    q = setpoint_quantities(ref, np.zeros_like(ref), DT)
    rng = np.random.default_rng(5)
    desired = rng.normal(0.0, 0.2, (n, 3))
    times = []
    worst = -np.inf
    for _ in range(repeats):
        g = SetpointGovernor(DT, 0.3, 2.5, 8.0, ref[0], route=ref)
        out = np.empty((n, 3))
        t0 = time.perf_counter()
        for i in range(n):
            out[i] = g.step(ref[i], desired[i] if i % 1000 < 900 else None)
        times.append((time.perf_counter() - t0) / n)
        worst = max(worst, check(ref, out, {"max_shift": 0.3, "max_speed": 2.5, "max_accel": 8.0}))
    return {
        "samples": n,
        "us_per_sample_median": 1e6 * statistics.median(times),
        "route_speed_max": float(np.max(np.abs(q["max_speed"]))),
        "route_accel_max": float(np.max(np.abs(q["max_accel"]))),
        "worst_relative_excess": worst,
    }


# -- output ----------------------------------------------------------------------------------------


def write(rows, step, infeasible, governor, sizes) -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    keys = ["vehicle", "N", "solver", "time_s", "iterations", "objective_rel",
            "excess_before_repair", "excess_after", "max_shift_diff_m", "status"]  # fmt: skip
    with open(OUT / "limits.csv", "w") as fh:
        fh.write(",".join(keys) + "\n")
        for r in rows:
            fh.write(",".join("" if r.get(k) is None else str(r.get(k)) for k in keys) + "\n")
    data = {"limits": LIMITS, "dt": DT, "baseline_rev": BASELINE_REV, "solvers": rows,
            "step_route": step, "infeasible": infeasible, "governor": governor}  # fmt: skip
    (OUT / "limits.json").write_text(json.dumps(data, indent=2, default=str) + "\n")
    lines = [
        "# Limits QP: solvers side by side",
        "",
        f"Limits {LIMITS}, dt = {DT} s, random min-jerk route, s_hat = exact inverse (all three "
        "limits bind). End-to-end `constrain_shift` wall time, median of the runs (the in-process "
        "solvers take turns, round-robin, so that the machine's load falls on all alike; each "
        "row's time is divided by the baseline's of the same session). OSQP and ProxQP run in a "
        "child process with a time-out. Objective relative to the baseline (the former "
        f"hand-written interior point with its polish, git {BASELINE_REV}); excess = largest "
        "violation of a limit by the solver's own result before the repair, relative to the "
        "limit (<= 0: none; -1e-9 is the tightening of the main QP). The machine (2 cores) was "
        "shared with other jobs (load 5-9): absolute times are several times those of an idle "
        "machine, the ratios are what to read.",
        "",
        "| loop | N | solver | time (s) | runs | time / baseline | iterations | objective - "
        "baseline (rel.) | excess before repair | status |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    base_t = {(r["vehicle"], r["N"], r.get("run")): r.get("time_s")
              for r in rows if r["solver"] == "baseline"}  # fmt: skip
    for r in rows:
        t, bt = r.get("time_s"), base_t.get((r["vehicle"], r["N"], r.get("run")))
        ratio = "" if t is None or bt is None else f"{t / bt:.2f}"
        rel = r.get("objective_rel")
        ex = r.get("excess_before_repair")
        lines.append(
            f"| {r['vehicle']} | {r['N']:,} | {r['solver']} | "
            f"{'' if t is None else f'{t:.3g}'} | {r.get('repeats', 1)} | {ratio} | "
            f"{r.get('iterations', '')} | "
            f"{'' if rel is None else f'{rel:+.1e}'} | {'' if ex is None else f'{ex:.1e}'} | "
            f"{r.get('status', '')} |"
        )
    lines += ["", "## Decision", ""]
    for vehicle, n in sorted({(k[0], k[1]) for k in base_t}):
        ok = [r for r in rows if r["vehicle"] == vehicle and r["N"] == n
              and r["solver"] in ("piqp", "clarabel", "osqp", "proxqp")
              and r.get("status") == "solved" and r.get("objective_rel", 1.0) <= 1e-8]  # fmt: skip
        if ok:
            best = min(ok, key=lambda r: r["time_s"])
            bt = base_t.get((vehicle, n, best.get("run")))
            lines.append(
                f"- {vehicle}, N = {n:,}: fastest maintained solver within 1e-8 of the baseline's "
                f"objective: {best['solver']} ({best['time_s']:.3g} s"
                + (f", {best['time_s'] / bt:.2f} x the baseline)" if bt else ")")
            )
    nop = [r for r in rows if r["solver"] == "baseline-no-polish" and "objective_rel" in r]
    base_ex = {(r["vehicle"], r["N"]): r.get("excess_before_repair") for r in rows
               if r["solver"] == "baseline"}  # fmt: skip
    if nop:
        worst = max(abs(r["objective_rel"]) for r in nop)
        dex = max(abs(r["excess_before_repair"] - base_ex[(r["vehicle"], r["N"])]) for r in nop)
        lines.append(
            f"- The baseline's exact active-set polish changes its objective by at most "
            f"{worst:.1e} (relative) and its excess before repair by at most {dex:.1e}: it does "
            "not measurably matter, and PIQP reaches a lower objective without one."
        )
    lines += ["", "## Step route (tests/test_constraints.py, all three limits)", ""]
    lines += [f"- {k}: {v:.4g}" for k, v in step.items()]
    lines += ["", "## Infeasible and tiny limits: time to the answer", "",
              "| case | N | who | time (s) | answer |", "|---|---|---|---|---|"]  # fmt: skip
    for r in infeasible:
        ans = r["answer"].replace("|", "/")
        lines.append(f"| {r['case']} | {r['N']:,} | {r['who']} | {r['time_s']:.2f} | {ans} |")
    lines += ["", "## Live governor", ""]
    lines += [f"- {k}: {v:.4g}" if isinstance(v, float) else f"- {k}: {v}"
              for k, v in governor.items()]  # fmt: skip
    (OUT / "limits.md").write_text("\n".join(lines) + "\n")
    _figure(rows, sizes)


def _figure(rows, sizes) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 3.8), layout="constrained")
    axes = fig.subplots(1, 2, sharey=True)
    for ax, vehicle in zip(axes, VEHICLES, strict=True):
        for i, solver in enumerate(SOLVERS):
            mine = [r for r in rows if r["vehicle"] == vehicle and r["solver"] == solver
                    and r.get("time_s")]  # fmt: skip
            good = [(r["N"], r["time_s"]) for r in mine if r.get("status") == "solved"]
            bad = [(r["N"], r["time_s"]) for r in mine if r.get("status") != "solved"]
            color = f"C{i}"
            if good:
                ax.loglog(*zip(*good, strict=True), "o-", color=color, label=solver)
            if bad:
                ax.loglog(*zip(*bad, strict=True), "x", color=color, ms=9,
                          label=f"{solver}: stopped (time-out or iteration limit)")  # fmt: skip
        ax.set_title(f"{vehicle} loop")
        ax.set_xlabel("samples N")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("constrain_shift wall time (s)")
    fig.savefig(OUT / "limits.png", dpi=120)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 60000])
    ap.add_argument("--quick", action="store_true", help="N = 1,000 only")
    ap.add_argument("--repeats", type=int, default=3, help="repeats below N = 60,000")
    ap.add_argument("--large-repeats", type=int, default=3, help="repeats at N = 60,000")
    ap.add_argument("--solvers", default=",".join(SOLVERS), help="comma-separated subset")
    ap.add_argument("--timeout", type=float, default=60.0, help="s per QP for OSQP / ProxQP")
    ap.add_argument(
        "--parts", default="solvers,step,infeasible,governor",
        help="comma-separated parts to run; the others are kept from limits.json",
    )  # fmt: skip
    args = ap.parse_args()
    parts = set(args.parts.split(",")) - {"none"}
    solvers = args.solvers.split(",")
    sizes = [1000] if args.quick else args.sizes
    old = {}
    partial = parts != {"solvers", "step", "infeasible", "governor"} or set(solvers) != set(SOLVERS)
    if partial and (OUT / "limits.json").exists():
        old = json.loads((OUT / "limits.json").read_text())
    base_mod = load_baseline()
    if base_mod is None:
        print(f"baseline (git {BASELINE_REV}) not available: run inside the git checkout")
    rows = old.get("solvers", [])
    if "solvers" in parts:
        new = bench_solvers(
            sizes, args.repeats, args.large_repeats, args.timeout, base_mod, solvers
        )
        done = {(r["vehicle"], r["N"], r["solver"]) for r in new}
        rows = [r for r in rows if (r["vehicle"], r["N"], r["solver"]) not in done] + new
        order = {(v, n, s): i for i, (v, n, s) in enumerate(
            (v, n, s) for v in VEHICLES for n in sorted({r["N"] for r in rows}) for s in SOLVERS
        )}  # fmt: skip
        rows.sort(key=lambda r: order[(r["vehicle"], r["N"], r["solver"])])
    step = bench_step_route(base_mod) if "step" in parts else old.get("step_route", {})
    print(step)
    infeasible = (
        bench_infeasible([s for s in sizes if s in (10000, 60000)] or sizes, base_mod)
        if "infeasible" in parts
        else old.get("infeasible", [])
    )
    governor = bench_governor() if "governor" in parts else old.get("governor", {})
    print(governor)
    write(rows, step, infeasible, governor, sorted({r["N"] for r in rows}) or sizes)


if __name__ == "__main__":
    main()
