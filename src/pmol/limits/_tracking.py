r"""Constrained tracking: the limits QP with output bounds and a norm-optimal ILC objective.

One trial-to-trial update of constrained norm-optimal ILC (with an adjustment penalty)
is

.. math::

    \min_s \; \sum_t |W_e (y_{target} - y_0 - G s)_t|^2
          + \rho\, |s - s_{prev}|^2 + \lambda\, |s|^2

subject to, per axis and sample, ``|s| <= max_shift``, speed and acceleration limits on
the commanded setpoint ``c = ref + s`` (from rest at ``start``), and bounds on the
predicted outputs ``y_min <= y0 + G s <= y_max`` (a geofence box, an overshoot bound;
``+-inf`` leaves a side open). ``G`` is any :class:`~pmol.lti.DiscreteSS`
from rest (e.g. the nominal closed loop, or its one-sample-advanced form), ``y0`` the
output without a shift.

It is the banded QP of :mod:`pmol.limits` centred on ``s_prev`` (the variables
are the adjustment ``d = s - s_prev`` and ``G``'s states), solved by the same solvers,
checked and repaired the same way: the returned shift meets every setpoint limit and
every output bound on the prediction ``y0 + G s`` (computed by running ``G``) with zero
tolerance. A decoupled ``G`` with a diagonal ``W_e`` is solved axis by axis.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, LearningError
from pmol.limits._diagnose import check_limits
from pmol.limits._problem import ACTIVE_RTOL, BandedQP, Limits, quantities
from pmol.limits._receding import Stats, axis_groups, worst_status
from pmol.limits._result import SolverInfo, activity_columns
from pmol.limits._solve import (
    ACCEPTED,
    DEFAULT_SOLVER,
    INFEASIBLE,
    Check,
    check_solver,
    make_solver,
    solve_checked,
)
from pmol.lti import DiscreteSS, check_dt
from pmol.results import frame, safe_figure
from pmol.validate import options_of, sample_period


@dataclass(frozen=True)
class BoundActivity:
    """How one bound on one channel was used: samples within ``ACTIVE_RTOL`` of it, peak."""

    bound: str  # "max_shift", "max_speed", "max_accel", "y_min" or "y_max"
    channel: int
    active_samples: int
    peak: float


@dataclass(frozen=True)
class TrackingSolution:
    """The update of one constrained trial.

    Attributes
    ----------
    shift : ndarray, shape (N, nu)
        The new shift ``s`` (m).
    outputs : ndarray, shape (N, ny)
        Its predicted outputs ``y0 + G s`` (m).
    objective
        The objective of the module doc at ``shift`` (m^2).
    activity
        One :class:`BoundActivity` per given bound and channel.
    solver
        Solver statistics.
    """

    shift: NDArray[np.float64]
    outputs: NDArray[np.float64]
    objective: float
    activity: tuple[BoundActivity, ...]
    solver: SolverInfo
    notes: tuple[str, ...] = field(default=())
    dt: float | None = None

    @property
    def active_samples(self) -> int:
        """Bound-channel-samples active, summed."""
        return sum(a.active_samples for a in self.activity)

    @property
    def warnings(self) -> tuple[str, ...]:
        """The solver's notes."""
        return tuple(self.notes)

    @property
    def ok(self) -> bool:
        """True when the solver's status is a solve (the bounds are checked and repaired)."""
        return self.solver.status not in INFEASIBLE

    @property
    def message(self) -> str:
        """One line: the solver, its status, the active samples and the objective."""
        return (
            f"tracking QP: {self.solver.solver} {self.solver.status}, {self.active_samples} "
            f"active bound samples, objective {self.objective:.4g} m^2"
        )

    def to_frame(self):
        """The activity as a pandas DataFrame (one row per bound and channel)."""
        return frame(activity_columns(self.activity), what="TrackingSolution.to_frame")

    def plot(self, ax: Any = None) -> Any:
        """Shift and predicted outputs against time; returns the matplotlib ``Figure``
        (one that cannot be drawn shows why: :func:`pmol.results.safe_figure`)."""
        return safe_figure(lambda: self._figure(ax), "the figure of the tracking QP")

    def _figure(self, ax: Any) -> Any:
        from matplotlib.figure import Figure

        if ax is None:
            ax = Figure(figsize=(6.0, 3.6), layout="constrained").subplots()
        t = np.arange(self.shift.shape[0]) * (self.dt or 1.0)
        for j in range(self.outputs.shape[1]):
            ax.plot(t, self.outputs[:, j], label=f"y[{j}] predicted")
        for j in range(self.shift.shape[1]):
            ax.plot(t, self.shift[:, j], "--", label=f"s[{j}]")
        ax.set_xlabel("t (s)" if self.dt else "sample")
        ax.legend()
        return ax.figure


def tracking_objective(
    G: DiscreteSS,
    shift: ArrayLike,
    target: ArrayLike,
    *,
    y0: ArrayLike | None = None,
    s_prev: ArrayLike | None = None,
    weight: ArrayLike | None = None,
    rho: float = 0.0,
    lam: float = 0.0,
    sample_weight: ArrayLike | None = None,
) -> float:
    """The objective of :func:`solve_tracking_qp` at ``shift``, by running ``G`` (m^2)."""
    s = np.asarray(shift, dtype=float)
    tg = np.asarray(target, dtype=float)
    e = tg - (0.0 if y0 is None else np.asarray(y0, dtype=float)) - G.run(s)
    W = np.eye(tg.shape[1]) if weight is None else np.asarray(weight, dtype=float)
    We = e * W if W.ndim <= 1 else e @ W.T
    if sample_weight is not None:
        sw = np.asarray(sample_weight, dtype=float)
        We = We * np.sqrt(sw if sw.ndim == 2 else sw[:, None])
    sp = 0.0 if s_prev is None else np.asarray(s_prev, dtype=float)
    return float(np.sum(We**2) + rho * np.sum((s - sp) ** 2) + lam * np.sum(s**2))


def _as_2d(name: str, x: ArrayLike | None, shape: tuple[int, int], default: float) -> NDArray:
    if x is None:
        return np.full(shape, default)
    a = np.asarray(x, dtype=float)
    try:
        return np.broadcast_to(a, shape).astype(float)
    except ValueError:
        raise InputError(name, f"an array broadcastable to {shape}", a.shape) from None


def _output_weight(weight: ArrayLike | None, ny: int) -> NDArray:
    """``W_e`` checked: the identity, a ``(ny,)`` diagonal or a ``(ny, ny)`` matrix."""
    W = np.eye(ny) if weight is None else np.asarray(weight, dtype=float)
    if W.ndim == 0:
        W = np.full(ny, float(W))
    if W.shape not in ((ny,), (ny, ny)) or not np.all(np.isfinite(W)):
        raise InputError("weight", f"a finite ({ny},) or ({ny}, {ny}) array", W.shape)
    return W


def _sample_weight(sample_weight: ArrayLike | None, N: int, ny: int) -> NDArray:
    """The weights per sample (``(N,)``) or per sample and channel (``(N, ny)``), checked."""
    if sample_weight is None:
        return np.ones(N)
    mask = np.asarray(sample_weight, dtype=float)
    if mask.shape not in ((N,), (N, ny)) or not np.all(np.isfinite(mask)) or np.any(mask < 0):
        raise InputError("sample_weight", f"({N},) or ({N}, {ny}) finite weights >= 0",
                         mask.shape)  # fmt: skip
    return mask


@dataclass(frozen=True)
class TrackingOptions:
    """What :func:`solve_tracking_qp` takes besides the model, target and limits (its
    keywords; see there)."""

    y0: ArrayLike | None = None
    s_prev: ArrayLike | None = None
    weight: ArrayLike | None = None
    rho: float = 0.0
    lam: float = 0.0
    ref: ArrayLike | None = None
    start: ArrayLike | None = None
    y_min: ArrayLike | None = None
    y_max: ArrayLike | None = None
    sample_weight: ArrayLike | None = None
    solver: str = DEFAULT_SOLVER
    solver_options: Mapping[str, Any] | None = None


def _route_and_start(ref, start, needs_ref: bool, N: int, nu: int) -> tuple[NDArray, NDArray]:
    """The route ``(N, nu)`` (zeros when no limit needs it) and the setpoint before it."""
    if ref is None:
        if needs_ref:
            raise InputError("ref", "the route (N, nu) with max_speed or max_accel", None)
        ra = np.zeros((N, nu))
    else:
        ra = np.asarray(ref, dtype=float)
        if ra.shape != (N, nu) or not np.all(np.isfinite(ra)):
            raise InputError("ref", f"a finite array of shape ({N}, {nu})", ra.shape)
    st = ra[0].copy() if start is None else np.asarray(start, dtype=float).reshape(nu)
    return ra, st


def solve_tracking_qp(
    G: DiscreteSS,
    target: ArrayLike,
    dt: float,
    limits: Limits | None = None,
    options: TrackingOptions | None = None,
    **fields: Any,
) -> TrackingSolution:
    """One constrained norm-optimal update (module doc): the shift ``s`` and its prediction.

    Parameters
    ----------
    G
        The model from the shift to the outputs (``nu`` inputs, ``ny`` outputs, period
        ``dt``), from rest.
    target
        ``y_target`` ``(N, ny)`` (m).
    dt
        Sample period (s).
    limits, options, **fields
        The setpoint :class:`Limits` (``max_shift``, ``max_speed``, ``max_accel`` per axis,
        m, m/s, m/s^2; ``None`` leaves one out) and the :class:`TrackingOptions` (the
        other parameters here), or their fields as keywords.

    Other Parameters
    ----------------
    y0 : optional
        Output without a shift ``(N, ny)`` (m, default 0).
    s_prev : optional
        The last trial's shift ``(N, nu)`` (m, default 0): the QP's centre and the
        reference of the adjustment penalty ``rho``.
    weight : optional
        ``W_e``: a scalar, ``(ny,)`` (diagonal) or ``(ny, ny)`` (default the identity).
    rho, lam : optional
        Weights (>= 0) of ``|s - s_prev|^2`` and ``|s|^2``; with ``rho = lam = 0`` the
        shift on the last sample (which no output sees when ``D = 0``) is left free.
    ref, start : optional
        Route ``(N, nu)`` (m) and the setpoint before the flight (default ``ref[0]``):
        needed with ``max_speed`` or ``max_accel``, which bound ``c = ref + s``.
    max_shift, max_speed, max_accel : optional
        Setpoint limits per axis (m, m/s, m/s^2); ``None`` leaves one out.
    y_min, y_max : optional
        Output bounds, broadcastable to ``(N, ny)`` (m; ``-inf``/``inf`` or ``None``: open).
    sample_weight : optional
        ``(N,)`` weights >= 0 of each sample's tracking term (default ones; 0 leaves a
        sample out of the objective, e.g. a take-off step that no shift should chase), or
        ``(N, ny)``: per sample and output channel.
    solver, solver_options : optional
        As in :func:`pmol.limits.constrain_shift`.

    Returns
    -------
    TrackingSolution

    Raises
    ------
    LimitsInfeasibleError
        Where the setpoint limits alone cannot hold on ``ref`` (before any QP).
    InputError
        Where no shift within the limits meets the output bounds (naming ``y_min`` /
        ``y_max``), or on bad arguments.
    LearningError
        If the solver fails on a feasible problem.
    """
    names = {f.name for f in dataclasses.fields(Limits)}
    lim = options_of(Limits, limits, {k: v for k, v in fields.items() if k in names}, "limits")
    if lim.bounded:
        raise InputError("limits", "setpoint limits only (output bounds: y_min, y_max)", lim)
    o = options_of(TrackingOptions, options, {k: v for k, v in fields.items() if k not in names},
                   "solve_tracking_qp")  # fmt: skip
    y0, s_prev, weight, rho, lam = o.y0, o.s_prev, o.weight, o.rho, o.lam
    ref, start, y_min, y_max = o.ref, o.start, o.y_min, o.y_max
    solver, solver_options = o.solver, o.solver_options
    sample_weight = o.sample_weight
    t_start = time.perf_counter()
    if not isinstance(G, DiscreteSS):
        raise InputError("G", "a DiscreteSS", type(G).__name__)
    dt = sample_period("dt", dt)
    check_dt(G.dt, float(dt), "solve_tracking_qp: the model G and the data")
    dt = float(dt)
    nu, ny = G.n_inputs, G.n_outputs
    tg = np.asarray(target, dtype=float)
    if tg.ndim != 2 or tg.shape[1] != ny or tg.shape[0] < 1:
        raise InputError("target", f"an array of shape (N, {ny})", tg.shape)
    N = tg.shape[0]
    y0a = _as_2d("y0", y0, (N, ny), 0.0)
    sp = _as_2d("s_prev", s_prev, (N, nu), 0.0)
    for name, arr in (("target", tg), ("y0", y0a), ("s_prev", sp)):
        if not np.all(np.isfinite(arr)):
            raise InputError(name, "finite values", "non-finite entries")
    W = _output_weight(weight, ny)
    rho, lam = float(rho), float(lam)
    for name, v in (("rho", rho), ("lam", lam)):
        if not (np.isfinite(v) and v >= 0):
            raise InputError(name, "a finite number >= 0", v)
    limits = lim.setpoint
    needs_ref = "max_speed" in limits or "max_accel" in limits
    ra, st = _route_and_start(ref, start, needs_ref, N, nu)
    ylo = _as_2d("y_min", y_min, (N, ny), -np.inf)
    yhi = _as_2d("y_max", y_max, (N, ny), np.inf)
    if np.any(np.isnan(ylo)) or np.any(np.isnan(yhi)) or np.any(ylo > yhi):
        raise InputError("y_min", "bounds with y_min <= y_max (no NaN)", "y_min > y_max")
    mask = _sample_weight(sample_weight, N, ny)
    check_solver(solver)
    if needs_ref or limits.get("max_shift"):
        check_limits(ra, limits, dt, st)

    y_free = y0a + G.run(sp)  # the prediction at the centre s_prev
    q = tg - y_free  # what G d should produce
    r_in = rho + lam
    p = -lam * sp / r_in if r_in > 0 else np.zeros_like(sp)
    bounded = np.isfinite(ylo) | np.isfinite(yhi)
    direct = bool(np.any(G.D != 0))
    if not direct:  # y[0] = y0[0] + D s[0] = y0[0]: no shift moves it
        out0 = y_free[0]
        if np.any(out0 < ylo[0]) or np.any(out0 > yhi[0]):
            raise InputError(
                "y_min/y_max", "bounds that the output at sample 0 meets", out0.tolist(),
                hint="no shift moves the output at t_0 (G has D = 0)",
            )  # fmt: skip
    stats = Stats()
    shift = np.empty((N, nu))
    diag_w = W.ndim == 1 or np.all(W == np.diag(np.diag(W)))
    groups = axis_groups(G) if diag_w and nu == ny else [(list(range(nu)), G)]
    wdiag = np.diag(W) if W.ndim == 2 else W
    for axes, sub in groups:
        outs = axes if len(groups) > 1 else list(range(ny))
        Wg = (wdiag[outs] if diag_w else W) if len(groups) > 1 else W
        group = _Group(
            sub, axes, Wg, q[:, outs], p[:, axes], sp[:, axes], ra[:, axes], st[axes],
            y_free[:, outs], ylo[:, outs], yhi[:, outs], bounded[:, outs],
            mask if mask.ndim == 1 else mask[:, outs],
        )  # fmt: skip
        shift[:, axes] = _solve_group(
            group, r_in, limits, dt, solver, solver_options or {}, stats, direct
        )
    outputs = y0a + G.run(shift)
    activity = _activity(shift, outputs, ra, st, dt, limits, ylo, yhi)
    info = SolverInfo(
        solver=stats.solver_name(solver),
        status=worst_status(stats.statuses),
        iterations=stats.iterations,
        time=time.perf_counter() - t_start,
        solve_time=stats.solve_time,
        objective=tracking_objective(
            G,
            shift,
            tg,
            y0=y0a,
            s_prev=sp,
            weight=W,
            rho=rho,
            lam=lam,
            sample_weight=None if sample_weight is None else mask,
        ),  # fmt: skip
        windows=stats.windows,
        repaired=stats.repaired,
        excess_before_repair=stats.excess if np.isfinite(stats.excess) else None,
        notes=tuple(stats.notes),
        requested=solver,
    )
    return TrackingSolution(shift, outputs, info.objective, activity, info, info.notes, float(dt))


@dataclass(frozen=True, eq=False)
class _Group:
    """One independent axis group of the tracking QP: its model and its data."""

    G: DiscreteSS
    axes: list[int]
    W: Any
    q: NDArray
    p: NDArray
    sp: NDArray
    ra: NDArray
    st: NDArray
    y_free: NDArray
    ylo: NDArray
    yhi: NDArray
    bounded: NDArray
    mask: NDArray


def _solve_group(g: _Group, r_in, limits, dt, solver, options, stats, direct) -> NDArray:
    G, axes, W, q, p, sp, ra, st = g.G, g.axes, g.W, g.q, g.p, g.sp, g.ra, g.st
    y_free, ylo, yhi, bounded = g.y_free, g.ylo, g.yhi, g.bounded
    N = q.shape[0]
    scale = np.full(G.n_outputs, np.nan)
    for j in range(G.n_outputs):
        if bounded[:, j].any():
            vals = np.abs(np.concatenate([ylo[:, j], yhi[:, j]]))
            vals = vals[np.isfinite(vals)]
            big = float(vals.max(initial=0.0))
            scale[j] = big if big > 0 else 1.0
    has_out = bool(np.isfinite(scale).any())
    mask = g.mask
    qp = BandedQP(
        G, N, dt=dt, limits=limits, input_weight=r_in, output_weight=W, output_mask=mask,
        output_scale=scale if has_out else None,
    )  # fmt: skip
    backend = make_solver(solver, qp, options)
    x0 = np.zeros(G.n_states)
    cp = np.vstack([st, st])
    c_known = ra + sp

    def data(tighten):
        return qp.vectors(
            x0=x0, centre=sp, c_known=c_known, cp=cp, q=q, p=p, y_free=y_free,
            y_lo=ylo, y_hi=yhi, tighten=tighten,
        )  # fmt: skip

    first = 0 if direct else 1
    bounds: dict[str, tuple] = {k: (-v, v) for k, v in limits.items()}
    if has_out:
        ch = np.flatnonzero(np.isfinite(scale))
        bounds["outputs"] = (ylo[first:, ch], yhi[first:, ch])

    def evaluate(s):
        out = quantities(np.vstack([cp, ra + s]), s, dt)
        if has_out:
            out["outputs"] = (y_free + G.run(s - sp))[first:, ch]
        return out

    check = Check(evaluate, bounds, per_axis=not has_out or len(axes) == 1, na=len(axes))
    solved = solve_checked(
        backend, data, qp.decision, sp, check, stats, extra=[sp, np.zeros_like(sp)]
    )
    res, out = solved.res, solved.repaired
    label = f" (axis {axes[0]})" if len(axes) == 1 else ""
    if res.status in INFEASIBLE:
        raise InputError(
            "y_min/y_max",
            "output bounds that some shift within the setpoint limits can meet",
            f"none found{label}",
            hint=f"the {solver} solver finds the QP primal infeasible; widen the output bounds",
        )
    if res.z is None:
        raise LearningError(f"the {solver} solver failed (status {res.status!r}){label}")
    if out is None:
        if res.status not in ACCEPTED:
            stats.notes.append(f"the solver stopped with status {res.status!r}{label}")
        return solved.shift
    if out.shift is None:
        raise LearningError(
            f"the {solver} solver's result exceeds a bound by {out.excess:.3g} (relative)"
            f"{label} and no strictly feasible point was found: the bounds leave almost no room"
        )
    stats.repaired += 1
    return out.shift


def _activity(shift, outputs, ra, st, dt, limits, ylo, yhi) -> tuple[BoundActivity, ...]:
    q = quantities(np.vstack([st, st, ra + shift]), shift, dt)
    act = []
    for name, lim in limits.items():
        for j in range(shift.shape[1]):
            a = np.abs(q[name][:, j])
            n = int(np.sum(a >= lim * (1.0 - ACTIVE_RTOL)))
            act.append(BoundActivity(name, j, n, float(a.max())))
    for name, b, sign in (("y_min", ylo, -1.0), ("y_max", yhi, 1.0)):
        for j in range(outputs.shape[1]):
            if not np.any(np.isfinite(b[:, j])):
                continue
            gap = sign * (b[:, j] - outputs[:, j])  # >= 0 where the bound holds
            tol = ACTIVE_RTOL * np.maximum(np.abs(b[:, j]), 1.0)
            n = int(np.sum(np.isfinite(gap) & (gap <= tol)))
            act.append(BoundActivity(name, j, n, float(np.max(sign * outputs[:, j]) * sign)))
    return tuple(act)
