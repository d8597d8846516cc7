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
from pmol.reports.html import Report, format_number
from pmol.reports.pages import resonance_flags

__all__ = ["identify_report", "learn_report", "sidecar_figure"]


def sidecar_figure(path: Path) -> Path | None:
    """The figure written beside an output file (``STEM.svg`` preferred, else ``STEM.png``)."""
    for ext in (".svg", ".png"):
        p = path.with_suffix(ext)
        if p.exists():
            return p
    return None


def _pole(re: float, im: float) -> str:
    return f"{re:.4g}" if abs(im) < 1e-9 else f"{re:.4g}{im:+.4g}j"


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
    axes = list(meta.get("fit_percent", {}))
    missing = list(meta.get("not_identified", []))
    src = meta.get("source") or "the record"
    rep = Report(
        f"Identified closed loop of {name}",
        question=(
            f"Which closed loop, from position setpoint to position, does vehicle {name} fly, "
            f"judging from {src}, and over which frequencies can the model be trusted?"
        ),
    )
    parts = []
    for a in axes:
        band = meta["band_hz"][a]
        band_txt = (
            "no trusted band"
            if band[0] is None or (isinstance(band[0], float) and math.isnan(band[0]))
            else f"trusted {band[0]:.3g}-{band[1]:.3g} Hz"
        )
        parts.append(
            f"{a}: {meta['order'][a]} poles, held-out fit {meta['fit_percent'][a]:.1f} %, "
            f"DC gain {meta['dc_gain'][a]:.3g}, {band_txt}"
        )
    answer = "; ".join(parts) + "."
    if missing:
        answer += f" Not identified (the record does not excite them): {', '.join(missing)}."
    rep.set_answer(answer)
    rep.headline(
        [(f"fit {a}", f"{meta['fit_percent'][a]:.1f} %") for a in axes]
        + [("method", meta.get("method", "-")), ("samples", meta.get("samples"))]
    )
    warnings = resonance_flags(meta.get("poles", {}), meta.get("band_hz", {}))
    for a in axes:
        g = meta["dc_gain"][a]
        if abs(g - 1) > 0.1:
            warnings.append(
                f"axis {a}: DC gain {g:.3g}, far from 1: a position loop with integral action "
                "tracks a constant setpoint exactly; the record may be too short or not at rest."
            )
        if meta["fit_percent"][a] < 80:
            warnings.append(
                f"axis {a}: the model explains only {meta['fit_percent'][a]:.1f} % of the "
                "held-out data."
            )
    if missing:
        warnings.append(
            f"axes {', '.join(missing)} were not identified: this file is not a full vehicle."
        )
    for k, why in (meta.get("dropped_coupling") or {}).items():
        warnings.append(f"coupling {k} left out: {why}")
    rep.warnings(warnings)

    sec = rep.section("Per axis")
    rows = []
    for a in axes:
        band = meta["band_hz"][a]
        rows.append(
            [
                a,
                meta["fit_percent"][a],
                meta["order"][a],
                meta["dc_gain"][a],
                ", ".join(_pole(re, im) for re, im in meta["poles"][a]),
                f"{format_number(band[0], 3)}-{format_number(band[1], 3)}",
                meta.get("dead_time", {}).get(a),
                meta.get("offset", {}).get(a),
            ]
        )
    sec.table(
        [
            "axis",
            "held-out fit (%)",
            "poles",
            "DC gain",
            "poles (rad/s)",
            "trusted band (Hz)",
            "dead time (s)",
            "offset (m)",
        ],
        rows,
    )
    sec = rep.section("Data")
    sec.facts(
        [
            ["source", src],
            ["method", meta.get("method")],
            ["sample period (s)", meta.get("dt")],
            ["samples", meta.get("samples")],
            ["held out (fraction, at the end)", meta.get("holdout")],
            ["pmol version", meta.get("pmol_version")],
        ],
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
