"""The routes of a run in 3-D: training vehicles on the left, the target on the right."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from pmol.reports._style import COLORS, REF, source_color
from pmol.signals import rms_error


def _route_axes(ax, title: str) -> None:
    ax.set_xlabel("x (m)", fontsize=9)
    ax.set_ylabel("y (m)", fontsize=9)
    ax.set_zlabel("z (m)", fontsize=9)
    ax.set_title(title, fontsize=10)
    ax.tick_params(labelsize=7)
    ax.view_init(elev=25, azim=-60)


def _equal_3d(ax, pts: np.ndarray) -> None:
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, span = 0.5 * (lo + hi), max(float((hi - lo).max()), 1e-3) * 0.55
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(mid[2] - span, mid[2] + span)


def mark_start_end(ax, ref: np.ndarray, label: bool = True) -> None:
    """Start as a large open ring, end as a small filled square: both show on closed routes."""
    closed = bool(np.allclose(ref[0], ref[-1], atol=1e-9))
    ax.scatter(
        *ref[0],
        s=110,
        facecolors="none",
        edgecolors="#c0392b",
        linewidths=1.8,
        depthshade=False,
        label=("start (= end: closed route)" if closed else "start") if label else None,
        zorder=5,
    )
    ax.scatter(
        *ref[-1],
        s=22,
        marker="s",
        color="#1f3fbf",
        depthshade=False,
        label="end" if label else None,
        zorder=6,
    )


def run_story(result) -> dict:
    """What the target flew, in order: ``[(label, pos, colour, style)]`` and RMS figures."""
    sc = result.scenario
    n = result.target_nolearn
    tr = result.trials
    steps = [("without learning", n.pos, COLORS["nolearn"], "--", rms_error(n.error))]
    law = f"{sc.learning.law} law"
    if tr is None:
        t = result.target
        steps.append((f"with learning ({law})", t.pos, COLORS["target"], "-", rms_error(t.error)))
    else:
        ref = result.target.route
        first = "transfer" if sc.iterations.start == "transfer" else "trial 0 (zero shift)"
        steps.append(
            (f"{first} ({law})", ref - tr.errors[0], COLORS["transfer"], "-", float(tr.rms[0]))
        )
        last = len(tr.rms) - 1
        if last > 0:
            steps.append(
                (
                    f"after {last} ILC trial{'s' if last > 1 else ''} ({sc.iterations.law})",
                    ref - tr.errors[last],
                    COLORS["target"],
                    "-",
                    float(tr.rms[last]),
                )
            )
    return {"steps": steps}


def _mm(v: float) -> str:
    return f"{1000 * v:.3g} mm" if v >= 1e-4 else f"{v:.1g} m"


def routes_figure(result) -> Figure:
    """Routes in 3-D: each source and the target, reference versus flight.

    With ILC trials the target panel shows the transfer flight and the last
    trial; start and end markers stay visible when the route is closed.
    """
    fig = Figure(figsize=(11, 5.4), layout="constrained")
    axs = [fig.add_subplot(1, 2, 1, projection="3d"), fig.add_subplot(1, 2, 2, projection="3d")]
    pts = []
    for k, fl in enumerate(result.sources):
        axs[0].plot(*fl.route.T, **REF, label="reference" if k == 0 else None)
        axs[0].plot(*fl.pos.T, color=source_color(k), lw=1.2, label=f"{fl.label} ({fl.vehicle})")
        mark_start_end(axs[0], fl.route, label=k == 0)
        pts.append(np.vstack([fl.route, fl.pos]))
    _equal_3d(axs[0], np.vstack(pts))
    _route_axes(axs[0], "Training vehicles: reference and flight")
    axs[0].legend(loc="upper left", fontsize=8, frameon=False)

    t = result.target
    story = run_story(result)["steps"]
    axs[1].plot(*t.route.T, **REF, label="reference")
    for label, pos, color, ls, _ in story:
        axs[1].plot(*pos.T, color=color, lw=1.2 if ls == "-" else 1.0, ls=ls, label=label)
    mark_start_end(axs[1], t.route)
    _equal_3d(axs[1], np.vstack([t.route] + [s[1] for s in story]))
    rms = " → ".join(_mm(s[4]) for s in story)
    _route_axes(axs[1], f"Target {t.vehicle}: RMS error {rms}")
    axs[1].legend(loc="upper left", fontsize=8, frameon=False)
    srcs = ", ".join(sorted({fl.vehicle for fl in result.sources}))
    fig.suptitle(f"{result.scenario.name}: vehicle {t.vehicle} learns from {srcs}", fontsize=11)
    return fig
