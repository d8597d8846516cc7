"""Who learns from whom in a scenario.

One definition shared by the batch runner (:func:`pmol.scenario.run_scenario`)
and the live learner (:class:`pmol.live.LearnerNode`), so that both learn from the same
terms and design the same filters from them:

* a *learner* is the target or a source that ``learns_from`` earlier sources (a relay);
* its *terms* are the sources it learns from, each with its route scaling relative to
  the learner's, its weight and its lead over the learner (samples of preview).

The batch runner turns the terms into :class:`~pmol.transfer.SourceTerm` (with
the flights' data), the live learner into :class:`~pmol.transfer.LiveSource`;
both designs go through :func:`pmol.transfer.design_term` with the same arguments.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError
from pmol.models import VehicleModel
from pmol.scenario._spec import Scenario
from pmol.sim import Simulator, make_simulator


def source_name(sc: Scenario, index: int) -> str:
    """The name of source ``index`` (``[[sources]] name``, default ``source<index>``)."""
    return sc.sources[index].name or f"source{index}"


def simulator_of(sc: Scenario, vehicle: str) -> Simulator:
    """What flies ``vehicle``: its ``[truth.vehicles]`` entry, else its nominal model."""
    return make_simulator(vehicle, sc.truth_of(vehicle), sc.dt)


def _relative_available(lead_src: int | None, lead_learner: int | None) -> int | None:
    if lead_src is None:
        return None
    if lead_learner is None:  # pragma: no cover - rejected by the parser
        raise AssertionError("a recorded source cannot learn from a live one")
    return lead_src - lead_learner


@dataclass(frozen=True)
class TermSpec:
    """One source term of a learner.

    Attributes
    ----------
    source
        Index of the source in the scenario.
    name
        The source's name (``source<k>`` unless the scenario names it).
    model
        The source's nominal model.
    scale
        ``Lambda_k`` relative to the learner's route (3,).
    weight
        ``w_k`` in the learner's sum.
    available
        The source's lead over the learner (samples; ``None``: recorded).
    """

    source: int
    name: str
    model: VehicleModel
    scale: NDArray[np.float64]
    weight: float
    available: int | None


@dataclass(frozen=True)
class LearnerSpec:
    """A vehicle that learns: the target (``source=None``) or a relay source."""

    name: str
    vehicle: str
    source: int | None
    terms: tuple[TermSpec, ...]


def learner_terms(
    sc: Scenario, learner: int | None, weights: Sequence[float] | None = None
) -> list[TermSpec]:
    """The terms of learner ``learner`` (a source index, or ``None`` for the target).

    ``weights`` are the target's weights (default: the scenario's; ``"auto"`` weights
    must be resolved first). A relay learns from its ``learns_from`` sources with equal
    weights.
    """
    if learner is None:
        w = [s.weight for s in sc.sources] if weights is None else list(weights)
        if any(x is None for x in w):
            raise InputError(
                "sources[].weight",
                'resolved weights (no "auto" left)',
                [s.weight for s in sc.sources],
            )
        return [
            TermSpec(
                source=spec.index,
                name=source_name(sc, spec.index),
                model=sc.vehicles[spec.vehicle],
                scale=np.asarray(spec.scale, dtype=float),
                weight=float(wk),
                available=spec.lead,
            )
            for spec, wk in zip(sc.sources, w, strict=True)
        ]
    spec = sc.sources[learner]
    return [
        TermSpec(
            source=i,
            name=source_name(sc, i),
            model=sc.vehicles[sc.sources[i].vehicle],
            scale=sc.sources[i].scale / spec.scale,
            weight=1.0 / len(spec.learns_from),
            available=_relative_available(sc.sources[i].lead, spec.lead),
        )
        for i in spec.learns_from
    ]


def learners(sc: Scenario, weights: Sequence[float] | None = None) -> list[LearnerSpec]:
    """Every learner of ``sc`` in the order they fly: the relays, then the target."""
    out = [
        LearnerSpec(source_name(sc, s.index), s.vehicle, s.index, tuple(learner_terms(sc, s.index)))
        for s in sc.sources
        if s.learns_from
    ]
    out.append(LearnerSpec("target", sc.target, None, tuple(learner_terms(sc, None, weights))))
    return out
