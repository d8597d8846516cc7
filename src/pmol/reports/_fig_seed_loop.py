"""The seed's Fig. 1, drawn: the learning in the target UAV's loop, in pmol's signal names.

The seed's source holds its Fig. 1 as an empty ``\\includegraphics``, so the
diagram is drawn here (matplotlib patches and arrows) from the seed's Sec. II and
Algorithm 1 as pmol implements them: the training UAV ``k`` flies its reference
``Lambda_k r_d`` (one sample ahead) with its own shift ``s_k`` and tracking
error ``h_k``; the learning filters ``L_k`` (on ``h_k``) and ``alpha_k`` (on
``s_k``) are summed and mapped by ``M_k^-1`` (the vehicles' dynamics) and
``Lambda_k^-1`` (the scenarios); the sum over the sources is the target's shift
``s``, added to its setpoint ``r_d``; its error ``h`` goes back to the data set.
"""

from __future__ import annotations

from matplotlib.figure import Figure
from matplotlib.patches import Circle, FancyArrowPatch, FancyBboxPatch

from pmol.reports._style import COLORS, source_color

_TRAIN = source_color(0)
_TGT = COLORS["target"]
_LEARN = COLORS["transfer"]


def _box(ax, x, y, w, h, text, color, fontsize=9, fill="white"):
    ax.add_patch(
        FancyBboxPatch(
            (x - w / 2, y - h / 2),
            w,
            h,
            boxstyle="round,pad=0.02,rounding_size=0.12",
            fc=fill,
            ec=color,
            lw=1.4,
            zorder=2,
        )
    )
    ax.text(x, y, text, ha="center", va="center", fontsize=fontsize, zorder=3)
    return (x - w / 2, x + w / 2, y - h / 2, y + h / 2)


def _sum(ax, x, y, color, r=0.18):
    ax.add_patch(Circle((x, y), r, fc="white", ec=color, lw=1.3, zorder=2))
    ax.text(x, y, "+", ha="center", va="center", fontsize=9, zorder=3)


def _arrow(ax, pts, color="0.2", label=None, at=0.5, dy=0.16, dx=0.0, lw=1.2, ls="-"):
    """A polyline ``pts`` ending in an arrow head, with an optional label near segment 0."""
    for (x0, y0), (x1, y1) in zip(pts[:-2], pts[1:-1], strict=False):
        ax.plot([x0, x1], [y0, y1], color=color, lw=lw, ls=ls, zorder=1)
    ax.add_patch(
        FancyArrowPatch(
            pts[-2],
            pts[-1],
            arrowstyle="-|>",
            mutation_scale=11,
            color=color,
            lw=lw,
            ls=ls,
            zorder=1,
            shrinkA=0,
            shrinkB=0,
        )
    )
    if label:
        (x0, y0), (x1, y1) = pts[0], pts[1]
        ax.text(
            x0 + at * (x1 - x0) + dx,
            y0 + at * (y1 - y0) + dy,
            label,
            ha="center",
            va="bottom",
            fontsize=9,
            color=color,
        )


def learning_loop_figure() -> Figure:
    """The learning in the target UAV's loop (the seed's Fig. 1), drawn with pmol's names."""
    fig = Figure(figsize=(10.5, 5.6), layout="constrained")
    ax = fig.add_subplot()
    ax.set_xlim(0, 13)
    ax.set_ylim(0, 7)
    ax.set_axis_off()

    # training UAV k (top row), one sample ahead of the target
    yt = 6.0
    ax.text(0.15, yt + 0.55, "training UAV k (flies one sample ahead)", fontsize=9, color=_TRAIN)
    _arrow(ax, [(0.3, yt), (1.62, yt)], _TRAIN, r"$\Lambda_k r_d$", at=0.45)
    _sum(ax, 1.8, yt, _TRAIN)
    _box(ax, 4.0, yt, 2.9, 0.8, "its position loop $P_k$\n(controller + vehicle)", _TRAIN)
    _arrow(ax, [(1.98, yt), (2.55, yt)], _TRAIN)
    _arrow(ax, [(5.45, yt), (7.2, yt)], _TRAIN, "$r_k$", at=0.3)
    _box(ax, 8.2, yt, 2.0, 0.8, r"$h_k = \Lambda_k r_d - r_k$", _TRAIN)
    _arrow(ax, [(1.8, yt - 1.0), (1.8, yt - 0.18)], _TRAIN)
    ax.text(1.55, yt - 1.05, "$s_k$ (its own shift)", fontsize=9, color=_TRAIN, ha="right")

    # the learning filters (middle row)
    ym = 3.6
    ax.add_patch(
        FancyBboxPatch(
            (2.4, ym - 1.05),
            9.9,
            2.1,
            boxstyle="round,pad=0.02,rounding_size=0.2",
            fc="#fff6e8",
            ec=_LEARN,
            lw=1.0,
            ls="--",
            zorder=0,
        )
    )
    ax.text(12.2, ym + 0.8, "learning filters of source k", fontsize=8, color=_LEARN, ha="right")
    _box(ax, 3.6, ym + 0.45, 1.2, 0.6, r"$\alpha_k$", _LEARN, fontsize=11)
    _box(ax, 3.6, ym - 0.45, 1.2, 0.6, r"$L_k$", _LEARN, fontsize=11)
    _arrow(ax, [(1.8, yt - 1.0), (1.8, ym + 0.45), (3.0, ym + 0.45)], _TRAIN)
    _arrow(
        ax, [(8.2, yt - 0.4), (8.2, 5.0), (2.7, 5.0), (2.7, ym - 0.45), (3.0, ym - 0.45)], _TRAIN
    )
    ax.text(8.35, 5.1, "$h_k$", fontsize=9, color=_TRAIN)
    _sum(ax, 5.0, ym, _LEARN)
    _arrow(ax, [(4.2, ym + 0.45), (5.0, ym + 0.45), (5.0, ym + 0.18)], _LEARN)
    _arrow(ax, [(4.2, ym - 0.45), (5.0, ym - 0.45), (5.0, ym - 0.18)], _LEARN)
    _box(ax, 6.6, ym, 1.6, 0.7, "$M_k^{-1}$\n(dynamics)", _LEARN)
    _arrow(ax, [(5.18, ym), (5.8, ym)], _LEARN)
    _box(ax, 8.6, ym, 1.6, 0.7, r"$\Lambda_k^{-1}$" + "\n(scenario)", _LEARN)
    _arrow(ax, [(7.4, ym), (7.8, ym)], _LEARN)
    _box(ax, 10.7, ym, 1.5, 0.7, "sum over\nthe sources $k$", _LEARN)
    _arrow(ax, [(9.4, ym), (9.95, ym)], _LEARN)

    # the target UAV (bottom row)
    yb = 1.0
    ax.text(0.15, yb + 0.55, "target UAV", fontsize=9, color=_TGT)
    _arrow(ax, [(0.3, yb), (1.62, yb)], _TGT, "$r_d$", at=0.45)
    _sum(ax, 1.8, yb, _TGT)
    _arrow(ax, [(10.7, ym - 0.35), (10.7, 2.1), (1.8, 2.1), (1.8, yb + 0.18)], _LEARN)
    ax.text(6.0, 2.2, "$s$ (the shift of the target's setpoint)", fontsize=9, color=_LEARN)
    _box(ax, 4.0, yb, 2.9, 0.8, "its position loop $P$\n(controller + vehicle)", _TGT)
    _arrow(ax, [(1.98, yb), (2.55, yb)], _TGT)
    ax.text(2.25, yb - 0.42, "$r_d + s$", fontsize=8, color=_TGT, ha="center")
    _arrow(ax, [(5.45, yb), (7.2, yb)], _TGT, "$r$", at=0.3)
    _box(ax, 8.2, yb, 2.0, 0.8, "$h = r_d - r$", _TGT)
    _arrow(ax, [(9.2, yb), (12.6, yb)], _TGT, "to the data set", at=0.5)
    fig.suptitle(
        "The learning in the target UAV's loop (seed Fig. 1, drawn with pmol's signals)",
        fontsize=11,
    )
    return fig
