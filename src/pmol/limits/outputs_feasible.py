"""Whether a shift within the setpoint limits can keep the predicted flight in its output box.

The LPs of :mod:`pmol.limits.outputs` (see its docstring): per independent axis group, the
shift and the model's states as variables on the banded structure of
:class:`~pmol.limits.problem.BandedQP`; feasibility, then, where there is none, which side
of which axis fails and the smallest feasible value of each output bound, one at a time.
Run after the limits QP found no solution.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import sparse

from pmol.errors import InputError
from pmol.limits.outputs import OUTPUT_FIELDS, OutputBox, predicted_outputs
from pmol.limits.problem import AXES, UNIT, BandedQP
from pmol.lti import DiscreteSS

__all__ = ["OutputBoundsInfeasibleError", "check_output_bounds"]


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


def _lp(cost, A, b, E, e, lb) -> NDArray | None:
    """``min cost' x`` s.t. ``A x <= b``, ``E x = e``, ``x >= lb``: the solution or ``None``.

    PIQP first (the limits layer's solver, sparse). Measured on a whole infeasible-geofence
    diagnosis (feasibility, the side, the smallest value): 0.15 s with PIQP against 1.3 s
    with HiGHS alone at 2,101 samples decoupled, 0.46 s against 1.5 s coupled; at 12,101
    samples 0.8 s against 12.8 s decoupled, 29 s against 157 s coupled. HiGHS (dual
    simplex) decides where PIQP reports neither a solution nor primal infeasibility.
    """
    import piqp

    n = cost.size
    solver = piqp.SparseSolver()
    solver.settings.eps_abs = solver.settings.eps_rel = 1e-9
    solver.settings.max_iter = 200
    rows = A.shape[0] > 0
    solver.setup(
        sparse.csc_matrix((n, n)), cost, E.tocsc(), e, A.tocsc() if rows else None,
        np.full(A.shape[0], -np.inf) if rows else None, b if rows else None,
        lb, np.full(n, np.inf),
    )  # fmt: skip
    status = str(solver.solve()).split(".")[-1]
    if status == "PIQP_SOLVED":
        x = np.array(solver.result.x, dtype=float)
        if np.all(np.isfinite(x)):
            return x
    if status == "PIQP_PRIMAL_INFEASIBLE":
        return None
    from scipy.optimize import linprog

    bounds = [(None if np.isinf(v) else v, None) for v in lb]
    res = linprog(cost, A_ub=A, b_ub=b, A_eq=E, b_eq=e, bounds=bounds, method="highs")
    return res.x if res.status == 0 else None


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
        x = _lp(cost, A, b, E, e, lb)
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
        their own (:func:`pmol.limits.diagnose.check_limits`).
    box
        The output bounds (:func:`output_box`).
    start
        The start point (default ``ref[0]``).
    """
    from pmol.limits.receding import axis_groups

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
