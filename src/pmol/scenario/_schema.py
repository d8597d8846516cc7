"""Scenario files (TOML): parsing and validation into a :class:`~pmol.scenario.Scenario`.

Every field of every table is checked when the file is read, before anything is
flown: an unknown key is an error with a "did you mean" hint, and every error
names the field as written in the file (``sources[0].scale``,
``iterations.gains.lamda``), what was expected and what was found. Sizes that
would exhaust memory (a tiny ``dt``, a huge number of trials) are refused here
from the planned sample count (:mod:`pmol.scenario`). Parsing builds no
simulator: the truth tables become specs that the runner turns into simulators.
The format is described in the README.

The validation is written by hand on :mod:`pmol.validate` rather than with a
schema library: msgspec (tried on this schema) reports ``Expected `float` > 0.0 -
at `$.dt``` without the value found or a "did you mean", and the unions of the
format (``lead = 3`` or ``"all"``, a number or three for a vector), the
cross-field rules (weights summing to 1, relays flying ahead, cutoffs below
Nyquist, gains of the chosen law) and the memory plan would still be code, so
it would add a dependency and a second error format, not remove code.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pmol.errors import InputError
from pmol.models import VehicleModel
from pmol.references import REFERENCE_KEYS, Route, coordinates, route_from_table
from pmol.scenario._checks import check_run_size, ilc_gains, input_loop, lowpass_cutoff
from pmol.scenario._choices import (
    ILC_ENTRIES,
    ILC_LAWS,
    INVERSES,
    ITERATION_STARTS,
    ROBUST_FILTERS,
    TRANSFER_LAWS,
    UNCERTAINTY_KINDS,
)
from pmol.scenario._schema_truth import parse_identify, parse_truth
from pmol.scenario._spec import (
    IdentifySpec,
    IterationsSpec,
    LearningSpec,
    LimitsSpec,
    Scenario,
    SourceSpec,
)
from pmol.sim import RotorPySpec
from pmol.validate import (
    choice,
    empty_axes,
    identifier,
    integer,
    nonnegative,
    only_keys,
    positive,
    read_toml,
    required,
    sample_period,
    table,
    tomllib,  # noqa: F401  (re-exported)
    vector,
)

#: The keys of every table of the format.
KEYS: dict[str, tuple[str, ...]] = {
    "scenario": (
        "name",
        "dt",
        "reference",
        "vehicles",
        "target",
        "sources",
        "learning",
        "limits",
        "envelope",
        "truth",
        "iterations",
    ),
    "reference": REFERENCE_KEYS,
    "target": ("vehicle",),
    "sources": ("name", "vehicle", "scale", "start", "lead", "weight", "learns_from"),
    "learning": ("law", "robust_filter", "inverse", "uncertainty", "inverse_weights"),
    "learning.robust_filter": ("kind", "cutoff_hz"),
    "learning.uncertainty": ("kind", "bound", "above_hz"),
    "limits": (
        "max_shift",
        "max_speed",
        "max_accel",
        "geofence_min",
        "geofence_max",
        "max_overshoot",
    ),
    "envelope": (
        "airframe",
        "speed",
        "accel",
        "accel_z",
        "tilt",
        "lead",
        "shift_speed",
        "shift_accel",
        "name",
        "source",
    ),
    "iterations": (
        "trials",
        "law",
        "start",
        "gains",
        "step",
        "output_margin",
        "entry",
        "input_loop",
        "input_truth",
    ),
}

#: Largest scale factor: beyond it a scaled route stops being a flight.
MAX_SCALE = 1e6


def _scale(where: str, value: Any) -> np.ndarray:
    out = vector(where, value, nonzero=True)
    mag = np.abs(out)
    if np.any(mag > MAX_SCALE) or np.any(mag < 1.0 / MAX_SCALE):
        raise InputError(
            where,
            f"non-zero scale factors with 1/{MAX_SCALE:g} <= |scale| <= {MAX_SCALE:g} "
            "(a zero scale cannot be inverted)",
            value,
        )
    return out


def _vehicles(data: Mapping[str, Any], dt: float):
    vt = table("vehicles", required("", data, "vehicles"))
    if not vt:
        raise InputError("vehicles", "at least one vehicle", {})
    models: dict[str, VehicleModel | None] = {}
    ident: dict[str, IdentifySpec] = {}
    for name, v in vt.items():
        w = f"vehicles.{name}"
        identifier("vehicles", name)
        if isinstance(v, Mapping) and "identify" in v:
            ident[name] = parse_identify(w, v, dt)
            models[name] = None
        else:
            models[name] = VehicleModel.from_table(name, v, dt, where=w)
    return models, ident


def _lead(where: str, value: Any) -> int | None:
    if value == "all":
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise InputError(where, 'a whole number of samples >= 0, or "all"', value)
    return value


def _sources(data: Mapping[str, Any], vehicles: Mapping[str, Any], route: Route):
    raw = required("", data, "sources")
    if not isinstance(raw, list) or not raw:
        raise InputError("sources", "a list of [[sources]] tables (at least one)", raw)
    sources: list[SourceSpec] = []
    names: dict[str, int] = {}
    for k, s in enumerate(raw):
        w = f"sources[{k}]"
        s = table(w, s)
        only_keys(w, s, KEYS["sources"])
        name = identifier(f"{w}.name", s.get("name", f"source{k}"))
        if name in names:
            raise InputError(f"{w}.name", f"a name not used by sources[{names[name]}]", name)
        names[name] = k
        veh = choice(f"{w}.vehicle", required(w, s, "vehicle"), list(vehicles))
        learns = s.get("learns_from", [])
        if not isinstance(learns, list) or any(
            isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < k for i in learns
        ):
            raise InputError(
                f"{w}.learns_from", f"a list of indices of earlier sources (< {k})", learns
            )
        if len(set(learns)) != len(learns):
            raise InputError(f"{w}.learns_from", "each earlier source at most once", learns)
        lead = _lead(f"{w}.lead", s.get("lead", 1))
        for i in learns:
            lead_i = sources[i].lead
            if lead is None and lead_i is not None:
                raise InputError(
                    f"{w}.learns_from",
                    f'sources recorded beforehand (lead = "all") since source {k} is',
                    f"source {i} with lead {lead_i}",
                )
            if lead is not None and lead_i is not None and lead_i <= lead:
                raise InputError(
                    f"{w}.learns_from",
                    f"sources flying ahead of source {k} (lead > {lead})",
                    f"source {i} with lead {lead_i}",
                )
        weight = s.get("weight", 1.0 / len(raw))
        sources.append(
            SourceSpec(
                index=k,
                vehicle=veh,
                scale=_scale(f"{w}.scale", s.get("scale", [1.0, 1.0, 1.0])),
                start=coordinates(f"{w}.start", s.get("start", list(route.waypoints[0]))),
                lead=lead,
                weight=None if weight == "auto" else nonnegative(f"{w}.weight", weight),
                learns_from=tuple(int(i) for i in learns),
                name=name,
            )
        )
    fixed = sum(s.weight for s in sources if s.weight is not None)
    n_auto = sum(s.weight is None for s in sources)
    if n_auto == 0 and not np.isclose(fixed, 1.0, rtol=0, atol=1e-9):
        raise InputError(
            "sources[].weight", "weights that sum to 1 (each term estimates the same shift)", fixed
        )
    if n_auto and not fixed < 1.0 - 1e-9:
        raise InputError(
            "sources[].weight",
            'fixed weights below 1, leaving a share for the "auto" ones',
            fixed,
        )
    return tuple(sources)


def _learning(data: Mapping[str, Any], dt: float, samples: int) -> LearningSpec:
    lt = table("learning", data.get("learning", {}))
    only_keys("learning", lt, KEYS["learning"])
    law = choice("learning.law", lt.get("law", "exact"), TRANSFER_LAWS)
    rf = table("learning.robust_filter", lt.get("robust_filter", {"kind": "auto"}))
    only_keys("learning.robust_filter", rf, KEYS["learning.robust_filter"])
    kind = choice("learning.robust_filter.kind", rf.get("kind", "auto"), ROBUST_FILTERS)
    cutoff = None
    if kind in ("lowpass", "causal-lowpass"):
        cutoff = lowpass_cutoff(
            "learning.robust_filter.cutoff_hz",
            required("learning.robust_filter", rf, "cutoff_hz"),
            dt,
            samples,
        )
    elif "cutoff_hz" in rf:
        raise InputError(
            "learning.robust_filter.cutoff_hz", f'no cutoff with kind = "{kind}"', rf["cutoff_hz"]
        )
    inverse = choice("learning.inverse", lt.get("inverse", "auto"), INVERSES)
    unc = None
    if "uncertainty" in lt:
        u = table("learning.uncertainty", lt["uncertainty"])
        only_keys("learning.uncertainty", u, KEYS["learning.uncertainty"])
        unc = {
            "kind": choice(
                "learning.uncertainty.kind", u.get("kind", "multiplicative"), UNCERTAINTY_KINDS
            ),
            "bound": positive(
                "learning.uncertainty.bound", required("learning.uncertainty", u, "bound")
            ),
            "above_hz": positive(
                "learning.uncertainty.above_hz", u.get("above_hz", 1.0), unit="Hz"
            ),
        }
    iw = lt.get("inverse_weights", [1e-8, 0.0])
    if not isinstance(iw, list) or len(iw) != 2:
        raise InputError("learning.inverse_weights", "[w_s, w_d], two numbers >= 0", iw)
    iw = tuple(nonnegative(f"learning.inverse_weights[{i}]", v) for i, v in enumerate(iw))
    if sum(iw) == 0:
        raise InputError("learning.inverse_weights", "weights that are not both zero", list(iw))
    return LearningSpec(law, kind, cutoff, inverse, unc, iw)


def _envelope(data: Mapping[str, Any]) -> Any:
    """``[envelope]``: the target's flight envelope (``airframe`` and limits), checked here
    (a bad limit exits 2 before anything flies); ``envelope = false``: none; absent:
    ``"auto"``."""
    from pmol.limits import envelope_of

    if "envelope" not in data:
        return "auto"
    spec = data["envelope"]
    if spec is False:
        return None
    if isinstance(spec, Mapping):
        only_keys("envelope", spec, KEYS["envelope"])
    return envelope_of(spec, "envelope")


def _limits(data: Mapping[str, Any]) -> LimitsSpec:
    lim = table("limits", data.get("limits", {}))
    only_keys("limits", lim, KEYS["limits"])
    units = {"max_shift": "m", "max_speed": "m/s", "max_accel": "m/s^2"}
    out: dict[str, Any] = {
        k: positive(f"limits.{k}", v, unit=units[k]) for k, v in lim.items() if k in units
    }
    for k in ("geofence_min", "geofence_max"):
        if k in lim:
            out[k] = coordinates(f"limits.{k}", lim[k])
    if "geofence_min" in out and "geofence_max" in out:
        bad = empty_axes(out["geofence_min"], out["geofence_max"])
        if bad.size:
            raise InputError(
                "limits.geofence_max",
                "a box: geofence_max above geofence_min on every axis",
                lim["geofence_max"],
            )
    if "max_overshoot" in lim:
        out["max_overshoot"] = vector("limits.max_overshoot", lim["max_overshoot"], nonzero=True)
        if np.any(out["max_overshoot"] <= 0):
            raise InputError(
                "limits.max_overshoot", "a bound > 0 in m (or three)", lim["max_overshoot"]
            )
    return LimitsSpec(**out)


def _iterations(data: Mapping[str, Any], dt: float, samples: int) -> IterationsSpec:
    it = table("iterations", data.get("iterations", {}))
    only_keys("iterations", it, KEYS["iterations"])
    trials = integer(
        "iterations.trials", it.get("trials", 0), minimum=0, what="a whole number of trials"
    )
    law = choice("iterations.law", it.get("law", "norm-optimal"), ILC_LAWS)
    start = choice("iterations.start", it.get("start", "transfer"), ITERATION_STARTS)
    gains = ilc_gains("iterations.gains", law, it.get("gains", {}), dt, samples)
    entry = choice("iterations.entry", it.get("entry", "setpoint"), ILC_ENTRIES)
    if entry == "input":  # the law learns a plant-input signal on the loop Gu
        if start != "zero":
            raise InputError(
                "iterations.start",
                '"zero" with entry = "input" (a transfer is a setpoint shift)',
                start,
            )
        gu = input_loop(
            "iterations.input_loop", required("iterations", it, "input_loop"), dt, "input-loop"
        )
        truth = it.get("input_truth")
        gains["entry"] = entry
        gains["input_model"] = gu
        gains["input_truth"] = (
            gu if truth is None else input_loop("iterations.input_truth", truth, dt, "input-truth")
        )
    else:
        for key in ("input_loop", "input_truth"):
            if key in it:
                raise InputError(f"iterations.{key}", 'only with entry = "input"', "given")
    step = positive("iterations.step", it.get("step", 1.0))
    if step > 1.0:
        raise InputError("iterations.step", "a fraction 0 < step <= 1 of the error", step)
    margin = nonnegative("iterations.output_margin", it.get("output_margin", 0.0), unit="m")
    return IterationsSpec(trials, law, start, gains, step, margin)


def _check_ltv(it: IterationsSpec, truth: Any) -> None:
    """``norm-optimal-ltv`` linearises a RotorPy target about each flight: refuse the rest."""
    if it.law != "norm-optimal-ltv" or not it.trials:
        return
    if not isinstance(truth, RotorPySpec):
        raise InputError(
            "iterations.law",
            '"norm-optimal-ltv" with a RotorPy truth for the target ([truth.vehicles.TARGET] '
            'backend = "rotorpy"); an LTI law for a linear truth',
            "norm-optimal-ltv on a linear truth",
        )
    if truth.engine != "fast" or truth.feedforward != "none":
        raise InputError(
            "iterations.law",
            '"norm-optimal-ltv" with the target\'s engine = "fast" and feedforward = "none" '
            "(what its linearisation models)",
            f"engine = {truth.engine!r}, feedforward = {truth.feedforward!r}",
        )
    if it.options.get("entry", "setpoint") != "setpoint":
        raise InputError("iterations.entry", '"setpoint" with "norm-optimal-ltv"', "input")


def parse_scenario(data: Mapping[str, Any], source_file: str | None = None) -> Scenario:
    """Validate a scenario given as nested dicts (the parsed TOML)."""
    data = table("scenario", data)
    only_keys("", data, KEYS["scenario"])
    name = data.get("name", Path(source_file).stem if source_file else "scenario")
    if not isinstance(name, str) or not name.strip() or len(name) > 200:
        raise InputError("name", "a non-empty string (at most 200 characters)", name)
    dt = sample_period("dt", required("", data, "dt"))
    route = route_from_table("reference", required("", data, "reference"), dt)
    samples = int(round(route.duration / dt)) + 1
    vehicles, identify = _vehicles(data, dt)
    # the size before anything that allocates per sample
    raw_sources = data.get("sources")
    raw_it = data.get("iterations")
    trials = raw_it.get("trials", 0) if isinstance(raw_it, Mapping) else 0
    moving = (route.waypoints.shape[0] - 1) * route.segment_time
    check_run_size(
        dt,
        route.duration,
        where_duration="reference."
        + ("segment_time" if moving >= route.final_hold else "final_hold"),
        flights=(len(raw_sources) if isinstance(raw_sources, list) else 1) + 2,
        qp=isinstance(data.get("limits"), Mapping)
        and any(k in data["limits"] for k in KEYS["limits"][1:]),
        trials=trials if isinstance(trials, int) and not isinstance(trials, bool) else 0,
        identify={k: s.duration for k, s in identify.items()},
    )

    tgt = table("target", required("", data, "target"))
    only_keys("target", tgt, KEYS["target"])
    target = choice("target.vehicle", required("target", tgt, "vehicle"), list(vehicles))
    sources = _sources(data, vehicles, route)
    learning = _learning(data, dt, samples)
    limits = _limits(data)
    truth = parse_truth(data.get("truth", {}), vehicles, identify, len(sources), dt)
    iterations = _iterations(data, dt, samples)
    _check_ltv(iterations, truth.vehicles.get(target))
    return Scenario(
        name=name,
        dt=dt,
        route=route,
        vehicles=vehicles,
        target=target,
        sources=sources,
        learning=learning,
        limits=limits,
        truth=truth,
        iterations=iterations,
        identify=identify,
        source_file=source_file,
        envelope=_envelope(data),
    )


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and validate a scenario file."""
    return parse_scenario(read_toml(path), source_file=str(path))
