"""Limits on the commanded setpoint: one banded QP, one solve path, per-sample governing.

Shifts within limits (:class:`Limits`: the fields of ``[limits]``)
    :func:`constrain_shift` (the learned shift projected onto the limits by a QP,
    nearest in nominal output) gives a :class:`ConstrainedShift` (with its
    :class:`LimitActivity`, :class:`OutputActivity` and :class:`SolverInfo`);
    :func:`setpoint_quantities` (the shift, speed and acceleration of a commanded setpoint).
Constrained trial updates
    :func:`solve_tracking_qp` (the same QP with output bounds and a norm-optimal ILC
    objective; :class:`TrackingOptions`) gives a :class:`TrackingSolution`;
    :func:`tracking_objective`.
Output bounds
    :func:`output_box` (the geofence and overshoot bounds on the predicted flight,
    an :class:`OutputBox`), :func:`predicted_outputs`; :class:`OutputBoundsInfeasibleError`
    where no shift meets them.
Infeasible limits
    :func:`check_limits` (found before any QP, closed forms and one feasibility LP) and
    :class:`LimitsInfeasibleError`; :func:`smallest_limits` (the smallest feasible values).
The QP
    :class:`BandedQP` (the one problem builder), :data:`SOLVERS` (the solvers by name,
    :data:`DEFAULT_SOLVER` ``"auto"``: ocp from :data:`AUTO_OCP_SAMPLES` samples with
    numba, else PIQP; an adapter takes a :class:`QPData` and returns a :class:`QPResult`)
    and :func:`make_solver`; :func:`tracking_cost`, :func:`shift_objective`,
    :data:`ACTIVE_RTOL`, :func:`check_limit_value`.
The O(N) solver (``solver="ocp"``)
    :class:`StageQP` (the QP in its optimal-control form), :func:`solve_stage_qp` (a
    stage-wise interior point, Riccati recursion; :data:`OCP_OPTIONS`): status, ``u``,
    ``x``, iterations, time and objective (a solver's record, like :class:`QPResult`).
The vehicle's envelope (what the flight a shift produces may ask of it)
    :class:`FlightEnvelope` (speed, acceleration, tilt, lead, the shift's rates), the
    presets :data:`AIRFRAMES` (:func:`airframe_envelope`), :func:`envelope_from_parameters`
    (PX4 / ArduPilot parameters), :func:`envelope_bounds`, :data:`G_ACCEL`.
The physics guard (the flight a shift produces, checked and repaired)
    :func:`check_flight` (a :class:`FlightCheck`: speed, acceleration, tilt, lead, the
    shift's rates, the geofence, on the predicted flight, with the model's uncertainty
    band), :func:`repair_shift` (the constrained optimum, a :class:`FlightRepair`),
    :func:`flight_quantities`, :func:`flight_channels` (the model augmented with the
    envelope's channels, for the limits QP); :func:`envelope_of` (an envelope from a name,
    a table or parameters).
Live flight
    :class:`SetpointGovernor` (per-sample limits).
"""

from pmol.limits._constraints import constrain_shift
from pmol.limits._diagnose import LimitsInfeasibleError, check_limits
from pmol.limits._envelope import (
    AIRFRAMES,
    G_ACCEL,
    FlightEnvelope,
    airframe_envelope,
    envelope_bounds,
    envelope_from_parameters,
    envelope_of,
)
from pmol.limits._feasible import smallest_limits
from pmol.limits._flight import (
    FlightCheck,
    FlightRepair,
    check_flight,
    flight_channels,
    flight_quantities,
    repair_shift,
)
from pmol.limits._governor import SetpointGovernor
from pmol.limits._ocp import OCP_OPTIONS, StageQP, solve_stage_qp
from pmol.limits._outputs import (
    OutputBoundsInfeasibleError,
    OutputBox,
    output_box,
    predicted_outputs,
)
from pmol.limits._problem import (
    ACTIVE_RTOL,
    BandedQP,
    Limits,
    QPData,
    check_limit_value,
    setpoint_quantities,
    shift_objective,
    tracking_cost,
)
from pmol.limits._result import ConstrainedShift, OutputActivity
from pmol.limits._solve import (
    AUTO_OCP_SAMPLES,
    DEFAULT_OSQP_OPTIONS,
    DEFAULT_SOLVER,
    SOLVERS,
    QPResult,
    make_solver,
)
from pmol.limits._tracking import (
    TrackingOptions,
    TrackingSolution,
    solve_tracking_qp,
    tracking_objective,
)

__all__ = [
    "constrain_shift",
    "LimitsInfeasibleError",
    "check_limits",
    "AIRFRAMES",
    "G_ACCEL",
    "FlightEnvelope",
    "airframe_envelope",
    "envelope_bounds",
    "envelope_from_parameters",
    "envelope_of",
    "smallest_limits",
    "FlightCheck",
    "FlightRepair",
    "check_flight",
    "flight_channels",
    "flight_quantities",
    "repair_shift",
    "SetpointGovernor",
    "OutputBoundsInfeasibleError",
    "OutputBox",
    "output_box",
    "predicted_outputs",
    "ACTIVE_RTOL",
    "BandedQP",
    "Limits",
    "QPData",
    "check_limit_value",
    "setpoint_quantities",
    "shift_objective",
    "tracking_cost",
    "OCP_OPTIONS",
    "StageQP",
    "solve_stage_qp",
    "ConstrainedShift",
    "OutputActivity",
    "DEFAULT_OSQP_OPTIONS",
    "DEFAULT_SOLVER",
    "AUTO_OCP_SAMPLES",
    "QPResult",
    "SOLVERS",
    "make_solver",
    "TrackingOptions",
    "TrackingSolution",
    "solve_tracking_qp",
    "tracking_objective",
]
