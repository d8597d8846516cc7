"""Overlay of the seed's own figure data on pmol's curves (``pmol reproduce``).

The seed's paths are drawn as black dots (the points its figure files hold)
joined by a thin line; pmol's flights as coloured lines. Each panel is a 2-D
projection, which shows the distances far better than a 3-D view.
:func:`seed_bode_figure` draws the seed's Fig. 4: the closed loops in its colours
(:data:`SEED_BODE_COLORS`), levels its data imply, and pmol's learning filters.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.figure import Figure

from pmol.reports._style import COLORS, style_axes

_PROJ = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


def overlay_figure(
    panels: Sequence[dict],
    title: str,
    projections: Sequence[str] = ("xy", "xz"),
) -> Figure:
    """One column per panel, one row per projection.

    Each panel is ``{"title": str, "seed": (M, 3) array or None, "seed_label": str,
    "seed_line": bool (join the seed's points, default True), "reference": (K, 3)
    array or None, "curves": [(label, (N, 3) array, colour, linestyle)], "note":
    str}``; the note (e.g. the distances) is printed under the panel's title.
    """
    ncol, nrow = len(panels), len(projections)
    fig = Figure(figsize=(5.2 * ncol, 4.3 * nrow + 0.5), layout="constrained")
    axs = fig.subplots(nrow, ncol, squeeze=False)
    for c, pan in enumerate(panels):
        for r, proj in enumerate(projections):
            i, j = _PROJ[proj]
            ax = axs[r, c]
            ref = pan.get("reference")
            if ref is not None:
                ax.plot(
                    ref[:, i],
                    ref[:, j],
                    color="0.8",
                    lw=4,
                    solid_capstyle="round",
                    label="reference",
                    zorder=1,
                )
            for label, path, color, ls in pan["curves"]:
                ax.plot(path[:, i], path[:, j], color=color, lw=1.3, ls=ls, label=label, zorder=2)
            s = pan.get("seed")
            if s is not None:
                if pan.get("seed_line", True):
                    ax.plot(s[:, i], s[:, j], color=COLORS["seed"], lw=0.6, zorder=3)
                ax.plot(
                    s[:, i],
                    s[:, j],
                    "o",
                    ms=2.8,
                    color=COLORS["seed"],
                    zorder=4,
                    label=pan.get("seed_label", "seed (figure data)"),
                )
            ax.set_xlabel(f"{proj[0]} (m)", fontsize=9)
            ax.set_ylabel(f"{proj[1]} (m)", fontsize=9)
            ax.set_aspect("equal", adjustable="datalim")
            style_axes(ax)
            if r == 0:
                note = pan.get("note")
                ax.set_title(pan["title"] + (f"\n{note}" if note else ""), fontsize=9)
                ax.legend(fontsize=7, frameon=False, loc="best")
    fig.suptitle(title, fontsize=11)
    return fig


#: The seed's colours in its Fig. 4: red the training UAV, blue the target.
SEED_BODE_COLORS = {"training": "#d62728", "target": "#1f5fbf"}


def _db(h: np.ndarray) -> np.ndarray:
    return 20 * np.log10(np.maximum(np.abs(h), 1e-300))


def _phase(h: np.ndarray) -> np.ndarray:
    return np.degrees(np.unwrap(np.angle(h)))


def seed_bode_figure(
    f_hz: np.ndarray,
    loops: Sequence[tuple[str, np.ndarray, str]],
    filters: Sequence[tuple[str, np.ndarray, str, str]] = (),
    marks: Sequence[tuple[str, float, str]] = (),
    title: str = "Closed loops of the seed's UAVs and pmol's learning filters",
) -> Figure:
    """Magnitude over phase: closed loops (left) and learning filters (right).

    ``loops`` are ``(label, response (F,), colour)``; ``filters`` ``(label,
    response (F,), colour, linestyle)``; ``marks`` ``(label, level in dB,
    colour)`` are drawn as horizontal dotted lines on the loops' magnitude (a
    level the seed's data imply, e.g. a resonant peak).
    """
    f = np.asarray(f_hz, dtype=float)
    ncol = 2 if filters else 1
    fig = Figure(figsize=(5.4 * ncol + 0.6, 5.6), layout="constrained")
    gs = fig.add_gridspec(2, ncol, height_ratios=[1.2, 0.8])
    mag = fig.add_subplot(gs[0, 0])
    ph = fig.add_subplot(gs[1, 0], sharex=mag)
    for label, h, color in loops:
        mag.semilogx(f, _db(h), color=color, lw=1.5, label=label)
        ph.semilogx(f, _phase(h), color=color, lw=1.5)
    for label, level, color in marks:
        mag.axhline(level, color=color, lw=1.0, ls=":", label=label)
    mag.set_title("Closed loops, setpoint to position (x, y, z identical)", fontsize=9)
    mag.set_ylabel("magnitude (dB)", fontsize=8)
    ph.set_ylabel("phase (deg)", fontsize=8)
    mag.legend(fontsize=7, frameon=False, loc="lower left")
    axes = [mag, ph]
    if filters:
        fm = fig.add_subplot(gs[0, 1], sharex=mag)
        fp = fig.add_subplot(gs[1, 1], sharex=mag)
        for label, h, color, ls in filters:
            fm.semilogx(f, _db(h), color=color, lw=1.3, ls=ls, label=label)
            fp.semilogx(f, _phase(h), color=color, lw=1.3, ls=ls)
        fm.set_title("pmol's learning filters, to the target's shift (Sec. IV)", fontsize=9)
        fm.legend(fontsize=7, frameon=False, loc="upper left")
        axes += [fm, fp]
    for a in axes:
        style_axes(a, grid="both")
    for a in axes[::2]:
        a.tick_params(labelbottom=False)
    fig.supxlabel("frequency (Hz)", fontsize=9)
    fig.suptitle(title, fontsize=11)
    return fig
