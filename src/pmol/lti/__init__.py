"""Discrete-time linear systems: the recursions every other package runs on.

Systems
    :class:`DiscreteSS` (a discrete state-space system that runs as a recursion, in
    batch or sample by sample), :func:`block_diag`, :func:`stack_inputs`,
    :func:`static_gain`, :func:`check_dt`; :func:`zoh` / :func:`zoh_matrices` (:func:`expm_small`)
    (zero-order-hold discretisation, scipy's ``cont2discrete``).
Structure
    :func:`channel_groups`, :func:`is_decoupled`, :func:`restrict` (which channels of a
    square system interact); :func:`one_step_inverse`, :class:`OneStepInverse`,
    :func:`split_zeros`, :func:`format_zeros`, :data:`UNIT_TOL` (the one-sample-advance
    inverse and the minimum-phase check).
Filters and preview
    :class:`ZeroPhaseFIR` (:class:`ZeroPhaseStepper` sample by sample), :data:`IDENTITY`,
    :func:`apply_with_preview` (robust Q filters and the preview rule);
    :class:`AntiCausal`, :class:`AnticausalStepper`,
    :func:`needed_preview`, :func:`impulse_l1` (sums over the samples ahead);
    :class:`LQTracking` (LQ tracking with preview: the one Riccati solver).
Streaming
    :class:`Stage`, :class:`CausalStage`, :class:`HeldStage`, :class:`WholeRecord`,
    :class:`Chain`, :class:`Advance` (sample-by-sample stages with preview, in bounded
    memory).
Frequency
    :func:`frequency_grid`, :func:`midpoint_grid` (the grid every frequency-domain check
    evaluates on).
"""

from pmol.lti._anticausal import AntiCausal, AnticausalStepper, impulse_l1, needed_preview
from pmol.lti._coupling import channel_groups, is_decoupled, restrict
from pmol.lti._discretise import expm_small, zoh, zoh_matrices
from pmol.lti._frequency import frequency_grid, midpoint_grid
from pmol.lti._lq import LQTracking
from pmol.lti._statespace import DiscreteSS, block_diag, check_dt, stack_inputs, static_gain
from pmol.lti._stream import Advance, CausalStage, Chain, HeldStage, Ring, Stage, WholeRecord
from pmol.lti._zerophase import IDENTITY, ZeroPhaseFIR, ZeroPhaseStepper, apply_with_preview
from pmol.lti._zeros import UNIT_TOL, OneStepInverse, format_zeros, one_step_inverse, split_zeros

__all__ = [
    "AntiCausal",
    "AnticausalStepper",
    "impulse_l1",
    "needed_preview",
    "channel_groups",
    "is_decoupled",
    "restrict",
    "zoh",
    "zoh_matrices",
    "expm_small",
    "frequency_grid",
    "midpoint_grid",
    "LQTracking",
    "DiscreteSS",
    "block_diag",
    "check_dt",
    "stack_inputs",
    "static_gain",
    "Advance",
    "CausalStage",
    "Chain",
    "HeldStage",
    "Ring",
    "Stage",
    "WholeRecord",
    "IDENTITY",
    "ZeroPhaseFIR",
    "ZeroPhaseStepper",
    "apply_with_preview",
    "OneStepInverse",
    "UNIT_TOL",
    "format_zeros",
    "one_step_inverse",
    "split_zeros",
]
