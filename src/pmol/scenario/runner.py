"""Running a scenario: fly the sources in order, learn, fly the target.

1. The target's reference is the scenario's route; source ``k`` flies
   ``start_k + Lambda_k (r - w_0)``.
2. Sources fly in file order. A source that ``learns_from`` earlier sources
   first learns its own shift from them, by the same law, with the relative
   scaling ``Lambda_i Lambda_k^-1`` and the preview their leads give.
3. The target learns its shift from every source with a non-zero weight and is
   flown with and without it.

The learner sees positions with ``[truth] noise_std`` of white noise and uses the
nominal ``[vehicles]`` models; the simulator flies the ``[truth.vehicles]``
models where given.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pmol.errors import LearningError
from pmol.references.routes import Reference
from pmol.scenario.design import learner_terms, robust_filter
from pmol.scenario.result import Flight, RunResult
from pmol.scenario.schema import Scenario
from pmol.sim.linear import measure
from pmol.transfer.convergence import convergence_check
from pmol.transfer.fusion import inverse_variance_weights
from pmol.transfer.laws import LearnedShift, SourceTerm, design_term, learn_shift

__all__ = ["run_scenario", "robust_filter"]


def _fly(
    sc: Scenario,
    label: str,
    vehicle: str,
    ref: Reference,
    shift: np.ndarray,
    rng: np.random.Generator,
    noise: float,
) -> Flight:
    pos = sc.simulator(vehicle).fly(ref.positions + shift, ref.origin)
    meas = measure(pos, noise, rng)
    return Flight(label, vehicle, sc.dt, ref.positions, ref.origin, pos, meas, shift)


def identify_vehicles(sc: Scenario, rng: np.random.Generator) -> tuple[Scenario, dict]:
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
        lim = {
            k: v
            for k, v in (("max_speed", spec.max_speed), ("max_accel", spec.max_accel))
            if v is not None
        }
        exc = design_excitation(
            sc.dt, spec.duration, band_hz=spec.band_hz, amplitude=spec.amplitude, rng=rng, **lim
        )
        pos = sc.simulator(name).fly(start + exc.route, start)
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


def _iterate(sc: Scenario, ref: Reference, transfer: Flight, rng: np.random.Generator):
    """``[iterations]``: the target flies the route again, learning from its last flight.

    Trial 0 flies the transferred shift (or zero with ``start = "zero"``); the
    returned flight is the last trial's.
    """
    from pmol.ilc.trials import run_trials

    sim = sc.simulator(sc.target)
    origin = ref.origin

    def fly(setpoint_dev):
        return sim.fly(origin + setpoint_dev, origin) - origin

    opts = dict(sc.iterations.options)
    q = opts.pop("q_hz", None)
    s0 = transfer.shift if sc.iterations.start == "transfer" else None
    res = run_trials(
        fly,
        sc.vehicles[sc.target],
        ref.deviation(),
        trials=sc.iterations.trials + 1,
        law=sc.iterations.law,
        s0=s0,
        q=q,
        noise_std=sc.truth.noise_std,
        rng=rng,
        uncertainty=sc.learning.uncertainty,
        max_shift=sc.limits.max_shift,
        **opts,
    )
    last = len(res.rms) - 1
    pos = ref.positions - res.errors[last]
    meas = ref.positions - res.measured[last]
    final = Flight("target", sc.target, sc.dt, ref.positions, origin, pos, meas, res.shifts[last])
    return res, final


def run_scenario(sc: Scenario) -> RunResult:
    """Fly ``sc`` and return every flight, the learned shift and the checks."""
    rng = np.random.default_rng(sc.truth.seed)
    sc, identified = identify_vehicles(sc, rng)
    ref = sc.route.sample(sc.dt)
    N = ref.samples
    q = robust_filter(sc)
    flights: list[Flight] = []
    relay: dict[int, LearnedShift] = {}
    for spec in sc.sources:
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
            learned = learn_shift(
                sc.learning.law,
                sc.vehicles[spec.vehicle],
                terms,
                q=q,
                max_shift=sc.limits.max_shift,
                inverse=sc.learning.inverse,
                inverse_weights=sc.learning.inverse_weights,
                learner_name=f"source{spec.index}",
            )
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

    weights = [spec.weight for spec in sc.sources]
    fusion = None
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
    learned = learn_shift(
        sc.learning.law,
        sc.vehicles[sc.target],
        terms,
        q=q,
        # with speed or acceleration limits the QP below bounds the shift too
        max_shift=None if sc.limits.constrains_setpoint else sc.limits.max_shift,
        inverse=sc.learning.inverse,
        inverse_weights=sc.learning.inverse_weights,
        learner_name="target",
    )
    constrained = None
    if sc.limits.constrains_setpoint:
        from pmol.limits.constraints import constrain_shift

        constrained = constrain_shift(
            sc.vehicles[sc.target].discrete,
            ref.positions,
            learned.raw,
            sc.dt,
            max_shift=sc.limits.max_shift,
            max_speed=sc.limits.max_speed,
            max_accel=sc.limits.max_accel,
            start=ref.origin,
        )
        learned.shift = constrained.shift
        learned.warnings.append(
            f"target: the shift was projected onto the limits by a QP "
            f"({constrained.active_samples} active limit samples, nominal tracking cost "
            f"{constrained.cost_unconstrained:.3g} -> {constrained.cost_constrained:.3g} m^2)"
        )
    target = _fly(sc, "target", sc.target, ref, learned.shift, rng, sc.truth.noise_std)
    nolearn = _fly(sc, "target_nolearn", sc.target, ref, np.zeros((N, 3)), rng, sc.truth.noise_std)
    trials = None
    if sc.iterations.trials:
        trials, target = _iterate(sc, ref, target, rng)
    used = [sc.vehicles[spec.vehicle] for spec, w in zip(sc.sources, weights, strict=True) if w]
    conv = convergence_check(learned.filters, used, uncertainty=sc.learning.uncertainty)
    warnings = [w for r in relay.values() for w in r.warnings] + learned.warnings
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
    )
