"""What the vehicles really fly: simulators behind one contract.

* :func:`fly`: a vehicle (a linear model, a RotorPy vehicle or any simulator) flown
  along a sampled route with a shift, as a :class:`pmol.Flight`; :func:`flight_on`
  builds the flight of a route from its positions; :func:`simulator_for` says what
  flies a vehicle.
* :class:`Simulator` (the contract: absolute setpoints to measured positions, from rest
  at a start point), :class:`LinearSimulator` (a linear closed loop, :func:`fly_linear`)
  and :class:`RotorPySimulator` (a RotorPy multirotor, :mod:`pmol.sim.rotorpy`);
  :func:`make_simulator` builds one from a scenario's truth (a model or a
  :class:`RotorPySpec`); :class:`SimulationError` when a flight cannot be completed.
* :class:`SteppingSimulator` (the sample-by-sample contract, for live nodes),
  :class:`LinearStepper`, :class:`RotorPyStepper`, :func:`stepper_for`.
* :func:`measure`: the positions a flight's sensors report.
"""

from pmol.sim._backends import (
    LinearSimulator,
    RotorPySimulator,
    SimulationError,
    Simulator,
    make_simulator,
)
from pmol.sim._fly import flight_on, fly, simulator_for
from pmol.sim._linear import fly_linear, measure
from pmol.sim._stepping import LinearStepper, RotorPyStepper, SteppingSimulator, stepper_for
from pmol.sim.rotorpy import RotorPySpec

__all__ = [
    "fly",
    "flight_on",
    "simulator_for",
    "LinearSimulator",
    "RotorPySimulator",
    "SimulationError",
    "Simulator",
    "make_simulator",
    "fly_linear",
    "measure",
    "LinearStepper",
    "RotorPyStepper",
    "SteppingSimulator",
    "stepper_for",
    "RotorPySpec",
]
