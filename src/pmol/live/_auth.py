"""Authentication of live messages: keys, HMAC-SHA256 tags, sequence numbers, replays.

* A key file (TOML) maps every node name to its secret, as hex::

      [keys]
      learner = "9f1c..."     # at least 16 bytes (32 hex digits); 32 bytes advised
      target = "..."
      source0 = "..."

  :func:`write_keys` makes one with fresh random keys.
* Every message carries ``HMAC-SHA256(key_of_sender, payload)`` (32 raw bytes) in the
  Zenoh attachment; :meth:`KeyRing.verify` compares in constant time.
* ``seq`` is strictly increasing per sender, also across restarts: a
  :class:`SeqCounter` follows the Unix time in microseconds.
* :class:`ReplayWindow` accepts each ``seq`` once: newer than any accepted, or within
  the last ``width`` of the newest and not seen yet (the anti-replay window of IPsec,
  RFC 4303 section 3.4.3), so that reordered messages are not mistaken for replays.
  A receiver refuses numbers below its own start time minus ``max_skew`` (600 s), so
  messages recorded earlier are refused after a restart too (the fleet's clocks must
  agree to within ``max_skew``).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import time
from collections import deque
from collections.abc import Iterable, Mapping
from pathlib import Path

from pmol.errors import InputError
from pmol.io import atomic_path
from pmol.validate import read_toml

__all__ = [
    "TAG_BYTES",
    "Signer",
    "MIN_KEY_BYTES",
    "KeyRing",
    "load_keys",
    "write_keys",
    "development_keys",
    "SeqCounter",
    "ReplayWindow",
]

TAG_BYTES = 32
MIN_KEY_BYTES = 16


class Signer:
    """HMAC-SHA256 under one key, from precomputed pad states (RFC 2104).

    ``tag(payload)`` equals ``hmac.digest(key, payload, "sha256")``; the inner and outer
    hash states of the padded key are computed once, so a tag costs two copies, an
    update of the payload and one of the 32-byte inner digest (about a third of
    ``hmac.digest``'s time on a 150-byte payload).
    """

    __slots__ = ("_inner", "_outer")

    def __init__(self, key: bytes) -> None:
        if len(key) > _BLOCK:
            key = hashlib.sha256(key).digest()
        key = key.ljust(_BLOCK, b"\0")
        self._inner = hashlib.sha256(bytes(b ^ 0x36 for b in key))
        self._outer = hashlib.sha256(bytes(b ^ 0x5C for b in key))

    def tag(self, payload: bytes) -> bytes:
        """The 32-byte tag of ``payload``."""
        inner = self._inner.copy()
        inner.update(payload)
        outer = self._outer.copy()
        outer.update(inner.digest())
        return outer.digest()

    def verify(self, payload: bytes, tag: bytes | None) -> bool:
        """Whether ``tag`` is the tag of ``payload`` (compared in constant time)."""
        if tag is None or len(tag) != TAG_BYTES:
            return False
        inner = self._inner.copy()
        inner.update(payload)
        outer = self._outer.copy()
        outer.update(inner.digest())
        return _compare(outer.digest(), tag)


_BLOCK = 64  # SHA-256's block size (bytes)
_compare = hmac.compare_digest


class KeyRing:
    """Secrets by node name; signs and verifies payloads.

    Parameters
    ----------
    keys
        ``{name: secret bytes}``.
    authenticated
        False for :func:`development_keys` (publicly known secrets: no protection).
    """

    def __init__(self, keys: Mapping[str, bytes], *, authenticated: bool = True) -> None:
        self._keys = {str(k): bytes(v) for k, v in keys.items()}
        self._signers = {k: Signer(v) for k, v in self._keys.items()}
        self.authenticated = authenticated

    def signer(self, name: str) -> Signer:
        """The :class:`Signer` of ``name``'s key."""
        try:
            return self._signers[name]
        except KeyError:
            raise InputError("keys", f"a key for {name!r}", sorted(self._keys)) from None

    @property
    def names(self) -> set[str]:
        """The names that have a key."""
        return set(self._keys)

    def __contains__(self, name: object) -> bool:
        return name in self._keys

    def tag(self, name: str, payload: bytes) -> bytes:
        """The 32-byte HMAC-SHA256 of ``payload`` under ``name``'s key."""
        return self.signer(name).tag(payload)

    def verify(self, name: str, payload: bytes, tag: bytes | None) -> bool:
        """Whether ``tag`` is ``name``'s tag of ``payload`` (False for an unknown name)."""
        signer = self._signers.get(name)
        return False if signer is None else signer.verify(payload, tag)


def _parse_hex(where: str, value: object) -> bytes:
    if not isinstance(value, str):
        raise InputError(where, "a secret as a hex string", type(value).__name__)
    try:
        key = bytes.fromhex(value)
    except ValueError:
        raise InputError(where, "a secret as a hex string", "a string that is not hex") from None
    if len(key) < MIN_KEY_BYTES:
        raise InputError(
            where,
            f"a secret of at least {MIN_KEY_BYTES} bytes ({2 * MIN_KEY_BYTES} hex digits)",
            f"{len(key)} bytes",
        )
    return key


def load_keys(path: str | os.PathLike, needed: Iterable[str] = ()) -> KeyRing:
    """Read a key file; every name in ``needed`` must have a key.

    Secrets are never echoed in error messages.
    """
    data = read_toml(path)
    table = data.get("keys")
    if not isinstance(table, Mapping) or not table:
        raise InputError(f"{Path(path).name}: keys", "a [keys] table of name = hex secret", None)
    keys = {str(k): _parse_hex(f"{Path(path).name}: keys.{k}", v) for k, v in table.items()}
    missing = sorted(set(needed) - set(keys))
    if missing:
        raise InputError(
            f"{Path(path).name}: keys",
            f"a key for every node {sorted(needed)}",
            f"none for {missing}",
        )
    return KeyRing(keys)


def write_keys(path: str | os.PathLike, names: Iterable[str], nbytes: int = 32) -> Path:
    """Write a key file with a fresh random secret for each name (mode 0600)."""
    names = list(dict.fromkeys(names))
    lines = ["# pmol live keys: keep this file secret (HMAC-SHA256 secrets, hex)", "[keys]"]
    lines += [f'{n} = "{secrets.token_hex(nbytes)}"' for n in names]
    path = Path(path)
    with atomic_path(path) as tmp:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write("\n".join(lines) + "\n")
    os.chmod(path, 0o600)
    return path


def development_keys(fleet: str, names: Iterable[str]) -> KeyRing:
    """Publicly known keys derived from the fleet and node names: no protection at all.

    What nodes use without ``--keys``, so that the protocol is the same; they say so.
    """
    keys = {n: hashlib.sha256(f"pmol-development-key/{fleet}/{n}".encode()).digest() for n in names}
    return KeyRing(keys, authenticated=False)


class SeqCounter:
    """Strictly increasing sequence numbers that follow the Unix time in microseconds.

    ``seq = max(previous + 1, now_us)``: a restarted sender continues above what it
    sent before, and a receiver can refuse numbers far behind its own clock.
    """

    def __init__(self, clock=time.time_ns) -> None:
        self._clock = clock
        self._last = 0

    def __call__(self) -> int:
        self._last = max(self._last + 1, self._clock() // 1000)
        return self._last


class ReplayWindow:
    """Accepts each sequence number of one sender once.

    A number is accepted when it is newer than every accepted one, or not older than
    the newest by more than ``window`` seconds (sequence numbers follow the sender's
    clock in microseconds) and not seen yet: messages reordered by the network are
    not taken for replays. Memory: the numbers accepted within the window.

    Parameters
    ----------
    window
        Seconds of reordering tolerated.
    max_skew
        Seconds a sender's clock may lag the receiver's: numbers below the
        receiver's start time minus ``max_skew`` are refused (``None``: no floor).
    """

    def __init__(self, window: float = 2.0, max_skew: float | None = 600.0) -> None:
        if not window > 0:
            raise InputError("window", "a positive number of seconds", window)
        self.width = int(window * 1e6)
        self.floor = -1 if max_skew is None else time.time_ns() // 1000 - int(max_skew * 1e6)
        self.newest: int | None = None
        self._seen: set[int] = set()
        self._order: deque[int] = deque()

    def check(self, seq: int) -> str | None:
        """Accept ``seq`` (None) or say why not: ``"stale_seq"`` or ``"replay"``."""
        newest = self.newest
        if newest is not None and seq > newest:  # the usual case: the newest yet
            self._seen.add(seq)
            order = self._order
            order.append(seq)
            self.newest = seq
            cut = seq - self.width
            if order[0] < cut:
                while order and order[0] < cut:
                    self._seen.discard(order.popleft())
            return None
        if seq <= self.floor:
            return "stale_seq"
        if self.newest is not None:
            if seq in self._seen or seq < self.newest - self.width:
                return "replay"
        self._seen.add(seq)
        self._order.append(seq)
        if self.newest is None or seq > self.newest:
            self.newest = seq
            cut = seq - self.width
            while self._order and self._order[0] < cut:
                self._seen.discard(self._order.popleft())
        return None
