"""pmol's setpoint samples as a RotorPy trajectory, held between samples.

:class:`HeldSetpointTrajectory` gives RotorPy's flat outputs (``update(t)``) with
setpoint sample ``i`` held over ``[i dt, (i + 1) dt)``, with zero or
finite-difference velocity and acceleration feedforward
(:func:`setpoint_derivatives`); usable with RotorPy's own ``simulate()``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray


def setpoint_derivatives(
    setpoint: NDArray[np.float64], dt: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Finite-difference velocity and acceleration (N, 3) of setpoint samples.

    Central differences ``(r[i+1] - r[i-1]) / (2 dt)`` and
    ``(r[i+1] - 2 r[i] + r[i-1]) / dt^2`` inside; one-sided velocity and the
    neighbour's acceleration at the two ends (zero acceleration if N < 3).
    """
    r = np.asarray(setpoint, dtype=float)
    vel = np.empty_like(r)
    acc = np.zeros_like(r)
    vel[0] = (r[1] - r[0]) / dt
    vel[-1] = (r[-1] - r[-2]) / dt
    if r.shape[0] >= 3:
        vel[1:-1] = (r[2:] - r[:-2]) / (2 * dt)
        acc[1:-1] = (r[2:] - 2 * r[1:-1] + r[:-2]) / dt**2
        acc[0], acc[-1] = acc[1], acc[-2]
    return vel, acc


class HeldSetpointTrajectory:
    """Setpoint samples as a RotorPy trajectory (``update(t) -> flat outputs``).

    Sample ``i`` is held over ``[i dt, (i + 1) dt)``; the last one after. Usable
    with RotorPy's own ``simulate()``.

    Parameters
    ----------
    setpoint
        (N, 3) absolute positions (m).
    dt
        Sample period (s).
    feedforward
        ``"none"``: zero velocity and acceleration; ``"derivatives"``: the held
        finite differences of :func:`setpoint_derivatives`.
    """

    def __init__(self, setpoint: ArrayLike, dt: float, feedforward: str = "none"):
        self.setpoint = np.asarray(setpoint, dtype=float)
        self.dt = float(dt)
        n = self.setpoint.shape[0]
        if feedforward == "derivatives":
            self.vel, self.acc = setpoint_derivatives(self.setpoint, self.dt)
        else:
            self.vel = np.zeros((n, 3))
            self.acc = np.zeros((n, 3))
        self._zero = np.zeros(3)

    def index(self, t: float) -> int:
        """Index of the sample held at time ``t`` (s)."""
        i = math.floor(t / self.dt + 1e-9)
        return min(max(i, 0), self.setpoint.shape[0] - 1)

    def update(self, t: float) -> dict[str, Any]:
        """RotorPy flat outputs at time ``t`` (s): yaw 0, higher derivatives 0."""
        i = self.index(t)
        return {
            "x": self.setpoint[i].copy(),
            "x_dot": self.vel[i].copy(),
            "x_ddot": self.acc[i].copy(),
            "x_dddot": self._zero.copy(),
            "x_ddddot": self._zero.copy(),
            "yaw": 0.0,
            "yaw_dot": 0.0,
            "yaw_ddot": 0.0,
        }
