"""The learner node: the sources' samples in, every learning vehicle's shift out.

It designs the same filters as the batch runner (:mod:`pmol.scenario`) and
runs them sample by sample (:mod:`pmol.transfer`): for each learner (the
target, and every relay source that ``learns_from`` others) the shift for its sample
``i`` is published as soon as the samples of its sources it needs are in (the
preview their leads give). With nothing lost the shifts equal the batch run's.

The path of a source sample (timed per stage, :class:`~pmol.live._stats.StageTimes`)
is short and allocates little: the key selects the source (its HMAC key's pad states,
its replay window and reorder window found in one dictionary look-up), the tag is
verified and the payload decoded into plain numbers once, and the sample is written
into its learners' rounds; the sample that completes a round steps every source of it
in one call (:class:`~pmol.transfer.StreamingLearner`, batched), and the
shift it makes is guarded, encoded and signed once, then published at once.

Faults (each counted in :meth:`LearnerNode.status`)

* refused messages (the checks of :class:`pmol.live._link.Gate`), plus ``absurd`` (a
  position farther than ``max_error`` from its route, a shift beyond it) and
  ``mismatch`` (a route sample that is not the scenario's);
* lost, late, duplicated and reordered samples: each source's samples pass a
  :class:`~pmol.live._reorder.ReorderWindow`; a gap is never filled with invented data:
  after ``gap_wait`` the learner asks the vehicle to send the missing samples again
  (``request`` messages, repeated every ``retry``), and the learner whose term needs
  them waits, publishing nothing (the vehicles then hold and decay their last shift);
* a source that stops (nothing for ``watchdog`` s: ``stops``, asked again) or comes
  back (``resumes``), or restarts (its status carries another ``boot``: ``restarts``);
  one stopped for ``drop_after`` s (2 s) is dropped: its learners go on without it (the
  others' weights renormalized, ``dropped_stopped``) instead of waiting for the rest of
  the flight;
* a restart of the learner: a new one asks every source for its flight from sample 0,
  runs through it and catches up (the vehicles drop the stale shifts).

Load. A node that cannot keep up says so and sheds load by a stated rule
(:class:`ShedPolicy`): when its inbox has not been empty for ``patience`` s, or the
samples of its paced sources (their status says so) have come more than ``max_lag``
later than their earliest for that long, it
measures what it handled in that time against what arrives (``n / dt`` samples a
second from ``n`` sources), keeps as many sources as it can handle with a margin (but
at least half of them and one, then judges again ``patience`` s later) and stops
learning from the others: the lowest-weighted first (the last in the
scenario's order among equals), for every learner that uses them, whose remaining
weights are renormalized (the shift is then the other sources' law, no longer the
batch's). Their messages are then skipped at the key (counted per source), the
backlog drains, and the shed sources, the time and the reason are in the status.
Nothing is queued without bound and no shift is dropped unsaid.

Partitions. ``LearnerOptions.learners`` names the learners (vehicles) one node
serves: a fleet larger than a node splits across several learner nodes, each
subscribed to the samples of its learners' sources only (:func:`split_learners`),
with the same keys and messages: Zenoh routes them wherever the nodes run.

A vehicle's shifts are sent once the learner has heard from it (any message: its
status at start, a sample), so that none is lost before it subscribed; until then the
last ``window`` of them are held.

The node is transport-free: :meth:`on_message` and :meth:`tick` take the time, and
:meth:`take_outbox` returns the packets to publish (:mod:`pmol.live._runtime`,
:mod:`pmol.live._bus`).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError
from pmol.live._auth import KeyRing, ReplayWindow
from pmol.live._flight_guard import guard_status, node_guard
from pmol.live._guard import ShiftGuard
from pmol.live._link import Drops, Gate, Packet, Sender
from pmol.live._prior import PriorShift
from pmol.live._reorder import ReorderWindow
from pmol.live._setup import (
    LearnerOptions,
    check_live_scenario,
    learner_names,
    live_names,
    robust_choices,
)
from pmol.live._stats import StageTimes
from pmol.live._wire import (
    LEARNER,
    MAX_MESSAGE_BYTES,
    Sample,
    SampleDecoder,
    ShiftEncoder,
    Status,
    WireError,
    check_name,
    key_expr,
)
from pmol.scenario import LearnerSpec, Scenario, learners, source_name
from pmol.transfer import LiveSource, StreamingLearner

__all__ = ["LearnerNode"]

log = logging.getLogger("pmol.live")

_RECEIVE, _VERIFY, _DECODE, _LEARN, _GUARD, _ENCODE, _SIGN, _PUBLISH, _ROUND = range(9)
_ns = time.perf_counter_ns


class _Route:
    """A vehicle's route, sample by sample, from the scenario's route stored once.

    ``start + (r - origin) * scale`` per axis, the operations of
    :meth:`~pmol.references.routes.Reference.transformed` on the same doubles (the same
    numbers), or the route itself (the target): a node keeps one route for all its
    sources (48 bytes a sample), not one each.
    """

    __slots__ = ("_dev", "_pos", "start", "scale")

    def __init__(self, dev, pos, scale=None, start=None) -> None:
        self._dev, self._pos = dev, pos
        self.scale = None if scale is None else tuple(float(x) for x in scale)
        self.start = None if start is None else tuple(float(x) for x in start)

    def at(self, i: int) -> tuple[float, float, float]:
        k = 3 * i
        if self.scale is None:
            p = self._pos
            return (p[k], p[k + 1], p[k + 2])
        d, (a, b, c), (x, y, z) = self._dev, self.start, self.scale
        return (a + d[k] * x, b + d[k + 1] * y, c + d[k + 2] * z)

    def array(self) -> NDArray[np.float64]:
        """The whole route ``(N, 3)`` (a copy)."""
        n = len(self._pos) // 3
        return np.array([self.at(i) for i in range(n)]).reshape(n, 3)


class _Source:
    """One source as the node knows it (slots: the per-sample path reads them often)."""

    __slots__ = (
        "name", "index", "key", "route", "window", "consumers", "signer",
        "replay", "received", "resent", "last_heard", "gap_since", "last_request",
        "requested_stop", "requests", "silent", "finished", "heard", "shed",
        "shed_messages", "stops", "resumes", "restarts", "boot", "rewinds", "weight",
        "decode", "dropped", "paced", "base",
    )  # fmt: skip

    def __init__(self, name: str, index: int, key: str, route: _Route, window) -> None:
        self.name, self.index, self.key = name, index, key
        self.route = route
        self.window = window
        self.consumers: list[tuple[_Learner, int]] = []  # (learner, term)
        self.signer = None
        self.decode = None
        self.replay: ReplayWindow | None = None
        self.received = self.resent = self.requests = self.requested_stop = 0
        self.last_heard: float | None = None
        self.gap_since: float | None = None
        self.last_request: float | None = None
        self.silent = self.finished = self.heard = self.shed = self.dropped = False
        self.shed_messages = self.stops = self.resumes = self.restarts = self.rewinds = 0
        self.boot: object = None
        self.paced = False  # its status says it flies in real time: one sample per dt
        self.base = math.inf  # min over its samples of (arrival - i dt): its on-time arrival
        self.weight = 0.0  # its weight in the learners that use it, summed (shedding order)


@dataclass
class _Learner:
    spec: LearnerSpec
    name: str
    vehicle: str  # its name on the wire
    key: str  # its shift key
    route: _Route
    streaming: StreamingLearner
    sources: list[_Source]
    weights: list[float]  # the designed weights, by term
    prior: memoryview | None = None
    encode: ShiftEncoder | None = None
    start: tuple[float, float, float] = (0.0, 0.0, 0.0)  # where it rests before the flight
    held: list[Packet] = field(default_factory=list)
    published: int = 0
    dropped_unheard: int = 0
    withheld: int = 0
    prior_saturated: int = 0
    starved: bool = False
    matched: bool = False

    @property
    def emitted(self) -> int:
        return self.streaming.emitted


class LearnerNode:
    """The learner of a scenario's live flight (see the module doc).

    Parameters
    ----------
    sc
        The scenario (the same file as the vehicles').
    keys
        Every node's key (:func:`pmol.live._auth.load_keys`).
    fleet
        ``<fleet>`` of the key expressions.
    options
        :class:`LearnerOptions`; keyword arguments of the same names override it.
    guard
        The per-sample guard of every shift (:class:`~pmol.live._guard.ShiftGuard`;
        default: the physics guard, :class:`~pmol.live._flight_guard.FlightGuard`, for
        the learners with a model and an envelope, :class:`~pmol.live._guard.BoundGuard`
        at ``max_shift`` for the others: :func:`~pmol.live._flight_guard.node_guard`).
    priors
        ``{learner vehicle: PriorShift}``: added to what the node learns for it
        (:mod:`pmol.live._prior`).
    """

    name = LEARNER

    def __init__(
        self,
        sc: Scenario,
        keys: KeyRing,
        *,
        fleet: str = "pmol",
        options: LearnerOptions | None = None,
        guard: ShiftGuard | None = None,
        priors: Mapping[str, PriorShift] | None = None,
        **overrides,
    ) -> None:
        check_live_scenario(sc)
        check_name("fleet", fleet)
        opts = options or LearnerOptions()
        if overrides:
            known = set(LearnerOptions.__dataclass_fields__)
            bad = sorted(set(overrides) - known)
            if bad:
                raise InputError("LearnerNode", f"options among {sorted(known)}", bad)
            opts = replace(opts, **overrides)
        self.options = opts
        self.sc = sc
        self.fleet = fleet
        self.keys = keys
        self.drops = Drops(LEARNER)
        self.gate = Gate(fleet, keys, live_names(sc), self.drops)
        self.sender = Sender(fleet, LEARNER, keys)
        self._signer = keys.signer(LEARNER)
        self.gap_wait = 2 * sc.dt if opts.gap_wait is None else float(opts.gap_wait)
        self.retry = max(10 * sc.dt, 0.02) if opts.retry is None else float(opts.retry)
        self.watchdog = float(opts.watchdog)
        self.status_period = float(opts.status_period)
        self.max_error = float(opts.max_error)
        self.shed_policy = opts.shed
        self.matched: Callable[[str], bool] = lambda key: True
        self.times = StageTimes()
        self._raw = [self.times.raw(k) for k in range(len(self.times.stages))]
        route = sc.route.sample(sc.dt)
        self.length = route.samples
        self.robust = robust_choices(sc)
        self._build(sc, route, opts, priors or {})
        if guard is None:  # the physics guard where a learner has a model and an envelope
            guard = node_guard(sc, {L.vehicle: (L.spec.vehicle, L.route.at, L.start,
                                                L.spec.source is None)
                                    for L in self._learners}, self.length)  # fmt: skip
        self.guard: ShiftGuard = guard
        self._prepare = getattr(guard, "prepare", None)
        self._outbox: list[Packet] = []
        self._heard: set[str] = set()
        self.target_flown = 0
        self.received_ns = 0  # set by the runtime: when it took the current message in
        self._pub_ns = 0
        self._next_status: float | None = None
        self._first_tick: float | None = None
        self._scan_at = -math.inf
        self.finished_at: float | None = None
        self.admitted = 0
        self.other_partition = 0
        self._handled = 0  # source samples taken in (for the shedding rule)
        self._idle_at: float | None = None
        self._handled_at_idle = 0
        self._shed_wait_until = -math.inf
        self.shed_events: list[dict] = []
        self._lag = 0.0  # the last paced sample's lateness against its source's earliest
        self._behind_since: float | None = None
        self._handled_at_behind = 0
        self.warm_lead = min(0.25 * sc.dt, 1e-3)
        self._round_i = -1  # the newest sample index seen, and when it first came
        self._round_at = 0.0
        self._rehearse_at: float | None = None
        self._last_sample = None
        self.rehearsals = 0
        self.rehearse_ns = 0

    # ------------------------------------------------------------------ design
    def _build(self, sc: Scenario, route, opts: LearnerOptions, priors) -> None:
        specs = learners(sc)
        wire = learner_names(sc)
        serve = set(wire) if opts.learners is None else set(opts.learners)
        unknown = sorted(serve - set(wire))
        if unknown or not serve:
            raise InputError("learners", f"some of the scenario's learners {wire}", unknown or [])
        bad = sorted(set(priors) - serve)
        if bad:
            raise InputError("priors", f"learners this node serves {sorted(serve)}", bad)
        self._learners: list[_Learner] = []
        self._sources: dict[str, _Source] = {}
        by_index: dict[int, _Source] = {}
        # the scenario's route once, flat (memoryviews index as Python floats)
        self._route_arrays = (
            np.ascontiguousarray(route.deviation()),
            np.ascontiguousarray(route.positions),
        )
        dev, pos = (memoryview(a).cast("B").cast("d") for a in self._route_arrays)

        def source(index: int) -> _Source:
            if index not in by_index:
                spec = sc.sources[index]
                name = source_name(sc, index)
                src = _Source(
                    name,
                    index,
                    key_expr(self.fleet, name, "sample"),
                    _Route(dev, pos, spec.scale, spec.start),
                    ReorderWindow(opts.window, self.length),
                )
                src.signer = self.keys.signer(name)
                src.decode = SampleDecoder(self.fleet, name)
                src.replay = self.gate.replay_window(name)
                by_index[index] = self._sources[name] = src
            return by_index[index]

        for spec, vehicle in zip(specs, wire, strict=True):
            if vehicle not in serve:
                continue
            choice = self.robust[spec.name]
            streaming = StreamingLearner.design(
                sc.learning.law,
                sc.vehicles[spec.vehicle],
                [LiveSource(t.model, t.scale, t.weight, t.available, t.name) for t in spec.terms],
                q=choice.q,
                max_shift=sc.limits.max_shift,
                inverse=sc.learning.inverse,
                inverse_weights=sc.learning.inverse_weights,
                learner_name="target" if spec.source is None else f"source{spec.source}",
                post=None if choice.post is None else choice.post.system,
            )
            if spec.source is None:
                lroute = _Route(dev, pos)
                lstart = tuple(float(x) for x in route.start)
            else:
                s = sc.sources[spec.source]
                lroute = _Route(dev, pos, s.scale, s.start)
                lstart = tuple(float(x) for x in s.start)
            prior = priors.get(vehicle)
            L = _Learner(
                spec,
                spec.name,
                vehicle,
                key_expr(self.fleet, vehicle, "shift"),
                lroute,
                streaming,
                [],
                [t.weight for t in spec.terms],
                prior=None if prior is None else memoryview(prior.flat()).cast("B").cast("d"),
                encode=ShiftEncoder(self.fleet, vehicle),
                start=lstart,
            )
            for k, t in enumerate(spec.terms):
                if t.weight == 0:
                    continue
                src = source(t.source)
                src.consumers.append((L, k))
                src.weight += abs(t.weight)
                L.sources.append(src)
            self._learners.append(L)
        self._by_key = {s.key: s for s in self._sources.values()}
        # samples of the scenario's other sources (another node's partition): skipped
        mine = set(self._sources)
        self._foreign = {
            key_expr(self.fleet, source_name(sc, k), "sample")
            for k in range(len(sc.sources))
            if source_name(sc, k) not in mine
        }
        self._priors = {k: v.describe() for k, v in priors.items()}

    # ------------------------------------------------------------------ contract
    def subscriptions(self) -> list[str]:
        """Its sources' samples; its learners' samples and every vehicle's status."""
        keys = [s.key for s in self._sources.values()]
        own = [L.vehicle for L in self._learners if L.vehicle not in self._sources]
        keys += [key_expr(self.fleet, v, "sample") for v in own]
        vehicles = dict.fromkeys([L.vehicle for L in self._learners] + list(self._sources))
        return keys + [key_expr(self.fleet, n, "status") for n in vehicles]

    def publishes(self) -> list[str]:
        """The keys this node publishes on (shifts, requests, status)."""
        keys = [L.key for L in self._learners]
        keys += [key_expr(self.fleet, name, "request") for name in self._sources]
        return keys + [key_expr(self.fleet, LEARNER, "status")]

    @property
    def sample_rate(self) -> float:
        """Samples a second that arrive from every sample key of the fleet (its sources and
        the others', as a wildcard subscription gets them)."""
        return (len(self.sc.sources) + 1) / self.sc.dt

    @property
    def done(self) -> bool:
        """Every learner published its whole flight's shift (or has no source left)."""
        return all((L.emitted >= self.length or L.starved) and not L.held for L in self._learners)

    def take_outbox(self) -> list[Packet]:
        """The packets to publish, in order."""
        out, self._outbox = self._outbox, []
        return out

    def next_wakeup(self, now: float) -> float | None:
        """When :meth:`tick` must run next."""
        t = self._scan_at
        if self._next_status is not None:
            t = min(t, self._next_status)
        if any(L.held for L in self._learners):
            t = min(t, now + 0.01)
        if self._idle_at is not None and self.shed_policy.enabled:
            t = min(t, max(self._idle_at + self.shed_policy.patience, self._shed_wait_until))
        return None if t == math.inf else t

    def rehearse_at(self) -> float | None:
        """When to :meth:`rehearse` next: just before the next round is due (None: not now)."""
        return self._rehearse_at

    def rehearse(self) -> None:
        """Run the path of a sample on copies, just before the next round comes.

        A node that sleeps between rounds on a processor shared with other work finds
        its code and data evicted from the caches when the next round wakes it: the
        first microseconds of every stage then cost ten times more. This runs every
        stage of a sample (verify, decode, the streaming products, encode, sign) on the
        last payload and on scratch buffers, changing no state, about ``warm_lead``
        before the next round is due (``warm_lead``: a quarter of a sample, at most
        1 ms, before one sample after the first message of the last round). Its cost
        is counted in ``rehearsals`` and their total time.
        """
        self._rehearse_at = None
        last = self._last_sample
        if last is None:
            return
        t0 = _ns()
        src, payload, tag = last
        src.signer.verify(payload, tag)
        try:
            src.decode(payload)
        except WireError:  # pragma: no cover - it was admitted
            pass
        for L in self._learners:
            L.streaming.rehearse()
        L = self._learners[0]
        self._signer.tag(L.encode(0, 0, 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
        self.rehearsals += 1
        self.rehearse_ns += _ns() - t0

    def after_publish(self) -> None:
        """The shifts just made have left: the guard gets its next check ready (the physics
        guard's model step and box, :meth:`~pmol.live._flight_guard.FlightGuard.prepare`),
        off the path of the next shift."""
        prepare = self._prepare
        if prepare is not None:
            prepare()

    def note_idle(self, now: float) -> None:
        """The runtime found the inbox empty at ``now`` (the node is keeping up)."""
        self._idle_at = now
        self._handled_at_idle = self._handled
        self.times.check()  # bin the stage times now, between rounds

    def _request_due(self, src: _Source, now: float) -> float | None:
        """When the next request to ``src`` is due (one expression for tick and wake-up)."""
        if src.window.ended or src.shed:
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
        src = self._by_key.get(key)
        if src is not None:
            self._on_sample(src, payload, attachment, now)
            return
        if key in self._foreign:
            self.other_partition += 1
            return
        msg = self.gate.admit(key, payload, attachment)
        if msg is None:
            return
        self.admitted += 1
        self._heard.add(msg.vehicle)
        if isinstance(msg, Status):
            self._on_status(msg, now)
        elif isinstance(msg, Sample):
            self.target_flown = max(self.target_flown, msg.i + 1)

    def _on_status(self, msg: Status, now: float) -> None:
        src = self._sources.get(msg.vehicle)
        if src is None:
            return
        boot = msg.status.get("boot")
        if boot is not None and src.boot is not None and boot != src.boot:
            src.restarts += 1
            log.warning("learner: %s restarted (its boot changed)", src.name)
        if boot is not None:
            src.boot = boot
        src.paced = msg.status.get("pacing") == "paced"

    def _on_sample(self, src: _Source, payload: bytes, attachment, now: float) -> None:
        t0 = _ns()
        if src.shed:
            src.shed_messages += 1
            return
        self._handled += 1
        name = src.name
        if len(payload) > MAX_MESSAGE_BYTES:
            self.drops.count("oversized", name, f"{len(payload)} bytes")
            return
        if attachment is None:
            self.drops.count("unsigned", name, src.key)
            return
        if not src.signer.verify(payload, attachment):
            self.drops.count("bad_tag", name, src.key)
            return
        t1 = _ns()
        try:
            seq, i, _t, ref, pos, shift, resent = src.decode(payload)
        except WireError as exc:
            self.drops.count(exc.reason, name, str(exc))
            return
        why = src.replay.check(seq)
        if why is not None:
            self.drops.count(why, name, f"seq {seq}")
            return
        t2 = _ns()
        raw = self._raw
        raw[_VERIFY].append(t1 - t0)
        raw[_DECODE].append(t2 - t1)
        self.admitted += 1
        if not src.heard:
            src.heard = True
            self._heard.add(name)
        self._pub_ns = 0
        self._last_sample = (src, payload, attachment)
        if i > self._round_i:
            self._round_i, self._round_at = i, now
        self._take(src, i, ref, pos, shift, resent, now)
        raw[_LEARN].append(_ns() - t2 - self._pub_ns)

    def _take(self, src: _Source, i: int, ref, pos, shift, resent: bool, now: float) -> None:
        """The learner's checks, the reorder window and the rounds of one admitted sample."""
        src.last_heard = now
        if src.paced and not resent:
            # how late it comes against its earliest: the backlog upstream of this loop
            d = now - i * self.sc.dt
            if d < src.base:
                src.base = d
            self._lag = d - src.base
        if src.silent:
            src.silent = False
            src.resumes += 1
            log.warning("learner: %s is back (sample %d)", src.name, i)
        # plain float arithmetic on the 3-tuples (numpy costs more than it saves here)
        if i < self.length and ref != src.route.at(i):  # the route's own doubles, usually
            e0, e1, e2 = src.route.at(i)
            r0, r1, r2 = ref
            tol = 1e-9 * max(1.0, abs(e0), abs(e1), abs(e2))
            if abs(r0 - e0) > tol or abs(r1 - e1) > tol or abs(r2 - e2) > tol:
                self.drops.count("mismatch", src.name, f"ref of sample {i} is not the route's")
                return
        s0, s1, s2 = shift
        h0, h1, h2 = ref[0] - pos[0], ref[1] - pos[1], ref[2] - pos[2]  # numpy's doubles too
        lim = self.max_error
        if not (
            -lim <= h0 <= lim and -lim <= h1 <= lim and -lim <= h2 <= lim
            and -lim <= s0 <= lim and -lim <= s1 <= lim and -lim <= s2 <= lim
        ):  # fmt: skip
            self.drops.count("absurd", src.name, f"sample {i} off its route by > {lim} m")
            return
        h = (h0, h1, h2)
        w = src.window
        if w.in_order(i):  # the usual case: straight through, nothing held
            w.take(i)
            src.received += 1
            src.resent += resent
            self._learn(src, i, h, shift, now)
        else:
            why = w.offer(i, (h, shift))
            if why is not None:
                if why == "duplicate" and not resent and i + 2 * w.size < w.next:
                    src.rewinds += 1  # far behind, not asked for: a vehicle flying again?
                if why != "duplicate" or not resent:
                    self.drops.count(why, src.name, f"sample {i}")
                self._note_gap(src, now)
                return
            src.received += 1
            src.resent += resent
            for j, (hj, sj) in w.release():
                self._learn(src, j, hj, sj, now)
        self._note_gap(src, now)
        if w.ended and not src.finished:
            self._finish_source(src, now)
        # a request answered: ask for the rest at once
        if src.requested_stop and w.next >= src.requested_stop:
            src.requested_stop = 0
            src.last_request = None
            self._scan_at = now

    def _learn(self, src: _Source, i: int, h, shift, now: float) -> None:
        for L, k in src.consumers:
            first = L.streaming.emitted
            out = L.streaming.push_values(k, h, shift)
            if out:
                self._emit(L, first, out, now)

    def _finish_source(self, src: _Source, now: float) -> None:
        # its record ended: its terms emit what is left at once (the last sample held)
        src.finished = True
        for L, k in src.consumers:
            first = L.emitted
            out = L.streaming.finish_values(k)
            if all(s.window.ended or s.shed for s in L.sources):
                out += L.streaming.finish_values()
            if out:
                self._emit(L, first, out, now)

    def _note_gap(self, src: _Source, now: float) -> None:
        if src.window.has_gap:
            if src.gap_since is None:
                src.gap_since = now
                self._scan_at = min(self._scan_at, now + self.gap_wait)
        else:
            src.gap_since = None

    # ------------------------------------------------------------------ outbound
    def _emit(self, L: _Learner, first: int, shifts: list, now: float) -> None:
        """Guard, encode and sign the shifts ``first, first + 1, ...`` of ``L``; hold them."""
        t_in = _ns()
        raw = self._raw
        at = L.route.at
        bound = self.sc.limits.max_shift
        guard = self.guard
        for n, s in enumerate(shifts):
            i = first + n
            if i >= self.length:
                break
            t0 = _ns()
            v = s
            ref = at(i)
            if L.prior is not None:
                pr, k = L.prior, 3 * i
                v = [v[0] + pr[k], v[1] + pr[k + 1], v[2] + pr[k + 2]]
                if bound is not None and max(map(abs, v)) > bound:
                    L.prior_saturated += 1
                    v = [min(max(a, -bound), bound) for a in v]
            g = guard.check(L.vehicle, i, ref, (v[0], v[1], v[2]))
            t1 = _ns()
            raw[_GUARD].append(t1 - t0)
            if g is None:
                L.withheld += 1
                continue
            s0, s1, s2 = g
            r0, r1, r2 = ref
            payload = L.encode(self.sender.seq(), i, now, g, (r0 + s0, r1 + s1, r2 + s2))
            t2 = _ns()
            tag = self._signer.tag(payload)
            t3 = _ns()
            raw[_ENCODE].append(t2 - t1)
            raw[_SIGN].append(t3 - t2)
            L.held.append(Packet(L.key, payload, tag, "shift", i, False, self.received_ns))
        self._flush_held(L)
        # the next round comes one sample after this one's first message
        self._rehearse_at = self._round_at + self.sc.dt - self.warm_lead
        self._pub_ns += _ns() - t_in

    def _flush_held(self, L: _Learner) -> None:
        if not L.held:
            return
        if not L.matched:
            L.matched = L.vehicle in self._heard and self.matched(L.key)
        if not L.matched:
            # not heard from the vehicle yet (so maybe not subscribed): keep the last
            # window's worth, drop older ones
            keep = self.options.window
            if len(L.held) > keep:
                L.dropped_unheard += len(L.held) - keep
                del L.held[: len(L.held) - keep]
            return
        self._outbox.extend(L.held)
        L.published += len(L.held)
        L.held = []

    # ------------------------------------------------------------------ time
    def tick(self, now: float) -> None:
        """Ask for missing samples, watch silent sources, shed load, publish the status."""
        # bin the stage times: their staging lists stay short even when the inbox is never
        # empty (a backlog, shedding), where the runtime's idle call would not come
        self.times.check()
        for L in self._learners:
            self._flush_held(L)
        if now >= self._scan_at:
            self._scan(now)
        if self._next_status is None:
            self._next_status = now + self.status_period
        elif now >= self._next_status:
            self._next_status = now + self.status_period
            self._outbox.append(self.sender.status(now, self.status(now, compact=True)))
        if self.shed_policy.enabled:
            self._maybe_shed(now)
        if self.done and self.finished_at is None:
            self.finished_at = now

    def _scan(self, now: float) -> None:
        """Every source: stopped?, requests due; when the next scan is due."""
        nxt = math.inf
        for src in self._sources.values():
            if src.shed:
                continue
            if (
                not src.silent
                and src.last_heard is not None
                and now - src.last_heard >= self.watchdog
                and not src.window.ended
            ):
                src.silent = True
                src.stops += 1
                log.warning("learner: %s stopped (nothing for %.2f s)", src.name, self.watchdog)
            drop_after = self.options.drop_after
            if (
                src.silent
                and drop_after is not None
                and now - src.last_heard >= drop_after
                and not src.window.ended
            ):
                log.warning(
                    "learner: %s stopped %.1f s ago: its learners go on without it (the "
                    "others' weights renormalized)", src.name, drop_after,
                )  # fmt: skip
                src.dropped = True
                self._shed_source(src, now)
                continue
            due = self._request_due(src, now)
            if due is None:
                continue
            if now >= due:
                gap = src.window.missing()
                if gap is None:  # pragma: no cover - a window that has not ended has a gap
                    continue
                first, stop = gap
                self._outbox.append(self.sender.request(src.name, first, stop))
                src.requests += 1
                src.last_request = now
                src.requested_stop = stop
                due = self._request_due(src, now)
            if due is not None:
                nxt = min(nxt, due)
        self._scan_at = nxt

    # ------------------------------------------------------------------ load
    def _maybe_shed(self, now: float) -> None:
        """The shedding rule of the module doc (:class:`ShedPolicy`)."""
        pol = self.shed_policy
        if now < self._shed_wait_until:
            return
        # behind: the inbox has not been empty, or paced samples come later and later
        lagging = self._lag > max(pol.max_lag, 10 * self.sc.dt)
        if lagging and self._behind_since is None:
            self._behind_since, self._handled_at_behind = now, self._handled
        elif not lagging:
            self._behind_since = None
        since = [t for t in (self._idle_at, self._behind_since) if t is not None]
        if not since:
            return
        start = min(since)
        busy = now - start
        if busy < pol.patience:
            return
        handled = self._handled - (
            self._handled_at_idle if start == self._idle_at else self._handled_at_behind
        )
        active = [s for s in self._sources.values() if not s.shed and not s.window.ended]
        if not active or handled <= 0:
            return
        arriving = len(active) / self.sc.dt  # every source sends a sample per dt
        capacity = handled / busy
        keep = int(math.floor(len(active) * pol.margin * min(1.0, capacity / arriving)))
        # one step at a time: at most half of them, never the last one
        keep = max(keep, len(active) // 2, 1)
        keep = min(keep, len(active) - 1)
        if keep < 1:
            return
        self._shed(active, keep, now, busy, capacity, arriving)

    def _shed(self, active, keep: int, now: float, busy: float, capacity, arriving) -> None:
        order = sorted(active, key=lambda s: (s.weight, -s.index))  # shed first
        shed = order[: len(active) - keep]
        for src in shed:
            self._shed_source(src, now)
        event = {
            "t": now,
            "sources": [s.name for s in shed],
            "busy_s": round(busy, 3),
            "lag_s": round(self._lag, 4),
            "handled_per_s": round(capacity, 1),
            "arriving_per_s": round(arriving, 1),
            "kept": keep,
        }
        self.shed_events.append(event)
        log.warning(
            "learner: behind for %.2f s (samples %.3f s late; handled %.0f samples/s of %.0f "
            "arriving): shed %d source(s) %s; the shift is now the remaining %d sources' law",
            busy, self._lag, capacity, arriving, len(shed), [s.name for s in shed], keep,
        )  # fmt: skip
        # give the backlog time to drain before judging again
        pol = self.shed_policy
        self._shed_wait_until = now + pol.patience
        self._idle_at = now
        self._handled_at_idle = self._handled
        self._behind_since = None
        for s in self._sources.values():
            s.base = math.inf  # the queues drain: measure lateness afresh
        self._lag = 0.0

    def _shed_source(self, src: _Source, now: float) -> None:
        """Stop learning from ``src``: its terms leave, the others' weights are renormalized."""
        src.shed = True
        for L, k in src.consumers:
            total = sum(L.spec.terms[j].weight for j in range(len(L.weights)))
            L.weights[k] = 0.0
            rest = sum(L.weights)
            if rest != 0:
                L.weights = [w * total / rest for w in L.weights]
            first = L.emitted
            out = L.streaming.drop(k, L.weights)
            if rest == 0:
                L.starved = True
                log.warning("learner: %s has no source left: it gets no more shifts", L.vehicle)
            if out:
                self._emit(L, first, out, now)

    # ------------------------------------------------------------------ status
    def status(self, now: float | None = None, *, compact: bool = False) -> dict:
        """Counters: drops by reason, per source and per learner, stage times (us), load."""
        now = time.time() if now is None else now
        if compact:
            return self._compact_status()
        sources = {
            s.name: {
                "received": s.received,
                "resent_received": s.resent,
                "next": s.window.next,
                "waiting": s.window.waiting,
                "requests": s.requests,
                "silent": s.silent,
                "stops": s.stops,
                "resumes": s.resumes,
                "restarts": s.restarts,
                "rewinds": s.rewinds,
                "ended": s.window.ended,
                "shed": s.shed and not s.dropped,
                "dropped_stopped": s.dropped,
                "shed_messages": s.shed_messages,
            }
            for s in self._sources.values()
        }
        stages = self.times.summary()
        out = {
            "node": LEARNER,
            "fleet": self.fleet,
            "authenticated": self.keys.authenticated,
            "samples": self.length,
            "serves": [L.vehicle for L in self._learners],
            "drops": self.drops.as_dict()
            if not compact
            else {"total": self.drops.total, "by_reason": dict(self.drops.by_reason)},
            "sources": sources,
            "learners": {
                L.name: {
                    "vehicle": L.vehicle,
                    "emitted": L.emitted,
                    "published": L.published,
                    "held": len(L.held),
                    "dropped_unheard": L.dropped_unheard,
                    "withheld_by_guard": L.withheld,
                    "prior_saturated": L.prior_saturated,
                    "starved": L.starved,
                    "saturated": L.streaming.saturated_samples,
                    "batched_groups": [len(g) for g in L.streaming.groups],
                    "warnings": list(L.streaming.warnings),
                }
                for L in self._learners
            },
            "guard": guard_status(self.guard),
            "stages_us": stages,
            "learn_time_us": stages["learn"],
            "shed": {
                "policy": {
                    "enabled": self.shed_policy.enabled,
                    "patience_s": self.shed_policy.patience,
                    "margin": self.shed_policy.margin,
                },
                "events": list(self.shed_events),
                "sources": [s.name for s in self._sources.values() if s.shed and not s.dropped],
                "dropped_stopped": [s.name for s in self._sources.values() if s.dropped],
                "messages": sum(s.shed_messages for s in self._sources.values()),
            },
            "other_partition_messages": self.other_partition,
            "rehearsals": {
                "count": self.rehearsals,
                "total_ms": round(self.rehearse_ns / 1e6, 3),
                "lead_ms": round(self.warm_lead * 1e3, 3),
            },
            "priors": self._priors,
            "robust_filter": {
                name: {"kind": c.kind, "cutoff_hz": c.cutoff_hz, "half_length": c.q.half}
                for name, c in self.robust.items()
            },
            "target_flown": self.target_flown,
            "done": self.done,
        }
        return out

    def _compact_status(self) -> dict:
        """What the status message carries every second: counters only (cheap to make)."""
        return {
            "node": LEARNER,
            "fleet": self.fleet,
            "serves": [L.vehicle for L in self._learners],
            "drops": {"total": self.drops.total, "by_reason": dict(self.drops.by_reason)},
            "learners": {
                L.name: {
                    "emitted": L.emitted,
                    "published": L.published,
                    "held": len(L.held),
                    "withheld_by_guard": L.withheld,
                    "starved": L.starved,
                }
                for L in self._learners
            },  # fmt: skip
            "guard": guard_status(self.guard, compact=True),
            "shed": [s.name for s in self._sources.values() if s.shed],
            "stopped": [s.name for s in self._sources.values() if s.silent],
            "target_flown": self.target_flown,
            "done": self.done,
        }
