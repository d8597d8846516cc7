r"""Norm-optimal ILC update: the LQ-tracking solver of :mod:`pmol.lti.lq` on one trial.

The norm-optimal update of a trial of ``N`` samples is the minimiser ::

    du = argmin  ||e - Pa du||^2 + lam ||du||^2 + mu ||D du||^2
       = (Pa' Pa + lam I + mu D' D)^-1 Pa' e

with ``Pa`` the lifted one-sample-advanced closed loop ``z P`` (lower block
Toeplitz, ``Pa[t, s] = C A^(t-s) B``), ``e`` the advanced error and ``D`` the
lifted first difference ``(D du)[t] = du[t] - du[t-1]`` with ``du[-1] = 0``
(dimensionless: it penalises the sample-to-sample change of the update).

``Pa`` is dense, so the lifted solve costs ``O(N^3)``. The same minimiser is the
finite-horizon LQ tracking problem of :class:`pmol.lti.lq.LQTracking` for
``G = z P`` with ``input_weight = lam`` and ``rate_weight = mu`` (the very solver
of the norm-optimal inverse): a backward Riccati recursion for the gains (once
per law, whatever the trial length), then per trial one backward pass for the
co-state and one forward pass, linear in ``N``. No approximation is made: the
result equals the lifted solve to rounding (the tests compare both, and check
the normal-equation residual at ``N = 60 000``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.lti.lq import LQTracking
from pmol.lti.statespace import DiscreteSS

__all__ = ["NormOptimalSolver"]


class NormOptimalSolver:
    """Exact norm-optimal update for one advanced loop, weights and trial length.

    Parameters
    ----------
    advanced
        ``z P``: the one-sample-advanced closed loop (``D = C B``), ``m`` inputs,
        ``p`` outputs.
    samples
        Trial length ``N``.
    lam
        Weight of ``||du||^2`` (dimensionless, > 0 unless ``C B`` has full
        column rank).
    mu
        Weight of ``||D du||^2`` (dimensionless, >= 0).
    lq
        The solver for these weights, if already built (it does not depend on ``N``).
    """

    def __init__(
        self,
        advanced: DiscreteSS,
        samples: int,
        lam: float,
        mu: float = 0.0,
        *,
        lq: LQTracking | None = None,
    ) -> None:
        if samples < 1:
            raise InputError("samples", "a positive number of samples", samples)
        self.samples = int(samples)
        self.lam = float(lam)
        self.mu = float(mu)
        self.n_inputs = advanced.n_inputs
        self.n_outputs = advanced.n_outputs
        self.lq = lq or LQTracking(advanced, input_weight=self.lam, rate_weight=self.mu)

    def solve(self, e: ArrayLike) -> NDArray[np.float64]:
        """The minimiser ``du`` ``(N, m)`` for the advanced error ``e`` ``(N, p)``."""
        e = np.asarray(e, dtype=float)
        N = self.samples
        if e.shape != (N, self.n_outputs):
            raise InputError("e", f"an array of shape ({N}, {self.n_outputs})", e.shape)
        return self.lq.solve(e)
