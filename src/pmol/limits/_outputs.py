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
rows (:func:`pmol.limits.solve_tracking_qp` with ``G = P``): see
:func:`pmol.limits.constrain_shift`.

Infeasible bounds. The box must contain the start point (the vehicle rests there) and be
non-empty: checked in closed form (:func:`output_box`). Whether a shift within the
setpoint limits keeps the predicted flight inside is a linear program on the banded
structure of :class:`~pmol.limits.BandedQP` (the shift and the model's states as
variables, ``O(N)`` non-zeros), solved by PIQP (HiGHS where PIQP is undecided) per
independent axis group, after the QP found no solution
(:func:`~pmol.limits.check_output_bounds`); where it has no solution,
LPs with one bound as a variable give its smallest feasible value (the others unchanged), and
:class:`~pmol.limits.OutputBoundsInfeasibleError` names the field, the
axis and those values (:mod:`pmol.limits`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import sparse

from pmol.errors import InputError, LearningError
from pmol.limits._feasible import solve_lp
from pmol.limits._problem import ACTIVE_RTOL, UNIT, BandedQP
from pmol.limits._result import OutputActivity
from pmol.lti import DiscreteSS
from pmol.validate import AXES, empty_axes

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
    empty = empty_axes(lo, hi)
    if empty.size:
        j = int(empty[0])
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
    from pmol.limits._diagnose import check_limits
    from pmol.limits._tracking import solve_tracking_qp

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

        check_output_bounds(P, ref, dt, limits, box, start)  # raises, naming the field
        raise LearningError(
            f"the {solver} solver finds no shift within the output bounds although one exists "
            f"(an LP finds one; {exc}): they leave less room than the solver's tolerance; "
            f"widen {', '.join(box.names[k] for k in box.given)} slightly"
        ) from None
    return sol.shift, sol.solver


# -- where no shift meets the bounds -----------------------------------------------------
class OutputBoundsInfeasibleError(InputError):
    """No shift within the setpoint limits keeps the predicted flight inside the output box.

    Attributes
    ----------
    field
        The field named (``"geofence_max"``, ``"geofence_min"`` or ``"max_overshoot"``).
    axis
        The axis (``"x"``, ``"y"``, ``"z"``).
    smallest
        ``{field: value or None}``: per given field on that axis, the feasible value closest
        to the given one (the smallest ``geofence_max`` or ``max_overshoot``, the largest
        ``geofence_min``), the others unchanged; ``None``: that field alone does not suffice.
    """

    def __init__(self, where, expected, found, hint, field, axis, smallest):
        self.field, self.axis, self.smallest = field, axis, dict(smallest)
        super().__init__(where, expected, found, hint=hint)


def _round(value: float, up: bool) -> float:
    """``value`` rounded to 4 significant digits, up or down (so the value shown is feasible)."""
    if value == 0 or not math.isfinite(value):
        return value
    e = math.floor(math.log10(abs(value))) - 3
    f = value / 10.0**e
    return (math.ceil(f - 1e-6) if up else math.floor(f + 1e-6)) * 10.0**e


class _GroupLP:
    """The LPs of one independent axis group: setpoint limits and the output rows."""

    def __init__(self, P, sub, axes, ref, start, dt, limits):
        N = ref.shape[0]
        self.axes = axes
        self.qp = qp = BandedQP(sub, N, dt=dt, limits=limits, input_weight=np.zeros(len(axes)))
        ra = ref[:, axes]
        st = start[axes]
        data = qp.vectors(x0=np.zeros(sub.n_states), centre=np.zeros((N, len(axes))),
                          c_known=ra, cp=np.vstack([st, st]))  # fmt: skip
        self.eq = (qp.E.tocsr(), data.e)
        self.F, self.flo, self.fhi = qp.F.tocsr(), data.lo, data.hi
        self.base = predicted_outputs(P, ref, np.zeros_like(ref), start)[:, axes]  # y with s = 0
        Y = qp.Y.tocsr()
        self.Yj = [Y[np.arange(1, N) * sub.n_outputs + i] for i in range(len(axes))]

    def solve(self, lo: NDArray, hi: NDArray, free: tuple[int, str, float] | None = None):
        """Feasible (``0.0``) or the optimum of the free bound; ``None`` if infeasible.

        ``lo``/``hi``: ``(na,)`` fixed output bounds per channel of the group.
        ``free = (i, kind, ref_value)``: kind ``"hi"`` minimises ``t`` with ``y_i <= t``,
        ``"lo"`` maximises ``t`` with ``y_i >= t``, ``"band"`` minimises ``o >= 0`` with
        ``lo_r - o <= y_i <= hi_r + o`` (``ref_value = (lo_r, hi_r)``).
        """
        nz = self.qp.n_variables
        extra = 0 if free is None else 1
        rows, rhs = [], []

        def add(M, b, tcoef=0.0):
            keep = np.isfinite(b)
            if not keep.any():
                return
            M = M[keep]
            if extra:
                M = sparse.hstack([M, np.full((M.shape[0], 1), tcoef)], format="csr")
            rows.append(M)
            rhs.append(b[keep])

        add(self.F, self.fhi)
        add(-self.F, -self.flo)
        for i, Y in enumerate(self.Yj):
            b = self.base[1:, i]
            add(Y, hi[i] - b)
            add(-Y, b - lo[i])
            if free is not None and free[0] == i:
                kind, val = free[1], free[2]
                if kind == "hi":
                    add(Y, -b, -1.0)
                elif kind == "lo":
                    add(-Y, b, 1.0)
                else:
                    add(Y, val[1] - b, -1.0)
                    add(-Y, b - val[0], -1.0)
        E, e = self.eq
        if extra:
            E = sparse.hstack([E, sparse.csr_matrix((E.shape[0], 1))], format="csr")
        cost = np.zeros(nz + extra)
        lb = np.full(nz + extra, -np.inf)
        if free is not None:
            cost[-1] = -1.0 if free[1] == "lo" else 1.0
            if free[1] == "band":
                lb[-1] = 0.0
        A = sparse.vstack(rows, format="csr") if rows else sparse.csr_matrix((0, nz + extra))
        b = np.concatenate(rhs) if rows else np.zeros(0)
        x = solve_lp(cost, A, b, (lb, np.full(lb.size, np.inf)), E, e, interior_first=True)
        if x is None:
            return None
        return 0.0 if free is None else float(x[-1])


def check_output_bounds(
    P: DiscreteSS,
    ref: ArrayLike,
    dt: float,
    limits: Mapping[str, float],
    box: OutputBox,
    start: ArrayLike | None = None,
) -> None:
    """Raise :class:`OutputBoundsInfeasibleError` if no shift within ``limits`` meets ``box``.

    Parameters
    ----------
    P
        The target's nominal closed loop (3 inputs, 3 outputs, ``D = 0``, period ``dt``).
    ref
        Route ``(N, 3)``, absolute (m).
    dt
        Sample period (s).
    limits
        The setpoint limits (``{"max_shift": ..., ...}``, any subset), assumed feasible on
        their own (:func:`pmol.limits.check_limits`).
    box
        The output bounds (:func:`output_box`).
    start
        The start point (default ``ref[0]``).
    """
    from pmol.limits._receding import axis_groups

    r = np.asarray(ref, dtype=float)
    r0 = r[0].copy() if start is None else np.asarray(start, dtype=float).reshape(3)
    if not box.any:
        return
    for axes, sub in axis_groups(P):
        bounded = [
            i for i, j in enumerate(axes) if np.isfinite(box.lo[j]) or np.isfinite(box.hi[j])
        ]
        if not bounded:
            continue
        lp = _GroupLP(P, sub, axes, r, r0, float(dt), limits)
        lo, hi = box.lo[axes], box.hi[axes]
        if lp.solve(lo, hi) is not None:
            continue
        _raise(lp, box, axes, lo, hi, limits)


def _raise(lp: _GroupLP, box: OutputBox, axes, lo, hi, limits) -> None:
    """The infeasible group's message: which side, which field, the smallest values."""
    nm = box.names
    n = len(axes)
    target = None
    for i in range(n):  # the first axis whose one side alone already fails
        only = np.arange(n) == i
        if np.isfinite(hi[i]) and lp.solve(np.full(n, -np.inf), np.where(only, hi, np.inf)) is None:
            target = (i, "hi")
            break
        if np.isfinite(lo[i]) and lp.solve(np.where(only, lo, -np.inf), np.full(n, np.inf)) is None:
            target = (i, "lo")
            break
    if target is None:  # both sides together: name the upper one of the first bounded axis
        i = next(k for k in range(n) if np.isfinite(hi[k]) or np.isfinite(lo[k]))
        target = (i, "hi" if np.isfinite(hi[i]) else "lo")
    i, side = target
    j = axes[i]
    field = box.hi_from[j] if side == "hi" else box.lo_from[j]
    r0 = lp.base[0, i]
    smallest: dict[str, float | None] = {}
    parts = []
    for name in OUTPUT_FIELDS:
        if name not in box.given or not np.isfinite(box.given[name][j]):
            continue
        lo_o, hi_o = box.side_bounds(skip=name)
        lo_g, hi_g = lo_o[axes], hi_o[axes]
        if name == "geofence_max":
            v = lp.solve(lo_g, hi_g, (i, "hi", 0.0))
            v = None if v is None else _round(max(v, r0), up=True)
            text = f">= {v:.4g} m"
        elif name == "geofence_min":
            v = lp.solve(lo_g, hi_g, (i, "lo", 0.0))
            v = None if v is None else _round(min(v, r0), up=False)
            text = f"<= {v:.4g} m" if v is not None else ""
        else:
            rr = box.route_range[:, j]
            v = lp.solve(lo_g, hi_g, (i, "band", (rr[0], rr[1])))
            v = None if v is None else _round(max(v, 1e-12), up=True)
            text = f">= {v:.4g} m"
        smallest[name] = v
        parts.append(
            f"no {nm[name]} alone suffices" if v is None else f"{nm[name]} on {AXES[j]} {text}"
        )
    with_ = (
        ", ".join(f"{nm[k]} = {v:g} {UNIT[k]}" for k, v in limits.items()) or "no setpoint limit"
    )
    given = box.given[field]
    raise OutputBoundsInfeasibleError(
        nm[field],
        f"a bound that the predicted flight on axis {AXES[j]} (target's nominal model, from rest "
        f"at the start point) can keep with {with_}",
        [float(x) for x in given],
        "smallest feasible values, one at a time: " + ", ".join(parts),
        field,
        AXES[j],
        smallest,
    )
