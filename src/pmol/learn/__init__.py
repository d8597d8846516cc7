"""Learning a vehicle's setpoint shift from flights (simulated or real).

From real flights
    :func:`learn_from_data` (:class:`DataOptions`) gives a :class:`DataShift` (per axis an
    :class:`AxisLearning`): the route placed in the last flights (:func:`align_route`,
    :class:`Alignment`, :class:`Placement`), what repeats (:func:`repeating_error`,
    :class:`RepeatEstimate`), light models chosen on held-out data (:func:`fit_light`,
    :class:`LightModel`, :data:`KINDS`) and the flyable shift.
"""

from pmol.learn._align import Alignment, Placement, align_route
from pmol.learn._data import AxisLearning, DataOptions, DataShift, learn_from_data
from pmol.learn._light import KINDS, LightModel, fit_light
from pmol.learn._repeat import RepeatEstimate, repeating_error, route_fundamental

__all__ = [
    "Alignment",
    "Placement",
    "align_route",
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
