"""Scenario files (TOML): parsing and validation.

Every field is checked when the file is read, before anything is flown; an error
names the field, what was expected and what was found. The format is described
in the README; :data:`EXAMPLE` is a complete example.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pmol.errors import InputError
from pmol.models.vehicle import VehicleModel
from pmol.references.routes import SHAPES, Route

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "Scenario",
    "SourceSpec",
    "LearningSpec",
    "LimitsSpec",
    "TruthSpec",
    "load_scenario",
    "parse_scenario",
    "read_toml",
]

_MISSING = object()


def read_toml(path: str | os.PathLike) -> dict[str, Any]:
    """Read a TOML file; a syntax error becomes an :class:`InputError` naming the file."""
    p = Path(path)
    with open(p, "rb") as fh:  # FileNotFoundError propagates
        data = fh.read()
    try:
        return tomllib.loads(data.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(str(p), "a valid TOML file", None, hint=str(exc)) from None


def _number(where: str, value: Any, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise InputError(where, "a number", value)
    if positive and value <= 0:
        raise InputError(where, "a positive number", value)
    if nonneg and value < 0:
        raise InputError(where, "a number >= 0", value)
    return float(value)


def _vector(where: str, value: Any, *, nonzero: bool = False) -> np.ndarray:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value] * 3
    if not isinstance(value, list) or len(value) != 3:
        raise InputError(where, "a list of 3 numbers [x, y, z]", value)
    out = np.array([_number(f"{where}[{i}]", v) for i, v in enumerate(value)])
    if nonzero and np.any(out == 0):
        raise InputError(where, "non-zero scale factors (a zero scale cannot be inverted)", value)
    return out


def _table(where: str, value: Any) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise InputError(where, "a table", value)
    return value


def _only(where: str, table: Mapping[str, Any], allowed: set[str]) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise InputError(where, f"only the keys {sorted(allowed)}", unknown)


def _req(where: str, table: Mapping[str, Any], key: str) -> Any:
    if key not in table:
        raise InputError(f"{where}.{key}" if where else key, "a value (missing)")
    return table[key]


@dataclass(frozen=True)
class SourceSpec:
    """One ``[[sources]]`` entry.

    Attributes
    ----------
    index
        0-based position in the file (the order of flight).
    vehicle
        Name of a ``[vehicles.*]`` entry.
    scale
        ``Lambda_k`` (3,), the diagonal of the route scaling.
    start
        Start point of the source's route (m).
    lead
        Samples ahead of the target, or ``None`` for ``"all"`` (recorded beforehand).
    weight
        ``alpha_k`` in the target's law (the weights sum to 1).
    learns_from
        Earlier sources this one learned from (a relay), equal weights.
    """

    index: int
    vehicle: str
    scale: np.ndarray
    start: np.ndarray
    lead: int | None
    weight: float
    learns_from: tuple[int, ...] = ()


@dataclass(frozen=True)
class LearningSpec:
    """The ``[learning]`` table."""

    law: str = "exact"
    robust_filter: str = "none"
    cutoff_hz: float | None = None


@dataclass(frozen=True)
class LimitsSpec:
    """The ``[limits]`` table (m per axis)."""

    max_shift: float | None = None


@dataclass(frozen=True)
class TruthSpec:
    """The ``[truth]`` table: what the simulator really flies."""

    noise_std: float = 0.0
    seed: int = 0
    vehicles: dict[str, VehicleModel] = field(default_factory=dict)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario."""

    name: str
    dt: float
    route: Route
    vehicles: dict[str, VehicleModel]
    target: str
    sources: tuple[SourceSpec, ...]
    learning: LearningSpec
    limits: LimitsSpec
    truth: TruthSpec
    source_file: str | None = None

    def truth_model(self, vehicle: str) -> VehicleModel:
        """The model the simulator flies for ``vehicle`` (the truth, else the nominal)."""
        return self.truth.vehicles.get(vehicle, self.vehicles[vehicle])


def _parse_vehicles(table: Any, dt: float, where: str) -> dict[str, VehicleModel]:
    t = _table(where, table)
    if not t:
        raise InputError(where, "at least one vehicle", {})
    return {str(k): VehicleModel.from_table(str(k), v, dt) for k, v in t.items()}


def _parse_lead(where: str, value: Any) -> int | None:
    if value == "all":
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise InputError(where, 'a whole number of samples >= 0, or "all"', value)
    return int(value)


def parse_scenario(data: Mapping[str, Any], source_file: str | None = None) -> Scenario:
    """Validate a scenario given as nested dicts (the parsed TOML)."""
    _only(
        "scenario",
        data,
        {"name", "dt", "reference", "vehicles", "target", "sources", "learning", "limits", "truth"},
    )
    name = str(data.get("name", Path(source_file).stem if source_file else "scenario"))
    dt = _number("dt", _req("", data, "dt"), positive=True)

    ref = _table("reference", _req("", data, "reference"))
    _only("reference", ref, {"waypoints", "shape", "segment_time", "final_hold"})
    shape = ref.get("shape", "minjerk")
    if shape not in SHAPES:
        raise InputError("reference.shape", f"one of {list(SHAPES)}", shape)
    route = Route(
        _req("reference", ref, "waypoints"),
        shape,
        _number("reference.segment_time", ref.get("segment_time", 1.5), positive=True),
        _number("reference.final_hold", ref.get("final_hold", 1.5), nonneg=True),
    )
    if route.segment_time < dt:
        raise InputError("reference.segment_time", f"at least dt = {dt} s", route.segment_time)

    vehicles = _parse_vehicles(_req("", data, "vehicles"), dt, "vehicles")

    tgt = _table("target", _req("", data, "target"))
    _only("target", tgt, {"vehicle"})
    target = _req("target", tgt, "vehicle")
    if target not in vehicles:
        raise InputError("target.vehicle", f"one of the vehicles {sorted(vehicles)}", target)

    raw_sources = _req("", data, "sources")
    if not isinstance(raw_sources, list) or not raw_sources:
        raise InputError("sources", "a list of [[sources]] tables (at least one)", raw_sources)
    sources: list[SourceSpec] = []
    for k, s in enumerate(raw_sources):
        w = f"sources[{k}]"
        s = _table(w, s)
        _only(w, s, {"vehicle", "scale", "start", "lead", "weight", "learns_from"})
        veh = _req(w, s, "vehicle")
        if veh not in vehicles:
            raise InputError(f"{w}.vehicle", f"one of the vehicles {sorted(vehicles)}", veh)
        learns = s.get("learns_from", [])
        if not isinstance(learns, list) or any(
            isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < k for i in learns
        ):
            raise InputError(
                f"{w}.learns_from", f"a list of indices of earlier sources (< {k})", learns
            )
        lead = _parse_lead(f"{w}.lead", s.get("lead", 1))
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
        sources.append(
            SourceSpec(
                index=k,
                vehicle=veh,
                scale=_vector(f"{w}.scale", s.get("scale", [1.0, 1.0, 1.0]), nonzero=True),
                start=_vector(f"{w}.start", s.get("start", list(route.waypoints[0]))),
                lead=lead,
                weight=_number(f"{w}.weight", s.get("weight", 1.0 / len(raw_sources)), nonneg=True),
                learns_from=tuple(int(i) for i in learns),
            )
        )
    total = sum(s.weight for s in sources)
    if not np.isclose(total, 1.0, rtol=0, atol=1e-9):
        raise InputError(
            "sources[].weight", "weights that sum to 1 (each term estimates the same shift)", total
        )

    lt = _table("learning", data.get("learning", {}))
    _only("learning", lt, {"law", "robust_filter"})
    law = lt.get("law", "exact")
    if law not in ("seed", "exact"):
        raise InputError("learning.law", "one of ['seed', 'exact']", law)
    rf = _table("learning.robust_filter", lt.get("robust_filter", {"kind": "none"}))
    _only("learning.robust_filter", rf, {"kind", "cutoff_hz"})
    kind = rf.get("kind", "none")
    cutoff = None
    if kind == "lowpass":
        cutoff = _number(
            "learning.robust_filter.cutoff_hz",
            _req("learning.robust_filter", rf, "cutoff_hz"),
            positive=True,
        )
        if cutoff >= 0.5 / dt:
            raise InputError(
                "learning.robust_filter.cutoff_hz",
                f"below the Nyquist frequency {0.5 / dt:g} Hz",
                cutoff,
            )
    elif kind != "none":
        raise InputError("learning.robust_filter.kind", "one of ['none', 'lowpass']", kind)
    learning = LearningSpec(law, kind, cutoff)

    lim = _table("limits", data.get("limits", {}))
    _only("limits", lim, {"max_shift"})
    max_shift = lim.get("max_shift")
    if max_shift is not None:
        max_shift = _number("limits.max_shift", max_shift, positive=True)
    limits = LimitsSpec(max_shift)

    tr = _table("truth", data.get("truth", {}))
    _only("truth", tr, {"noise_std", "seed", "vehicles"})
    seed = tr.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise InputError("truth.seed", "a whole number", seed)
    truth_vehicles = {}
    if "vehicles" in tr:
        tv = _table("truth.vehicles", tr["vehicles"])
        for k in tv:
            if k not in vehicles:
                raise InputError(
                    "truth.vehicles", f"names among the vehicles {sorted(vehicles)}", k
                )
        truth_vehicles = {
            str(k): VehicleModel.from_table(str(k), v, dt, where=f"truth.vehicles.{k}")
            for k, v in tv.items()
        }
    truth = TruthSpec(
        _number("truth.noise_std", tr.get("noise_std", 0.0), nonneg=True), seed, truth_vehicles
    )

    return Scenario(
        name=name,
        dt=dt,
        route=route,
        vehicles=vehicles,
        target=target,
        sources=tuple(sources),
        learning=learning,
        limits=limits,
        truth=truth,
        source_file=source_file,
    )


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and validate a scenario file."""
    return parse_scenario(read_toml(path), source_file=str(path))
