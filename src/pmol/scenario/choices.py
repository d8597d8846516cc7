"""The choice lists of the scenario file and the command line, in one place.

Each list is imported from the module that implements the choices (its
registry), never copied: the scenario parser, the command line's ``choices=``
and the README take them from here.
"""

from __future__ import annotations

from pmol.ilc.laws import GAINS as ILC_GAINS
from pmol.ilc.laws import KINDS as ILC_LAWS
from pmol.inverse import METHODS as INVERSES
from pmol.references import SHAPES
from pmol.transfer.laws import LAWS as TRANSFER_LAWS
from pmol.transfer.robust import KINDS as ROBUST_FILTERS

__all__ = [
    "INVERSES",
    "ILC_LAWS",
    "ILC_GAINS",
    "ILC_OPTIONS",
    "SHAPES",
    "TRANSFER_LAWS",
    "ROBUST_FILTERS",
    "ITERATION_STARTS",
    "ILC_ENTRIES",
    "UNCERTAINTY_KINDS",
]

#: ``[iterations] start``
ITERATION_STARTS = ("transfer", "zero")
#: ``[iterations] entry``: where the learned signal enters (:data:`pmol.ilc.trials.ENTRIES`)
ILC_ENTRIES = ("setpoint", "input")
#: ``[learning] uncertainty.kind``
UNCERTAINTY_KINDS = ("multiplicative",)
#: ``[iterations] gains`` keys every law takes besides its own gains (:data:`ILC_GAINS`)
ILC_OPTIONS = ("q_hz",)
