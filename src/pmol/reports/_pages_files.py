"""Report pages of single-file outputs: an identified model, a learned shift.

``pmol identify ... --out MODEL.toml`` writes ``MODEL.toml``, its figure
(``MODEL.png`` or ``.svg``) and ``MODEL.html``; ``pmol learn ... --out SHIFT.csv``
writes ``SHIFT.csv``, ``SHIFT.json`` (what was learned, the predicted errors),
its figure and ``SHIFT.html``. The pages are rebuilt from those files alone.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from pmol.errors import InputError
from pmol.reports._html import Report, format_number
from pmol.signals import EXPLAINED_MIN


def sidecar_figure(path: Path) -> Path | None:
    """The figure written beside an output file (``STEM.svg`` preferred, else ``STEM.png``)."""
    for ext in (".svg", ".png"):
        p = path.with_suffix(ext)
        if p.exists():
            return p
    return None


def _pole(re: float, im: float) -> str:
    return f"{re:.4g}" if abs(im) < 1e-9 else f"{re:.4g}{im:+.4g}j"


_AXIS_KEYS = ("fit_percent", "order", "dc_gain", "band_hz", "poles", "dead_time", "offset")


def _axes_meta(meta: dict) -> tuple[dict[str, dict], dict[str, str]]:
    """``(identified axis -> its fields, not identified axis -> why)`` of either file layout.

    pmol writes one ``[vehicles.NAME.identification.AXIS]`` table per axis; files of
    earlier versions kept one table per field (``fit_percent = { z = ... }``).
    """
    axes: dict[str, dict] = {}
    missing: dict[str, str] = {}
    per_axis = {a: meta[a] for a in ("x", "y", "z") if isinstance(meta.get(a), dict)}
    if per_axis:
        for a, t in per_axis.items():
            if t.get("status", "identified") == "identified":
                axes[a] = t
            else:
                missing[a] = str(t.get("reason", t.get("status")))
    else:
        for a in meta.get("fit_percent", {}):
            axes[a] = {k: meta[k][a] for k in _AXIS_KEYS if isinstance(meta.get(k), dict)}
    nid = meta.get("not_identified", [])
    for a in nid if isinstance(nid, list) else list(nid):
        missing.setdefault(a, "the record does not excite it")
    return axes, missing


def identify_report(model_file: str | Path, figure: str | Path | None = None) -> Report:
    """The page of an identified model file (``[vehicles.NAME.identification]``).

    ``figure`` is the identification figure (default: :func:`sidecar_figure`).
    """
    from pmol.validate import read_toml

    path = Path(model_file)
    data = read_toml(path)
    vehicles = data.get("vehicles") if isinstance(data, dict) else None
    if not vehicles or not isinstance(vehicles, dict):
        raise InputError(str(path), "a model file with a [vehicles.NAME] table", "none")
    name, table = next(iter(vehicles.items()))
    meta = table.get("identification")
    if not isinstance(meta, dict):
        raise InputError(
            str(path), f"[vehicles.{name}.identification] (written by pmol identify)", "missing"
        )
    axes, missing = _axes_meta(meta)
    src = meta.get("source") or "the record"
    rep = Report(
        f"Identified closed loop of {name}",
        question=(
            f"Which closed loop, from position setpoint to position, does vehicle {name} fly, "
            f"judging from {src}, and over which frequencies can the model be trusted?"
        ),
    )

    def band_text(b) -> str:
        if b is None or b[0] is None or (isinstance(b[0], float) and math.isnan(b[0])):
            return "no trusted band"
        return f"trusted {b[0]:.3g}-{b[1]:.3g} Hz"

    parts = [
        f"{a}: {t.get('order')} poles, held-out fit {t.get('fit_percent', float('nan')):.1f} %, "
        f"DC gain {t.get('dc_gain', float('nan')):.3g}, {band_text(t.get('band_hz'))}"
        for a, t in axes.items()
    ]
    answer = "; ".join(parts) + "."
    if missing:
        answer += f" Not identified: {', '.join(missing)}."
    rep.set_answer(answer)
    rep.headline(
        [(f"fit {a}", f"{t.get('fit_percent', float('nan')):.1f} %") for a, t in axes.items()]
        + [("method", meta.get("method", "-")), ("samples", meta.get("samples"))]
    )
    warnings = [f"axis {a}: {w}" for a, t in axes.items() for w in t.get("warnings", [])]
    for a, t in axes.items():
        if t.get("fit_percent", 100.0) < 80:
            warnings.append(
                f"axis {a}: the model explains only {t['fit_percent']:.1f} % of the held-out data."
            )
        ef = t.get("error_fit_percent")
        if ef is not None and ef < EXPLAINED_MIN:
            warnings.append(
                f"axis {a}: the model explains {ef:.1f} % of the tracking error r - y (held-out): "
                "a shift learned with it acts on little of the error."
            )
    for a, why in missing.items():
        warnings.append(f"axis {a} not identified ({why}): this file is not a full vehicle.")
    rep.warnings(warnings)

    _per_axis_section(axes, rep)
    sec = rep.section("Data")
    sec.facts(
        [
            ["source", src],
            ["method", meta.get("method")],
            ["sample period (s)", meta.get("dt")],
            ["samples", meta.get("samples")],
            ["held out (fraction, at the end)", meta.get("holdout")],
            ["DC gain", meta.get("dc_gain") if isinstance(meta.get("dc_gain"), str) else "fitted"],
            ["pmol version", meta.get("pmol_version")],
        ]
    )
    fig = Path(figure) if figure is not None else sidecar_figure(path)
    if fig is not None:
        sec = rep.section("Figures")
        sec.figure(
            fig,
            "Measured and simulated outputs (held-out part shaded), the model's frequency "
            "response with the response measured from the data and the trusted band.",
        )
    rep.section("Model file").details(f"{path.name} (the complete file)", path.read_text())
    return rep


def _per_axis_section(axes, rep):
    """The table of the identified axes."""
    sec = rep.section("Per axis")
    rows = []
    for a, t in axes.items():
        band = t.get("band_hz") or [None, None]
        rows.append(
            [
                a,
                t.get("fit_percent"),
                t.get("error_fit_percent"),
                t.get("order"),
                t.get("dc_gain"),
                ", ".join(_pole(re, im) for re, im in t.get("poles", [])),
                f"{format_number(band[0], 3)}-{format_number(band[1], 3)}",
                t.get("peak_db"),
                t.get("dead_time"),
            ]
        )
    sec.table(
        [
            "axis",
            "held-out fit (%)",
            "tracking error explained (%)",
            "poles",
            "DC gain",
            "poles (rad/s)",
            "trusted band (Hz)",
            "gain peak (dB)",
            "dead time (s)",
        ],
        rows,
    )


def _guard_text(g: dict | None) -> str:
    if not g:
        return "-"
    verdict = "passed" if g["passed"] else "FAILED (written with --force)"
    return (
        f"{verdict}: largest shift {g['max_abs_shift_m']:.3g} m of {g['bound_m']:.3g} m, "
        f"chatter {g['chatter_rms_m']:.3g} m of {g['chatter_limit_m']:.3g} m"
    )


def learn_report(shift_csv: str | Path) -> Report:
    """The page of a learned shift (``SHIFT.csv`` with ``SHIFT.json`` beside it)."""
    path = Path(shift_csv)
    m = json.loads(path.with_suffix(".json").read_text())
    rep = Report(
        f"Learned shift for {m['target']}",
        question=(
            f"Which setpoint shift should vehicle {m['target']} fly on its route, learned with "
            f"the {m['law']} law from {len(m['records'])} stored flight(s) of other vehicles?"
        ),
    )
    e0, e1 = m["predicted_rms_without_m"], m["predicted_rms_with_m"]
    ratio = e1 / e0 if e0 else float("nan")
    rep.set_answer(
        f"On the target's nominal model the RMS tracking error would go from {e0:.4g} m to "
        f"{e1:.4g} m ({100 * ratio:.3g} %), with a largest shift of {m['max_abs_shift_m']:.4g} m. "
        "This is a prediction on the model, not a flight."
    )
    rep.headline(
        [
            ("predicted RMS, no shift", f"{e0:.4g} m"),
            ("predicted RMS, shift", f"{e1:.4g} m"),
            ("largest shift", f"{m['max_abs_shift_m']:.4g} m"),
            ("samples", m["samples"]),
        ]
    )
    rep.warnings(m.get("warnings", []))
    sec = rep.section("Sources")
    sec.table(
        ["record", "file", "vehicle", "scale", "weight"],
        [
            [k, r["file"], r["vehicle"], str(r["scale"]), r["weight"]]
            for k, r in enumerate(m["records"])
        ],
    )
    sec.facts(
        [
            ["law", m["law"]],
            ["sample period (s)", m["dt"]],
            ["robust filter", m.get("robust_filter", "-")],
            ["robust low pass (Hz)", m.get("lowpass_hz")],
            ["shift bound (m)", m.get("max_shift_m")],
            ["flyability guard", _guard_text(m.get("flyability"))],
            ["shift file", path.name],
        ],
    )
    fig = sidecar_figure(path)
    if fig is not None:
        rep.section("Figures").figure(
            fig, "The route, the predicted error with and without the shift, and the shift."
        )
    return rep


def data_learn_report(shift_csv: str | Path) -> Report:
    """The page of a shift learned from real flights (``SHIFT.csv``, ``SHIFT.json`` beside it:
    :meth:`pmol.learn.DataShift.header` and the files)."""
    path = Path(shift_csv)
    m = json.loads(path.with_suffix(".json").read_text())
    files = m.get("files") or m.get("sources") or []
    rep = Report(
        "Learned shift from real flights",
        question=(
            f"Which setpoint shift should the vehicle fly on its next route, learned from "
            f"{len(files)} earlier flight(s) of it ({', '.join(map(str, files))})?"
        ),
    )
    axes = m.get("axes", [])
    learned = [a for a in axes if a.get("learned")]
    if learned:
        rep.set_answer(
            "Learned on "
            + ", ".join(
                f"{a['axis']} (error {a['error_rms_m']:.4g} m, predicted "
                f"{a['predicted_rms_m']:.4g} m, {a['predicted_ratio']:.2f})"
                for a in learned
            )  # fmt: skip
            + ". The predictions are by a model fitted to the flight that did not choose the "
            "shift; they are predictions, not a flight."
        )
    else:
        rep.set_answer("No axis was learned: the shift is the one already flown (or zero). "
                       "The reasons are below.")  # fmt: skip
    rep.headline(
        [
            ("axes learned", f"{len(learned)} of {len(axes)}"),
            ("largest shift", f"{m.get('max_abs_shift_m', 0.0):.4g} m"),
            ("samples", m.get("samples")),
            ("laps found", ", ".join(str(a.get("laps")) for a in m.get("alignment", []))),
        ]
    )
    rep.warnings(m.get("warnings", []))

    def ceiling(a: dict) -> str:
        # what repeats bounds what any learner removes: 1 - repeat fraction is left
        f = a.get("repeat_fraction")
        return "-" if f is None else f"{max(0.0, 1.0 - f):.2f}"

    rep.section("Per axis").table(
        ["axis", "learned", "error before (m)", "predicted after (m)", "ratio",
         "left by what does not repeat", "model", "band (Hz)", "binding", "why"],
        [[a["axis"], "yes" if a.get("learned") else "no", format_number(a.get("error_rms_m")),
          format_number(a.get("predicted_rms_m")), format_number(a.get("predicted_ratio")),
          ceiling(a), a.get("model") or "-", str(a.get("band_hz") or "-"),
          ", ".join(a.get("binding") or {}) or "-", a.get("reason", "")]
         for a in axes],
    )  # fmt: skip
    rows = []
    for k, al in enumerate(m.get("alignment", [])):
        for j, p in enumerate(al.get("placements", [])):
            rows.append([files[k] if k < len(files) else k, f"{j + 1} of {al.get('laps')}",
                         al.get("source"), p["offset_s"], f"{p['covered_s'][0]:.2f}-"
                         f"{p['covered_s'][1]:.2f}", p["residual"], p["warped"]])  # fmt: skip
    rep.section("Where the route lies in the flights").table(
        ["flight", "lap", "found or given", "offset (s)", "route covered (s)", "residual",
         "warped"], rows,
    )  # fmt: skip
    env = m.get("envelope") or {}
    rep.section("Flight envelope kept").facts([[k, v] for k, v in env.items()])
    fig = sidecar_figure(path)
    if fig is not None:
        rep.section("Figures").figure(
            fig,
            "Per axis: the last flight's error on the route, the error predicted with the "
            "shift (by the judging model), and the shift.",
        )
    return rep
