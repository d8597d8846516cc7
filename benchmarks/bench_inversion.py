"""Inverses of a non-minimum-phase closed loop: tracking error versus preview, and speed.

Target: the seed's training loop with an attitude lag, per axis
``16 * 20 / ((s^2 + 2.96 s + 16)(s + 20))`` at ``dt = 0.01`` (ZOH zero at -3.526:
non-minimum phase). Route: a minimum-jerk box of six segments. The desired
output of the shift is the no-learning error ``w = (I - P) r``; with a lead of
``L`` samples (the source flies ``L`` samples ahead, so ``x[t] = w[t + 1]`` is known
up to ``t + L - 1``) each inverse gives ``u``, and the error ``w - P u`` is reported
from ``t_1`` on as a percentage of the no-learning RMS. ``auto`` is designed for
the preview it gets. ``causal`` is refused for this loop (its inverse diverges).

Timing: a 10-minute flight at 100 Hz (60 001 samples, 3 axes), each inverse
timed (best of 3) in this process, as a ratio to the causal recursion
``inv(zP).run`` on the same data (which diverges here: its cost only).

Run: ``python benchmarks/bench_inversion.py [--quick]``; prints the tables and
writes ``benchmarks/results/inversion/error_vs_preview.csv``, ``.png`` and
``timings.csv``.
"""

from __future__ import annotations

import argparse
import io
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from pmol.errors import LearningError
from pmol.inverse.registry import make_inverse
from pmol.io.atomic import atomic_write_bytes, atomic_write_text
from pmol.models.vehicle import VehicleModel
from pmol.references.routes import Route

DT = 0.01
OUT = Path(__file__).resolve().parent / "results" / "inversion"
LAG = {"num": [16.0 * 20.0], "den": list(np.polymul([1.0, 2.96, 16.0], [1.0, 20.0]))}
BOX = [[0, 0, 0], [2, 0, 0], [2, 2, 0], [2, 2, 1], [0, 2, 1], [0, 0, 1], [0, 0, 0]]
METHODS = ["causal", "zpetc", "stable", "norm-optimal", "auto"]
PRINT_LEADS = [0, 1, 2, 3, 5, 8, 10, 12, 15, 20, 25, 30, 40, 50]


def target() -> VehicleModel:
    return VehicleModel.from_table("target", {"x": LAG, "y": LAG, "z": LAG}, DT)


def advance(w: np.ndarray) -> np.ndarray:
    return np.vstack([w[1:], w[-1:]])


def error_pct(P, w: np.ndarray, u: np.ndarray) -> float:
    e = w - P.run(u)
    return float(100 * np.sqrt(np.mean(e[1:] ** 2)) / np.sqrt(np.mean(w[1:] ** 2)))


def error_vs_preview(leads: range) -> tuple[list[dict], dict]:
    P = target().discrete
    r = Route(BOX, "minjerk", 1.5, 2.0).sample(DT).deviation()
    w = r - P.run(r)
    x = advance(w)
    fixed = {}
    for m in METHODS[:-1]:
        try:
            fixed[m] = make_inverse(P, m)
        except LearningError as exc:
            fixed[m] = exc
    rows = []
    for lead in leads:
        a = lead - 1  # samples of x = adv(w) beyond t
        for m in METHODS:
            inv = make_inverse(P, "auto", preview=a) if m == "auto" else fixed[m]
            if isinstance(inv, LearningError):
                rows.append(
                    dict(
                        lead=lead,
                        method=m,
                        chosen="refused",
                        error_pct=np.nan,
                        max_shift_m=np.nan,
                        truncation_error=np.nan,
                    )
                )
                continue
            u = inv.apply(x, a)
            rows.append(
                dict(
                    lead=lead,
                    method=m,
                    chosen=inv.method,
                    error_pct=error_pct(P, w, u),
                    max_shift_m=float(np.abs(u).max()),
                    truncation_error=inv.truncation_error(a),
                )
            )
    info = {
        "samples": r.shape[0],
        "zeros": fixed["stable"].unstable_zeros,
        "stable_needed": fixed["stable"].preview_needed,
        "norm_needed": fixed["norm-optimal"].preview_needed,
        "zpetc_needed": fixed["zpetc"].preview_needed,
        "whole": {m: error_pct(P, w, fixed[m].apply(x, None)) for m in METHODS[1:-1]},
    }
    return rows, info


def long_route(rng: np.random.Generator, minutes: float = 10.0) -> np.ndarray:
    seg = 3.0
    n = int(round(minutes * 60 / DT)) + 1
    m = int(minutes * 60 / seg) + 1
    wp = np.cumsum(rng.uniform(-2, 2, size=(m, 3)), axis=0)
    wp[0] = 0.0
    r = Route(wp, "minjerk", seg, 0.0).sample(DT).deviation()
    return r[:n]


def best_of(fn, repeat: int = 3) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def timings(rng: np.random.Generator, minutes: float) -> list[dict]:
    P = target().discrete
    r = long_route(rng, minutes)
    x = advance(r - P.run(r))
    raw = P.advanced().inverse()

    def causal_recursion():
        with np.errstate(all="ignore"):
            raw.run(x)

    base = best_of(causal_recursion)
    rows = [
        dict(
            what="causal recursion inv(zP).run (diverges: cost only)",
            preview="-",
            design_s=0.0,
            apply_s=base,
            ratio=1.0,
        )
    ]
    cases = [
        ("stable", None),
        ("stable", 20),
        ("zpetc", None),
        ("norm-optimal", None),
        ("norm-optimal", 20),
        ("norm-optimal", 5),
        ("auto", 5),
    ]
    for m, a in cases:
        design = best_of(lambda m=m, a=a: make_inverse(P, m, preview=a))
        inv = make_inverse(P, m, preview=a)
        t = best_of(lambda inv=inv, a=a: inv.apply(x, a))
        label = m if m != "auto" else f"auto -> {inv.method}"
        rows.append(
            dict(
                what=label,
                preview="whole record" if a is None else str(a),
                design_s=design,
                apply_s=t,
                ratio=t / base,
            )
        )
    for row in rows:
        row["samples"] = x.shape[0]
    return rows


def figure(rows: list[dict], info: dict) -> bytes:
    fig = Figure(figsize=(7.5, 4.5), dpi=120)
    ax = fig.add_subplot()
    styles = {
        "zpetc": ("#e08a00", "-"),
        "stable": ("#1f5fbf", "-"),
        "norm-optimal": ("#2e933c", "-"),
        "auto": ("k", ":"),
    }
    for m, (c, ls) in styles.items():
        sel = [r for r in rows if r["method"] == m and r["lead"] >= 1]
        ax.semilogy(
            [r["lead"] for r in sel],
            [max(r["error_pct"], 1e-6) for r in sel],
            color=c,
            ls=ls,
            lw=2.2 if m != "auto" else 1.6,
            label=m,
        )
    need = info["stable_needed"] + 1
    ax.axvline(need, color="#1f5fbf", lw=0.8, ls="--")
    ax.text(
        need + 0.5,
        ax.get_ylim()[1] / 3,
        f"stable: lead {need} needed\n(tol 1e-6)",
        color="#1f5fbf",
        fontsize=8,
        va="top",
    )
    ax.axhline(0.1, color="0.5", lw=0.8, ls="--")
    ax.set_xlabel("lead of the source (samples at 100 Hz)")
    ax.set_ylabel("error RMS from t1, % of no learning")
    z = ", ".join(f"{v.real:.3f}" for v in np.unique(np.round(info["zeros"], 6)))
    ax.set_title(f"Inverting a non-minimum-phase loop (zero {z}): error vs preview", fontsize=10)
    ax.grid(True, which="both", color="0.92", lw=0.6)
    ax.legend(frameon=False, fontsize=8)
    ax.text(
        0.99,
        0.02,
        "causal: refused (its inverse diverges)",
        transform=ax.transAxes,
        ha="right",
        fontsize=8,
        color="0.4",
    )
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2-minute flight for the timings")
    args = ap.parse_args()
    rows, info = error_vs_preview(range(0, 51))
    print(
        f"target: 3rd order, lag 20 rad/s, dt {DT} s; route {info['samples']} samples; "
        f"unstable zeros {np.round(info['zeros'].real, 4).tolist()}"
    )
    print(
        f"preview_needed (samples of x beyond t; lead = that + 1): stable "
        f"{info['stable_needed']}, norm-optimal {info['norm_needed']}, zpetc "
        f"{info['zpetc_needed']}"
    )
    print("whole record: " + ", ".join(f"{m} {v:.4f} %" for m, v in info["whole"].items()))
    print("\nerror RMS from t1, % of no-learning RMS, versus lead (samples)")
    print(f"{'lead':>4} " + " ".join(f"{m:>14}" for m in METHODS) + "   auto chose")
    for lead in PRINT_LEADS:
        sel = {r["method"]: r for r in rows if r["lead"] == lead}
        cells = []
        for m in METHODS:
            v = sel[m]["error_pct"]
            cells.append(f"{'refused':>14}" if np.isnan(v) else f"{v:14.4g}")
        print(f"{lead:>4} " + " ".join(cells) + f"   {sel['auto']['chosen']}")
    lines = ["lead,available_x,method,chosen,error_pct,max_shift_m,truncation_error"]
    for r in rows:
        lines.append(
            f"{r['lead']},{r['lead'] - 1},{r['method']},{r['chosen']},"
            f"{r['error_pct']:.6g},{r['max_shift_m']:.6g},{r['truncation_error']:.6g}"
        )
    atomic_write_text(OUT / "error_vs_preview.csv", "\n".join(lines) + "\n")
    atomic_write_bytes(OUT / "error_vs_preview.png", figure(rows, info))

    trows = timings(np.random.default_rng(2019), 2.0 if args.quick else 10.0)
    print(f"\ntimings on a {trows[0]['samples']}-sample, 3-axis flight (best of 3)")
    print(f"{'inverse':<52} {'preview':>12} {'design s':>9} {'apply s':>9} {'x causal':>9}")
    for r in trows:
        print(
            f"{r['what']:<52} {r['preview']:>12} {r['design_s']:9.4f} {r['apply_s']:9.4f} "
            f"{r['ratio']:9.2f}"
        )
    tl = ["inverse,preview,samples,design_s,apply_s,ratio_to_causal"]
    tl += [
        f"{r['what']},{r['preview']},{r['samples']},{r['design_s']:.6g},{r['apply_s']:.6g},"
        f"{r['ratio']:.4g}"
        for r in trows
    ]
    atomic_write_text(OUT / "timings.csv", "\n".join(tl) + "\n")
    print(f"\nwrote {OUT / 'error_vs_preview.csv'}, .png and timings.csv")


if __name__ == "__main__":
    main()
