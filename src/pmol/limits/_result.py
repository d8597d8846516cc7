"""What :func:`pmol.limits.constrain_shift` returns: the shift and its activity.

:class:`ConstrainedShift` (the shift, the limits, which were active where, the
solver's report :class:`SolverInfo`), with one :class:`LimitActivity` per limit and
axis and, with output bounds, one :class:`~pmol.limits.OutputActivity` per
bound and axis.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError
from pmol.results import frame, safe_figure, series_figure

#: how far (m) a predicted output may go beyond its bound and still count as within
OUTPUT_SLACK = 1e-6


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
        :data:`~pmol.limits.ACTIVE_RTOL` (relative, of ``max(|value|, 1 m)``) of it.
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


@dataclass(frozen=True)
class LimitActivity:
    """How one limit on one axis was used.

    Attributes
    ----------
    limit
        ``"max_shift"``, ``"max_speed"`` or ``"max_accel"``.
    axis
        ``"x"``, ``"y"`` or ``"z"``.
    bound
        The limit (m, m/s or m/s^2).
    active_samples
        Samples where the constrained quantity of the result is within
        :data:`ACTIVE_RTOL` (relative) of the bound.
    peak_before
        Largest ``|quantity|`` with ``s_hat`` (same unit as ``bound``).
    peak_after
        Largest ``|quantity|`` with the returned shift (never above ``bound``).
    """

    limit: str
    axis: str
    bound: float
    active_samples: int
    peak_before: float
    peak_after: float


@dataclass(frozen=True)
class SolverInfo:
    """What the solver did.

    Attributes
    ----------
    solver
        The solver that ran (a key of :data:`SOLVERS`; the one ``"auto"`` picked, e.g.
        ``"ocp"`` or ``"piqp"``; several joined by ``", "`` where windows differed).
    requested
        The solver the caller named (e.g. ``"auto"``).
    status
        The solver's status of the main solve (the worst over the windows), or
        ``"not needed"`` when ``s_hat`` already met every limit.
    iterations
        Solver iterations, summed over the QPs solved, repair solves included.
    time
        Wall time of the whole call (s), set-up and checks included.
    solve_time
        Time spent inside the solver (s), summed over the QPs.
    objective
        The QP objective of the returned shift (m^2), see :func:`shift_objective`.
    windows
        Number of QPs solved: windows times independent axis groups (a decoupled
        closed loop is solved axis by axis: 3 for the whole horizon).
    repaired
        QPs whose solution needed the feasibility repair (:mod:`pmol.limits`).
    excess_before_repair
        The largest violation of a bound by a solver's result before any repair, relative
        to the bound (``<= 0``: none; ``None`` where nothing was solved).
    notes
        Anything worth knowing.
    """

    solver: str
    status: str
    iterations: int
    time: float
    solve_time: float
    objective: float
    windows: int
    repaired: int
    excess_before_repair: float | None = None
    notes: tuple[str, ...] = ()
    requested: str = ""


def activity_columns(rows) -> dict[str, list]:
    """Rows of activity records (dataclasses) as columns of a table, one row each."""
    dicts = [r.__dict__ for r in rows]
    return {k: [d[k] for d in dicts] for k in (dicts[0] if dicts else {})}


@dataclass(frozen=True)
class ConstrainedShift:
    """A shift that keeps the commanded setpoint within its limits.

    Attributes
    ----------
    shift : ndarray, shape (N, 3)
        The shift (m) to add to the route.
    activity : tuple of LimitActivity
        One entry per given limit and axis.
    solver : SolverInfo
        Solver statistics.
    cost_unconstrained, cost_constrained
        Nominal tracking cost (m^2, :func:`tracking_cost`) with ``s_hat`` and with
        ``shift``.
    limits : dict
        The limits used (``None`` where not given).
    outputs : tuple of OutputActivity
        One entry per bounded side and axis of the output box (geofence, overshoot).
    output_bounds : dict
        The output bounds given, ``{"geofence_max": [x, y, z], ...}`` (m).
    """

    shift: NDArray[np.float64]
    activity: tuple[LimitActivity, ...]
    solver: SolverInfo
    cost_unconstrained: float
    cost_constrained: float
    limits: dict[str, float | None] = field(default_factory=dict)
    outputs: tuple[OutputActivity, ...] = ()
    output_bounds: dict[str, list[float]] = field(default_factory=dict)
    dt: float | None = None

    @property
    def warnings(self) -> tuple[str, ...]:
        """The solver's notes, an inaccurate solve, and output bounds the prediction
        still leaves (by more than :data:`OUTPUT_SLACK` m)."""
        out = list(self.solver.notes)
        if "inaccurate" in str(self.solver.status):
            out.append(
                f"the limits QP ended {self.solver.status!r}: the limits are met on the "
                "setpoint (repaired), the shift may be short of optimal"
            )
        out += [
            f"the predicted {a.axis} goes {a.excess_after:.3g} m beyond {a.field} {a.value:.4g} m"
            for a in self.outputs
            if a.excess_after > OUTPUT_SLACK
        ]
        return tuple(out)

    @property
    def ok(self) -> bool:
        """True when the predicted flight stays within every output bound (the setpoint
        limits always hold: the solver's result is checked and repaired)."""
        return all(a.excess_after <= OUTPUT_SLACK for a in self.outputs)

    @property
    def message(self) -> str:
        """One line: the solver, the active samples and the nominal tracking cost."""
        head = "shift within its limits" if self.ok else "output bounds not met"
        return (
            f"{head}: {self.solver.solver} {self.solver.status}, {self.active_samples} active "
            f"limit samples, {self.output_active_samples} active output-bound samples, nominal "
            f"tracking cost {self.cost_unconstrained:.3g} -> {self.cost_constrained:.3g} m^2"
        )

    def plot(self):
        """The constrained shift per axis."""
        t = np.arange(self.shift.shape[0]) * (self.dt or 1.0)
        return safe_figure(
            lambda: series_figure(t, {"shift": self.shift}, title=self.message),
            "the constrained shift",
        )

    @property
    def output_active_samples(self) -> int:
        """Output-bound-axis-samples active, summed."""
        return sum(a.active_samples for a in self.outputs)

    def activity_of(self, limit: str, axis: str) -> LimitActivity:
        """The :class:`LimitActivity` of ``limit`` on ``axis``."""
        for a in self.activity:
            if a.limit == limit and a.axis == axis:
                return a
        raise InputError("limit", f"one of the given limits {sorted(self.limits)}", limit)

    @property
    def active_samples(self) -> int:
        """Limit-axis-samples active, summed."""
        return sum(a.active_samples for a in self.activity)

    def to_frame(self):
        """The activity as a pandas DataFrame (one row per limit and axis).

        Raises
        ------
        OptionalDependencyError
            If pandas is not installed (extra ``pmol[frame]``).
        """
        attrs = {
            "status": self.solver.status,
            "cost_unconstrained": self.cost_unconstrained,
            "cost_constrained": self.cost_constrained,
        }
        return frame(activity_columns(self.activity), attrs=attrs, what="ConstrainedShift.to_frame")
