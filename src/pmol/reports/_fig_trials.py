"""The constraint activity of constrained ILC trials (:mod:`pmol.ilc`).

One figure per run with ``[iterations]`` and bounds: for every trial, how many samples
of each bound the update's QP left active (top), and how close the *flown* trial came
to each bound, as the largest violation relative to the bound, or to 1 unit for a bound
below 1 (bottom, ``<= 0``: met).
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from pmol.reports._style import COLORS, style_axes
from pmol.validate import AXES

_LABEL = {
    "max_shift": "shift",
    "max_speed": "speed",
    "max_accel": "accel.",
    "y_min": "geofence/overshoot min",
    "y_max": "geofence/overshoot max",
}


def _key(r) -> str:
    axis = AXES[r.channel] if r.channel < len(AXES) else str(r.channel)
    return f"{_LABEL.get(r.bound, r.bound)} {axis}"


def trial_constraints_figure(trials) -> Figure:
    """Active samples and flown violation of every bound, per trial (``TrialsResult``)."""
    rows = trials.constraints.rows
    keys = sorted({_key(r) for r in rows})
    n = trials.trials
    act = np.zeros((len(keys), n))
    rel = np.full((len(keys), n), np.nan)
    for r in rows:
        i = keys.index(_key(r))
        act[i, r.trial] = r.active
        rel[i, r.trial] = r.relative
    fig = Figure(figsize=(7.0, 5.2), layout="constrained")
    top, bot = fig.subplots(2, 1, sharex=True)
    j = np.arange(n)
    width = 0.8 / max(len(keys), 1)
    for i, k in enumerate(keys):
        if act[i].any():
            top.bar(j + (i - len(keys) / 2 + 0.5) * width, act[i], width, label=k)
    top.set_ylabel("active samples", fontsize=9)
    top.set_title("Constraint activity of each trial's update (QP)", fontsize=10)
    if act.any():
        top.legend(fontsize=7, frameon=False, ncol=3)
    style_axes(top)
    worst = np.nanmax(rel, axis=0) if keys else np.full(n, np.nan)
    bot.plot(j, worst, "o-", color=COLORS["target"], label="worst bound")
    bot.axhline(0.0, color=COLORS["limit"], lw=1.0, ls="--", label="the bound")
    bot.set_yscale("symlog", linthresh=1e-3)
    bot.set_ylabel("flown violation / max(bound, 1)", fontsize=9)
    bot.set_xlabel("trial (0: the first flight, before any QP)", fontsize=9)
    bot.xaxis.set_major_locator(MaxNLocator(integer=True))
    bot.legend(fontsize=8, frameon=False)
    style_axes(bot)
    return fig


def trial_constraint_rows(summary: list[dict]) -> list[list]:
    """Table rows for the report from ``metrics()["trials"]["constraints"]``."""
    out = []
    for s in summary:
        active = ", ".join(f"{k}: {v}" for k, v in s["active"].items()) or "none"
        out.append(
            [
                s["trial"],
                active,
                s["max_violation"],
                s["worst_bound"] or "",
                "yes" if s["met"] else "no",
                f"{s['qp_status']} ({s['qp_iterations']} it.)",
            ]
        )
    return out
