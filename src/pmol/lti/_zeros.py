"""The one-sample-advance inverse ``inv(z P)`` and the one minimum-phase check.

A strictly proper closed loop ``P = (A, B, C, 0)`` moves its output one sample
after its input; advanced by one sample it is ``z P = (A, B, C A, C B)``, and when
the first Markov parameter ``C B`` is invertible its inverse is again a state-space
system (:meth:`~pmol.lti.DiscreteSS.inverse`) whose poles are the
transmission zeros of ``P`` (and ``m`` at the origin from the advance). The
inverse is a stable recursion exactly when ``P`` is minimum phase: every zero
strictly inside the unit circle, by :data:`UNIT_TOL`.

Every inverse in pmol (the causal inverse, the stable and ZPETC splits, the ILC
``inverse`` law, a vehicle's :meth:`transmission_zeros`) is built and judged
here, so one sample-period model gives one verdict everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pmol.errors import ModelError
from pmol.lti._statespace import DiscreteSS

#: Zeros (eigenvalues) within this distance of the unit circle count as on it.
UNIT_TOL = 1e-9


def split_zeros(z: NDArray, tol: float = UNIT_TOL) -> tuple[NDArray, NDArray, NDArray]:
    """``(inside, on, outside)``: zeros strictly inside, on (within ``tol``) and outside."""
    z = np.asarray(z, dtype=complex)
    mag = np.abs(z)
    on = np.abs(mag - 1.0) <= tol
    return z[(mag < 1.0) & ~on], z[on], z[(mag > 1.0) & ~on]


def format_zeros(z: NDArray) -> str:
    """``[-3.52, 0.5+0.2j]``, largest magnitude first (for messages)."""
    z = np.asarray(z, dtype=complex)
    z = z[np.argsort(-np.abs(z), kind="stable")]
    real = np.abs(z.imag) <= 1e-12 * np.maximum(np.abs(z), 1.0)
    parts = [
        f"{v.real:.6g}" if r else f"{v.real:.6g}{v.imag:+.6g}j"
        for v, r in zip(z, real, strict=True)
    ]
    return "[" + ", ".join(parts) + "]"


@dataclass(frozen=True, eq=False)
class OneStepInverse:
    """``inv(z P)`` and its poles, the zeros of ``P``.

    Attributes
    ----------
    system
        ``inv(z P)`` as a recursion, or ``None`` when ``C B`` is singular (a higher
        relative degree: no one-sample inverse).
    zeros
        Its poles (empty when there is no inverse).
    reason
        Why there is no inverse (empty when there is one).
    """

    system: DiscreteSS | None
    zeros: NDArray[np.complex128]
    reason: str = ""

    @property
    def unstable(self) -> NDArray[np.complex128]:
        """Zeros on or outside the unit circle (the causal inverse would not decay)."""
        return self.zeros[np.abs(self.zeros) >= 1.0 - UNIT_TOL]

    @property
    def on_circle(self) -> NDArray[np.complex128]:
        """Zeros on the unit circle (no bounded inverse of any kind)."""
        return split_zeros(self.zeros)[1]

    @property
    def minimum_phase(self) -> bool:
        """Whether the inverse exists and every zero is strictly inside the unit circle."""
        return self.system is not None and self.unstable.size == 0


def one_step_inverse(P: DiscreteSS, name: str | None = None) -> OneStepInverse:
    """``inv(z P)`` of a square strictly proper ``P`` (see the module doc).

    Raises
    ------
    ModelError
        ``P`` not square or not strictly proper.
    """
    if P.n_inputs != P.n_outputs:
        raise ModelError(f"{P.name}: only a square system can be inverted")
    zP = P.advanced(f"z{P.name}")
    try:
        inv = zP.inverse(name or f"inv(z{P.name})")
    except ModelError as exc:
        return OneStepInverse(None, np.zeros(0, dtype=complex), str(exc))
    return OneStepInverse(inv, inv.poles())
