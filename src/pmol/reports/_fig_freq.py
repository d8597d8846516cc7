"""Frequency-domain figures: closed loops beside the learning filters, convergence.

:func:`bode_figure` shows only the channels that carry data (the diagonal, and the
coupling entries that exist), merges axes whose responses are all identical into
one row, and puts beside each vehicle channel the learning filters of the
target: the map from each source's error ``h_k`` (and own shift ``s_k``) to the
target's shift, with the preview its inverse needs. Identified vehicles get the
response measured from their identification data and their trusted band.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure

from pmol.models import VehicleModel
from pmol.reports._style import COLORS, source_color, style_axes
from pmol.transfer import ConvergenceReport
from pmol.validate import AXES

_TINY = 1e-9  # absolute floor of a channel that carries data
_REL = 1e-6  # ... and relative to the largest channel of the same response


def _db(h: np.ndarray) -> np.ndarray:
    return 20 * np.log10(np.maximum(np.abs(h), 1e-300))


def channel_groups(responses: Sequence[np.ndarray]) -> list[list[tuple[int, int]]]:
    """Channels ``(output, input)`` that carry data, identical diagonal ones merged.

    ``responses`` are ``(F, 3, 3)`` arrays; a channel carries data when any of
    them is non-zero there. Diagonal channels on which every response is the
    same share one group (the usual decoupled vehicle: one row for x, y, z).
    """
    used = [
        (i, j)
        for i in range(3)
        for j in range(3)
        if any(np.abs(H[:, i, j]).max() > max(_TINY, _REL * np.abs(H).max()) for H in responses)
    ]
    diag = [(i, i) for i in range(3) if (i, i) in used]
    groups: list[list[tuple[int, int]]] = []
    for c in diag:
        for grp in groups:
            k = grp[0][0]
            if all(
                np.allclose(H[:, k, k], H[:, c[0], c[0]], rtol=1e-9, atol=1e-12) for H in responses
            ):
                grp.append(c)
                break
        else:
            groups.append([c])
    groups += [[c] for c in used if c[0] != c[1]]
    return groups


def _label(group: list[tuple[int, int]]) -> str:
    if len(group) > 1:
        return f"{', '.join(AXES[j] for _, j in group)} (identical axes)"
    i, j = group[0]
    return AXES[i] if i == j else f"{AXES[j]} setpoint → {AXES[i]} position"


def bode_figure(
    models: Mapping[str, VehicleModel] | Sequence[VehicleModel],
    filters: Sequence | None = None,
    *,
    roles: Mapping[str, str] | None = None,
    identified: Mapping[str, object] | None = None,
    preview: Sequence[dict] | None = None,
    post=None,
) -> Figure:
    """Closed loops (left) and learning filters (right), magnitude over phase.

    Parameters
    ----------
    models
        Vehicle models (closed loops, setpoint to position).
    filters
        The target's :class:`pmol.transfer.LawFilters`, one per source term
        (optional: without them only the vehicles are drawn).
    roles
        Vehicle name -> ``"target"`` or ``"source"`` (colours and legend).
    identified
        Vehicle name -> :class:`pmol.identification.IdentifiedModel`: adds the
        measured response (dots) and the trusted band (shaded).
    preview
        ``metrics["target"]["preview"]``: preview each term needs and has.
    post
        The causal robust low pass applied to the learner's shift
        (:class:`pmol.transfer.CausalLowpass`), included in the filters.
    """
    models = list(models.values()) if isinstance(models, Mapping) else list(models)
    filters = list(filters or [])
    roles = dict(roles or {})
    identified = dict(identified or {})
    dt = models[0].dt
    f = np.logspace(-2, np.log10(0.999 * 0.5 / dt), 300)
    P = [m.frequency_response(f) for m in models]
    maps = [flt.frequency_maps(f) for flt in filters]  # (H_k, S_k)
    if post is not None:  # the causal robust low pass on the learner's whole shift
        g = np.asarray(post.response(f)).reshape(-1)[:, None, None]
        maps = [(g * H, g * S) for H, S in maps]
    groups = channel_groups(P + [H for H, _ in maps] + [S for _, S in maps])
    ncol = 2 if filters else 1
    fig = Figure(figsize=(5.6 * ncol + 0.6, 2.9 * len(groups) + 0.9), layout="constrained")
    gs = fig.add_gridspec(2 * len(groups), ncol, height_ratios=[1.15, 0.85] * len(groups))
    first = None
    src_k = 0
    colors = {}
    for m in models:
        if roles.get(m.name) == "target" or (not roles and not colors):
            colors[m.name] = COLORS["target"]
        else:
            colors[m.name] = source_color(src_k)
            src_k += 1
    for g, group in enumerate(groups):
        i, j = group[0]
        mag = fig.add_subplot(gs[2 * g, 0], sharex=first)
        first = first or mag
        ph = fig.add_subplot(gs[2 * g + 1, 0], sharex=first)
        for m, H in zip(models, P, strict=True):
            h = H[:, i, j]
            if np.abs(h).max() <= max(_TINY, _REL * np.abs(H).max()):
                continue
            role = roles.get(m.name)
            lab = m.name + (f" ({role})" if role else "")
            mag.semilogx(f, _db(h), color=colors[m.name], lw=1.3, label=lab)
            ph.semilogx(f, np.degrees(np.unwrap(np.angle(h))), color=colors[m.name], lw=1.3)
            idm = identified.get(m.name)
            if idm is not None:
                _measured(mag, ph, idm, i, j, colors[m.name], first_row=g == 0)
        mag.set_title(f"Closed loop, setpoint to position: {_label(group)}", fontsize=9)
        mag.set_ylabel("magnitude (dB)", fontsize=8)
        ph.set_ylabel("phase (deg)", fontsize=8)
        for a in (mag, ph):
            style_axes(a, grid="both")
        mag.tick_params(labelbottom=False)
        mag.legend(fontsize=7, frameon=False, loc="lower left")
        if filters:
            fm = fig.add_subplot(gs[2 * g, 1], sharex=first)
            fp = fig.add_subplot(gs[2 * g + 1, 1], sharex=first)
            for k, (H, S) in enumerate(maps):
                col = source_color(k)
                name = preview[k]["source"] if preview and k < len(preview) else f"term {k}"
                h = H[:, i, j]
                big = max(_TINY, _REL * max(np.abs(H).max(), np.abs(S).max()))
                if np.abs(h).max() > big:
                    fm.semilogx(f, _db(h), color=col, lw=1.3, label=f"from {name}'s error h")
                    fp.semilogx(f, np.degrees(np.unwrap(np.angle(h))), color=col, lw=1.3)
                s = S[:, i, j]
                if np.abs(s).max() > big:
                    fm.semilogx(
                        f, _db(s), color=col, lw=1.0, ls="--", label=f"from {name}'s shift s"
                    )
                    fp.semilogx(f, np.degrees(np.unwrap(np.angle(s))), color=col, lw=1.0, ls="--")
            fm.set_title(f"Learning filters, to the target's shift: {_label(group)}", fontsize=9)
            for a in (fm, fp):
                style_axes(a, grid="both")
            fm.tick_params(labelbottom=False)
            if fm.lines:
                leg = fm.legend(
                    fontsize=7,
                    frameon=False,
                    loc="upper left",
                    title=_preview_text(filters, preview, post) if g == 0 else None,
                    title_fontsize=7,
                    alignment="left",
                )
                leg.get_title().set_color("0.25")
    fig.supxlabel("frequency (Hz)", fontsize=9)
    fig.suptitle(
        "Frequency responses: vehicles and learning filters"
        if filters
        else "Closed loops, position setpoint to position",
        fontsize=11,
    )
    return fig


def _preview_text(filters: Sequence, preview: Sequence[dict] | None, post=None) -> str:
    lines = []
    if post is not None:
        lines.append(f"with the causal robust low pass at {post.cutoff_hz:.3g} Hz")
    for k, flt in enumerate(filters):
        need = int(flt.inverse.preview_needed)
        have = None
        name = f"term {k}"
        if preview and k < len(preview):
            have, name = preview[k].get("preview_available"), preview[k]["source"]
        have_txt = "" if have is None else f", has {have}"
        lines.append(
            f"{name}: {flt.inverse.method} inverse needs {need} samples "
            f"({need * flt.dt:.3g} s) of preview{have_txt}"
        )
    return "\n".join(lines)


def _measured(mag, ph, idm, i: int, j: int, color: str, first_row: bool) -> None:
    from pmol.identification import empirical_response

    f_m, H_m, coh = empirical_response(idm.u, idm.y, idm.dt)
    if H_m is not None and i == j:
        ok = (coh[:, i] > 0.8) & (f_m < 0.8 * 0.5 / idm.dt)
        if np.any(ok):
            h = H_m[ok, i, j]
            mag.semilogx(
                f_m[ok],
                _db(h),
                "o",
                ms=2.5,
                color=color,
                alpha=0.55,
                label="measured (coherence > 0.8)",
            )
            ph.semilogx(f_m[ok], np.degrees(np.angle(h)), "o", ms=2.5, color=color, alpha=0.55)
    axis = AXES[i]
    m = idm.axes.get(axis)
    if m is not None and not np.isnan(m.band_hz[0]):
        for a in (mag, ph):
            a.axvspan(
                *m.band_hz, color=color, alpha=0.08, label="trusted band" if a is mag else None
            )


def convergence_figure(report: ConvergenceReport) -> Figure:
    """``sigma_max`` of the convergence map versus frequency, with the bound."""
    fig = Figure(figsize=(6.5, 3.6), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    floor = max(float(report.sigma.max()) * 1e-12, 1e-16)
    ax.loglog(
        report.f_hz,
        np.maximum(report.sigma, floor),
        color=COLORS["target"],
        lw=1.3,
        label="largest singular value of [..., E_k, ...]",
    )
    if report.robust_sigma is not None:
        u = report.uncertainty
        ax.loglog(
            report.f_hz,
            np.maximum(report.robust_sigma, floor),
            color=COLORS["nolearn"],
            lw=1.3,
            label=f"robust bound, {100 * u['bound']:g} % model error above {u['above_hz']:g} Hz",
        )
    ax.axhline(report.bound, color="0.3", ls="--", lw=1.0, label=f"bound {report.bound:g}")
    ax.set_xlabel("frequency (Hz)", fontsize=9)
    ax.set_ylabel("gain (1)", fontsize=9)
    verdict = "below the bound: holds" if report.holds else "not below the bound: fails"
    ax.set_title(f"Convergence quantity {report.value:.3g} ({verdict})", fontsize=10)
    ax.legend(fontsize=8, frameon=False)
    style_axes(ax, grid="both")
    return fig
