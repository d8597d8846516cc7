"""Starting nodes as the command line does: keys, Zenoh config, what flies, files.

:func:`run_learner` and :func:`run_vehicle` are what ``pmol node learner`` and
``pmol node vehicle`` call; they open the Zenoh session, run the node until it is done
(:func:`pmol.live._runtime.run_node`), write its files and close everything. Files in
``out``: ``<name>.csv`` (a vehicle's flight record, written as it flies),
``<name>_status.json`` (the node's counters, rewritten every second and at the end)
and, with ``timing``, ``<name>_timing.json`` (monotonic clock of every sample sent
and shift received, for latency figures).
"""

from __future__ import annotations

import json
import logging
import math
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from pmol.errors import InputError
from pmol.io.atomic import atomic_write_text
from pmol.live._auth import KeyRing, development_keys, load_keys
from pmol.live._learner import LearnerNode, check_live_scenario, live_names
from pmol.live._recorder import RecordWriter
from pmol.live._runtime import run_learner_node, run_node
from pmol.live._transport import (
    DEFAULT_ENDPOINT,
    ZenohTransport,
    load_config,
    loopback_config,
)
from pmol.live._vehicle import SimIO, VehicleNode, vehicle_route
from pmol.live._wire import TARGET, check_name
from pmol.scenario.design import simulator_of, source_name
from pmol.scenario.spec import Scenario
from pmol.sim.backends import LinearSimulator, RotorPySimulator
from pmol.sim.stepping import stepper_for

__all__ = [
    "node_keys",
    "zenoh_config",
    "run_learner",
    "run_vehicle",
    "make_simulator",
    "write_json",
]

log = logging.getLogger("pmol.live")

#: The interpreter's thread switch interval in a node (s; Python's default is 5 ms).
#: Zenoh's threads hand each received message over under the GIL: while the node's loop
#: computes, a message waits for the GIL up to this long before Python switches.
SWITCH_INTERVAL = 2e-4


def _prompt_switching() -> None:
    if sys.getswitchinterval() > SWITCH_INTERVAL:
        sys.setswitchinterval(SWITCH_INTERVAL)


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as JSON atomically (non-finite numbers as null)."""

    def clean(o):
        if isinstance(o, dict):
            return {str(k): clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        if isinstance(o, (float, np.floating)):
            return float(o) if math.isfinite(o) else None
        if isinstance(o, np.integer):
            return int(o)
        if isinstance(o, np.bool_):
            return bool(o)
        if isinstance(o, np.ndarray):
            return clean(o.tolist())
        return o

    atomic_write_text(path, json.dumps(clean(obj), indent=1, allow_nan=False) + "\n")


def node_keys(sc: Scenario, keys: str | os.PathLike | None, fleet: str) -> KeyRing:
    """The key file's keys (every node of ``sc`` needs one), or development keys (warned)."""
    names = live_names(sc)
    if keys is None:
        log.warning(
            "no --keys: messages are signed with public development keys; anyone on the "
            "network can forge them (make a key file with pmol node keys)"
        )
        return development_keys(fleet, names)
    return load_keys(keys, needed=names)


def zenoh_config(zenoh: str | os.PathLike | None, endpoint: str, *, listen: bool) -> Any:
    """The ``--zenoh`` file, else a loopback peer that listens on ``endpoint`` (the learner)
    or connects to it (a vehicle).

    Returns a Zenoh config.
    """
    if zenoh is not None:
        return load_config(zenoh)
    if listen:
        return loopback_config(listen=[endpoint])
    return loopback_config(connect=[endpoint])


class _StatusWriter:
    """Rewrites a node's status file every ``period`` s, off the node's loop.

    The loop only takes the status (a dict, ~15 us); a writer thread serializes it and
    writes it atomically (with an fsync: 2-7 ms on a loaded machine, which in the loop
    delayed every sample that arrived meanwhile). ``force`` writes in the caller's
    thread, after any write under way (the final status).
    """

    def __init__(self, path: Path | None, period: float = 1.0) -> None:
        self.path, self.period, self._next = path, period, 0.0
        self._pending: dict | None = None
        self._cv = threading.Condition()
        self._busy = False
        self._thread: threading.Thread | None = None

    def __call__(self, node: Any, force: bool = False) -> None:
        if self.path is None:
            return
        now = time.monotonic()
        if force:
            with self._cv:
                self._pending = None
                while self._busy:
                    self._cv.wait()
                self._busy = True
            try:
                write_json(self.path, node.status())
            finally:
                with self._cv:
                    self._busy = False
                    self._cv.notify_all()
            return
        if now >= self._next:
            self._next = now + self.period
            snapshot = node.status()
            with self._cv:
                self._pending = snapshot  # an unwritten older one is superseded
                self._cv.notify_all()
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, daemon=True)
                self._thread.start()

    def _run(self) -> None:
        while True:
            with self._cv:
                while self._pending is None or self._busy:
                    self._cv.wait()
                snapshot, self._pending = self._pending, None
                self._busy = True
            try:
                write_json(self.path, snapshot)
            except Exception as exc:  # pragma: no cover - a full disk: keep flying
                log.warning("could not write %s: %s", self.path, exc)
            finally:
                with self._cv:
                    self._busy = False
                    self._cv.notify_all()


def run_learner(
    sc: Scenario,
    *,
    keys: str | os.PathLike | None = None,
    zenoh: str | os.PathLike | None = None,
    endpoint: str = DEFAULT_ENDPOINT,
    fleet: str = "pmol",
    out: str | os.PathLike | None = None,
    window: int = 64,
    timeout: float | None = None,
    linger: float = 0.5,
    stop: threading.Event | None = None,
    handshake: bool = False,
) -> dict:
    """Run the learner of ``sc`` until every shift is out; return its status.

    With ``handshake`` it prints ``ready`` on stdout once it listens.
    """
    check_name("--fleet", fleet)
    check_live_scenario(sc)
    node = LearnerNode(sc, node_keys(sc, keys, fleet), fleet=fleet, window=window)
    out_dir = None if out is None else Path(out)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    status = _StatusWriter(None if out_dir is None else out_dir / "learner_status.json")
    transport = ZenohTransport(zenoh_config(zenoh, endpoint, listen=True), congestion="block")
    _prompt_switching()
    try:
        run_learner_node(
            node,
            transport,
            stop=stop,
            linger=linger,
            timeout=timeout,
            on_tick=status,
            ready=lambda n: print("ready", flush=True) if handshake else None,
        )
    finally:
        transport.close()
        status(node, force=True)
    return node.status()


def make_simulator(sc: Scenario, name: str, kind: str, rng: np.random.Generator | None):
    """The stepping simulator of vehicle ``name``: ``"lti"`` (linear) or ``"rotorpy"``."""
    vehicle = (
        sc.target
        if name == TARGET
        else next(s.vehicle for k, s in enumerate(sc.sources) if source_name(sc, k) == name)
    )
    sim = simulator_of(sc, vehicle)
    if kind == "lti":
        if not isinstance(sim, LinearSimulator):
            sim = LinearSimulator(sc.vehicles[vehicle])
    elif kind == "rotorpy":
        if not isinstance(sim, RotorPySimulator):
            raise InputError(
                "--sim rotorpy", f"a [truth.vehicles.{vehicle}] rotorpy = ... entry", vehicle
            )
    else:
        raise InputError("--sim", "one of ['lti', 'rotorpy']", kind)
    return stepper_for(sim, rng)


def run_vehicle(
    sc: Scenario,
    name: str,
    *,
    sim: str | None = "lti",
    mavlink: str | None = None,
    fast: bool = False,
    start_at: float | str | None = None,
    keys: str | os.PathLike | None = None,
    zenoh: str | os.PathLike | None = None,
    endpoint: str = DEFAULT_ENDPOINT,
    fleet: str = "pmol",
    out: str | os.PathLike | None = None,
    max_speed: float | None = None,
    max_accel: float | None = None,
    wait: float | None = None,
    linger: float = 1.0,
    timeout: float | None = None,
    timing: bool = False,
    stop: threading.Event | None = None,
    mavlink_options: dict | None = None,
) -> dict:
    """Fly vehicle ``name`` of ``sc`` live; return its status.

    ``start_at``: the Unix time (s) of the target's sample 0; ``"stdin"``: once connected
    to the learner, print ``ready`` on stdout and read that time from a line of stdin
    (the handshake of ``pmol live demo``); None: two seconds from now.
    """
    check_name("--fleet", fleet)
    check_live_scenario(sc)
    ref, scale, start, lead = vehicle_route(sc, name)
    index = (
        None
        if name == TARGET
        else next(k for k in range(len(sc.sources)) if source_name(sc, k) == name)
    )
    noise = sc.truth.noise_of(index)
    # every vehicle draws its own noise (the batch run draws all flights from one stream)
    rng = np.random.default_rng([sc.truth.seed, 0 if index is None else index + 1])
    if mavlink is not None:
        from pmol.live._mavlink import MavlinkIO

        io = MavlinkIO(mavlink, sc.dt, ref, **(mavlink_options or {}))
    else:
        io = SimIO(make_simulator(sc, name, sim or "lti", rng), noise, rng)
    handshake = start_at == "stdin"
    if fast:
        pacing, epoch = "lockstep", None
    else:
        pacing = "paced"
        if start_at is None:
            epoch = time.time() + 2.0 + lead * sc.dt
        elif handshake:
            epoch = math.inf  # set by the handshake
        else:
            epoch = float(start_at)
    out_dir = None if out is None else Path(out)
    recorder = None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        recorder = RecordWriter(
            out_dir / f"{name}.csv",
            vehicle=name,
            dt=sc.dt,
            scale=scale,
            start=start,
            origin=sc.route.waypoints[0],
            meta={"live": True, "fleet": fleet, "scenario": sc.name, "pacing": pacing},
        )
    node = VehicleNode(
        sc,
        name,
        node_keys(sc, keys, fleet),
        io,
        fleet=fleet,
        pacing=pacing,
        epoch=epoch,
        wait=wait,
        max_speed=max_speed,
        max_accel=max_accel,
        recorder=recorder,
    )
    node.record_shift_times = timing
    status = _StatusWriter(None if out_dir is None else out_dir / f"{name}_status.json")
    transport = ZenohTransport(
        zenoh_config(zenoh, endpoint, listen=False), congestion="block" if fast else "drop"
    )

    def ready(n: VehicleNode) -> None:
        if not handshake:
            return
        key = n.publishes()[-1]  # its status: the learner subscribes to it
        t_end = time.monotonic() + 30.0
        while not transport.matched(key) and time.monotonic() < t_end:
            time.sleep(0.02)
        print("ready", flush=True)
        line = sys.stdin.readline().strip()
        try:
            n.epoch = float(line)
        except ValueError:
            raise InputError("stdin", "the start time (Unix s) after ready", line) from None

    _prompt_switching()
    try:
        run_node(
            node, transport, stop=stop, linger=linger, timeout=timeout, on_tick=status, ready=ready
        )
    finally:
        transport.close()
        io.close()
        if recorder is not None:
            recorder.close()
        status(node, force=True)
        if timing and out_dir is not None:
            write_json(
                out_dir / f"{name}_timing.json",
                {"sample_sent": node.flight_wall, "shift_received": node.shift_wall},
            )
    return node.status()
