r"""Model-free gradient ILC: the adjoint step measured with two extra flights.

The gradient law (:mod:`pmol.ilc`) needs ``P' e``, the lifted transpose of
the loop applied to the error. For a linear time-invariant loop from rest the
lifted ``P`` is lower-triangular Toeplitz and ``J P J = P'`` (``J`` reverses time),
so ``P' e = J P (J e)``: fly the time-reversed error and reverse what comes out
(Huo et al., "Model-free gradient iterative learning control for non-linear
systems"; IterativeLearningControl2.jl's ``ModelFreeILC``). Each trial ``j``
flies three times, the shift ``s`` entering where the law's signal enters:

1. the trial itself with ``s_j``: the error ``h_j``;
2. a probe at the shift's mean, ``s^ = mean(s_j)`` (per channel, constant over
   the trial): the output ``y^``;
3. a probe at ``s~ = alpha J h_j + s^``: the output ``y~``;

and updates ::

    s_{j+1} = Q ( s_j + (beta / alpha) J (y~ - y^) )

On a linear loop ``y~ - y^ = alpha P J h_j`` exactly (the response to the route
and to ``s^`` cancel), so the step is ``beta P' h_j``, the gradient law with the
*true* loop's adjoint: no model is used. ``s^`` keeps both probes near the
trial's operating point (it matters only for a nonlinear vehicle); ``alpha``
(dimensionless) scales the probe, small enough to stay in the linear range and
large enough to rise above the noise. The measurement noise of both probes
enters the step as ``(beta / alpha) J (n~ - n^)``: its RMS is ``sqrt(2)``
times the noise times ``beta / alpha``, so a larger ``alpha`` lowers it.

The step ``beta`` has the bound of the gradient law for the true loop,
``beta < 2 / ||P_true||_inf^2``; without a model it is a guess, and the law's
model (when one is given) is only used for its default and the convergence
check. The last shift sample moves no output of the trial (``D = 0``) and is
held, as in every pmol law.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError, LearningError

#: extra flights per trial
ROLLOUTS = 2
#: ``rollout(shift (N, c)) -> measured output (N, c)`` (m): one more flight of the trial
Rollout = Callable[[NDArray[np.float64]], NDArray[np.float64]]


def model_free_step(
    s: NDArray[np.float64],
    h: NDArray[np.float64],
    rollout: Rollout | None,
    alpha: float,
    beta: float,
) -> NDArray[np.float64]:
    """``(beta / alpha) J (y~ - y^)`` ``(N, c)`` from the two probe flights.

    Parameters
    ----------
    s
        The shift flown in the trial ``(N, c)`` (m).
    h
        Its measured error ``(N, c)`` (m).
    rollout
        Flies one probe shift and returns the measured output (m).
    alpha, beta
        Probe scale and step (dimensionless).
    """
    if rollout is None or not callable(rollout):
        raise InputError(
            "rollout", "a callable flying a probe shift (law 'model-free' needs 2 per trial)"
        )
    s_hat = np.repeat(np.mean(s, axis=0, keepdims=True), s.shape[0], axis=0)
    y_hat = np.asarray(rollout(s_hat), dtype=float)
    y_probe = np.asarray(rollout(alpha * h[::-1] + s_hat), dtype=float)
    if y_hat.shape != s.shape or y_probe.shape != s.shape:
        raise InputError("rollout", f"outputs of shape {s.shape}", (y_hat.shape, y_probe.shape))
    step = (beta / alpha) * (y_probe - y_hat)[::-1]
    if not np.all(np.isfinite(step)):
        raise LearningError("law 'model-free': a probe flight returned non-finite positions")
    return step
