r"""Physical limits on the commanded setpoint: the entry point :func:`constrain_shift`.

A learned shift ``s_hat`` (m) is added to the route ``r``: the vehicle is commanded
``c = r + s`` at ``t_i = i dt`` (held between samples). Real vehicles limit, per axis,

* the shift itself, ``|s[t]| <= max_shift`` (m);
* the speed of the commanded setpoint, ``|c[t] - c[t-1]| / dt <= max_speed`` (m/s);
* its acceleration, ``|c[t] - 2 c[t-1] + c[t-2]| / dt^2 <= max_accel`` (m/s^2),

for every sample ``t = 0 .. N-1``, with the vehicle at rest at the start point before
the flight: ``c[-1] = c[-2] = start`` (so the first step, from the start point to
``c[0]``, is limited too).

Clipping ``s_hat`` throws away what the learner knows about the dynamics.
:func:`constrain_shift` instead returns the shift whose *nominal output* is as close as
possible to the one ``s_hat`` aims for,

.. math::

    \min_s \; \sum_{t=1}^{N-1} |(P (s - \hat s))[t]|^2
          + w \sum_{t=0}^{N-1} |s[t] - \hat s[t]|^2

subject to the limits, where ``P`` is the learner's nominal closed loop (from rest) and
``w = weight_shift`` (a small regulariser: it also fixes ``s[N-1]``, which moves no
output inside the horizon). Output sample ``t_0`` is left out: no shift can move it.
With no limit violated by ``s_hat`` nothing is solved: ``s_hat`` is the exact minimiser.

The package, one concept per module:

* :mod:`~pmol.limits`: the formulation as a sparse banded QP (states as
  variables, ``O(N)`` non-zeros), the bounded quantities, the objective;
* :mod:`~pmol.limits`: the solvers (:data:`~pmol.limits.SOLVERS`, default
  PIQP, chosen by ``benchmarks/bench_limits.py``);
* :mod:`~pmol.limits`: whether the limits can hold at all (closed forms before
  the QP, LPs when a QP finds no solution), with the smallest feasible value of each limit;
* :mod:`~pmol.limits`: axis groups and receding windows;
* :mod:`~pmol.limits`: the guarantee: the returned shift never exceeds a limit on
  ``c = ref + shift`` as computed by :func:`setpoint_quantities` (zero tolerance);
* :mod:`~pmol.limits`: the same QP with output bounds and a tracking objective
  (constrained norm-optimal ILC);
* :mod:`~pmol.limits`: per-sample limits for live flight.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, LearningError, ModelError
from pmol.limits._diagnose import check_limits
from pmol.limits._outputs import output_activity, output_box, predicted_outputs, solve_with_outputs
from pmol.limits._problem import (
    ACTIVE_RTOL,
    LIMITS,
    Limits,
    setpoint_quantities,
    shift_objective,
    tracking_cost,
)
from pmol.limits._receding import Stats, WindowInfeasible, solve_receding, worst_status
from pmol.limits._result import ConstrainedShift, LimitActivity, SolverInfo
from pmol.limits._solve import DEFAULT_SOLVER, check_solver
from pmol.lti import DiscreteSS, check_dt
from pmol.validate import AXES, options_of, sample_period

WEIGHT_SHIFT = 1e-6
"""Default ``weight_shift`` with setpoint limits only (a regulariser)."""

WEIGHT_OUTPUTS = 1e-3
"""Default ``weight_shift`` with output bounds.

A prediction held on an output bound sample by sample asks for the inverse of ``P``'s
sampling zero (near ``-1`` for a relative degree 2 loop held by a ZOH): a shift that
alternates at the Nyquist frequency. The weight damps it: on a minimum-jerk route whose
geofence cuts 3 cm off the target's flight (``tests/test_limits_geofence.py``), the
shift's content above ``1 / (4 dt)`` was 3.9 cm RMS at ``1e-6``, 5.6 mm at ``1e-4`` and
2.1 mm at ``1e-3`` (the guard's chatter limit there: 2 cm), for a nominal tracking cost
of 0.1505, 0.1505 and 0.1506 m^2.
"""


def _check_window(window: int | tuple[int, int] | None, N: int) -> tuple[int, int]:
    if window is None:
        return N, N
    if isinstance(window, tuple):
        if len(window) != 2:
            raise InputError("window", "an int or a pair (length, keep)", window)
        length, keep = window
    else:
        length, keep = window, None
    if isinstance(length, bool) or not isinstance(length, (int, np.integer)) or length < 2:
        raise InputError("window", "an integer number of samples >= 2 (or None)", window)
    keep = max(1, int(length) // 2) if keep is None else keep
    if isinstance(keep, bool) or not isinstance(keep, (int, np.integer)) or not 1 <= keep <= length:
        raise InputError("window", f"keep between 1 and the length {length}", window)
    length = min(int(length), N)
    return length, min(int(keep), length)


def _check_model(P: Any, dt: float) -> DiscreteSS:
    P = getattr(P, "discrete", P)
    if not isinstance(P, DiscreteSS):
        raise InputError("P", "a DiscreteSS (or VehicleModel) closed loop", type(P).__name__)
    if (P.n_inputs, P.n_outputs) != (3, 3):
        raise InputError(
            "P", "a closed loop with 3 inputs and 3 outputs", (P.n_outputs, P.n_inputs)
        )
    if np.any(P.D != 0):
        raise ModelError(
            f"{P.name}: the closed loop must be strictly proper (D = 0): a setpoint at t moves "
            "the position from t + 1 on"
        )
    dt = sample_period("dt", dt)
    check_dt(P.dt, float(dt), "constrain_shift: the model P and the data")
    return P


def _finite(name: str, arr: NDArray) -> None:
    if not np.all(np.isfinite(arr)):
        bad = int(np.argmax(~np.all(np.isfinite(arr).reshape(arr.shape[0], -1), axis=1)))
        raise InputError(name, "finite values", f"non-finite at sample {bad}")


def constrain_shift(
    P: DiscreteSS,
    ref: ArrayLike,
    s_hat: ArrayLike,
    dt: float,
    limits: Limits | None = None,
    *,
    weight_shift: float | None = None,
    window: int | tuple[int, int] | None = None,
    solver: str = DEFAULT_SOLVER,
    solver_options: Mapping[str, Any] | None = None,
    start: ArrayLike | None = None,
    names: Mapping[str, str] | None = None,
    **limit_fields: Any,
) -> ConstrainedShift:
    """The shift closest in nominal output to ``s_hat`` whose commanded setpoint meets the limits.

    Solves ``min sum_{t>=1} |P (s - s_hat)|^2 + weight_shift sum_t |s - s_hat|^2``
    subject to, per axis and for every sample ``t = 0 .. N-1`` with ``c = ref + s``
    and ``c[-1] = c[-2] = start``: ``|s[t]| <= max_shift``,
    ``|c[t] - c[t-1]| / dt <= max_speed``, ``|c[t] - 2 c[t-1] + c[t-2]| / dt^2 <=
    max_accel`` (see the module doc and :mod:`pmol.limits`).

    Parameters
    ----------
    P
        The learner's nominal closed loop (3 inputs, 3 outputs, ``D = 0``, period ``dt``);
        a :class:`~pmol.models.VehicleModel` is accepted too (its ``discrete``).
    ref
        Route ``(N, 3)`` (m).
    s_hat
        The learned shift ``(N, 3)`` (m).
    dt
        Sample period (s).
    limits, **limit_fields
        The :class:`Limits`, or their fields as keywords: ``max_shift``, ``max_speed``,
        ``max_accel`` (m, m/s, m/s^2, on every axis; ``None`` leaves a limit out) and the
        output bounds ``geofence_min``, ``geofence_max``, ``max_overshoot`` (below).
    weight_shift
        Weight ``w >= 0`` of ``|s - s_hat|^2`` (dimensionless, relative to the output term);
        default :data:`WEIGHT_SHIFT` (``1e-6``), or :data:`WEIGHT_OUTPUTS` (``1e-3``) with
        output bounds.
    window
        ``None``: one QP over the whole flight. ``W`` (int): receding windows of ``W``
        samples, keeping the first ``W // 2``; ``(W, keep)`` sets both. The shift at
        sample ``t`` then uses data at most ``W - 1`` samples ahead
        (:mod:`pmol.limits`).
    solver
        A name in :data:`SOLVERS`: ``"auto"`` (default: ``"ocp"`` from 3,000 samples with
        ``pmol[fast]``, else ``"piqp"``), ``"piqp"`` (no extra package), ``"ocp"``,
        ``"clarabel"`` or ``"osqp"`` (extra ``pmol[qp]``); see :mod:`pmol.limits`.
    solver_options
        Settings of that solver (attribute names of its settings), overriding
        :data:`pmol.limits.DEFAULT_OPTIONS` (or :data:`DEFAULT_OSQP_OPTIONS`).
    start
        The commanded setpoint before the flight (m), where the vehicle rests:
        ``c[-1] = c[-2] = start`` (default ``ref[0]``; a route that jumps at ``t_0``,
        such as a step route, starts from its start point, not its first sample).
    names
        How the fields are named in messages (default ``{"geofence_max":
        "limits.geofence_max", ...}``; the command line passes its options).

    Other Parameters
    ----------------
    geofence_min, geofence_max, max_overshoot : optional
        Output bounds (m, a number or one per axis; :mod:`pmol.limits`): the
        predicted flight ``y = start + P (ref - start + s)`` stays, from ``t_1`` on, inside
        the geofence box (absolute positions, as ``ref``) and within ``max_overshoot`` of
        the range of the route and its start point. With any of them the QP is
        :func:`pmol.limits.solve_tracking_qp` (``G = P``, the same objective),
        over the whole flight (``window`` must be ``None``); the returned shift meets them
        with zero tolerance on that prediction.

    Returns
    -------
    ConstrainedShift

    Raises
    ------
    LimitsInfeasibleError
        (an :class:`~pmol.errors.InputError`) where no setpoint meets the limits, found by
        closed forms before any QP or by LPs when the QP has no solution
        (:mod:`pmol.limits`): it names the scenario field (``limits.max_shift``),
        the axis, the first sample where no setpoint is left, and the smallest feasible
        value of each limit.
    OutputBoundsInfeasibleError
        (an :class:`~pmol.errors.InputError`) where no shift within the setpoint limits keeps
        the predicted flight inside the output bounds (LPs after the QP found no solution,
        :func:`pmol.limits.check_output_bounds`), naming the field, the axis and the
        smallest feasible value of each output bound.
    LearningError
        Where a receding window is too short to stay feasible, or the solver fails.
    OptionalDependencyError
        If the named solver's package is not installed (``pip install "pmol[qp]"``).
    """
    t_start = time.perf_counter()
    lim = options_of(Limits, limits, limit_fields, "constrain_shift")
    P = _check_model(P, dt)
    dt = float(dt)
    ref, s_hat = _checked_route(ref, s_hat)
    bounded = lim.bounded
    if weight_shift is None:
        weight_shift = WEIGHT_OUTPUTS if bounded else WEIGHT_SHIFT
    w = float(weight_shift)
    if not (np.isfinite(w) and w >= 0):
        raise InputError("weight_shift", "a finite number >= 0", weight_shift)
    given = {name: getattr(lim, name) for name in LIMITS}
    limits = lim.setpoint
    N = ref.shape[0]
    length, keep = _check_window(window, N)
    check_solver(solver)
    start = ref[0].copy() if start is None else np.asarray(start, dtype=float).reshape(3)
    if not np.all(np.isfinite(start)):
        raise InputError("start", "a finite point (3,) in m", start.tolist())

    q_hat = setpoint_quantities(ref, s_hat, dt, start)
    stats = Stats()
    box = None
    if bounded:
        box = output_box(ref, start, geofence_min=lim.geofence_min,
                         geofence_max=lim.geofence_max, max_overshoot=lim.max_overshoot,
                         names=names)  # fmt: skip
        if window is not None and length < N:
            raise InputError("window", "None (one QP over the flight) with output bounds", window)
    y_hat = predicted_outputs(P, ref, s_hat, start) if box is not None else None
    inside = box is None or bool(np.all(y_hat[1:] <= box.hi) and np.all(y_hat[1:] >= box.lo))
    if inside and all(np.all(np.abs(q_hat[k]) <= v) for k, v in limits.items()):
        shift = s_hat.copy()
        status = "not needed"
    elif box is not None:
        shift, info_qp = solve_with_outputs(P, ref, s_hat, dt, limits, w, box, start, y_hat,
                                       solver, solver_options)  # fmt: skip
        stats.iterations, stats.solve_time = info_qp.iterations, info_qp.solve_time
        stats.windows, stats.repaired = info_qp.windows, info_qp.repaired
        if info_qp.excess_before_repair is not None:
            stats.excess = info_qp.excess_before_repair
        stats.notes.extend(info_qp.notes)
        stats.solvers.extend(info_qp.solver.split(", ") if info_qp.windows else [])
        status = info_qp.status
    else:
        check_limits(ref, limits, dt, start)  # raises LimitsInfeasibleError, before any QP
        try:
            shift = solve_receding(
                solver, solver_options or {}, P, ref, s_hat, dt, limits, w, length, keep,
                stats, start,
            )  # fmt: skip
        except WindowInfeasible as exc:
            # no solution: the window LPs decide whether the limits admit a setpoint at all
            check_limits(ref, limits, dt, start, exact=True)  # raises LimitsInfeasibleError
            if exc.failure is not None:
                raise LearningError(exc.failure) from None
            if length < N:
                raise LearningError(
                    f"the receding window starting at sample {exc.t0} (t = {exc.t0 * dt:.6g} s) "
                    f"has no feasible solution: windows of {length} samples (keeping {keep}) are "
                    "too short to foresee the limits (the whole flight is feasible); use a "
                    "longer window"
                ) from None
            raise LearningError(
                f"the {solver} solver finds the limits infeasible (status {exc.status!r}) "
                "although a setpoint within them exists (an LP finds one): they leave less room "
                f"than the solver's tolerance; widen the tightest of {sorted(limits)} slightly"
            ) from None
        status = worst_status(stats.statuses)
    q = setpoint_quantities(ref, shift, dt, start)
    if not all(np.all(np.abs(q[k]) <= v) for k, v in limits.items()):  # pragma: no cover
        raise LearningError("internal error: the constrained shift exceeds a limit")
    activity = _activity(limits, q, q_hat)
    info = SolverInfo(
        solver=stats.solver_name(solver),
        status=status,
        iterations=stats.iterations,
        time=time.perf_counter() - t_start,
        solve_time=stats.solve_time,
        objective=shift_objective(P, shift, s_hat, w),
        windows=stats.windows,
        repaired=stats.repaired,
        excess_before_repair=stats.excess if np.isfinite(stats.excess) else None,
        notes=tuple(stats.notes),
        requested=solver,
    )
    return ConstrainedShift(
        shift=shift,
        activity=tuple(activity),
        solver=info,
        cost_unconstrained=tracking_cost(P, ref, s_hat, start),
        cost_constrained=tracking_cost(P, ref, shift, start),
        limits=given,
        outputs=()
        if box is None
        else output_activity(box, y_hat, predicted_outputs(P, ref, shift, start)),
        output_bounds={} if box is None else {k: v.tolist() for k, v in box.given.items()},
        dt=float(dt),
    )


def _checked_route(ref: ArrayLike, s_hat: ArrayLike):
    """The route and the learned shift as finite (N, 3) arrays of one shape."""
    ref = np.asarray(ref, dtype=float)
    s_hat = np.asarray(s_hat, dtype=float)
    if ref.ndim != 2 or ref.shape[1] != 3 or ref.shape[0] < 1:
        raise InputError("ref", "an array of shape (N, 3) with N >= 1", ref.shape)
    if s_hat.shape != ref.shape:
        raise InputError("s_hat", f"an array of shape {ref.shape} (as ref)", s_hat.shape)
    _finite("ref", ref)
    _finite("s_hat", s_hat)
    return ref, s_hat


def _activity(limits: Limits | None, q, q_hat):
    """How each setpoint limit was used, per axis."""
    activity = []
    for name, lim in limits.items():
        for ax in range(3):
            a = np.abs(q[name][:, ax])
            activity.append(
                LimitActivity(
                    limit=name,
                    axis=AXES[ax],
                    bound=lim,
                    active_samples=int(np.sum(a >= lim * (1.0 - ACTIVE_RTOL))),
                    peak_before=float(np.max(np.abs(q_hat[name][:, ax]))),
                    peak_after=float(np.max(a)),
                )
            )
    return activity
