"""LTV against LTI norm-optimal ILC on RotorPy vehicles flying an aggressive figure-eight.

Route: a figure-eight ``x = a sin(phi)``, ``y = (a / 2) sin(2 phi)`` at 1 m height,
``a = 1.5 m``, one lap per 4.5 s at cruise (mean speed 2.0 m/s, peak 3.0 m/s,
peak acceleration 6.2 m/s^2, about 32 deg of tilt), entered and left with 1 s
smooth ramps of the phase rate from rest, then 0.5 s of hold: 8 s at 100 Hz
(801 samples).

Vehicles (RotorPy truth, SE3 controller, aerodynamics on, ``"fast"`` engine):

* ``payload``: a Crazyflie with a 30 % payload its controller does not know about
  (the target of ``examples/rotorpy_transfer.toml`` and ``bench_rotorpy.py``);
* ``hummingbird``: RotorPy's Hummingbird.

Designs, all norm-optimal (``lam = 1e-4``, ``mu = 0``, no Q), the same trials and
noise draws (1 mm per axis, seeds 0, 1, 2); trial 0 flies the route unshifted,
trials 1-3 the learned shifts:

* ``LTI hover``: the law on the exact hover linearisation of the vehicle
  (:meth:`pmol.sim.RotorPySimulator.linearised`);
* ``LTI identified``: the law on the model pmol identifies from a 40 s multisine
  excitation flight (as ``bench_rotorpy.py`` does, 1 mm noise, seed 100);
* ``LTV``: the law re-linearised each trial about the last trial's flight
  (:class:`pmol.ilc.LtvIlcLaw`, :func:`pmol.sim.rotorpy.linearize_flight`);
* ``LTV, 1st update on hover``: the same, but the first update (from the
  no-learning flight, which is up to 1.4 m off the route) on the hover model;
* for ``payload``, ``LTI hover, no payload`` and ``LTV, no payload``: both laws on
  the vehicle as its controller believes it (the bare Crazyflie): the payload is
  not known to pmol either.

``LTI hover`` and ``LTV`` know the vehicle's parameters (payload included): they
linearise the same equations the truth flies, about hover or about the flight.

A check of the linearisations comes first: the effect of a 2 cm smooth bump on the
setpoint (x and -y, 1.5 s long) on the no-learning flight, re-simulated, against
each model's prediction.

Run: ``python benchmarks/bench_ilc_ltv.py [--seeds 3] [--no-identified]``; writes
``benchmarks/results/ilc/ltv.md``, ``ltv.json`` and ``ltv.png``.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small dense LAPACK calls: no thread contention

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from pmol.ilc import (
    LtvIlcLaw,
    LtvModel,
    rotorpy_linearizer,
    rotorpy_predictor,
    run_ltv_trials,
    run_trials,  # noqa: E402
)
from pmol.sim import RotorPySimulator  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "ilc"
DT = 0.01
ORIGIN = np.array([0.0, 0.0, 1.0])
NOISE = 1e-3
LAM = 1e-4
TRIALS = 4  # trial 0 (no learning) and 3 learning trials
VEHICLES = {
    "payload": {
        "vehicle": "crazyflie",
        "overrides": {"mass": 0.0387},
        "controller_overrides": {"mass": 0.03},
        # what pmol is told of the vehicle when the payload is not known: the bare Crazyflie
        "nominal": {"vehicle": "crazyflie"},
    },
    "hummingbird": {"vehicle": "hummingbird"},
}
COLORS = {
    "LTI hover": "#e08a00",
    "LTI identified": "#7a7a7a",
    "LTV": "#1f5fbf",
    "LTI hover, no payload": "#d1495b",
    "LTV, no payload": "#2a9d8f",
    "LTV, 1st update on hover": "#6a4c93",
}


def figure_eight(
    dt: float,
    a: float = 1.5,
    period: float = 4.5,
    ramp: float = 1.0,
    seconds: float = 8.0,
    hold: float = 0.5,
) -> np.ndarray:
    """The route's deviation from its start point ``(N, 3)`` (m), see the module doc."""
    t = np.arange(int(round(seconds / dt)) + 1) * dt
    up = np.clip(t / ramp, 0, 1)
    dn = np.clip((seconds - hold - t) / ramp, 0, 1)
    rate = 2 * np.pi / period * up * up * (3 - 2 * up) * dn * dn * (3 - 2 * dn)
    phase = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * dt)])
    return np.c_[a * np.sin(phase), 0.5 * a * np.sin(2 * phase), np.zeros_like(t)]


def hover_first(lin, hover):
    """``lin``, except on its first call (the no-learning flight): the hover LTI model."""
    calls = []

    def linearize(sp):
        calls.append(1)
        if len(calls) == 1:
            return LtvModel.from_discrete(hover, sp.shape[0])
        return lin(sp)

    return linearize


def identified(sim: RotorPySimulator, seconds: float):
    from pmol.identification import design_excitation, identify

    rng = np.random.default_rng(100)
    exc = design_excitation(DT, seconds, band_hz=(0.05, 3.0), amplitude=0.3, rng=rng)
    pos = sim.fly(ORIGIN + exc.route, ORIGIN)
    meas = pos + rng.normal(0.0, NOISE, pos.shape)
    model = identify(exc.route, meas - ORIGIN, DT, source="excitation flight")
    return model.vehicle_model(sim.name, DT).with_unit_dc_gain()


def prediction_check(sim, lins, route, models) -> dict:
    """Max and RMS error (m) of each model's prediction of a 2 cm bump's effect on the flight."""
    t = np.arange(route.shape[0]) * DT
    ds = np.zeros_like(route)
    bump = 0.02 * np.sin(np.pi * np.clip((t - 2.0) / 1.5, 0, 1)) ** 2
    ds[:, 0], ds[:, 1] = bump, -bump
    dy = sim.fly(ORIGIN + route + ds, ORIGIN) - sim.fly(ORIGIN + route, ORIGIN)

    def rms(x):
        return float(np.sqrt(np.mean(np.sum(x**2, axis=1))))

    out = {"effect": {"max_m": float(np.abs(dy).max()), "rms_m": rms(dy)}}
    preds = {name: lin(route).response(ds) for name, lin in lins.items()}
    preds.update({name: m.discrete.run(ds) for name, m in models.items()})
    for name, p in preds.items():
        e = p - dy
        out[name] = {
            "max_m": float(np.abs(e).max()),
            "rms_m": rms(e),
            "max_z_m": float(np.abs(e[:, 2]).max()),
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--no-identified", action="store_true")
    ap.add_argument("--excitation-s", type=float, default=40.0)
    args = ap.parse_args()
    route = figure_eight(DT)
    speed = np.linalg.norm(np.diff(route, axis=0), axis=1) / DT
    rows, checks, keep = [], {}, {}
    t_all = time.perf_counter()
    for vname, kw in VEHICLES.items():
        sim = RotorPySimulator(
            vname,
            DT,
            kw["vehicle"],
            overrides=kw.get("overrides", {}),
            controller_overrides=kw.get("controller_overrides", {}),
        )

        def fly(sp, sim=sim):
            return sim.fly(ORIGIN + sp, ORIGIN) - ORIGIN

        phys = {k: v for k, v in kw.items() if k != "nominal"}
        lin = rotorpy_linearizer(ORIGIN, DT, **phys)
        models = {"LTI hover": sim.linearised()}
        lins = {"LTV": lin}
        if "nominal" in kw:
            nom = RotorPySimulator(vname, DT, kw["nominal"]["vehicle"])
            models["LTI hover, no payload"] = nom.linearised()
            lins["LTV, no payload"] = rotorpy_linearizer(ORIGIN, DT, **kw["nominal"])
        if not args.no_identified:
            t0 = time.perf_counter()
            models["LTI identified"] = identified(sim, args.excitation_s)
            print(f"{vname}: identified in {time.perf_counter() - t0:.0f} s")
        checks[vname] = prediction_check(sim, lins, route, models)
        print(f"{vname}: prediction check {checks[vname]}")
        for seed in range(args.seeds):
            hover1 = hover_first(lin, models["LTI hover"])  # fresh: it counts its calls
            runs = {**lins, "LTV, 1st update on hover": hover1, "LTV, trust region": lin}
            preds = {"LTV, trust region": rotorpy_predictor(ORIGIN, DT, **phys)}
            for design in [*models, *runs]:
                t0 = time.perf_counter()
                if design in runs:
                    law = LtvIlcLaw.design_ltv(
                        models["LTI hover"],
                        route,
                        runs[design],
                        lam=LAM,
                        predict=preds.get(design),
                    )
                    res = run_ltv_trials(
                        fly, law, trials=TRIALS, noise_std=NOISE, rng=np.random.default_rng(seed)
                    )
                else:
                    res = run_trials(
                        fly,
                        models[design],
                        route,
                        trials=TRIALS,
                        law="norm-optimal",
                        lam=LAM,
                        check="off",
                        noise_std=NOISE,
                        rng=np.random.default_rng(seed),
                    )
                wall = time.perf_counter() - t0
                rows.append(
                    {
                        "vehicle": vname,
                        "design": design,
                        "seed": seed,
                        "rms_m": res.rms.tolist(),
                        "max_error_m": np.abs(res.errors).max(axis=(1, 2)).tolist(),
                        "shift_max_m": np.abs(res.shifts).max(axis=(1, 2)).tolist(),
                        "wall_s": wall,
                    }
                )
                if seed == 0:
                    keep[(vname, design)] = res
                print(
                    f"{vname:12s} {design:15s} seed {seed}: RMS (mm) "
                    f"{np.round(1e3 * res.rms, 2).tolist()}  [{wall:.0f} s]"
                )
    saturating = saturating_route(args.seeds)
    total = time.perf_counter() - t_all
    OUT.mkdir(parents=True, exist_ok=True)
    meta = {
        "route": "figure-eight a = 1.5 m, 4.5 s per lap, 8 s at 100 Hz",
        "mean_speed_cruise_m_s": float(speed[150:600].mean()),
        "peak_speed_m_s": float(speed.max()),
        "noise_std_m": NOISE,
        "lam": LAM,
        "trials": TRIALS,
        "seeds": args.seeds,
        "wall_s": total,
    }
    (OUT / "ltv.json").write_text(
        json.dumps(
            {"meta": meta, "prediction_check": checks, "rows": rows, "saturating": saturating},
            indent=2,
        )
        + "\n"
    )
    write_md(rows, checks, meta, saturating)
    plot(keep, rows)
    print((OUT / "ltv.md").read_text())


def saturating_route(seeds: int) -> dict:
    """The Crazyflie on a min-jerk route whose peaks (2.8 m/s, 8.7 m/s^2) saturate its rotors.

    LTI hover, the LTV law with full steps, and the LTV law with its trust region
    (``predict``: ``lam`` raised tenfold until the model predicts a lower error).
    """
    from pmol.references import Route

    way = np.array([[0, 0, 1], [1.5, 0, 1], [1.5, 1.5, 1.3], [0, 0, 1]], float)
    ref = Route(way, shape="minjerk", segment_time=1.0, final_hold=0.5).sample(DT)
    origin, route = ref.start, ref.deviation()
    sim = RotorPySimulator("crazyflie", DT, "crazyflie")
    hover = sim.linearised()

    def fly(dev):
        return sim.fly(origin + dev, origin) - origin

    out: dict = {"route": "min-jerk, 1.5 m segments in 1 s, 3.5 s at 100 Hz", "rows": []}
    for seed in range(seeds):
        for design in ("LTI hover", "LTV", "LTV, trust region"):
            rng = np.random.default_rng(seed)
            t0 = time.perf_counter()
            if design == "LTI hover":
                res = run_trials(
                    fly, hover, route, trials=TRIALS, law="norm-optimal", lam=LAM,
                    check="off", noise_std=NOISE, rng=rng,
                )  # fmt: skip
                lams = []
            else:
                pred = rotorpy_predictor(origin, DT) if design != "LTV" else None
                law = LtvIlcLaw.design_ltv(
                    hover, route, rotorpy_linearizer(origin, DT), lam=LAM, predict=pred
                )
                res = run_ltv_trials(fly, law, trials=TRIALS, noise_std=NOISE, rng=rng)
                lams = list(law.steps)
            out["rows"].append(
                {
                    "design": design,
                    "seed": seed,
                    "rms_m": res.rms.tolist(),
                    "shift_max_m": np.abs(res.shifts).max(axis=(1, 2)).tolist(),
                    "lam_per_update": lams,
                    "wall_s": time.perf_counter() - t0,
                }
            )
            print(f"saturating {design:18s} seed {seed}: {np.round(1e3 * res.rms, 1).tolist()}")
    return out


def write_md(rows, checks, meta, saturating=None) -> None:
    lines = [
        "# LTV against LTI norm-optimal ILC on RotorPy vehicles",
        "",
        f"Route: figure-eight (a = 1.5 m, 4.5 s per lap; mean speed "
        f"{meta['mean_speed_cruise_m_s']:.2f} m/s at cruise, peak {meta['peak_speed_m_s']:.2f} "
        "m/s, peak acceleration 6.2 m/s^2), 8 s at 100 Hz from rest. Norm-optimal ILC, "
        f"lam = {meta['lam']:g}, no Q, {1e3 * meta['noise_std_m']:g} mm position noise, "
        f"seeds 0-{meta['seeds'] - 1} (the same noise draws for every design). Trial 0 flies "
        "the route unshifted. RMS of the 3-D error over the whole flight, mean over seeds "
        "(min-max). `benchmarks/bench_ilc_ltv.py`, "
        f"{meta['wall_s'] / 60:.1f} min.",
        "",
        "| vehicle | design | trial 0 (mm) | trial 1 (mm) | trial 2 (mm) | trial 3 (mm) |",
        "|---|---|---|---|---|---|",
    ]
    for v in VEHICLES:
        designs = list(dict.fromkeys(r["design"] for r in rows if r["vehicle"] == v))
        for d in designs:
            R = 1e3 * np.array([r["rms_m"] for r in rows if r["vehicle"] == v and r["design"] == d])
            cells = [
                f"{R[:, j].mean():.2f} ({R[:, j].min():.2f}-{R[:, j].max():.2f})"
                for j in range(R.shape[1])
            ]
            lines.append(f"| {v} | {d} | " + " | ".join(cells) + " |")
    lines += ["", *findings(rows)]
    lines += [
        "",
        "Linearisation check: a 2 cm smooth bump on the setpoint (x and -y, t = 2-3.5 s) "
        "of the no-learning flight; largest error of each model's prediction of its effect "
        "against the re-simulated flight.",
        "",
        "| vehicle | model | max error (mm) | of which z (mm) | RMS error (mm) |",
        "|---|---|---|---|---|",
    ]
    for v, c in checks.items():
        eff = c["effect"]
        lines.append(
            f"| {v} | (effect of the bump) | {1e3 * eff['max_m']:.3f} | | "
            f"{1e3 * eff['rms_m']:.3f} |"
        )
        for k, val in c.items():
            if k != "effect":
                lines.append(
                    f"| {v} | {k} | {1e3 * val['max_m']:.4f} | {1e3 * val['max_z_m']:.4f} | "
                    f"{1e3 * val['rms_m']:.4f} |"
                )
    lines += [
        "",
        "The LTI models are decoupled per axis: the largest part of their error is the z "
        "response to the lateral bump (the thrust tilts with it), which they predict as 0.",
    ]
    if saturating:
        lines += [
            "",
            "## Where the rotors saturate",
            "",
            f"Crazyflie, {saturating['route']} (peak 2.8 m/s, 8.7 m/s^2), the same noise "
            "and seeds. The full LTV step (Gauss-Newton on the linearisation) grows the "
            "shift where the rotors saturate and diverges; the trust region raises `lam` "
            "tenfold until the nonlinear model predicts a lower error "
            "(`LtvIlcLaw.design_ltv(..., predict=rotorpy_predictor(...))`, what "
            '`[iterations] law = "norm-optimal-ltv"` uses).',
            "",
            "| design | trial 0 (mm) | trial 1 (mm) | trial 2 (mm) | trial 3 (mm) | "
            "max shift, last (m) | lam per update (seed 0) |",
            "|---|---|---|---|---|---|---|",
        ]
        for d in dict.fromkeys(r["design"] for r in saturating["rows"]):
            rs = [r for r in saturating["rows"] if r["design"] == d]
            R = 1e3 * np.array([r["rms_m"] for r in rs])
            cells = [
                f"{R[:, j].mean():.1f} ({R[:, j].min():.1f}-{R[:, j].max():.1f})"
                for j in range(R.shape[1])
            ]
            shift = max(r["shift_max_m"][-1] for r in rs)
            lams = ", ".join(f"{x:g}" for x in rs[0]["lam_per_update"]) or "-"
            lines.append(f"| {d} | " + " | ".join(cells) + f" | {shift:.2f} | {lams} |")
    (OUT / "ltv.md").write_text("\n".join(lines) + "\n")


def findings(rows) -> list[str]:
    """The comparison in words, from the measured means (mm)."""

    def mean(v, d):
        R = [r["rms_m"] for r in rows if r["vehicle"] == v and r["design"] == d]
        return 1e3 * np.mean(R, axis=0) if R else None

    def wall(v, d):
        return np.mean([r["wall_s"] for r in rows if r["vehicle"] == v and r["design"] == d])

    out = []
    for v in VEHICLES:
        lti, ltv, first = mean(v, "LTI hover"), mean(v, "LTV"), mean(v, "LTV, 1st update on hover")
        out.append(
            f"- {v}: after 3 trials LTV {ltv[3]:.2f} mm against LTI hover {lti[3]:.2f} mm "
            f"({lti[3] / ltv[3]:.1f}x lower), after 2 trials {ltv[2]:.2f} against {lti[2]:.2f} "
            f"mm ({lti[2] / ltv[2]:.1f}x). After 1 trial LTV is worse ({ltv[1]:.1f} against "
            f"{lti[1]:.1f} mm): its first linearisation is about the no-learning flight, far "
            f"from the route; the first update on the hover model and LTV after it gives "
            f"{first[1]:.1f}, {first[2]:.2f}, {first[3]:.2f} mm. Wall time of 4 flights: "
            f"LTI {wall(v, 'LTI hover'):.0f} s, LTV {wall(v, 'LTV'):.0f} s (4 linearisations)."
        )
    nl, nv = mean("payload", "LTI hover, no payload"), mean("payload", "LTV, no payload")
    if nl is not None:
        out.append(
            f"- With the payload unknown to pmol as well (both laws on the bare Crazyflie), "
            f"both converge slowly: after 3 trials LTV {nv[3]:.1f} mm, LTI {nl[3]:.1f} mm; "
            "the LTV law's advantage needs a model of the vehicle that is right."
        )
    return out


def plot(keep, rows) -> None:
    fig = Figure(figsize=(11, 3.6 * len(VEHICLES)), constrained_layout=True)
    axs = fig.subplots(len(VEHICLES), 2, squeeze=False)
    for i, v in enumerate(VEHICLES):
        ax, bx = axs[i]
        for d, color in COLORS.items():
            R = np.array([r["rms_m"] for r in rows if r["vehicle"] == v and r["design"] == d])
            if R.size == 0:
                continue
            j = np.arange(R.shape[1])
            ax.semilogy(j, R.mean(axis=0), "o-", color=color, label=d)
            ax.fill_between(j, R.min(axis=0), R.max(axis=0), color=color, alpha=0.2)
            res = keep[(v, d)]
            t = np.arange(res.errors.shape[1]) * DT
            bx.semilogy(t, np.linalg.norm(res.errors[-1], axis=1), color=color, lw=0.9, label=d)
        ax.set_xticks(range(TRIALS))
        ax.set_xlabel("trial")
        ax.set_ylabel("RMS error (m)")
        ax.set_title(f"{v}: error per trial (mean, min-max over seeds)", fontsize=10)
        ax.grid(True, which="both", color="0.9")
        ax.legend(fontsize=8, frameon=False)
        bx.set_xlabel("time (s)")
        bx.set_ylabel("|error| (m)")
        bx.set_title(f"{v}: trial {TRIALS - 1}, seed 0", fontsize=10)
        bx.grid(True, which="both", color="0.9")
        bx.legend(fontsize=8, frameon=False)
    fig.savefig(OUT / "ltv.png", dpi=110)


if __name__ == "__main__":
    main()
