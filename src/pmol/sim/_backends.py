"""What a scenario's vehicles really fly: the plug-in contract and its two backends.

A :class:`Simulator` turns absolute position setpoints ``(N, 3)`` (m, held over
each sample) into the positions ``(N, 3)`` measured at the sample times, from rest
at a start point. :class:`LinearSimulator` flies a linear closed loop;
:class:`RotorPySimulator` flies a RotorPy multirotor under its SE3 controller.

In a scenario, ``[truth.vehicles.NAME]`` is either a linear model (x, y, z,
coupling, as in ``[vehicles]``) or a RotorPy vehicle::

    [truth.vehicles.A]
    rotorpy = "crazyflie"        # a parameter set shipped with RotorPy
    mass = 0.0387                # any other key: a parameter or gain override
    controller_overrides = { mass = 0.0298 }   # what the controller believes
    feedforward = "none"         # or "derivatives"
    wind = [0.5, 0.0, 0.0]       # m/s, constant (needs aero = true, the default)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, PmolError
from pmol.models import VehicleModel
from pmol.sim._linear import fly_linear
from pmol.sim.rotorpy._flight import RotorPySpec, fly_rotorpy
from pmol.sim.rotorpy._linear import linearize_rotorpy
from pmol.validate import AXES


class SimulationError(PmolError, RuntimeError):
    """A flight could not be completed (the vehicle crashed or diverged)."""


@runtime_checkable
class Simulator(Protocol):
    """The contract of a flight backend."""

    name: str
    dt: float

    def fly(self, setpoint: ArrayLike, start: ArrayLike) -> NDArray[np.float64]:
        """Positions (N, 3) (m) for the absolute ``setpoint`` (N, 3) from rest at ``start``."""
        ...


@dataclass(frozen=True)
class LinearSimulator:
    """Flies a linear closed loop (:func:`~pmol.sim.fly_linear`)."""

    model: VehicleModel

    @property
    def name(self) -> str:
        return self.model.name

    @property
    def dt(self) -> float:
        return self.model.dt

    def fly(self, setpoint: ArrayLike, start: ArrayLike) -> NDArray[np.float64]:
        return fly_linear(self.model, setpoint, start)

    def describe(self) -> dict[str, Any]:
        return {"backend": "linear", "vehicle": self.name}


@dataclass(frozen=True)
class RotorPySimulator:
    """Flies a RotorPy vehicle (:func:`~pmol.sim.rotorpy.fly_rotorpy`)."""

    name: str
    dt: float
    vehicle: str = "crazyflie"
    overrides: dict[str, Any] = field(default_factory=dict)
    controller_overrides: dict[str, Any] = field(default_factory=dict)
    feedforward: str = "none"
    wind: tuple[float, float, float] | None = None
    aero: bool = True
    sim_rate_hz: float | None = None
    engine: str = "fast"

    @property
    def spec(self) -> RotorPySpec:
        """What is flown, as one :class:`~pmol.sim.RotorPySpec`."""
        return RotorPySpec(
            self.vehicle,
            dict(self.overrides),
            dict(self.controller_overrides),
            self.feedforward,
            None if self.wind is None else list(self.wind),
            self.aero,
            self.sim_rate_hz,
            self.engine,
        )

    def fly(self, setpoint: ArrayLike, start: ArrayLike) -> NDArray[np.float64]:
        sp = np.asarray(setpoint, dtype=float)
        flight = fly_rotorpy(sp, self.dt, self.spec, start=start)
        if flight.status != "ok":
            raise SimulationError(
                f"vehicle {self.name!r} ({self.vehicle} in RotorPy) {flight.status} at "
                f"t = {flight.t[-1] if len(flight.t) else 0.0:.2f} s: {flight.message}"
            )
        return np.asarray(flight.pos, dtype=float)

    def linearised(self) -> VehicleModel:
        """The exact small-signal closed loop at hover, as a :class:`VehicleModel`."""
        lin = linearize_rotorpy(
            self.vehicle,
            self.overrides or None,
            self.feedforward,
            self.dt,
            aero=self.aero,
            controller_overrides=self.controller_overrides or None,
        )
        table = {
            ax: {"num": np.asarray(lin.num[i]).tolist(), "den": np.asarray(lin.den[i]).tolist()}
            for i, ax in enumerate(AXES)
        }
        return VehicleModel.from_table(self.name, table, self.dt, where=f"linearised {self.name}")

    def describe(self) -> dict[str, Any]:
        return {
            "backend": "rotorpy",
            "vehicle": self.vehicle,
            "overrides": dict(self.overrides),
            "controller_overrides": dict(self.controller_overrides),
            "feedforward": self.feedforward,
            "wind": self.wind,
            "aero": self.aero,
        }


def make_simulator(name: str, truth: VehicleModel | RotorPySpec, dt: float) -> Simulator:
    """The simulator of a validated ``[truth.vehicles.NAME]`` (or a nominal model).

    The scenario parser validates the table into a :class:`VehicleModel` (a
    linear closed loop) or a :class:`RotorPySpec`; the runner builds the
    simulator from it with this function, when it flies.
    """
    if isinstance(truth, VehicleModel):
        return LinearSimulator(truth)
    if isinstance(truth, RotorPySpec):
        return RotorPySimulator(
            name=name,
            dt=dt,
            vehicle=truth.vehicle,
            overrides=dict(truth.overrides),
            controller_overrides=dict(truth.controller_overrides),
            feedforward=truth.feedforward,
            wind=truth.wind,
            aero=truth.aero,
            sim_rate_hz=truth.sim_rate_hz,
            engine=truth.engine,
        )
    raise InputError(f"truth.vehicles.{name}", "a linear model or a RotorPy vehicle", truth)
