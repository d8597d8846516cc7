"""The MAVLink bridge: a live vehicle node flying a PX4 or ArduPilot autopilot (pymavlink).

ENU (pmol) and NED (MAVLink) meet here and nowhere else: ``ned = (y, x, -z)`` of
``enu = (x, y, z)`` (:func:`enu_to_ned`, its own inverse).

What it does, as :class:`~pmol.live._vehicle.VehicleIO`:

* waits for the autopilot's heartbeat (PX4 or ArduPilot), and for it to be armed:
  pmol never arms, takes off or lands a vehicle;
* sends its own heartbeat (2 Hz) and, before the flight, streams the hold setpoint at
  the route's start for :data:`PROOF_OF_LIFE` seconds at 20 Hz (PX4 engages
  offboard only after more than 1 s of a stream above 2 Hz), then asks for OFFBOARD
  (PX4) or GUIDED (ArduPilot) and waits until the heartbeat shows it;
* at every sample sends ``SET_POSITION_TARGET_LOCAL_NED`` in ``MAV_FRAME_LOCAL_NED``:
  the position setpoint (route + shift) and, with ``feedforward="route"``, the
  route's velocity and acceleration (central differences) with ``type_mask``
  :data:`MASK_POS_VEL_ACC` (3072; 2048 with a yaw), or the position alone
  (:data:`MASK_POS`, 3576; 2552 with a yaw); between samples (before and after the
  flight) it repeats the last setpoint at 20 Hz, above the offboard rate floor;
* reads ``LOCAL_POSITION_NED``: the measured position is the latest one, or NaN
  when older than ``stale`` seconds (the node then does not publish that sample);
* on close asks PX4 for AUTO.LOITER (position hold); ArduPilot holds in GUIDED. If
  the node dies, PX4's own offboard loss timeout (``COM_OF_LOSS_T``) takes over.

The scenario's coordinates are the autopilot's local frame, in ENU.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, OptionalDependencyError, PmolError

__all__ = [
    "MavlinkIO",
    "MavlinkError",
    "enu_to_ned",
    "type_mask",
    "MASK_POS",
    "MASK_POS_VEL_ACC",
    "PROOF_OF_LIFE",
    "PX4_OFFBOARD",
    "PX4_AUTO_LOITER",
    "px4_custom_mode",
    "import_mavutil",
    "route_derivatives",
]

IGNORE_PX, IGNORE_PY, IGNORE_PZ = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_AFX, IGNORE_AFY, IGNORE_AFZ = 64, 128, 256
FORCE, IGNORE_YAW, IGNORE_YAW_RATE = 512, 1024, 2048
#: Position, velocity and acceleration; yaw and yaw rate ignored.
MASK_POS_VEL_ACC = IGNORE_YAW | IGNORE_YAW_RATE
#: Position only; yaw and yaw rate ignored.
MASK_POS = (
    MASK_POS_VEL_ACC | IGNORE_VX | IGNORE_VY | IGNORE_VZ | IGNORE_AFX | IGNORE_AFY | IGNORE_AFZ
)
#: Seconds of setpoint stream before asking for offboard (PX4 needs more than 1 s).
PROOF_OF_LIFE = 1.3
#: PX4 main modes in the heartbeat's ``custom_mode`` (bits 16-23; sub mode bits 24-31).
PX4_POSCTL, PX4_AUTO, PX4_OFFBOARD = 3, 4, 6
PX4_AUTO_LOITER = 3  # sub mode of AUTO
ARDUPILOT_GUIDED = 4
MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4 = 3, 12
MAV_FRAME_LOCAL_NED = 1
MAV_CMD_DO_SET_MODE = 176
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128


class MavlinkError(PmolError, RuntimeError):
    """The autopilot did not answer, is not armed or refused the mode."""


def enu_to_ned(v: ArrayLike) -> NDArray[np.float64]:
    """ENU ``(x east, y north, z up)`` to NED ``(north, east, down)``; also NED to ENU."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def type_mask(feedforward: bool, yaw: bool) -> int:
    """``SET_POSITION_TARGET_LOCAL_NED.type_mask``: which fields the autopilot uses."""
    mask = MASK_POS_VEL_ACC if feedforward else MASK_POS
    return mask & ~IGNORE_YAW if yaw else mask


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4's ``custom_mode`` of a heartbeat for a main and sub mode."""
    return (main << 16) | (sub << 24)


def import_mavutil():
    """pymavlink's ``mavutil``, or an :class:`OptionalDependencyError` naming the extra."""
    try:
        from pymavlink import mavutil
    except ImportError as exc:
        raise OptionalDependencyError("pymavlink", "live", "the MAVLink bridge") from exc
    return mavutil


def route_derivatives(ref: NDArray[np.float64], dt: float) -> tuple[NDArray, NDArray]:
    """Velocity and acceleration of the route (central differences), ``(N, 3)`` each."""
    from pmol.sim.rotorpy import setpoint_derivatives

    return setpoint_derivatives(ref, dt)


class MavlinkIO:
    """A vehicle node's autopilot over MAVLink (see the module doc).

    Parameters
    ----------
    url
        pymavlink connection string, e.g. ``udpout:127.0.0.1:14540`` (PX4 SITL's offboard
        port) or ``/dev/ttyACM0``.
    dt
        Sample period (s), at most 0.1 (the setpoint stream's rate is ``1 / dt``).
    ref
        The vehicle's route ``(N, 3)`` (m, ENU), for the velocity and acceleration
        feedforward.
    feedforward
        ``"route"`` or ``"none"``.
    yaw_deg
        Yaw setpoint (deg, ENU: 0 = east, counter-clockwise), or None to hold the heading.
    stale
        Seconds after which a position counts as missing.
    timeout
        Seconds to wait for the heartbeat, the position and the mode.
    """

    def __init__(
        self,
        url: str,
        dt: float,
        ref: ArrayLike,
        *,
        feedforward: str = "route",
        yaw_deg: float | None = None,
        stale: float = 0.5,
        timeout: float = 10.0,
        source_system: int = 255,
        source_component: int = 191,
    ) -> None:
        if not 0 < dt <= 0.1:
            raise InputError("dt", "at most 0.1 s for a MAVLink setpoint stream", dt)
        if feedforward not in ("route", "none"):
            raise InputError("feedforward", "one of ['route', 'none']", feedforward)
        self.url = url
        self.dt = float(dt)
        self.ref = np.asarray(ref, dtype=float)
        self.feedforward = feedforward
        self.vel, self.acc = route_derivatives(self.ref, self.dt)
        self.yaw = None if yaw_deg is None else math.radians(90.0 - yaw_deg)  # ENU -> NED yaw
        self.mask = type_mask(feedforward == "route", self.yaw is not None)
        self.stale = float(stale)
        self.timeout = float(timeout)
        self._src = (source_system, source_component)
        self._conn: Any = None
        self._lock = threading.Lock()
        self._state_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._pos: NDArray[np.float64] | None = None
        self._pos_time = -math.inf
        self._heartbeat: Any = None
        self._target = (1, 1)
        self._t0 = time.monotonic()
        self._last_send = -math.inf
        self._last_sp: tuple[NDArray, NDArray, NDArray] | None = None
        self.sent = 0
        self.acks: list[tuple[int, int]] = []

    # ------------------------------------------------------------------ link
    def _connect(self) -> None:
        mavutil = import_mavutil()
        self._conn = mavutil.mavlink_connection(
            self.url, source_system=self._src[0], source_component=self._src[1]
        )
        self._thread = threading.Thread(target=self._read, name="pmol-mavlink", daemon=True)
        self._thread.start()
        self._wait(lambda: self._heartbeat is not None, "a heartbeat from the autopilot")

    def _wait(self, cond, what: str, timeout: float | None = None) -> None:
        t_end = time.monotonic() + (self.timeout if timeout is None else timeout)
        while not cond():
            if time.monotonic() > t_end:
                raise MavlinkError(f"{self.url}: no {what} within {self.timeout:g} s")
            self.idle()
            time.sleep(0.01)

    def _read(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                next_hb = now + 0.5
                with self._lock:
                    self._conn.mav.heartbeat_send(18, 8, 0, 0, 4)  # onboard controller, active
            try:
                msg = self._conn.recv_match(blocking=True, timeout=0.05)
            except (OSError, ValueError):  # pragma: no cover - a closing socket
                continue
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "HEARTBEAT" and msg.autopilot in (
                MAV_AUTOPILOT_PX4,
                MAV_AUTOPILOT_ARDUPILOTMEGA,
            ):
                with self._state_lock:
                    self._heartbeat = msg
                    self._target = (msg.get_srcSystem(), msg.get_srcComponent())
            elif kind == "LOCAL_POSITION_NED":
                with self._state_lock:
                    self._pos = enu_to_ned([msg.x, msg.y, msg.z])
                    self._pos_time = time.monotonic()
            elif kind == "COMMAND_ACK":
                self.acks.append((msg.command, msg.result))

    @property
    def autopilot(self) -> str:
        """``"px4"`` or ``"ardupilot"`` (from its heartbeat)."""
        hb = self._heartbeat
        return "px4" if hb is not None and hb.autopilot == MAV_AUTOPILOT_PX4 else "ardupilot"

    def in_control(self) -> bool:
        """Whether the autopilot flies our setpoints (OFFBOARD on PX4, GUIDED on ArduPilot)."""
        hb = self._heartbeat
        if hb is None:
            return False
        if self.autopilot == "px4":
            return (hb.custom_mode >> 16) & 0xFF == PX4_OFFBOARD
        return hb.custom_mode == ARDUPILOT_GUIDED

    def armed(self) -> bool:
        """Whether the autopilot reports being armed."""
        hb = self._heartbeat
        return hb is not None and bool(hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    def _set_mode(self, main: int, sub: int = 0) -> None:
        with self._lock:
            self._conn.mav.command_long_send(
                self._target[0],
                self._target[1],
                MAV_CMD_DO_SET_MODE,
                0,
                MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                main,
                sub,
                0,
                0,
                0,
                0,
            )

    def _send(self, pos_enu: NDArray, vel_enu: NDArray, acc_enu: NDArray) -> None:
        p, v, a = enu_to_ned(pos_enu), enu_to_ned(vel_enu), enu_to_ned(acc_enu)
        ms = int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF
        with self._lock:
            self._conn.mav.set_position_target_local_ned_send(
                ms,
                self._target[0],
                self._target[1],
                MAV_FRAME_LOCAL_NED,
                self.mask,
                float(p[0]),
                float(p[1]),
                float(p[2]),
                float(v[0]),
                float(v[1]),
                float(v[2]),
                float(a[0]),
                float(a[1]),
                float(a[2]),
                0.0 if self.yaw is None else self.yaw,
                0.0,
            )
        self._last_send = time.monotonic()
        self._last_sp = (pos_enu, vel_enu, acc_enu)
        self.sent += 1

    # ------------------------------------------------------------------ VehicleIO
    def start(self, start: ArrayLike) -> None:
        """Connect, check arming, stream the hold setpoint, engage offboard (or GUIDED)."""
        hold = np.asarray(start, dtype=float).reshape(3)
        self._last_sp = (hold, np.zeros(3), np.zeros(3))
        self._connect()
        self._wait(self.armed, "armed state (arm and take off first: pmol never arms)")
        self._wait(lambda: self._pos is not None, "LOCAL_POSITION_NED")
        t_end = time.monotonic() + PROOF_OF_LIFE
        while time.monotonic() < t_end:
            self._send(*self._last_sp)
            time.sleep(0.05)
        next_try = 0.0

        def engaged() -> bool:
            nonlocal next_try
            if time.monotonic() >= next_try:
                next_try = time.monotonic() + 0.5
                if self.autopilot == "px4":
                    self._set_mode(PX4_OFFBOARD)
                else:
                    self._set_mode(ARDUPILOT_GUIDED)
            return self.in_control()

        self._wait(engaged, "switch to OFFBOARD/GUIDED")

    def idle(self, now: float | None = None) -> None:
        """Between samples: repeat the last setpoint at 20 Hz (the offboard stream)."""
        if self._conn is not None and self._last_sp is not None:
            if time.monotonic() - self._last_send >= 0.05:
                self._send(*self._last_sp)

    def position(self) -> NDArray[np.float64]:
        """The latest position (m, ENU), NaN when older than ``stale``."""
        with self._state_lock:
            if self._pos is None or time.monotonic() - self._pos_time > self.stale:
                return np.full(3, np.nan)
            return self._pos.copy()

    def command(self, setpoint: NDArray[np.float64], i: int) -> None:
        """Send the setpoint of sample ``i`` with the route's feedforward."""
        j = min(max(int(i), 0), self.ref.shape[0] - 1)
        if self.feedforward == "route":
            self._send(np.asarray(setpoint, dtype=float), self.vel[j], self.acc[j])
        else:
            self._send(np.asarray(setpoint, dtype=float), np.zeros(3), np.zeros(3))

    def close(self) -> None:
        """Ask PX4 for AUTO.LOITER (position hold) and close the link."""
        if self._conn is None:
            return
        try:
            if self.autopilot == "px4" and self.in_control():
                self._set_mode(PX4_AUTO, PX4_AUTO_LOITER)
        finally:
            self._stop.set()
            if self._thread is not None:
                self._thread.join(timeout=1.0)
            self._conn.close()
            self._conn = None
