"""Running a node on a real link, in real time.

The node's own thread does all the work; Zenoh's callback threads only put the
received messages in a queue (they must not block or call Zenoh). The loop sleeps
until the next message or the node's next wake-up, hands every message to the node
with the time it arrived (publishing at once what a message produced: a shift does not
wait for the rest of the queue), lets it tick and publishes what it produced.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from typing import Any

__all__ = ["run_node"]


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
        A :class:`~pmol.live.learner.LearnerNode` or :class:`~pmol.live.vehicle.VehicleNode`.
    transport
        A :class:`~pmol.live.transport.ZenohTransport`.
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
    declare = getattr(node, "publishes", None)
    if declare is not None:
        transport.declare(declare())
    node.matched = transport.matched
    if ready is not None:
        ready(node)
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


def _publish(node: Any, transport: Any, sent: Callable[[Any, float], None] | None) -> None:
    out = node.take_outbox()
    for p in out:
        transport.publish(p)
        if sent is not None:
            sent(p, time.monotonic())
