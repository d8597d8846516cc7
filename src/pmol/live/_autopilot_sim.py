"""A MAVLink autopilot that behaves as PX4's offboard interface does, flying a pmol model.

For testing the MAVLink bridge (and trying a fleet without hardware) on 127.0.0.1:

* heartbeat at 1 Hz as PX4 (``MAV_AUTOPILOT_PX4``), armed, in POSCTL holding its
  start position; ``custom_mode`` carries the main mode (bits 16-23) and sub mode;
* ``SET_POSITION_TARGET_LOCAL_NED`` in ``MAV_FRAME_LOCAL_NED`` is the setpoint
  (position only is flown: the model is the closed loop from position setpoint to
  position; velocity, acceleration and ``type_mask`` are recorded);
* ``MAV_CMD_DO_SET_MODE`` to OFFBOARD is accepted only after a setpoint stream of at
  least ``min_rate`` (2 Hz) for more than ``proof`` (1 s), else
  ``MAV_RESULT_TEMPORARILY_REJECTED``, as PX4 does;
* in OFFBOARD, no setpoint for ``loss_timeout`` (``COM_OF_LOSS_T`` = 1 s) is a
  failsafe: AUTO.LOITER, holding the position where it was (``COM_OBL_RC_ACT`` = 0);
* every ``dt`` it steps the model (:mod:`pmol.sim.stepping`) with the held setpoint
  and sends ``LOCAL_POSITION_NED``.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

from numpy.typing import ArrayLike, NDArray

from pmol.live._mavlink import (
    MAV_AUTOPILOT_PX4,
    MAV_CMD_DO_SET_MODE,
    MAV_FRAME_LOCAL_NED,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    PX4_AUTO,
    PX4_AUTO_LOITER,
    PX4_OFFBOARD,
    PX4_POSCTL,
    enu_to_ned,
    import_mavutil,
    px4_custom_mode,
)
from pmol.sim import SteppingSimulator

__all__ = ["OffboardAutopilot", "ReceivedSetpoint"]

MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED = 0, 1


@dataclass(frozen=True)
class ReceivedSetpoint:
    """A setpoint as the autopilot received it (NED)."""

    t: float
    type_mask: int
    frame: int
    pos: tuple[float, float, float]
    vel: tuple[float, float, float]
    acc: tuple[float, float, float]
    yaw: float


@dataclass
class _Log:
    modes: list[tuple[float, str]] = field(default_factory=list)
    setpoints: list[ReceivedSetpoint] = field(default_factory=list)
    positions: list[tuple[float, NDArray]] = field(default_factory=list)
    held: list[NDArray] = field(default_factory=list)  # the setpoint flown at each tick (ENU)
    acks: list[tuple[float, int]] = field(default_factory=list)


class OffboardAutopilot:
    """The autopilot of the module doc, in a thread of its own.

    Parameters
    ----------
    url
        Where it listens, e.g. ``udpin:127.0.0.1:14540``.
    sim
        The vehicle it flies (a stepping simulator of a pmol model).
    start
        Its position at rest (m, ENU): where it hovers in POSCTL.
    dt
        Its control period (s).
    """

    def __init__(
        self,
        url: str,
        sim: SteppingSimulator,
        start: ArrayLike,
        dt: float,
        *,
        loss_timeout: float = 1.0,
        proof: float = 1.0,
        min_rate: float = 2.0,
        system: int = 1,
        component: int = 1,
        armed: bool = True,
    ) -> None:
        self.url = url
        self.sim = sim
        self.dt = float(dt)
        self.loss_timeout = float(loss_timeout)
        self.proof = float(proof)
        self.min_rate = float(min_rate)
        self._ids = (system, component)
        self.armed = bool(armed)
        self._hb_now = False
        self.mode = "POSCTL"
        self.log = _Log()
        self._pos = sim.reset(start)
        self._hold = self._pos.copy()
        self._sp_enu = self._pos.copy()
        self._stream_start: float | None = None
        self._last_sp: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._conn: Any = None
        self._t0 = time.monotonic()

    # ----------------------------------------------------------------- control
    def start(self) -> OffboardAutopilot:
        """Start listening and flying."""
        mavutil = import_mavutil()
        self._conn = mavutil.mavlink_connection(
            self.url, source_system=self._ids[0], source_component=self._ids[1]
        )
        self._set_mode("POSCTL", time.monotonic())
        self._thread = threading.Thread(target=self._run, name="pmol-px4-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop and close."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._conn is not None:
            self._conn.close()

    def __enter__(self) -> OffboardAutopilot:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ----------------------------------------------------------------- modes
    def _set_mode(self, mode: str, now: float) -> None:
        if mode in ("POSCTL", "AUTO_LOITER"):
            self._hold = self._pos.copy()
        self.mode = mode
        self._hb_now = True  # report the new mode at once
        self.log.modes.append((now - self._t0, mode))

    def _custom_mode(self) -> int:
        return {
            "POSCTL": px4_custom_mode(PX4_POSCTL),
            "OFFBOARD": px4_custom_mode(PX4_OFFBOARD),
            "AUTO_LOITER": px4_custom_mode(PX4_AUTO, PX4_AUTO_LOITER),
        }[self.mode]

    def _stream_ok(self, now: float) -> bool:
        return (
            self._stream_start is not None
            and now - self._stream_start > self.proof
            and (self._last_sp is not None and now - self._last_sp <= 1.0 / self.min_rate)
        )

    # ----------------------------------------------------------------- loop
    def _handle(self, msg: Any, now: float) -> None:
        kind = msg.get_type()
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            gap = None if self._last_sp is None else now - self._last_sp
            if gap is None or gap > 1.0 / self.min_rate:
                self._stream_start = now  # a new stream (or the first)
            self._last_sp = now
            sp = ReceivedSetpoint(
                now - self._t0,
                msg.type_mask,
                msg.coordinate_frame,
                (msg.x, msg.y, msg.z),
                (msg.vx, msg.vy, msg.vz),
                (msg.afx, msg.afy, msg.afz),
                msg.yaw,
            )
            self.log.setpoints.append(sp)
            if msg.coordinate_frame == MAV_FRAME_LOCAL_NED and not msg.type_mask & 7:
                self._sp_enu = enu_to_ned([msg.x, msg.y, msg.z])
        elif kind == "COMMAND_LONG" and msg.command == MAV_CMD_DO_SET_MODE:
            want_offboard = (
                int(msg.param1) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                and int(msg.param2) == PX4_OFFBOARD
            )
            want_loiter = int(msg.param2) == PX4_AUTO and int(msg.param3) == PX4_AUTO_LOITER
            result = MAV_RESULT_TEMPORARILY_REJECTED
            if want_offboard and self._stream_ok(now) and self.armed:
                self._set_mode("OFFBOARD", now)
                result = MAV_RESULT_ACCEPTED
            elif want_loiter:
                self._set_mode("AUTO_LOITER", now)
                result = MAV_RESULT_ACCEPTED
            self.log.acks.append((now - self._t0, result))
            self._conn.mav.command_ack_send(MAV_CMD_DO_SET_MODE, result)

    def _run(self) -> None:
        mav = self._conn.mav
        next_tick = time.monotonic()
        next_hb = next_tick
        while not self._stop.is_set():
            now = time.monotonic()
            while True:
                try:
                    msg = self._conn.recv_match(blocking=False)
                except (OSError, ValueError):  # pragma: no cover - a closing socket
                    msg = None
                if msg is None:
                    break
                self._handle(msg, time.monotonic())
            if self.mode == "OFFBOARD" and (
                self._last_sp is None or now - self._last_sp > self.loss_timeout
            ):
                self._set_mode("AUTO_LOITER", now)  # offboard loss: COM_OBL_RC_ACT 0
            if now >= next_tick:
                next_tick += self.dt
                if next_tick < now:  # fell behind: do not burst
                    next_tick = now + self.dt
                sp = self._sp_enu if self.mode == "OFFBOARD" else self._hold
                self._pos = self.sim.step(sp)
                ned = enu_to_ned(self._pos)
                ms = int((now - self._t0) * 1000)
                try:
                    mav.local_position_ned_send(ms, *map(float, ned), 0.0, 0.0, 0.0)
                except OSError:  # pragma: no cover - no peer yet
                    pass
                self.log.positions.append((now - self._t0, self._pos.copy()))
                self.log.held.append(sp.copy())
            if now >= next_hb or self._hb_now:
                next_hb = now + 1.0
                self._hb_now = False
                base = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                base |= MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
                try:
                    mav.heartbeat_send(2, MAV_AUTOPILOT_PX4, base, self._custom_mode(), 4)
                except OSError:  # pragma: no cover - no peer yet
                    pass
            time.sleep(max(min(next_tick, next_hb) - time.monotonic(), 0.0005))
