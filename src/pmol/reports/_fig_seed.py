"""Overlay of the seed's own figure data on pmol's curves (``pmol reproduce``).

The seed's paths are drawn as black dots (the points its figure files hold)
joined by a thin line; pmol's flights as coloured lines. Each panel is a 2-D
projection, which shows the distances far better than a 3-D view.
"""

from __future__ import annotations

from collections.abc import Sequence

from matplotlib.figure import Figure

from pmol.reports._style import COLORS, style_axes

_PROJ = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


def overlay_figure(
    panels: Sequence[dict],
    title: str,
    projections: Sequence[str] = ("xy", "xz"),
) -> Figure:
    """One column per panel, one row per projection.

    Each panel is ``{"title": str, "seed": (M, 3) array, "seed_label": str,
    "reference": (K, 3) array or None, "curves": [(label, (N, 3) array, colour,
    linestyle)], "note": str}``; the note (e.g. the distances) is printed under
    the panel's title.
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
            s = pan["seed"]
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
