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
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pmol.errors import InputError
from pmol.io import atomic_write_text
from pmol.live._auth import KeyRing, development_keys, load_keys
from pmol.live._crazyflie import CrazyflieIO, CrazyflieOptions, CrazyflieStopped
from pmol.live._guard import ShiftFallback
from pmol.live._learner import LearnerNode
from pmol.live._prior import load_prior
from pmol.live._recorder import RecordWriter
from pmol.live._runtime import run_learner_node, run_node
from pmol.live._setup import LearnerOptions, check_live_scenario, live_names
from pmol.live._transport import (
    DEFAULT_ENDPOINT,
    ZenohTransport,
    load_config,
    loopback_config,
)
from pmol.live._vehicle import SimIO, VehicleNode, VehicleOptions, vehicle_route
from pmol.live._wire import TARGET, check_name
from pmol.scenario import Scenario, simulator_of, source_name
from pmol.sim import LinearSimulator, RotorPySimulator, stepper_for

__all__ = [
    "NodeLink",
    "NodeRun",
    "VehicleFlight",
    "node_keys",
    "zenoh_config",
    "run_learner",
    "run_vehicle",
    "make_simulator",
    "write_json",
    "StatusWriter",
    "check_crazyflie_uri",
    "CRAZYFLIE_SCHEMES",
]

log = logging.getLogger("pmol.live")

#: The interpreter's thread switch interval in a node (s; Python's default is 5 ms).
#: Zenoh's threads hand each received message over under the GIL: while the node's loop
#: computes, a message waits for the GIL up to this long before Python switches.
SWITCH_INTERVAL = 2e-4

#: A learner rehearses its path before each round (:meth:`LearnerNode.rehearse`) when its
#: rounds are this far apart (s) or more: at 100 Hz its round took 311-377 us instead of
#: 410-440 us (p50, three runs each, a 2-core machine at load 2.4); at 500 Hz the cost of
#: a rehearsal every 2 ms (a wake-up of the doorbell and the products again) is not worth it.
WARM_DT = 5e-3

#: The link schemes of cflib's drivers (``cflib/crtp``): the Crazyradio, USB, UDP (a
#: simulator), and a TCP or serial bridge.
CRAZYFLIE_SCHEMES = ("radio", "usb", "udp", "tcp", "serial")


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


class StatusWriter:
    """Rewrites a node's status file every ``period`` s, off the node's loop.

    The loop only takes the status (a dict); a writer thread serializes it and
    writes it atomically (with an fsync: 2-7 ms on a loaded machine, which in the loop
    delayed every sample that arrived meanwhile). ``force`` writes in the caller's
    thread, after any write under way (the final status).
    """

    def __init__(
        self, path: Path | None, period: float = 1.0, extra: Callable[[], dict] | None = None
    ) -> None:
        self.path, self.period, self._next = path, period, 0.0
        self.extra = extra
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
                write_json(self.path, self.status_of(node))
            finally:
                with self._cv:
                    self._busy = False
                    self._cv.notify_all()
            return
        if now >= self._next:
            self._next = now + self.period
            snapshot = self.status_of(node)
            with self._cv:
                self._pending = snapshot  # an unwritten older one is superseded
                self._cv.notify_all()
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, daemon=True)
                self._thread.start()

    def status_of(self, node: Any) -> dict:
        """``node.status()`` with the ``extra`` entries (what the file holds)."""
        out = node.status()
        if self.extra is not None:
            out.update(self.extra())
        return out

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


@dataclass(frozen=True)
class NodeLink:
    """How a node reaches the fleet.

    Attributes
    ----------
    keys
        Key file (TOML ``[keys]``); None: public development keys (warned).
    zenoh
        Zenoh config file (JSON5); None: a loopback peer on ``endpoint``.
    endpoint
        Without ``zenoh``: the learner listens here, vehicles connect here.
    fleet
        The ``<fleet>`` of the key expressions.
    """

    keys: str | os.PathLike | None = None
    zenoh: str | os.PathLike | None = None
    endpoint: str = DEFAULT_ENDPOINT
    fleet: str = "pmol"


@dataclass(frozen=True)
class NodeRun:
    """How long a node runs and what it writes.

    Attributes
    ----------
    out
        Directory of its files (status, record, timing); None: none.
    timeout
        Give up after this many seconds.
    linger
        Seconds to keep serving after the node is done (None: the node's default).
    handshake
        Print ``ready`` on stdout once connected (orchestration).
    stats
        Print the stage times (:class:`~pmol.live._stats.StageTimes`) at the end.
    """

    out: str | os.PathLike | None = None
    timeout: float | None = None
    linger: float | None = None
    handshake: bool = False
    stats: bool = False


def run_learner(
    sc: Scenario,
    *,
    link: NodeLink = NodeLink(),
    run: NodeRun = NodeRun(),
    options: LearnerOptions | None = None,
    priors: dict[str, str | os.PathLike] | None = None,
    stop: threading.Event | None = None,
) -> dict:
    """Run the learner of ``sc`` until every shift is out; return its status.

    ``priors``: ``{learner vehicle: SHIFT.csv}`` (:mod:`pmol.live._prior`).
    """
    check_name("--fleet", link.fleet)
    check_live_scenario(sc)
    loaded = {}
    for name, path in (priors or {}).items():
        ref, _, _, _ = vehicle_route(sc, name)
        loaded[name] = load_prior(path, ref, sc.dt)
    node = LearnerNode(
        sc, node_keys(sc, link.keys, link.fleet), fleet=link.fleet, options=options, priors=loaded
    )
    out_dir = None if run.out is None else Path(run.out)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    # every 5 s: the learner's full status (its stage histograms, every source) takes
    # milliseconds to make in its loop; the one-second status message is the compact one
    status = StatusWriter(None if out_dir is None else out_dir / "learner_status.json", period=5.0)
    transport = ZenohTransport(
        zenoh_config(link.zenoh, link.endpoint, listen=True),
        congestion="block",
    )
    _prompt_switching()
    try:
        run_learner_node(
            node,
            transport,
            warm=sc.dt >= WARM_DT,
            stop=stop,
            linger=0.5 if run.linger is None else run.linger,
            timeout=run.timeout,
            on_tick=status,
            ready=lambda n: print("ready", flush=True) if run.handshake else None,
        )
    finally:
        transport.close()
        status(node, force=True)
    if run.stats:
        print(node.times.table(), flush=True)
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


@dataclass(frozen=True)
class VehicleFlight:
    """What a vehicle node flies and how (``pmol node vehicle``).

    Attributes
    ----------
    sim
        ``"lti"`` or ``"rotorpy"`` (a stepping simulator), unless ``mavlink`` or
        ``crazyflie``.
    mavlink
        A MAVLink URL (an autopilot), with ``mavlink_options`` for
        :class:`~pmol.live._mavlink.MavlinkIO`.
    crazyflie
        A cflib URI (a Crazyflie: ``radio://0/80/2M/E7E7E7E7E7``, ``udp://HOST:PORT``),
        flown by :class:`~pmol.live._crazyflie.CrazyflieIO` with ``crazyflie_options``
        (commander, guard: the emergency stop on a lost link or a guard violation ends
        the flight, and the status's ``crazyflie.emergency_stop`` says why).
    fast
        A virtual clock (lockstep): as fast as the messages allow (simulators only).
    start_at
        The Unix time (s) of the target's sample 0; ``"stdin"``: once connected, print
        ``ready`` and read it from stdin; None: two seconds from now.
    max_speed, max_accel, wait, fallback
        Of :class:`~pmol.live._vehicle.VehicleOptions`.
    prior
        ``SHIFT.csv`` learned from its own previous flight (:mod:`pmol.live._prior`).
    timing
        Write ``<name>_timing.json`` (every sample sent and shift received).
    """

    sim: str | None = "lti"
    mavlink: str | None = None
    mavlink_options: dict | None = None
    crazyflie: str | None = None
    crazyflie_options: CrazyflieOptions | None = None
    fast: bool = False
    start_at: float | str | None = None
    max_speed: float | None = None
    max_accel: float | None = None
    wait: float | None = None
    fallback: ShiftFallback = ShiftFallback()
    prior: str | os.PathLike | None = None
    timing: bool = False

    def __post_init__(self) -> None:
        real = [f for f, v in (("--mavlink", self.mavlink), ("--crazyflie", self.crazyflie)) if v]
        if len(real) > 1:
            raise InputError("--crazyflie", "one vehicle: a MAVLink autopilot or a Crazyflie", real)
        if self.fast and real:
            raise InputError("--fast", "a simulator (a real vehicle flies in real time)", real[0])
        if self.crazyflie is not None:
            check_crazyflie_uri(self.crazyflie)


def check_crazyflie_uri(uri: str) -> str:
    """``uri`` if it is a cflib URI (``radio://``, ``usb://``, ``udp://``, ...), else refused."""
    scheme, sep, rest = str(uri).partition("://")
    if not sep or scheme not in CRAZYFLIE_SCHEMES or not rest:
        raise InputError(
            "--crazyflie",
            "a cflib URI (" + ", ".join(f"{s}://..." for s in CRAZYFLIE_SCHEMES) + ")",
            uri,
        )
    return uri


def run_vehicle(
    sc: Scenario,
    name: str,
    *,
    link: NodeLink = NodeLink(),
    run: NodeRun = NodeRun(),
    flight: VehicleFlight = VehicleFlight(),
    stop: threading.Event | None = None,
) -> dict:
    """Fly vehicle ``name`` of ``sc`` live; return its status (see :class:`VehicleFlight`)."""
    fleet = link.fleet
    check_name("--fleet", fleet)
    check_live_scenario(sc)
    ref, scale, start, lead = vehicle_route(sc, name)
    io = _vehicle_io(sc, name, ref, flight)
    handshake = flight.start_at == "stdin"
    if flight.fast:
        pacing, epoch = "lockstep", None
    else:
        pacing = "paced"
        if flight.start_at is None:
            epoch = time.time() + 2.0 + lead * sc.dt
        elif handshake:
            epoch = math.inf  # set by the handshake
        else:
            epoch = float(flight.start_at)
    out_dir = None if run.out is None else Path(run.out)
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
    prior = None if flight.prior is None else load_prior(flight.prior, ref, sc.dt)
    node = VehicleNode(
        sc,
        name,
        node_keys(sc, link.keys, fleet),
        io,
        fleet=fleet,
        options=VehicleOptions(
            pacing=pacing,
            epoch=epoch,
            wait=flight.wait,
            max_speed=flight.max_speed,
            max_accel=flight.max_accel,
            fallback=flight.fallback,
            prior=prior,
        ),
        recorder=recorder,
    )
    node.record_shift_times = flight.timing
    extra = (lambda: {"crazyflie": io.status()}) if isinstance(io, CrazyflieIO) else None
    status = StatusWriter(None if out_dir is None else out_dir / f"{name}_status.json", extra=extra)
    transport = ZenohTransport(
        zenoh_config(link.zenoh, link.endpoint, listen=False),
        congestion="block" if flight.fast else "drop",
    )
    _prompt_switching()
    try:
        run_node(
            node,
            transport,
            stop=stop,
            linger=1.0 if run.linger is None else run.linger,
            timeout=run.timeout,
            on_tick=status,
            ready=(lambda n: _start_handshake(n, transport)) if handshake else None,
        )
    except CrazyflieStopped as exc:  # the motors are off: the flight ends here, said
        log.error("%s: %s after %d of %d samples", name, exc, node.i, node.length)
    finally:
        transport.close()
        io.close()
        if recorder is not None:
            recorder.close()
        status(node, force=True)
        if flight.timing and out_dir is not None:
            write_json(
                out_dir / f"{name}_timing.json",
                {"sample_sent": node.flight_wall, "shift_received": node.shift_wall},
            )
    return status.status_of(node)


def _vehicle_io(sc: Scenario, name: str, ref, flight: VehicleFlight):
    """What flies: the autopilot over MAVLink, or the vehicle's simulator (its own noise)."""
    if flight.mavlink is not None:
        from pmol.live._mavlink import MavlinkIO

        return MavlinkIO(flight.mavlink, sc.dt, ref, **(flight.mavlink_options or {}))
    if flight.crazyflie is not None:
        return CrazyflieIO(flight.crazyflie, sc.dt, flight.crazyflie_options)
    index = (
        None
        if name == TARGET
        else next(k for k in range(len(sc.sources)) if source_name(sc, k) == name)
    )
    # every vehicle draws its own noise (the batch run draws all flights from one stream)
    rng = np.random.default_rng([sc.truth.seed, 0 if index is None else index + 1])
    return SimIO(make_simulator(sc, name, flight.sim or "lti", rng), sc.truth.noise_of(index), rng)


def _start_handshake(node: VehicleNode, transport: ZenohTransport) -> None:
    """Once the learner listens to this vehicle: ``ready`` on stdout, the start time from stdin."""
    key = node.publishes()[-1]  # its status: the learner subscribes to it
    t_end = time.monotonic() + 30.0
    while not transport.matched(key) and time.monotonic() < t_end:
        time.sleep(0.02)
    print("ready", flush=True)
    line = sys.stdin.readline().strip()
    try:
        node.epoch = float(line)
    except ValueError:
        raise InputError("stdin", "the start time (Unix s) after ready", line) from None
