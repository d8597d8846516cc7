"""A vehicle's setpoint shift learned from flights: simulated or real, one entry point.

:func:`learn_shift` takes the flights of other vehicles (:class:`pmol.Flight`) and
the route the learner will fly, and gives the learner's shift (a
:class:`~pmol.transfer.LearnedShift`, which :func:`pmol.fly` and
:func:`pmol.io.write_shift` take).

Flights that carry their vehicle's model (simulated flights: :func:`pmol.fly`, a
scenario's) are model-based sources: each becomes a source term of
:mod:`pmol.transfer` (:class:`~pmol.transfer.SourceTerm`) with its measured error
``route - measured`` and its own shift, its route scaling relative to the learner's
route from the two route transforms (``scale``), and ``lead`` samples of preview; the
terms are weighed (:func:`~pmol.transfer.weigh_terms`), filtered
(:func:`~pmol.transfer.learn_filtered`) and combined by the ``"exact"`` or ``"seed"``
law (:func:`~pmol.transfer.combine_terms`). Flights without a model (real data) are
for the data-driven learner (:mod:`pmol.learn`), which ``law="auto"`` calls.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from pmol.errors import InputError
from pmol.io import Flight
from pmol.learn._data import DataOptions, learn_from_data
from pmol.lti import IDENTITY
from pmol.models import VehicleModel
from pmol.references import SampledRoute
from pmol.transfer import (
    ROUTE_TOLERANCE,
    LearnedShift,
    LearningOptions,
    SourceTerm,
    explicit_filter,
    learn_filtered,
    weigh_terms,
)
from pmol.validate import AXES, choice, integer, options_of

#: the laws of :func:`learn_shift`: ``"auto"`` is ``"exact"`` on flights that carry a
#: model and the data-driven learner otherwise; ``"data"`` is the data-driven learner
#: (:func:`learn_from_data`) always; ``"exact"`` and ``"seed"`` are model-based
LAWS = ("auto", "data", "exact", "seed")


def _flights(flights: Any) -> list[Flight]:
    if isinstance(flights, Flight):
        raise InputError("flights", "a list of flights ([flight])", "one Flight")
    try:
        out = list(flights)
    except TypeError:
        raise InputError("flights", "a list of pmol.Flight", type(flights).__name__) from None
    if not out:
        raise InputError("flights", "at least one flight to learn from", 0)
    for k, f in enumerate(out):
        if not isinstance(f, Flight):
            raise InputError(f"flights[{k}]", "a pmol.Flight", type(f).__name__)
    return out


def _nominal_route(flight: Flight) -> SampledRoute:
    """The route a flight's route was transformed from (its ``origin``, scale 1)."""
    return SampledRoute(flight.unmap_route(flight.route), flight.dt, flight.origin)


def _route_of(route: Any, flights: list[Flight], dt: float) -> SampledRoute:
    if route is None:
        route = _nominal_route(flights[0])
    elif not isinstance(route, SampledRoute):
        r = np.asarray(route, dtype=float)
        if r.ndim != 2 or r.shape[1] != 3 or r.shape[0] < 2:
            raise InputError(
                "route", "a sampled route (pmol.Route(...).sample(dt)) or (N, 3) m", r.shape
            )
        route = SampledRoute(r, dt, r[0])
    if not np.isclose(route.dt, dt, rtol=1e-9):
        raise InputError("route.dt", f"the vehicle's dt = {dt} s", route.dt)
    return route


def _term(
    k: int, flight: Flight, route: SampledRoute, lead: int | None, tolerance: float
) -> SourceTerm:
    """Flight ``k`` as a source term of the learner on ``route``."""
    where = f"flights[{k}]"
    n = route.samples
    if flight.n_samples < n:
        raise InputError(f"{where}: samples", f"at least the route's {n}", flight.n_samples)
    if not flight.is_complete:
        raise InputError(
            f"{where}", "a complete flight (every sample kept)", "dropped samples",
            hint="a flight without a model is for the data learner (law='auto')",
        )  # fmt: skip
    if not np.isclose(flight.dt, route.dt, rtol=1e-9):
        raise InputError(f"{where}.dt", f"the route's dt = {route.dt} s", flight.dt)
    lam = flight.scale / route.scale
    mine, theirs = flight.route[:n] - flight.route[0], route.deviation()
    resid = np.linalg.norm(mine - lam * theirs, axis=0)
    size = np.maximum(np.linalg.norm(mine, axis=0), np.linalg.norm(theirs, axis=0))
    bad = np.flatnonzero(resid > tolerance * np.maximum(size, 1e-9))
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{where}.route {AXES[i]}",
            f"the route scaled by the flight's transform, scale {lam[i]:.4g} "
            f"(relative residual <= {tolerance:g})",
            f"relative residual {resid[i] / size[i]:.3g}",
            hint="give the route the flights' routes were transformed from (route=...)",
        )
    name = flight.label if flight.label != flight.vehicle else f"{flight.vehicle}#{k}"
    return SourceTerm(
        flight.model, lam, flight.measured_error[:n], flight.shift[:n], 1.0, lead, name
    )


def learn_shift(
    vehicle: Any,
    flights: Sequence[Flight],
    *,
    route: Any = None,
    law: str = "auto",
    lead: int | None = None,
    options: LearningOptions | None = None,
) -> LearnedShift:
    """The shift ``vehicle`` adds to its setpoint on ``route``, learned from ``flights``.

    Parameters
    ----------
    vehicle
        The learner's nominal model (:class:`~pmol.models.VehicleModel`); for real
        flights also ``None`` or the vehicle's name (it learns from its own flights).
    flights
        Flights of other vehicles (:class:`pmol.Flight`): simulated ones carry their
        ``model``; real ones (imported logs) do not.
    route
        The learner's route: a :class:`~pmol.references.SampledRoute` (its transform
        says how the flights' routes relate to it) or an ``(N, 3)`` array (m, a route
        as sampled); default: the route the first flight's route was transformed from.
    law
        ``"exact"`` or ``"seed"`` (model-based: every flight must carry a model), or
        ``"auto"``: ``"exact"`` when every flight carries a model, else the data-driven
        learner (``pmol.learn._data.learn_from_data``).
    lead
        Samples each flight is ahead of the learner (it learns while they fly);
        ``None``: the flights were recorded beforehand (any preview is there).
    options
        For real flights a :class:`~pmol.learn.DataOptions`; else a
        :class:`~pmol.transfer.LearningOptions`: ``weights`` (one per flight;
        ``None``: one flight weighs 1, several are fused by inverse variance), the
        robust filter (``robust_filter``, ``cutoff_hz``), ``inverse_weights`` and
        ``route_tolerance``; its ``law`` is this function's ``law``.

    Returns
    -------
    LearnedShift or DataShift
        ``shift`` (N, 3) m on ``route``, ``t``, ``dt``, ``warnings``, ``ok``, ``message``
        (a :class:`~pmol.learn.DataShift` for real flights).

    Raises
    ------
    InputError
        Naming ``flights`` for flights without a model under ``"exact"``/``"seed"``; a
        flight shorter than the route, with another ``dt``, or whose route is not the
        route transformed.
    """
    flights = _flights(flights)
    law = choice("law", law, LAWS)
    if lead is not None:
        lead = integer("lead", lead, minimum=0)
    real = [k for k, f in enumerate(flights) if f.model is None]
    if law == "data" or (real and law == "auto"):
        data = options if isinstance(options, DataOptions) else None
        return learn_from_data(vehicle, flights, route=route, options=data)
    if real:
        raise InputError(
            "flights",
            f"flights with a vehicle model (simulated): law={law!r} is model-based "
            "(law='auto' learns real flights from their data)",
            f"{len(real)} of {len(flights)} flight(s) without a model (real data): flights{real}",
        )
    if not isinstance(vehicle, VehicleModel):
        raise InputError("vehicle", "a VehicleModel (the learner's model)", type(vehicle).__name__)
    o = options_of(LearningOptions, options, {}, "learn_shift")
    law = "exact" if law == "auto" else law
    r = _route_of(route, flights, vehicle.dt)
    tol = ROUTE_TOLERANCE if o.route_tolerance is None else float(o.route_tolerance)
    terms = [_term(k, f, r, lead, tol) for k, f in enumerate(flights)]
    kind = o.robust_filter
    q = explicit_filter("lowpass", o.cutoff_hz, vehicle.dt).q if kind == "lowpass" else IDENTITY
    terms, _, _, unit = weigh_terms(
        law, vehicle, terms, o.weights, q=q, inverse_weights=o.inverse_weights, what="flight"
    )
    learned, _ = learn_filtered(
        law,
        vehicle,
        terms,
        kind=kind,
        cutoff_hz=o.cutoff_hz,
        route=r.positions,
        start=r.start,
        inverse_weights=o.inverse_weights,
        unit=unit if kind == "auto" else None,
    )
    return learned
