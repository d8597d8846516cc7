r"""Bounds on the predicted flight of the transfer: a geofence box and an overshoot bound.

The learned shift ``s`` (m) is added to the route ``r``; from rest at the start point
``r_0`` the target's nominal closed loop ``P`` predicts the flight

.. math::

    y = r_0 + P (r - r_0 + s)

(absolute positions, m; ``y[0] = r_0`` since ``P`` is strictly proper). The output bounds
keep, per axis ``j`` and for every sample ``t >= 1``,

* ``geofence_min[j] <= y_j[t] <= geofence_max[j]`` (absolute positions, m), and
* ``min(r_j, r_0j) - o_j <= y_j[t] <= max(r_j, r_0j) + o_j`` (``max_overshoot``: no axis
  leaves the range of its route, start point included, by more than ``o_j``);

the tighter of the two is used (:func:`output_box`). They enter the limits QP as output
rows (:func:`pmol.limits.tracking.solve_tracking_qp` with ``G = P``): see
:func:`pmol.limits.constraints.constrain_shift`.

Infeasible bounds. The box must contain the start point (the vehicle rests there) and be
non-empty: checked in closed form (:func:`output_box`). Whether a shift within the
setpoint limits keeps the predicted flight inside is a linear program on the banded
structure of :class:`~pmol.limits.problem.BandedQP` (the shift and the model's states as
variables, ``O(N)`` non-zeros), solved by PIQP (HiGHS where PIQP is undecided) per
independent axis group, after the QP found no solution
(:func:`~pmol.limits.outputs_feasible.check_output_bounds`); where it has no solution,
LPs with one bound as a variable give its smallest feasible value (the others unchanged), and
:class:`~pmol.limits.outputs_feasible.OutputBoundsInfeasibleError` names the field, the
axis and those values (:mod:`pmol.limits.outputs_feasible`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, LearningError
from pmol.limits.problem import ACTIVE_RTOL, AXES, UNIT
from pmol.lti import DiscreteSS

__all__ = [
    "OUTPUT_FIELDS",
    "OutputBox",
    "OutputActivity",
    "output_box",
    "predicted_outputs",
    "output_activity",
    "solve_with_outputs",
]

#: the output bounds, as the scenario's ``[limits]`` fields are named
OUTPUT_FIELDS = ("geofence_min", "geofence_max", "max_overshoot")


def _names(names: Mapping[str, str] | None) -> dict[str, str]:
    out = {k: f"limits.{k}" for k in (*OUTPUT_FIELDS, *UNIT)}
    out.update(names or {})
    return out


def _per_axis(where: str, value: ArrayLike | None, *, positive: bool) -> NDArray | None:
    if value is None:
        return None
    try:
        a = np.broadcast_to(np.asarray(value, dtype=float), (3,)).astype(float)
    except (TypeError, ValueError):
        raise InputError(where, "a number or 3 numbers (x, y, z) in m", value) from None
    if np.any(np.isnan(a)) or (positive and np.any(a <= 0)):
        what = "numbers > 0 in m (inf: none)" if positive else "positions in m (+-inf: open)"
        raise InputError(where, what, np.asarray(value).tolist())
    return a


@dataclass(frozen=True)
class OutputBox:
    """The per-axis bounds ``lo <= y <= hi`` on the predicted flight (absolute, m).

    ``lo_from``/``hi_from`` name, per axis, the field that sets that side (``None``: open);
    ``given`` holds the fields as given (``(3,)`` arrays), ``route_range`` the route's
    range with its start point ``(2, 3)``.
    """

    lo: NDArray[np.float64]
    hi: NDArray[np.float64]
    lo_from: tuple[str | None, ...]
    hi_from: tuple[str | None, ...]
    given: dict[str, NDArray[np.float64]]
    route_range: NDArray[np.float64]
    names: dict[str, str]

    @property
    def any(self) -> bool:
        """Whether any side of any axis is bounded."""
        return bool(np.any(np.isfinite(self.lo)) or np.any(np.isfinite(self.hi)))

    def side_bounds(self, skip: str | None = None) -> tuple[NDArray, NDArray]:
        """``(lo, hi)`` ``(3,)`` from every given field except ``skip``."""
        lo, hi = np.full(3, -np.inf), np.full(3, np.inf)
        g = self.given
        if "geofence_min" in g and skip != "geofence_min":
            lo = np.maximum(lo, g["geofence_min"])
        if "geofence_max" in g and skip != "geofence_max":
            hi = np.minimum(hi, g["geofence_max"])
        if "max_overshoot" in g and skip != "max_overshoot":
            lo = np.maximum(lo, self.route_range[0] - g["max_overshoot"])
            hi = np.minimum(hi, self.route_range[1] + g["max_overshoot"])
        return lo, hi


def output_box(
    ref: ArrayLike,
    start: ArrayLike | None = None,
    *,
    geofence_min: ArrayLike | None = None,
    geofence_max: ArrayLike | None = None,
    max_overshoot: ArrayLike | None = None,
    names: Mapping[str, str] | None = None,
) -> OutputBox:
    """The bounds on the predicted flight of the route ``ref`` ``(N, 3)`` from ``start``.

    Parameters
    ----------
    ref
        Route ``(N, 3)``, absolute (m).
    start
        The start point (m, default ``ref[0]``): the vehicle rests there, so the box must
        contain it.
    geofence_min, geofence_max
        Per-axis position bounds (m; a number or 3; ``-inf``/``inf``: open side).
    max_overshoot
        Per-axis bound (m, > 0) on how far the flight may leave the route's range.
    names
        How the fields are named in messages (default ``limits.geofence_max`` ...).

    Raises
    ------
    InputError
        Naming the field: a NaN, a box that is empty on an axis, or one without the start.
    """
    nm = _names(names)
    r = np.asarray(ref, dtype=float)
    r0 = r[0] if start is None else np.asarray(start, dtype=float).reshape(3)
    given = {}
    for k, v, pos in (("geofence_min", geofence_min, False), ("geofence_max", geofence_max, False),
                      ("max_overshoot", max_overshoot, True)):  # fmt: skip
        a = _per_axis(nm[k], v, positive=pos)
        if a is not None:
            given[k] = a
    both = np.vstack([r, r0[None, :]])
    rng = np.vstack([both.min(axis=0), both.max(axis=0)])
    box = OutputBox(np.zeros(3), np.zeros(3), (), (), given, rng, nm)
    lo, hi = box.side_bounds()
    lo_from, hi_from = [], []
    for j in range(3):
        lf = hf = None
        if "geofence_min" in given and given["geofence_min"][j] == lo[j] and np.isfinite(lo[j]):
            lf = "geofence_min"
        elif "max_overshoot" in given and np.isfinite(lo[j]):
            lf = "max_overshoot"
        if "geofence_max" in given and given["geofence_max"][j] == hi[j] and np.isfinite(hi[j]):
            hf = "geofence_max"
        elif "max_overshoot" in given and np.isfinite(hi[j]):
            hf = "max_overshoot"
        lo_from.append(lf)
        hi_from.append(hf)
    box = OutputBox(lo, hi, tuple(lo_from), tuple(hi_from), given, rng, nm)
    for j in range(3):
        if lo[j] > hi[j]:
            raise InputError(
                nm[hi_from[j] or "geofence_max"],
                f"a box that is not empty on axis {AXES[j]} (with {nm[lo_from[j]]})",
                f"[{lo[j]:.6g}, {hi[j]:.6g}] m",
            )
    for j in range(3):
        for side, bound, frm, bad in (("max", hi[j], hi_from[j], r0[j] > hi[j]),
                                      ("min", lo[j], lo_from[j], r0[j] < lo[j])):  # fmt: skip
            if bad:
                raise InputError(
                    nm[frm],
                    f"a box that contains the start point on axis {AXES[j]} (the vehicle "
                    f"rests there before the flight): a {side} {'>=' if side == 'max' else '<='}"
                    f" {r0[j]:.6g} m",
                    f"{bound:.6g} m",
                )
    return box


def predicted_outputs(
    P: DiscreteSS, ref: ArrayLike, shift: ArrayLike, start: ArrayLike | None = None
) -> NDArray[np.float64]:
    """``y = r_0 + P (r - r_0 + s)`` ``(N, 3)``: the nominal flight from rest at ``r_0`` (m)."""
    r = np.asarray(ref, dtype=float)
    r0 = r[0] if start is None else np.asarray(start, dtype=float).reshape(3)
    return r0 + P.run(r - r0 + np.asarray(shift, dtype=float))


@dataclass(frozen=True)
class OutputActivity:
    """How one side of the output box was used on one axis.

    Attributes
    ----------
    bound
        ``"y_max"`` or ``"y_min"``.
    field
        The field that sets it (``"geofence_max"``, ``"max_overshoot"``, ...).
    axis
        ``"x"``, ``"y"`` or ``"z"``.
    value
        The bound (absolute position, m).
    active_samples
        Samples ``t >= 1`` where the prediction with the returned shift is within
        :data:`~pmol.limits.problem.ACTIVE_RTOL` (relative, of ``max(|value|, 1 m)``) of it.
    peak_before, peak_after
        The predicted extreme (max for ``y_max``, min for ``y_min``, m) with the learned
        shift and with the returned one.
    """

    bound: str
    field: str
    axis: str
    value: float
    active_samples: int
    peak_before: float
    peak_after: float

    @property
    def excess_after(self) -> float:
        """How far the returned shift's prediction goes beyond the bound (m, <= 0: inside)."""
        return (self.peak_after - self.value) * (1.0 if self.bound == "y_max" else -1.0)


def output_activity(box: OutputBox, y_before: NDArray, y_after: NDArray) -> tuple:
    """One :class:`OutputActivity` per bounded side and axis (predictions ``(N, 3)``, m)."""
    out = []
    for j in range(3):
        for name, b, frm, sign in (("y_max", box.hi[j], box.hi_from[j], 1.0),
                                   ("y_min", box.lo[j], box.lo_from[j], -1.0)):  # fmt: skip
            if not np.isfinite(b):
                continue
            ya, yb = y_after[1:, j], y_before[1:, j]
            gap = sign * (b - ya)
            n = int(np.sum(gap <= ACTIVE_RTOL * max(abs(b), 1.0)))
            pick = np.max if sign > 0 else np.min
            out.append(OutputActivity(name, frm, AXES[j], float(b), n, float(pick(yb)),
                                      float(pick(ya))))  # fmt: skip
    return tuple(out)


def solve_with_outputs(P, ref, s_hat, dt, limits, w, box: OutputBox, start, y_hat, solver, options):
    """The limits QP with output rows: the same objective, by the tracking QP (``G = P``)."""
    from pmol.limits.diagnose import check_limits
    from pmol.limits.tracking import solve_tracking_qp

    if "max_shift" in limits and len(limits) > 1:
        check_limits(ref, limits, dt, start)  # raises LimitsInfeasibleError, before any QP
    N = ref.shape[0]
    y_free = predicted_outputs(P, ref, np.zeros_like(ref), start)
    y_min = np.broadcast_to(box.lo, (N, 3)).copy()
    y_max = np.broadcast_to(box.hi, (N, 3)).copy()
    y_min[0], y_max[0] = -np.inf, np.inf  # y[0] = start: no shift moves it
    try:
        sol = solve_tracking_qp(
            P, y_hat, dt, y0=y_free, s_prev=s_hat, rho=w, lam=0.0, ref=ref, start=start,
            y_min=y_min, y_max=y_max, solver=solver, solver_options=options, **limits,
        )  # fmt: skip
    except (InputError, LearningError) as exc:
        if isinstance(exc, InputError) and not exc.where.startswith("y_min"):
            raise
        # no solution: LPs decide whether a shift within the bounds exists at all
        from pmol.limits.outputs_feasible import check_output_bounds

        check_output_bounds(P, ref, dt, limits, box, start)  # raises, naming the field
        raise LearningError(
            f"the {solver} solver finds no shift within the output bounds although one exists "
            f"(an LP finds one; {exc}): they leave less room than the solver's tolerance; "
            f"widen {', '.join(box.names[k] for k in box.given)} slightly"
        ) from None
    return sol.shift, sol.solver
