"""Routes: what a vehicle is asked to fly.

* :class:`Route`: waypoints sampled at ``dt`` (``"step"``, ``"linear"`` or ``"minjerk"``
  segments, :data:`SHAPES`); :meth:`Route.sample` gives a :class:`SampledRoute` (the samples,
  their times, deviations from the start, and :meth:`SampledRoute.transformed`).
* :func:`load_route`: a route file (TOML with ``dt`` and a ``[reference]`` table, or a CSV
  ``t, ref_x, ref_y, ref_z``); :func:`route_from_table`, :func:`coordinates` and
  :data:`REFERENCE_KEYS` read the ``[reference]`` table of scenario and route files.
"""

from pmol.references._files import REFERENCE_KEYS, coordinates, load_route, route_from_table
from pmol.references._routes import SHAPES, Route, SampledRoute

__all__ = [
    "REFERENCE_KEYS",
    "coordinates",
    "load_route",
    "route_from_table",
    "SampledRoute",
    "Route",
    "SHAPES",
]
