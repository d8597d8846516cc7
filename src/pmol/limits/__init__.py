"""Limits on the commanded setpoint: the banded QP, its solvers, per-sample governing.

* :func:`constrain_shift` (:mod:`pmol.limits.constraints`): the learned shift projected onto
  the limits by a QP, nearest in nominal output;
* :func:`solve_tracking_qp` (:mod:`pmol.limits.tracking`): the same QP with output bounds
  and a norm-optimal ILC objective (one constrained trial update);
* :class:`SetpointGovernor` (:mod:`pmol.limits.governor`): per-sample limits for live flight;
* :data:`SOLVERS` (:mod:`pmol.limits.solve`): the QP solvers by name, default PIQP;
* :func:`check_limits` (:mod:`pmol.limits.diagnose`): infeasible limits, found before any QP;
* :func:`output_box` (:mod:`pmol.limits.outputs`): the geofence and overshoot bounds on the
  predicted flight (``constrain_shift(..., geofence_max=...)``), and
  :class:`OutputBoundsInfeasibleError` (:mod:`pmol.limits.outputs_feasible`) where no shift
  meets them.
"""

from pmol.limits.constraints import (
    ConstrainedShift,
    LimitActivity,
    SolverInfo,
    constrain_shift,
    setpoint_quantities,
)
from pmol.limits.diagnose import LimitsInfeasibleError, check_limits
from pmol.limits.governor import SetpointGovernor
from pmol.limits.outputs import OutputActivity, output_box, predicted_outputs
from pmol.limits.outputs_feasible import OutputBoundsInfeasibleError
from pmol.limits.solve import DEFAULT_SOLVER, SOLVERS
from pmol.limits.tracking import TrackingSolution, solve_tracking_qp

__all__ = [
    "ConstrainedShift",
    "LimitActivity",
    "SolverInfo",
    "constrain_shift",
    "setpoint_quantities",
    "LimitsInfeasibleError",
    "check_limits",
    "SetpointGovernor",
    "OutputActivity",
    "output_box",
    "predicted_outputs",
    "OutputBoundsInfeasibleError",
    "DEFAULT_SOLVER",
    "SOLVERS",
    "TrackingSolution",
    "solve_tracking_qp",
]
