r"""Norm-optimal ILC update: the LQ-tracking solver of :mod:`pmol.lti` on one trial.

The norm-optimal update of a trial of ``N`` samples is the minimiser ::

    du = argmin  ||e - Pa du||^2 + lam ||du||^2 + mu ||D du||^2
       = (Pa' Pa + lam I + mu D' D)^-1 Pa' e

with ``Pa`` the lifted one-sample-advanced closed loop ``z P`` (lower block
Toeplitz, ``Pa[t, s] = C A^(t-s) B``), ``e`` the advanced error and ``D`` the
lifted first difference ``(D du)[t] = du[t] - du[t-1]`` with ``du[-1] = 0``
(dimensionless: it penalises the sample-to-sample change of the update).

``Pa`` is dense, so the lifted solve costs ``O(N^3)``. The same minimiser is the
finite-horizon LQ tracking problem of :class:`pmol.lti.LQTracking` for
``G = z P`` with ``input_weight = lam`` and ``rate_weight = mu`` (the very solver
of the norm-optimal inverse): a backward Riccati recursion for the gains (once
per law, whatever the trial length), then per trial one backward pass for the
co-state and one forward pass, linear in ``N``. No approximation is made: the
result equals the lifted solve to rounding (the tests compare both, and check
the normal-equation residual at ``N = 60 000``).

The penalty ``rho`` on the adjusted shift itself (``rho |u_j + du|^2``, the
peer's ``rho``; :class:`~pmol.ilc.IlcLaw` with ``rho > 0``) is the same
solver with ``change_weight = rho`` and ``previous = -u_j``.

Choosing ``lam``, ``rho`` and ``Q`` from the noise level. Per singular mode of
the loop (gain ``|P|``) the law learns with ``g = |P|^2 / (|P|^2 + lam)``: the
error of the mode shrinks by ``1 - g`` per trial and white measurement noise
``sigma`` leaves a floor ``sigma sqrt(g / (2 - g))`` (from
``e_{j+1} = (1 - g) e_j - g n_j``): ``sigma`` itself for ``lam -> 0``,
``sigma / sqrt(3)`` for ``g = 1/2``. So:

1. ``lam``: pick the floor you accept, ``e_f < sigma``; then
   ``g = 2 e_f^2 / (sigma^2 + e_f^2)`` and ``lam = |P_band|^2 (1 / g - 1)``, with
   ``|P_band|`` the loop's gain in the route's band (about 1 for a position loop
   ``Gr``; at most 0.056, its H-infinity norm, for the peer's input loop ``Gu``,
   so ``lam`` scales by the square). It costs ``log(e_f / e_0) / log(1 - g)``
   trials. Noiseless: ``lam = 1e-4 |P_band|^2`` (about one trial).
2. ``rho``: a leak. Each mode keeps ``rho / (|P|^2 + rho)`` of its error and its
   shift is at most ``1 / (2 sqrt(rho))`` times its error: modes with
   ``|P|^2 < rho`` (high frequencies, where model error and noise dominate)
   are not learned. Keep ``rho <= 0.01 |P_band|^2`` (at most 1 % left in band).
3. ``Q``: a zero-phase low pass at the top of the band you trust the model in
   (and where the route has content): it stops the noise that ``lam`` alone lets
   through at frequencies where ``|P|^2 >> lam``.

Measured (``benchmarks/results/ilc/recipe.md``: the peer's reference case, nominal
``Gr``, truth with 50 % more load inertia, 472 samples, RMS true error over trials
20-24): with ``sigma = 5 mm``, ``lam = 1e-4`` gives 15.3 mm, 3x the prediction
(with the truth equal to the model it gives 4.5 mm, below the 5 mm predicted: the
excess is the noise learned in modes where the truth's gain differs) and
``lam = 1e-2`` 6.0 mm (predicted floor 4.95 mm); with ``sigma = 20 mm``,
``lam = 1e-4`` gives 61 mm, ``1e-2`` 15.9 mm and ``1`` 12.2 mm (predicted floor
11.5 mm; 11.7 mm without noise: the bias of slower learning). ``rho = 0.01``
costs 5 % (12.3 vs 11.7 mm without noise) and lowers the largest shift from
0.66 to 0.64 m; ``rho = 0.1`` doubles the error (22 mm) for 0.47 m. A 2 Hz ``Q``
halves the noise of ``lam = 1e-4`` at 20 mm (29 mm) but costs the route's
content above 2 Hz (15 mm without noise).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.lti import DiscreteSS, LQTracking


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
