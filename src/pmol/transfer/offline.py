"""Learning from stored flights: the seed's "learning data file".

Recorded flights of other vehicles (:class:`pmol.io.records.FlightRecord`, one
per source) are turned into the shift a target vehicle needs on its own route.
A record already flown is a source with ``lead = "all"``: the whole flight is
available, so any preview the filters need is there.

The scaling ``Lambda_k`` between a record's route and the target's route is
read off the data: per axis the least-squares factor between the two routes'
deviations from their start points (an axis on which neither moves keeps the
scale stored in the record). A
record whose route is not a scaled copy of the target's (relative residual above
``tolerance``) is refused, naming the record and the axis.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError
from pmol.lti.zerophase import IDENTITY, ZeroPhaseFIR
from pmol.models.vehicle import AXES, VehicleModel
from pmol.transfer.fusion import FusionReport, inverse_variance_weights
from pmol.transfer.laws import LearnedShift, SourceTerm, design_term, learn_shift

__all__ = ["route_scale", "OfflineLearning", "learn_from_records"]


def route_scale(
    record_ref: NDArray,
    target_ref: NDArray,
    *,
    where: str = "record",
    tolerance: float = 1e-3,
    default: NDArray | None = None,
) -> NDArray[np.float64]:
    """Per-axis ``Lambda``: ``record_ref - record_ref[0] ~ Lambda (target_ref - target_ref[0])``.

    On an axis where neither route moves the data say nothing: ``default`` (the
    record's own stored scale) is kept there.
    """
    a = np.asarray(record_ref, dtype=float) - record_ref[0]
    b = np.asarray(target_ref, dtype=float) - target_ref[0]
    lam = np.ones(3) if default is None else np.asarray(default, dtype=float).copy()
    for i, ax in enumerate(AXES):
        nb, na = np.linalg.norm(b[:, i]), np.linalg.norm(a[:, i])
        if nb < 1e-9:
            if na > 1e-6:
                raise InputError(
                    f"{where}: route {ax}",
                    "no motion, as on the target's route",
                    f"{na / np.sqrt(len(a)):.3g} m RMS",
                )
            continue
        lam[i] = float(a[:, i] @ b[:, i] / (nb**2))
        resid = np.linalg.norm(a[:, i] - lam[i] * b[:, i]) / max(na, nb)
        if abs(lam[i]) < 1e-9 or resid > tolerance:
            raise InputError(
                f"{where}: route {ax}",
                f"a scaled copy of the target's route (relative residual <= {tolerance:g})",
                f"residual {resid:.3g} with scale {lam[i]:.4g}",
            )
    return lam


@dataclass
class OfflineLearning:
    """The shift learned from records and what it was built from."""

    learned: LearnedShift
    scales: list[NDArray[np.float64]]
    weights: list[float]
    fusion: FusionReport | None
    predicted_error: NDArray[np.float64]
    predicted_error_without: NDArray[np.float64]
    warnings: list[str] = field(default_factory=list)

    @property
    def shift(self) -> NDArray[np.float64]:
        """The shift (N, 3), m."""
        return self.learned.shift


def learn_from_records(
    records: Sequence,
    models: Mapping[str, VehicleModel],
    target: VehicleModel,
    route: NDArray,
    *,
    law: str = "exact",
    weights: Sequence[float | None] | None = None,
    q: ZeroPhaseFIR = IDENTITY,
    max_shift: float | None = None,
) -> OfflineLearning:
    """The target's shift on ``route`` (N, 3, absolute, m) from recorded flights.

    Parameters
    ----------
    records
        Flight records of the sources (their ``vehicle`` names a model in ``models``).
    models
        Nominal closed loops by vehicle name.
    target
        The target's nominal closed loop.
    route
        The target's route, sampled at the records' ``dt``.
    weights
        One per record, ``None`` for "auto" (default: all auto).
    """
    route = np.asarray(route, dtype=float)
    N = route.shape[0]
    if not records:
        raise InputError("records", "at least one flight record", 0)
    weights = [None] * len(records) if weights is None else list(weights)
    if len(weights) != len(records):
        raise InputError("weights", f"{len(records)} weights, one per record", len(weights))
    terms, scales, unit = [], [], []
    for k, rec in enumerate(records):
        where = f"record {k} ({rec.vehicle})"
        if rec.vehicle not in models:
            raise InputError(
                f"{where}: vehicle", f"one of the models {sorted(models)}", rec.vehicle
            )
        if not np.isclose(rec.dt, target.dt, rtol=1e-6):
            raise InputError(f"{where}: dt", f"the route's dt = {target.dt} s", rec.dt)
        if rec.ref.shape[0] < N:
            raise InputError(f"{where}: samples", f"at least the route's {N}", rec.ref.shape[0])
        ref, pos, shift = rec.ref[:N], rec.pos[:N], rec.shift[:N]
        lam = route_scale(ref, route, where=where, default=rec.scale)
        scales.append(lam)
        model = models[rec.vehicle]
        terms.append(SourceTerm(model, lam, ref - pos, shift, 1.0, None, f"record{k}"))
        unit.append(design_term(law, target, model, lam, weight=1.0, q=q))
    fusion = None
    if any(w is None for w in weights):
        fusion = inverse_variance_weights(weights, [t.h for t in terms], unit)
        weights = list(fusion.weights)
    elif not np.isclose(sum(weights), 1.0, atol=1e-9):
        raise InputError("weights", "weights that sum to 1", sum(weights))
    terms = [
        SourceTerm(t.model, t.scale, t.h, t.s, w, None, t.name)
        for t, w in zip(terms, weights, strict=True)
    ]
    learned = learn_shift(law, target, terms, q=q, max_shift=max_shift)
    dev = route - route[0]
    e_with = dev - target.discrete.run(dev + learned.shift)
    e_without = dev - target.discrete.run(dev)
    return OfflineLearning(
        learned, scales, weights, fusion, e_with, e_without, list(learned.warnings)
    )
