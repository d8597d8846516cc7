"""``identify`` on the shared Crazyflie flights: time, what is identified, what is assumed,
and the known coupling case of issue 18 (item 5).

Run: ``python benchmarks/bench_ident_crazyflie.py [--out benchmarks/results/identification]
[--repeats 2] [--records DIR --tag NAME]``

Per flight of ``$PMOL_SHARED/data/crazyflie`` (or ``shared/data`` beside the repo):
import it as ``pmol import`` does (``pmol.import_log``; or read ``DIR/<flight>.csv``, records
written by ``pmol import``, e.g. of another version), then time
:func:`pmol.identification.identify` with the defaults (``order="auto"``, couplings),
twice in the same process: the default path (the search on the decimated record, the
choice refitted at the full rate) and the full-rate search (``decimate=False``, the code
path before this benchmark; the cheaper zero-order hold of ``_zoh.companion_zoh`` is in
both). Wall-clock (best of ``--repeats``) and CPU time. Per axis: identified (held-out fit)
or the fallback assumed, with its fit on the axis' data.

The coupling case: y = 16 / (s^2 + 2.96 s + 16) u_y + 0.5 s / (s^2 + 3 s + 4) u_z, x and z
direct paths the same loop, 60 s of the default multisine (0.1-5 Hz, 0.5 m, 2 m/s, 8 m/s^2),
2 mm white noise (python-control ZOH); the largest absolute error of the identified z -> y
response over the excited band 0.1-5 Hz, per seed; and the same plant without the coupling
(every coupling found is listed: none is the answer). Never reads ``holdout/``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from _common import results_dir

AXES = "xyz"
COUPLING = ([0.5, 0.0], [1.0, 3.0, 4.0])
DIRECT = ([16.0], [1.0, 2.96, 16.0])
BAND_HZ = (0.1, 5.0)


def shared_data() -> Path:
    repo = Path(__file__).resolve().parents[1]
    cands = [Path(os.environ["PMOL_SHARED"]) / "data"] if os.environ.get("PMOL_SHARED") else []
    cands += [repo.parent / "shared" / "data", repo / "shared" / "data"]
    for c in cands:
        if (c / "crazyflie").is_dir():
            return c
    raise SystemExit("shared/data not found (set PMOL_SHARED or put shared/ beside the repo)")


def timed(fn, repeats):
    best, cpu, out = float("inf"), float("inf"), None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        best, cpu = min(best, time.perf_counter() - t0), min(cpu, time.process_time() - c0)
    return best, cpu, out


def axis_rows(model):
    rows = {}
    for a in AXES:
        if a in model.axes:
            m = model.axes[a]
            rows[a] = {
                "status": "identified",
                "fit_percent": round(m.fit, 1),
                "order": m.order,
                "coupling": sorted(m.coupling),
            }
        elif a in model.assumed:
            f = model.assumed[a]
            rows[a] = {
                "status": "assumed",
                "assumed": f.source,
                "fit_percent_on_axis_data": None if np.isnan(f.fit) else round(f.fit, 1),
                "delay_s": None if np.isnan(f.delay_s) else round(f.delay_s, 3),
                "reason": model.not_identified[a],
            }
        else:
            rows[a] = {"status": "not identified", "reason": model.not_identified.get(a, "")}
    return rows


def flights(repeats, records=None):
    from pmol.identification import identify
    from pmol.io import import_log, read_record

    out = []
    for path in sorted((shared_data() / "crazyflie").glob("*.csv")):
        rec = read_record(records / path.name) if records else import_log(path).flight
        t_new, c_new, m_new = timed(lambda rec=rec: identify(rec), repeats)
        t_old, c_old, m_old = timed(lambda rec=rec: identify(rec, decimate=False), repeats)
        out.append(
            {
                "flight": path.stem,
                "samples": rec.n_samples,
                "duration_s": round(rec.n_samples * rec.dt, 2),
                "wall_s": round(t_new, 3),
                "cpu_s": round(c_new, 3),
                "wall_full_rate_s": round(t_old, 3),
                "cpu_full_rate_s": round(c_old, 3),
                "cpu_ratio": round(c_new / c_old, 3),
                "axes": axis_rows(m_new),
                "axes_full_rate": axis_rows(m_old),
            }
        )
        print(json.dumps(out[-1]), flush=True)
    return out


def coupling_case(seeds):
    import control

    from pmol.identification import design_excitation, identify

    dt, f = 0.01, np.geomspace(*BAND_HZ, 300)
    s = 2j * np.pi * f

    def sim(entries, u, rng):
        y = np.zeros_like(u)
        t = np.arange(u.shape[0]) * dt
        for (i, j), (num, den) in entries.items():
            sysd = control.sample_system(control.tf(num, den), dt, method="zoh")
            y[:, i] += control.forced_response(sysd, T=t, U=u[:, j]).outputs
        return y + 0.002 * rng.standard_normal(y.shape)

    rows = []
    true = np.polyval(COUPLING[0], s) / np.polyval(COUPLING[1], s)
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        ex = design_excitation(
            dt, 60.0, band_hz=BAND_HZ, amplitude=0.5, max_speed=2.0, max_accel=8.0, rng=rng
        )
        diag = {(k, k): DIRECT for k in range(3)}
        y = sim(diag | {(1, 2): COUPLING}, ex.route, rng)
        m = identify(ex.route, y, dt)
        c = m.axes["y"].coupling.get("z")
        err = float(np.abs(np.polyval(c.num, s) / np.polyval(c.den, s) - true).max()) if c else None
        y0 = sim(diag, ex.route, rng)
        m0 = identify(ex.route, y0, dt)
        found = sorted(cc.name for a in m0.axes.values() for cc in a.coupling.values())
        rows.append(
            {
                "seed": seed,
                "zy_abs_error_max": None if err is None else round(err, 5),
                "zy_p_value": None if c is None else c.p_value,
                "zy_wald_chi2": None if c is None else round(c.wald_chi2, 1),
                "zy_held_out_gain": None if c is None else round(c.held_out_gain, 4),
                "other_couplings": sorted(
                    cc.name
                    for a in m.axes.values()
                    for cc in a.coupling.values()
                    if cc.name != "zy"
                ),
                "diagonal_plant_couplings": found,
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=results_dir("identification"))
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--records", type=Path, default=None, help="read DIR/<flight>.csv records")
    ap.add_argument("--tag", default="", help="suffix of the result files")
    args = ap.parse_args()
    res = {
        "records": str(args.records) if args.records else "pmol.import_log of this checkout",
        "flights": flights(args.repeats, args.records),
        "coupling": coupling_case(args.seeds),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    stem = "crazyflie" + (f"-{args.tag}" if args.tag else "")
    (args.out / f"{stem}.json").write_text(json.dumps(res, indent=1))
    lines = [
        "# identify on the shared Crazyflie flights (order auto, couplings)",
        "",
        f"Records: {res['records']}.",
        "",
        "Best of the repeats; default = the search decimated, the choice refitted at the full "
        "rate; full rate = `decimate=False` (the search before). 2 shared cores.",
        "",
        "| flight | s | wall s | cpu s | full-rate cpu s | ratio | x | y | z |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in res["flights"]:
        cells = []
        for a in AXES:
            ax = r["axes"][a]
            if ax["status"] == "identified":
                cp = f" +{','.join(ax['coupling'])}" if ax["coupling"] else ""
                cells.append(f"{ax['fit_percent']} %{cp}")
            elif ax["status"] == "assumed":
                fit = ax["fit_percent_on_axis_data"]
                how = "no data on the axis" if fit is None else f"{fit} % of its data"
                cells.append(f"assumed: {ax['assumed']} ({how})")
            else:
                cells.append("not identified")
        lines.append(
            f"| {r['flight']} | {r['duration_s']} | {r['wall_s']} | {r['cpu_s']} | "
            f"{r['cpu_full_rate_s']} | {r['cpu_ratio']} | " + " | ".join(cells) + " |"
        )
    lines += ["", f"## z -> y coupling, max |error| over {BAND_HZ[0]}-{BAND_HZ[1]} Hz", ""]
    for r in res["coupling"]:
        lines.append(
            f"- seed {r['seed']}: error {r['zy_abs_error_max']}, Wald chi2 {r['zy_wald_chi2']} "
            f"(p {r['zy_p_value']}), held-out gain {r['zy_held_out_gain']}, other couplings "
            f"{r['other_couplings']}; diagonal plant: couplings {r['diagonal_plant_couplings']}"
        )
    (args.out / f"{stem}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
