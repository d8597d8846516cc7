"""The learning part of a run's report page: filters, guard, limits and ILC trials.

Built from ``metrics.json`` alone (see :mod:`pmol.reports`).
"""

from __future__ import annotations

from typing import Any

from pmol.reports._html import Report, format_number


def robust_text(rf: dict | None) -> str:
    if not rf:
        return "none"
    text = rf.get("kind") or "none"
    if rf.get("cutoff_hz") is not None:
        text += f", cutoff {rf['cutoff_hz']:.3g} Hz"
    if rf.get("requested") == "auto":
        text += " (chosen: " + (rf.get("reason") or "auto") + ")"
    return text


def preview_text(need: Any, avail: Any) -> str:
    if need is None:
        return "-"
    return f"{need} / {avail}"


def learning_section(rep: Report, m: dict) -> None:
    sec = rep.section("Learning")
    c = m.get("convergence") or {}
    if c:
        sec.paragraph(
            f"Convergence quantity {c['value']:.4g} (bound {c.get('bound', 1):g}, "
            f"{'holds' if c['holds'] else 'fails'}; peak at {c.get('peak_hz', float('nan')):.3g} "
            "Hz)" + (" - robust to the stated model uncertainty." if c.get("robust") else ".")
        )
    filt = m.get("filters") or []
    if filt:
        rows = [
            [
                k,
                f["law"],
                f["weight"],
                f["inverse"],
                f["inverse_preview_needed"],
                f["preview_needed"],
                f["robust_filter_half_length"],
                "; ".join(f.get("notes", [])),
            ]
            for k, f in enumerate(filt)
        ]
        sec.table(
            [
                "term",
                "law",
                "weight",
                "inverse",
                "inverse preview (samples)",
                "term preview (samples)",
                "robust filter half-length",
                "notes",
            ],
            rows,
            caption="The learning filters used, one per source with a non-zero weight.",
        )
    guard = m.get("guard") or {}
    if guard:
        sec.subheading("Flyability guard")
        rows = [
            [
                name,
                "passed" if g.get("ok", not g.get("problems")) else "failed",
                g.get("max_abs_shift_m"),
                g.get("bound_m"),
                g.get("chatter_rms_m"),
                g.get("chatter_limit_m"),
                g.get("predicted_ratio"),
                "; ".join(g.get("problems", [])) or "-",
            ]
            for name, g in guard.items()
        ]
        sec.table(
            [
                "shift of",
                "verdict",
                "max |shift| (m)",
                "bound (m)",
                "chatter RMS (m)",
                "chatter limit (m)",
                "predicted error ratio",
                "problems",
            ],
            rows,
            caption="The guard's measures of each learned shift before it was flown.",
        )
    lim = m.get("limits")
    _limits_part(lim, sec)
    tr = m.get("trials")
    _trials_part(sec, tr)


def _limits_part(lim, sec):
    """The limits on the shift and how they were used."""
    if lim:
        sec.subheading("Limits")
        rows = [
            ["max shift", lim.get("max_shift_m"), "m"],
            ["max speed", lim.get("max_speed_m_s"), "m/s"],
            ["max acceleration", lim.get("max_accel_m_s2"), "m/s^2"],
        ]
        rows += [
            [label, ", ".join(f"{v:g}" for v in lim[key]), "m"]
            for label, key in (
                ("geofence min", "geofence_min_m"),
                ("geofence max", "geofence_max_m"),
                ("max overshoot", "max_overshoot_m"),
            )  # fmt: skip
            if lim.get(key)
        ]
        rows += [
            ["method", lim.get("method"), ""],
            ["saturated samples", lim.get("saturated_samples"), ""],
        ]
        if lim.get("solver"):
            rows.append(["QP status", lim["solver"].get("status"), ""])
        sec.table(["limit", "value", "unit"], rows)
        outs = lim.get("output_activity") or []
        if outs:
            sec.table(
                ["bound", "axis", "value (m)", "predicted, learned shift (m)",
                 "predicted, transfer shift (m)", "beyond (m)", "active samples"],
                [
                    [f"{a['field']} ({'max' if a['bound'] == 'y_max' else 'min'})", a["axis"],
                     a["value"], a["peak_before"], a["peak_after"], a["excess_after_m"],
                     a["active_samples"]]
                    for a in outs
                ],
                caption="Output bounds on the transfer's predicted flight (target's nominal "
                "model, from rest at the start point, from t_1): the extreme of the prediction "
                "with the learned shift and with the shift flown, how far it is beyond the "
                "bound (<= 0: inside), and the samples on the bound.",
            )  # fmt: skip


def _trials_part(sec, tr):
    """The ILC trials of the run."""
    if tr:
        sec.subheading("ILC trials")
        rows = []
        for j, (r, q) in enumerate(zip(tr["rms_error_m"], tr["rms_ratio"], strict=True)):
            label = "transfer" if j == 0 and tr.get("start") == "transfer" else f"trial {j}"
            rows.append([j, label, r, 100 * q])
        sec.table(["flight", "what", "RMS error (m)", "of no learning (%)"], rows)
        if tr.get("constraints"):
            from pmol.reports._fig_trials import trial_constraint_rows

            sec.table(
                ["trial", "active bounds (samples)", "max violation", "worst", "met", "QP"],
                trial_constraint_rows(tr["constraints"]),
                caption="Constraint activity per trial: flown violation (m, m/s, m/s^2) of "
                "the worst bound, <= 0 where met; trial 0 flies before any QP.",
            )
        conv = tr.get("convergence") or {}
        if conv:
            sec.paragraph(
                f"ILC convergence ({conv.get('law')}): spectral radius "
                f"{format_number(conv.get('spectral_radius'))}, largest singular value "
                f"{format_number(conv.get('sigma_max'))}, H-infinity "
                f"{format_number(conv.get('hinf'))} "
                f"({'monotonic' if conv.get('monotonic') else 'not monotonic'})."
            )
            sec.bullets(conv.get("notes", []))
