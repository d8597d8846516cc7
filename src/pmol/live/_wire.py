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
import struct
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
    "ShiftEncoder",
    "SampleDecoder",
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
    """The payload of a :class:`Shift` from plain numbers (:class:`ShiftEncoder`'s bytes)."""
    return ShiftEncoder(fleet, vehicle)(seq, i, t, shift, setpoint)


class ShiftEncoder:
    """The ``shift`` payloads of one vehicle, written by one ``struct`` call.

    The same msgpack map as :func:`encode` (same keys, order and values) with ``seq``
    and ``i`` always as 64-bit unsigned integers and every number a double: a fixed
    layout, so a payload is one pack of the numbers into it (msgpack allows any width
    for an integer; every decoder reads it as :func:`encode`'s).
    """

    __slots__ = ("_pack", "_head")

    def __init__(self, fleet: str, vehicle: str) -> None:
        packb = _PACKB or _packer()
        self._head = b"\x88" + packb({"v": VERSION, "fleet": fleet, "vehicle": vehicle})[1:]
        self._head += b"\xa3seq\xcf"
        self._pack = struct.Struct(f">{len(self._head)}sQ3sQ3sd8sd1sd1sd11sd1sd1sd").pack

    def __call__(self, seq: int, i: int, t: float, shift, setpoint) -> bytes:
        if not (0 <= seq <= _MAX_UINT64 and 0 <= i <= _MAX_UINT64):
            raise WireError("malformed", "seq and i are unsigned 64-bit integers")
        return self._pack(
            self._head, seq, b"\xa1i\xcf", i, b"\xa1t\xcb", t,
            b"\xa5shift\x93\xcb", shift[0], b"\xcb", shift[1], b"\xcb", shift[2],
            b"\xa8setpoint\x93\xcb", setpoint[0], b"\xcb", setpoint[1], b"\xcb", setpoint[2],
        )  # fmt: skip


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


_U64, _U32, _U16 = struct.Struct(">Q"), struct.Struct(">I"), struct.Struct(">H")
_SAMPLE_TAIL = struct.Struct(">3sd6sd1sd1sd6sd1sd1sd8sd1sd1sd")
_SAMPLE_MARKS = (b"\xa1t\xcb", b"\xa3ref\x93\xcb", b"\xcb", b"\xcb", b"\xa3pos\x93\xcb",
                 b"\xcb", b"\xcb", b"\xa5shift\x93\xcb", b"\xcb", b"\xcb")  # fmt: skip


def _uint(b: bytes, o: int) -> tuple[int, int]:
    """A msgpack unsigned integer at ``o``: ``(value, next offset)``, ``(-1, o)`` if not one."""
    c = b[o]
    if c < 0x80:
        return c, o + 1
    if c == 0xCF:
        return _U64.unpack_from(b, o + 1)[0], o + 9
    if c == 0xCE:
        return _U32.unpack_from(b, o + 1)[0], o + 5
    if c == 0xCD:
        return _U16.unpack_from(b, o + 1)[0], o + 3
    if c == 0xCC:
        return b[o + 1], o + 2
    return -1, o


class SampleDecoder:
    """:func:`decode_sample` for one vehicle, with a short path for pmol's own layout.

    A sample as :func:`encode` writes it (keys in its order, doubles for every number)
    is read with one ``struct`` call after its constant head is compared; anything
    else (another client's valid encoding, or garbage) goes to :func:`decode_sample`,
    which decides. The numbers, and what is refused, are the same either way.
    """

    __slots__ = ("fleet", "vehicle", "_heads")

    def __init__(self, fleet: str, vehicle: str) -> None:
        self.fleet, self.vehicle = fleet, vehicle
        packb = _PACKB or _packer()
        body = packb({"v": VERSION, "fleet": fleet, "vehicle": vehicle})[1:] + b"\xa3seq"
        self._heads = (b"\x89" + body, b"\x8a" + body)

    def __call__(self, payload: bytes) -> SampleFields:
        head = self._heads[0]
        resent = False
        if not payload.startswith(head):
            head = self._heads[1]
            if not payload.startswith(head) or not payload.endswith(b"\xa6resent\xc3"):
                return decode_sample(payload, self.fleet, self.vehicle)
            resent = True
        o = len(head)
        if payload[o] == 0xCF:  # pmol's senders: seq is microseconds, 8 bytes
            seq, o = _U64.unpack_from(payload, o + 1)[0], o + 9
        else:
            seq, o = _uint(payload, o)
        if seq < 0 or payload[o : o + 2] != b"\xa1i":
            return decode_sample(payload, self.fleet, self.vehicle)
        i, o = _uint(payload, o + 2)
        if i < 0 or len(payload) != o + _SAMPLE_TAIL.size + (8 if resent else 0):
            return decode_sample(payload, self.fleet, self.vehicle)
        v = _SAMPLE_TAIL.unpack_from(payload, o)
        if v[0::2] != _SAMPLE_MARKS:
            return decode_sample(payload, self.fleet, self.vehicle)
        t = v[1]
        ref, pos, shift = (v[3], v[5], v[7]), (v[9], v[11], v[13]), (v[15], v[17], v[19])
        z = (t + v[3] + v[5] + v[7] + v[9] + v[11] + v[13] + v[15] + v[17] + v[19]) * 0.0
        if z != 0.0:  # a non-finite number (or an overflowing sum): the long path decides
            return decode_sample(payload, self.fleet, self.vehicle)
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
