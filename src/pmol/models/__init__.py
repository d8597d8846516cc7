"""Closed-loop vehicle models: position setpoint (x, y, z) to position (x, y, z).

* :class:`VehicleModel`: a vehicle's closed loop, 3 x 3, from per-axis continuous
  transfer functions (with optional coupling entries) or python-control systems,
  discretised with zero-order hold at ``dt``; axes that were not identified get a
  placeholder loop and are never learned on.
* :class:`TransferEntry`: one ``{num, den}`` entry of a ``[vehicles.NAME]`` table.
* :func:`load_vehicle_models`: vehicle-model files (``pmol identify`` writes them) read
  into models.
* :class:`UncertaintyWeight`: a multiplicative model-uncertainty weight, for the
  robust-convergence checks.
"""

from pmol.models._entry import TransferEntry
from pmol.models._files import load_vehicle_models
from pmol.models._uncertainty import UncertaintyWeight
from pmol.models._vehicle import VehicleModel

__all__ = [
    "TransferEntry",
    "load_vehicle_models",
    "UncertaintyWeight",
    "VehicleModel",
]
