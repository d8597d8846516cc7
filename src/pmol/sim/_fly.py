"""Flying a vehicle along a sampled route: the simulated :class:`~pmol.io.Flight`.

:func:`fly` flies a vehicle (a linear :class:`~pmol.models.VehicleModel`, a RotorPy
vehicle :class:`~pmol.sim.RotorPySpec`, or any :class:`~pmol.sim.Simulator`) on a
sampled route (:class:`~pmol.references.SampledRoute`), from rest at the route's
start point, commanding ``route + shift``; :func:`flight_on` is the one place a
simulated flight is put together (the scenario runner, its ILC trials and the
batched fleet build theirs with it).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.io import Flight
from pmol.models import VehicleModel
from pmol.references import SampledRoute
from pmol.sim._backends import LinearSimulator, Simulator, make_simulator
from pmol.sim._linear import measure
from pmol.sim.rotorpy import RotorPySpec
from pmol.validate import nonnegative


def flight_on(
    route: SampledRoute,
    pos: ArrayLike,
    shift: ArrayLike,
    *,
    vehicle: str,
    measured: ArrayLike | None = None,
    model: VehicleModel | None = None,
    label: str | None = None,
) -> Flight:
    """The flight of ``vehicle`` on ``route`` (its positions, ``dt`` and transform):
    positions ``pos`` (N, 3) m commanded ``route + shift``, ``measured`` as a learner
    received them, flown by ``model`` (if linear), named ``label`` in a run."""
    return Flight.from_arrays(
        route=route.positions,
        pos=pos,
        shift=shift,
        dt=route.dt,
        vehicle=vehicle,
        measured=measured,
        model=model,
        scale=route.scale,
        start=route.start,
        origin=route.origin,
        meta={} if label is None else {"flight": label},
    )


def simulator_for(vehicle: Any, dt: float) -> Simulator:
    """What flies ``vehicle``: a :class:`Simulator` as it is, a :class:`VehicleModel`
    (its linear loop) or a :class:`RotorPySpec` (RotorPy at ``dt``)."""
    if isinstance(vehicle, VehicleModel):
        return LinearSimulator(vehicle)
    if isinstance(vehicle, RotorPySpec):
        return make_simulator(vehicle.vehicle, vehicle, dt)
    if isinstance(vehicle, Simulator):
        return vehicle
    raise InputError(
        "vehicle",
        "a VehicleModel, a RotorPySpec or a Simulator",
        type(vehicle).__name__,
        hint="build a model with pmol.VehicleModel.from_control(name, system, dt)",
    )


def _shift_of(shift: Any, n: int, dt: float) -> NDArray[np.float64]:
    if shift is None:
        return np.zeros((n, 3))
    s_dt = getattr(shift, "dt", None)
    if hasattr(shift, "shift"):  # a learned shift (pmol.learn_shift) or any result with one
        if s_dt is not None and not np.isclose(float(s_dt), dt, rtol=1e-9):
            raise InputError("shift.dt", f"the route's dt = {dt} s", s_dt)
        shift = shift.shift
    s = np.asarray(shift, dtype=float)
    if s.shape != (n, 3):
        raise InputError("shift", f"shape ({n}, 3), one per sample of the route", s.shape)
    if not np.all(np.isfinite(s)):
        raise InputError("shift", "finite values", "non-finite entries")
    return s


def fly(
    vehicle: Any,
    route: SampledRoute,
    shift: Any = None,
    *,
    noise: float | None = None,
    rng: np.random.Generator | None = None,
    label: str | None = None,
) -> Flight:
    """Fly ``vehicle`` along ``route`` with ``shift`` added to its setpoint.

    Parameters
    ----------
    vehicle
        A :class:`~pmol.models.VehicleModel` (its linear closed loop; a SISO system
        given for it applies to every axis), a :class:`~pmol.sim.RotorPySpec` (a
        RotorPy multirotor) or any :class:`~pmol.sim.Simulator`.
    route
        A :class:`~pmol.references.SampledRoute` (:meth:`pmol.Route.sample`, possibly
        :meth:`~pmol.references.SampledRoute.transformed`); its ``dt`` must be the
        vehicle's. The vehicle starts at rest at its start point.
    shift
        ``None`` (fly the route), an ``(N, 3)`` array (m), or a learned shift
        (:func:`pmol.learn_shift`: its ``shift`` and ``dt``).
    noise, rng
        White measurement noise (m, per axis) on :attr:`~pmol.Flight.measured`, drawn
        from ``rng`` (a :class:`numpy.random.Generator`, needed when ``noise > 0``).
    label
        The flight's name in a run (``meta["flight"]``).

    Returns
    -------
    Flight
        With the route's transform (``scale``, ``start``, ``origin``) and ``model``
        (the :class:`VehicleModel` for a linear vehicle, else ``None``).

    Examples
    --------
    >>> import control, pmol
    >>> A = pmol.VehicleModel.from_control("A", control.tf([16], [1, 2.96, 16]), 0.01)
    >>> route = pmol.Route([[0, 0, 0], [1, 0, 0]], segment_time=1.0).sample(0.01)
    >>> pmol.fly(A, route).rms_error.shape
    (3,)
    """
    if not isinstance(route, SampledRoute):
        raise InputError(
            "route",
            "a sampled route (pmol.Route(...).sample(dt))",
            type(route).__name__,
        )
    sim = simulator_for(vehicle, route.dt)
    if not np.isclose(float(sim.dt), route.dt, rtol=1e-9):
        raise InputError("route.dt", f"the vehicle's dt = {sim.dt} s ({sim.name})", route.dt)
    s = _shift_of(shift, route.samples, route.dt)
    pos = sim.fly(route.positions + s, route.start)
    meas = measure(pos, 0.0 if noise is None else nonnegative("noise", noise, unit="m"), rng)
    model = sim.model if isinstance(sim, LinearSimulator) else None
    return flight_on(route, pos, s, vehicle=sim.name, measured=meas, model=model, label=label)
