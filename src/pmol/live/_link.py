"""What a node sends (:class:`Sender`: encoded, numbered, signed) and what it lets in.

Every received message passes these checks (:class:`Gate`), in this order:

1. the key is a pmol key of this fleet and a known vehicle (``unknown_vehicle``);
2. at most :data:`~pmol.live._wire.MAX_MESSAGE_BYTES` (``oversized``);
3. the HMAC tag of the expected signer (``bad_tag``; ``unsigned`` when absent): a
   vehicle signs its samples and status, the learner signs shifts and requests;
4. the payload decodes and matches its key (:func:`pmol.live._wire.decode`:
   ``malformed``, ``version``, ``wrong_fleet``, ``wrong_vehicle``, ``nonfinite``);
5. the sequence number is new (``replay``, ``stale_seq``:
   :class:`pmol.live._auth.ReplayWindow`).

Refused messages are counted by reason and by sender (:class:`Drops`) and logged
(the first few of each kind, then every thousandth); nodes add their own reasons
(``absurd``, ``mismatch``, ``duplicate``, ``late``, ...) to the same counts.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterable
from typing import NamedTuple

from pmol.live._auth import KeyRing, ReplayWindow, SeqCounter
from pmol.live._wire import (
    LEARNER,
    MAX_MESSAGE_BYTES,
    Message,
    Request,
    Sample,
    Shift,
    Status,
    WireError,
    decode,
    encode,
    key_expr,
    parse_key,
)

__all__ = ["Packet", "Sender", "Drops", "Gate", "signer_of"]

log = logging.getLogger("pmol.live")


class Packet(NamedTuple):
    """A message ready to publish: key expression, payload, tag (the attachment)."""

    key: str
    payload: bytes
    attachment: bytes
    kind: str
    i: int | None = None
    resent: bool = False
    born: int = 0  # perf_counter_ns when the message that made it was taken in (0: unknown)


class Sender:
    """Encodes, numbers and signs the messages of one node (signed as ``name``)."""

    def __init__(self, fleet: str, name: str, keys: KeyRing, seq: SeqCounter | None = None):
        self.fleet = fleet
        self.name = name
        self.keys = keys
        self.seq = SeqCounter() if seq is None else seq
        keys.tag(name, b"")  # fails now, naming the node, if it has no key

    def _packet(self, msg: Message, i: int | None = None, resent: bool = False) -> Packet:
        payload = encode(msg, self.fleet)
        return Packet(
            key_expr(self.fleet, msg.vehicle, msg.kind),
            payload,
            self.keys.tag(self.name, payload),
            msg.kind,
            i,
            resent,
        )

    def sample(self, i, t, ref, pos, shift, *, resent: bool = False) -> Packet:
        """This vehicle's sample ``i``."""
        msg = Sample(
            self.name, self.seq(), int(i), float(t), tuple(ref), tuple(pos), tuple(shift), resent
        )
        return self._packet(msg, int(i), resent)

    def shift(self, vehicle: str, i: int, t: float, shift, setpoint) -> Packet:
        """The learner's shift for ``vehicle``'s sample ``i``."""
        msg = Shift(vehicle, self.seq(), int(i), float(t), tuple(shift), tuple(setpoint))
        return self._packet(msg, int(i))

    def request(self, vehicle: str, first: int, stop: int) -> Packet:
        """Ask ``vehicle`` for its samples ``first <= i < stop`` again."""
        return self._packet(Request(vehicle, self.seq(), int(first), int(stop)))

    def status(self, t: float, status: dict) -> Packet:
        """This node's status."""
        return self._packet(Status(self.name, self.seq(), float(t), status))


class Drops:
    """Counts of refused messages by reason (and by sender)."""

    def __init__(self, node: str = "") -> None:
        self.node = node
        self.by_reason: Counter[str] = Counter()
        self.by_sender: Counter[tuple[str, str]] = Counter()

    def count(self, reason: str, sender: str = "?", detail: str = "") -> None:
        """Count one refused message and log it (rate-limited)."""
        self.by_reason[reason] += 1
        self.by_sender[(sender, reason)] += 1
        n = self.by_sender[(sender, reason)]
        if n <= 3 or n % 1000 == 0:
            log.warning(
                "%s: dropped a message from %s (%s%s)%s",
                self.node or "node",
                sender,
                reason,
                f": {detail}" if detail else "",
                f" [{n} so far]" if n > 3 else "",
            )

    @property
    def total(self) -> int:
        """All refused messages."""
        return sum(self.by_reason.values())

    def __getitem__(self, reason: str) -> int:
        return self.by_reason[reason]

    def as_dict(self) -> dict:
        """JSON-able counts: ``{"total", "by_reason", "by_sender"}``."""
        by_sender: dict[str, dict[str, int]] = {}
        for (sender, reason), n in sorted(self.by_sender.items()):
            by_sender.setdefault(sender, {})[reason] = n
        return {
            "total": self.total,
            "by_reason": dict(sorted(self.by_reason.items())),
            "by_sender": by_sender,
        }


def signer_of(kind: str, vehicle: str) -> str:
    """Whose key signs a message of ``kind`` on ``vehicle``'s key."""
    return LEARNER if kind in ("shift", "request") else vehicle


class Gate:
    """The checks of the module doc for one node.

    Parameters
    ----------
    fleet
        The node's fleet.
    keys
        Every sender's key.
    known
        The vehicle (and node) names of the scenario; others are refused.
    drops
        Where refusals are counted.
    window, max_skew
        Of each sender's :class:`~pmol.live._auth.ReplayWindow` (s).
    """

    def __init__(
        self,
        fleet: str,
        keys: KeyRing,
        known: Iterable[str],
        drops: Drops,
        *,
        window: float = 2.0,
        max_skew: float | None = 600.0,
    ) -> None:
        self.fleet = fleet
        self.keys = keys
        self.known = set(known) | {LEARNER}
        self.drops = drops
        self._window = window
        self._max_skew = max_skew
        self._replay: dict[str, ReplayWindow] = {}
        self._keys: dict[str, tuple[str, str, str]] = {}  # key -> (vehicle, kind, signer)
        self.admitted = 0

    def replay_window(self, signer: str) -> ReplayWindow:
        """The replay window of ``signer`` (shared by every path that admits its messages)."""
        rw = self._replay.get(signer)
        if rw is None:
            rw = self._replay[signer] = ReplayWindow(self._window, self._max_skew)
        return rw

    def admit(self, key: str, payload: bytes, attachment: bytes | None) -> Message | None:
        """The decoded message, or None (counted) when any check fails."""
        known = self._keys.get(key)
        if known is None:
            parsed = parse_key(key)
            if parsed is None or parsed[0] != self.fleet:
                self.drops.count("unknown_vehicle", "?", f"key {key!r}")
                return None
            _, vehicle, kind = parsed
            if vehicle not in self.known:
                self.drops.count("unknown_vehicle", vehicle, f"key {key!r}")
                return None
            # only the scenario's keys are remembered (a bounded set)
            known = self._keys[key] = (vehicle, kind, signer_of(kind, vehicle))
        vehicle, kind, signer = known
        if len(payload) > MAX_MESSAGE_BYTES:
            self.drops.count("oversized", signer, f"{len(payload)} bytes")
            return None
        if attachment is None:
            self.drops.count("unsigned", signer, key)
            return None
        if not self.keys.verify(signer, payload, attachment):
            self.drops.count("bad_tag", signer, key)
            return None
        try:
            msg = decode(kind, payload, self.fleet, vehicle)
        except WireError as exc:
            self.drops.count(exc.reason, signer, str(exc))
            return None
        why = self.replay_window(signer).check(msg.seq)
        if why is not None:
            self.drops.count(why, signer, f"seq {msg.seq}")
            return None
        self.admitted += 1
        return msg
