"""``[iterations]`` of a scenario: the target's trial-to-trial ILC after transfer.

:func:`iterate` flies the target again and again with :func:`pmol.ilc.run_trials`
(any law of :data:`pmol.ilc.ILC_LAWS`; ``"norm-optimal-ltv"`` re-linearised
about each flight of a RotorPy target, :mod:`pmol.ilc`), with the scenario's
limits as constrained trials (:mod:`pmol.ilc`), and every learned
shift past the flyability guard's bound and chatter checks before it flies
(:func:`trial_guard`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError
from pmol.io import Flight
from pmol.models import UncertaintyWeight, VehicleModel
from pmol.references import SampledRoute
from pmol.scenario._spec import Scenario
from pmol.sim import flight_on, make_simulator
from pmol.transfer import ShiftRefusedError, assess_shift, guard_shift


def trial_guard(sc: Scenario, ref: SampledRoute, guard: str, warnings: list[str]):
    """``before_flight(what, shift)`` for the ILC trials: the physics guard on each flight.

    Every trial's shift is checked on its predicted flight against the target's envelope
    (:meth:`Scenario.envelope_of`; the guard's chatter, finiteness and ``max_shift``
    checks too, not its predicted-error check: the trials learn from measured errors,
    where the nominal model is what they correct). A trial whose update breaks a limit
    flies its constrained optimum (:func:`pmol.transfer.guard_shift`); where none is
    found, the update is not applied: the last safe shift flies again and the trials go
    on (a warning says so). A model-free law's probe that breaks a limit is refused with
    ``guard = "refuse"``.
    """
    model = sc.vehicles[sc.target]
    env = sc.envelope_of(sc.target)
    unc = UncertaintyWeight.parse(sc.learning.uncertainty)
    flight = None if env is None else {"envelope": env, "uncertainty": unc}
    kw = dict(max_shift=sc.limits.max_shift, start=ref.start, check_error=False)
    last_safe: list[NDArray[np.float64]] = []

    def check(what: str, shift: NDArray[np.float64]) -> NDArray[np.float64] | None:
        if what == "trial 0":  # the transferred shift passed the guard already (or is zero)
            last_safe[:] = [shift.copy()]
            return None
        if what.endswith("probe"):
            a = assess_shift(ref.positions, shift, model, flight=flight, **kw)
            if a.ok:
                return None
            text = f"ILC {what}: the shift is not flyable: {a.problem_text()}"
            if guard == "refuse":
                raise ShiftRefusedError(
                    text + "; fix: a smaller alpha (the probes), fewer trials ([iterations] "
                    "trials), a bound ([limits] max_shift) or pmol run --force"
                )
            warnings.append(text + " (guard = warn)")
            return None
        if env is None or guard != "refuse":
            a = assess_shift(ref.positions, shift, model, flight=flight, **kw)
            if a.ok or guard != "refuse":
                if not a.ok:
                    warnings.append(f"ILC {what}: flown although {a.problem_text()} (guard = "
                                    "warn)")  # fmt: skip
                last_safe[:] = [shift.copy()] if a.ok else last_safe
                return None
            fixed = shift
        else:
            fixed, a = guard_shift(ref.positions, shift, model, env, uncertainty=unc, **kw)
        if a.ok:
            if a.repair is not None and a.repair.status == "repaired":
                warnings.append(f"ILC {what}: {a.repair.message}")
            last_safe[:] = [fixed.copy()]
            return fixed if a.repair is not None and a.repair.status == "repaired" else None
        keep = last_safe[0] if last_safe else np.zeros_like(shift)
        warnings.append(f"ILC {what}: the update is not applied ({a.problem_text()}): the last "
                        "safe shift flies again")  # fmt: skip
        return keep

    return check


def iterate(
    sc: Scenario,
    ref: SampledRoute,
    transfer: Flight,
    rng: np.random.Generator,
    guard: str = "refuse",
    trials_file: Any = None,
):
    """``[iterations]``: the target flies the route again, learning from its last flight.

    Trial 0 flies the transferred shift (or zero with ``start = "zero"``); the
    returned flight is the last trial's. Each learned shift passes the flyability
    guard's bound and chatter checks before it flies (:func:`trial_guard`).
    """
    from pmol.ilc import run_trials

    sim = make_simulator(sc.target, sc.truth_of(sc.target), sc.dt)
    origin = ref.start

    def fly(setpoint_dev):
        return sim.fly(origin + setpoint_dev, origin) - origin

    opts = dict(sc.iterations.options)
    q = opts.pop("q_hz", None)
    s0 = transfer.shift if sc.iterations.start == "transfer" else None
    model = sc.vehicles[sc.target]
    entry = opts.pop("entry", "setpoint")
    if entry == "input":  # the plant-input signal's response, added to the flight
        if not isinstance(sc.truth_of(sc.target), VehicleModel):
            raise InputError(
                "iterations.entry",
                '"setpoint" for a simulated (RotorPy) target: "input" adds the input\'s '
                "response by superposition, exact for a linear truth only",
                entry,
            )
        model, gu_true = opts.pop("input_model"), opts.pop("input_truth")
        fly_sp = fly

        def fly(setpoint_dev, input_dev):
            return fly_sp(setpoint_dev) + gu_true.discrete.run(input_dev)

    lim = sc.limits
    if entry == "input" and lim.constrains_setpoint:
        raise InputError(
            "limits.max_speed" if lim.max_speed is not None else "limits.max_accel",
            'no speed or acceleration limit with iterations.entry = "input" (the setpoint '
            "stays the route; max_shift bounds the input)",
            lim.max_speed if lim.max_speed is not None else lim.max_accel,
        )
    if lim.constrains_setpoint or lim.bounds_outputs:  # every update is a QP
        from pmol.ilc import TrialBounds

        opts["bounds"] = TrialBounds(
            max_speed=lim.max_speed,
            max_accel=lim.max_accel,
            geofence_min=None if lim.geofence_min is None else lim.geofence_min - origin,
            geofence_max=None if lim.geofence_max is None else lim.geofence_max - origin,
            max_overshoot=lim.max_overshoot,
            where="limits.",
            output_margin=sc.iterations.output_margin,
        )
        opts["step"] = sc.iterations.step
    law: Any = sc.iterations.law
    guard_notes: list[str] = []
    if law == "norm-optimal-ltv":  # re-linearised about every trial's flight (schema-checked)
        from pmol.ilc import GAINS, LtvIlcLaw, rotorpy_linearizer, rotorpy_predictor

        spec = sc.truth_of(sc.target)  # pmol's nonlinear model of the target is its truth
        phys: dict[str, Any] = {
            "vehicle": spec.vehicle,
            "overrides": dict(spec.overrides) or None,
            "controller_overrides": dict(spec.controller_overrides) or None,
            "aero": spec.aero,
            "sim_rate_hz": spec.sim_rate_hz,
            "wind": None if spec.wind is None else list(spec.wind),
        }
        law = LtvIlcLaw.design_ltv(
            model,
            ref.deviation(),
            rotorpy_linearizer(origin, sc.dt, **phys),
            lam=opts.pop("lam", GAINS[law]["lam"]),
            mu=opts.pop("mu", GAINS[law]["mu"]),
            q=q,
            predict=rotorpy_predictor(origin, sc.dt, **phys),
            first_update="nominal",  # the no-learning flight is far from the route
        )
        q = None
    res = run_trials(
        fly,
        model,
        ref.deviation(),
        trials=sc.iterations.trials + 1,
        law=law,
        s0=s0,
        q=q,
        noise_std=sc.truth.noise_std,
        rng=rng,
        uncertainty=sc.learning.uncertainty,
        max_shift=sc.limits.max_shift,
        entry=entry,
        before_flight=trial_guard(sc, ref, guard, guard_notes) if entry == "setpoint" else None,
        final_update=False,  # nothing flies after the last trial
        trials_file=trials_file,
        **opts,
    )
    res.warnings += tuple(guard_notes)
    last = len(res.rms) - 1
    pos = ref.positions - res.errors[last]
    meas = ref.positions - res.measured_errors[last]
    shift = res.shifts[last] if entry == "setpoint" else np.zeros_like(res.shifts[last])
    truth = sc.truth_of(sc.target)
    final = flight_on(
        ref, pos, shift, vehicle=sc.target, measured=meas, label="target",
        model=truth if isinstance(truth, VehicleModel) else None,
    )  # fmt: skip
    return res, final
