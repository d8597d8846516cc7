"""Simulators flown one sample at a time, for live nodes.

A :class:`SteppingSimulator` flies the same vehicle as a batch
:class:`~pmol.sim.Simulator`, but takes its setpoint one sample at a time,
as a vehicle does in flight:

* ``reset(start)`` puts the vehicle at rest at ``start`` and returns the position at
  ``t_0`` (``start``);
* ``step(setpoint)`` holds ``setpoint`` (absolute, m) over ``[t_i, t_i + dt)`` and
  returns the position at ``t_{i+1}``.

Flying ``setpoint[0], setpoint[1], ...`` gives the positions of
``Simulator.fly(setpoint, start)`` (the tests check it to rounding). A strictly proper
closed loop is needed (what a zero-order-hold model of a position loop is): the
position at ``t_i`` cannot depend on the setpoint chosen at ``t_i``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.models import VehicleModel
from pmol.sim._backends import LinearSimulator, RotorPySimulator, SimulationError, Simulator
from pmol.sim.rotorpy._flight import rig


@runtime_checkable
class SteppingSimulator(Protocol):
    """The contract of a sample-by-sample flight backend."""

    name: str
    dt: float

    def reset(self, start: ArrayLike) -> NDArray[np.float64]:
        """At rest at ``start`` (m); return the position at ``t_0``."""
        ...

    def step(self, setpoint: ArrayLike) -> NDArray[np.float64]:
        """Hold ``setpoint`` (3,) (m) over one sample; return the position at the next."""
        ...


def _vec3(where: str, value: ArrayLike) -> NDArray[np.float64]:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,):
        v = v.reshape(-1)
        if v.shape != (3,):
            raise InputError(where, "3 numbers (m)", np.asarray(value).shape)
    if not np.all(np.isfinite(v)):
        raise InputError(where, "finite numbers (m)", v.tolist())
    return v


class LinearStepper:
    """A linear closed loop flown sample by sample (``x+ = A x + B u``, ``y = C x``)."""

    def __init__(self, model: VehicleModel) -> None:
        P = model.discrete
        if np.any(P.D != 0):
            raise InputError(
                f"model {model.name!r}",
                "a strictly proper closed loop (D = 0) to fly sample by sample",
                P.D.tolist(),
            )
        self.model = model
        self.name = model.name
        self.dt = model.dt
        self._A, self._B, self._C = P.A, P.B, P.C
        self._x = np.zeros(P.n_states)
        self._start: NDArray[np.float64] | None = None

    def reset(self, start: ArrayLike) -> NDArray[np.float64]:
        self._start = _vec3("start", start)
        self._x = np.zeros(self._A.shape[0])
        return self._start.copy()

    def step(self, setpoint: ArrayLike) -> NDArray[np.float64]:
        if self._start is None:
            raise InputError("step", "reset(start) before the first step", None)
        u = _vec3("setpoint", setpoint) - self._start
        self._x = self._A @ self._x + self._B @ u
        return self._start + self._C @ self._x


class RotorPyStepper:
    """A RotorPy vehicle flown sample by sample (the engine of :func:`fly_rotorpy`).

    Only ``feedforward = "none"`` can be flown sample by sample: the derivative
    feedforward of a batch flight uses the next setpoint sample.
    """

    def __init__(self, sim: RotorPySimulator, rng: np.random.Generator | None = None) -> None:
        if sim.feedforward != "none":
            raise InputError(
                f"truth.vehicles.{sim.name}.feedforward",
                '"none" to fly sample by sample (derivatives use the next setpoint)',
                sim.feedforward,
            )
        self.sim = sim
        self.name = sim.name
        self.dt = sim.dt
        self.rng = rng
        self._state: list[float] | None = None

    def reset(self, start: ArrayLike) -> NDArray[np.float64]:
        p0 = _vec3("start", start)
        flight = rig(self.sim.spec, p0[None, :], self.sim.dt, rng=self.rng)
        self._traj, self._eng, self._step = flight.traj, flight.engine, flight.step
        self._state = flight.initial_state(p0)
        self._i = 0
        return p0.copy()

    def step(self, setpoint: ArrayLike) -> NDArray[np.float64]:
        if self._state is None:
            raise InputError("step", "reset(start) before the first step", None)
        sp = _vec3("setpoint", setpoint)
        row = sp.tolist()
        # the engines read row 0 of their setpoint table: hold this sample there
        if hasattr(self._eng, "x"):
            self._eng.x[0] = row
        self._traj.setpoint[0] = sp
        s, _, failure = self._step(self._state, self._i, 0, row)
        if failure is not None:
            raise SimulationError(
                f"vehicle {self.name!r} ({self.sim.vehicle} in RotorPy) {failure[0]} at "
                f"t = {failure[2]:.4g} s: {failure[1]}"
            )
        self._state = s
        self._i += 1
        return np.array(s[0:3], dtype=float)


def stepper_for(sim: Simulator, rng: np.random.Generator | None = None) -> SteppingSimulator:
    """The sample-by-sample form of a batch simulator (linear or RotorPy)."""
    if isinstance(sim, LinearSimulator):
        return LinearStepper(sim.model)
    if isinstance(sim, RotorPySimulator):
        return RotorPyStepper(sim, rng)
    raise InputError("simulator", "a LinearSimulator or a RotorPySimulator", type(sim).__name__)
