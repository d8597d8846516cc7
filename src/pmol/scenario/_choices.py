"""The choice lists of the scenario file and the command line, in one place.

Each list is imported from the module that implements the choices (its
registry), never copied: the scenario parser, the command line's ``choices=``
and the README take them from here.
"""

from __future__ import annotations

from pmol import ilc, inverse, references, transfer

#: ``[learning] inverse``
INVERSES = inverse.METHODS
#: ``[iterations] law``
ILC_LAWS = ilc.KINDS
#: ``[iterations] gains``: the gains of each law
ILC_GAINS = ilc.GAINS
#: ``[reference] shape``
SHAPES = references.SHAPES
#: ``[learning] law``
TRANSFER_LAWS = transfer.LAWS
#: ``[learning] robust.filter``
ROBUST_FILTERS = transfer.KINDS
#: ``[iterations] start``
ITERATION_STARTS = ("transfer", "zero")
#: ``[iterations] entry``: where the learned signal enters (:data:`pmol.ilc.ENTRIES`)
ILC_ENTRIES = ("setpoint", "input")
#: ``[learning] uncertainty.kind``
UNCERTAINTY_KINDS = ("multiplicative",)
#: ``[iterations] gains`` keys every law takes besides its own gains (:data:`ILC_GAINS`)
ILC_OPTIONS = ("q_hz",)
