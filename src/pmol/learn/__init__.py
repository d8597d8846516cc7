"""Learning a vehicle's setpoint shift from flights: one entry point for every flight.

Learning
    :func:`learn_shift` (:data:`LAWS`): the shift on a route from flights
    (:class:`pmol.Flight`). Flights that carry their vehicle's model (simulated) are
    learned model-based, by the ``"exact"`` or ``"seed"`` law of :mod:`pmol.transfer`, as
    a :class:`pmol.transfer.LearnedShift`; flights without one (real data) go to the
    data-driven learner (``law="auto"``), :func:`learn_from_data`.
From real flights
    :func:`learn_from_data` (:class:`DataOptions`) gives a :class:`DataShift` (per axis an
    :class:`AxisLearning`): the route placed in the last flights (:func:`align_route`,
    :class:`Alignment`, :class:`Placement`; a flown shift file: :func:`place_shift`), what
    repeats (:func:`repeating_error`,
    :class:`RepeatEstimate`, :func:`route_fundamental`), light models chosen on held-out
    data (:func:`fit_light`, :class:`LightModel`, :data:`KINDS`) and the flyable shift.
Across vehicles
    :func:`flight_for`: the flight another vehicle would have flown in place of a real
    flight (through the two identified closed loops), for :func:`learn_from_data`.
"""

from pmol.learn._across import ACROSS_EXPLAINED, flight_for
from pmol.learn._align import Alignment, Placement, align_route, place_shift
from pmol.learn._data import AxisLearning, DataOptions, DataShift, learn_from_data
from pmol.learn._light import KINDS, LightModel, fit_light
from pmol.learn._repeat import RepeatEstimate, repeating_error, route_fundamental
from pmol.learn._shift import LAWS, learn_shift

__all__ = [
    "LAWS",
    "learn_shift",
    "flight_for",
    "ACROSS_EXPLAINED",
    "Alignment",
    "Placement",
    "align_route",
    "place_shift",
    "AxisLearning",
    "DataOptions",
    "DataShift",
    "learn_from_data",
    "KINDS",
    "LightModel",
    "fit_light",
    "RepeatEstimate",
    "repeating_error",
    "route_fundamental",
]
