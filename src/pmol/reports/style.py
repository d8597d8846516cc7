"""Shared look of pmol's figures: colours by role, axis styling, units in labels.

Every figure is built with matplotlib's object API (:class:`matplotlib.figure.Figure`,
no pyplot global state), so it is safe in scripts, tests and servers.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "COLORS",
    "SOURCE_COLORS",
    "REF",
    "style_axes",
    "source_color",
    "trial_colors",
    "is_chattering",
    "shift_roughness",
    "alternating_part",
]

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


def alternating_part(x: np.ndarray) -> np.ndarray:
    """The sample-to-sample alternating part of ``x`` (``(N,)`` or ``(N, k)``), ``N - 2`` rows.

    ``x[t] - (x[t-1] + 2 x[t] + x[t+1]) / 4``: the 3-tap smoother removes the
    Nyquist component exactly and leaves lines untouched, so ``A (-1)^t`` gives
    back ``A (-1)^t`` and a smooth signal nearly 0.
    """
    x = np.asarray(x, dtype=float)
    return 0.5 * x[1:-1] - 0.25 * (x[:-2] + x[2:])


def shift_roughness(shift: np.ndarray, route_span: float) -> tuple[str | None, float, float]:
    """How flyable a shift ``(N, k)`` is on a route of size ``route_span`` (m).

    Returns ``(level, peak, alternating)`` with ``peak = max |s|`` and
    ``alternating`` the RMS of :func:`alternating_part` (m). ``level`` is
    ``"unflyable"`` when the peak exceeds 20 route spans or the alternating RMS
    10 % of the span, ``"rough"`` when the alternating RMS exceeds 1 % of the span
    (and 1 mm), else ``None``. A single jump (at ``t_0``) moves the RMS little.
    """
    s = np.asarray(shift, dtype=float)
    span = max(route_span, 1e-3)
    peak = float(np.abs(s).max()) if s.size else 0.0
    if s.shape[0] < 3:
        return None, peak, 0.0
    alt = float(np.sqrt(np.mean(alternating_part(s) ** 2, axis=0)).max())
    if peak > 20 * span or alt > 0.1 * span:
        return "unflyable", peak, alt
    if alt > max(0.01 * span, 1e-3):
        return "rough", peak, alt
    return None, peak, alt


def is_chattering(shift: np.ndarray, route_span: float) -> bool:
    """Whether :func:`shift_roughness` finds the shift unflyable or rough."""
    return shift_roughness(shift, route_span)[0] is not None
