r"""Constrained ILC: each trial's update is a QP of the limits layer.

After trial ``j`` (shift ``s_j``, measured output ``y_j = r - h_j``) the next shift is ::

    s_{j+1} = argmin_s  |W (y_j + step (r - y_j) - yhat(s))|^2
                        + lam |s - s_j|^2 + rho |s|^2
    yhat(s) = y_j + G (s - s_j)                     (the predicted next output)

subject to, per axis and sample,

* ``|s| <= max_shift`` (m),
* ``|c[t] - c[t-1]| / dt <= max_speed``, ``|c[t] - 2 c[t-1] + c[t-2]| / dt^2 <= max_accel``
  on the commanded setpoint ``c = route + s`` from rest at the start point,
* ``y_min <= yhat(s) <= y_max``: a geofence box (per-axis position bounds) and an
  overshoot bound ``o`` per axis (``min(r, 0) - o <= yhat <= max(r, 0) + o``: no axis
  leaves the range of its route, start point included, by more than ``o``, as
  :mod:`pmol.limits` for the transfer); the tighter of the two is used.

``G`` is the nominal lifted model from the learned signal to the outputs (the closed
loop ``P`` when the signal is a setpoint shift, or ``G_u`` when it enters at the plant
input); the prediction is made about the measured last trial, so the model only has
to be right about the *change* of the shift. ``step = 1`` with no active bound is the
norm-optimal update (``lam`` on the change, ``rho`` on the size); ``step < 1`` aims
part of the way, the peer's step size: IterativeLearningControl2.jl's ConstrainedILC
(``Q = q I``, ``R = r I``, step ``alpha``) minimises, divided by ``q``,
``|(alpha/2) e - G d|^2 + (r/q) |s - (1 - alpha/2) s_j|^2``, which is this objective
with ``step = alpha/2``, ``lam = (r/q)(1 - alpha/2)``, ``rho = (r/q) alpha/2`` (its test:
``alpha = 1``, ``lam = rho = 5e-7``). A law other than norm-optimal is *projected*: its
unconstrained next shift ``s_hat`` is taken to the nearest shift meeting every bound in
the metric ``|G (s - s_hat)|^2 + lam |s - s_hat|^2`` (for norm-optimal with ``rho = 0``
the same minimiser).

The QP is :func:`pmol.limits.solve_tracking_qp` (banded, ``"auto"`` by default: the
Riccati solver ``ocp`` from 3,000 samples with ``pmol[fast]``, else PIQP; every bound
met on the prediction with zero tolerance after its repair step); infeasible
setpoint limits are refused before any QP by :func:`pmol.limits.check_limits`
(a one-line :class:`~pmol.limits.LimitsInfeasibleError` naming the field). The
prediction at sample 0 (``D = 0``: no shift moves it) is not bounded: it is what was
flown. With a robust filter ``Q`` the measured error is filtered (zero phase) before it
enters the QP.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.limits import (
    ACTIVE_RTOL,
    DEFAULT_SOLVER,
    TrackingSolution,
    check_limit_value,
    setpoint_quantities,
    solve_tracking_qp,
)
from pmol.lti import DiscreteSS
from pmol.validate import empty_axes, options_of

#: the bounds a trial can have, in the order of the tables
BOUND_NAMES = ("max_shift", "max_speed", "max_accel", "y_min", "y_max")


def _per_axis(where: str, value: Any, n: int, *, positive: bool) -> NDArray | None:
    if value is None:
        return None
    a = np.asarray(value, dtype=float)
    try:
        a = np.broadcast_to(a, (n,)).astype(float)
    except ValueError:
        raise InputError(where, f"a number or {n} numbers (one per axis)", value) from None
    bad = np.isnan(a) | ((a <= 0) if positive else np.zeros(n, bool))
    if np.any(bad):
        raise InputError(where, "numbers > 0 (inf: open)" if positive else "numbers", value)
    return a


@dataclass(frozen=True)
class TrialBounds:
    """What every trial's update must meet (see the module doc).

    Attributes
    ----------
    max_shift, max_speed, max_accel
        Setpoint limits per axis (m, m/s, m/s^2), ``None`` for none.
    geofence_min, geofence_max
        Per-axis position bounds of the geofence box (m, in the frame of the route the
        trials are given, i.e. deviations from the start point in :func:`run_trials`);
        a number or one per axis, ``-inf``/``inf`` (or ``None``) leave a side open.
    max_overshoot
        Per-axis bound on how far the output may leave the route's range (m), ``None``
        for none.
    where
        Prefix of the field names in messages (``"limits."`` for a scenario).
    output_margin
        The QP keeps its predicted outputs this far inside the output bounds (m, >= 0):
        room for the model's error in the prediction of the change (the flown trial is
        measured against the bounds themselves).
    """

    max_shift: float | None = None
    max_speed: float | None = None
    max_accel: float | None = None
    geofence_min: ArrayLike | None = None
    geofence_max: ArrayLike | None = None
    max_overshoot: ArrayLike | None = None
    where: str = ""
    output_margin: float = 0.0

    def __post_init__(self) -> None:
        for name in ("max_shift", "max_speed", "max_accel"):
            object.__setattr__(self, name, check_limit_value(name, getattr(self, name)))
        m = self.output_margin
        if not (isinstance(m, (int, float)) and np.isfinite(m) and m >= 0):
            raise InputError("output_margin", "a margin >= 0 in m", m)

    @property
    def output_fields(self) -> str:
        """The given output bounds as their fields are named (``"limits.geofence_max"``)."""
        names = [n for n in ("geofence_min", "geofence_max", "max_overshoot")
                 if getattr(self, n) is not None]  # fmt: skip
        return "/".join(f"{self.where}{n}" for n in names)

    @property
    def setpoint_limits(self) -> dict[str, float]:
        """The given setpoint limits by name."""
        vals = (self.max_shift, self.max_speed, self.max_accel)
        return {k: v for k, v in zip(BOUND_NAMES[:3], vals, strict=True) if v is not None}

    @property
    def bounds_outputs(self) -> bool:
        """Whether any output bound is given."""
        return any(
            v is not None for v in (self.geofence_min, self.geofence_max, self.max_overshoot)
        )

    @property
    def any(self) -> bool:
        """Whether anything is bounded."""
        return bool(self.setpoint_limits) or self.bounds_outputs

    def output_box(self, ref: ArrayLike, *, margin: bool = False) -> tuple[NDArray, NDArray]:
        """``(y_min, y_max)`` per axis ``(ny,)`` for the route ``ref`` ``(N, ny)`` (m).

        ``margin``: moved inside by ``output_margin`` (what the QP keeps).
        """
        r = np.asarray(ref, dtype=float)
        ny = r.shape[1]
        lo = np.full(ny, -np.inf)
        hi = np.full(ny, np.inf)
        w = self.where
        gmin = _per_axis(f"{w}geofence_min", self.geofence_min, ny, positive=False)
        gmax = _per_axis(f"{w}geofence_max", self.geofence_max, ny, positive=False)
        lo_from = np.full(ny, "geofence_min", dtype=object)
        hi_from = np.full(ny, "geofence_max", dtype=object)
        if gmin is not None:
            lo = np.maximum(lo, gmin)
        if gmax is not None:
            hi = np.minimum(hi, gmax)
        o = _per_axis(f"{w}max_overshoot", self.max_overshoot, ny, positive=True)
        if o is not None:
            # the route's range with its start point (0: deviations), as the transfer's
            band_lo = np.minimum(r.min(axis=0), 0.0) - o
            band_hi = np.maximum(r.max(axis=0), 0.0) + o
            lo_from[band_lo > lo], hi_from[band_hi < hi] = "max_overshoot", "max_overshoot"
            lo, hi = np.maximum(lo, band_lo), np.minimum(hi, band_hi)
        empty = set(empty_axes(lo, hi).tolist())
        for j in range(ny):
            if j in empty:
                raise InputError(
                    f"{w}{hi_from[j]}",
                    f"a box that is not empty on channel {j} (with {w}{lo_from[j]})",
                    f"[{lo[j]:g}, {hi[j]:g}] m",
                )
            if not lo[j] <= 0.0 <= hi[j]:  # the vehicle rests at the start point
                field = lo_from[j] if lo[j] > 0.0 else hi_from[j]
                raise InputError(
                    f"{w}{field}",
                    f"a box that contains the start point on channel {j} (the vehicle rests "
                    "there before the flight)",
                    f"[{lo[j]:g}, {hi[j]:g}] m from the start point",
                )
        if margin:
            lo, hi = lo + self.output_margin, hi - self.output_margin
            if np.any(lo > hi):
                raise InputError(
                    "iterations.output_margin" if w == "limits." else "output_margin",
                    "a margin below half the box's narrowest width, "
                    f"{np.min(hi - lo) / 2 + self.output_margin:g} m",
                    self.output_margin,
                )
        return lo, hi


@dataclass(frozen=True)
class TrialActivity:
    """One bound on one channel in one trial: how it was used and how the flight met it.

    ``active`` counts the samples where the QP's result sits on the bound (within
    ``ACTIVE_RTOL``); ``violation`` is the largest amount the *flown* trial exceeded it
    (m, m/s or m/s^2; ``<= 0``: met, the smallest margin). ``status``/``iterations`` are
    the QP's that produced the trial's shift (``"none"`` for a trial flown without one).
    """

    trial: int
    bound: str
    channel: int
    limit: float
    active: int
    peak: float
    violation: float
    status: str
    iterations: int

    @property
    def relative(self) -> float:
        """``violation / max(|limit|, 1)``: relative to the bound, in units below 1 unit.

        A bound at 0 (a floor at the start height: bounds are deviations from the start
        point) would make a relative measure explode; below one unit (1 m, 1 m/s,
        1 m/s^2) the violation itself is compared.
        """
        return self.violation / max(abs(self.limit), 1.0)


@dataclass(frozen=True)
class UpdateOptions:
    """What :func:`constrained_update` takes as options (its keywords; see there)."""

    rho: float = 0.0
    step: float = 1.0
    weight: ArrayLike | None = None
    route: ArrayLike | None = None
    start: ArrayLike | None = None
    s_hat: ArrayLike | None = None
    solver: str = DEFAULT_SOLVER


def constrained_update(
    G: DiscreteSS,
    ref: ArrayLike,
    h: ArrayLike,
    s: ArrayLike,
    bounds: TrialBounds,
    options: UpdateOptions | None = None,
    *,
    lam: float,
    **fields: Any,
) -> TrackingSolution:
    """The next trial's shift by the QP of the module doc.

    Parameters
    ----------
    options, **fields
        A :class:`UpdateOptions`, or its fields as keywords (below).
    G
        Nominal model from the learned signal ``(N, nu)`` to the outputs ``(N, ny)``.
    ref
        The output's reference ``r`` ``(N, ny)`` (m).
    h
        Measured error ``r - y_j`` of the last trial ``(N, ny)`` (m).
    s
        Shift (or input) flown in the last trial ``(N, nu)``.
    bounds
        The bounds.
    lam, rho
        Weights of ``|s - s_j|^2`` and ``|s|^2`` (dimensionless, >= 0, relative to ``W``).
    step
        ``0 < step <= 1``: the fraction of the error the update aims to remove.
    weight
        ``W``: a number, ``(ny,)`` or ``(ny, ny)`` (default the identity).
    route
        The route the shift is added to, for the speed and acceleration limits on
        ``route + s`` ``(N, nu)`` (m; default ``ref``, which needs ``nu = ny``).
    start
        The commanded setpoint before the flight (default ``route[0]``).
    s_hat
        An unconstrained next shift to project instead (module doc); ``None``: the
        norm-optimal QP.
    solver
        A QP solver of :data:`pmol.limits.SOLVERS`.

    Returns
    -------
    TrackingSolution
        ``shift`` is ``s_{j+1}``, ``outputs`` its predicted output.
    """
    o = options_of(UpdateOptions, options, fields, "constrained_update")
    rho, step, weight, route, start, s_hat = o.rho, o.step, o.weight, o.route, o.start, o.s_hat
    solver = o.solver
    r = np.asarray(ref, dtype=float)
    h = np.asarray(h, dtype=float)
    s = np.asarray(s, dtype=float)
    if r.ndim != 2 or h.shape != r.shape:
        raise InputError("h", f"the shape of the reference {r.shape}", h.shape)
    if s.ndim != 2 or s.shape != (r.shape[0], G.n_inputs):
        raise InputError("s", f"an array of shape ({r.shape[0]}, {G.n_inputs})", s.shape)
    if not (np.isfinite(step) and 0 < step <= 1):
        raise InputError("step", "a fraction 0 < step <= 1", step)
    for name, v in (("lam", lam), ("rho", rho)):
        if not (np.isfinite(v) and v >= 0):
            raise InputError(name, "a weight >= 0", v)
    y = r - h
    y0 = y - G.run(s)  # yhat(x) = y0 + G x
    lo, hi = bounds.output_box(r, margin=True)
    y_min = np.broadcast_to(lo, r.shape).copy()
    y_max = np.broadcast_to(hi, r.shape).copy()
    if not np.any(G.D != 0):  # no shift moves the output at t_0: it is what was flown
        y_min[0], y_max[0] = -np.inf, np.inf
    lim = bounds.setpoint_limits
    rt = r if route is None else np.asarray(route, dtype=float)
    needs_route = "max_speed" in lim or "max_accel" in lim
    if needs_route and rt.shape != s.shape:
        raise InputError("route", f"an array of shape {s.shape}", rt.shape)
    common = dict(
        ref=rt if needs_route else None,
        start=start,
        y_min=y_min if bounds.bounds_outputs else None,
        y_max=y_max if bounds.bounds_outputs else None,
        solver=solver,
        **lim,
    )
    if s_hat is None:
        target, centre, w_change, w_size = y + step * (r - y), s, lam, rho
    else:
        centre = np.asarray(s_hat, dtype=float)
        if centre.shape != s.shape:
            raise InputError("s_hat", f"an array of shape {s.shape}", centre.shape)
        target, w_change, w_size = y0 + G.run(centre), max(lam, 1e-8), 0.0
    try:
        return solve_tracking_qp(
            G, target, G.dt, y0=y0, s_prev=centre, weight=weight, rho=w_change, lam=w_size,
            **common,
        )  # fmt: skip
    except InputError as exc:
        if not exc.where.startswith("y_min"):
            raise
        raise InputError(
            bounds.output_fields,
            "output bounds that some shift within the setpoint limits can meet on the "
            "predicted next trial",
            exc.found,
            hint=exc.hint.replace("widen the output bounds", "widen them"),
        ) from None


def flown_activity(
    trial: int,
    bounds: TrialBounds,
    ref: NDArray,
    route: NDArray,
    shift: NDArray,
    y: NDArray,
    dt: float,
    *,
    start: NDArray | None = None,
    solution: TrackingSolution | None = None,
) -> list[TrialActivity]:
    """The activity of every bound in one flown trial (:class:`TrialActivity` rows).

    ``y`` is the flown (true) output, ``shift`` the flown shift on ``route``;
    ``solution`` the QP that produced the shift (``None`` for a trial without one).
    """
    status = "none" if solution is None else str(solution.solver.status)
    iters = 0 if solution is None else int(solution.solver.iterations)
    act = {}
    if solution is not None:
        act = {(a.bound, a.channel): a.active_samples for a in solution.activity}
    rows: list[TrialActivity] = []
    lim = bounds.setpoint_limits
    if lim:
        q = setpoint_quantities(route, shift, dt, start)
        for name, v in lim.items():
            for j in range(shift.shape[1]):
                a = np.abs(q[name][:, j])
                n = act.get((name, j), int(np.sum(a >= v * (1 - ACTIVE_RTOL))))
                rows.append(
                    TrialActivity(
                        trial, name, j, v, n, float(a.max()), float(a.max() - v), status, iters
                    )  # fmt: skip
                )
    if bounds.bounds_outputs:
        lo, hi = bounds.output_box(ref)
        first = 1  # the output at t_0 is not moved by any shift
        for name, b, sign in (("y_min", lo, -1.0), ("y_max", hi, 1.0)):
            for j in range(y.shape[1]):
                if not np.isfinite(b[j]):
                    continue
                over = sign * (y[first:, j] - b[j])  # > 0: outside
                peak = float(np.max(sign * y[first:, j]) * sign)
                n = act.get((name, j), int(np.sum(over >= -ACTIVE_RTOL * max(abs(b[j]), 1.0))))
                rows.append(
                    TrialActivity(
                        trial, name, j, float(b[j]), n, peak, float(over.max()), status, iters
                    )  # fmt: skip
                )
    return rows


@dataclass
class ConstraintLog:
    """Per-trial activity collected by :func:`pmol.ilc.run_trials`."""

    rows: list[TrialActivity] = field(default_factory=list)
    solutions: list[TrackingSolution | None] = field(default_factory=list)

    def to_frame(self) -> Any:
        """One row per trial, bound and channel (needs pandas)."""
        from pmol.errors import OptionalDependencyError

        try:
            import pandas as pd
        except ImportError:
            raise OptionalDependencyError("pandas", "frame", "constraint activity") from None
        cols = list(TrialActivity.__dataclass_fields__)
        return pd.DataFrame([[getattr(r, c) for c in cols] for r in self.rows], columns=cols)

    def summary(self, trials: int) -> list[dict[str, Any]]:
        """Per trial: active bounds, active samples, largest flown violation, QP status."""
        out = []
        for j in range(trials):
            rows = [r for r in self.rows if r.trial == j]
            worst = max(rows, key=lambda r: r.relative, default=None)
            out.append(
                {
                    "trial": j,
                    "active": {f"{r.bound}[{r.channel}]": r.active for r in rows if r.active},
                    "active_samples": int(sum(r.active for r in rows)),
                    "max_violation": None if worst is None else float(worst.violation),
                    "worst_bound": None if worst is None else f"{worst.bound}[{worst.channel}]",
                    "met": all(r.violation <= 0 for r in rows),
                    "qp_status": rows[0].status if rows else "none",
                    "qp_iterations": rows[0].iterations if rows else 0,
                }
            )
        return out

    def worst_violation(self, from_trial: int = 0) -> float:
        """Largest flown violation over the trials ``>= from_trial`` (``-inf`` if none)."""
        v = [r.violation for r in self.rows if r.trial >= from_trial]
        return float(max(v)) if v else -np.inf


def _solver_kw(qp_solver: str | None) -> dict[str, str]:
    return {} if qp_solver is None else {"solver": qp_solver}


def first_within(
    model: Any,
    r: NDArray,
    s: NDArray,
    bounds: TrialBounds,
    qp_solver: str | None,
    warnings: list[str],
    *,
    given: bool,
) -> tuple[NDArray, TrackingSolution | None]:
    """The first shift (``model``: a VehicleModel), projected onto the bounds if it breaks one.

    A setpoint limit always counts; an output bound (on the nominal prediction) only for
    a given first shift (``s0``): a zero start stays the no-learning flight.
    """
    q = setpoint_quantities(r, s, model.dt)
    broken = [k for k, v in bounds.setpoint_limits.items() if np.max(np.abs(q[k])) > v]
    P = model.discrete
    y_pred = P.run(r + s)  # the nominal first flight
    if given and bounds.bounds_outputs:
        lo, hi = bounds.output_box(r, margin=True)
        if np.any(y_pred[1:] > hi) or np.any(y_pred[1:] < lo):
            broken.append(bounds.output_fields)
    if not broken:
        return s, None
    kw = _solver_kw(qp_solver)
    sol = constrained_update(P, r, r - y_pred, s, bounds, lam=1e-8, s_hat=s, **kw)
    warnings.append(
        f"bounds: the first shift broke {', '.join(broken)} and was projected onto the "
        "bounds (on the nominal model) before trial 0"
    )
    return sol.shift, sol


def constrained_step(
    ilc: Any,
    r: NDArray,
    s: NDArray,
    h: NDArray,
    bounds: TrialBounds,
    step: float,
    qp_solver: str | None,
    rollout: Any,
) -> tuple[NDArray, TrackingSolution]:
    """One constrained update (:mod:`pmol.ilc`): the shift and its QP.

    ``ilc.model`` maps the shift to the outputs wherever it enters (``Gr`` at the
    setpoint, ``Gu`` at the input): the prediction ``y_j + G (s - s_j)`` holds for both.
    """
    P = ilc.model.discrete
    kw = _solver_kw(qp_solver)
    lam = float(ilc.gains.get("lam", 1e-8))
    if ilc.kind == "norm-optimal" and not ilc.gains.get("mu", 0.0):
        hf = ilc.apply_q(h) if ilc.q.half else h
        rho = float(ilc.gains.get("rho", 0.0))
        sol = constrained_update(P, r, hf, s, bounds, lam=lam, rho=rho, step=step, **kw)
    else:
        s_hat = ilc.update(s, h, rollout)
        sol = constrained_update(P, r, h, s, bounds, lam=lam, s_hat=s_hat, **kw)
    return sol.shift, sol
