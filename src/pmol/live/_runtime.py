"""Running a node on a real link, in real time.

Two loops, one per kind of node; both hand every message to the node with the time
it was taken in, publish at once what it produced (a shift does not wait for the rest
of the inbox), let it tick and publish what that produced.

:func:`run_node` (vehicles, and any node): Zenoh's callbacks put each received message
in a queue (they must not block or call Zenoh); the node's thread sleeps until the next
message or the node's next wake-up.

:func:`run_learner_node` (a learner): the samples wait in a Zenoh FIFO channel
(:meth:`~pmol.live._transport.ZenohTransport.channel`) that the node's thread drains
itself, so that no Zenoh thread runs Python per message (with callbacks each message
takes the interpreter lock from the node's thread, which is what delays a burst of
samples: a round of 16 sources arrived whole in 1.2-2.5 ms against 0.4-0.7 ms drained
from a channel, on the 2-core machine of ``benchmarks/results/live/live.md``). One
wildcard subscription carries every sample of the fleet (``pmol/<fleet>/*/sample``:
what another node's partition needs is skipped at its key) and one every status; the
channel blocks without a timeout, so a doorbell thread rings it (a put that stays in
the process) when the node's next wake-up comes. The loop also tells the node when
its inbox is empty (:meth:`~pmol.live._learner.LearnerNode.note_idle`), which is what
its load shedding watches, and times the ``receive``, ``publish`` and ``round`` stages.
"""

from __future__ import annotations

import gc
import math
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

__all__ = ["run_node", "run_learner_node", "Doorbell"]

_ns = time.perf_counter_ns
_RECEIVE, _PUBLISH, _ROUND = 0, 7, 8


def run_node(
    node: Any,
    transport: Any,
    *,
    clock: Callable[[], float] = time.time,
    stop: threading.Event | None = None,
    linger: float = 0.0,
    timeout: float | None = None,
    on_tick: Callable[[Any], None] | None = None,
    ready: Callable[[Any], None] | None = None,
) -> None:
    """Run ``node`` on ``transport`` until it is done (then ``linger`` s more) or stopped.

    Parameters
    ----------
    node
        A :class:`~pmol.live._learner.LearnerNode` or :class:`~pmol.live._vehicle.VehicleNode`.
    transport
        A :class:`~pmol.live._transport.ZenohTransport`.
    clock
        The node's clock (s).
    stop
        Set it to stop the loop.
    linger
        Seconds to keep serving (requests, late messages) after the node is done.
    timeout
        Give up after this many seconds.
    on_tick
        Called with the node after each round (status files, ...).
    ready
        Called with the node once its subscriptions and publishers are declared, before
        the loop (a start handshake).
    """
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    for key in node.subscriptions():
        transport.subscribe(key, lambda k, p, a: inbox.put((k, p, a, clock())))
    _declare(node, transport, ready)
    _quiet_gc()
    stop = stop or threading.Event()
    sent = getattr(node, "sent", None)
    t0 = clock()
    done_at: float | None = None
    while not stop.is_set():
        now = clock()
        if timeout is not None and now - t0 > timeout:
            break
        if node.done:
            if done_at is None:
                done_at = now
            if now - done_at >= linger:
                break
        wake = node.next_wakeup(now)
        wait = 0.05 if wake is None else min(max(wake - now, 0.0), 0.05)
        if node.done:
            wait = min(wait, max(0.0, linger - (now - done_at)))
        try:
            item = inbox.get(timeout=wait) if wait > 0 else inbox.get_nowait()
        except queue.Empty:
            item = None
        while item is not None:
            node.on_message(*item)
            # what a message made (a shift) leaves at once, not after the queue is drained
            _publish(node, transport, sent)
            try:
                item = inbox.get_nowait()
            except queue.Empty:
                item = None
        node.tick(clock())
        _publish(node, transport, sent)
        if on_tick is not None:
            on_tick(node)


def _trimmer() -> Callable[[], None] | None:
    """glibc's ``malloc_trim(0)``, or None elsewhere.

    What a burst of messages needed (Zenoh's queued samples, its buffers, Python's
    objects) is freed when it is over, but glibc keeps the freed pages in its arenas, one
    per thread: the resident size would only grow, one backlog after the other. Trimmed
    between rounds every :data:`TRIM_EVERY` s, it follows what the node holds.
    """
    import ctypes
    import ctypes.util

    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
        trim = libc.malloc_trim if libc is not None else None
    except (OSError, AttributeError):  # pragma: no cover - not glibc
        return None
    if trim is None:  # pragma: no cover
        return None
    return lambda: trim(0)


#: Seconds between two ``malloc_trim`` of a learner's loop (when its inbox is empty).
TRIM_EVERY = 10.0


def _quiet_gc() -> None:
    """Keep the garbage collector's full passes off the loop.

    A node's long-lived objects (its routes, filters, buffers: tens of thousands of
    containers) are moved out of the collector's sight (``gc.freeze``): the per-sample
    path makes no reference cycles (its garbage goes by reference counting), and a full
    collection walking everything stalled the loop for up to 0.3 s in the benchmark.
    """
    gc.collect()
    gc.freeze()


def _declare(node: Any, transport: Any, ready: Callable[[Any], None] | None) -> None:
    declare = getattr(node, "publishes", None)
    if declare is not None:
        transport.declare(declare())
    node.matched = transport.matched
    if ready is not None:
        ready(node)


def _publish(node: Any, transport: Any, sent: Callable[[Any, float], None] | None) -> None:
    out = node.take_outbox()
    for p in out:
        transport.publish(p)
        if sent is not None:
            sent(p, time.monotonic())


class Doorbell:
    """Wakes a loop blocked on a channel at a given time: a put that stays in the process.

    :meth:`at` sets when (s, ``clock``); a thread sleeps until then and puts an empty
    payload on ``key`` (its publisher reaches this session's subscribers only).
    """

    def __init__(self, publisher: Any, clock: Callable[[], float] = time.time) -> None:
        self._pub = publisher
        self._clock = clock
        self._when = math.inf
        self._cv = threading.Condition()
        self._stop = False
        self._thread = threading.Thread(target=self._run, name="pmol-doorbell", daemon=True)
        self._thread.start()

    def at(self, when: float) -> None:
        """Ring at ``when`` (the earliest of the times asked for since the last ring)."""
        if when < self._when:
            with self._cv:
                self._when = when
                self._cv.notify()

    def ring(self) -> None:
        """Ring now."""
        self.at(-math.inf)

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._stop:
                    wait = self._when - self._clock()
                    if wait <= 0:
                        break
                    self._cv.wait(min(wait, 0.25))
                if self._stop:
                    return
                self._when = math.inf
            try:
                self._pub.put(b"")
            except Exception:  # pragma: no cover - a closing session
                return

    def close(self) -> None:
        with self._cv:
            self._stop = True
            self._cv.notify()
        self._thread.join(timeout=1.0)


def run_learner_node(
    node: Any,
    transport: Any,
    *,
    clock: Callable[[], float] = time.time,
    stop: threading.Event | None = None,
    linger: float = 0.0,
    timeout: float | None = None,
    on_tick: Callable[[Any], None] | None = None,
    ready: Callable[[Any], None] | None = None,
    tick_every: float = 0.005,
    warm: bool = False,
    spin: float = 5e-5,
) -> None:
    """Run a learner on ``transport`` from channels (see the module doc).

    The parameters are :func:`run_node`'s; ``tick_every``: seconds between two ticks while
    messages keep coming (requests, status, the shedding rule do not wait for a pause);
    ``warm``: let the node rehearse its path just before each round is due
    (:meth:`~pmol.live._learner.LearnerNode.rehearse`); ``spin``: seconds to keep looking
    for the next message of a burst before sleeping (0: sleep at once).
    """
    spin_ns = int(spin * 1e9)
    fleet = node.fleet
    bell_key = f"pmol/{fleet}/{node.name}/sample"
    # half a second of every sample of the fleet, at least 4096: a node further behind
    # makes Zenoh wait (the senders' puts then block) rather than queue without bound;
    # it sheds load long before (:class:`~pmol.live._learner.ShedPolicy`)
    rate = getattr(node, "sample_rate", None)
    capacity = 1 << 16 if rate is None else max(4096, int(0.5 * rate))
    samples = transport.channel(f"pmol/{fleet}/*/sample", capacity=capacity)
    trim = _trimmer()
    next_trim = clock() + TRIM_EVERY
    status = transport.channel(f"pmol/{fleet}/*/status", capacity=4096)
    bell = Doorbell(transport.local_publisher(bell_key), clock)
    warm_pub = transport.local_publisher(f"pmol/{fleet}/{node.name}/warm")  # no subscriber
    _declare(node, transport, ready)
    _quiet_gc()
    stop = stop or threading.Event()
    times = node.times
    raw_receive, raw_publish, raw_round = (times.raw(k) for k in (_RECEIVE, _PUBLISH, _ROUND))
    publish = transport.publish
    after = getattr(node, "after_publish", None)
    stopper = threading.Thread(target=_ring_on, args=(stop, bell), daemon=True)
    stopper.start()
    t0 = clock()
    done_at: float | None = None
    try:
        while not stop.is_set():
            now = clock()
            if timeout is not None and now - t0 > timeout:
                break
            if node.done:
                if done_at is None:
                    done_at = now
                if now - done_at >= linger:
                    break
            wake = node.next_wakeup(now)
            wake = now + 0.05 if wake is None else min(wake, now + 0.05)
            if node.done:
                wake = min(wake, done_at + linger)
            if timeout is not None:
                wake = min(wake, t0 + timeout)
            rehearse = getattr(node, "rehearse_at", None) if warm else None
            warm_at = None if rehearse is None else rehearse()
            bell.at(wake if warm_at is None else min(wake, warm_at))
            smp = samples.recv()
            if warm_at is not None and str(smp.key_expr) == bell_key and clock() >= warm_at:
                # the next round is due: warm the caches (the path of a message too), then
                # wait for it
                smp.payload.to_bytes()
                node.rehearse()
                warm_pub.put(b"")
                bell.at(wake)
                smp = samples.recv()
            next_tick = clock() + tick_every
            while smp is not None:
                t_in = _ns()
                key = str(smp.key_expr)
                att = smp.attachment
                item = (key, smp.payload.to_bytes(), None if att is None else att.to_bytes())
                raw_receive.append(_ns() - t_in)
                if key != bell_key:
                    node.received_ns = t_in
                    now = clock()
                    node.on_message(*item, now)
                    out = node.take_outbox()
                    for p in out:
                        t_put = _ns()
                        publish(p)
                        t_done = _ns()
                        raw_publish.append(t_done - t_put)
                        if p.born:
                            raw_round.append(t_done - p.born)
                    if out and after is not None:
                        after()  # the guard's next check got ready, off the shift's path
                    if now >= next_tick:
                        _tick(node, status, publish, clock, on_tick)
                        next_tick = now + tick_every
                smp = samples.try_recv()
                if smp is None and spin > 0:
                    # the rest of a burst is usually microseconds away: look again for a
                    # moment before sleeping (each sleep and wake-up may cost the processor)
                    t_spin = _ns() + spin_ns
                    while smp is None and _ns() < t_spin:
                        smp = samples.try_recv()
            now = clock()
            node.note_idle(now)
            if trim is not None and now >= next_trim:
                trim()
                next_trim = now + TRIM_EVERY
            _tick(node, status, publish, clock, on_tick)
    finally:
        bell.close()
        stop.set()


def _tick(node, status, publish, clock, on_tick) -> None:
    msg = status.try_recv()
    while msg is not None:
        att = msg.attachment
        node.on_message(
            str(msg.key_expr),
            msg.payload.to_bytes(),
            None if att is None else att.to_bytes(),
            clock(),
        )
        msg = status.try_recv()
    node.tick(clock())
    for p in node.take_outbox():
        publish(p)
    if on_tick is not None:
        on_tick(node)


def _ring_on(stop: threading.Event, bell: Doorbell) -> None:
    """Wake the loop when ``stop`` is set from outside."""
    stop.wait()
    bell.ring()
