"""Learning from stored flights: the seed's "learning data file".

Recorded flights of other vehicles (:class:`pmol.io.Flight`, one
per source) are turned into the shift a target vehicle needs on its own route.
A record already flown is a source with ``lead = "all"``: the whole flight is
available, so any preview the filters need is there.

The scaling ``Lambda_k`` between a record's route and the target's route is
read off the data: per axis the least-squares factor between the two routes'
deviations from their start points,
``Lambda_a = <a_rec, a_tgt> / <a_tgt, a_tgt>`` with ``a = r_a - r_a[0]``
(an axis on which neither moves keeps the scale stored in the record). A
record whose route is not a scaled copy of the target's (relative residual
``|a_rec - Lambda_a a_tgt| / max(|a_rec|, |a_tgt|)`` above ``tolerance``) is
refused, naming the record, the axis and both routes' extents.

Output bounds (``geofence_min``, ``geofence_max``, ``max_overshoot``: a geofence box in
the route's coordinates and an overshoot bound, :mod:`pmol.limits`) project the
learned shift onto them by the limits QP (with ``max_shift`` as a bound, not a
saturation): its predicted flight on the target's nominal model, from rest at the
route's first sample, stays inside. Bounds that no shift can meet are refused before
anything is learned.

The robust filter is chosen from the records' noise (``robust_filter="auto"``,
:mod:`pmol.transfer`) and the shift is judged by the flyability guard
(:mod:`pmol.transfer`) before it is returned: a shift that fails it raises
:class:`~pmol.transfer.ShiftRefusedError` unless ``guard="warn"``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError
from pmol.io import Flight
from pmol.lti import IDENTITY, ZeroPhaseFIR
from pmol.models import VehicleModel
from pmol.results import ResultBase
from pmol.signals import EXPLAINED_MIN, fit_percent, rms_error
from pmol.transfer._design import LawFilters, design_term
from pmol.transfer._fusion import FusionReport, inverse_variance_weights
from pmol.transfer._guard import ShiftAssessment, assess_shift, guard_shift
from pmol.transfer._laws import LearnedShift, SourceTerm
from pmol.transfer._robust import RobustChoice, explicit_filter, learn_filtered
from pmol.validate import AXES, options_of

#: the fixes a refused shift's message names (library keywords)
OFFLINE_FIXES = (
    'a low pass (robust_filter="lowpass", cutoff_hz=...)',
    "larger inverse weights (inverse_weights=(w_s, w_d), e.g. (1e-4, 1e-3))",
    "a bound (max_shift=...)",
    'guard="warn" to accept it anyway',
)

if TYPE_CHECKING:
    from pmol.limits import Limits


#: relative residual up to which a record's route counts as a scaled copy of the target's
ROUTE_TOLERANCE = 1e-3


def tracked_part(record: Flight, where: str = "record") -> tuple[Flight, str | None]:
    """The part of a record where its position loop tracked the setpoint.

    A complete record (every sample kept: a simulated flight, a clean log) is
    returned as it is. A record imported from an autopilot log with dropped samples
    (:attr:`~pmol.io.Flight.drop`: ground, other modes, NaN setpoints,
    gaps) is cut to its longest run of samples with one set of tracked axes, across
    mode changes; the axes not tracked there are NaN, and the learner must have no
    model for them (the caller checks). Returns the part and a note (None when
    nothing was cut).
    """
    if record.is_complete:
        return record, None
    segs = record.segments(by_mode=False)
    if not segs:
        raise InputError(
            f"{where}: samples", "a run where the position loop tracked its setpoint", "none"
        )
    best = max(segs, key=lambda s: (len(s.axes), s.n_samples))
    note = (
        f"{where}: learning on samples {best.start}..{best.stop - 1} "
        f"({best.t_start:.2f}-{best.t_end:.2f} s, axes {''.join(best.axes)}), the longest run "
        f"where the position loop tracked its setpoint ({record.n_samples} samples in the record)"
    )
    return record.select(best), note


def _extent(x: NDArray) -> str:
    return f"[{x.min():.4g}, {x.max():.4g}] m"


def route_scale(
    record_ref: NDArray,
    target_ref: NDArray,
    *,
    where: str = "record",
    tolerance: float = ROUTE_TOLERANCE,
    default: NDArray | None = None,
    option: str = "tolerance",
) -> NDArray[np.float64]:
    """Per-axis ``Lambda``: ``record_ref - record_ref[0] ~ Lambda (target_ref - target_ref[0])``.

    On an axis where neither route moves the data say nothing: ``default`` (the
    record's own stored scale) is kept there. ``option`` names the setting that
    relaxes ``tolerance`` in the messages (the CLI passes ``--route-tolerance``).
    """
    rec = np.asarray(record_ref, dtype=float)
    tgt = np.asarray(target_ref, dtype=float)
    a, b = rec - rec[0], tgt - tgt[0]
    lam = np.ones(3) if default is None else np.asarray(default, dtype=float).copy()
    for i, ax in enumerate(AXES):
        nb, na = np.linalg.norm(b[:, i]), np.linalg.norm(a[:, i])
        extents = f"the record's {ax} spans {_extent(rec[:, i])}, the target's {_extent(tgt[:, i])}"
        if nb <= tolerance * max(na, 1e-300) or nb < 1e-9:
            rel = na / max(np.abs(a).max(), np.abs(b).max(), 1e-300) / np.sqrt(len(a))
            if na > 1e-9 and rel > tolerance:
                raise InputError(
                    f"{where}: route {ax}",
                    "no motion, as on the target's route",
                    f"{na / np.sqrt(len(a)):.3g} m RMS",
                    hint=f"{extents}; raise {option} to accept",
                )
            continue
        lam[i] = float(a[:, i] @ b[:, i] / (nb**2))
        resid = np.linalg.norm(a[:, i] - lam[i] * b[:, i]) / max(na, nb)
        if abs(lam[i]) < 1e-9 or resid > tolerance:
            raise InputError(
                f"{where}: route {ax}",
                f"a scaled copy of the target's route (relative residual <= {tolerance:g})",
                f"residual {resid:.3g} with scale {lam[i]:.4g}",
                hint=f"{extents}; raise {option} to accept",
            )
    return lam


def explained_error(model: VehicleModel, route: NDArray, h: NDArray, shift: NDArray) -> float:
    """How much of a record's measured tracking error its model predicts (fit, %).

    ``100 (1 - ||h - e|| / ||h - mean(h)||)`` from ``t_1`` over the model's learned
    axes, with ``h = r - y`` measured and ``e = d - P (d + s)``, ``d = r - r_0``, the
    error the model predicts from rest (m). 100 % when the model explains the error
    exactly; 0 % or less when it explains nothing of it (then a shift learned from
    ``h`` cancels error that no model accounts for).
    """
    dev = route - route[0]
    e = dev - model.discrete.run(dev + shift)
    m = model.learned_axes
    fit = fit_percent(list(h[1:, m].T), list(e[1:, m].T))
    return 100.0 if fit == -np.inf else fit  # a constant error: nothing to explain


def weigh_terms(
    law: str,
    target: VehicleModel,
    terms: Sequence[SourceTerm],
    weights: Sequence[float | None] | None,
    *,
    q: ZeroPhaseFIR = IDENTITY,
    inverse_weights: tuple[float, float] = (1e-8, 0.0),
    what: str = "source",
) -> tuple[list[SourceTerm], list[float], FusionReport | None, list[LawFilters]]:
    """The terms with their weights, one per term (``None``: all "auto").

    "Auto" weights are fused by inverse variance of the terms' measured errors
    through their unit-weight filters (:func:`inverse_variance_weights`); given weights
    must sum to 1. Returns the weighted terms, the weights, the fusion report (``None``
    without auto weights) and the unit-weight filters (one per term: the robust
    filter's search predicts from them).
    """
    weights = [None] * len(terms) if weights is None else list(weights)
    if len(weights) != len(terms):
        raise InputError("weights", f"{len(terms)} weights, one per {what}", len(weights))
    unit = [
        design_term(law, target, t.model, t.scale, weight=1.0, q=q, available=t.available,
                    inverse_weights=inverse_weights)
        for t in terms
    ]  # fmt: skip
    fusion = None
    if any(w is None for w in weights):
        fusion = inverse_variance_weights(weights, [t.h for t in terms], unit)
        weights = list(fusion.weights)
    elif not np.isclose(sum(weights), 1.0, atol=1e-9):
        raise InputError("weights", "weights that sum to 1", sum(weights))
    weighted = [
        SourceTerm(t.model, t.scale, t.h, t.s, float(w), t.available, t.name)
        for t, w in zip(terms, weights, strict=True)
    ]
    return weighted, [float(w) for w in weights], fusion, unit


@dataclass
class OfflineLearning(ResultBase):
    """The shift learned from records and what it was built from (:class:`pmol.Result`:
    ``ok`` when the flyability guard passed it; the figure and table are the shift's)."""

    learned: LearnedShift
    scales: list[NDArray[np.float64]]
    weights: list[float]
    fusion: FusionReport | None
    predicted_error: NDArray[np.float64]
    predicted_error_without: NDArray[np.float64]
    warnings: tuple[str, ...] = ()
    robust: RobustChoice | None = None
    guard: ShiftAssessment | None = None
    explained: list[float] = field(default_factory=list)
    constrained: Any = None  # the limits QP's ConstrainedShift with output bounds, else None

    def __post_init__(self) -> None:
        self.warnings = tuple(self.warnings)

    @property
    def shift(self) -> NDArray[np.float64]:
        """The shift (N, 3), m."""
        return self.learned.shift

    @property
    def dt(self) -> float | None:
        """The shift's sample period (s)."""
        return self.learned.dt

    @property
    def ok(self) -> bool:
        """True when the learned shift is ok and the flyability guard passed it."""
        return self.learned.ok and (self.guard is None or self.guard.ok)

    @property
    def message(self) -> str:
        """One line: the predicted RMS error with and without the shift, or the verdict."""
        if self.guard is not None and not self.guard.ok:
            return self.guard.message
        if not self.learned.ok:
            return self.learned.message
        e1, e0 = rms_error(self.predicted_error), rms_error(self.predicted_error_without)
        return (
            f"shift from {len(self.scales)} record(s): predicted RMS error {e0:.4g} m without, "
            f"{e1:.4g} m with it"
        )

    def plot(self):
        """The learned shift's figure."""
        return self.learned.plot()

    def to_frame(self):
        """The learned shift's table."""
        return self.learned.to_frame()


@dataclass(frozen=True)
class LearningOptions:
    """What :func:`learn_from_records` takes besides the records, models, route and
    limits (its keywords; see there)."""

    law: str = "exact"
    weights: Sequence[float | None] | None = None
    robust_filter: str = "auto"
    cutoff_hz: float | None = None
    inverse_weights: tuple[float, float] = (1e-8, 0.0)
    route_tolerance: float = ROUTE_TOLERANCE
    guard: str = "refuse"
    fixes: Sequence[str] = ()
    names: Mapping[str, str] | None = None
    envelope: Any = "auto"
    uncertainty: Any = None


def target_envelope(envelope: Any, target: VehicleModel, records: Sequence = ()) -> Any:
    """The target's envelope: a :class:`~pmol.limits.FlightEnvelope`, an airframe's name,
    ``"auto"`` (the target's name where it is an airframe, else None) or None; with the
    limits the PX4 / ArduPilot parameters of the target's own records set
    (:func:`pmol.limits.envelope_from_parameters`: ``auto`` then starts from ``px4`` or
    ``ardupilot``)."""
    from pmol.limits import AIRFRAMES, FlightEnvelope, envelope_from_parameters, envelope_of

    params: dict[str, float] = {}
    for rec in records:
        if rec.vehicle == target.name:
            notes = ((rec.meta or {}).get("import") or {}).get("notes") or {}
            params.update(notes.get("parameters") or {})
    if envelope is None:
        return None
    if isinstance(envelope, FlightEnvelope):
        env = envelope
    elif str(envelope) == "auto":
        env = AIRFRAMES.get(str(target.name).lower())
        if env is None and params:
            env = AIRFRAMES["px4" if any(k.startswith("MPC_") for k in params) else "ardupilot"]
    else:
        env = envelope_of(envelope)
    return env if env is None or not params else envelope_from_parameters(env, params)


def no_envelope_note(name: str) -> str:
    """The warning of a shift judged without a flight envelope."""
    return (
        f"no flight envelope for {name!r} (not a known airframe): its predicted flight "
        "is not checked against speed, acceleration, tilt or lead limits; give one "
        "([envelope] airframe = ... in a scenario, --envelope on the command line)"
    )


def _judge(route, learned: LearnedShift, target, max_shift, box, o, records) -> ShiftAssessment:
    """The physics guard on the learned shift: repaired where it breaks a limit (with
    ``guard="refuse"``), judged as it is otherwise; the repair is in ``learned``'s
    warnings and shift."""
    from pmol.limits import FlightEnvelope

    env = target_envelope(o.envelope, target, records)
    if env is None:
        learned.warnings += (f"target: {no_envelope_note(target.name)}",)
    kw = dict(max_shift=max_shift, axes=learned.axes, output_box=box)
    if o.guard == "warn":
        return assess_shift(
            route, learned.shift, target, saturated_samples=learned.saturated_samples,
            flight=None if env is None else {"envelope": env, "uncertainty": o.uncertainty},
            **kw,
        )  # fmt: skip
    shift, verdict = guard_shift(
        route, learned.shift, target, env or FlightEnvelope(name="none"),
        saturated_samples=learned.saturated_samples, uncertainty=o.uncertainty,
        raw=learned.raw if box is None else None, **kw,
    )  # fmt: skip
    if env is None:
        verdict.flight = None
    if verdict.repair is not None and verdict.repair.status == "repaired":
        learned.shift = shift
        learned.warnings += (f"target: {verdict.repair.message}",)
    return verdict


def learn_from_records(
    records: Sequence,
    models: Mapping[str, VehicleModel],
    target: VehicleModel,
    route: NDArray,
    options: LearningOptions | None = None,
    limits: Limits | None = None,
    **fields: Any,
) -> OfflineLearning:
    """The target's shift on ``route`` (N, 3, absolute, m) from recorded flights.

    Parameters
    ----------
    options, limits, **fields
        The :class:`LearningOptions` and the :class:`~pmol.limits.Limits` (``max_shift``,
        the output bounds), or their fields as keywords (below).
    records
        Flight records of the sources (their ``vehicle`` names a model in ``models``).
    models
        Nominal closed loops by vehicle name.
    target
        The target's nominal closed loop.
    route
        The target's route, sampled at the records' ``dt``.

    Other Parameters
    ----------------
    weights : optional
        One per record, ``None`` for "auto" (default: all auto).
    robust_filter, cutoff_hz : optional
        The robust filter (:data:`pmol.transfer.KINDS`; ``"auto"``: chosen from the
        records' noise) and the cutoff (Hz) of an explicit low pass.
    max_shift : optional
        Saturation (m, per axis); also the flyability guard's bound.
    inverse_weights : optional
        ``(w_s, w_d)`` of the norm-optimal inverse.
    route_tolerance : optional
        Relative residual up to which a record's route is a scaled copy of ``route``.
    guard : optional
        ``"refuse"`` (a shift that fails the flyability guard raises
        :class:`~pmol.transfer.ShiftRefusedError` naming ``fixes``) or ``"warn"``.
    geofence_min, geofence_max, max_overshoot : optional
        Output bounds on the predicted flight (m, a number or one per axis; the geofence
        in the route's coordinates): see the module doc.
    names : optional
        How the bounds' fields are named in messages (the CLI passes its options).
    envelope : optional
        The target's :class:`~pmol.limits.FlightEnvelope` (or an airframe's name; default
        ``"auto"``: the target's name where it is one of :data:`pmol.limits.AIRFRAMES`,
        else none, with a warning): the physics guard checks the shift's predicted flight
        against it and, with ``guard="refuse"``, repairs a shift that breaks a limit to
        the constrained optimum (:func:`pmol.transfer.guard_shift`); ``None``: no
        envelope.
    uncertainty : optional
        The target model's :class:`~pmol.models.UncertaintyWeight` (the band the
        predicted flight is checked with).

    """
    from pmol.limits import Limits

    lim_names = {f.name for f in dataclasses.fields(Limits)}
    lim = options_of(
        Limits, limits, {k: v for k, v in fields.items() if k in lim_names}, "learn_from_records"
    )
    o = options_of(
        LearningOptions, options, {k: v for k, v in fields.items() if k not in lim_names},
        "learn_from_records",
    )  # fmt: skip
    law, weights, robust_filter, cutoff_hz = o.law, o.weights, o.robust_filter, o.cutoff_hz
    inverse_weights, route_tolerance, guard = o.inverse_weights, o.route_tolerance, o.guard
    fixes, names = o.fixes, o.names
    max_shift, geofence_min, geofence_max = lim.max_shift, lim.geofence_min, lim.geofence_max
    max_overshoot = lim.max_overshoot
    if guard not in ("refuse", "warn"):
        raise InputError("guard", 'one of ["refuse", "warn"]', guard)
    route = np.asarray(route, dtype=float)
    N = route.shape[0]
    q = (
        explicit_filter("lowpass", cutoff_hz, target.dt).q
        if robust_filter == "lowpass"
        else IDENTITY
    )
    if not records:
        raise InputError("records", "at least one flight record", 0)
    bounds = {"geofence_min": geofence_min, "geofence_max": geofence_max,
              "max_overshoot": max_overshoot}  # fmt: skip
    bounds = {k: v for k, v in bounds.items() if v is not None}
    box = None
    if bounds:  # refused before anything is learned: the QP on the zero shift decides
        from pmol.limits import constrain_shift, output_box

        box = output_box(route, route[0], names=names, **bounds)
        lim_kw = dict(max_shift=max_shift, start=route[0], names=names, **bounds)
        constrain_shift(target, route, np.zeros_like(route), target.dt, **lim_kw)
    terms, scales, rec_refs = [], [], []
    for k, rec in enumerate(records):
        where = f"record {k} ({rec.vehicle})"
        if rec.vehicle not in models:
            raise InputError(
                f"{where}: vehicle", f"one of the models {sorted(models)}", rec.vehicle
            )
        if not np.isclose(rec.dt, target.dt, rtol=1e-6):
            raise InputError(f"{where}: dt", f"the route's dt = {target.dt} s", rec.dt)
        if rec.route.shape[0] < N:
            raise InputError(f"{where}: samples", f"at least the route's {N}", rec.route.shape[0])
        ref, pos, shift = rec.route[:N], rec.pos[:N], rec.shift[:N]
        blank = ~np.all(np.isfinite(np.hstack([ref, pos, shift])).reshape(N, 3, 3), axis=(0, 1))
        model = models[rec.vehicle]
        for i in np.flatnonzero(blank):
            if model.learned_axes[i]:
                raise InputError(
                    f"{where}: axis {AXES[i]}",
                    f"data on every sample where the model of {rec.vehicle!r} has that axis",
                    "dropped samples (not position tracking)",
                    hint="cut the record to a tracked segment (pmol.transfer."
                    "tracked_part), or list the axis in identification.not_identified",
                )
        if blank.any():  # no data and no model: nothing is learned there
            ref, pos, shift = (np.where(blank, 0.0, a) for a in (ref, pos, shift))
        lam = route_scale(
            ref,
            route,
            where=where,
            default=rec.scale,
            tolerance=route_tolerance,
            option="route_tolerance" if not fixes else "--route-tolerance",
        )
        scales.append(lam)
        terms.append(SourceTerm(model, lam, ref - pos, shift, 1.0, None, f"record{k}"))
        rec_refs.append(ref)
    terms, weights, fusion, unit = weigh_terms(
        law, target, terms, weights, q=q, inverse_weights=inverse_weights, what="record"
    )
    learned, choice = learn_filtered(
        law,
        target,
        terms,
        kind=robust_filter,
        cutoff_hz=cutoff_hz,
        route=route,
        max_shift=None if box is not None else max_shift,  # with bounds: a QP bound
        bound_m=max_shift,
        inverse_weights=inverse_weights,
        unit=unit if robust_filter == "auto" else None,
    )
    constrained = None
    if box is not None:
        constrained = constrain_shift(target, route, learned.raw, target.dt, **lim_kw)
        learned.shift = constrained.shift
        if constrained.solver.status != "not needed":
            learned.warnings += (
                f"target: the shift was projected onto the bounds by a QP "
                f"({constrained.active_samples + constrained.output_active_samples} active "
                f"bound samples, nominal tracking cost {constrained.cost_unconstrained:.3g} -> "
                f"{constrained.cost_constrained:.3g} m^2)",
            )
    verdict = _judge(route, learned, target, max_shift, box, o, records)
    dev = route - route[0]
    e_with = dev - target.discrete.run(dev + learned.shift)
    e_without = dev - target.discrete.run(dev)
    warnings = list(learned.warnings)
    explained = [explained_error(t.model, rec_refs[k], t.h, t.s) for k, t in enumerate(terms)]
    if verdict.error_worse:
        for k, fit in enumerate(explained):
            if fit < EXPLAINED_MIN:
                verdict.problems.append(
                    f"record {k} ({records[k].vehicle}): its model explains {fit:.0f} % of its "
                    "measured tracking error (fit of r - y, from t_1), so the shift would cancel "
                    "error no model predicts (wind, disturbances, noise, a start off the route): "
                    "identify that vehicle from an excited flight (pmol excite)"
                )
    if not verdict.ok:
        if guard == "refuse":
            verdict.enforce(fixes=fixes or OFFLINE_FIXES, where="target")
        warnings.append(f"target: written although {verdict.problem_text()} (guard = warn)")
    return OfflineLearning(
        learned, scales, weights, fusion, e_with, e_without, warnings, choice, verdict, explained,
        constrained,
    )  # fmt: skip
