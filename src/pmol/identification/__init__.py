"""Identification of closed-loop vehicle models from flight data, and excitation design.

Identifying
    :func:`identify` (a :class:`pmol.Flight`, or arrays): per axis, the continuous-time transfer
    function from position setpoint to position (and coupling paths with their own
    dynamics, when the held-out data ask for them), from the segments of the flight that
    identify it (:func:`pick_segments`, :class:`AxisSegments`, :func:`ground_contact`,
    :func:`runs`, :data:`LEAD_S`, :data:`TAIL_S`), with the initial state estimated by
    output-error identification; methods :data:`METHODS`, orders up to :data:`MAX_ORDER`.
The result
    :class:`IdentifiedModel` (per axis an :class:`AxisModel` or the
    :class:`AxisStatus` why not, :class:`CouplingModel` paths): held-out fit
    (:func:`nrmse_fit`), poles, damping, DC gain and trusted band; written as a pmol
    vehicle-model file by :meth:`IdentifiedModel.write`; :func:`empirical_response`.
Model quality
    :func:`excited_band`, :func:`damping`, :func:`natural_frequency_hz`,
    :func:`peak_gain_db`, :func:`resonance`, :func:`resonances_outside_band`,
    :func:`unsupported_poles`, :func:`fast_poles`.
Excitation
    :func:`design_excitation` (:data:`KINDS`, :data:`PHASES`): a multisine or smoothed
    PRBS setpoint route that starts and ends at rest and respects amplitude, speed and
    acceleration limits, an :class:`Excitation`.
"""

from pmol.identification._arguments import MAX_ORDER, METHODS
from pmol.identification._band import excited_band
from pmol.identification._empirical import empirical_response
from pmol.identification._excitation import KINDS, PHASES, ExcitationOptions, design_excitation
from pmol.identification._fit import IdentifyOptions, identify
from pmol.identification._model import IdentifiedModel
from pmol.identification._quality import (
    damping,
    fast_poles,
    natural_frequency_hz,
    peak_gain_db,
    resonance,
    resonances_outside_band,
    unsupported_poles,
)
from pmol.identification._segments import LEAD_S, TAIL_S, ground_contact, pick_segments, runs

__all__ = [
    "MAX_ORDER",
    "METHODS",
    "excited_band",
    "empirical_response",
    "ExcitationOptions",
    "KINDS",
    "PHASES",
    "design_excitation",
    "IdentifyOptions",
    "identify",
    "IdentifiedModel",
    "damping",
    "fast_poles",
    "natural_frequency_hz",
    "peak_gain_db",
    "resonance",
    "resonances_outside_band",
    "unsupported_poles",
    "LEAD_S",
    "TAIL_S",
    "ground_contact",
    "pick_segments",
    "runs",
]
