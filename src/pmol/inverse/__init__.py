"""Bounded inverses of a vehicle's closed loop ``z P``: what a learning law inverts.

* :func:`make_inverse`: an inverse by name (:data:`METHODS`: ``"causal"``,
  ``"stable"``, ``"zpetc"``, ``"norm-optimal"``), checked against the system (square,
  strictly proper) and the preview available;
* :class:`Inverse`: what every inverse offers (apply to a whole record or sample by
  sample with preview, its preview need, its report).

The inverses are built as causal-plus-anticausal operators under the preview rule
(stable/unstable zeros split; Tomizuka's zero-phase-error tracking controller per axis)
or by LQ tracking with preview (norm-optimal).
"""

from pmol.inverse._base import Inverse
from pmol.inverse._registry import METHODS, make_inverse

__all__ = [
    "Inverse",
    "METHODS",
    "make_inverse",
]
