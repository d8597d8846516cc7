"""Reading a PX4 ULog file: what is intact, pyulog's parse, topics and their times.

The message structure is walked independently of pyulog
(:func:`ulog_intact_bytes`): a log that ends in the middle of a message, or whose
structure breaks, is parsed up to that point (:func:`load_ulog`), with a warning
saying how many bytes were kept. :func:`find_topic`, :func:`topic_field` and
:func:`topic_times` read a parsed log (times in seconds since its start).
"""

from __future__ import annotations

import io
import os
import struct
from pathlib import Path
from typing import Any

import numpy as np

from pmol.errors import InputError, OptionalDependencyError

__all__ = [
    "ULOG_MAGIC",
    "ulog_intact_bytes",
    "load_ulog",
    "find_topic",
    "topic_field",
    "topic_times",
]

ULOG_MAGIC = b"ULog\x01\x12\x35"
_MSG_TYPES = frozenset(b"BFIMPQARSODLC")


def ulog_intact_bytes(data: bytes) -> tuple[int, str]:
    """Walk the ULog message structure: ``(bytes that parse, why it stops)``.

    ``why`` is ``""`` for a complete file, else ``"truncated"`` (the last message
    is cut off) or ``"corrupt"`` (an impossible message type or size).
    """
    n = len(data)
    if n < 16 or data[:7] != ULOG_MAGIC:
        return 0, "corrupt"
    ofs = 16
    unpack = struct.Struct("<HB").unpack_from
    while ofs + 3 <= n:
        size, typ = unpack(data, ofs)
        if typ not in _MSG_TYPES:
            return ofs, "corrupt"
        end = ofs + 3 + size
        if end > n:
            return ofs, "truncated"
        ofs = end
    return (ofs, "") if ofs == n else (ofs, "truncated")


# ------------------------------------------------------------------ loading
def _parse(data: Any, topics: list[str]):
    from pyulog import ULog
    from pyulog.exceptions import ULogException

    try:
        return ULog(data, message_name_filter_list=topics)
    except (ULogException, ValueError, IndexError, KeyError, EOFError, OSError, struct.error) as e:
        return e


def load_ulog(source: Any, topics: list[str], warnings_: list[str]):
    """Return (ulog-like object, source name, all-topics function, file bytes, intact bytes)."""
    if not isinstance(source, (str, os.PathLike)):
        if not hasattr(source, "data_list"):
            raise InputError("source", "a ULog file path or a pyulog.ULog", type(source).__name__)
        return source, repr(source), lambda: sorted({d.name for d in source.data_list}), None, None
    path = Path(source)
    if not path.is_file():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    try:
        import pyulog  # noqa: F401
    except ImportError as exc:
        raise OptionalDependencyError("pyulog", "logs", "reading PX4 ULog files") from exc
    data = path.read_bytes()
    if data[:7] != ULOG_MAGIC:
        raise InputError(str(path), "a PX4 ULog file", f"no ULog header (first bytes {data[:7]!r})")
    intact, why = ulog_intact_bytes(data)
    ulog = _parse(io.BytesIO(data), topics)
    if isinstance(ulog, Exception) and why:
        ulog = _parse(io.BytesIO(data[:intact]), topics)  # read what is intact
    if isinstance(ulog, Exception):
        raise InputError(str(path), "a PX4 ULog file", str(ulog) or type(ulog).__name__)
    if why == "truncated":
        warnings_.append(
            f"the log ends in the middle of a message: truncated; imported the intact "
            f"{intact:,} of {len(data):,} bytes"
        )
    elif why == "corrupt":
        warnings_.append(
            f"corrupt data at byte {intact:,} of {len(data):,}"
            + (
                "; pyulog resynchronised past it (data after it may be lost)"
                if getattr(ulog, "file_corruption", False)
                else ""
            )
        )
    elif getattr(ulog, "file_corruption", False):
        warnings_.append("pyulog found corrupt data and skipped it")

    def all_topics() -> list[str]:
        full = _parse(io.BytesIO(data), None)
        found = full if not isinstance(full, Exception) else ulog
        return sorted({d.name for d in found.data_list})

    return ulog, str(path), all_topics, len(data), intact if why else len(data)


def find_topic(ulog: Any, name: str):
    """The lowest instance (multi_id) of topic ``name``, or None."""
    found = [d for d in ulog.data_list if d.name == name]
    return min(found, key=lambda d: getattr(d, "multi_id", 0)) if found else None


def topic_times(data: dict, start_us: int, prefer_sample: bool = False) -> np.ndarray:
    """Times (s since ``start_us``) of a topic's samples, at ``timestamp_sample`` when
    ``prefer_sample`` and logged; NaN where the timestamp is 0."""
    ts = np.asarray(data["timestamp"]).astype(np.int64)
    if prefer_sample and "timestamp_sample" in data:
        tss = np.asarray(data["timestamp_sample"]).astype(np.int64)
        if np.all(tss > 0):
            ts = tss
    t = (ts - np.int64(start_us)).astype(np.float64) / 1e6
    return np.where(ts > 0, t, np.nan)


def topic_field(d: Any, name: str) -> np.ndarray | None:
    """Field ``name`` of topic data ``d`` as an array, or None."""
    return None if d is None or name not in d.data else np.asarray(d.data[name])
