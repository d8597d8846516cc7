"""Iterative learning control: a vehicle learns its shift over repeated trials of one route.

Trials
    :func:`run_trials` (fly, update the shift, fly again; :class:`TrialOptions`) gives a
    :class:`TrialsResult` (each trial a :class:`pmol.Flight`: :attr:`TrialsResult.flights`);
    :func:`rms_error`. Constrained trials: :class:`TrialBounds`, :func:`constrained_update`
    (one QP per trial through :func:`pmol.limits.solve_tracking_qp`), :class:`TrialActivity`.
    Noise: :func:`choose_q` (the Q-filter from the data, a :class:`QChoice`); the trials
    file every trial is appended to as it ends: :class:`TrialsFile`, :func:`read_trials`.
The laws
    :class:`IlcLaw` (``"pd"``, ``"norm-optimal"``, ``"gradient"``, ``"model-free"``;
    :data:`KINDS`, :data:`GAINS`, :data:`GAIN_CHECKS`), :class:`NormOptimalSolver`
    (the lifted Riccati solution), the gradient law's :func:`adjoint`,
    :func:`step_bound`, :func:`hinf_norm`, :func:`lifted_norm`, and
    :func:`block_toeplitz`.
Time-varying models
    :class:`LtvModel`, :class:`LtvIlcLaw`, :func:`ltv_norm_optimal`,
    :func:`run_ltv_trials`; :func:`rotorpy_linearizer` and :func:`rotorpy_predictor`
    (the RotorPy loop linearised about each trial).
Convergence
    :func:`ilc_convergence` (an :class:`IlcConvergence`): the frequency-domain and lifted
    conditions of a law on a model.
"""

from pmol.ilc._constrained import TrialActivity, TrialBounds, UpdateOptions, constrained_update
from pmol.ilc._convergence import IlcConvergence, ilc_convergence
from pmol.ilc._gradient import adjoint, hinf_norm, lifted_norm, step_bound
from pmol.ilc._laws import GAIN_CHECKS, GAINS, KINDS, IlcGains, IlcLaw, block_toeplitz
from pmol.ilc._ltv import (
    LtvIlcLaw,
    LtvModel,
    ltv_norm_optimal,
    rotorpy_linearizer,
    rotorpy_predictor,
    run_ltv_trials,
)
from pmol.ilc._noise import QChoice, TrialsFile, choose_q, read_trials
from pmol.ilc._norm_optimal import NormOptimalSolver
from pmol.ilc._trials import TrialOptions, TrialsResult, run_trials

__all__ = [
    "IlcConvergence",
    "TrialActivity",
    "TrialBounds",
    "UpdateOptions",
    "constrained_update",
    "ilc_convergence",
    "adjoint",
    "hinf_norm",
    "lifted_norm",
    "step_bound",
    "GAINS",
    "GAIN_CHECKS",
    "IlcGains",
    "IlcLaw",
    "KINDS",
    "block_toeplitz",
    "LtvIlcLaw",
    "LtvModel",
    "ltv_norm_optimal",
    "rotorpy_linearizer",
    "rotorpy_predictor",
    "run_ltv_trials",
    "QChoice",
    "TrialsFile",
    "choose_q",
    "read_trials",
    "NormOptimalSolver",
    "TrialOptions",
    "TrialsResult",
    "run_trials",
]
