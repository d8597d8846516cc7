"""Identification of every shared real flight log, per axis, as ``pmol identify`` does it.

Run: ``python benchmarks/bench_real_logs_ident.py [--out benchmarks/results/real-logs]``

For every log in ``$PMOL_SHARED/data`` (or ``shared/data`` beside the repo):
import it, identify every axis with the defaults (segments picked from the
data and the flight modes, initial state estimated, DC gain 1, couplings only
when the held-out data ask for them) and report, per axis: identified or why
not, held-out fit, order, poles, damping, natural frequency, trusted and
excited band, segments, kept couplings, warnings, and the wall time. Never
reads ``holdout/``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from pmol.errors import PmolError

AXES = "xyz"


def shared_data() -> Path:
    """``$PMOL_SHARED/data``, else ``shared/data`` beside the repo or inside it."""
    repo = Path(__file__).resolve().parents[1]
    cands = [Path(os.environ["PMOL_SHARED"]) / "data"] if os.environ.get("PMOL_SHARED") else []
    cands += [repo.parent / "shared" / "data", repo / "shared" / "data"]
    for c in cands:
        if c.is_dir():
            return c
    raise SystemExit("shared/data not found (set PMOL_SHARED or put shared/ beside the repo)")


def load(path: Path, topic: str | None):
    """(record, note): ``pmol.import_log``, as ``pmol identify`` reads a log."""
    import warnings

    from pmol.io import ImportOptions, import_log

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        imp = import_log(path, ImportOptions(setpoint_topic=topic or "auto"))
    rec = imp.flight
    segs = rec.segments(by_mode=False)
    note = f"{rec.n_samples} samples at dt = {rec.dt:g} s, position-tracked " + (
        ", ".join(f"{s.t_start:.1f}-{s.t_end:.1f} s {s.mode_name} {''.join(s.axes)}" for s in segs)
        or "nowhere"
    )
    if caught:
        note += "; import warnings: " + "; ".join(str(w.message) for w in caught)
    return rec, note


def _axis_row(model, a):
    st = model.status.get(a)
    if st is None:
        return {"axis": a, "status": "not looked at"}
    if not st.identified:
        return {"axis": a, "status": "not identified", "reason": st.reason}
    m = model.axes[a]
    order_ = np.lexsort((m.poles.imag, np.abs(m.poles)))
    p = m.poles[order_]
    return {
        "axis": a,
        "status": "identified",
        "fit_percent": round(m.fit, 2),
        "error_fit_percent": round(m.error_fit, 2),
        "order": m.order,
        "dc_gain": m.dc_gain,
        "poles": [[round(float(x.real), 4), round(float(x.imag), 4)] for x in p],
        "damping": [round(float(z), 3) for z in m.damping[order_]],
        "natural_frequency_hz": [round(float(f), 4) for f in m.natural_frequency_hz[order_]],
        "band_hz": [round(m.band_hz[0], 4), round(m.band_hz[1], 4)],
        "excited_hz": [round(m.excited_hz[0], 4), round(m.excited_hz[1], 4)],
        "segments_s": [[round(t0, 2), round(t1, 2)] for t0, t1 in m.segments],
        "coupling_kept": [c.name for c in m.coupling.values()],
        "warnings": list(m.warnings),
    }


def run(logs: list[tuple[Path, str | None]]) -> list[dict]:
    from pmol.identification import identify

    rows = []
    for path, topic in logs:
        entry = {"log": f"{path.parent.name}/{path.name}", "topic": topic or "default"}
        try:
            rec, note = load(path, topic)
        except (PmolError, OSError, ValueError) as exc:
            entry.update(result="import failed", reason=str(exc))
            rows.append(entry)
            continue
        entry["import"] = note
        t0 = time.perf_counter()
        try:
            model = identify(rec, source=path.name)
        except PmolError as exc:
            entry.update(
                result="no axis identified",
                reason=str(exc),
                time_s=round(time.perf_counter() - t0, 2),
            )
            rows.append(entry)
            continue
        entry["time_s"] = round(time.perf_counter() - t0, 2)
        entry["result"] = "identified: " + ", ".join(model.axes)
        entry["axes"] = [_axis_row(model, a) for a in AXES]
        rows.append(entry)
    return rows


def _fmt_list(v, fmt="{:.3g}"):
    return ", ".join(fmt.format(x) for x in v)


def _pole(p):
    re, im = p
    return f"{re:.3g}" if abs(im) < 1e-9 else f"{re:.3g}{im:+.3g}j"


def markdown(rows: list[dict]) -> str:
    lines = [
        "# Identification of the shared real logs",
        "",
        "`python benchmarks/bench_real_logs_ident.py --out benchmarks/results/real-logs`: "
        "`pmol.import_log` then `identify(flight)` with the defaults (what "
        "`pmol identify LOG --out M.toml` runs), on every log of `shared/data`.",
        "",
        "*error fit*: the fit (%) of the tracking error `r - y` by the model's `r - yhat` "
        "on the same held-out samples; a shift learned with the model acts on that share.",
        "",
        "| log | axis | result | fit % | error fit % | order | poles (rad/s) | damping "
        "| f_n (Hz) | trusted band (Hz) | segments (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    notes = []
    for r in rows:
        name = r["log"] + ("" if r["topic"] == "default" else f" ({r['topic']})")
        if "axes" not in r:
            lines.append(f"| {name} | - | {r['result']}: {r.get('reason', '')} | | | | | | | | |")
            continue
        for ax in r["axes"]:
            if ax["status"] != "identified":
                lines.append(
                    f"| {name} | {ax['axis']} | not identified: {ax.get('reason', '')} "
                    "| | | | | | | | |"
                )
                continue
            lo, hi = ax["band_hz"]
            band = "none" if math.isnan(lo) else f"{lo:.3g}-{hi:.3g}"
            segs = ", ".join(f"{a:.1f}-{b:.1f}" for a, b in ax["segments_s"])
            kept = f"; coupling {', '.join(ax['coupling_kept'])}" if ax["coupling_kept"] else ""
            lines.append(
                f"| {name} | {ax['axis']} | identified{kept} | {ax['fit_percent']:.1f} | "
                f"{ax['error_fit_percent']:.1f} | {ax['order']} | "
                f"{', '.join(_pole(p) for p in ax['poles'])} | "
                f"{_fmt_list(ax['damping'], '{:.2f}')} | "
                f"{_fmt_list(ax['natural_frequency_hz'])} | {band} | {segs} |"
            )
            for w in ax["warnings"]:
                notes.append(f"- {name} {ax['axis']}: {w}")
        lines.append(f"| {name} | | {r['import']}; {r['time_s']:.1f} s | | | | | | | | |")
    if notes:
        lines += ["", "Warnings:", "", *notes]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=None, help="directory for identification.md/.json")
    args = parser.parse_args()
    data = shared_data()
    logs: list[tuple[Path, str | None]] = []
    for sub in ("px4", "ardupilot"):
        for path in sorted((data / sub).glob("*")):
            if path.suffix.lower() in (".ulg", ".bin", ".tlog"):
                logs.append((path, None))
    rows = run(logs)
    text = markdown(rows)
    print(text)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "identification.json").write_text(json.dumps(rows, indent=1, default=str))
        (out / "identification.md").write_text(text)


if __name__ == "__main__":
    main()
