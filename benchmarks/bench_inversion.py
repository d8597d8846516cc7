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

Scaling: the whole-record inverses on 6 001 and 60 001 samples, time per sample
(linear in N: the two agree up to the fixed cost).

Streaming: the exact law with one source, sample by sample
(:class:`pmol.transfer.StreamingLearner`), per inverse, with and without
a 5 Hz robust filter, at leads 1 and 5, on a 1-minute flight: microseconds per
source sample (median of 3, the filters designed beforehand) and the ratio to the
batch ``apply_term`` of the same filters on the same data in this process; the
largest difference to the batch shift and the longest buffer.

Run: ``python benchmarks/bench_inversion.py [--quick]``; prints the tables and
writes ``benchmarks/results/inversion/error_vs_preview.csv``, ``.png``,
``timings.csv``, ``scaling.csv`` and ``streaming.csv``.
"""

from __future__ import annotations

import argparse
import io
import time
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from _common import best_time, median_time
from pmol.errors import LearningError
from pmol.inverse import make_inverse
from pmol.io import atomic_write_bytes, atomic_write_text
from pmol.lti import IDENTITY, ZeroPhaseFIR
from pmol.models import VehicleModel
from pmol.references import Route
from pmol.transfer import StreamingLearner, StreamingTerm, apply_term, design_term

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


def timings(rng: np.random.Generator, minutes: float) -> list[dict]:
    P = target().discrete
    r = long_route(rng, minutes)
    x = advance(r - P.run(r))
    raw = P.advanced().inverse()

    def causal_recursion():
        with np.errstate(all="ignore"):
            raw.run(x)

    base = best_time(causal_recursion)[0]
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
        design = best_time(lambda m=m, a=a: make_inverse(P, m, preview=a))[0]
        inv = make_inverse(P, m, preview=a)
        t = best_time(lambda inv=inv, a=a: inv.apply(x, a))[0]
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


def scaling(rng: np.random.Generator) -> list[dict]:
    """Whole-record apply time per sample at two lengths (linear in N)."""
    P = target().discrete
    r = long_route(rng, 10.0)
    x = advance(r - P.run(r))
    rows = []
    for m in ("stable", "zpetc", "norm-optimal"):
        inv = make_inverse(P, m)
        per = {}
        for n in (6001, 60001):
            per[n] = best_time(lambda inv=inv, n=n: inv.apply(x[:n], None))[0] / n
        rows.append(
            dict(
                inverse=m,
                us_per_sample_6001=1e6 * per[6001],
                us_per_sample_60001=1e6 * per[60001],
                ratio=per[60001] / per[6001],
            )
        )
    return rows


def _stream_case(tgt, src, lam, h, s, q, inverse: str, lead: int) -> dict:
    """One streaming row: the term sample by sample against the batch ``apply_term``.

    Both run the same designed filters (the design is not timed).
    """
    N = h.shape[0]
    filt = design_term("exact", tgt, src, lam, q=q, inverse=inverse, available=lead)
    want = apply_term(filt, h, s, lead)
    t_batch = median_time(lambda: apply_term(filt, h, s, lead))[0]

    def run():
        live = StreamingLearner([StreamingTerm(filt, lead)])
        out = []
        t0 = time.perf_counter()
        for t in range(N):
            out.extend(live.push(0, h[t], s[t]))
        out.extend(live.finish())
        return time.perf_counter() - t0, live, np.array(out)

    runs = [run() for _ in range(3)]
    t_stream = float(np.median([r[0] for r in runs]))
    _, live, got = runs[-1]
    return dict(
        inverse=filt.inverse.method,
        q_half=q.half,
        lead=lead,
        samples=N,
        us_per_sample=1e6 * t_stream / N,
        ratio_to_batch=t_stream / t_batch,
        max_abs_diff_m=float(np.abs(got - want).max()),
        largest_buffer=max(live.buffer_sizes().values()),
    )


def streaming(rng: np.random.Generator, minutes: float) -> list[dict]:
    """Per-sample cost of the streaming learner per inverse (see the module doc)."""
    mp = {"num": [16.0], "den": [1.0, 2.96, 16.0]}
    src_lag = {"num": [16.0 * 25.0], "den": list(np.polymul([1.0, 2.96, 16.0], [1.0, 25.0]))}
    src_mp = {"num": [36.0], "den": [1.0, 7.2, 36.0]}
    r = long_route(rng, minutes)
    lam = np.array([2.0, 0.5, 0.5])
    rows = []
    for inverse in ("causal", "zpetc", "stable", "norm-optimal"):
        if inverse == "causal":  # a minimum-phase learner: the only loop it applies to
            tgt = VehicleModel.from_table("mp", {a: mp for a in "xyz"}, DT)
            src = VehicleModel.from_table("source", {a: src_mp for a in "xyz"}, DT)
        else:
            tgt = target()
            src = VehicleModel.from_table("source", {a: src_lag for a in "xyz"}, DT)
        h = r * lam - src.discrete.run(r * lam) + 1e-3 * rng.normal(size=r.shape)
        s = np.zeros_like(h)
        for q in (IDENTITY, ZeroPhaseFIR.lowpass(5.0, DT)):
            for lead in (1, 5):
                rows.append(_stream_case(tgt, src, lam, h, s, q, inverse, lead))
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

    srows = scaling(np.random.default_rng(7))
    print("\nwhole-record apply, us per sample at 6 001 and 60 001 samples (best of 3)")
    for r in srows:
        print(
            f"{r['inverse']:<14} {r['us_per_sample_6001']:8.3f} {r['us_per_sample_60001']:8.3f} "
            f"ratio {r['ratio']:.2f}"
        )
    sl = ["inverse,us_per_sample_6001,us_per_sample_60001,ratio"]
    sl += [
        f"{r['inverse']},{r['us_per_sample_6001']:.4g},{r['us_per_sample_60001']:.4g},"
        f"{r['ratio']:.3g}"
        for r in srows
    ]
    atomic_write_text(OUT / "scaling.csv", "\n".join(sl) + "\n")

    strows = streaming(np.random.default_rng(11), 0.2 if args.quick else 1.0)
    print(f"\nstreaming learner, exact law, one source, {strows[0]['samples']} samples")
    print(
        f"{'inverse':<14} {'K':>4} {'lead':>4} {'us/sample':>10} {'x batch':>8} {'max diff m':>11}"
    )
    for r in strows:
        print(
            f"{r['inverse']:<14} {r['q_half']:>4} {r['lead']:>4} {r['us_per_sample']:10.1f} "
            f"{r['ratio_to_batch']:8.1f} {r['max_abs_diff_m']:11.1e}"
        )
    stl = ["inverse,q_half,lead,samples,us_per_sample,ratio_to_batch,max_abs_diff_m,largest_buffer"]
    stl += [
        f"{r['inverse']},{r['q_half']},{r['lead']},{r['samples']},{r['us_per_sample']:.4g},"
        f"{r['ratio_to_batch']:.4g},{r['max_abs_diff_m']:.3g},{r['largest_buffer']}"
        for r in strows
    ]
    atomic_write_text(OUT / "streaming.csv", "\n".join(stl) + "\n")
    print(f"\nwrote {OUT}: error_vs_preview.csv, .png, timings.csv, scaling.csv, streaming.csv")


if __name__ == "__main__":
    main()
