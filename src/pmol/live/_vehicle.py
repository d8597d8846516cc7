"""The vehicle node: flies its route sample by sample, publishes its samples, applies shifts.

A vehicle is the scenario's target (``target``) or one of its sources (by name). At
each sample ``i`` it

1. measures its position (a stepping simulator or the autopilot: :class:`VehicleIO`);
2. a vehicle that learns (the target, a relay source) takes the learner's shift for
   ``i`` through the governor (:mod:`pmol.live._governor`): within ``[limits]`` at every
   sample, ramping to zero while no shift comes;
3. commands ``setpoint = ref_i + shift_i``;
4. publishes ``(i, t, ref_i, pos_i, shift_i)``, keeps it to send again on request, and
   appends it to its record (:mod:`pmol.live._recorder`).

Timing. *Paced* (real time): source ``k`` with lead ``L_k`` flies sample ``i`` at
``epoch + (i - L_k) dt``; a vehicle that learns flies it as soon as its shift is in,
at ``epoch + i dt`` at the earliest and ``wait`` later at the latest (then without
it). *Lockstep* (``--fast``, a virtual clock): a vehicle that learns flies a sample as
soon as its shift is in; a source stays at most ``L_k + 1 + slack`` samples ahead of
the target's last published shift; ``stall`` seconds without progress fly on without.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.live._auth import KeyRing
from pmol.live._governor import TimedGovernor, governor_kind, make_governor
from pmol.live._guard import ShiftFallback
from pmol.live._link import Drops, Gate, Packet, Sender
from pmol.live._prior import PriorShift
from pmol.live._setup import check_live_scenario, live_names
from pmol.live._stats import Histogram
from pmol.live._wire import TARGET, Request, Shift, check_name, key_expr
from pmol.scenario import Scenario, source_name
from pmol.sim import SteppingSimulator

__all__ = ["VehicleIO", "SimIO", "VehicleNode", "VehicleOptions", "vehicle_route", "PACINGS"]

PACINGS = ("paced", "lockstep")

log = logging.getLogger("pmol.live")


class VehicleIO(Protocol):
    """What a vehicle node flies: a simulator or an autopilot."""

    def start(self, start: ArrayLike) -> None:
        """Before sample 0: the vehicle is at rest at ``start`` (m, ENU)."""
        ...

    def position(self) -> NDArray[np.float64]:
        """The measured position now (m, ENU)."""
        ...

    def command(self, setpoint: NDArray[np.float64], i: int) -> None:
        """Hold ``setpoint`` (m, ENU) over sample ``i``."""
        ...

    def close(self) -> None:
        """Stop."""
        ...


class SimIO:
    """A stepping simulator as a vehicle, measured with white noise (m)."""

    def __init__(
        self,
        sim: SteppingSimulator,
        noise_std: float = 0.0,
        rng: np.random.Generator | None = None,
    ) -> None:
        if noise_std > 0 and rng is None:
            raise InputError("rng", "a numpy.random.Generator when noise_std > 0", None)
        self.sim = sim
        self.noise_std = float(noise_std)
        self.rng = rng
        self._pos: NDArray[np.float64] | None = None

    def start(self, start: ArrayLike) -> None:
        self._pos = self.sim.reset(start)

    def position(self) -> NDArray[np.float64]:
        if self._pos is None:
            raise InputError("position", "start() first", None)
        if self.noise_std == 0:
            return self._pos.copy()
        return self._pos + self.rng.normal(0.0, self.noise_std, 3)

    def command(self, setpoint: NDArray[np.float64], i: int) -> None:
        self._pos = self.sim.step(setpoint)

    def close(self) -> None:
        pass


def vehicle_route(sc: Scenario, name: str) -> tuple[NDArray[np.float64], NDArray, NDArray, int]:
    """``(ref, scale, start, lead)`` of vehicle ``name`` (``target`` or a source's name)."""
    ref = sc.route.sample(sc.dt)
    if name == TARGET:
        return ref.positions, np.ones(3), ref.start, 0
    for k, spec in enumerate(sc.sources):
        if source_name(sc, k) == name:
            return (
                ref.transformed(spec.scale, spec.start).positions,
                np.asarray(spec.scale, dtype=float),
                np.asarray(spec.start, dtype=float),
                int(spec.lead),
            )
    names = [TARGET] + [source_name(sc, k) for k in range(len(sc.sources))]
    raise InputError("--name", f"one of the scenario's vehicles {names}", name)


@dataclass(frozen=True)
class VehicleOptions:
    """How a vehicle node flies (see the module doc for the pacings).

    Attributes
    ----------
    pacing
        ``"paced"`` (needs ``epoch``) or ``"lockstep"``.
    epoch
        Paced: the time (s, the node's clock) of the target's sample 0.
    wait
        Paced: seconds after its time a sample waits for its shift (default ``dt / 2``).
    stall
        Lockstep: seconds without progress before flying on without a shift.
    max_speed, max_accel
        Limits of the commanded setpoint (m/s, m/s^2) of a vehicle that learns
        (default the scenario's ``[limits]``; needed).
    slack
        Lockstep: samples a source may run ahead beyond its lead.
    fallback
        What a vehicle that learns flies while no shift comes
        (:class:`~pmol.live._guard.ShiftFallback`: hold, then decay to zero).
    prior
        A shift learned from its own previous flight of the route, added to the shift
        it flies from the first sample (:class:`~pmol.live._prior.PriorShift`).
    """

    pacing: str = "paced"
    epoch: float | None = None
    wait: float | None = None
    stall: float = 5.0
    max_speed: float | None = None
    max_accel: float | None = None
    slack: int = 2
    fallback: ShiftFallback = field(default_factory=ShiftFallback)
    prior: PriorShift | None = None

    def __post_init__(self) -> None:
        if self.pacing not in PACINGS:
            raise InputError("pacing", f"one of {list(PACINGS)}", self.pacing)
        if self.pacing == "paced" and self.epoch is None:
            raise InputError("epoch", "the start time of a paced flight", None)


class VehicleNode:
    """One vehicle of a scenario's live flight (see the module doc).

    Parameters
    ----------
    sc
        The scenario.
    name
        ``"target"`` or a source's name.
    keys
        Every node's key.
    io
        What flies: :class:`SimIO` or :class:`pmol.live._mavlink.MavlinkIO`.
    fleet
        ``<fleet>`` of the key expressions.
    options
        :class:`VehicleOptions`; keyword arguments of the same names override it.
    recorder
        Where the flight is recorded (:class:`pmol.live._recorder.RecordWriter`), or None.
    """

    def __init__(
        self,
        sc: Scenario,
        name: str,
        keys: KeyRing,
        io: VehicleIO,
        *,
        fleet: str = "pmol",
        options: VehicleOptions | None = None,
        recorder=None,
        **overrides,
    ) -> None:
        check_live_scenario(sc)
        check_name("fleet", fleet)
        if options is None:
            known = set(VehicleOptions.__dataclass_fields__)
            bad = sorted(set(overrides) - known)
            if bad:
                raise InputError("VehicleNode", f"options among {sorted(known)}", bad)
            options = VehicleOptions(**overrides)
        elif overrides:
            options = replace(options, **overrides)
        self.options = opts = options
        self.sc = sc
        self.name = name
        self.fleet = fleet
        self.keys = keys
        self.io = io
        self.pacing = opts.pacing
        self.epoch = opts.epoch
        self.dt = sc.dt
        self.wait = sc.dt / 2 if opts.wait is None else float(opts.wait)
        self.stall = float(opts.stall)
        self.slack = int(opts.slack)
        self.fallback = opts.fallback
        self.ref, self.scale, self.start, self.lead = vehicle_route(sc, name)
        self.length = self.ref.shape[0]
        if name == TARGET:
            self.learns = True
        else:
            spec = next(s for k, s in enumerate(sc.sources) if source_name(sc, k) == name)
            self.learns = bool(spec.learns_from)
        self.max_shift = sc.limits.max_shift
        self.governor: TimedGovernor | None = None
        self.limits = {"max_shift": self.max_shift}
        if self.learns:
            self._make_governor(sc, opts)
        self.prior = opts.prior
        if self.prior is not None and self.prior.shift.shape != self.ref.shape:
            raise InputError(
                "prior", f"a shift for the {self.length} samples of {name}'s route",
                self.prior.shift.shape,
            )  # fmt: skip
        self.drops = Drops(name)
        self.gate = Gate(fleet, keys, live_names(sc), self.drops)
        self.sender = Sender(fleet, name, keys)
        self.recorder = recorder
        self.matched: Callable[[str], bool] = lambda key: True
        self.boot = time.time()  # in the status: a learner sees a restart as a new boot
        self._buffers()
        self._resend: deque[int] = deque()
        self._resend_set: set[int] = set()
        self._outbox: list[Packet] = []
        self.i = 0
        self._waiting_since: float | None = None
        self._last_target_shift = -1
        self.counts = {
            "shifts_received": 0,
            "shifts_applied": 0,
            "flown_without_shift": 0,
            "resent": 0,
            "requests": 0,
            "position_missing": 0,
            "held": 0,
            "decayed": 0,
            "zeroed": 0,
            "recoveries": 0,
            "longest_gap_samples": 0,
        }
        self._missing = 0  # samples flown since the last shift came
        self._held_shift = np.zeros(3)  # the last safe (flown) live shift
        self.fly_time = Histogram()
        self.started = False
        # monotonic time each sample was published (NaN: not yet or never)
        self.flight_wall = np.full(self.length, np.nan)
        self.shift_wall: dict[int, float] = {}
        self.record_shift_times = False
        self._ramping = False
        self.max_abs_shift = 0.0
        self._next_status: float | None = None

    def _make_governor(self, sc: Scenario, opts: VehicleOptions) -> None:
        vmax = sc.limits.max_speed if opts.max_speed is None else opts.max_speed
        amax = sc.limits.max_accel if opts.max_accel is None else opts.max_accel
        if vmax is None or amax is None:
            raise InputError(
                "limits",
                "[limits] max_speed and max_accel (or --max-speed/--max-accel) for a "
                f"vehicle that learns live ({self.name}): the shift ramps under them",
                {"max_speed": vmax, "max_accel": amax},
            )
        self.governor = make_governor(sc.dt, self.max_shift, vmax, amax, self.start, route=self.ref)
        self.limits.update(max_speed=float(vmax), max_accel=float(amax))

    def _buffers(self) -> None:
        # The whole flight's buffers, written through now (np.full, not np.empty or
        # np.zeros, whose pages the OS commits only as the flight fills them): a flight
        # that would not fit in memory fails here, before take-off, not in the air.
        self._history = np.full((self.length, 10), np.nan)
        self._published = np.full(self.length, False)
        self._shifts = np.full((self.length, 3), 0.0)  # received shifts by sample
        self._has = np.full(self.length, False)

    # ------------------------------------------------------------------ contract
    def subscriptions(self) -> list[str]:
        """Own shift (a vehicle that learns) and request keys; the target's shift (lockstep)."""
        keys = [key_expr(self.fleet, self.name, "request")]
        if self.learns:
            keys.append(key_expr(self.fleet, self.name, "shift"))
        if self.pacing == "lockstep" and self.name != TARGET:
            keys.append(key_expr(self.fleet, TARGET, "shift"))
        return keys

    def publishes(self) -> list[str]:
        """The keys this node publishes on (samples, status)."""
        return [key_expr(self.fleet, self.name, k) for k in ("sample", "status")]

    @property
    def done(self) -> bool:
        """The whole route is flown and every requested sample sent."""
        return self.i >= self.length and not self._resend

    def take_outbox(self) -> list[Packet]:
        """The packets to publish, in order."""
        out, self._outbox = self._outbox, []
        return out

    def t_fly(self, i: int) -> float:
        """Paced: when sample ``i`` is flown (s, the node's clock)."""
        return self.epoch + (i - self.lead) * self.dt

    def next_wakeup(self, now: float) -> float | None:
        """When :meth:`tick` must run next."""
        if self._resend or self._next_status is None:
            return now
        if self.i >= self.length:
            return None
        if self.pacing == "paced":
            t = self.t_fly(self.i)
            if now < t or not self.learns or self._has[self.i]:
                return t
            return t + self.wait
        return (self._waiting_since if self._waiting_since is not None else now) + self.stall

    # ------------------------------------------------------------------ inbound
    def on_message(self, key: str, payload: bytes, attachment: bytes | None, now: float) -> None:
        """Handle one received message."""
        msg = self.gate.admit(key, payload, attachment)
        if msg is None:
            return
        if isinstance(msg, Request):
            if msg.vehicle != self.name:  # pragma: no cover - the gate checks the key
                return
            self.counts["requests"] += 1
            stop = min(msg.stop, self.i, msg.first + 4096)
            for j in range(msg.first, stop):
                if j not in self._resend_set:
                    self._resend.append(j)
                    self._resend_set.add(j)
            return
        if not isinstance(msg, Shift):
            self.drops.count("unexpected", msg.vehicle, f"a {msg.kind} on {key}")
            return
        if msg.vehicle != self.name:
            # lockstep: the target's progress paces this source
            if msg.vehicle == TARGET:
                self._last_target_shift = max(self._last_target_shift, msg.i)
            return
        self._take_shift(msg, now)

    def _take_shift(self, msg: Shift, now: float) -> None:
        i = msg.i
        if self.record_shift_times and 0 <= i < self.length and i not in self.shift_wall:
            self.shift_wall[i] = time.monotonic()  # in time or not: for latency figures
        if i >= self.length:
            self.drops.count("beyond_end", "learner", f"shift {i}")
            return
        shift = np.asarray(msg.shift)
        bound = np.inf if self.max_shift is None else self.max_shift * (1 + 1e-9) + 1e-12
        if np.max(np.abs(shift)) > bound:
            self.drops.count("absurd", "learner", f"shift {i} beyond max_shift")
            return
        if np.max(np.abs(np.asarray(msg.setpoint) - (self.ref[i] + shift))) > 1e-6:
            self.drops.count("mismatch", "learner", f"setpoint {i} is not ref + shift")
            return
        if i < self.i:
            self.drops.count("late", "learner", f"shift {i} after sample {i} was flown")
            return
        if self._has[i]:
            self.drops.count("duplicate", "learner", f"shift {i}")
            return
        self._shifts[i] = shift
        self._has[i] = True
        self.counts["shifts_received"] += 1

    # ------------------------------------------------------------------ flying
    def _ready(self, now: float) -> bool:
        i = self.i
        if self.pacing == "paced":
            t = self.t_fly(i)
            if now < t:
                return False
            return not self.learns or self._has[i] or now >= t + self.wait
        if self.name != TARGET and i == 0:
            if not self.matched(key_expr(self.fleet, self.name, "sample")):
                return False  # lockstep: the learner does not listen yet
        if self.learns and self._has[i]:
            return True
        if self.learns and i == 0:
            return False  # lockstep: the flight starts with the first shift
        if not self.learns and i <= self._last_target_shift + self.lead + 1 + self.slack:
            return True
        if self._waiting_since is None:
            self._waiting_since = now
        return now - self._waiting_since >= self.stall

    def tick(self, now: float) -> None:
        """Send the status (at start, then every second), requested samples; fly what is due."""
        if not self.started:
            self.io.start(self.start)  # a real vehicle: engage offboard before the flight
            self.started = True
        idle = getattr(self.io, "idle", None)
        if idle is not None:
            idle(now)
        if self._next_status is None or now >= self._next_status:
            self._next_status = now + 1.0
            self._outbox.append(self.sender.status(now, self.status(now, compact=True)))
        for _ in range(min(len(self._resend), 256)):
            j = self._resend.popleft()
            self._resend_set.discard(j)
            if not self._published[j]:
                continue  # never sent (no position then): nothing to send again
            h = self._history[j]
            self._outbox.append(self.sender.sample(j, h[0], h[1:4], h[4:7], h[7:10], resent=True))
            self.counts["resent"] += 1
        while self.i < self.length and self._ready(now):
            self._fly(now)
            self._waiting_since = None

    def _fly(self, now: float) -> None:
        tic = time.perf_counter()
        i = self.i
        pos = np.asarray(self.io.position(), dtype=float)
        ref = self.ref[i]
        if self.learns:
            desired = self._desired(i)
            shift = self.governor.step(ref, desired)
            live = shift if self.prior is None else shift - self.prior.shift[i]
            if self._has[i]:
                self._held_shift = live  # the last safe shift: what was flown
        else:
            shift = np.zeros(3)
        setpoint = ref + shift
        self.io.command(setpoint, i)
        t = now if self.pacing == "paced" else i * self.dt
        self._history[i, 0] = t
        self._history[i, 1:4] = ref
        self._history[i, 4:7] = pos
        self._history[i, 7:10] = shift
        if np.all(np.isfinite(pos)):
            self._outbox.append(self.sender.sample(i, t, ref, pos, shift))
            self._published[i] = True
            if self.recorder is not None:
                self.recorder.append(i * self.dt, ref, setpoint, pos, shift)
        else:
            # no measurement: nothing to publish; the record ends here (it stays uniform)
            self.counts["position_missing"] += 1
            if self.recorder is not None:
                self.recorder.close()
                self.recorder = None
        self.max_abs_shift = max(self.max_abs_shift, float(np.max(np.abs(shift))))
        self.i += 1
        self.fly_time.add(time.perf_counter() - tic)

    def _desired(self, i: int) -> NDArray[np.float64]:
        """The shift asked of the governor at sample ``i``: the learner's, else the fallback."""
        prior = None if self.prior is None else self.prior.shift[i]
        if self._has[i]:
            self.counts["shifts_applied"] += 1
            if self._missing:
                self.counts["recoveries"] += 1
                log.warning(
                    "%s: shifts again from sample %d after %d without", self.name, i, self._missing
                )
            self._missing = 0
            self._ramping = False
            live = self._shifts[i]
            return live if prior is None else live + prior
        self.counts["flown_without_shift"] += 1
        self._missing += 1
        m = self._missing
        self.counts["longest_gap_samples"] = max(self.counts["longest_gap_samples"], m)
        fb = self.fallback
        phase = fb.phase(m, self.dt)
        self.counts[{"hold": "held", "decay": "decayed", "zero": "zeroed"}[phase]] += 1
        if m == 1:
            log.warning(
                "%s: no shift for sample %d: holding the last safe shift %.2f s, then to zero "
                "by %.2f s", self.name, i, fb.hold, fb.zero_after,
            )  # fmt: skip
        self._ramping = phase != "hold"
        live = self._held_shift * fb.factor(m, self.dt)
        return live if prior is None else live + prior

    def sent(self, packet: Packet, t: float) -> None:
        """The runtime published ``packet`` at monotonic time ``t`` (for latencies)."""
        if packet.kind == "sample" and not packet.resent and packet.i is not None:
            if np.isnan(self.flight_wall[packet.i]):
                self.flight_wall[packet.i] = t

    def history(self) -> dict[str, NDArray[np.float64]]:
        """The flight so far: ``t``, ``ref``, ``pos``, ``shift`` (``(i, 3)``, m)."""
        h = self._history[: self.i]
        return {
            "t": h[:, 0].copy(),
            "ref": h[:, 1:4].copy(),
            "pos": h[:, 4:7].copy(),
            "shift": h[:, 7:10].copy(),
        }

    # ------------------------------------------------------------------ status
    def status(self, now: float | None = None, *, compact: bool = False) -> dict:
        """Counters: samples flown, shifts (received, applied, missing), drops, timing."""
        out = {
            "node": self.name,
            "fleet": self.fleet,
            "authenticated": self.keys.authenticated,
            "pacing": self.pacing,
            "samples": self.length,
            "flown": self.i,
            "learns": self.learns,
            **self.counts,
            "ramping": self._ramping,
            "max_abs_shift_m": self.max_abs_shift,
            "limits": self.limits,
            "drops": {"total": self.drops.total, "by_reason": dict(self.drops.by_reason)}
            if compact
            else self.drops.as_dict(),
            "fly_time_us": self.fly_time.summary(),
            "fallback": {
                "hold_s": self.fallback.hold,
                "decay_s": self.fallback.decay,
                "zero_after_s": self.fallback.zero_after,
                "missing_now": self._missing,
            },
            "prior": None if self.prior is None else self.prior.describe(),
            "boot": self.boot,
            "done": self.done,
        }
        if self.governor is not None:
            out["governor"] = {
                "kind": governor_kind(),
                "step_time_us": self.governor.times.summary(),
            }
        return out
