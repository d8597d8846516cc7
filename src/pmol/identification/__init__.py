"""Identification of closed-loop vehicle models from flight data, and excitation design.

* :func:`identify` / :func:`identify_record`: per axis, the continuous-time
  transfer function from position setpoint to position (and coupling paths
  with their own dynamics, when the held-out data ask for them), from the
  segments of the flight that identify it, with the initial state estimated;
  held-out fit, poles, damping, DC gain and trusted band, or the reason the
  axis was not identified; written as a pmol vehicle-model file by
  :meth:`IdentifiedModel.write`.
* :func:`design_excitation`: a multisine or smoothed PRBS setpoint route that
  starts and ends at rest and respects amplitude, speed and acceleration limits.

The default method and its comparison with ARX and subspace methods are
described in :mod:`pmol.identification.fit`.
"""

from pmol.identification.arguments import METHODS
from pmol.identification.excitation import Excitation, design_excitation
from pmol.identification.fit import identify, identify_record
from pmol.identification.model import (
    AxisModel,
    AxisStatus,
    CouplingModel,
    IdentifiedModel,
    nrmse_fit,
)
from pmol.identification.segments import AxisSegments, ground_contact, pick_segments

__all__ = [
    "identify",
    "identify_record",
    "IdentifiedModel",
    "AxisModel",
    "AxisStatus",
    "CouplingModel",
    "AxisSegments",
    "pick_segments",
    "ground_contact",
    "METHODS",
    "nrmse_fit",
    "design_excitation",
    "Excitation",
]
