"""Identification of closed-loop vehicle models from flight data, and excitation design.

* :func:`identify` / :func:`identify_record`: continuous-time transfer
  functions from position setpoint to position per axis (plus significant
  cross terms), with held-out fit, poles, DC gain and trusted band; written as
  a pmol vehicle-model file by :meth:`IdentifiedModel.write`.
* :func:`design_excitation`: a multisine or smoothed PRBS setpoint route that
  starts and ends at rest and respects amplitude, speed and acceleration limits.

The default method and its comparison with ARX and subspace methods are
described in :mod:`pmol.identification.fit`.
"""

from pmol.identification.excitation import Excitation, design_excitation
from pmol.identification.fit import METHODS, identify, identify_record
from pmol.identification.model import AxisModel, IdentifiedModel, nrmse_fit

__all__ = [
    "identify",
    "identify_record",
    "IdentifiedModel",
    "AxisModel",
    "METHODS",
    "nrmse_fit",
    "design_excitation",
    "Excitation",
]
