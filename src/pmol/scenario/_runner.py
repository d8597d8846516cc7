"""Running a scenario: fly the sources in order, learn, fly the target.

1. The target's reference is the scenario's route; source ``k`` flies
   ``start_k + Lambda_k (r - w_0)``.
2. Sources fly in file order. A source that ``learns_from`` earlier sources
   first learns its own shift from them, by the same law, with the relative
   scaling ``Lambda_i Lambda_k^-1`` and the preview their leads give.
3. The target learns its shift from every source with a non-zero weight and is
   flown with and without it.

Every learner's robust filter is chosen from the data when the scenario leaves it
to ``auto`` (:mod:`pmol.transfer`), and every learned shift passes the
flyability guard (:mod:`pmol.transfer`) before it is flown: a shift that
chatters, leaves the route's excursion or makes the predicted error worse stops
the run (``guard="refuse"``, the default) or is flown with a warning
(``guard="warn"``, ``pmol run --force``).

The learner sees positions with ``[truth] noise_std`` of white noise and uses the
nominal ``[vehicles]`` models; the simulator flies the ``[truth.vehicles]``
models where given.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from pmol.errors import InputError, LearningError
from pmol.io import Flight
from pmol.limits import FlightEnvelope
from pmol.lti import IDENTITY, ZeroPhaseFIR
from pmol.models import UncertaintyWeight
from pmol.progress import Progress, report
from pmol.references import SampledRoute
from pmol.scenario._design import learner_terms
from pmol.scenario._iterations import iterate
from pmol.scenario._result import RunResult
from pmol.scenario._spec import Scenario
from pmol.sim import Simulator, fly, make_simulator, measure
from pmol.transfer import (
    LearnedShift,
    RobustChoice,
    ShiftAssessment,
    SourceTerm,
    assess_shift,
    convergence_check,
    design_term,
    explicit_filter,
    guard_shift,
    inverse_variance_weights,
    learn_filtered,
    no_envelope_note,
)

#: what the flyability guard does with a shift that fails it
GUARD_MODES = ("refuse", "warn")
#: the fixes a refused shift's message names, as scenario fields
SCENARIO_FIXES = (
    'a low pass ([learning] robust_filter = { kind = "lowpass", cutoff_hz = ... } with '
    'enough lead, or kind = "causal-lowpass")',
    "larger inverse weights ([learning] inverse_weights = [w_s, w_d], e.g. [1e-4, 1e-3])",
    "a bound ([limits] max_shift)",
    "pmol run --force to fly it anyway",
)


def _simulator(sc: Scenario, vehicle: str) -> Simulator:
    """What flies ``vehicle``: its ``[truth.vehicles]`` entry, else its nominal model."""
    return make_simulator(vehicle, sc.truth_of(vehicle), sc.dt)


def robust_filter(sc: Scenario) -> ZeroPhaseFIR:
    """The scenario's zero-phase robust filter ``Q`` when it is given explicitly."""
    if sc.learning.robust_filter == "lowpass":
        return explicit_filter("lowpass", sc.learning.cutoff_hz, sc.dt).q
    return IDENTITY


def _learn(
    sc: Scenario,
    learner: str,
    terms: list[SourceTerm],
    route: np.ndarray,
    name: str,
    *,
    max_shift: float | None,
    unit: list | None = None,
    verify: bool = True,
) -> tuple[LearnedShift, RobustChoice]:
    """One learner's shift with the scenario's robust filter (chosen from the data if auto)."""
    return learn_filtered(
        sc.learning.law,
        sc.vehicles[learner],
        terms,
        kind=sc.learning.robust_filter,
        cutoff_hz=sc.learning.cutoff_hz,
        route=route,
        max_shift=max_shift,
        bound_m=sc.limits.max_shift,
        inverse=sc.learning.inverse,
        inverse_weights=sc.learning.inverse_weights,
        learner_name=name,
        unit=unit,
        verify=verify,
    )


def _output_kw(sc: Scenario) -> dict:
    """The ``[limits]`` output bounds as keywords of the limits layer (absolute, m)."""
    lim = sc.limits
    return {
        "geofence_min": lim.geofence_min,
        "geofence_max": lim.geofence_max,
        "max_overshoot": lim.max_overshoot,
    }


def _transfer_limits(sc: Scenario, ref: SampledRoute, s_hat: np.ndarray):
    """The target's shift projected onto every ``[limits]`` bound by the limits QP."""
    from pmol.limits import constrain_shift

    lim = sc.limits
    return constrain_shift(
        sc.vehicles[sc.target].discrete,
        ref.positions,
        s_hat,
        sc.dt,
        max_shift=lim.max_shift,
        max_speed=lim.max_speed,
        max_accel=lim.max_accel,
        start=ref.start,
        **(_output_kw(sc) if lim.bounds_outputs else {}),
    )


def guard_learned(
    sc: Scenario,
    learner: str,
    ref: SampledRoute,
    learned: LearnedShift,
    name: str,
    guard: str,
) -> ShiftAssessment:
    """Judge a learned shift before it is flown: the physics guard on the learner's
    envelope (:meth:`Scenario.envelope_of`), a shift that breaks a limit repaired to the
    constrained optimum (``learned.shift`` replaced, the repair in its warnings); refuse
    (:class:`~pmol.transfer.ShiftRefusedError`) or warn, per ``guard``, when it fails.

    Parameters
    ----------
    sc
        The scenario.
    learner
        The learning vehicle's name.
    ref
        Its sampled route.
    learned
        The learned shift (changed in place where repaired).
    name
        ``"target"`` or ``"sourceK"`` (in messages; the geofence is the target's).
    guard
        ``"refuse"`` or ``"warn"``.

    Returns
    -------
    ShiftAssessment
    """
    box = None
    if name == "target" and sc.limits.bounds_outputs:  # the geofence is the target's
        from pmol.limits import output_box

        box = output_box(ref.positions, ref.start, **_output_kw(sc))
    env = sc.envelope_of(learner)
    if env is None and sc.envelope != "auto" or env is None and name != "target":
        pass  # envelope = false, or a relaying source: no note
    elif env is None:
        learned.warnings += (f"{name}: {no_envelope_note(learner)}",)
    kw = dict(max_shift=sc.limits.max_shift, start=ref.start, axes=learned.axes, output_box=box,
              saturated_samples=learned.saturated_samples)  # fmt: skip
    unc = UncertaintyWeight.parse(sc.learning.uncertainty)
    if guard != "refuse":
        flight = None if env is None else {"envelope": env, "uncertainty": unc}
        a = assess_shift(ref.positions, learned.shift, sc.vehicles[learner], flight=flight, **kw)
    else:  # the physics guard: a shift that breaks a limit flies its constrained optimum
        raw = learned.raw if box is None and not sc.limits.constrains_setpoint else None
        shift, a = guard_shift(ref.positions, learned.shift, sc.vehicles[learner],
                               env or FlightEnvelope(name="none"), uncertainty=unc, raw=raw,
                               **kw)  # fmt: skip
        if env is None:
            a.flight = None
        if a.repair is not None and a.repair.status == "repaired":
            learned.shift = shift
            learned.warnings += (f"{name}: {a.repair.message}",)
    if not a.ok:
        if guard == "refuse":
            a.enforce(fixes=SCENARIO_FIXES, where=name)
        learned.warnings += (f"{name}: flown although {a.problem_text()} (guard = warn)",)
    return a


def _fly(
    sc: Scenario,
    label: str,
    vehicle: str,
    ref: SampledRoute,
    shift: np.ndarray,
    rng: np.random.Generator,
    noise: float,
) -> Flight:
    return fly(_simulator(sc, vehicle), ref, shift, noise=noise, rng=rng, label=label)


def identify_vehicles(
    sc: Scenario, rng: np.random.Generator, progress: Callable[[str], None] | None = None
) -> tuple[Scenario, dict]:
    """Identify every ``identify = true`` vehicle from an excitation flight of its truth.

    The excitation (a multisine within the vehicle's ``identification`` limits)
    is flown from rest at the route's start point and measured with the
    target's noise; the fitted models replace the missing ``[vehicles]`` entries.
    Returns the completed scenario and the identification results by vehicle.
    """
    if not sc.identify:
        return sc, {}
    from pmol.identification import design_excitation, identify

    done = {}
    vehicles = dict(sc.vehicles)
    start = sc.route.waypoints[0]
    for name, spec in sc.identify.items():
        if progress is not None:
            progress(f"identification flight and fit of {name}")
        lim = {
            k: v
            for k, v in (("max_speed", spec.max_speed), ("max_accel", spec.max_accel))
            if v is not None
        }
        exc = design_excitation(
            sc.dt, spec.duration, band_hz=spec.band_hz, amplitude=spec.amplitude, rng=rng, **lim
        )
        pos = _simulator(sc, name).fly(start + exc.route, start)
        meas = measure(pos, sc.truth.noise_std, rng)
        model = identify(
            exc.route,
            meas - start,
            sc.dt,
            order=spec.order,
            source=f"excitation flight of {name} ({exc.kind}, {spec.duration:g} s)",
        )
        fitted = model.vehicle_model(name, sc.dt)
        gain = fitted.continuous_dcgain()
        if np.abs(gain - np.eye(3)).max() > 0.1:
            raise LearningError(
                f"vehicle {name!r}: the identified DC gain {np.round(gain, 3).tolist()} is far "
                "from the identity; a position loop with integral action has P(0) = I"
            )
        done[name] = model
        # integral action: make P(0) = I exactly (the fit misses it by the noise)
        vehicles[name] = fitted.with_unit_dc_gain()
    return replace(sc, vehicles=vehicles), done


def run_scenario(
    sc: Scenario,
    *,
    guard: str = "refuse",
    progress: Progress | None = None,
    trials_file: str | os.PathLike | None = None,
) -> RunResult:
    """Fly ``sc`` and return every flight, the learned shift and the checks.

    Parameters
    ----------
    sc
        The scenario.
    guard
        ``"refuse"``: a learned shift that fails the flyability guard raises
        :class:`~pmol.transfer.ShiftRefusedError` before it is flown;
        ``"warn"``: it is flown and the result carries the warning.
    progress
        Called with each step (:mod:`pmol.progress`): identification flights,
        source flights, learning, the limits QP, the target's flights, trials.
    trials_file
        With ``[iterations]``: a file every ILC trial is appended to as soon as it ends
        (:class:`pmol.ilc.TrialsFile`).
    """
    if guard not in GUARD_MODES:
        raise InputError("guard", f"one of {list(GUARD_MODES)}", guard)
    rng = np.random.default_rng(sc.truth.seed)
    steps = len(sc.identify) + len(sc.sources) + 3 + (1 if sc.iterations.trials else 0)
    done = 0

    def step(what: str) -> None:
        nonlocal done
        done += 1
        report(progress, what, done, steps)

    sc, identified = identify_vehicles(sc, rng, progress=step if sc.identify else None)
    ref = sc.route.sample(sc.dt)
    N = ref.samples
    if sc.limits.bounds_outputs:  # infeasible output bounds are refused before any flight
        _transfer_limits(sc, ref, np.zeros((N, 3)))
    q = robust_filter(sc)
    flights: list[Flight] = []
    relay: dict[int, LearnedShift] = {}
    robust: dict[str, RobustChoice] = {}
    guards: dict[str, ShiftAssessment] = {}
    _fly_sources(sc, guard, N, flights, guards, ref, relay, rng, robust, step)

    weights = [spec.weight for spec in sc.sources]
    fusion, terms, unit, weights = _source_terms(sc, flights, q, weights)
    step("learning the target's shift")
    use_qp = sc.limits.constrains_setpoint or sc.limits.bounds_outputs
    learned, robust["target"] = _learn(
        sc,
        sc.target,
        terms,
        ref.positions,
        "target",
        # with speed, acceleration or output bounds the QP below bounds the shift too
        max_shift=None if use_qp else sc.limits.max_shift,
        unit=unit,
        # output bounds alone: the filter search judges the raw shift as without them
        verify=not sc.limits.constrains_setpoint,
    )
    constrained = None
    constrained = _constrain(sc, learned, ref, use_qp, constrained)
    guards["target"] = guard_learned(sc, sc.target, ref, learned, "target", guard)
    step(f"flights of the target ({sc.target}) with and without its shift")
    target = _fly(sc, "target", sc.target, ref, learned.shift, rng, sc.truth.noise_std)
    nolearn = _fly(sc, "target_nolearn", sc.target, ref, np.zeros((N, 3)), rng, sc.truth.noise_std)
    trials = None
    if sc.iterations.trials:
        step(f"{sc.iterations.trials} ILC trial(s) of the target")
        trials, target = iterate(sc, ref, target, rng, guard, trials_file=trials_file)
    used = [sc.vehicles[spec.vehicle] for spec, w in zip(sc.sources, weights, strict=True) if w]
    post = robust["target"].post
    conv = convergence_check(learned.filters, used, uncertainty=sc.learning.uncertainty, post=post)
    warnings = [w for r in relay.values() for w in r.warnings] + list(learned.warnings)
    if not conv.holds:
        kind = "robust convergence condition" if conv.uncertainty else "convergence condition"
        warnings.append(
            f"target: the {kind} fails (quantity {conv.value:.4g} >= {conv.bound:g}, peak at "
            f"{conv.peak_hz:.3g} Hz): the learned shift may not reduce the error where the "
            "models are wrong"
        )
    if constrained is not None and "inaccurate" in str(constrained.solver.status):
        warnings.append(
            f"target: the limits QP ended {constrained.solver.status!r}; the limits are still "
            "met on the commanded setpoint (repaired), but the shift may be short of optimal"
        )
    if trials is not None:
        warnings += [f"trials: {w}" for w in trials.warnings]
    return RunResult(
        scenario=sc,
        target=target,
        target_nolearn=nolearn,
        sources=flights,
        learned=learned,
        relay=relay,
        convergence=conv,
        warnings=warnings,
        weights=weights,
        fusion=fusion,
        identified=identified,
        trials=trials,
        constrained=constrained,
        robust=robust,
        guard=guards,
    )


def _source_terms(sc: Scenario, flights, q, weights):
    """The learning terms of the sources (auto weights fused by inverse variance first)."""
    fusion = None
    unit = None
    if any(w is None for w in weights):
        unit = [
            design_term(
                sc.learning.law,
                sc.vehicles[sc.target],
                sc.vehicles[spec.vehicle],
                spec.scale,
                weight=1.0,
                q=q,
                inverse=sc.learning.inverse,
                available=spec.lead,
                inverse_weights=sc.learning.inverse_weights,
            )
            for spec in sc.sources
        ]
        fusion = inverse_variance_weights(
            weights, [flights[spec.index].measured_error for spec in sc.sources], unit
        )
        weights = list(fusion.weights)
    terms = [
        SourceTerm(
            model=t.model,
            scale=t.scale,
            h=flights[t.source].measured_error,
            s=flights[t.source].shift,
            weight=t.weight,
            available=t.available,
            name=f"source{t.source}",
        )
        for t in learner_terms(sc, None, weights)
    ]
    return fusion, terms, unit, weights


def _fly_sources(sc: Scenario, guard: str, N, flights, guards, ref, relay, rng, robust, step):
    """Fly every source (and relay learners), in order: their flights, relayed shifts, guards."""
    for spec in sc.sources:
        step(f"flight of source{spec.index} ({spec.vehicle}, {N} samples)")
        src_ref = ref.transformed(spec.scale, spec.start)
        shift = np.zeros((N, 3))
        if spec.learns_from:
            terms = [
                SourceTerm(
                    model=t.model,
                    scale=t.scale,
                    h=flights[t.source].measured_error,
                    s=flights[t.source].shift,
                    weight=t.weight,
                    available=t.available,
                    name=f"source{t.source}",
                )
                for t in learner_terms(sc, spec.index)
            ]
            name = f"source{spec.index}"
            learned, robust[name] = _learn(
                sc, spec.vehicle, terms, src_ref.positions, name, max_shift=sc.limits.max_shift
            )
            guards[name] = guard_learned(sc, spec.vehicle, src_ref, learned, name, guard)
            relay[spec.index] = learned
            shift = learned.shift
        flights.append(
            _fly(
                sc,
                f"source{spec.index}",
                spec.vehicle,
                src_ref,
                shift,
                rng,
                sc.truth.noise_of(spec.index),
            )
        )


def _constrain(sc: Scenario, learned, ref, use_qp, constrained):
    """The learned shift within the limits (the one QP path), and the constrained result."""
    if use_qp:
        constrained = _transfer_limits(sc, ref, learned.raw)
        learned.shift = constrained.shift
        outs = ""
        if constrained.outputs:
            worst = max(constrained.outputs, key=lambda a: a.peak_before - a.value
                        if a.bound == "y_max" else a.value - a.peak_before)  # fmt: skip
            outs = (
                f", {constrained.output_active_samples} active output-bound samples, predicted "
                f"{worst.axis} {'max' if worst.bound == 'y_max' else 'min'} "
                f"{worst.peak_before:.4g} -> {worst.peak_after:.4g} m against "
                f"{worst.field} {worst.value:.4g} m"
            )
        learned.warnings += (
            f"target: the shift was projected onto the limits by a QP "
            f"({constrained.active_samples} active limit samples{outs}, nominal tracking cost "
            f"{constrained.cost_unconstrained:.3g} -> {constrained.cost_constrained:.3g} m^2)",
        )
    return constrained
