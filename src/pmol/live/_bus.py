"""An in-process link on a virtual clock: nodes, messages and faults as discrete events.

:class:`VirtualBus` carries the same packets between the same node objects as
:class:`pmol.live._transport.ZenohTransport` does between processes, but in one thread
and on a virtual clock: every message takes ``latency`` seconds (plus what a
:class:`~pmol.live._faults.FaultPlan` adds), nodes wake when they ask to
(``next_wakeup``). Runs are deterministic and faster than real time, which is what
fault tests and long benchmarks need; the Zenoh tests check the real link.
"""

from __future__ import annotations

import heapq
import itertools
from collections import defaultdict
from typing import Any

from pmol.live._faults import FaultPlan
from pmol.live._link import Packet

__all__ = ["VirtualBus"]


class VirtualBus:
    """Deliver packets between nodes on a virtual clock.

    Parameters
    ----------
    latency
        Seconds every message takes.
    faults
        Applied to every published packet.
    start
        The clock at the start (s).
    """

    def __init__(
        self, latency: float = 200e-6, faults: FaultPlan | None = None, start: float = 0.0
    ) -> None:
        self.latency = float(latency)
        self.faults = faults if faults is not None else FaultPlan()
        self.now = float(start)
        self._events: list[tuple[float, int, str, Any]] = []
        self._count = itertools.count()
        self._subs: dict[str, list[Any]] = defaultdict(list)
        self._nodes: list[Any] = []
        self._wake_token: dict[int, int] = {}
        self.delivered = 0
        self.published: list[Packet] = []
        self.keep_published = False

    # ---------------------------------------------------------------- nodes
    def add(self, node: Any) -> Any:
        """Attach ``node`` (its subscriptions, its wake-ups); returns it."""
        self._nodes.append(node)
        for key in node.subscriptions():
            self._subs[key].append(node)
        node.matched = self.matched
        self._schedule_wake(node)
        return node

    def remove(self, node: Any) -> None:
        """Detach ``node`` (a crash: nothing more goes in or out)."""
        self._nodes = [n for n in self._nodes if n is not node]
        for subs in self._subs.values():
            while node in subs:
                subs.remove(node)
        self._wake_token[id(node)] = -1

    def matched(self, key: str) -> bool:
        """Whether some node subscribes to ``key``."""
        return bool(self._subs.get(key))

    # ---------------------------------------------------------------- messages
    def publish(self, packet: Packet) -> None:
        """Send ``packet`` now, through the fault plan."""
        if self.keep_published:
            self.published.append(packet)
        for delay, p in self.faults.apply(packet, self.now):
            self._push(self.now + self.latency + delay, "deliver", p)

    def inject(self, packet: Packet, at: float | None = None) -> None:
        """Deliver a packet from outside the fleet (a rogue or replaying sender)."""
        self._push(self.now + self.latency if at is None else at, "deliver", packet)

    def call_at(self, t: float, fn) -> None:
        """Run ``fn(bus)`` at virtual time ``t`` (to kill or start nodes mid-flight)."""
        self._push(t, "call", fn)

    def _push(self, t: float, kind: str, data: Any) -> None:
        heapq.heappush(self._events, (t, next(self._count), kind, data))

    def _schedule_wake(self, node: Any) -> None:
        w = node.next_wakeup(self.now)
        token = self._wake_token.get(id(node), 0) + 1
        self._wake_token[id(node)] = token
        if w is not None:
            self._push(max(w, self.now), "wake", (node, token))

    def _after(self, node: Any) -> None:
        node.tick(self.now)
        for p in node.take_outbox():
            self.publish(p)
        self._schedule_wake(node)

    # ---------------------------------------------------------------- running
    def run(self, until: float | None = None, *, max_events: int = 50_000_000) -> None:
        """Process events until every node is done (or the clock passes ``until``)."""
        for _ in range(max_events):
            if not self._events:
                return
            if all(getattr(n, "done", False) for n in self._nodes) and not any(
                k == "call" for _, _, k, _ in self._events
            ):
                return
            t, _, kind, data = heapq.heappop(self._events)
            if until is not None and t > until:
                heapq.heappush(self._events, (t, next(self._count), kind, data))
                self.now = until
                return
            self.now = max(self.now, t)
            if kind == "deliver":
                for node in list(self._subs.get(data.key, ())):
                    self.delivered += 1
                    node.on_message(data.key, data.payload, data.attachment, self.now)
                    self._after(node)
            elif kind == "wake":
                node, token = data
                if self._wake_token.get(id(node)) == token:
                    self._after(node)
            elif kind == "call":
                data(self)
        raise RuntimeError("VirtualBus.run: too many events")  # pragma: no cover
