"""Flying linear closed loops.

A vehicle starts at rest at the start point of its route; setpoint sample ``i`` is
held over ``[t_i, t_i + dt)`` and position sample ``i`` is measured at
``t_i = i dt``. With the zero-order-hold model this is exactly
``pos = start + P (setpoint - start)`` run as a recursion.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.models import VehicleModel


def fly_linear(model: VehicleModel, setpoint: ArrayLike, start: ArrayLike) -> NDArray[np.float64]:
    """Positions (N, 3) (m) of ``model`` commanded ``setpoint`` (N, 3) from rest at ``start``."""
    sp = np.asarray(setpoint, dtype=float)
    s0 = np.asarray(start, dtype=float).reshape(3)
    if sp.ndim != 2 or sp.shape[1] != 3:
        raise InputError("setpoint", "an array of shape (N, 3)", sp.shape)
    return s0 + model.discrete.run(sp - s0)


def measure(
    pos: ArrayLike, noise_std: float, rng: np.random.Generator | None
) -> NDArray[np.float64]:
    """Positions as a sensor reports them: ``pos`` plus white noise of ``noise_std`` (m)."""
    pos = np.asarray(pos, dtype=float)
    if noise_std == 0:
        return pos.copy()
    if rng is None:
        raise InputError("rng", "a numpy.random.Generator when noise_std > 0", None)
    return pos + rng.normal(0.0, noise_std, size=pos.shape)
