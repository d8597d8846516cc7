"""Transfer learning: a target vehicle learns its setpoint shift from other vehicles' flights.

The law
    :func:`design_term` (:data:`LAWS`: ``"seed"``, ``"exact"``) designs a
    :class:`SourceTerm` per source vehicle (:class:`LawFilters`); :func:`combine_terms`
    applies the terms to the sources' flights (:func:`apply_term`, :func:`ramp_in`,
    :func:`hold_last`, :func:`learned_axes`, :func:`term_warnings`, :func:`finish_shift`)
    and gives a
    :class:`LearnedShift`.
From records
    :func:`learn_from_records` (flights of the sources, an optional route, limits): the
    whole offline flow, an :class:`OfflineLearning`; :func:`tracked_part`,
    :func:`explained_error`, :data:`ROUTE_TOLERANCE`; :func:`weigh_terms` (given or
    inverse-variance weights).
Robust filters
    :func:`learn_filtered` (:data:`KINDS` of Q filter, :class:`RobustChoice`,
    :class:`CausalLowpass`, :func:`explicit_filter`, :func:`noise_level`); fusion of
    several sources by :func:`inverse_variance_weights` (:class:`FusionReport`).
Streaming
    :class:`StreamingTerm`, :class:`StreamingLearner`, :class:`LiveSource`: the same law
    sample by sample, for live flight.
Checks
    :func:`convergence_check` (:class:`ConvergenceReport`); :func:`assess_shift`
    (:class:`ShiftAssessment`, :class:`ShiftRefusedError`, :func:`route_excursion`,
    :data:`CHATTER_FRACTION`): the guard against a shift that would do harm, with the
    physics guard on the predicted flight; :func:`guard_shift` (the guard with repair to
    the constrained optimum, :data:`EXPLAIN_FACTOR`).
"""

from pmol.transfer._convergence import ConvergenceReport, convergence_check
from pmol.transfer._design import LAWS, LawFilters, design_term
from pmol.transfer._fusion import FusionReport, inverse_variance_weights
from pmol.transfer._guard import (
    CHATTER_FRACTION,
    EXPLAIN_FACTOR,
    ShiftAssessment,
    ShiftRefusedError,
    assess_shift,
    guard_shift,
    route_excursion,
)
from pmol.transfer._laws import (
    LearnedShift,
    SourceTerm,
    apply_term,
    combine_terms,
    finish_shift,
    hold_last,
    learned_axes,
    ramp_in,
    term_warnings,
)
from pmol.transfer._offline import (
    ROUTE_TOLERANCE,
    LearningOptions,
    OfflineLearning,
    explained_error,
    learn_from_records,
    no_envelope_note,
    target_envelope,
    tracked_part,
    weigh_terms,
)
from pmol.transfer._robust import (
    KINDS,
    CausalLowpass,
    FilterOptions,
    RobustChoice,
    explicit_filter,
    learn_filtered,
    noise_level,
)
from pmol.transfer._streaming import LiveSource, StreamingLearner, StreamingTerm

__all__ = [
    "OfflineLearning",
    "ConvergenceReport",
    "convergence_check",
    "LAWS",
    "LawFilters",
    "design_term",
    "FusionReport",
    "inverse_variance_weights",
    "CHATTER_FRACTION",
    "ShiftAssessment",
    "ShiftRefusedError",
    "assess_shift",
    "guard_shift",
    "EXPLAIN_FACTOR",
    "route_excursion",
    "LearnedShift",
    "SourceTerm",
    "apply_term",
    "finish_shift",
    "hold_last",
    "combine_terms",
    "learned_axes",
    "ramp_in",
    "term_warnings",
    "LearningOptions",
    "ROUTE_TOLERANCE",
    "explained_error",
    "learn_from_records",
    "no_envelope_note",
    "target_envelope",
    "tracked_part",
    "weigh_terms",
    "CausalLowpass",
    "FilterOptions",
    "KINDS",
    "RobustChoice",
    "explicit_filter",
    "learn_filtered",
    "noise_level",
    "LiveSource",
    "StreamingLearner",
    "StreamingTerm",
]
