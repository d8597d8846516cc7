"""Fault injection on the link: lost, late, duplicated, reordered and silenced messages.

A :class:`FaultPlan` is applied to every packet a transport publishes
(:class:`pmol.live._bus.VirtualBus`, :class:`pmol.live._transport.ZenohTransport`): it
says how many copies of the packet go out and how late. Rules select packets by
vehicle (the key segment), kind and sample index (or send time)::

    plan = FaultPlan([
        Fault("drop", vehicle="source0", indices=range(100, 103)),
        Fault("delay", vehicle="source0", indices=[200], seconds=0.05),  # reordered
        Fault("duplicate", vehicle="source0", indices=range(300, 310)),
        Fault("silence", vehicle="source0", times=(5.0, 5.5)),
    ])

:attr:`FaultPlan.applied` counts what was done, for the tests to compare with what the
nodes report.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

from pmol.errors import InputError
from pmol.live._link import Packet
from pmol.live._wire import parse_key

__all__ = ["Fault", "FaultPlan", "FAULTS"]

FAULTS = ("drop", "delay", "duplicate", "silence", "transform")


@dataclass(frozen=True)
class Fault:
    """One rule (see the module doc).

    Attributes
    ----------
    kind
        ``"drop"``, ``"delay"`` (by ``seconds``), ``"duplicate"`` (``copies`` extra
        copies), ``"silence"`` (drop everything in ``times``), ``"transform"``
        (``transform(packet) -> packet``: e.g. a sender's bug, re-signed or not).
    vehicle
        Key segment to match (None: any).
    message
        Message kind to match (default ``"sample"``; None: any).
    indices
        Sample indices to match (None: any).
    times
        ``(start, stop)`` send times (s, the transport's clock) to match.
    resent
        Whether the rule also applies to samples sent again on request (default: only
        to the first transmission, as a lost packet is lost once).
    """

    kind: str
    vehicle: str | None = None
    message: str | None = "sample"
    indices: Iterable[int] | None = None
    times: tuple[float, float] | None = None
    seconds: float = 0.0
    copies: int = 1
    transform: Callable[[Packet], Packet] | None = None
    resent: bool = False
    _set: frozenset[int] | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.kind not in FAULTS:
            raise InputError("kind", f"one of {list(FAULTS)}", self.kind)
        if self.kind == "transform" and self.transform is None:
            raise InputError("transform", "a function packet -> packet", None)
        object.__setattr__(
            self, "_set", None if self.indices is None else frozenset(int(i) for i in self.indices)
        )

    def matches(self, packet: Packet, now: float) -> bool:
        parsed = parse_key(packet.key)
        if parsed is None:
            return False
        _, vehicle, kind = parsed
        if self.vehicle is not None and vehicle != self.vehicle:
            return False
        if self.message is not None and kind != self.message:
            return False
        if self._set is not None and (packet.i is None or packet.i not in self._set):
            return False
        if self.times is not None and not self.times[0] <= now < self.times[1]:
            return False
        return self.resent or not packet.resent


class FaultPlan:
    """Rules applied in order to each published packet."""

    def __init__(self, faults: Sequence[Fault] = ()) -> None:
        self.faults = list(faults)
        self.applied: Counter[str] = Counter()

    def apply(self, packet: Packet, now: float) -> list[tuple[float, Packet]]:
        """``[(delay_s, packet), ...]``: what goes out for ``packet`` sent at ``now``."""
        out = [(0.0, packet)]
        for f in self.faults:
            if not f.matches(packet, now):
                continue
            self.applied[f.kind] += 1
            if f.kind in ("drop", "silence"):
                return []
            if f.kind == "delay":
                out = [(d + f.seconds, p) for d, p in out]
            elif f.kind == "duplicate":
                out = out + [(d, p) for d, p in out for _ in range(f.copies)]
            elif f.kind == "transform":
                out = [(d, f.transform(p)) for d, p in out]
        return out
