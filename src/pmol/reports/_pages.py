"""The report page of an output folder, built from its files alone.

:func:`write_report` (what ``pmol report PATH`` runs) looks at what ``PATH`` holds
and builds the matching page with :class:`pmol.reports.Report`:

* a run folder (``pmol run``, ``pmol demo``; ``metrics.json``, ``series.csv``,
  ``scenario.toml``, figures): ``PATH/report.html``;
* a reproduction folder (``pmol reproduce``; ``reproduce.json``,
  ``seed_comparison.json``, overlay figures, one run folder per study):
  ``PATH/report.html``, linking each study's own report;
* an identified model file (``pmol identify``; ``MODEL.toml`` and its figure
  ``MODEL.png`` or ``.svg``): ``MODEL.html`` beside it;
* a learned shift (``pmol learn``; ``SHIFT.csv`` and ``SHIFT.json``):
  ``SHIFT.html`` beside it.

Nothing needs the in-memory result: the page can be rebuilt at any time, e.g.
after editing a figure.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from pmol.errors import InputError
from pmol.reports._html import Report, Section, figure_files, format_number, load_json
from pmol.reports._pages_learning import learning_section, preview_text, robust_text

#: What each standard figure shows (file stem -> caption).
FIGURE_CAPTIONS = {
    "routes": "Routes in 3-D: the training vehicles' and the target's reference and flights.",
    "timeseries": "Tracking error per axis (linear and, below, the 3-D error on a log scale), "
    "the setpoint shift, and the commanded speed and acceleration against the limits.",
    "bode": "Frequency responses: the vehicles' closed loops (setpoint to position) beside the "
    "learning filters (source error and source shift to the target's shift).",
    "convergence": "The seed's convergence quantity against frequency, with the bound.",
    "trials": "RMS tracking error of every flight of the target: transfer, then each ILC trial.",
    "trial_constraints": "Constrained ILC: the samples each bound was active in every "
    "trial's update, and the worst flown violation relative to its bound (<= 0: met).",
    "identification": "Identification: measured and simulated outputs, the model's frequency "
    "response with the measured one and the trusted band.",
}


def _read_series(path: Path) -> dict[str, np.ndarray]:
    with open(path) as fh:
        names = fh.readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if data.shape[1] != len(names):
        raise InputError(str(path), f"{len(names)} columns per row", data.shape[1])
    return {n: data[:, i] for i, n in enumerate(names)}


def _mm(v: float | None) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{1000 * v:.3g} mm" if abs(v) >= 1e-4 else f"{v:.2g} m"


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{100 * v:.3g} %"


def report_path(path: str | os.PathLike) -> Path:
    """Where the report of ``path`` goes: ``DIR/report.html`` or ``FILE`` with ``.html``."""
    p = Path(path)
    return p / "report.html" if p.is_dir() else p.with_suffix(".html")


# ------------------------------------------------------------------ checks
def derived_checks(m: dict) -> list[str]:
    """Warnings the numbers in ``metrics.json`` imply, for those not already stated."""
    have = " ".join(m.get("warnings", [])).lower()
    out = []
    c = m.get("convergence") or {}
    if c and not c.get("holds", True) and "convergence" not in have:
        out.append(
            f"The convergence quantity is {c['value']:.3g}, not below {c.get('bound', 1):g}: "
            "the seed's condition fails, so the learned shift is not guaranteed to reduce the "
            f"target's error (worst at {c.get('peak_hz', float('nan')):.3g} Hz)."
        )
    for p in (m.get("target") or {}).get("preview", []):
        need, avail = p.get("preview_needed"), p.get("preview_available")
        if isinstance(need, int) and isinstance(avail, int) and avail < need:
            if "preview" not in have:
                out.append(
                    f"{p['source']}: the inverse needs {need} samples of preview but the source "
                    f"is only {avail} ahead: the shift is less accurate than the models allow."
                )
    lim = m.get("limits") or {}
    solver = lim.get("solver") or {}
    status = str(solver.get("status", "solved"))
    if solver and status != "solved" and "inaccurate" not in have:
        out.append(f"The limits QP ended '{status}': the shift may violate the limits slightly.")
    return out


# ------------------------------------------------------------------ run page
def _question(m: dict, sc: dict | None) -> str:
    t = m["target"]
    srcs = m.get("sources", [])
    parts = []
    for s in srcs:
        lead = s["lead"]
        when = "recorded beforehand" if lead == "all" else f"{lead} sample(s) ahead"
        scale = s["scale"]
        sc_txt = "" if all(abs(v - 1) < 1e-12 for v in scale) else f", route scaled {scale}"
        parts.append(f"{s['vehicle']} ({when}{sc_txt})")
    route = ""
    if sc and "reference" in sc:
        ref = sc["reference"]
        route = (
            f" ({len(ref.get('waypoints', []))} waypoints, {ref.get('shape', 'minjerk')} route, "
            f"{m['samples'] * m['dt']:.3g} s)"
        )
    q = (
        f"How accurately does vehicle {t['vehicle']} fly its route{route} when it shifts its "
        f"position setpoint by what it learns from {', '.join(parts) or 'no source'} with the "
        f"{m['law']} law"
    )
    if m.get("trials"):
        n = len(m["trials"]["rms_error_m"]) - 1
        q += f", and then from {n} flight(s) of its own (ILC, {m['trials']['law']})"
    return q + "?"


def _answer(m: dict) -> str:
    t = m["target"]
    text = (
        f"The RMS tracking error goes from {_mm(t['rms_error_without_learning_m'])} without "
        f"learning to {_mm(t['rms_error_m'])} with it ({_pct(t['rms_ratio'])} of it); the largest "
        f"shift is {format_number(t['max_abs_shift_m'], 3)} m."
    )
    c = m.get("convergence")
    if c:
        text += (
            f" The convergence quantity is {c['value']:.3g} "
            f"({'below 1: the condition holds' if c['holds'] else 'not below 1: it fails'})."
        )
    return text


def _axis_table(series: dict[str, np.ndarray], m: dict) -> tuple[list[str], list[list[Any]]]:
    flights = [("target, with learning", "target_ref", "target_pos")]
    flights.insert(0, ("target, without learning", "target_ref", "target_pos_nolearn"))
    for s in m.get("sources", []):
        k = s["index"]
        flights.insert(0, (f"source{k} ({s['vehicle']})", f"source{k}_ref", f"source{k}_pos"))
    header = ["flight"]
    for a in "xyz":
        header += [f"RMS {a} (m)", f"max |{a}| (m)"]
    rows = []
    for label, ref, pos in flights:
        row: list[Any] = [label]
        for a in "xyz":
            key_r, key_p = f"{ref}_{a}", f"{pos}_{a}"
            if key_r not in series or key_p not in series:
                row += [None, None]
                continue
            e = series[key_r] - series[key_p]
            row += [float(np.sqrt(np.mean(e**2))), float(np.max(np.abs(e)))]
        rows.append(row)
    return header, rows


def _identification_section(rep: Report, ident: dict, directory: Path) -> list[str]:
    if not ident:
        return []
    sec = rep.section("Identification")
    sec.paragraph(
        "Vehicles without a model were identified from an excitation flight of their truth "
        "before anything was learned; the fitted closed loops replaced the missing models."
    )
    rows, flags = [], []
    for name, d in ident.items():
        for a, fit in d["fit_percent"].items():
            band = d["trusted_band_hz"].get(a)
            poles = d["poles"].get(a, [])
            rows.append(
                [
                    name,
                    a,
                    fit,
                    len(poles),
                    ", ".join(_pole_text(re, im) for re, im in poles),
                    "-" if band is None else f"{band[0]:.3g}-{band[1]:.3g}",
                ]
            )
        flags += [f"vehicle {name}: {w}" for w in d.get("warnings", [])]
    sec.table(
        ["vehicle", "axis", "held-out fit (%)", "order", "poles (rad/s)", "trusted band (Hz)"],
        rows,
    )
    files = [d.get("model_file") for d in ident.values() if d.get("model_file")]
    for f in files:
        if (directory / f).exists():
            sec.link(f, f"model file {f}")
    return flags


def _pole_text(re: float, im: float) -> str:
    return f"{re:.3g}" if abs(im) < 1e-9 else f"{re:.3g}{im:+.3g}j"


def run_report(directory: str | os.PathLike) -> Report:
    """The page of a run folder (``metrics.json`` and what lies beside it)."""
    d = Path(directory)
    m = load_json(d / "metrics.json")
    sc_text = (d / "scenario.toml").read_text() if (d / "scenario.toml").exists() else None
    sc = None
    if sc_text is not None:
        from pmol.validate import tomllib

        try:
            sc = tomllib.loads(sc_text)
        except tomllib.TOMLDecodeError:
            sc = None
    t = m["target"]
    rep = Report(f"{m['scenario']}: vehicle {t['vehicle']}", question=_question(m, sc))
    rep.set_answer(_answer(m))
    tiles = [
        ("RMS error, no learning", _mm(t["rms_error_without_learning_m"])),
        ("RMS error, learning", _mm(t["rms_error_m"])),
        ("ratio", _pct(t["rms_ratio"])),
        ("max error, learning", _mm(t["max_error_m"])),
        ("largest shift", f"{format_number(t['max_abs_shift_m'], 3)} m"),
    ]
    if m.get("convergence"):
        c = m["convergence"]
        tiles.append(("convergence", f"{c['value']:.3g} ({'holds' if c['holds'] else 'fails'})"))
    if m.get("trials"):
        tiles.append(("after ILC trials", _pct(m["trials"]["rms_ratio"][-1])))
    rep.headline(tiles)
    warnings = list(m.get("warnings", [])) + derived_checks(m)

    sec = rep.section("Scenario")
    rows = [
        ["scenario", m["scenario"]],
        [
            "sample period",
            f"{m['dt']:g} s ({m['samples']} samples, {m['samples'] * m['dt']:.3g} s)",
        ],
        ["target vehicle", t["vehicle"]],
        ["law", m["law"]],
        ["robust filter", robust_text(m.get("robust_filter"))],
        ["inverse", ", ".join(m.get("inverse", [])) or "-"],
    ]
    if sc and "reference" in sc:
        ref = sc["reference"]
        rows.append(["route", f"{ref.get('shape', 'minjerk')}, {len(ref['waypoints'])} waypoints"])
    sec.facts(rows)
    if sc_text:
        sec.details("scenario.toml (the complete file)", sc_text)

    _flights_section(d, m, rep, t)

    learning_section(rep, m)
    warnings += _identification_section(rep, m.get("identified") or {}, d)
    rep.warnings(warnings)
    _figures_section(rep, d)
    _files_section(rep, d)
    return rep


def _flights_section(d, m, rep, t):
    """The flights of the run: sources and target, one row each."""
    sec = rep.section("Flights")
    rows = []
    for s in m.get("sources", []):
        rows.append(
            [
                f"source{s['index']}",
                s["vehicle"],
                str(s["scale"]),
                str(s["lead"]),
                s["weight"],
                s["rms_error_m"],
                s["max_error_m"],
                s["max_abs_shift_m"],
                preview_text(s.get("preview_needed"), s.get("preview_available")),
            ]
        )
    rows.append(
        [
            "target, no learning",
            t["vehicle"],
            "-",
            "-",
            None,
            t["rms_error_without_learning_m"],
            t["max_error_without_learning_m"],
            0.0,
            "-",
        ]
    )
    rows.append(
        [
            "target, learning",
            t["vehicle"],
            "-",
            "-",
            None,
            t["rms_error_m"],
            t["max_error_m"],
            t["max_abs_shift_m"],
            "-",
        ]
    )
    sec.table(
        [
            "flight",
            "vehicle",
            "scale",
            "lead (samples)",
            "weight",
            "RMS error (m)",
            "max error (m)",
            "max |shift| (m)",
            "preview needed / available",
        ],
        rows,
        caption="Per source and for the target (3-D errors).",
    )
    if (d / "series.csv").exists():
        header, rows = _axis_table(_read_series(d / "series.csv"), m)
        sec.table(header, rows, caption="Per axis (from series.csv).")


def _figures_section(rep: Report, d: Path, skip: tuple[str, ...] = ()) -> Section | None:
    figs = {k: v for k, v in figure_files(d).items() if k not in skip}
    if not figs:
        return None
    sec = rep.section("Figures")
    order = [k for k in FIGURE_CAPTIONS if k in figs] + sorted(
        k for k in figs if k not in FIGURE_CAPTIONS
    )
    for k in order:
        sec.figure(figs[k], FIGURE_CAPTIONS.get(k, k))
    return sec


def _files_section(rep: Report, d: Path) -> None:
    files = sorted(
        p.name
        for p in d.iterdir()
        if p.is_file() and p.name != "report.html" and not p.name.startswith(".")
    )
    if files:
        sec = rep.section("Files")
        sec.html("<ul>" + "".join(f'<li><a href="{f}">{f}</a></li>' for f in files) + "</ul>")


# -------------------------------------------------------------- dispatcher
def build_report(path: str | os.PathLike) -> Report:
    """The :class:`Report` for an output folder or file (see the module doc)."""
    p = Path(path)
    if p.is_dir():
        if (p / "reproduce.json").exists():
            from pmol.reports._pages_seed import reproduce_report

            return reproduce_report(p)
        if (p / "metrics.json").exists():
            return run_report(p)
        raise InputError(
            str(path), "a pmol output folder (with metrics.json or reproduce.json)", "neither"
        )
    if not p.exists():
        raise FileNotFoundError(2, "no such file or directory", str(path))
    from pmol.reports._pages_files import identify_report, learn_report

    if p.suffix.lower() == ".toml":
        return identify_report(p)
    if p.suffix.lower() == ".csv" and p.with_suffix(".json").exists():
        return learn_report(p)
    raise InputError(
        str(path),
        "an output folder, an identified MODEL.toml or a learned SHIFT.csv (with SHIFT.json)",
        p.name,
    )


def write_report(path: str | os.PathLike) -> Path:
    """Build the report of ``path`` and write it (see :func:`report_path`); returns its path."""
    rep = build_report(path)
    return rep.write(report_path(path))
