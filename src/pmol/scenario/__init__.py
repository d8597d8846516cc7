"""Scenarios: one TOML file says what is flown, learned, limited and reported.

Reading
    :func:`load_scenario` (a file) / :func:`parse_scenario` (a dict) give a validated
    :class:`Scenario` (its parts :class:`SourceSpec`, :class:`LearningSpec`,
    :class:`LimitsSpec`, :class:`TruthSpec`, :class:`IterationsSpec`,
    :class:`IdentifySpec`); :func:`load_builtin`, :func:`builtin_names`,
    :func:`builtin_text` (the scenarios shipped with pmol).
Running
    :func:`run_scenario` flies the sources, learns the target's shift, applies the limits
    and the guard, flies the target, and gives a :class:`RunResult` (each flight a
    :class:`pmol.Flight`); :func:`guard_learned` (the physics guard with repair on a learned
    shift); :data:`GUARD_MODES`, :data:`SCENARIO_FIXES`.
Live nodes
    :func:`learners`, :class:`LearnerSpec`, :func:`simulator_of`, :func:`source_name`.
The choice lists
    :data:`INVERSES`, :data:`ILC_LAWS`, :data:`ILC_GAINS`, :data:`SHAPES`,
    :data:`TRANSFER_LAWS`, :data:`ROBUST_FILTERS` (each the registry of the package that
    implements the choices), :data:`ITERATION_STARTS`, :data:`ILC_ENTRIES`,
    :data:`ILC_OPTIONS`, :data:`UNCERTAINTY_KINDS`; :data:`KEYS` (every table and its
    keys); :func:`lowpass_cutoff`.
"""

from pmol.scenario._builtin import builtin_names, builtin_text, load_builtin
from pmol.scenario._checks import lowpass_cutoff
from pmol.scenario._choices import (
    ILC_ENTRIES,
    ILC_GAINS,
    ILC_LAWS,
    ILC_OPTIONS,
    INVERSES,
    ITERATION_STARTS,
    ROBUST_FILTERS,
    SHAPES,
    TRANSFER_LAWS,
    UNCERTAINTY_KINDS,
)
from pmol.scenario._design import LearnerSpec, learners, simulator_of, source_name
from pmol.scenario._result import RunResult
from pmol.scenario._runner import GUARD_MODES, SCENARIO_FIXES, guard_learned, run_scenario
from pmol.scenario._schema import KEYS, load_scenario, parse_scenario
from pmol.scenario._spec import (
    IdentifySpec,
    IterationsSpec,
    LearningSpec,
    LimitsSpec,
    Scenario,
    SourceSpec,
    TruthSpec,
)

__all__ = [
    "builtin_names",
    "builtin_text",
    "load_builtin",
    "lowpass_cutoff",
    "ILC_ENTRIES",
    "ILC_GAINS",
    "ILC_LAWS",
    "ILC_OPTIONS",
    "INVERSES",
    "ITERATION_STARTS",
    "ROBUST_FILTERS",
    "SHAPES",
    "TRANSFER_LAWS",
    "UNCERTAINTY_KINDS",
    "LearnerSpec",
    "learners",
    "simulator_of",
    "source_name",
    "RunResult",
    "GUARD_MODES",
    "SCENARIO_FIXES",
    "run_scenario",
    "guard_learned",
    "KEYS",
    "load_scenario",
    "parse_scenario",
    "IdentifySpec",
    "IterationsSpec",
    "LearningSpec",
    "LimitsSpec",
    "Scenario",
    "SourceSpec",
    "TruthSpec",
]
