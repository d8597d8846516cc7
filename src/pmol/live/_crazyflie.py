"""The Crazyflie bridge: a live vehicle node flying a Bitcraze Crazyflie (cflib).

:class:`CrazyflieIO` is a :class:`~pmol.live.VehicleIO`: the vehicle node
(:class:`~pmol.live.VehicleNode`) publishes its samples and takes the learner's
shifts (the wire contract, :mod:`pmol.live`) and its governor holds a stale shift,
then ramps it to zero; this module measures and commands the Crazyflie. What it does:

* **Position** from the log subsystem: one log block of ``stateEstimate.x/y/z`` (float)
  at the sample period, rounded to the firmware's unit of 10 ms (``LogConfig.period =
  period_in_ms / 10`` in cflib's ``crazyflie/log.py``; ``logStartBlock(id, period * 10)``
  in the firmware's ``src/modules/src/log.c``), between 10 and 2550 ms. The position is
  the latest one received. The Crazyflie's world frame (x, y, z up) is the scenario's.
* **Setpoints** with the low-level commander (``commander="low"``, the default):
  ``send_position_setpoint(x, y, z, yaw)``, the generic commander's ``TYPE_POSITION``
  (yaw in degrees: ``positionDecoder`` in ``src/modules/src/crtp_commander_generic.c``),
  at priority ``COMMANDER_PRIORITY_CRTP`` (2, ``src/modules/interface/commander.h``),
  above the high-level commander's 1. Or with the high-level commander
  (``commander="high"``): ``go_to(x, y, z, yaw, dt, linear=True)`` (yaw in radians),
  one straight segment per sample.
* **The commander's timeout.** The firmware's supervisor watches the age of the
  low-level setpoint (``src/modules/src/supervisor.c``): older than
  ``COMMANDER_WDT_TIMEOUT_STABILIZE`` (500 ms) it levels the attitude out, older than
  ``COMMANDER_WDT_TIMEOUT_SHUTDOWN`` (2000 ms) it turns the motors off ("won't happen if
  you are using the high level commander", ``docs/functional-areas/sensor-to-control/
  commanders_setpoints.md``). So the bridge keeps sending: the setpoint of every sample,
  and between samples (before the first, while a sample waits for its shift, after the
  last) the last one again every ``resend`` s (0.1 s, five times within the 500 ms).
  If the node dies, the firmware's watchdog takes over: level-out, then motors off.
* **Emergency stop** (:meth:`CrazyflieIO.emergency_stop`) on a lost link (cflib reports
  the link lost, or no position for ``guard.link_timeout`` s) or a guard violation (the
  position further than ``guard.max_error`` from the setpoint on any axis, e.g. an
  estimator that diverges; a position or setpoint outside ``guard.box``): cflib's
  ``send_stop_setpoint`` (``TYPE_STOP``: "stops the motors and fall", ``stopDecoder``)
  and ``supervisor.send_emergency_stop`` (CRTP protocol 12 and later; cflib falls back
  to the localization port's emergency stop before), three times each. The flight
  then ends: :class:`CrazyflieStopped` names the reason.
* **Before the flight** (:meth:`CrazyflieIO.start`) it connects, starts the log block,
  waits for a position and checks the Crazyflie flies (the supervisor's ``is_flying``
  bit, protocol 12 and later; else ``z >= guard.min_altitude``) within
  ``guard.max_start_distance`` of the route's start. pmol does not take off unless told
  (``takeoff=True``: the high-level commander's take-off to the start's height, then a
  go-to to the start, at ``approach_speed``).
* **After the flight** (:meth:`CrazyflieIO.close`) with the low-level commander it hands
  back to the high-level commander: a ``go_to`` to the last setpoint, then
  ``send_notify_setpoint_stop`` (``commanderRelaxPriority``); in this order, because the
  firmware stops the planner when low-level setpoints take over
  (``commanderSetSetpoint`` calls ``crtpCommanderHighLevelStop``) and a stopped planner
  sends a null setpoint, motors off (``crtpCommanderHighLevelGetSetpoint``). Then, on a
  link it opened, it lands (``land=True``, the default: cflib's ``close_link`` sends a
  zero-thrust setpoint, which would drop a hovering Crazyflie) and closes the link. On
  a link it was given (``crazyflie=``) it leaves the Crazyflie hovering there, under the
  high-level commander, to the caller.

Tested without hardware against :class:`pmol.live.CrazyflieSim`, a CRTP
peer on cflib's UDP driver (cflib has no debug driver any more).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, OptionalDependencyError, PmolError

__all__ = [
    "CrazyflieIO",
    "CrazyflieGuard",
    "CrazyflieOptions",
    "CrazyflieStopped",
    "CrazyflieError",
    "fly_crazyflie",
    "log_period_ms",
    "POSITION_VARIABLES",
    "WDT_STABILIZE",
    "WDT_SHUTDOWN",
    "COMMANDERS",
]

log = logging.getLogger("pmol.live")

#: The log variables read as the position (m).
POSITION_VARIABLES = ("stateEstimate.x", "stateEstimate.y", "stateEstimate.z")
#: ``COMMANDER_WDT_TIMEOUT_STABILIZE`` (s): the firmware levels out after it.
WDT_STABILIZE = 0.5
#: ``COMMANDER_WDT_TIMEOUT_SHUTDOWN`` (s): the firmware turns the motors off after it.
WDT_SHUTDOWN = 2.0
#: CRTP protocol version from which the supervisor port (state, emergency stop) exists.
PROTOCOL_SUPERVISOR = 12
#: The supervisor bitfield's "is flying" bit (cflib ``supervisor.BIT_IS_FLYING``).
BIT_IS_FLYING = 4
COMMANDERS = ("low", "high")


class CrazyflieError(PmolError, RuntimeError):
    """The Crazyflie did not connect, answer or is not ready to fly the route."""


class CrazyflieStopped(PmolError, RuntimeError):
    """The bridge stopped the Crazyflie's motors (an emergency stop); ``reason`` says why."""

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(f"emergency stop: {reason}")


@dataclass(frozen=True)
class CrazyflieGuard:
    """When the bridge stops the motors, and what it requires before the flight.

    Parameters
    ----------
    max_error
        Largest distance (m, any axis) of the position from the last setpoint.
    link_timeout
        Seconds without a position that count as a lost link.
    box
        ``((xmin, ymin, zmin), (xmax, ymax, zmax))`` (m): the flying volume, or None.
    max_start_distance
        Largest distance (m, Euclidean) from the route's start at the start.
    min_altitude
        Height (m) above which the Crazyflie counts as flying when its firmware has no
        supervisor port (protocol < 12).
    """

    max_error: float = 1.0
    link_timeout: float = 0.5
    box: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    max_start_distance: float = 0.3
    min_altitude: float = 0.2

    def __post_init__(self) -> None:
        for name in ("max_error", "link_timeout", "max_start_distance", "min_altitude"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise InputError(f"guard.{name}", "a positive finite number", v)
        if self.box is not None:
            lo, hi = np.asarray(self.box, dtype=float)
            if lo.shape != (3,) or not np.all(np.isfinite([lo, hi])) or np.any(lo >= hi):
                raise InputError("guard.box", "((xmin, ymin, zmin), (xmax, ymax, zmax))", self.box)


@dataclass(frozen=True)
class CrazyflieOptions:
    """How the bridge flies (see the module doc).

    Parameters
    ----------
    commander
        ``"low"`` (``send_position_setpoint``) or ``"high"`` (``go_to``).
    yaw_deg
        Yaw setpoint (deg, the Crazyflie's frame).
    resend
        Seconds between repeats of the held setpoint, at most 0.25 (half the firmware's
        500 ms level-out timeout).
    guard
        When to stop the motors.
    timeout
        Seconds to wait for the connection and the first position.
    takeoff
        Take off to the route's start (high-level commander) if on the ground.
    land
        Land after the flight (on a link the bridge opened).
    approach_speed
        Speed (m/s) of the take-off, the approach to the start and the landing.
    toc_cache
        A folder where cflib keeps the TOCs it downloaded (faster connections), or None.
    """

    commander: str = "low"
    yaw_deg: float = 0.0
    resend: float = 0.1
    guard: CrazyflieGuard = field(default_factory=CrazyflieGuard)
    timeout: float = 10.0
    takeoff: bool = False
    land: bool = True
    approach_speed: float = 0.3
    toc_cache: str | None = None

    def __post_init__(self) -> None:
        if self.commander not in COMMANDERS:
            raise InputError("commander", f"one of {list(COMMANDERS)}", self.commander)
        if not (math.isfinite(self.yaw_deg)):
            raise InputError("yaw_deg", "a finite angle (deg)", self.yaw_deg)
        if not 0 < self.resend <= WDT_STABILIZE / 2:
            raise InputError("resend", f"in (0, {WDT_STABILIZE / 2:g}] s", self.resend)
        if not (self.timeout > 0 and self.approach_speed > 0):
            raise InputError(
                "timeout, approach_speed", "positive", (self.timeout, self.approach_speed)
            )


def log_period_ms(dt: float) -> int:
    """The log block's period (ms) for a sample period ``dt`` (s): 10 ms steps, 10-2550."""
    if not (math.isfinite(dt) and dt > 0):
        raise InputError("dt", "a positive sample period (s)", dt)
    return int(min(max(10 * math.floor(dt * 100 + 1e-9), 10), 2550))


def import_cflib():
    """``(cflib.crtp, Crazyflie, LogConfig)``, or an error naming the extra."""
    try:
        import cflib.crtp as crtp
        from cflib.crazyflie import Crazyflie
        from cflib.crazyflie.log import LogConfig
    except ImportError as exc:
        raise OptionalDependencyError("cflib", "crazyflie", "the Crazyflie bridge") from exc
    if not crtp.CLASSES:
        crtp.init_drivers()
    return crtp, Crazyflie, LogConfig


class CrazyflieIO:
    """A vehicle node's Crazyflie over cflib (see the module doc).

    Parameters
    ----------
    uri
        cflib's URI, e.g. ``radio://0/80/2M/E7E7E7E7E7`` or ``udp://127.0.0.1:19850``.
    dt
        Sample period (s).
    options
        How to fly (:class:`CrazyflieOptions`).
    crazyflie
        An open, connected ``cflib.crazyflie.Crazyflie`` to fly instead of opening
        ``uri`` (the caller keeps it: the bridge neither lands nor closes it).
    """

    def __init__(
        self,
        uri: str | None,
        dt: float,
        options: CrazyflieOptions | None = None,
        *,
        crazyflie: Any = None,
    ) -> None:
        if uri is None and crazyflie is None:
            raise InputError("uri", "a cflib URI or an open Crazyflie", None)
        if not (math.isfinite(dt) and dt > 0):
            raise InputError("dt", "a positive sample period (s)", dt)
        self.uri = uri
        self.dt = float(dt)
        self.options = options or CrazyflieOptions()
        self.guard = self.options.guard
        self.period_ms = log_period_ms(self.dt)
        self._cf = crazyflie
        self._owns = crazyflie is None
        self._lock = threading.Lock()
        self._connected = threading.Event()
        self._pos: NDArray[np.float64] | None = None
        self._pos_time = -math.inf
        self._lost: str | None = None
        self._last_sp: NDArray[np.float64] | None = None
        self._last_send = -math.inf
        self._log_conf: Any = None
        self.stopped: str | None = None
        self.sent = 0
        self.received = 0
        self.events: list[tuple[float, str, str]] = []
        self._t0 = time.monotonic()
        self._closed = False

    # ------------------------------------------------------------------ link
    def _event(self, kind: str, detail: str = "") -> None:
        self.events.append((time.monotonic() - self._t0, kind, detail))

    def _connect(self) -> None:
        crtp, Crazyflie, LogConfig = import_cflib()
        if self._cf is None:
            if self.options.toc_cache is None:  # cflib warns at every connection
                logging.getLogger("cflib.crazyflie.toccache").setLevel(logging.ERROR)
            cf = Crazyflie(rw_cache=self.options.toc_cache)
            failed: list[str] = []
            cf.connected.add_callback(lambda uri: self._connected.set())
            cf.connection_failed.add_callback(
                lambda uri, msg: (failed.append(str(msg)), self._connected.set())
            )
            cf.connection_lost.add_callback(self._on_lost)
            self._cf = cf
            cf.open_link(self.uri)
            if not self._connected.wait(self.options.timeout):
                self._close_link()
                raise CrazyflieError(f"{self.uri}: no answer within {self.options.timeout:g} s")
            if failed:
                self._cf = None
                first = failed[0].strip().splitlines()[0] if failed[0].strip() else "?"
                raise CrazyflieError(f"{self.uri}: connection failed: {first}")
            _stop_latency_pings(cf)
        else:
            self._cf.connection_lost.add_callback(self._on_lost)
        self._event("connected", f"CRTP protocol {self.protocol}")
        conf = LogConfig(name="pmol_position", period_in_ms=self.period_ms)
        for name in POSITION_VARIABLES:
            conf.add_variable(name, "float")
        try:
            self._cf.log.add_config(conf)
        except (AttributeError, KeyError) as exc:
            raise CrazyflieError(
                f"{self.uri}: the log TOC has no {', '.join(POSITION_VARIABLES)} ({exc})"
            ) from None
        conf.data_received_cb.add_callback(self._on_position)
        conf.start()
        self._log_conf = conf

    def _on_position(self, timestamp: int, data: dict, conf: Any) -> None:
        try:
            p = np.array([float(data[k]) for k in POSITION_VARIABLES])
        except (KeyError, TypeError, ValueError):  # pragma: no cover - a malformed block
            return
        with self._lock:
            self._pos = p
            self._pos_time = time.monotonic()
            self.received += 1

    def _on_lost(self, uri: str, msg: str) -> None:
        text = str(msg).strip().splitlines()
        self._lost = text[0] if text else "link lost"

    @property
    def protocol(self) -> int:
        """The Crazyflie's CRTP protocol version (-1 before it is known)."""
        try:
            return int(self._cf.platform.get_protocol_version())
        except AttributeError:
            return -1

    def _close_link(self) -> None:
        if self._cf is not None and self._owns:
            try:
                self._cf.close_link()
            except Exception:  # pragma: no cover - a link already gone
                pass

    # ------------------------------------------------------------------ checks
    def _latest(self) -> tuple[NDArray[np.float64] | None, float]:
        with self._lock:
            return (None if self._pos is None else self._pos.copy()), self._pos_time

    def _check(self) -> NDArray[np.float64]:
        """The latest position, or an emergency stop on a lost link or a guard violation."""
        if self.stopped is not None:
            raise CrazyflieStopped(self.stopped)
        if self._lost is not None:
            self.emergency_stop(f"link lost ({self._lost})")
        pos, t = self._latest()
        age = time.monotonic() - t
        if pos is None or age > self.guard.link_timeout:
            self.emergency_stop(
                f"link lost: no position for {age:.2f} s (link_timeout "
                f"{self.guard.link_timeout:g} s)"
                if pos is not None
                else "link lost: no position"
            )
        if not np.all(np.isfinite(pos)):
            self.emergency_stop(f"guard: the position is not finite ({pos.tolist()})")
        if self.guard.box is not None:
            lo, hi = np.asarray(self.guard.box, dtype=float)
            if np.any(pos < lo) or np.any(pos > hi):
                self.emergency_stop(
                    f"guard: the position {_fmt(pos)} left the box {self.guard.box}"
                )
        if self._last_sp is not None:
            err = np.abs(pos - self._last_sp)
            if np.max(err) > self.guard.max_error:
                k = int(np.argmax(err))
                self.emergency_stop(
                    f"guard: {'xyz'[k]} is {err[k]:.2f} m from its setpoint "
                    f"(max_error {self.guard.max_error:g} m)"
                )
        return pos

    def emergency_stop(self, reason: str) -> None:
        """Stop the motors (stop setpoint and the supervisor's emergency stop) and raise."""
        if self.stopped is None:
            self.stopped = reason
            self._event("emergency_stop", reason)
            log.warning("crazyflie %s: emergency stop: %s", self.uri, reason)
            cf = self._cf
            if cf is not None:
                for _ in range(3):
                    try:
                        cf.commander.send_stop_setpoint()
                        if self.protocol >= PROTOCOL_SUPERVISOR:
                            cf.supervisor.send_emergency_stop()
                        else:
                            cf.loc.send_emergency_stop()
                    except Exception:  # pragma: no cover - the link is gone
                        break
        raise CrazyflieStopped(self.stopped)

    # ------------------------------------------------------------------ sending
    def _send(self, sp: NDArray[np.float64]) -> None:
        if self.stopped is not None or self._cf is None:
            return
        x, y, z = (float(v) for v in sp)
        if self.options.commander == "low":
            self._cf.commander.send_position_setpoint(x, y, z, float(self.options.yaw_deg))
        else:
            self._cf.high_level_commander.go_to(
                x, y, z, math.radians(self.options.yaw_deg), self.dt, linear=True
            )
        self._last_sp = np.array([x, y, z])
        self._last_send = time.monotonic()
        self.sent += 1

    def _go(self, goal: NDArray[np.float64], what: str) -> None:
        """High-level go-to ``goal`` at ``approach_speed``; wait until there."""
        pos = self._check()
        dist = float(np.linalg.norm(goal - pos))
        duration = max(dist / self.options.approach_speed, 1.0)
        self._event(what, f"to {_fmt(goal)} in {duration:.1f} s")
        self._cf.high_level_commander.go_to(
            *map(float, goal), math.radians(self.options.yaw_deg), duration
        )
        self._sleep(duration + 0.5)

    def _sleep(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self._check_link_only()
            time.sleep(0.02)

    def _check_link_only(self) -> None:
        if self._lost is not None:
            self.emergency_stop(f"link lost ({self._lost})")
        _, t = self._latest()
        if time.monotonic() - t > self.guard.link_timeout:
            self.emergency_stop("link lost: no position")

    def _flying(self, pos: NDArray[np.float64]) -> bool:
        if self.protocol >= PROTOCOL_SUPERVISOR:
            try:
                return bool((self._cf.supervisor.read_bitfield() >> BIT_IS_FLYING) & 1)
            except Exception:  # pragma: no cover - no answer: judge by the height
                pass
        return bool(pos[2] >= self.guard.min_altitude)

    # ------------------------------------------------------------------ VehicleIO
    def start(self, start: ArrayLike) -> None:
        """Connect, read the position, check the Crazyflie flies near ``start`` (m)."""
        hold = np.asarray(start, dtype=float).reshape(3)
        self._connect()
        t_end = time.monotonic() + self.options.timeout
        while self._latest()[0] is None:
            if time.monotonic() > t_end:
                raise CrazyflieError(
                    f"{self.uri}: no {', '.join(POSITION_VARIABLES)} within "
                    f"{self.options.timeout:g} s"
                )
            time.sleep(0.01)
        pos = self._latest()[0]
        if not self._flying(pos):
            if not self.options.takeoff:
                raise CrazyflieError(
                    f"{self.uri}: the Crazyflie is not flying (at {_fmt(pos)}): take off to "
                    f"the route's start {_fmt(hold)} first, or ask for takeoff"
                )
            duration = max(abs(hold[2] - pos[2]) / self.options.approach_speed, 1.0)
            self._event("takeoff", f"to {hold[2]:.2f} m in {duration:.1f} s")
            self._cf.high_level_commander.takeoff(float(hold[2]), duration)
            self._sleep(duration + 0.5)
            pos = self._check()
        dist = float(np.linalg.norm(pos - hold))
        if self.options.takeoff and dist > 0.05:
            self._go(hold, "approach")
        elif dist > self.guard.max_start_distance:
            raise CrazyflieError(
                f"{self.uri}: the Crazyflie is {dist:.2f} m from the route's start "
                f"{_fmt(hold)} (max_start_distance {self.guard.max_start_distance:g} m): "
                "fly it there first, or ask for takeoff (which also flies to the start)"
            )
        self._last_sp = hold.copy()
        self._send(hold)
        self._event("flying", f"{self.options.commander}-level commander")

    def idle(self, now: float | None = None) -> None:
        """Between samples: check the link and guard, repeat the held setpoint."""
        if self._last_sp is None or self._closed:
            return
        self._check()
        if time.monotonic() - self._last_send >= self.options.resend:
            self._send(self._last_sp)

    def position(self) -> NDArray[np.float64]:
        """The latest position (m); an emergency stop when the link or guard fails."""
        return self._check()

    def command(self, setpoint: NDArray[np.float64], i: int) -> None:
        """Send the setpoint of sample ``i`` (after the guard's checks)."""
        sp = np.asarray(setpoint, dtype=float).reshape(3)
        if not np.all(np.isfinite(sp)):
            self.emergency_stop(f"guard: setpoint {i} is not finite ({sp.tolist()})")
        if self.guard.box is not None:
            lo, hi = np.asarray(self.guard.box, dtype=float)
            if np.any(sp < lo) or np.any(sp > hi):
                self.emergency_stop(f"guard: setpoint {i} {_fmt(sp)} is outside the box")
        self._check()
        self._send(sp)

    def close(self) -> None:
        """Hand back to the high-level commander, land (own link) and close."""
        if self._closed:
            return
        self._closed = True
        cf = self._cf
        try:
            if cf is not None and self.stopped is None and self._lost is None:
                hold = self._last_sp
                if hold is not None and self.options.commander == "low":
                    cf.high_level_commander.go_to(
                        *map(float, hold), math.radians(self.options.yaw_deg), 1.0
                    )
                    cf.commander.send_notify_setpoint_stop()
                    self._event("handed_back", f"high-level commander holds {_fmt(hold)}")
                if self._owns and self.options.land and hold is not None:
                    duration = max(float(hold[2]) / self.options.approach_speed, 1.0)
                    time.sleep(0.2)
                    cf.high_level_commander.land(0.0, duration)
                    self._event("land", f"in {duration:.1f} s")
                    time.sleep(duration + 0.5)
        except CrazyflieStopped:  # pragma: no cover - stopped while landing
            pass
        finally:
            if self._log_conf is not None:
                try:
                    self._log_conf.delete()
                except Exception:  # pragma: no cover - the link is gone
                    pass
            self._close_link()

    def status(self) -> dict:
        """Counters and events of the link."""
        return {
            "uri": self.uri,
            "commander": self.options.commander,
            "log_period_ms": self.period_ms,
            "setpoints_sent": self.sent,
            "positions_received": self.received,
            "emergency_stop": self.stopped,
            "events": [list(e) for e in self.events],
        }


def _stop_latency_pings(cf: Any) -> None:
    """Stop cflib's latency pings (a thread that pings every 0.1 s from connection on).

    In cflib 0.1.34, when the link fails that thread and the driver's receive thread can
    each take the link error at once and wait for the other: the ping thread closes the
    driver (joining the receive thread) while the receive thread stops the link
    statistics (joining the ping thread); the node's own sends then wait forever for
    cflib's send lock (seen when the peer went away, on a loaded machine). The bridge
    does not use the latency figures; without that thread only the receive thread and
    the node's sends see link errors, and neither waits for the other. Links opened by
    the caller are left as they are.
    """
    stats = getattr(cf, "link_statistics", None)
    if stats is not None:
        try:
            stats.stop()
        except Exception:  # pragma: no cover - another cflib's statistics
            pass


def _fmt(v: ArrayLike) -> str:
    return "(" + ", ".join(f"{float(x):.2f}" for x in np.asarray(v).ravel()) + ")"


def fly_crazyflie(
    uri: str | None,
    sc: Any,
    name: str,
    keys: Any,
    transport: Any,
    *,
    options: CrazyflieOptions | None = None,
    crazyflie: Any = None,
    fleet: str = "pmol",
    epoch: float | None = None,
    node: Mapping[str, Any] | None = None,
    run: Mapping[str, Any] | None = None,
) -> dict:
    """Fly vehicle ``name`` of scenario ``sc`` on the Crazyflie at ``uri``; return its status.

    The entry point of ``pmol node vehicle --crazyflie URI``: a paced
    :class:`~pmol.live.VehicleNode` (its key expressions
    ``pmol/<fleet>/<name>/...``, signed with ``keys``, a
    :class:`~pmol.live.KeyRing`) on ``transport`` (a
    :class:`~pmol.live.ZenohTransport` or anything with its methods), flying
    a :class:`CrazyflieIO`.

    Parameters
    ----------
    uri, options, crazyflie
        As for :class:`CrazyflieIO`.
    sc, name, keys, fleet
        The scenario, the vehicle's name in it, the fleet's keys and the key prefix.
    transport
        What carries the messages.
    epoch
        Time (Unix s) of the target's sample 0 (default: 3 s from now).
    node
        More arguments of the vehicle node: ``wait``, ``max_speed``, ``max_accel``,
        ``recorder``, ...
    run
        Arguments of :func:`~pmol.live.run_node`: ``linger`` (default 1 s),
        ``timeout``, ``stop``, ...

    An emergency stop ends the flight: the status's ``crazyflie.emergency_stop`` names
    the reason, and fewer samples are flown.
    """
    from pmol.live._runtime import run_node
    from pmol.live._vehicle import VehicleNode

    io = CrazyflieIO(uri, sc.dt, options, crazyflie=crazyflie)
    vehicle = VehicleNode(
        sc,
        name,
        keys,
        io,
        fleet=fleet,
        pacing="paced",
        epoch=time.time() + 3.0 if epoch is None else float(epoch),
        **dict(node or {}),
    )
    try:
        run_node(vehicle, transport, **{"linger": 1.0, **dict(run or {})})
    except CrazyflieStopped:
        pass
    finally:
        io.close()
    out = vehicle.status()
    out["crazyflie"] = io.status()
    return out
