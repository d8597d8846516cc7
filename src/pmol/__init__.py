"""pmol: Physical-Model-Oriented Learning for UAV fleets.

A target vehicle learns the shift of its position setpoint from the flights of
other vehicles (other dynamics, scaled routes, a few samples ahead of it or
from stored logs).

Conventions
-----------
* Every time series is an array of shape ``(samples, channels)``, in SI units
  (s, m), sampled uniformly with period ``dt`` (s). Channel order is x, y, z.
* Every model and signal carries its ``dt``; combining mismatched ones is an error.
* Signals fed to the learning laws are deviations from the flight's start point.
"""

__version__ = "0.1.0"
