"""Figures over time: tracking errors, shifts, limits, ILC trials, a learned shift."""

from __future__ import annotations

import textwrap

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from pmol.reports._style import COLORS, source_color, style_axes, trial_colors
from pmol.signals import rms_error
from pmol.validate import AXES

_FLOOR = 1e-15  # m: the log panel shows errors down to this (rounding noise of the laws)


def _trial_flights(result) -> list[tuple[str, np.ndarray, np.ndarray, object]]:
    """``(label, error, shift, colour)`` of each flight of the target with learning."""
    tr = result.trials
    t = result.target
    if tr is None:
        return [("target, with learning", t.error, t.shift, COLORS["target"])]
    n = len(tr.rms)
    cols = [COLORS["transfer"]] + trial_colors(max(n - 1, 1))
    first = "transfer" if result.scenario.iterations.start == "transfer" else "trial 0"
    out = []
    for j in range(n):
        label = first if j == 0 else f"ILC trial {j}"
        if n > 6 and 0 < j < n - 1:
            label = None  # many trials: name the first and the last only
        out.append((label, tr.errors[j], tr.shifts[j], cols[j]))
    return out


def _m(v: float) -> str:
    return f"{v:,.0f} m" if v >= 10 else f"{v:.3g} m"


def annotate_shift(ax, assessment) -> bool:
    """State the flyability guard's verdict on a shift in its panel, in plain words.

    ``assessment`` is a :class:`pmol.transfer.ShiftAssessment` (the guard's
    own measures: size against the route, content above a quarter of the sample
    rate, predicted error). A shift the guard refuses gets a note naming what
    failed, and a log-like scale when it dwarfs the route. Returns whether it failed.
    """
    if assessment is None or assessment.ok:
        return False
    if assessment.max_abs_shift_m > 20 * max(assessment.bound_m, 1e-3):
        ax.set_yscale("symlog", linthresh=max(assessment.bound_m, 0.1))
    problems = "\n".join(textwrap.wrap("; ".join(assessment.problems), 70)[:4])
    ax.text(
        0.02,
        0.97,
        f"not flyable (the flyability guard refuses it):\n{problems}",
        transform=ax.transAxes,
        va="top",
        ha="left",
        fontsize=6.5,
        color="#b3261e",
        bbox=dict(boxstyle="round,pad=0.3", fc="white", ec="#b3261e", lw=0.6, alpha=0.9),
    )
    return True


def _scale_kw(ax) -> dict:
    if ax.get_yscale() == "symlog":
        return {"linthresh": ax.yaxis.get_transform().linthresh}
    return {}


def _assess(result, shift: np.ndarray):
    from pmol.transfer import assess_shift

    sc = result.scenario
    t = result.target
    return assess_shift(
        t.route, shift, sc.vehicles[sc.target], max_shift=sc.limits.max_shift, start=t.route[0]
    )


def timeseries_figure(result) -> Figure:
    """Errors and shifts per axis, the 3-D error on a log scale, and the limits.

    Rows 1-3: tracking error ``r_ref - r`` per axis (left) and the setpoint
    shift (right) of the sources, the target without learning and every
    flight of the target with learning (transfer and each ILC trial). Row 4:
    the 3-D error norm on a log scale. Row 5, when speed or acceleration limits
    are set: the commanded setpoint's speed and acceleration (largest axis)
    against the limits.
    """
    sc = result.scenario
    lim = sc.limits
    limits_row = lim.max_speed is not None or lim.max_accel is not None
    nrows = 5 if limits_row else 4
    fig = Figure(figsize=(11, 2.1 * nrows + 0.6), layout="constrained")
    gs = fig.add_gridspec(nrows, 2, height_ratios=[1, 1, 1, 1.1] + ([1] if limits_row else []))
    tt = result.target.t
    axs_e = [fig.add_subplot(gs[0, 0])]
    axs_e += [fig.add_subplot(gs[i, 0], sharex=axs_e[0]) for i in (1, 2)]
    axs_s = [fig.add_subplot(gs[i, 1], sharex=axs_e[0]) for i in range(3)]
    ax_log = fig.add_subplot(gs[3, :], sharex=axs_e[0])
    flights = _trial_flights(result)
    for i, ax_name in enumerate(AXES):
        ax = axs_e[i]
        for k, fl in enumerate(result.sources):
            ax.plot(
                tt,
                fl.error[:, i],
                color=source_color(k),
                lw=0.8,
                alpha=0.75,
                label=f"{fl.label} ({fl.vehicle})",
            )
        ax.plot(
            tt,
            result.target_nolearn.error[:, i],
            color=COLORS["nolearn"],
            lw=1.0,
            ls="--",
            label="target, without learning",
        )
        for label, err, _, col in flights:
            ax.plot(tt, err[:, i], color=col, lw=1.2, label=label)
        ax.set_ylabel(f"error {ax_name} (m)", fontsize=9)
        style_axes(ax)
        ax2 = axs_s[i]
        for k, fl in enumerate(result.sources):
            if np.any(fl.shift):
                ax2.plot(tt, fl.shift[:, i], color=source_color(k), lw=0.8, label=fl.label)
        for label, _, shift, col in flights:
            ax2.plot(tt, shift[:, i], color=col, lw=1.1, label=label)
        peak = float(np.abs(result.target.shift).max())
        if lim.max_shift is not None and peak > 0.3 * lim.max_shift:
            for sgn in (1, -1):
                ax2.axhline(
                    sgn * lim.max_shift,
                    color=COLORS["limit"],
                    ls=":",
                    lw=1.0,
                    label="shift bound" if sgn > 0 else None,
                )
        ax2.set_ylabel(f"shift {ax_name} (m)", fontsize=9)
        style_axes(ax2)
    verdict = (getattr(result, "guard", None) or {}).get("target") or _assess(
        result, result.target.shift
    )
    if annotate_shift(axs_s[0], verdict):
        for ax2 in axs_s[1:]:  # the same scale on every axis
            ax2.set_yscale(axs_s[0].get_yscale(), **_scale_kw(axs_s[0]))
    for k, fl in enumerate(result.sources):
        ax_log.semilogy(
            tt,
            np.maximum(np.linalg.norm(fl.error, axis=1), _FLOOR),
            color=source_color(k),
            lw=0.8,
            alpha=0.75,
            label=f"{fl.label} ({fl.vehicle})",
        )
    ax_log.semilogy(
        tt,
        np.maximum(np.linalg.norm(result.target_nolearn.error, axis=1), _FLOOR),
        color=COLORS["nolearn"],
        lw=1.0,
        ls="--",
        label="target, without learning",
    )
    for label, err, _, col in flights:
        ax_log.semilogy(
            tt, np.maximum(np.linalg.norm(err, axis=1), _FLOOR), color=col, lw=1.2, label=label
        )
    noise = sc.truth.noise_std
    if noise > 0:
        ax_log.axhline(np.sqrt(3) * noise, color="0.5", ls=":", lw=1.0, label="noise (3-D RMS)")
    ax_log.set_ylabel("|error| 3-D (m, log)", fontsize=9)
    ax_log.set_ylim(bottom=_FLOOR)
    style_axes(ax_log)
    ax_log.legend(fontsize=7, frameon=False, loc="lower right", ncol=2)
    axs_e[0].legend(fontsize=7, frameon=False, loc="upper right")
    axs_s[0].legend(fontsize=7, frameon=False, loc="lower right")
    axs_e[0].set_title("Tracking error r_ref - r", fontsize=10)
    axs_s[0].set_title("Setpoint shift s (the vehicle is commanded r_ref + s)", fontsize=10)
    ax_log.set_title("3-D tracking error, log scale (residuals below 1 mm visible)", fontsize=10)
    for ax in axs_e[:2] + axs_s[:2] + axs_e[2:] + axs_s[2:]:
        ax.tick_params(labelbottom=False)
    bottom = ax_log
    bottom = _limits_row(result, ax_log, axs_e, fig, gs, lim, limits_row, sc, tt, bottom)
    if bottom is not None:
        bottom.set_xlabel("time (s)", fontsize=9)
    return fig


def _limits_row(result, ax_log, axs_e, fig, gs, lim, limits_row, sc, tt, bottom):
    """The row of the commanded setpoint's speed and acceleration against their limits."""
    if limits_row:
        t_ = result.target
        from pmol.limits import setpoint_quantities

        q1 = setpoint_quantities(t_.route, t_.shift, sc.dt, start=t_.route[0])
        q0 = setpoint_quantities(t_.route, np.zeros_like(t_.shift), sc.dt, start=t_.route[0])
        v, a = np.abs(q1["max_speed"]), np.abs(q1["max_accel"])
        v0, a0 = np.abs(q0["max_speed"]), np.abs(q0["max_accel"])
        ax_v = fig.add_subplot(gs[4, 0], sharex=axs_e[0])
        ax_a = fig.add_subplot(gs[4, 1], sharex=axs_e[0])
        for ax, q, q0, bound, name, unit in (
            (ax_v, v, v0, lim.max_speed, "speed", "m/s"),
            (ax_a, a, a0, lim.max_accel, "acceleration", "m/s²"),
        ):
            ax.plot(tt, q0.max(axis=1), color="0.6", lw=0.9, label="route alone")
            ax.plot(tt, q.max(axis=1), color=COLORS["target"], lw=1.1, label="route + shift")
            if bound is not None:
                ax.axhline(bound, color=COLORS["limit"], ls=":", lw=1.2, label=f"limit {bound:g}")
            ax.set_ylabel(f"{name} ({unit})", fontsize=9)
            ax.set_title(f"Commanded {name}, largest axis", fontsize=10)
            style_axes(ax)
            ax.legend(fontsize=7, frameon=False, loc="upper right")
            ax.set_xlabel("time (s)", fontsize=9)
        ax_log.tick_params(labelbottom=False)
        bottom = None
    return bottom


def trials_figure(result) -> Figure:
    """RMS error of every flight of the target: no learning, transfer, each ILC trial."""
    tr = result.trials
    fig = Figure(figsize=(6.5, 3.8), layout="constrained")
    ax = fig.add_subplot()
    j = np.arange(len(tr.rms))
    ax.semilogy(j, tr.rms_from_t1, "o-", color=COLORS["target"], label="RMS error from t_1")
    ax.semilogy(j, tr.rms, ".--", color="0.5", label="RMS error, all samples")
    ax.axhline(
        rms_error(result.target_nolearn.error),
        color=COLORS["nolearn"],
        ls="--",
        lw=1.0,
        label="without learning",
    )
    if tr.noise_std > 0:
        ax.axhline(np.sqrt(3) * tr.noise_std, color="0.5", ls=":", label="noise (3-D RMS)")
    first = "transfer" if result.scenario.iterations.start == "transfer" else "zero shift"
    if len(j) <= 8:
        ax.set_xticks(j, [first] + [f"trial {k}" for k in j[1:]])
    else:
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("flight of the target (0: " + first + ")", fontsize=9)
    ax.set_ylabel("RMS tracking error (m)", fontsize=9)
    ax.set_title(
        f"Target {result.target.vehicle}: error over repeated flights "
        f"({result.scenario.iterations.law} ILC)",
        fontsize=10,
    )
    style_axes(ax, grid="both")
    ax.legend(fontsize=8, frameon=False)
    return fig


def learn_figure(
    t: np.ndarray,
    route: np.ndarray,
    shift: np.ndarray,
    error_with: np.ndarray,
    error_without: np.ndarray,
    assessment=None,
) -> Figure:
    """A learned shift (``pmol learn``): route, predicted errors (log) and the shift per axis.

    ``assessment`` (the guard's :class:`~pmol.transfer.ShiftAssessment`) adds its
    verdict when the shift failed it.
    """
    fig = Figure(figsize=(10, 7), layout="constrained")
    gs = fig.add_gridspec(3, 2)
    ax_r = fig.add_subplot(gs[0, 0])
    ax_e = fig.add_subplot(gs[0, 1], sharex=ax_r)
    for i, a in enumerate(AXES):
        ax_r.plot(t, route[:, i], lw=1.0, label=f"route {a}")
    ax_r.set_ylabel("position (m)", fontsize=9)
    ax_r.set_title("Route", fontsize=10)
    ax_r.legend(fontsize=7, frameon=False)
    ax_e.semilogy(
        t,
        np.maximum(np.linalg.norm(error_without, axis=1), _FLOOR),
        color=COLORS["nolearn"],
        ls="--",
        label="without the shift",
    )
    ax_e.semilogy(
        t,
        np.maximum(np.linalg.norm(error_with, axis=1), _FLOOR),
        color=COLORS["target"],
        label="with the shift",
    )
    ax_e.set_ylabel("|error| 3-D (m, log)", fontsize=9)
    ax_e.set_title("Predicted error on the target's model", fontsize=10)
    ax_e.legend(fontsize=7, frameon=False)
    for ax in (ax_r, ax_e):
        style_axes(ax)
    for i, a in enumerate(AXES):
        ax = fig.add_subplot(gs[1 + i // 2, i % 2], sharex=ax_r)
        ax.plot(t, shift[:, i], color=COLORS["target"], lw=1.0)
        ax.set_ylabel(f"shift {a} (m)", fontsize=9)
        style_axes(ax)
        if i == 0:
            annotate_shift(ax, assessment)
        ax.set_xlabel("time (s)", fontsize=9)
    return fig
