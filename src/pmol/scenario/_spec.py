"""A validated scenario: plain, frozen data (what :mod:`pmol.scenario` returns).

Nothing here flies or computes: the runner (:mod:`pmol.scenario`) builds
the simulators and the learners from these specs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pmol.models import VehicleModel
from pmol.references import Route
from pmol.sim import RotorPySpec

#: What a ``[truth.vehicles.NAME]`` table is: a linear closed loop or a RotorPy vehicle.
TruthVehicle = VehicleModel | RotorPySpec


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
        ``"auto"``: chosen from the data (:mod:`pmol.transfer`).
    learns_from
        Earlier sources this one learned from (a relay), equal weights.
    name
        The source's node name (``source0``, ... by default): unique, a safe
        identifier usable as a file name and in a Zenoh key.
    """

    index: int
    vehicle: str
    scale: np.ndarray
    start: np.ndarray
    lead: int | None
    weight: float | None
    learns_from: tuple[int, ...] = ()
    name: str = ""

    def __post_init__(self) -> None:
        if not self.name:
            object.__setattr__(self, "name", f"source{self.index}")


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
    """The ``[limits]`` table (per axis; the geofence in absolute positions, m).

    ``geofence_min``/``geofence_max`` (3,) and ``max_overshoot`` (3,) bound the predicted
    flight of the transfer's shift (the limits QP, :mod:`pmol.limits`) and of
    every ILC trial's update (:mod:`pmol.ilc`).
    """

    max_shift: float | None = None
    max_speed: float | None = None
    max_accel: float | None = None
    geofence_min: np.ndarray | None = None
    geofence_max: np.ndarray | None = None
    max_overshoot: np.ndarray | None = None

    @property
    def bounds_outputs(self) -> bool:
        """Whether a geofence or an overshoot bound is given."""
        return any(
            v is not None for v in (self.geofence_min, self.geofence_max, self.max_overshoot)
        )

    @property
    def constrains_setpoint(self) -> bool:
        """Whether a speed or acceleration limit needs the QP (a shift bound alone clips)."""
        return self.max_speed is not None or self.max_accel is not None


@dataclass(frozen=True)
class TruthSpec:
    """The ``[truth]`` table: what the simulator really flies.

    ``vehicles`` maps a vehicle name to its truth: a :class:`VehicleModel` (a
    linear closed loop) or a :class:`~pmol.sim.RotorPySpec`; a vehicle
    without one flies its nominal model.
    """

    noise_std: float = 0.0
    seed: int = 0
    vehicles: dict[str, TruthVehicle] = field(default_factory=dict)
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
    step: float = 1.0
    output_margin: float = 0.0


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
    #: the target's ``[envelope]`` (a FlightEnvelope), "auto" (from the vehicle) or None
    envelope: Any = "auto"

    def truth_of(self, vehicle: str) -> TruthVehicle:
        """What the simulator flies for ``vehicle``: its truth, else its nominal model."""
        return self.truth.vehicles.get(vehicle, self.vehicles[vehicle])

    def envelope_of(self, vehicle: str) -> Any:
        """The flight envelope of ``vehicle`` (a :class:`~pmol.limits.FlightEnvelope`, or
        None with ``envelope = false``): the target's ``[envelope]`` where given, else from
        its truth (a RotorPy vehicle with a preset: ``rotorpy-NAME`` in
        :data:`pmol.limits.AIRFRAMES`) or its name (an airframe's), else None (no
        physics known: the runner warns)."""
        from pmol.limits import AIRFRAMES

        if vehicle == self.target and self.envelope != "auto":
            return self.envelope
        name = getattr(self.truth_of(vehicle), "vehicle", None)
        key = f"rotorpy-{name}".lower() if isinstance(name, str) else ""
        return AIRFRAMES.get(key, AIRFRAMES.get(str(vehicle).lower()))
