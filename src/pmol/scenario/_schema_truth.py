"""Scenario files: the ``[truth]`` table and ``identify = true`` vehicles.

A ``[truth.vehicles.NAME]`` table is validated into what the simulator will fly
(a :class:`~pmol.models.VehicleModel` or a
:class:`~pmol.sim.RotorPySpec`); nothing is built or flown here.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from typing import Any

from pmol.errors import InputError
from pmol.identification import MAX_ORDER
from pmol.models import VehicleModel
from pmol.scenario._spec import IdentifySpec, TruthSpec, TruthVehicle
from pmol.sim import RotorPySpec
from pmol.sim.rotorpy import ENGINES
from pmol.validate import (
    boolean,
    choice,
    integer,
    nonnegative,
    only_keys,
    positive,
    table,
    vector,
)

TRUTH_KEYS = ("noise_std", "seed", "vehicles", "source_noise_std")
IDENTIFY_KEYS = ("identify", "identification", "description")
IDENTIFICATION_KEYS = ("duration", "amplitude", "band_hz", "order", "max_speed", "max_accel")
#: the keys of a RotorPy truth table besides the parameter and gain overrides
ROTORPY_KEYS = (
    "rotorpy",
    "overrides",
    "controller_overrides",
    "feedforward",
    "wind",
    "aero",
    "sim_rate_hz",
    "engine",
)
FEEDFORWARD = ("none", "derivatives")
#: largest measurement noise (m): beyond it the noise is not a measurement
MAX_NOISE = 1e3


def parse_identify(where: str, tab: Mapping[str, Any], dt: float) -> IdentifySpec:
    """``[vehicles.NAME]`` with ``identify = true`` and its ``identification`` options."""
    if tab.get("identify") is not True:
        raise InputError(f"{where}.identify", "true (or give x, y, z entries)", tab.get("identify"))
    only_keys(where, tab, IDENTIFY_KEYS)
    w = f"{where}.identification"
    opts = table(w, tab.get("identification", {}))
    only_keys(w, opts, IDENTIFICATION_KEYS)
    band = opts.get("band_hz", [0.05, 3.0])
    if not isinstance(band, list) or len(band) != 2:
        raise InputError(f"{w}.band_hz", "[f_low, f_high] in Hz", band)
    lo, hi = (positive(f"{w}.band_hz[{i}]", b, unit="Hz") for i, b in enumerate(band))
    if lo >= hi:
        raise InputError(f"{w}.band_hz", "f_low < f_high", band)
    if hi > 0.5 / dt:
        raise InputError(f"{w}.band_hz", f"f_high at most Nyquist = {0.5 / dt:g} Hz", band)
    order = opts.get("order", "auto")
    if order != "auto":
        integer(f"{w}.order", order, minimum=1, maximum=MAX_ORDER, what='"auto" or an order')
    lim = {k: positive(f"{w}.{k}", opts[k]) for k in ("max_speed", "max_accel") if k in opts}
    return IdentifySpec(
        duration=positive(f"{w}.duration", opts.get("duration", 40.0), unit="s"),
        amplitude=positive(f"{w}.amplitude", opts.get("amplitude", 0.3), unit="m"),
        band_hz=(lo, hi),
        order=order,
        **lim,
    )


def parse_rotorpy(name: str, tab: Mapping[str, Any], where: str) -> RotorPySpec:
    """A RotorPy truth table; every key that is not in :data:`ROTORPY_KEYS` is an override.

    The vehicle and every override are checked against the installed RotorPy
    (needs the ``rotorpy`` extra), before anything is flown.
    """
    vehicle = tab["rotorpy"]
    if not isinstance(vehicle, str):
        raise InputError(f"{where}.rotorpy", "the name of a RotorPy vehicle", vehicle)
    overrides = dict(table(f"{where}.overrides", tab.get("overrides", {})))
    overrides.update({k: v for k, v in tab.items() if k not in ROTORPY_KEYS})
    ctrl = dict(table(f"{where}.controller_overrides", tab.get("controller_overrides", {})))
    wind = tab.get("wind")
    if wind is not None:
        wind = tuple(float(v) for v in vector(f"{where}.wind", wind, broadcast=False, unit="m/s"))
    rate = tab.get("sim_rate_hz")
    spec = RotorPySpec(
        vehicle=vehicle,
        overrides=overrides,
        controller_overrides=ctrl,
        feedforward=choice(f"{where}.feedforward", tab.get("feedforward", "none"), FEEDFORWARD),
        wind=wind,
        aero=boolean(f"{where}.aero", tab.get("aero", True)),
        sim_rate_hz=None if rate is None else positive(f"{where}.sim_rate_hz", rate, unit="Hz"),
        engine=choice(f"{where}.engine", tab.get("engine", "fast"), ENGINES),
    )
    from pmol.sim.rotorpy import resolve_vehicle

    try:
        resolve_vehicle(vehicle, overrides or None, controller_overrides=ctrl or None)
    except InputError as exc:
        raise InputError(
            f"{where}.{_override_field(exc, tab)}", exc.expected, exc.found, hint=exc.hint
        ) from None
    return spec


def _override_field(exc: InputError, tab: Mapping[str, Any]) -> str:
    """The field of a RotorPy override error as written in the truth table."""
    m = re.fullmatch(r"(overrides|controller_overrides)(?:\['(.+)'\])?", exc.where)
    if m is None:
        return "rotorpy" if exc.where == "vehicle" else exc.where
    group, key = m.group(1), m.group(2)
    if key is None and isinstance(exc.found, str):
        key = exc.found  # an unknown name
    if key is None:
        return group
    if group == "overrides" and key not in tab.get("overrides", {}):
        return key  # given in the table itself
    return f"{group}.{key}"


def _truth_vehicle(name: str, tab: Any, dt: float) -> TruthVehicle:
    where = f"truth.vehicles.{name}"
    tab = table(where, tab)
    if "rotorpy" in tab:
        return parse_rotorpy(name, tab, where)
    return VehicleModel.from_table(name, tab, dt, where=where)


def parse_truth(
    raw: Any,
    vehicles: Mapping[str, Any],
    identify: Mapping[str, IdentifySpec],
    n_sources: int,
    dt: float,
) -> TruthSpec:
    """The ``[truth]`` table."""
    tr = table("truth", raw)
    only_keys("truth", tr, TRUTH_KEYS)
    seed = integer("truth.seed", tr.get("seed", 0), minimum=0, maximum=2**63 - 1)
    truth_vehicles: dict[str, TruthVehicle] = {}
    if "vehicles" in tr:
        tv = table("truth.vehicles", tr["vehicles"])
        only_keys("truth.vehicles", tv, list(vehicles))
        truth_vehicles = {str(k): _truth_vehicle(str(k), v, dt) for k, v in tv.items()}
    for k in identify:
        if k not in truth_vehicles:
            raise InputError(
                f"vehicles.{k}.identify",
                f"a [truth.vehicles.{k}] to fly the excitation flight on",
                None,
            )
    src_noise = None
    if "source_noise_std" in tr:
        sn = tr["source_noise_std"]
        if not isinstance(sn, list) or len(sn) != n_sources:
            raise InputError(
                "truth.source_noise_std",
                f"a list of {n_sources} numbers (m), one per source",
                sn,
            )
        src_noise = tuple(_noise(f"truth.source_noise_std[{i}]", v) for i, v in enumerate(sn))
    return TruthSpec(
        _noise("truth.noise_std", tr.get("noise_std", 0.0)), seed, truth_vehicles, src_noise
    )


def _noise(where: str, value: Any) -> float:
    out = nonnegative(where, value, unit="m")
    if out > MAX_NOISE:
        raise InputError(where, f"a noise level of at most {MAX_NOISE:g} m", value)
    return out
