"""Sweeps at scale: serial against Dask, batched fleets against one case at a time, RotorPy.

1. ``lti``: 1,000 Monte Carlo cases of the seed's unified study (the truth of the
   target 20 % faster or slower, an unmodelled lag of 10-40 rad/s in the source,
   0-2 mm of noise; exact law, 5 Hz robust filter, lead 5), one case at a time:
   in this process, and on a LocalCluster of 1 and 2 worker processes. Overhead
   per case = (time on 1 worker - serial time) / cases; scaling efficiency =
   time on 1 worker / (2 x time on 2 workers).
2. ``fleet``: the same cases in fleets of 50 (:mod:`pmol.studies`), in
   this process and on 2 workers; the speed-up over one case at a time, and the
   largest difference of any row's RMS error from the one-at-a-time row.
   The in-process comparison is repeated on 200 cases (median of 3).
3. ``rotorpy``: 100 cases of ``examples/rotorpy_transfer.toml`` (both Crazyflies
   identified from their own excitation flights, transfer, one ILC trial) with
   the payload drawn from 0 to 40 % of the airframe's mass, on 2 workers.

The machine is shared (2 cores, other jobs running): the load average at the
start and end of each part is recorded beside its times.

Run: ``python benchmarks/bench_sweep.py [--cases 1000] [--rotorpy 100]``; writes
``benchmarks/results/sweep/sweep.md``, ``.json`` and ``.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from pmol.studies import parse_sweep, run_sweep, store_for

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(__file__).resolve().parent / "results" / "sweep"


def lti_sweep(samples: int, *, batch: bool, chunk: int) -> dict:
    return {
        "name": "lti-monte-carlo",
        "base": "builtin:seed_unified",
        "seed": 2019,
        "set": {
            "learning.robust_filter": {"kind": "lowpass", "cutoff_hz": 5.0},
            "sources.0.lead": 5,
        },
        "random": {
            "samples": samples,
            "truth.vehicles.B": {"wn_scale": {"uniform": [0.8, 1.2]}},
            "truth.vehicles.A": {"extra_pole": {"log_uniform": [10.0, 40.0]}},
            "truth.noise_std": {"uniform": [0.0, 0.002]},
        },
        # the guard would refuse most noisy shifts of this setting: fly them, this measures time
        "run": {"batch_fleets": batch, "chunk": chunk, "flush_rows": 200, "guard": "warn"},
    }


def rotorpy_sweep(samples: int) -> dict:
    return {
        "name": "rotorpy-payload",
        "base": str(ROOT / "examples" / "rotorpy_transfer.toml"),
        "seed": 7,
        "random": {
            "samples": samples,
            "truth.vehicles.B.mass": {"uniform": [0.03, 0.042]},  # kg: 0-40 % payload
        },
        "run": {"chunk": 1, "flush_rows": 10, "guard": "warn"},
    }


def load() -> float:
    return os.getloadavg()[0]


def timed(data: dict, workers: int, tmp: Path, label: str) -> dict:
    """Run a sweep; wall time, and CPU time of this process and of the Dask workers.

    With ``workers > 0`` the LocalCluster (as ``pmol sweep --workers N`` starts it)
    is started here, so that its worker processes' CPU time can be read.
    """
    import psutil

    spec = parse_sweep(data)
    out = tmp / label
    shutil.rmtree(out, ignore_errors=True)
    cluster = client = None
    procs: list = []
    startup = 0.0
    if workers:
        from distributed import Client, LocalCluster

        t0 = time.perf_counter()
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            silence_logs=40,
        )
        client = Client(cluster)
        client.wait_for_workers(workers)
        startup = time.perf_counter() - t0
        procs = [psutil.Process(pid) for pid in client.run(os.getpid).values()]
    cpu0 = [sum(p.cpu_times()[:2]) for p in procs]
    own0 = time.process_time()
    l0 = load()
    try:
        o = run_sweep(
            spec,
            out,
            workers=0 if not workers else None,
            scheduler=None if not workers else cluster.scheduler_address,
            progress=False,
            log=lambda s: None,
        )
        cpu_workers = sum(sum(p.cpu_times()[:2]) - c for p, c in zip(procs, cpu0, strict=True))
        cpu_own = time.process_time() - own0
    finally:
        if client is not None:
            client.close()
            cluster.close()
    df = store_for(spec, out).read()
    print(
        f"{label}: {o.ran} cases in {o.seconds:.1f} s ({o.failed} failed), "
        f"cpu {cpu_own + cpu_workers:.1f} s, load {l0:.1f}"
    )
    return {
        "label": label,
        "cases": o.ran,
        "failed": o.failed,
        "seconds": o.seconds,
        "startup_s": startup,
        "cpu_s": cpu_own + cpu_workers,
        "cpu_client_s": cpu_own,
        "cpu_workers_s": cpu_workers,
        "validate_s": o.validate_seconds,
        "per_case_ms": 1e3 * o.seconds / max(o.ran, 1),
        "cpu_per_case_ms": 1e3 * (cpu_own + cpu_workers) / max(o.ran, 1),
        "workers": workers,
        "load_start": l0,
        "load_end": load(),
        "rms": df["rms_error_m"].to_numpy(float),
        "frame": df,
    }


def cluster_start_seconds() -> float:
    from distributed import Client, LocalCluster

    t0 = time.perf_counter()
    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
        ) as c,
        Client(c) as cl,
    ):
        cl.wait_for_workers(2)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", type=int, default=1000)
    ap.add_argument("--rotorpy", type=int, default=100)
    ap.add_argument("--skip", default="", help="comma-separated parts to skip: lti,fleet,rotorpy")
    args = ap.parse_args()
    skip = set(args.skip.split(","))
    OUT.mkdir(parents=True, exist_ok=True)
    old = json.loads((OUT / "sweep.json").read_text()) if (OUT / "sweep.json").exists() else {}
    res: dict = dict(old)
    tmp = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    try:
        n = args.cases
        runs = {}
        if "lti" not in skip:
            runs["serial"] = timed(lti_sweep(n, batch=False, chunk=8), 0, tmp, "serial")
            runs["dask1"] = timed(lti_sweep(n, batch=False, chunk=8), 1, tmp, "dask1")
            runs["dask2"] = timed(lti_sweep(n, batch=False, chunk=8), 2, tmp, "dask2")
            s, d1, d2 = (runs[k]["seconds"] for k in ("serial", "dask1", "dask2"))
            cs, cd1 = runs["serial"]["cpu_s"], runs["dask1"]["cpu_s"]
            # the same comparison on 200 cases, interleaved, median of 3 (the load drifts)
            rep = {k: [] for k in ("serial", "dask1", "dask2")}
            for _ in range(3):
                for k, w in (("serial", 0), ("dask1", 1), ("dask2", 2)):
                    rep[k].append(timed(lti_sweep(200, batch=False, chunk=8), w, tmp, f"r-{k}"))
            res["lti"] = {
                "cases": n,
                "cluster_start_s": cluster_start_seconds(),
                "runs": {
                    k: {a: b for a, b in v.items() if a not in ("rms", "frame")}
                    for k, v in runs.items()
                },
                "overhead_per_case_ms": 1e3 * (d1 - s) / n,
                "overhead_cpu_per_case_ms": 1e3 * (cd1 - cs) / n,
                "scaling_efficiency_2_workers": d1 / (2 * d2),
                "speedup_2_workers_over_serial": s / d2,
                "repeat_200": {
                    k: {
                        "seconds_median": statistics.median(r["seconds"] for r in v),
                        "cpu_s_median": statistics.median(r["cpu_s"] for r in v),
                        "load": [r["load_start"] for r in v],
                    }
                    for k, v in rep.items()
                },
                "max_abs_diff_rms_m": float(
                    max(np.abs(runs[k]["rms"] - runs["serial"]["rms"]).max() for k in runs)
                ),
            }
        if "fleet" not in skip:
            fleet = {
                "serial": timed(lti_sweep(n, batch=True, chunk=50), 0, tmp, "fleet-serial"),
                "dask2": timed(lti_sweep(n, batch=True, chunk=50), 2, tmp, "fleet-dask2"),
            }
            ref = runs.get("serial") or timed(lti_sweep(n, batch=False, chunk=8), 0, tmp, "serial")
            small_single, small_fleet = [], []
            for _ in range(3):
                small_single.append(
                    timed(lti_sweep(200, batch=False, chunk=50), 0, tmp, "s200")["seconds"]
                )
                small_fleet.append(
                    timed(lti_sweep(200, batch=True, chunk=50), 0, tmp, "f200")["seconds"]
                )
            batched = fleet["serial"]["frame"]["batched"].mean()
            res["fleet"] = {
                "cases": n,
                "fleet_size": 50,
                "runs": {
                    k: {a: b for a, b in v.items() if a not in ("rms", "frame")}
                    for k, v in fleet.items()
                },
                "share_batched": float(batched),
                "speedup_serial": ref["seconds"] / fleet["serial"]["seconds"],
                "speedup_dask2_vs_serial_single": ref["seconds"] / fleet["dask2"]["seconds"],
                "speedup_200_median_of_3": statistics.median(small_single)
                / statistics.median(small_fleet),
                "max_abs_diff_rms_m": float(
                    max(np.abs(fleet[k]["rms"] - ref["rms"]).max() for k in fleet)
                ),
            }
        if "rotorpy" not in skip and args.rotorpy:
            r = timed(rotorpy_sweep(args.rotorpy), 2, tmp, "rotorpy-dask2")
            df = r["frame"]
            ok = df[df["status"] == "ok"]
            res["rotorpy"] = {
                **{a: b for a, b in r.items() if a not in ("rms", "frame")},
                "ok": int(len(ok)),
                "rms_ratio_median": float(ok["rms_ratio"].median()),
                "rms_ratio_p90": float(ok["rms_ratio"].quantile(0.9)),
                "transfer_ratio_median": float(
                    (ok["rms_error_transfer_m"] / ok["rms_error_without_learning_m"]).median()
                ),
                "transfer_ratio_p90": float(
                    (ok["rms_error_transfer_m"] / ok["rms_error_without_learning_m"]).quantile(0.9)
                ),
                "errors": df.loc[df["status"] != "ok", "error"].value_counts().head(3).to_dict(),
            }
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    res["machine"] = {"cpus": os.cpu_count(), "note": "shared by other jobs; see load_*"}
    (OUT / "sweep.json").write_text(json.dumps(res, indent=2, default=float) + "\n")
    write_md(res)
    figure(res)


def write_md(res: dict) -> None:
    lines = ["# Sweeps: serial, Dask, batched fleets, RotorPy", ""]
    if "lti" in res:
        lt = res["lti"]
        lines += [
            f"{lt['cases']} LTI Monte Carlo cases (seed's unified study, 1551 samples each); "
            f"a LocalCluster of 2 workers starts in {lt['cluster_start_s']:.1f} s. The machine "
            "has 2 cores shared with other jobs (load average 6-9 throughout): wall times and "
            "the scaling efficiency are those of a contended machine; CPU times are not.",
            "",
            "| mode | workers | wall (s) | wall per case (ms) | CPU (s) | CPU per case (ms) "
            "| load avg (start/end) |",
            "|---|---|---|---|---|---|---|",
        ]
        for k, v in lt["runs"].items():
            lines.append(
                f"| {k} | {v['workers']} | {v['seconds']:.1f} | {v['per_case_ms']:.1f} | "
                f"{v['cpu_s']:.1f} | {v['cpu_per_case_ms']:.1f} | "
                f"{v['load_start']:.1f} / {v['load_end']:.1f} |"
            )
        r = lt["repeat_200"]
        lines += [
            "",
            "200 cases, the three modes interleaved three times (medians): "
            + ", ".join(
                f"{k} {v['seconds_median']:.1f} s wall / {v['cpu_s_median']:.1f} s CPU"
                for k, v in r.items()
            )
            + f" (load {min(min(v['load']) for v in r.values()):.1f}"
            f"-{max(max(v['load']) for v in r.values()):.1f}).",
        ]
        lines += [
            "",
            "Wall times exclude the cluster start. Dask overhead per case (1 worker - serial): "
            f"{lt['overhead_per_case_ms']:.1f} ms wall, {lt['overhead_cpu_per_case_ms']:.1f} ms "
            "CPU (workers and client together); scaling efficiency on 2 workers: "
            f"{100 * lt['scaling_efficiency_2_workers']:.0f} %; "
            f"2 workers over serial: {lt['speedup_2_workers_over_serial']:.2f} x. Largest "
            f"difference of a row's RMS error between modes: {lt['max_abs_diff_rms_m']:.1e} m.",
        ]
    if "fleet" in res:
        fl = res["fleet"]
        lines += [
            "",
            f"## Batched fleets ({fl['fleet_size']} cases per fleet)",
            "",
            "| mode | workers | wall (s) | wall per case (ms) | CPU (s) | CPU per case (ms) "
            "| load avg (start/end) |",
            "|---|---|---|---|---|---|---|",
        ]
        for k, v in fl["runs"].items():
            lines.append(
                f"| fleet {k} | {v['workers']} | {v['seconds']:.1f} | {v['per_case_ms']:.1f} | "
                f"{v['cpu_s']:.1f} | {v['cpu_per_case_ms']:.1f} | "
                f"{v['load_start']:.1f} / {v['load_end']:.1f} |"
            )
        lines += [
            "",
            f"Speed-up over one case at a time, in process: {fl['speedup_serial']:.1f} x "
            f"({fl['speedup_200_median_of_3']:.1f} x on 200 cases, median of 3); fleets on 2 "
            f"workers over one at a time in process: {fl['speedup_dask2_vs_serial_single']:.1f} x. "
            f"{100 * fl['share_batched']:.0f} % of the cases ran in fleets; largest difference of "
            f"a row's RMS error from the one-at-a-time row: {fl['max_abs_diff_rms_m']:.1e} m.",
        ]
    if "rotorpy" in res:
        rp = res["rotorpy"]
        lines += [
            "",
            "## RotorPy",
            "",
            f"{rp['cases']} cases of `examples/rotorpy_transfer.toml` (identification of both "
            "vehicles, transfer, one ILC trial), payload 0-40 %, on 2 workers: "
            f"{rp['seconds']:.0f} s, {rp['per_case_ms'] / 1e3:.2f} s per case "
            f"({rp['cpu_s'] / max(rp['cases'], 1):.2f} s of CPU) "
            f"(load {rp['load_start']:.1f} / {rp['load_end']:.1f}); {rp['ok']} ok, "
            f"{rp['failed']} failed. RMS error / without learning, transfer alone: median "
            f"{100 * rp['transfer_ratio_median']:.1f} %, 90 % {100 * rp['transfer_ratio_p90']:.1f} "
            f"%; after the ILC trial: median {100 * rp['rms_ratio_median']:.2f} %, 90 % "
            f"{100 * rp['rms_ratio_p90']:.2f} %.",
        ]
        if rp.get("errors"):
            lines += ["", "Failures: " + "; ".join(f"{v} x {k}" for k, v in rp["errors"].items())]
    (OUT / "sweep.md").write_text("\n".join(lines) + "\n")


def figure(res: dict) -> None:
    fig = Figure(figsize=(8, 3.8), constrained_layout=True)
    ax = fig.add_subplot(1, 1, 1)
    labels, wall, cpu = [], [], []
    for part in ("lti", "fleet"):
        for k, v in res.get(part, {}).get("runs", {}).items():
            labels.append(f"{'fleets, ' if part == 'fleet' else ''}{k}")
            wall.append(v["per_case_ms"])
            cpu.append(v.get("cpu_per_case_ms", np.nan))
    y = np.arange(len(labels))
    ax.barh(y - 0.2, wall, 0.4, color="#1f5fbf", label="wall (shared machine)")
    ax.barh(y + 0.2, cpu, 0.4, color="#2e933c", label="CPU, all processes")
    for i, (w, c) in enumerate(zip(wall, cpu, strict=True)):
        ax.text(w, i - 0.2, f" {w:.1f}", va="center", fontsize=7)
        ax.text(c, i + 0.2, f" {c:.1f}", va="center", fontsize=7)
    ax.set_yticks(y, labels)
    ax.set_xlabel("ms per case, 1,000 LTI Monte Carlo cases")
    ax.invert_yaxis()
    ax.legend(fontsize=8, frameon=False, loc="lower right")
    ax.grid(True, axis="x", color="0.9")
    fig.savefig(OUT / "sweep.png", dpi=110)


if __name__ == "__main__":
    main()
