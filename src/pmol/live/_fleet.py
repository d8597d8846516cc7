"""A scenario's whole live fleet in one process: the learner and every vehicle on a
:class:`~pmol.live._bus.VirtualBus` (a virtual clock), for tests, benchmarks and trials.

The nodes are the very objects the command line runs on Zenoh
(:class:`~pmol.live._learner.LearnerNode`, :class:`~pmol.live._vehicle.VehicleNode`,
flying stepping simulators); only the link differs.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pmol.live._auth import KeyRing, development_keys
from pmol.live._bus import VirtualBus
from pmol.live._faults import FaultPlan
from pmol.live._learner import LearnerNode
from pmol.live._setup import live_names
from pmol.live._vehicle import SimIO, VehicleNode
from pmol.live._wire import TARGET
from pmol.scenario import Scenario, simulator_of, source_name
from pmol.sim import stepper_for

__all__ = ["VirtualFleet", "virtual_fleet"]


@dataclass
class VirtualFleet:
    """The nodes of a live flight on a virtual bus."""

    sc: Scenario
    bus: VirtualBus
    keys: KeyRing
    learner: LearnerNode | None
    vehicles: dict[str, VehicleNode] = field(default_factory=dict)

    @property
    def target(self) -> VehicleNode:
        """The target's node."""
        return self.vehicles[TARGET]

    def run(self, until: float | None = None) -> VirtualFleet:
        """Run the bus (until every node is done, or ``until``)."""
        self.bus.run(until)
        return self

    def new_learner(self, **kwargs) -> LearnerNode:
        """Start a (new) learner on the bus, e.g. after :meth:`kill_learner`."""
        self.learner = self.bus.add(LearnerNode(self.sc, self.keys, **kwargs))
        return self.learner

    def kill_learner(self) -> None:
        """The learner crashes: nothing more goes in or out of it."""
        if self.learner is not None:
            self.bus.remove(self.learner)
            self.learner = None


def virtual_fleet(
    sc: Scenario,
    *,
    keys: KeyRing | None = None,
    faults: FaultPlan | None = None,
    latency: float = 200e-6,
    epoch: float = 1.0,
    max_speed: float | None = None,
    max_accel: float | None = None,
    wait: float | None = None,
    learner: bool = True,
    learner_kwargs: dict | None = None,
    rng_seed: int | None = None,
) -> VirtualFleet:
    """Build the fleet of ``sc`` on a new virtual bus (paced, target's sample 0 at ``epoch``).

    Every vehicle flies its scenario simulator (stepping), measured with the scenario's
    noise (each vehicle its own Generator, from ``[truth] seed``).
    """
    keys = development_keys("pmol", live_names(sc)) if keys is None else keys
    bus = VirtualBus(latency=latency, faults=faults)
    fleet = VirtualFleet(sc, bus, keys, None)
    if learner:
        fleet.new_learner(**(learner_kwargs or {}))
    seed = sc.truth.seed if rng_seed is None else rng_seed
    entries = [(TARGET, sc.target, None)] + [
        (source_name(sc, k), s.vehicle, k) for k, s in enumerate(sc.sources)
    ]
    for name, vehicle, index in entries:
        rng = np.random.default_rng([seed, 0 if index is None else index + 1])
        io = SimIO(stepper_for(simulator_of(sc, vehicle), rng), sc.truth.noise_of(index), rng)
        node = VehicleNode(
            sc,
            name,
            keys,
            io,
            pacing="paced",
            epoch=epoch,
            wait=wait,
            max_speed=max_speed,
            max_accel=max_accel,
        )
        fleet.vehicles[name] = bus.add(node)
    return fleet
