"""What a live flight of a scenario is: its nodes, its learners, the learner's options.

:func:`live_names` (every node), :func:`learner_names` (the vehicles that learn),
:func:`split_learners` (a fleet over several learner nodes), :func:`check_live_scenario`
(what cannot be flown live), :func:`robust_choices` (the robust filter of each learner);
:class:`LearnerOptions` and :class:`ShedPolicy` (a learner node's options, see
:mod:`pmol.live._learner`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from pmol.errors import InputError
from pmol.live._wire import LEARNER, TARGET, check_name
from pmol.scenario import Scenario, learners, source_name
from pmol.transfer import RobustChoice, explicit_filter

__all__ = [
    "LearnerOptions",
    "ShedPolicy",
    "live_names",
    "learner_names",
    "split_learners",
    "check_live_scenario",
    "robust_choices",
    "DEFAULT_MAX_ERROR",
]

#: Default largest plausible distance (m) between a sample's position and its route.
DEFAULT_MAX_ERROR = 20.0


def check_live_scenario(sc: Scenario) -> None:
    """Refuse what cannot be flown live: recorded sources and ``"auto"`` weights."""
    for spec in sc.sources:
        if spec.lead is None:
            raise InputError(
                f"sources[{spec.index}].lead",
                'a lead in samples for a live flight (a "all" source is a recorded flight: '
                "use pmol learn)",
                "all",
            )
        if spec.weight is None:
            raise InputError(
                f"sources[{spec.index}].weight",
                'a fixed weight for a live flight ("auto" needs the whole flights)',
                "auto",
            )
    if sc.iterations.trials:
        raise InputError(
            "iterations.trials", "0 for a live flight (trials are batch)", sc.iterations.trials
        )
    for k in range(len(sc.sources)):
        name = source_name(sc, k)
        check_name(f"sources[{k}].name", name)
        if name in (TARGET, LEARNER):
            raise InputError(
                f"sources[{k}].name", f"a name other than {TARGET!r} and {LEARNER!r}", name
            )


def robust_choices(sc: Scenario) -> dict[str, RobustChoice]:
    """Each learner's robust filter: the scenario's, or with ``"auto"`` the batch run's.

    ``"auto"`` chooses the filter from whole flights (:mod:`pmol.transfer`): live,
    the learner takes the choice ``pmol run`` makes on the scenario's own simulation
    (its truth and noise), before the flight.
    """
    if sc.learning.robust_filter != "auto":
        choice = explicit_filter(sc.learning.robust_filter, sc.learning.cutoff_hz, sc.dt)
        return {spec.name: choice for spec in learners(sc)}
    from pmol.scenario import run_scenario

    batch = run_scenario(sc, guard="warn")
    return {
        spec.name: batch.robust["target" if spec.source is None else f"source{spec.source}"]
        for spec in learners(sc)
    }


def live_names(sc: Scenario) -> list[str]:
    """Every node of a live flight: the learner, the target and the sources."""
    return [LEARNER, TARGET] + [source_name(sc, k) for k in range(len(sc.sources))]


def learner_names(sc: Scenario) -> list[str]:
    """The vehicles that learn (their names on the wire): the relays, then the target."""
    return [TARGET if spec.source is None else spec.name for spec in learners(sc)]


def split_learners(sc: Scenario, nodes: int) -> list[tuple[str, ...]]:
    """The scenario's learners over ``nodes`` learner nodes, balanced by their sources.

    Greedy: the learner with the most sources first, each to the node with the fewest
    sources so far (ties: the lower node). Deterministic: every node computes the same.
    """
    if isinstance(nodes, bool) or not isinstance(nodes, int) or nodes < 1:
        raise InputError("nodes", "a whole number of learner nodes >= 1", nodes)
    specs = learners(sc)
    names = learner_names(sc)
    load = [0] * nodes
    parts: list[list[str]] = [[] for _ in range(nodes)]
    order = sorted(range(len(specs)), key=lambda j: (-len(specs[j].terms), j))
    for j in order:
        k = min(range(nodes), key=lambda n: (load[n], n))
        parts[k].append(names[j])
        load[k] += len(specs[j].terms)
    return [tuple(n for n in names if n in p) for p in parts]


@dataclass(frozen=True)
class ShedPolicy:
    """When a learner node that cannot keep up sheds sources (see the module doc).

    Attributes
    ----------
    enabled
        False: never shed (the backlog then grows: only for tests and benchmarks of it).
    patience
        Seconds the inbox may stay non-empty before the node counts as behind.
    margin
        Keep the sources whose samples arrive at most this fraction of the rate the
        node handled while behind.
    max_lag
        Seconds (at least ten samples) a paced source's samples may come later than its
        earliest did before the node counts as behind: a backlog upstream of its inbox
        (in Zenoh's threads or the sockets, when the node's process gets too little of
        the processor) that an emptying inbox does not show.
    """

    enabled: bool = True
    patience: float = 1.0
    margin: float = 0.85
    max_lag: float = 0.02

    def __post_init__(self) -> None:
        if not (math.isfinite(self.patience) and self.patience > 0):
            raise InputError("shed.patience", "a positive number of seconds", self.patience)
        if not (0 < self.margin <= 1):
            raise InputError("shed.margin", "a fraction in (0, 1]", self.margin)


@dataclass(frozen=True)
class LearnerOptions:
    """A learner node's options (the defaults suit a loopback or LAN fleet).

    Attributes
    ----------
    window
        Reorder window per source (samples).
    gap_wait
        Seconds a gap may last before the missing samples are asked for (default two
        samples).
    retry
        Seconds between two requests for the same samples (default ten samples, at
        least 20 ms).
    watchdog
        Seconds without a sample after which a source counts as stopped.
    status_period
        Seconds between two status messages.
    max_error
        Largest plausible distance (m, per axis) of a position from its route.
    learners
        The learners (vehicle names: ``target``, relays) this node serves; None: all.
    shed
        When the node sheds load (:class:`ShedPolicy`).
    drop_after
        Seconds a source may stay stopped before its learners go on without it (its
        term leaves, the others' weights are renormalized, as when load is shed; the
        rounds of the others wait for it until then, in memory that grows with the
        time); None: wait for it as long as the flight lasts.
    """

    window: int = 64
    gap_wait: float | None = None
    retry: float | None = None
    watchdog: float = 0.25
    status_period: float = 1.0
    max_error: float = DEFAULT_MAX_ERROR
    learners: tuple[str, ...] | None = None
    shed: ShedPolicy = field(default_factory=ShedPolicy)
    drop_after: float | None = 2.0

    def __post_init__(self) -> None:
        if isinstance(self.window, bool) or not isinstance(self.window, int) or self.window < 1:
            raise InputError("window", "a whole number of samples >= 1", self.window)
        for name in ("watchdog", "status_period", "max_error"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(name, "a positive number", v)
        if self.learners is not None:
            object.__setattr__(self, "learners", tuple(self.learners))
        if self.drop_after is not None and not (
            isinstance(self.drop_after, (int, float)) and self.drop_after > 0
        ):
            raise InputError("drop_after", "a positive number of seconds, or None", self.drop_after)
