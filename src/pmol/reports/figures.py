"""Figures of a run: 3-D routes, errors and shifts over time, Bode plots, convergence.

Every function returns a :class:`matplotlib.figure.Figure` built without pyplot's
global state (safe in scripts, tests and servers); :func:`save_figures` writes
them as PNG.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from pmol.models.vehicle import AXES, VehicleModel
from pmol.transfer.convergence import ConvergenceReport

__all__ = [
    "routes_figure",
    "timeseries_figure",
    "bode_figure",
    "convergence_figure",
    "save_figures",
    "run_figures",
]

_REF = dict(color="0.75", lw=3.5, solid_capstyle="round")
_COLORS = {"target": "#1f5fbf", "nolearn": "#d1495b", "source": "#2e933c"}
_SRC_COLORS = ["#2e933c", "#8c5fbf", "#e08a00", "#00a0a0", "#7a7a00", "#b05070"]


def _style(ax) -> None:
    ax.grid(True, color="0.9", lw=0.6)
    for s in ("top", "right"):
        if s in ax.spines:
            ax.spines[s].set_visible(False)


def _route_axes(ax, title: str) -> None:
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(title, fontsize=10)
    ax.view_init(elev=25, azim=-60)


def _equal_3d(ax, pts: np.ndarray) -> None:
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, span = 0.5 * (lo + hi), max(float((hi - lo).max()), 1e-3) * 0.55
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(mid[2] - span, mid[2] + span)


def routes_figure(result) -> Figure:
    """Routes in 3-D: each source and the target, reference versus flight."""
    fig = Figure(figsize=(11, 5.2), constrained_layout=True)
    axs = [fig.add_subplot(1, 2, 1, projection="3d"), fig.add_subplot(1, 2, 2, projection="3d")]
    pts = []
    for k, fl in enumerate(result.sources):
        c = _SRC_COLORS[k % len(_SRC_COLORS)]
        axs[0].plot(*fl.ref.T, **{**_REF, "color": "0.8"}, label="reference" if k == 0 else None)
        axs[0].plot(*fl.pos.T, color=c, lw=1.2, label=f"{fl.label} ({fl.vehicle})")
        axs[0].scatter(*fl.ref[0], color="#c0392b", s=25, depthshade=False)
        axs[0].scatter(*fl.ref[-1], color="#1f3fbf", s=25, depthshade=False)
        pts.append(np.vstack([fl.ref, fl.pos]))
    _equal_3d(axs[0], np.vstack(pts))
    _route_axes(axs[0], "Training vehicles: reference and flight")
    axs[0].legend(loc="upper left", fontsize=8, frameon=False)

    t, n = result.target, result.target_nolearn
    axs[1].plot(*t.ref.T, **_REF, label="reference")
    axs[1].plot(*n.pos.T, color=_COLORS["nolearn"], lw=1.0, ls="--", label="without learning")
    axs[1].plot(*t.pos.T, color=_COLORS["target"], lw=1.2, label="with learning")
    axs[1].scatter(*t.ref[0], color="#c0392b", s=25, depthshade=False, label="start")
    axs[1].scatter(*t.ref[-1], color="#1f3fbf", s=25, depthshade=False, label="end")
    _equal_3d(axs[1], np.vstack([t.ref, n.pos, t.pos]))
    _route_axes(
        axs[1],
        f"Target ({t.vehicle}): RMS error {1000 * n.rms_error:.1f} mm → "
        f"{1000 * t.rms_error:.2f} mm",
    )
    axs[1].legend(loc="upper left", fontsize=8, frameon=False)
    fig.suptitle(f"{result.scenario.name}: {result.scenario.learning.law} law", fontsize=11)
    return fig


def timeseries_figure(result) -> Figure:
    """Tracking error per axis (target with/without learning, sources) and the shift."""
    fig = Figure(figsize=(11, 7.5), constrained_layout=True)
    axs = fig.subplots(3, 2, sharex=True)
    t = result.target.t
    for i, ax_name in enumerate(AXES):
        ax = axs[i, 0]
        for k, fl in enumerate(result.sources):
            ax.plot(
                t,
                fl.error[:, i],
                color=_SRC_COLORS[k % len(_SRC_COLORS)],
                lw=0.8,
                alpha=0.7,
                label=f"{fl.label} ({fl.vehicle})",
            )
        ax.plot(
            t,
            result.target_nolearn.error[:, i],
            color=_COLORS["nolearn"],
            lw=1.0,
            ls="--",
            label="target, without learning",
        )
        ax.plot(
            t,
            result.target.error[:, i],
            color=_COLORS["target"],
            lw=1.3,
            label="target, with learning",
        )
        ax.set_ylabel(f"error {ax_name} (m)")
        _style(ax)
        ax2 = axs[i, 1]
        ax2.plot(t, result.target.shift[:, i], color=_COLORS["target"], lw=1.2, label="target")
        for k, fl in enumerate(result.sources):
            if np.any(fl.shift):
                ax2.plot(
                    t,
                    fl.shift[:, i],
                    color=_SRC_COLORS[k % len(_SRC_COLORS)],
                    lw=0.8,
                    label=fl.label,
                )
        ax2.set_ylabel(f"shift {ax_name} (m)")
        _style(ax2)
    axs[0, 0].legend(fontsize=7, frameon=False, loc="upper right")
    axs[0, 1].legend(fontsize=7, frameon=False, loc="upper right")
    axs[0, 0].set_title("Tracking error r_ref - r", fontsize=10)
    axs[0, 1].set_title("Setpoint shift s", fontsize=10)
    axs[2, 0].set_xlabel("time (s)")
    axs[2, 1].set_xlabel("time (s)")
    return fig


def bode_figure(models: Mapping[str, VehicleModel] | Sequence[VehicleModel]) -> Figure:
    """3 x 3 Bode plots of closed loops: cell (i, j) is the map from setpoint j to position i."""
    models = list(models.values()) if isinstance(models, Mapping) else list(models)
    dt = models[0].dt
    f = np.logspace(-2, np.log10(0.5 / dt), 300)
    fig = Figure(figsize=(11, 9))
    gs = fig.add_gridspec(
        6, 3, left=0.07, right=0.98, bottom=0.06, top=0.93, hspace=0.45, wspace=0.28
    )
    mags = [[fig.add_subplot(gs[2 * i, j]) for j in range(3)] for i in range(3)]
    phs = [
        [fig.add_subplot(gs[2 * i + 1, j], sharex=mags[i][j]) for j in range(3)] for i in range(3)
    ]
    used = np.zeros((3, 3), dtype=bool)
    for k, m in enumerate(models):
        H = m.frequency_response(f)
        c = _SRC_COLORS[k % len(_SRC_COLORS)] if k else _COLORS["target"]
        for i in range(3):
            for j in range(3):
                h = H[:, i, j]
                if not np.any(np.abs(h) > 1e-12):
                    continue
                used[i, j] = True
                mags[i][j].semilogx(
                    f,
                    20 * np.log10(np.abs(h)),
                    color=c,
                    lw=1.2,
                    label=m.name if (i, j) == (0, 0) else None,
                )
                phs[i][j].semilogx(f, np.degrees(np.unwrap(np.angle(h))), color=c, lw=1.2)
    for i in range(3):
        for j in range(3):
            mags[i][j].set_title(f"{AXES[j]} setpoint → {AXES[i]} position", fontsize=8)
            if not used[i, j]:
                for a in (mags[i][j], phs[i][j]):
                    a.set_axis_off()
                mags[i][j].text(
                    0.5,
                    0.0,
                    "no coupling",
                    ha="center",
                    va="center",
                    transform=mags[i][j].transAxes,
                    color="0.5",
                    fontsize=9,
                )
                continue
            for a in (mags[i][j], phs[i][j]):
                _style(a)
                a.tick_params(labelsize=7)
            mags[i][j].set_ylabel("dB", fontsize=7)
            phs[i][j].set_ylabel("deg", fontsize=7)
            if i == 2:
                phs[i][j].set_xlabel("frequency (Hz)", fontsize=8)
    mags[0][0].legend(fontsize=8, frameon=False)
    fig.suptitle("Closed loops, position setpoint to position", fontsize=11)
    return fig


def convergence_figure(report: ConvergenceReport) -> Figure:
    """``sigma_max`` of the convergence map versus frequency, with the bound."""
    fig = Figure(figsize=(6.5, 3.6), constrained_layout=True)
    ax = fig.add_subplot(1, 1, 1)
    floor = max(float(report.sigma.max()) * 1e-12, 1e-16)
    ax.loglog(
        report.f_hz,
        np.maximum(report.sigma, floor),
        color=_COLORS["target"],
        lw=1.3,
        label="σ_max of [..., E_k, ...]",
    )
    if report.robust_sigma is not None:
        u = report.uncertainty
        ax.loglog(
            report.f_hz,
            np.maximum(report.robust_sigma, floor),
            color=_COLORS["nolearn"],
            lw=1.3,
            label=f"robust bound, {100 * u['bound']:g} % above {u['above_hz']:g} Hz",
        )
    ax.axhline(report.bound, color="0.3", ls="--", lw=1.0, label=f"bound {report.bound:g}")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("gain")
    ax.set_title(
        f"Convergence quantity {report.value:.3g} ({'holds' if report.holds else 'fails'})",
        fontsize=10,
    )
    ax.legend(fontsize=8, frameon=False)
    _style(ax)
    return fig


def run_figures(result) -> dict[str, Figure]:
    """All figures of a run, keyed by file stem."""
    figs = {
        "routes": routes_figure(result),
        "timeseries": timeseries_figure(result),
        "bode": bode_figure(result.scenario.vehicles),
        "convergence": convergence_figure(result.convergence),
    }
    if getattr(result, "trials", None) is not None:
        figs["trials"] = result.trials.plot()
    return figs


def save_figures(
    figures: Mapping[str, Figure], directory: str | Path, dpi: int = 130
) -> list[Path]:
    """Write each figure as ``directory/<name>.png``; returns the paths."""
    out = []
    for name, fig in figures.items():
        p = Path(directory) / f"{name}.png"
        fig.savefig(p, dpi=dpi)
        out.append(p)
    return out
