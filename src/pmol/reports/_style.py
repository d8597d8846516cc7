"""Shared look of pmol's figures: colours by role, axis styling, units in labels.

Every figure is built with matplotlib's object API (:class:`matplotlib.figure.Figure`,
no pyplot global state), so it is safe in scripts, tests and servers.
"""

from __future__ import annotations

#: Colours by role.
COLORS = {
    "target": "#1f5fbf",
    "nolearn": "#d1495b",
    "transfer": "#e08a00",
    "limit": "#444444",
    "seed": "#111111",
}
#: Colours of the training vehicles (sources), in order.
SOURCE_COLORS = ["#2e933c", "#8c5fbf", "#00a0a0", "#7a7a00", "#b05070", "#5f7f9f"]
#: Style of a reference route.
REF = dict(color="0.72", lw=3.5, solid_capstyle="round")


def style_axes(ax, grid: str = "major") -> None:
    """Light grid, no top/right spines, small tick labels."""
    ax.grid(True, which=grid, color="0.9", lw=0.6)
    for s in ("top", "right"):
        if s in ax.spines:
            ax.spines[s].set_visible(False)
    ax.tick_params(labelsize=8)


def source_color(k: int) -> str:
    """Colour of source ``k``."""
    return SOURCE_COLORS[k % len(SOURCE_COLORS)]


def trial_colors(n: int) -> list:
    """``n`` colours from light to dark blue (the trials of the target, in order)."""
    from matplotlib import colormaps

    cmap = colormaps["Blues"]
    return [cmap(0.45 + 0.55 * (j / max(n - 1, 1))) for j in range(n)]
