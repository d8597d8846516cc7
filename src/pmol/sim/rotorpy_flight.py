"""The result of a RotorPy flight: :class:`RotorPyFlight`, sampled at pmol's sample times.

Made by :func:`pmol.sim.rotorpy_backend.fly_rotorpy`: positions, velocities,
attitude, thrust, where the rotor commands saturated, and how the flight ended
(``status``, ``message``), with what was flown (vehicle, gains, parameters, rate,
engine).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmol.errors import ModelError, OptionalDependencyError
from pmol.validate import AXES

__all__ = ["RotorPyFlight"]


@dataclass(frozen=True, eq=False)
class RotorPyFlight:
    """One RotorPy flight sampled at pmol's sample times.

    All series have the same length ``M``: ``M = N`` (the setpoint length) when
    ``status == "ok"``, fewer when the flight was stopped (samples after the
    failure are dropped, never filled with NaN).

    Attributes
    ----------
    t
        (M,) sample times ``i dt`` (s).
    pos, vel
        (M, 3) position (m) and velocity (m/s), world frame ENU, at ``t``.
    setpoint
        (M, 3) absolute position setpoint (m), sample ``i`` held over ``[t_i, t_i + dt)``.
    dt
        Sample period (s).
    vehicle
        RotorPy parameter set flown.
    attitude
        (M, 4) attitude quaternion ``[x, y, z, w]`` (body to world), as RotorPy.
    thrust
        (M,) collective rotor thrust ``k_eta sum(w_i^2)`` (N).
    saturated
        (M,) True where some rotor command was clipped to its speed limits during
        ``[t_i, t_i + dt)``: the linear model does not hold there.
    status
        ``"ok"``, ``"crashed"`` (flipped over) or ``"diverged"`` (non-finite state or
        command, speed above :data:`~pmol.sim.rotorpy_backend.MAX_SPEED`, body rate
        above :data:`~pmol.sim.rotorpy_backend.MAX_BODY_RATE` or farther than
        ``max_error`` from the setpoint).
    message
        What happened, in words.
    sim_rate_hz
        Rate (Hz) of the controller and the integrator.
    feedforward
        ``"none"`` or ``"derivatives"``.
    aero
        Whether RotorPy's aerodynamic wrenches were on.
    gains
        SE3 gains flown (``kp_pos``, ``kd_pos``, ``kp_att``, ``kd_att``).
    params
        Physical parameters of the flown vehicle (RotorPy ``quad_params`` layout).
    engine
        ``"fast"`` or ``"rotorpy"``.
    wall_time
        Wall-clock time the simulation took (s).
    """

    t: NDArray[np.float64]
    pos: NDArray[np.float64]
    vel: NDArray[np.float64]
    setpoint: NDArray[np.float64]
    dt: float
    vehicle: str
    attitude: NDArray[np.float64]
    thrust: NDArray[np.float64]
    saturated: NDArray[np.bool_]
    status: str
    message: str
    sim_rate_hz: float
    feedforward: str
    aero: bool
    gains: dict[str, Any] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict, repr=False)
    engine: str = "fast"
    wall_time: float = 0.0

    @property
    def ok(self) -> bool:
        """True when the whole flight was simulated."""
        return self.status == "ok"

    def raise_for_status(self) -> RotorPyFlight:
        """Return ``self`` if ok, else raise :class:`~pmol.errors.ModelError` with the message."""
        if not self.ok:
            raise ModelError(f"RotorPy flight of {self.vehicle!r} {self.status}: {self.message}")
        return self

    def to_frame(self) -> Any:
        """A pandas DataFrame indexed by ``t`` (needs the ``frame`` extra)."""
        try:
            import pandas as pd
        except ImportError as exc:
            raise OptionalDependencyError("pandas", "frame", "RotorPyFlight.to_frame") from exc
        cols: dict[str, Any] = {}
        for name, arr in (("", self.pos), ("v", self.vel), ("sp_", self.setpoint)):
            for k, ax in enumerate(AXES):
                cols[f"{name}{ax}"] = arr[:, k]
        for k, c in enumerate(("qx", "qy", "qz", "qw")):
            cols[c] = self.attitude[:, k]
        cols["thrust"] = self.thrust
        cols["saturated"] = self.saturated
        return pd.DataFrame(cols, index=pd.Index(self.t, name="t"))
