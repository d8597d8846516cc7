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

What A's loop does not explain of A's own error (an offset its controller holds, a
disturbance) is A's: it need not carry over to B. So :func:`flight_for` measures, per
axis, how much of A's tracking error (over its flying window) A's identified loop
explains, ``1 - RMS(e_A - e_model) / RMS(e_A)``, ``e_model = r - G_A u``; the learner
learns across vehicles only the axes where it is at least :data:`ACROSS_EXPLAINED`
(``meta["across"]["explained"]``), and says why for the others.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pmol.errors import InputError
from pmol.io import Flight

__all__ = ["flight_for", "ACROSS_EXPLAINED"]

#: Across vehicles, an axis is learned only where the source's loop explains at least this
#: fraction of the source's own tracking error (module doc).
ACROSS_EXPLAINED = 0.5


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


def _explained(flight: Flight, y_model: np.ndarray) -> list[float]:
    """Per axis, the fraction of the flight's tracking error its loop explains (module
    doc), over its flying window (the import's, else the whole flight)."""
    w = ((flight.meta or {}).get("import") or {}).get("window") or {}
    t0, t1 = w.get("t_start", -np.inf), w.get("t_end", np.inf)
    inside = (flight.t >= t0) & (flight.t <= t1)
    out = []
    for i in range(3):
        e = flight.route[:, i] - flight.pos[:, i]
        ok = inside & flight.kept[:, i] & np.isfinite(e)
        if np.count_nonzero(ok) < 8 or not np.any(e[ok]):
            out.append(0.0)
            continue
        miss = e[ok] - (flight.route[ok, i] - y_model[ok, i])
        out.append(float(1.0 - np.sqrt(np.mean(miss**2) / np.mean(e[ok] ** 2))))
    return out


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
        the target's name, and ``meta["across"]`` saying so (with the fraction of the
        flight's error the source's loop explains, per axis).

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
    ya = source.discrete.run(u)
    delta = target.discrete.run(u) - ya
    meta = {**(flight.meta or {}), "across": {"from": flight.vehicle, "to": target.name,
            "rule": "pos + (G_to - G_from) (setpoint - setpoint[0])",
            "max_change_m": float(np.max(np.abs(delta))),
            "explained": _explained(flight, sp[0] + ya)}}  # fmt: skip
    return dataclasses.replace(flight, pos=flight.pos + delta, vehicle=target.name, meta=meta,
                               measured=None, model=None)  # fmt: skip
