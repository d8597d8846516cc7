"""A Crazyflie on UDP: a CRTP peer that flies a pmol model, for the Crazyflie bridge's tests.

cflib (0.1.34) no longer ships its debug driver (``init_drivers(enable_debug_driver=True)``
only logs "The debug driver is no longer supported!"); its UDP driver
(``cflib/crtp/udpdriver.py``) carries one CRTP packet per datagram (byte 0 the header
``port << 4 | 3 << 2 | channel``, then up to 30 bytes), the link a Crazyflie simulator
(SITL) speaks. :class:`CrazyflieSim` is such a peer, in one thread, on 127.0.0.1. It
answers what cflib asks for while it connects, and flies what it is sent, as the
firmware (``bitcraze/crazyflie-firmware``) does:

* link control (port 15): echo pings on channel 0, the ``Bitcraze Crazyflie`` magic on
  channel 1 (``platformservice.py`` then asks for the protocol version, port 13);
* log (port 5, ``src/modules/src/log.c``): the TOC (version 2 commands), create, append,
  start (period in units of 10 ms), stop, delete and reset of log blocks; started blocks
  stream ``(id, 24-bit ms timestamp, values)`` on channel 2. The TOC holds
  ``stateEstimate.x/y/z`` (the estimator: what is flown, plus :meth:`diverge`'s drift),
  ``ctrltarget.x/y/z`` (the setpoint the controller holds) and ``pm.vbat``;
* an empty parameter TOC (port 2) and no memories (port 4);
* the generic commander (port 7): ``TYPE_POSITION`` (x, y, z in m, yaw in degrees) and
  ``TYPE_STOP`` (a null setpoint: motors off) at priority ``COMMANDER_PRIORITY_CRTP`` (2),
  the meta command ``notifySetpointsStop`` (``commanderRelaxPriority``); the legacy
  roll-pitch-yaw-thrust setpoint (port 3) is a stop when its thrust is 0, which is what
  cflib's ``close_link`` sends;
* the high-level commander (port 8, ``crtp_commander_high_level.c``): take-off, land,
  go-to (smooth or linear) and stop, at priority ``COMMANDER_PRIORITY_HIGHLEVEL`` (1); a
  low-level setpoint stops its planner, and a stopped planner asks for the motors off;
* the supervisor (port 9): the state bitfield and the emergency stop; the legacy
  emergency stop on the localization port (6) too;
* the commander watchdog (``src/modules/src/supervisor.c``): a low-level setpoint older
  than ``COMMANDER_WDT_TIMEOUT_STABILIZE`` (500 ms) levels out (here: holds where it is),
  older than ``COMMANDER_WDT_TIMEOUT_SHUTDOWN`` (2000 ms) turns the motors off. The
  high-level commander makes its own setpoints: no watchdog while it flies.

With the motors off the vehicle falls (1 m/s here) and lies where it lands. Faults for
tests: :meth:`silence` (the downlink is lost: it still hears, sends nothing),
:meth:`deafen` (the uplink is lost), :meth:`diverge` (the estimate drifts away from
the flown position, as an estimator that diverges) and :meth:`stop` (the peer is gone).
"""

from __future__ import annotations

import math
import socket
import struct
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.sim import SteppingSimulator

__all__ = ["CrazyflieSim", "LOG_TOC", "PROTOCOL_VERSION"]

#: The CRTP protocol version reported (12: the supervisor port exists).
PROTOCOL_VERSION = 12
PORT_PARAM, PORT_COMMANDER, PORT_MEM, PORT_LOG = 2, 3, 4, 5
PORT_LOCALIZATION, PORT_GENERIC, PORT_HL, PORT_SUPERVISOR = 6, 7, 8, 9
PORT_PLATFORM, PORT_LINK = 13, 15
FLOAT = 0x07
#: The log TOC: (group, name), every variable a float.
LOG_TOC = (
    ("stateEstimate", "x"),
    ("stateEstimate", "y"),
    ("stateEstimate", "z"),
    ("ctrltarget", "x"),
    ("ctrltarget", "y"),
    ("ctrltarget", "z"),
    ("pm", "vbat"),
)
WDT_STABILIZE, WDT_SHUTDOWN = 0.5, 2.0
PRIORITY_DISABLE, PRIORITY_HL, PRIORITY_CRTP = 0, 1, 2
FALL_SPEED = 1.0  # m/s with the motors off
_ENOENT, _EEXIST = 2, 17


def _header(port: int, channel: int) -> int:
    return ((port & 0x0F) << 4) | (3 << 2) | (channel & 0x03)


@dataclass
class SimLog:
    """What the peer received and did (times in s since it started)."""

    setpoints: list[tuple[float, str, tuple]] = field(default_factory=list)
    states: list[tuple[float, str, str]] = field(default_factory=list)
    stops: list[tuple[float, str]] = field(default_factory=list)
    positions: list[tuple[float, NDArray]] = field(default_factory=list)
    held: list[tuple[float, NDArray]] = field(default_factory=list)


class _Plan:
    """The high-level planner's current segment (go-to, take-off or land)."""

    def __init__(self, t0: float, p0: NDArray, p1: NDArray, duration: float, linear: bool):
        self.t0, self.p0, self.p1 = t0, p0.copy(), p1.copy()
        self.duration, self.linear = max(float(duration), 1e-3), linear

    def eval(self, t: float) -> NDArray:
        s = min(max((t - self.t0) / self.duration, 0.0), 1.0)
        if not self.linear:  # the zero-jerk septic of plan_go_to
            s = s**4 * (35 - 84 * s + 70 * s**2 - 20 * s**3)
        return self.p0 + s * (self.p1 - self.p0)

    def done(self, t: float) -> bool:
        return t >= self.t0 + self.duration


class CrazyflieSim:
    """The Crazyflie of the module doc, in a thread of its own.

    Parameters
    ----------
    sim
        The closed loop it flies (from position setpoint to position).
    start
        Where it is at the start (m, the Crazyflie's world frame, z up).
    dt
        Its control period (s).
    flying
        True: it hovers at ``start`` under the high-level commander (as after a take-off);
        False: it sits on the ground there with its motors off.
    port
        UDP port on 127.0.0.1 (0: any free one; see :attr:`uri`).
    """

    def __init__(
        self,
        sim: SteppingSimulator,
        start: ArrayLike,
        dt: float,
        *,
        flying: bool = True,
        port: int = 0,
        protocol: int = PROTOCOL_VERSION,
    ) -> None:
        self.sim = sim
        self.dt = float(dt)
        self.protocol = int(protocol)
        self.log = SimLog()
        self._t0 = time.monotonic()
        self._pos = sim.reset(start)
        self._drift = np.zeros(3)
        self._drift_rate = np.zeros(3)
        self.motors = bool(flying)
        self.state = "flying" if flying else "landed"
        self.priority = PRIORITY_HL if flying else PRIORITY_DISABLE
        self._plan: _Plan | None = _Plan(0.0, self._pos, self._pos, 1e-3, True) if flying else None
        self._hl_stopped = not flying
        self._low: tuple[float, NDArray] | None = None  # (time, setpoint) of the low level
        self._target = self._pos.copy()
        self._blocks: dict[int, dict] = {}
        self._peer: tuple[str, int] | None = None
        self._silent = False
        self._deaf = False
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", int(port)))
        self._sock.settimeout(0.002)
        self.port = self._sock.getsockname()[1]
        self._thread: threading.Thread | None = None
        self.received = 0

    @property
    def uri(self) -> str:
        """cflib's URI of this peer (``udp://127.0.0.1:<port>``)."""
        return f"udp://127.0.0.1:{self.port}"

    def now(self) -> float:
        """Seconds since the peer started."""
        return time.monotonic() - self._t0

    def position(self) -> NDArray[np.float64]:
        """The position flown (not the estimate)."""
        with self._lock:
            return self._pos.copy()

    # ----------------------------------------------------------------- control
    def start(self) -> CrazyflieSim:
        """Start listening and flying."""
        self._thread = threading.Thread(target=self._run, name="pmol-crazyflie-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """The peer is gone: stop and close its socket."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._sock.close()

    def __enter__(self) -> CrazyflieSim:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def silence(self) -> None:
        """Lose the downlink: keep hearing and flying, send nothing."""
        self._silent = True

    def deafen(self) -> None:
        """Lose the uplink: keep sending, hear nothing."""
        self._deaf = True

    def diverge(self, rate: ArrayLike) -> None:
        """Let the estimate drift from the flown position at ``rate`` (m/s per axis)."""
        self._drift_rate = np.asarray(rate, dtype=float).reshape(3)

    # ----------------------------------------------------------------- state
    def _set_state(self, state: str, reason: str) -> None:
        if state != self.state:
            self.state = state
            self.log.states.append((self.now(), state, reason))

    def _motors_off(self, state: str, reason: str) -> None:
        self.motors = False
        self._low = None
        self._plan = None
        self.priority = PRIORITY_DISABLE
        self._set_state(state, reason)

    def _bitfield(self) -> int:
        flying = self.motors and self._pos[2] > 0.05
        bits = 1 << 3 if self.state not in ("locked",) else 0  # can fly
        bits |= (1 << 1) | (1 << 0)  # armed (auto-armed platform), can be armed
        bits |= (1 << 4) if flying else 0
        bits |= (1 << 6) if self.state == "locked" else 0
        bits |= (1 << 8) if self.priority == PRIORITY_HL and self._plan is not None else 0
        return bits

    # ----------------------------------------------------------------- packets
    def _send(self, port: int, channel: int, data: bytes) -> None:
        if self._silent or self._peer is None:
            return
        try:
            self._sock.sendto(bytes([_header(port, channel)]) + bytes(data), self._peer)
        except OSError:  # pragma: no cover - a closing socket
            pass

    def _handle(self, raw: bytes, now: float) -> None:
        if not raw:
            return
        if raw == b"\xff":  # cflib's scan probe (a null packet)
            self._send(PORT_LINK, 3, b"")
            return
        h, data = raw[0], raw[1:]
        port, ch = (h >> 4) & 0x0F, h & 0x03
        if port == PORT_LINK:
            if ch == 0:
                self._send(PORT_LINK, 0, data)  # echo (cflib's ping)
            elif ch == 1:
                self._send(PORT_LINK, 1, b"Bitcraze Crazyflie")
        elif port == PORT_PLATFORM and ch == 1 and data[:1] == b"\x00":
            self._send(PORT_PLATFORM, 1, bytes([0, self.protocol]))
        elif port == PORT_LOG:
            self._log_packet(ch, data)
        elif port == PORT_PARAM and ch == 0 and data[:1] == b"\x03":
            self._send(PORT_PARAM, 0, struct.pack("<BHIBB", 3, 0, 0, 0, 0))
        elif port == PORT_MEM and ch == 0 and data[:1] == b"\x01":
            self._send(PORT_MEM, 0, bytes([1, 0]))
        elif port == PORT_GENERIC:
            self._generic(ch, data, now)
        elif port == PORT_COMMANDER and len(data) >= 14:
            roll, pitch, yawrate, thrust = struct.unpack("<fffH", data[:14])
            self.log.setpoints.append((now, "rpyt", (roll, pitch, yawrate, thrust)))
            if thrust == 0:
                self.log.stops.append((now, "zero thrust"))
                if self.motors:
                    self._motors_off("stopped", "zero-thrust setpoint")
        elif port == PORT_HL:
            self._high_level(data, now)
        elif port == PORT_SUPERVISOR:
            if ch == 0 and data[:1] == b"\x0c":
                self._send(PORT_SUPERVISOR, 0, bytes([0x8C]) + struct.pack("<H", self._bitfield()))
            elif ch == 1 and data[:1] == b"\x03":
                self.log.stops.append((now, "emergency stop"))
                self._motors_off("locked", "emergency stop")
        elif port == PORT_LOCALIZATION and ch == 1 and data[:1] == b"\x03":
            self.log.stops.append((now, "emergency stop (localization)"))
            self._motors_off("locked", "emergency stop")

    def _generic(self, ch: int, data: bytes, now: float) -> None:
        if ch == 0 and data[:1] == b"\x07" and len(data) >= 17:
            x, y, z, yaw = struct.unpack("<ffff", data[1:17])
            self.log.setpoints.append((now, "position", (x, y, z, yaw)))
            if self.state == "locked" or not self.motors:
                return  # a locked or landed platform does not start on a setpoint
            self._low = (now, np.array([x, y, z]))
            self.priority = PRIORITY_CRTP
            self._plan = None  # crtpCommanderHighLevelStop(): it forgets its plan
            self._hl_stopped = True
            self._set_state("flying", "low-level setpoint")
        elif ch == 0 and data[:1] == b"\x00":
            self.log.setpoints.append((now, "stop", ()))
            self.log.stops.append((now, "stop setpoint"))
            if self.motors:
                self._motors_off("stopped", "stop setpoint")
        elif ch == 1 and data[:1] == b"\x00":
            self.log.setpoints.append((now, "notify_stop", ()))
            self.priority = PRIORITY_HL  # commanderRelaxPriority()

    def _high_level(self, data: bytes, now: float) -> None:
        cmd = data[0] if data else -1
        hold = self._plan.eval(now) if self._plan is not None else self._pos.copy()
        if cmd == 12 and len(data) >= 24:  # GO_TO_2
            _, _, relative, linear, x, y, z, yaw, duration = struct.unpack("<BBBBfffff", data[:24])
            goal = np.array([x, y, z]) + (self._pos if relative else 0.0)
            self.log.setpoints.append((now, "go_to", (x, y, z, yaw, duration, bool(linear))))
            start = hold if not self._hl_stopped else self._pos.copy()
            if self.motors and self.state != "locked":
                self._plan = _Plan(now, start, goal, duration, bool(linear))
                self._hl_stopped = False
        elif cmd in (7, 8) and len(data) >= 15:  # TAKEOFF_2, LAND_2
            _, _, height, yaw, _, duration = struct.unpack("<BBff?f", data[:15])
            kind = "takeoff" if cmd == 7 else "land"
            self.log.setpoints.append((now, kind, (height, duration)))
            if self.state == "locked":
                return
            if kind == "takeoff":
                self.motors = True
                self.priority = max(self.priority, PRIORITY_HL)
                self._set_state("flying", "take-off")
            goal = np.array([self._pos[0], self._pos[1], height])
            self._plan = _Plan(now, self._pos.copy(), goal, duration, False)
            self._plan.landing = kind == "land"  # type: ignore[attr-defined]
            self._hl_stopped = False
        elif cmd == 3:  # STOP
            self.log.setpoints.append((now, "hl_stop", ()))
            self._plan = None
            self._hl_stopped = True

    def _log_packet(self, ch: int, data: bytes) -> None:
        if not data:
            return
        cmd = data[0]
        if ch == 0 and cmd == 3:  # TOC info, version 2
            self._send(PORT_LOG, 0, struct.pack("<BHIBB", 3, len(LOG_TOC), 0x504D4F4C, 16, 128))
        elif ch == 0 and cmd == 2 and len(data) >= 3:  # TOC item, version 2
            idx = struct.unpack("<H", data[1:3])[0]
            if idx < len(LOG_TOC):
                group, name = LOG_TOC[idx]
                item = struct.pack("<BHB", 2, idx, FLOAT) + group.encode() + b"\0"
                self._send(PORT_LOG, 0, item + name.encode() + b"\0")
        elif ch == 1:
            ident = data[1] if len(data) > 1 else 0
            ret = 0
            if cmd == 5:  # reset
                self._blocks.clear()
            elif cmd in (6, 7):  # create, append (version 2: type, id as uint16)
                ops = [
                    (data[k] & 0x0F, struct.unpack("<H", data[k + 1 : k + 3])[0])
                    for k in range(2, len(data) - 2, 3)
                ]
                if cmd == 6:
                    if ident in self._blocks:
                        ret = _EEXIST
                    else:
                        self._blocks[ident] = {"vars": ops, "period": None, "next": 0.0}
                elif ident in self._blocks:
                    self._blocks[ident]["vars"] += ops
                else:
                    ret = _ENOENT
            elif cmd == 3 and len(data) >= 3:  # start (period in 10 ms)
                if ident in self._blocks:
                    self._blocks[ident]["period"] = max(data[2], 1) * 0.010
                    self._blocks[ident]["next"] = self.now()
                else:
                    ret = _ENOENT
            elif cmd == 4:  # stop
                if ident in self._blocks:
                    self._blocks[ident]["period"] = None
                else:
                    ret = _ENOENT
            elif cmd == 2:  # delete
                ret = 0 if self._blocks.pop(ident, None) is not None else _ENOENT
            self._send(PORT_LOG, 1, bytes([cmd, ident, ret]))

    def _stream_logs(self, now: float) -> None:
        values = {
            0: self._pos[0] + self._drift[0],
            1: self._pos[1] + self._drift[1],
            2: self._pos[2] + self._drift[2],
            3: self._target[0],
            4: self._target[1],
            5: self._target[2],
            6: 3.9,
        }
        ms = int(now * 1000) & 0xFFFFFF
        for ident, block in self._blocks.items():
            if block["period"] is None or now < block["next"]:
                continue
            block["next"] += block["period"]
            if block["next"] < now:
                block["next"] = now + block["period"]
            body = b"".join(struct.pack("<f", values.get(v, math.nan)) for _, v in block["vars"])
            self._send(PORT_LOG, 2, bytes([ident]) + ms.to_bytes(3, "little") + body)

    # ----------------------------------------------------------------- loop
    def _step(self, now: float) -> None:
        """One control period: the commander's setpoint, its watchdog, the flight."""
        if not self.motors:
            self._pos[2] = max(self._pos[2] - FALL_SPEED * self.dt, 0.0)
            self.log.positions.append((now, self._pos.copy()))
            return
        sp = None
        if self.priority == PRIORITY_CRTP and self._low is not None:
            age = now - self._low[0]
            if age > WDT_SHUTDOWN:
                self._motors_off("locked", "commander watchdog: no setpoint for 2 s")
                return
            if age > WDT_STABILIZE:
                if self.state != "level-out":
                    self._low = (self._low[0], self._pos.copy())
                    self._set_state("level-out", "commander watchdog: no setpoint for 0.5 s")
            sp = self._low[1]
        elif self.priority >= PRIORITY_HL and self._plan is not None:
            sp = self._plan.eval(now)
            if getattr(self._plan, "landing", False) and self._plan.done(now):
                if self._pos[2] < 0.05:
                    self._motors_off("landed", "landed")
                    return
        elif self.priority == PRIORITY_HL and self._hl_stopped:
            # a stopped planner's null setpoint: motors off
            self._motors_off("stopped", "high-level commander stopped")
            return
        if sp is None:
            sp = self._target
        self._target = np.asarray(sp, dtype=float).copy()
        self._pos = self.sim.step(self._target)
        self._drift = self._drift + self._drift_rate * self.dt
        self.log.positions.append((now, self._pos.copy()))
        self.log.held.append((now, self._target.copy()))

    def _run(self) -> None:
        next_tick = self.now()
        while not self._stop.is_set():
            try:
                raw, addr = self._sock.recvfrom(64)
            except TimeoutError:
                raw = None
            except OSError:  # pragma: no cover - a closing socket
                break
            now = self.now()
            with self._lock:
                if raw is not None and not self._deaf:
                    self._peer = addr
                    self.received += 1
                    self._handle(raw, now)
                if now >= next_tick:
                    next_tick += self.dt
                    if next_tick < now:  # fell behind: do not burst
                        next_tick = now + self.dt
                    self._step(now)
                self._stream_logs(now)
