"""RotorPy vehicles under their SE3 controller: the nonlinear truth of a position loop.

Needs the optional package ``rotorpy`` (extra ``pmol[rotorpy]``) to fly; these names
import without it.

Flying
    :func:`fly_rotorpy` (absolute position setpoints held over each sample) gives a
    :class:`RotorPyFlight`; what is flown is a :class:`RotorPySpec` (parameter set,
    overrides, feedforward, wind, aerodynamics, rate, :data:`ENGINES`).
    :class:`HeldSetpointTrajectory` and :func:`setpoint_derivatives` give the setpoint
    as a RotorPy trajectory. The flight stops at :data:`MAX_ERROR`, :data:`MAX_SPEED`,
    :data:`MAX_BODY_RATE` (``DEFAULT_SIM_RATE_HZ`` is the default rate).
The vehicle
    :func:`rotorpy_vehicles` (the parameter sets shipped), :func:`resolve_vehicle`
    (with validated overrides) gives a :class:`VehicleSetup` (parameters, the
    controller's model, SE3 gains, hover rotor speeds); :class:`FastQuad` and
    :class:`FastSE3` are RotorPy's equations (written once, for one vehicle or many).
Linearisations
    :func:`linearize_rotorpy` (about hover, per axis, analytic: a
    :class:`RotorPyLinearModel`) and :func:`linearize_flight` (about a flown trajectory,
    time-varying: a :class:`RotorPyLtv`, by :func:`jacobians_along` on the batched loop
    :class:`BatchLoop`).
"""

from pmol.sim.rotorpy._dynamics import FastQuad, FastSE3
from pmol.sim.rotorpy._engines import ENGINES
from pmol.sim.rotorpy._flight import (
    DEFAULT_SIM_RATE_HZ,
    MAX_BODY_RATE,
    MAX_ERROR,
    MAX_SPEED,
    RotorPyFlight,
    RotorPySpec,
    fly_rotorpy,
)
from pmol.sim.rotorpy._linear import RotorPyLinearModel, linearize_rotorpy, linearize_setup
from pmol.sim.rotorpy._ltv import BatchLoop, RotorPyLtv, jacobians_along, linearize_flight
from pmol.sim.rotorpy._setup import VehicleSetup, resolve_vehicle, rotorpy_vehicles
from pmol.sim.rotorpy._trajectory import HeldSetpointTrajectory, setpoint_derivatives

__all__ = [
    "FastQuad",
    "FastSE3",
    "ENGINES",
    "DEFAULT_SIM_RATE_HZ",
    "MAX_BODY_RATE",
    "MAX_ERROR",
    "MAX_SPEED",
    "RotorPyFlight",
    "RotorPySpec",
    "fly_rotorpy",
    "RotorPyLinearModel",
    "linearize_rotorpy",
    "linearize_setup",
    "BatchLoop",
    "RotorPyLtv",
    "jacobians_along",
    "linearize_flight",
    "VehicleSetup",
    "resolve_vehicle",
    "rotorpy_vehicles",
    "HeldSetpointTrajectory",
    "setpoint_derivatives",
]
