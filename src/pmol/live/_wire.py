"""The wire contract of live nodes (version 1): key expressions and messages.

Every message is a msgpack map published on a Zenoh key expression
``pmol/<fleet>/<vehicle>/<kind>``; its HMAC-SHA256 tag (the raw 32 bytes) travels in
the Zenoh attachment (:mod:`pmol.live._auth`). The README documents the contract for
clients in other languages; this module is its reference implementation.

Kinds and fields (``v`` = 1, ``fleet``, ``vehicle``, ``seq`` in every message)

``sample`` (a vehicle, signed with its key)
    ``i`` sample index on its route, ``t`` sender clock (s), ``ref``, ``pos``,
    ``shift`` (3 floats each, ENU m, absolute ``ref`` and ``pos``; ``shift`` is the
    shift the vehicle flew, ``setpoint = ref + shift``), optional ``resent`` (true:
    sent again on request).
``shift`` (the learner, signed with the learner's key)
    ``i``, ``t``, ``shift`` and ``setpoint`` (3 floats) for ``vehicle``'s sample ``i``.
``request`` (the learner, to a vehicle)
    ``first``, ``stop``: send samples ``first <= i < stop`` again.
``status`` (any node)
    ``t`` and ``status``: a map of counters (drops by reason, latencies, ...).

``vehicle`` is the vehicle the message is about (the key's segment): the sender of a
sample, the receiver of a shift or a request, the node of a status. Decoding refuses
(:class:`WireError` with a reason) anything oversized (more than
:data:`MAX_MESSAGE_BYTES`), not a map, of an unknown version, of another fleet or
vehicle than its key, with a missing or mistyped field or a non-finite number.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from pmol.errors import InputError, OptionalDependencyError

__all__ = [
    "VERSION",
    "MAX_MESSAGE_BYTES",
    "KINDS",
    "LEARNER",
    "TARGET",
    "WireError",
    "Sample",
    "Shift",
    "Request",
    "Status",
    "key_expr",
    "parse_key",
    "encode",
    "decode",
    "decode_sample",
    "encode_shift",
    "check_name",
]

VERSION = 1
#: Largest accepted payload (bytes).
MAX_MESSAGE_BYTES = 4096
KINDS = ("sample", "shift", "request", "status")
#: The learner's name (its key in the key file, its status key segment).
LEARNER = "learner"
#: The target's name on the wire.
TARGET = "target"
_MAX_UINT64 = 2**64 - 1


class WireError(ValueError):
    """A message that is refused; ``reason`` names the check that failed."""

    def __init__(self, reason: str, detail: str = "") -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}" if detail else reason)


def _msgpack():
    try:
        import msgpack
    except ImportError as exc:
        raise OptionalDependencyError("msgpack", "live", "the live wire format") from exc
    return msgpack


_UNPACKB = None
_PACKB = None


def _unpacker():
    global _UNPACKB
    _UNPACKB = _msgpack().unpackb
    return _UNPACKB


def _packer():
    global _PACKB
    _PACKB = _msgpack().packb
    return _PACKB


def check_name(where: str, name: str) -> str:
    """A fleet or vehicle name usable as one key segment (letters, digits, ``_-.``)."""
    ok = isinstance(name, str) and 0 < len(name) <= 64
    ok = ok and all(c.isalnum() or c in "_-." for c in name) and name.isascii()
    if not ok:
        raise InputError(where, "a name of 1 to 64 ASCII letters, digits, '_', '-' or '.'", name)
    return name


def key_expr(fleet: str, vehicle: str, kind: str) -> str:
    """``pmol/<fleet>/<vehicle>/<kind>``."""
    if kind not in KINDS:
        raise InputError("kind", f"one of {list(KINDS)}", kind)
    return f"pmol/{fleet}/{vehicle}/{kind}"


def parse_key(key: str) -> tuple[str, str, str] | None:
    """``(fleet, vehicle, kind)`` of a pmol key expression, or None."""
    parts = str(key).split("/")
    if len(parts) != 4 or parts[0] != "pmol" or parts[3] not in KINDS:
        return None
    return parts[1], parts[2], parts[3]


Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Sample:
    """A vehicle's sample ``i``: route, measured position and flown shift (ENU, m)."""

    vehicle: str
    seq: int
    i: int
    t: float
    ref: Vec3
    pos: Vec3
    shift: Vec3
    resent: bool = False
    kind = "sample"


@dataclass(frozen=True)
class Shift:
    """The learner's shift (and setpoint) for ``vehicle``'s sample ``i`` (ENU, m)."""

    vehicle: str
    seq: int
    i: int
    t: float
    shift: Vec3
    setpoint: Vec3
    kind = "shift"


@dataclass(frozen=True)
class Request:
    """Ask ``vehicle`` to send its samples ``first <= i < stop`` again."""

    vehicle: str
    seq: int
    first: int
    stop: int
    kind = "request"


@dataclass(frozen=True)
class Status:
    """A node's counters."""

    vehicle: str
    seq: int
    t: float
    status: dict[str, Any] = field(default_factory=dict)
    kind = "status"


Message = Sample | Shift | Request | Status
_TYPES: dict[str, type] = {"sample": Sample, "shift": Shift, "request": Request, "status": Status}


def encode(msg: Message, fleet: str) -> bytes:
    """The msgpack payload of ``msg`` (raises :class:`WireError` when it is too large)."""
    m: dict[str, Any] = {"v": VERSION, "fleet": fleet, "vehicle": msg.vehicle, "seq": int(msg.seq)}
    if isinstance(msg, Sample):
        m.update(i=int(msg.i), t=float(msg.t), ref=_list(msg.ref), pos=_list(msg.pos))
        m["shift"] = _list(msg.shift)
        if msg.resent:
            m["resent"] = True
    elif isinstance(msg, Shift):
        m.update(i=int(msg.i), t=float(msg.t), shift=_list(msg.shift))
        m["setpoint"] = _list(msg.setpoint)
    elif isinstance(msg, Request):
        m.update(first=int(msg.first), stop=int(msg.stop))
    elif isinstance(msg, Status):
        m.update(t=float(msg.t), status=msg.status)
    else:
        raise InputError("msg", "a Sample, Shift, Request or Status", type(msg).__name__)
    data = (_PACKB or _packer())(m, use_bin_type=True)
    if len(data) > MAX_MESSAGE_BYTES:
        raise WireError("oversized", f"{len(data)} bytes > {MAX_MESSAGE_BYTES}")
    return data


def encode_shift(fleet: str, vehicle: str, seq: int, i: int, t: float, shift, setpoint) -> bytes:
    """The payload of a :class:`Shift` (the bytes of :func:`encode`), from plain numbers."""
    m = {"v": VERSION, "fleet": fleet, "vehicle": vehicle, "seq": seq, "i": i, "t": t}
    m["shift"] = shift
    m["setpoint"] = setpoint
    return (_PACKB or _packer())(m, use_bin_type=True)


def _list(v) -> list[float]:
    return [float(v[0]), float(v[1]), float(v[2])]


def _int(m: Mapping, name: str) -> int:
    x = m.get(name)
    if isinstance(x, bool) or not isinstance(x, int) or not 0 <= x <= _MAX_UINT64:
        raise WireError("malformed", f"{name!r} is not an unsigned integer")
    return x


def _float(m: Mapping, name: str) -> float:
    x = m.get(name)
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise WireError("malformed", f"{name!r} is not a number")
    x = float(x)
    if not math.isfinite(x):
        raise WireError("nonfinite", f"{name!r} = {x}")
    return x


_NUMBER = (float, int)  # exact types: msgpack gives float or int, never bool for a number
_isfinite = math.isfinite


def _vec(m: Mapping, name: str) -> Vec3:
    x = m.get(name)
    if type(x) is not tuple or len(x) != 3:
        raise WireError("malformed", f"{name!r} is not a list of 3 numbers")
    a, b, c = x
    if type(a) not in _NUMBER or type(b) not in _NUMBER or type(c) not in _NUMBER:
        raise WireError("malformed", f"{name!r} is not a list of 3 numbers")
    a, b, c = float(a), float(b), float(c)
    if not (_isfinite(a) and _isfinite(b) and _isfinite(c)):
        raise WireError("nonfinite", f"{name!r} holds {[a, b, c]}")
    return (a, b, c)


def _map(payload: bytes, fleet: str, vehicle: str) -> dict:
    """The checked msgpack map of a payload (size, map, version, fleet, vehicle)."""
    if len(payload) > MAX_MESSAGE_BYTES:
        raise WireError("oversized", f"{len(payload)} bytes > {MAX_MESSAGE_BYTES}")
    unpackb = _UNPACKB or _unpacker()
    try:
        # arrays as tuples: half the time of lists, and immutable
        m = unpackb(payload, raw=False, strict_map_key=True, use_list=False)
    except Exception as exc:  # msgpack raises several unrelated types on bad input
        raise WireError("malformed", f"not msgpack ({type(exc).__name__})") from None
    if type(m) is not dict:
        raise WireError("malformed", "not a map")
    if m.get("v") != VERSION:
        raise WireError("version", f"v = {m.get('v')!r}, this node speaks {VERSION}")
    if m.get("fleet") != fleet:
        raise WireError("wrong_fleet", f"fleet {m.get('fleet')!r} on a key of fleet {fleet!r}")
    if m.get("vehicle") != vehicle:
        raise WireError(
            "wrong_vehicle", f"vehicle {m.get('vehicle')!r} on a key of vehicle {vehicle!r}"
        )
    return m


SampleFields = tuple[int, int, float, Vec3, Vec3, Vec3, bool]


def decode_sample(payload: bytes, fleet: str, vehicle: str) -> SampleFields:
    """``(seq, i, t, ref, pos, shift, resent)`` of a ``sample`` payload, checked as
    :func:`decode` checks it: the learner's path for every source sample, one function
    (no message object, no helper calls: a node that sleeps between rounds runs it with
    cold caches, where every call and allocation counts)."""
    m = _map(payload, fleet, vehicle)
    get = m.get
    seq, i, t = get("seq"), get("i"), get("t")
    if type(seq) is not int or not 0 <= seq <= _MAX_UINT64:
        raise WireError("malformed", "'seq' is not an unsigned integer")
    if type(i) is not int or not 0 <= i <= _MAX_UINT64:
        raise WireError("malformed", "'i' is not an unsigned integer")
    if type(t) is not float:
        t = _float(m, "t")
    ref, pos, shift = get("ref"), get("pos"), get("shift")
    # the usual case, three tuples of three floats (msgpack's doubles), tested at once
    if not (
        type(ref) is tuple and type(pos) is tuple and type(shift) is tuple
        and len(ref) == 3 and len(pos) == 3 and len(shift) == 3
        and type(ref[0]) is float and type(ref[1]) is float and type(ref[2]) is float
        and type(pos[0]) is float and type(pos[1]) is float and type(pos[2]) is float
        and type(shift[0]) is float and type(shift[1]) is float and type(shift[2]) is float
    ):  # fmt: skip
        ref, pos, shift = _vec(m, "ref"), _vec(m, "pos"), _vec(m, "shift")
    # x * 0.0 is 0.0 for a finite x and NaN for NaN or an infinity
    z = (t + ref[0] + ref[1] + ref[2] + pos[0] + pos[1] + pos[2] + shift[0] + shift[1]
         + shift[2]) * 0.0  # fmt: skip
    if z != 0.0 and not _isfinite(t):
        raise WireError("nonfinite", f"'t' = {t}")
    if z != 0.0:
        _vec(m, "ref"), _vec(m, "pos"), _vec(m, "shift")  # raises, naming the field
        if not all(map(_isfinite, (*ref, *pos, *shift))):  # pragma: no cover - overflow only
            raise WireError("nonfinite", "a vector holds a non-finite number")
    resent = get("resent", False)
    if type(resent) is not bool:
        raise WireError("malformed", "'resent' is not a boolean")
    return (seq, i, t, ref, pos, shift, resent)


def decode(kind: str, payload: bytes, fleet: str, vehicle: str) -> Message:
    """Decode and check a payload received on ``pmol/<fleet>/<vehicle>/<kind>``.

    Raises
    ------
    WireError
        With ``reason`` one of ``oversized``, ``malformed``, ``version``,
        ``wrong_fleet``, ``wrong_vehicle``, ``nonfinite``.
    """
    if kind == "sample":
        return Sample(vehicle, *decode_sample(payload, fleet, vehicle))
    m = _map(payload, fleet, vehicle)
    seq = _int(m, "seq")
    if kind == "shift":
        return Shift(
            vehicle, seq, _int(m, "i"), _float(m, "t"), _vec(m, "shift"), _vec(m, "setpoint")
        )
    if kind == "request":
        first, stop = _int(m, "first"), _int(m, "stop")
        if stop < first:
            raise WireError("malformed", f"request stop {stop} < first {first}")
        return Request(vehicle, seq, first, stop)
    if kind == "status":
        st = m.get("status", {})
        if not isinstance(st, dict):
            raise WireError("malformed", "'status' is not a map")
        return Status(vehicle, seq, _float(m, "t"), st)
    raise WireError("malformed", f"unknown kind {kind!r}")
