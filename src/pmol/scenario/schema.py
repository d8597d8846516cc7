"""Scenario files (TOML): parsing and validation.

Every field is checked when the file is read, before anything is flown; an error
names the field, what was expected and what was found. The format is described
in the README; :data:`EXAMPLE` is a complete example.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pmol.errors import InputError
from pmol.models.vehicle import VehicleModel
from pmol.references.routes import SHAPES, Route
from pmol.sim.backends import LinearSimulator, Simulator, parse_simulator
from pmol.transfer.robust import KINDS as ROBUST_KINDS
from pmol.validate import read_toml, tomllib  # noqa: F401  (re-exported)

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

INVERSES = ("auto", "causal", "zpetc", "stable", "norm-optimal")
ILC_LAWS = ("p", "pd", "inverse", "norm-optimal")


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
        ``alpha_k`` in the target's law (the weights sum to 1); ``None`` for
        ``"auto"``: chosen from the data (:mod:`pmol.transfer.fusion`).
    learns_from
        Earlier sources this one learned from (a relay), equal weights.
    """

    index: int
    vehicle: str
    scale: np.ndarray
    start: np.ndarray
    lead: int | None
    weight: float | None
    learns_from: tuple[int, ...] = ()


@dataclass(frozen=True)
class LearningSpec:
    """The ``[learning]`` table."""

    law: str = "exact"
    robust_filter: str = "auto"
    cutoff_hz: float | None = None
    inverse: str = "auto"
    uncertainty: dict[str, Any] | None = None
    inverse_weights: tuple[float, float] = (1e-8, 0.0)


@dataclass(frozen=True)
class LimitsSpec:
    """The ``[limits]`` table (m per axis)."""

    max_shift: float | None = None
    max_speed: float | None = None
    max_accel: float | None = None

    @property
    def constrains_setpoint(self) -> bool:
        """Whether a speed or acceleration limit needs the QP (a shift bound alone clips)."""
        return self.max_speed is not None or self.max_accel is not None


@dataclass(frozen=True)
class TruthSpec:
    """The ``[truth]`` table: what the simulator really flies."""

    noise_std: float = 0.0
    seed: int = 0
    vehicles: dict[str, Simulator] = field(default_factory=dict)
    source_noise_std: tuple[float, ...] | None = None

    def noise_of(self, source: int | None) -> float:
        """Measurement noise (m) of a source (``None``: the target)."""
        if source is not None and self.source_noise_std is not None:
            return self.source_noise_std[source]
        return self.noise_std


@dataclass(frozen=True)
class IterationsSpec:
    """The ``[iterations]`` table: trial-to-trial ILC of the target after transfer."""

    trials: int = 0
    law: str = "norm-optimal"
    start: str = "transfer"
    options: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class IdentifySpec:
    """``[vehicles.NAME] identify = true``: identify the model from an excitation flight."""

    duration: float = 40.0
    amplitude: float = 0.3
    band_hz: tuple[float, float] = (0.05, 3.0)
    order: int | str = "auto"
    max_speed: float | None = None
    max_accel: float | None = None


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
    iterations: IterationsSpec = field(default_factory=IterationsSpec)
    identify: dict[str, IdentifySpec] = field(default_factory=dict)
    source_file: str | None = None

    def simulator(self, vehicle: str) -> Simulator:
        """What the simulator flies for ``vehicle`` (the truth, else the nominal model)."""
        if vehicle in self.truth.vehicles:
            return self.truth.vehicles[vehicle]
        return LinearSimulator(self.vehicles[vehicle])


def _parse_identify(where: str, table: Mapping[str, Any]) -> IdentifySpec:
    if table.get("identify") is not True:
        raise InputError(
            f"{where}.identify", "true (or give x, y, z entries)", table.get("identify")
        )
    _only(where, table, {"identify", "identification"})
    opts = _table(f"{where}.identification", table.get("identification", {}))
    _only(
        f"{where}.identification",
        opts,
        {"duration", "amplitude", "band_hz", "order", "max_speed", "max_accel"},
    )
    band = opts.get("band_hz", [0.05, 3.0])
    if not isinstance(band, list) or len(band) != 2:
        raise InputError(f"{where}.identification.band_hz", "[f_low, f_high] in Hz", band)
    lo, hi = (_number(f"{where}.identification.band_hz", b, positive=True) for b in band)
    if lo >= hi:
        raise InputError(f"{where}.identification.band_hz", "f_low < f_high", band)
    order = opts.get("order", "auto")
    if order != "auto" and (isinstance(order, bool) or not isinstance(order, int) or order < 1):
        raise InputError(f"{where}.identification.order", '"auto" or an order >= 1', order)
    lim = {}
    for key in ("max_speed", "max_accel"):
        if key in opts:
            lim[key] = _number(f"{where}.identification.{key}", opts[key], positive=True)
    return IdentifySpec(
        duration=_number(
            f"{where}.identification.duration", opts.get("duration", 40.0), positive=True
        ),
        amplitude=_number(
            f"{where}.identification.amplitude", opts.get("amplitude", 0.3), positive=True
        ),
        band_hz=(lo, hi),
        order=order,
        **lim,
    )


def _parse_vehicles(
    table: Any, dt: float, where: str
) -> tuple[dict[str, VehicleModel | None], dict[str, IdentifySpec]]:
    t = _table(where, table)
    if not t:
        raise InputError(where, "at least one vehicle", {})
    models: dict[str, VehicleModel | None] = {}
    ident: dict[str, IdentifySpec] = {}
    for k, v in t.items():
        w = f"{where}.{k}"
        if isinstance(v, Mapping) and "identify" in v:
            ident[str(k)] = _parse_identify(w, v)
            models[str(k)] = None
        else:
            models[str(k)] = VehicleModel.from_table(str(k), v, dt)
    return models, ident


def _weight(where: str, value: Any) -> float | None:
    if value == "auto":
        return None
    return _number(where, value, nonneg=True)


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
        {
            "name",
            "dt",
            "reference",
            "vehicles",
            "target",
            "sources",
            "learning",
            "limits",
            "truth",
            "iterations",
        },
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

    vehicles, identify = _parse_vehicles(_req("", data, "vehicles"), dt, "vehicles")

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
                weight=_weight(f"{w}.weight", s.get("weight", 1.0 / len(raw_sources))),
                learns_from=tuple(int(i) for i in learns),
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

    lt = _table("learning", data.get("learning", {}))
    _only("learning", lt, {"law", "robust_filter", "inverse", "uncertainty", "inverse_weights"})
    law = lt.get("law", "exact")
    if law not in ("seed", "exact"):
        raise InputError("learning.law", "one of ['seed', 'exact']", law)
    rf = _table("learning.robust_filter", lt.get("robust_filter", {"kind": "auto"}))
    _only("learning.robust_filter", rf, {"kind", "cutoff_hz"})
    kind = rf.get("kind", "auto")
    cutoff = None
    if kind not in ROBUST_KINDS:
        raise InputError("learning.robust_filter.kind", f"one of {list(ROBUST_KINDS)}", kind)
    if kind in ("lowpass", "causal-lowpass"):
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
    elif "cutoff_hz" in rf:
        raise InputError(
            "learning.robust_filter.cutoff_hz", f'no cutoff with kind = "{kind}"', rf["cutoff_hz"]
        )
    inverse = lt.get("inverse", "auto")
    if inverse not in INVERSES:
        raise InputError("learning.inverse", f"one of {list(INVERSES)}", inverse)
    unc = None
    if "uncertainty" in lt:
        u = _table("learning.uncertainty", lt["uncertainty"])
        _only("learning.uncertainty", u, {"kind", "bound", "above_hz"})
        if u.get("kind", "multiplicative") != "multiplicative":
            raise InputError("learning.uncertainty.kind", "'multiplicative'", u.get("kind"))
        unc = {
            "kind": "multiplicative",
            "bound": _number(
                "learning.uncertainty.bound",
                _req("learning.uncertainty", u, "bound"),
                positive=True,
            ),
            "above_hz": _number(
                "learning.uncertainty.above_hz", u.get("above_hz", 1.0), positive=True
            ),
        }
    iw = lt.get("inverse_weights", [1e-8, 0.0])
    if not isinstance(iw, list) or len(iw) != 2:
        raise InputError("learning.inverse_weights", "[w_s, w_d], two numbers >= 0", iw)
    iw = tuple(_number(f"learning.inverse_weights[{i}]", v, nonneg=True) for i, v in enumerate(iw))
    if sum(iw) == 0:
        raise InputError("learning.inverse_weights", "weights that are not both zero", list(iw))
    learning = LearningSpec(law, kind, cutoff, inverse, unc, iw)

    lim = _table("limits", data.get("limits", {}))
    _only("limits", lim, {"max_shift", "max_speed", "max_accel"})
    limits = LimitsSpec(
        **{
            k: _number(f"limits.{k}", lim[k], positive=True)
            for k in ("max_shift", "max_speed", "max_accel")
            if k in lim
        }
    )

    tr = _table("truth", data.get("truth", {}))
    _only("truth", tr, {"noise_std", "seed", "vehicles", "source_noise_std"})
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
            str(k): parse_simulator(str(k), v, dt, where=f"truth.vehicles.{k}")
            for k, v in tv.items()
        }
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
        if not isinstance(sn, list) or len(sn) != len(sources):
            raise InputError(
                "truth.source_noise_std",
                f"a list of {len(sources)} numbers (m), one per source",
                sn,
            )
        src_noise = tuple(
            _number(f"truth.source_noise_std[{i}]", v, nonneg=True) for i, v in enumerate(sn)
        )
    truth = TruthSpec(
        _number("truth.noise_std", tr.get("noise_std", 0.0), nonneg=True),
        seed,
        truth_vehicles,
        src_noise,
    )

    it = _table("iterations", data.get("iterations", {}))
    _only("iterations", it, {"trials", "law", "start", "gains"})
    trials = it.get("trials", 0)
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 0:
        raise InputError("iterations.trials", "a whole number of trials >= 0", trials)
    ilc_law = it.get("law", "norm-optimal")
    if ilc_law not in ILC_LAWS:
        raise InputError("iterations.law", f"one of {list(ILC_LAWS)}", ilc_law)
    start = it.get("start", "transfer")
    if start not in ("transfer", "zero"):
        raise InputError("iterations.start", "one of ['transfer', 'zero']", start)
    gains = dict(_table("iterations.gains", it.get("gains", {})))
    iterations = IterationsSpec(trials, ilc_law, start, gains)
    if trials and limits.constrains_setpoint:
        raise InputError(
            "iterations",
            "no speed or acceleration limits with ILC trials (the trials saturate at "
            "max_shift only; the QP is applied to the transferred shift)",
            {
                k: v
                for k, v in (("max_speed", limits.max_speed), ("max_accel", limits.max_accel))
                if v is not None
            },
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
        iterations=iterations,
        identify=identify,
        source_file=source_file,
    )


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read and validate a scenario file."""
    return parse_scenario(read_toml(path), source_file=str(path))
