r"""Across vehicles on real data: the flight another vehicle would have flown.

A real flight of vehicle A holds A's tracking error: what A's closed loop ``G_A`` does to
the setpoint ``u`` it flew, plus what the air and the vehicle added, ``d``:
``y_A = G_A u + d``. Vehicle B, with its closed loop ``G_B``, flying the same setpoint in
the same conditions would have flown ``y_B = G_B u + d = y_A + (G_B - G_A) u``.
:func:`flight_for` builds that flight from A's measured positions and the two identified
loops (from rest at the flight's first setpoint), so that the data-driven learner
(:func:`pmol.learn.learn_from_data`) learns B's shift from it: B's light models are then
fitted on B's predicted response, A's disturbances are kept as measured, and the route,
its alignment and the flying window are A's. With ``G_A = G_B`` the flight is A's own.

What the two models do not explain (a difference of the loops beyond their fit, a
disturbance that B would not meet) is not predicted: the learner's own held-out
validation and judge then decide, per axis, whether a shift is worth flying.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pmol.errors import InputError
from pmol.io import Flight

__all__ = ["flight_for"]


def _held(x: np.ndarray) -> np.ndarray:
    """``x`` with non-finite rows filled by the last finite one (the first before it)."""
    out = x.copy()
    ok = np.all(np.isfinite(out), axis=1)
    if not ok.any():
        raise InputError("flight.setpoint", "some finite setpoint rows", "none")
    idx = np.where(ok, np.arange(out.shape[0]), 0)
    idx = np.maximum.accumulate(idx)
    idx[: int(np.argmax(ok))] = int(np.argmax(ok))
    return out[idx]


def flight_for(target, flight: Flight, source) -> Flight:
    """The flight ``target`` would have flown in place of ``flight`` (module doc).

    Parameters
    ----------
    target, source
        The two vehicles' closed loops (:class:`~pmol.models.VehicleModel`, at the flight's
        ``dt``): ``source`` flew ``flight``.
    flight
        A real flight of the source vehicle (:class:`~pmol.io.Flight`).

    Returns
    -------
    Flight
        The same flight with ``pos = pos + (G_target - G_source) (setpoint - setpoint_0)``,
        the target's name, and ``meta["across"]`` saying so.

    Raises
    ------
    InputError
        On a model at another sample period than the flight's, or not 3 x 3.
    """
    for name, m in (("target", target), ("source", source)):
        if not np.isclose(float(getattr(m, "dt", np.nan)), flight.dt, rtol=1e-9):
            raise InputError(f"{name}.dt", f"the flight's {flight.dt:g} s",
                             getattr(m, "dt", None))  # fmt: skip
        d = m.discrete
        if d.n_inputs != 3 or d.n_outputs != 3:
            raise InputError(name, "a 3 x 3 closed loop (x, y, z)", (d.n_outputs, d.n_inputs))
    sp = _held(np.asarray(flight.setpoint, dtype=float))
    u = sp - sp[0]
    delta = target.discrete.run(u) - source.discrete.run(u)
    meta = {**(flight.meta or {}), "across": {"from": flight.vehicle, "to": target.name,
            "rule": "pos + (G_to - G_from) (setpoint - setpoint[0])",
            "max_change_m": float(np.max(np.abs(delta)))}}  # fmt: skip
    return dataclasses.replace(flight, pos=flight.pos + delta, vehicle=target.name, meta=meta,
                               measured=None, model=None)  # fmt: skip
