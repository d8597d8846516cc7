"""The learner node: the sources' samples in, every learning vehicle's shift out.

It designs the same filters as the batch runner (:mod:`pmol.scenario.design`) and
runs them sample by sample (:mod:`pmol.transfer.streaming`): for each learner (the
target, and every relay source that ``learns_from`` others) the shift for its sample
``i`` is published as soon as the samples of its sources it needs are in (the
preview their leads give). With nothing lost the shifts equal the batch run's.

Faults (each counted in :meth:`LearnerNode.status`)

* refused messages (:class:`pmol.live.link.Gate`), plus ``absurd`` (a position
  farther than ``max_error`` from its route, a shift beyond it) and ``mismatch`` (a
  route sample that is not the scenario's: another scenario or start point);
* lost, late, duplicated and reordered samples: each source's samples pass a
  :class:`~pmol.live.reorder.ReorderWindow`; a gap is never filled with invented data:
  after ``gap_wait`` the learner asks the vehicle to send the missing samples again
  (``request`` messages, repeated every ``retry``), and the learner whose term needs
  them waits, publishing nothing (the vehicles then ramp their shift to zero);
* a silent source (nothing for ``watchdog`` seconds): reported, and asked again;
* a restart: a new learner asks every source for its flight from sample 0, runs
  through it and catches up (the vehicles drop the stale shifts).

A vehicle's shifts are sent once the learner has heard from it (any message: its
status at start, a sample), so that none is lost before it subscribed; until then the
last ``window`` of them are held.

The node is transport-free: :meth:`on_message` and :meth:`tick` take the time, and
:meth:`take_outbox` returns the packets to publish (:mod:`pmol.live.runtime`,
:mod:`pmol.live.bus`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError
from pmol.live.auth import KeyRing
from pmol.live.link import Drops, Gate, Packet, Sender
from pmol.live.reorder import ReorderWindow
from pmol.live.stats import Histogram
from pmol.live.wire import LEARNER, TARGET, Sample, check_name, key_expr
from pmol.scenario import LearnerSpec, Scenario, learners, source_name
from pmol.transfer import LiveSource, RobustChoice, StreamingLearner, explicit_filter

__all__ = [
    "LearnerNode",
    "live_names",
    "check_live_scenario",
    "robust_choices",
    "DEFAULT_MAX_ERROR",
]

#: Default largest plausible distance (m) between a sample's position and its route.
DEFAULT_MAX_ERROR = 20.0


def check_live_scenario(sc: Scenario) -> None:
    """Refuse what cannot be flown live: recorded sources and ``"auto"`` weights."""
    for spec in sc.sources:
        if spec.lead is None:
            raise InputError(
                f"sources[{spec.index}].lead",
                'a lead in samples for a live flight (a "all" source is a recorded flight: '
                "use pmol learn)",
                "all",
            )
        if spec.weight is None:
            raise InputError(
                f"sources[{spec.index}].weight",
                'a fixed weight for a live flight ("auto" needs the whole flights)',
                "auto",
            )
    if sc.iterations.trials:
        raise InputError(
            "iterations.trials", "0 for a live flight (trials are batch)", sc.iterations.trials
        )
    for k in range(len(sc.sources)):
        name = source_name(sc, k)
        check_name(f"sources[{k}].name", name)
        if name in (TARGET, LEARNER):
            raise InputError(
                f"sources[{k}].name", f"a name other than {TARGET!r} and {LEARNER!r}", name
            )


def robust_choices(sc: Scenario) -> dict[str, RobustChoice]:
    """Each learner's robust filter: the scenario's, or with ``"auto"`` the batch run's.

    ``"auto"`` chooses the filter from whole flights (:mod:`pmol.transfer.robust`): live,
    the learner takes the choice ``pmol run`` makes on the scenario's own simulation
    (its truth and noise), before the flight.
    """
    if sc.learning.robust_filter != "auto":
        choice = explicit_filter(sc.learning.robust_filter, sc.learning.cutoff_hz, sc.dt)
        return {spec.name: choice for spec in learners(sc)}
    from pmol.scenario import run_scenario

    batch = run_scenario(sc, guard="warn")
    return {
        spec.name: batch.robust["target" if spec.source is None else f"source{spec.source}"]
        for spec in learners(sc)
    }


def live_names(sc: Scenario) -> list[str]:
    """Every node of a live flight: the learner, the target and the sources."""
    return [LEARNER, TARGET] + [source_name(sc, k) for k in range(len(sc.sources))]


@dataclass
class _Source:
    name: str
    index: int
    ref: NDArray[np.float64]
    window: ReorderWindow
    consumers: list[tuple[int, int]] = field(default_factory=list)  # (learner, term)
    ref_list: list = field(default_factory=list)
    received: int = 0
    resent: int = 0
    last_heard: float | None = None
    gap_since: float | None = None
    last_request: float | None = None
    requested_stop: int = 0
    requests: int = 0
    silent: bool = False
    finished: bool = False


@dataclass
class _Learner:
    spec: LearnerSpec
    name: str
    ref: NDArray[np.float64]
    streaming: StreamingLearner
    sources: list[int]
    held: list[Packet] = field(default_factory=list)
    ref_list: list = field(default_factory=list)
    published: int = 0
    dropped_unheard: int = 0

    @property
    def emitted(self) -> int:
        return self.streaming.emitted

    @property
    def vehicle(self) -> str:
        """Its name on the wire."""
        return TARGET if self.spec.source is None else self.name


class LearnerNode:
    """The learner of a scenario's live flight.

    Parameters
    ----------
    sc
        The scenario (the same file as the vehicles').
    keys
        Every node's key (:func:`pmol.live.auth.load_keys`).
    fleet
        ``<fleet>`` of the key expressions.
    window
        Reorder window per source (samples).
    gap_wait
        Seconds a gap may last before the missing samples are asked for (default
        two samples).
    retry
        Seconds between two requests for the same samples (default ten samples, at
        least 20 ms).
    watchdog
        Seconds without a sample after which a source counts as silent.
    status_period
        Seconds between two status messages.
    max_error
        Largest plausible distance (m, per axis) of a position from its route.
    """

    name = LEARNER

    def __init__(
        self,
        sc: Scenario,
        keys: KeyRing,
        *,
        fleet: str = "pmol",
        window: int = 64,
        gap_wait: float | None = None,
        retry: float | None = None,
        watchdog: float = 0.25,
        status_period: float = 1.0,
        max_error: float = DEFAULT_MAX_ERROR,
    ) -> None:
        check_live_scenario(sc)
        check_name("fleet", fleet)
        self.sc = sc
        self.fleet = fleet
        self.keys = keys
        self.drops = Drops(LEARNER)
        self.gate = Gate(fleet, keys, live_names(sc), self.drops)
        self.sender = Sender(fleet, LEARNER, keys)
        self.gap_wait = 2 * sc.dt if gap_wait is None else float(gap_wait)
        self.retry = max(10 * sc.dt, 0.02) if retry is None else float(retry)
        self.watchdog = float(watchdog)
        self.status_period = float(status_period)
        self.max_error = float(max_error)
        self.matched: Callable[[str], bool] = lambda key: True
        ref = sc.route.sample(sc.dt)
        self.length = ref.samples
        self._sources: dict[str, _Source] = {}
        for spec in sc.sources:
            name = source_name(sc, spec.index)
            self._sources[name] = _Source(
                name,
                spec.index,
                ref.transformed(spec.scale, spec.start).positions,
                ReorderWindow(window, self.length),
            )
            self._sources[name].ref_list = self._sources[name].ref.tolist()
        by_index = {s.index: s for s in self._sources.values()}
        self._learners: list[_Learner] = []
        self.robust = robust_choices(sc)
        for spec in learners(sc):
            choice = self.robust[spec.name]
            batch_name = "target" if spec.source is None else f"source{spec.source}"
            streaming = StreamingLearner.design(
                sc.learning.law,
                sc.vehicles[spec.vehicle],
                [LiveSource(t.model, t.scale, t.weight, t.available, t.name) for t in spec.terms],
                q=choice.q,
                max_shift=sc.limits.max_shift,
                inverse=sc.learning.inverse,
                inverse_weights=sc.learning.inverse_weights,
                learner_name=batch_name,
                post=None if choice.post is None else choice.post.system,
            )
            if spec.source is None:
                lref = ref.positions
            else:
                s = sc.sources[spec.source]
                lref = ref.transformed(s.scale, s.start).positions
            li = len(self._learners)
            used = [(k, t) for k, t in enumerate(spec.terms) if t.weight != 0]
            self._learners.append(
                _Learner(
                    spec,
                    spec.name,
                    lref,
                    streaming,
                    [t.source for _, t in used],
                    ref_list=lref.tolist(),
                )
            )
            for k, t in used:
                by_index[t.source].consumers.append((li, k))
        self._outbox: list[Packet] = []
        self._heard: set[str] = set()
        self.target_flown = 0
        self.learn_time = Histogram()
        self._next_status: float | None = None
        self._first_tick: float | None = None
        self.finished_at: float | None = None

    # ------------------------------------------------------------------ contract
    def subscriptions(self) -> list[str]:
        """The sources' samples; the target's samples and every vehicle's status."""
        keys = [key_expr(self.fleet, name, "sample") for name in self._sources]
        keys.append(key_expr(self.fleet, TARGET, "sample"))
        return keys + [key_expr(self.fleet, n, "status") for n in [TARGET, *self._sources]]

    def publishes(self) -> list[str]:
        """The keys this node publishes on (shifts, requests, status)."""
        keys = [key_expr(self.fleet, L.vehicle, "shift") for L in self._learners]
        keys += [key_expr(self.fleet, name, "request") for name in self._sources]
        return keys + [key_expr(self.fleet, LEARNER, "status")]

    @property
    def done(self) -> bool:
        """Every learner published its whole flight's shift."""
        return all(L.emitted >= self.length and not L.held for L in self._learners)

    def take_outbox(self) -> list[Packet]:
        """The packets to publish, in order."""
        out, self._outbox = self._outbox, []
        return out

    def next_wakeup(self, now: float) -> float | None:
        """When :meth:`tick` must run next."""
        times = [] if self._next_status is None else [self._next_status]
        if any(L.held for L in self._learners):
            times.append(now + 0.01)
        for src in self._sources.values():
            due = self._request_due(src, now)
            if due is not None:
                times.append(due)
        return min(times) if times else None

    def _request_due(self, src: _Source, now: float) -> float | None:
        """When the next request to ``src`` is due (one expression for tick and wake-up)."""
        if src.window.ended:
            return None
        if src.gap_since is not None:
            due = src.gap_since + self.gap_wait
            if src.last_request is not None:
                due = max(due, src.last_request + self.retry)
            return due
        # no known gap: ask again when the source has been silent for the watchdog time
        heard = src.last_heard if src.last_heard is not None else self._started_at(now)
        if src.last_request is not None:
            heard = max(heard, src.last_request)
        return heard + self.watchdog

    def _started_at(self, now: float) -> float:
        if self._first_tick is None:
            self._first_tick = now
        return self._first_tick

    # ------------------------------------------------------------------ inbound
    def on_message(self, key: str, payload: bytes, attachment: bytes | None, now: float) -> None:
        """Handle one received message."""
        tic = time.perf_counter()
        msg = self.gate.admit(key, payload, attachment)
        if msg is None:
            return
        self._heard.add(msg.vehicle)
        if not isinstance(msg, Sample):
            return
        if msg.vehicle == TARGET:
            self.target_flown = max(self.target_flown, msg.i + 1)
            return
        src = self._sources.get(msg.vehicle)
        if src is None:  # pragma: no cover - the gate knows only the scenario's names
            return
        src.last_heard = now
        src.silent = False
        # plain float arithmetic on the 3-tuples (numpy costs more than it saves here)
        r0, r1, r2 = msg.ref
        p0, p1, p2 = msg.pos
        if msg.i < self.length:
            e0, e1, e2 = src.ref_list[msg.i]
            tol = 1e-9 * max(1.0, abs(e0), abs(e1), abs(e2))
            if max(abs(r0 - e0), abs(r1 - e1), abs(r2 - e2)) > tol:
                self.drops.count("mismatch", src.name, f"ref of sample {msg.i} is not the route's")
                return
        s0, s1, s2 = shift = msg.shift
        h = (r0 - p0, r1 - p1, r2 - p2)  # route - position: the same doubles as numpy's
        lim = self.max_error
        if max(abs(h[0]), abs(h[1]), abs(h[2])) > lim or max(abs(s0), abs(s1), abs(s2)) > lim:
            self.drops.count("absurd", src.name, f"sample {msg.i} off its route by > {lim} m")
            return
        why = src.window.offer(msg.i, (h, shift))
        if why is not None:
            if why != "duplicate" or not msg.resent:
                self.drops.count(why, src.name, f"sample {msg.i}")
            self._note_gap(src, now)
            return
        src.received += 1
        src.resent += bool(msg.resent)
        self._feed(src, now)
        self.learn_time.add(time.perf_counter() - tic)

    def _feed(self, src: _Source, now: float) -> None:
        for _i, (h, shift) in src.window.release():
            for li, k in src.consumers:
                L = self._learners[li]
                first = L.emitted
                out = L.streaming.push(k, h, shift)
                self._publish(L, first, out, now)
        self._note_gap(src, now)
        if src.window.ended and not src.finished:
            # its record ended: its terms emit what is left at once (the last sample held)
            src.finished = True
            for li, k in src.consumers:
                L = self._learners[li]
                first = L.emitted
                out = L.streaming.finish(k)
                if all(self._by_index(j).window.ended for j in L.sources):
                    out += L.streaming.finish()
                self._publish(L, first, out, now)
        # a request answered: ask for the rest at once
        if src.requested_stop and src.window.next >= src.requested_stop:
            src.requested_stop = 0
            src.last_request = None

    @staticmethod
    def _note_gap(src: _Source, now: float) -> None:
        if src.window.has_gap:
            if src.gap_since is None:
                src.gap_since = now
        else:
            src.gap_since = None

    def _by_index(self, index: int) -> _Source:
        return next(s for s in self._sources.values() if s.index == index)

    def _publish(self, L: _Learner, first: int, shifts: list[NDArray], now: float) -> None:
        ref = L.ref_list
        for n, s in enumerate(shifts):
            i = first + n
            s0, s1, s2 = s.tolist()
            r0, r1, r2 = ref[i]
            pkt = self.sender.shift(L.vehicle, i, now, (s0, s1, s2), (r0 + s0, r1 + s1, r2 + s2))
            L.held.append(pkt)
        self._flush_held(L)

    def _flush_held(self, L: _Learner) -> None:
        if not L.held:
            return
        if L.vehicle not in self._heard or not self.matched(L.held[0].key):
            # not heard from the vehicle yet (so maybe not subscribed): keep the last
            # window's worth, drop older ones
            keep = self._sources_window()
            if len(L.held) > keep:
                L.dropped_unheard += len(L.held) - keep
                del L.held[: len(L.held) - keep]
            return
        self._outbox.extend(L.held)
        L.published += len(L.held)
        L.held = []

    def _sources_window(self) -> int:
        return next(iter(self._sources.values())).window.size

    # ------------------------------------------------------------------ time
    def tick(self, now: float) -> None:
        """Ask for missing samples, report silent sources, publish the status."""
        for L in self._learners:
            self._flush_held(L)
        for src in self._sources.values():
            if src.last_heard is not None and now - src.last_heard >= self.watchdog:
                src.silent = True
            due = self._request_due(src, now)
            if due is None or now < due:
                continue
            gap = src.window.missing()
            if gap is None:  # pragma: no cover - a window that has not ended has a gap
                continue
            first, stop = gap
            self._outbox.append(self.sender.request(src.name, first, stop))
            src.requests += 1
            src.last_request = now
            src.requested_stop = stop
        if self._next_status is None:
            self._next_status = now + self.status_period
        elif now >= self._next_status:
            self._next_status = now + self.status_period
            self._outbox.append(self.sender.status(now, self.status(now, compact=True)))
        if self.done and self.finished_at is None:
            self.finished_at = now

    # ------------------------------------------------------------------ status
    def status(self, now: float | None = None, *, compact: bool = False) -> dict:
        """Counters: drops by reason, per source and per learner, learning time (us)."""
        now = time.time() if now is None else now
        sources = {
            s.name: {
                "received": s.received,
                "resent_received": s.resent,
                "next": s.window.next,
                "waiting": s.window.waiting,
                "requests": s.requests,
                "silent": s.silent,
                "ended": s.window.ended,
            }
            for s in self._sources.values()
        }
        out = {
            "node": LEARNER,
            "fleet": self.fleet,
            "authenticated": self.keys.authenticated,
            "samples": self.length,
            "drops": self.drops.as_dict()
            if not compact
            else {"total": self.drops.total, "by_reason": dict(self.drops.by_reason)},
            "sources": sources,
            "learners": {
                L.name: {
                    "emitted": L.emitted,
                    "published": L.published,
                    "held": len(L.held),
                    "dropped_unheard": L.dropped_unheard,
                    "saturated": L.streaming.saturated_samples,
                    "warnings": list(L.streaming.warnings),
                }
                for L in self._learners
            },
            "learn_time_us": self.learn_time.summary(),
            "robust_filter": {
                name: {"kind": c.kind, "cutoff_hz": c.cutoff_hz, "half_length": c.q.half}
                for name, c in self.robust.items()
            },
            "target_flown": self.target_flown,
            "done": self.done,
        }
        if compact:
            out.pop("sources")
            for v in out["learners"].values():
                v.pop("warnings")
        return out
