"""Input validation shared by every layer: reading TOML, and the checks of user values.

Every check raises :class:`pmol.errors.InputError` naming the argument or field as
the user wrote it (``where``: ``"--dt"``, ``"sources[0].scale"``, ``"route.csv: t"``),
what was expected and what was found. The checks are written once here; a layer
that validates a value calls them rather than writing its own.

Constants
---------
:data:`AXES`
    The channel order of every position signal.
:data:`TIME_RTOL`
    The one tolerance on uniform sampling (records and route files alike).
:func:`memory_budget`
    The memory a single computation may plan to use; sizes beyond it are refused
    up front, before anything is allocated.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import os
import re
import sys
from collections.abc import Callable, Collection, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pmol.errors import InputError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [
    "AXES",
    "TIME_RTOL",
    "MEMORY_BUDGET_ENV",
    "read_toml",
    "tomllib",
    "did_you_mean",
    "number",
    "positive",
    "nonnegative",
    "integer",
    "boolean",
    "vector",
    "gain_matrix",
    "table",
    "required",
    "only_keys",
    "choice",
    "identifier",
    "axis_letters",
    "sample_period",
    "uniform_times",
    "memory_budget",
    "check_memory",
    "sample_count",
    "format_bytes",
]

#: Channel order of every position signal (ENU inside pmol).
AXES: tuple[str, str, str] = ("x", "y", "z")

#: Allowed deviation of every time step (and of every ``t[k]`` from ``t[0] + k dt``)
#: from ``dt``, relative to ``dt``: 0.1 %. Loose enough for times written with a few
#: decimals, tight enough to catch a jittery log. One value for flight records and
#: route files.
TIME_RTOL = 1e-3

#: Environment variable that sets the memory budget (bytes, or with a K/M/G suffix).
MEMORY_BUDGET_ENV = "PMOL_MEMORY_BUDGET"
_DEFAULT_BUDGET = 4 * 2**30  # 4 GiB


#: Largest TOML file read (scenario and model files are a few kB).
MAX_TOML_BYTES = 16 * 2**20


def options_of(cls: type, given: Any, fields: Mapping[str, Any], where: str) -> Any:
    """The value object ``cls`` of a call: ``given`` (an instance), or one made of
    ``fields`` (the keywords of the call, names of ``cls``'s fields); not both."""
    if given is not None:
        if fields:
            raise InputError(where, f"a {cls.__name__} or its fields as keywords, not both",
                             sorted(fields))  # fmt: skip
        if not isinstance(given, cls):
            raise InputError(where, f"a {cls.__name__}", type(given).__name__)
        return given
    known = {f.name for f in dataclasses.fields(cls)}
    for key in fields:
        if key not in known:
            raise TypeError(f"{where}() got an unexpected keyword argument {key!r}")
    return cls(**fields)


def empty_axes(lo: Any, hi: Any) -> np.ndarray:
    """The axes where the box ``[lo, hi]`` is empty: the one rule of geofences and output
    boxes, ``lo < hi`` strictly on every axis (NaN counts as empty)."""
    return np.flatnonzero(~(np.asarray(lo, dtype=float) < np.asarray(hi, dtype=float)))


def read_toml(path: str | os.PathLike) -> dict[str, Any]:
    """Read a TOML file; a syntax error becomes an :class:`InputError` naming the file."""
    p = Path(path)
    with open(p, "rb") as fh:  # FileNotFoundError, IsADirectoryError propagate
        data = fh.read(MAX_TOML_BYTES + 1)
    if len(data) > MAX_TOML_BYTES:
        raise InputError(str(p), f"a TOML file of at most {format_bytes(MAX_TOML_BYTES)}", None)
    try:
        return tomllib.loads(data.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(str(p), "a valid TOML file", None, hint=str(exc)) from None


# ------------------------------------------------------------------ messages
def did_you_mean(word: object, candidates: Iterable[str]) -> str:
    """``"did you mean 'lam'?"`` for the closest candidate, or ``""``."""
    if not isinstance(word, str):
        return ""
    close = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    if not close:
        lower = {c.lower(): c for c in candidates}
        close = [lower[word.lower()]] if word.lower() in lower else []
    return f"did you mean {close[0]!r}?" if close else ""


def _join(where: str, key: object) -> str:
    return f"{where}.{key}" if where else str(key)


# ------------------------------------------------------------------ scalars
def _as_float(value: Any) -> float | None:
    """``value`` as a finite float, or ``None`` (bools, strings and non-finite refused)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        return None
    try:
        out = float(value)
    except (OverflowError, TypeError, ValueError):
        return None
    return out if math.isfinite(out) else None


def number(where: str, value: Any, *, unit: str = "") -> float:
    """A finite number (``bool`` is not one)."""
    out = _as_float(value)
    if out is None:
        raise InputError(where, f"a finite number{_unit(unit)}", value)
    return out


def _unit(unit: str) -> str:
    return f" ({unit})" if unit else ""


def positive(where: str, value: Any, *, unit: str = "") -> float:
    """A finite number > 0."""
    out = _as_float(value)
    if out is None or out <= 0:
        raise InputError(where, f"a number > 0{_unit(unit)}", value)
    return out


def nonnegative(where: str, value: Any, *, unit: str = "") -> float:
    """A finite number >= 0."""
    out = _as_float(value)
    if out is None or out < 0:
        raise InputError(where, f"a number >= 0{_unit(unit)}", value)
    return out


def integer(
    where: str,
    value: Any,
    *,
    minimum: int | None = None,
    maximum: int | None = None,
    what: str = "a whole number",
) -> int:
    """A whole number (``bool`` and ``1.0`` are not), optionally within bounds."""
    ok = isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if ok:
        value = int(value)
        ok = (minimum is None or value >= minimum) and (maximum is None or value <= maximum)
    if not ok:
        bounds = []
        if minimum is not None:
            bounds.append(f">= {minimum}")
        if maximum is not None:
            bounds.append(f"<= {maximum}")
        raise InputError(where, what + (" " + " and ".join(bounds) if bounds else ""), value)
    return value


def boolean(where: str, value: Any) -> bool:
    """``true`` or ``false``."""
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(where, "true or false", value)
    return bool(value)


def sample_period(where: str, value: Any) -> float:
    """A sample period: a finite number of seconds > 0 (the one message for ``dt``)."""
    out = _as_float(value)
    if out is None or out <= 0:
        raise InputError(where, "a sample period > 0 s", value)
    return out


def vector(
    where: str,
    value: Any,
    *,
    n: int = 3,
    broadcast: bool = True,
    nonzero: bool = False,
    unit: str = "",
) -> np.ndarray:
    """``n`` finite numbers (a single number is repeated when ``broadcast``)."""
    if broadcast and _as_float(value) is not None:
        value = [value] * n
    if not isinstance(value, (list, tuple, np.ndarray)) or len(value) != n:
        names = "[x, y, z]" if n == 3 else f"of {n}"
        raise InputError(where, f"a list of {n} numbers {names}{_unit(unit)}".rstrip(), value)
    out = np.array([number(f"{where}[{i}]", v) for i, v in enumerate(value)])
    if nonzero and np.any(out == 0):
        raise InputError(where, "non-zero numbers", list(value))
    return out


def gain_matrix(where: str, value: Any) -> np.ndarray:
    """A 3 x 3 gain: a number (times I), 3 numbers (a diagonal) or a 3 x 3 matrix."""
    want = "a number, 3 numbers or a 3 x 3 matrix"
    if isinstance(value, (bool, str, Mapping)):
        raise InputError(where, want, value)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise InputError(where, want, value) from None
    if arr.ndim == 0:
        arr = arr * np.eye(3)
    elif arr.shape == (3,):
        arr = np.diag(arr)
    elif arr.shape != (3, 3):
        raise InputError(where, want, arr.shape)
    if not np.all(np.isfinite(arr)):
        raise InputError(where, "finite numbers", arr.tolist())
    return arr


# ------------------------------------------------------------------ tables
def table(where: str, value: Any) -> Mapping[str, Any]:
    """A table (TOML ``[table]`` or inline ``{...}``)."""
    if not isinstance(value, Mapping):
        raise InputError(where, "a table", value)
    return value


def required(where: str, tab: Mapping[str, Any], key: str) -> Any:
    """``tab[key]``; a missing key names ``where.key``."""
    if key not in tab:
        raise InputError(_join(where, key), "a value (missing)")
    return tab[key]


def only_keys(where: str, tab: Mapping[str, Any], allowed: Collection[str]) -> None:
    """Refuse keys outside ``allowed``, naming the first with a "did you mean" hint."""
    unknown = [k for k in tab if k not in allowed]
    if unknown:
        key = unknown[0]
        raise InputError(
            _join(where, key),
            f"one of the keys {sorted(allowed)}",
            key,
            hint=did_you_mean(key, allowed) or "unknown key",
        )


def choice(where: str, value: Any, choices: Collection[Any]) -> Any:
    """``value`` if it is one of ``choices`` (with a "did you mean" hint otherwise)."""
    try:
        ok = value in choices
    except TypeError:  # an unhashable value, e.g. a table
        ok = False
    if not ok or isinstance(value, bool):
        hint = did_you_mean(value, [str(c) for c in choices])
        raise InputError(where, f"one of {list(choices)}", value, hint=hint)
    return value


_IDENTIFIER = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,63}\Z")


def identifier(where: str, value: Any) -> str:
    """A safe name: a letter, then letters, digits, ``_`` or ``-`` (at most 64 in all).

    Safe as a file name and as one chunk of a Zenoh key expression (no ``/``,
    ``*``, ``$``, ``?``, ``#``, spaces).
    """
    if not isinstance(value, str) or not _IDENTIFIER.match(value):
        raise InputError(
            where, "a name of letters, digits, '_' or '-' starting with a letter (<= 64)", value
        )
    return value


def axis_letters(where: str, value: Any) -> list[int]:
    """Distinct letters among ``"xyz"`` (e.g. ``"xz"``) as sorted axis indices."""
    if (
        not isinstance(value, str)
        or not value
        or any(a not in AXES for a in value)
        or len(set(value)) != len(value)
    ):
        raise InputError(where, "distinct letters among 'xyz', e.g. 'xyz' or 'z'", value)
    return sorted(AXES.index(a) for a in value)


# ------------------------------------------------------------------ time
def uniform_times(
    t: np.ndarray,
    dt: float | None = None,
    where: str = "",
    row: Callable[[int], str] = lambda i: f"row {i}",
) -> float:
    """Check that ``t`` (s) is strictly increasing and uniform; return ``dt``.

    Every step and every ``t[k] - (t[0] + k dt)`` must be within
    :data:`TIME_RTOL` ``dt``. With ``dt=None`` the period is inferred: the median
    step to locate a bad step, then ``(t[-1] - t[0]) / (N - 1)``. ``where`` is
    a prefix of the field (e.g. ``"flight.csv: "``); ``row(i)`` names sample ``i``.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"{where}column 't'", "at least 2 times (s)", t.size)
    d = np.diff(t)
    back = np.flatnonzero(~(d > 0))
    if back.size:
        i = int(back[0]) + 1
        raise InputError(
            f"{where}column 't'",
            "strictly increasing times (s)",
            f"t = {float(t[i])!r} after {float(t[i - 1])!r} at {row(i)}",
        )
    expected = float(np.median(d)) if dt is None else float(dt)
    tol = TIME_RTOL * expected
    off = np.flatnonzero(np.abs(d - expected) > tol)
    if off.size:
        i = int(off[0]) + 1
        raise InputError(
            f"{where}column 't'",
            f"uniform sampling with dt = {expected:.9g} s (within {tol:.3g} s)",
            f"a step of {d[i - 1]:.9g} s at {row(i)}",
            hint="resample the flight to a uniform dt first, e.g. with pmol import-ulog",
        )
    if dt is None:
        expected = float((t[-1] - t[0]) / (t.size - 1))
        tol = TIME_RTOL * expected
    drift = np.abs(t - (t[0] + expected * np.arange(t.size)))
    off = np.flatnonzero(drift > tol)
    if off.size:
        i = int(off[0])
        raise InputError(
            f"{where}column 't'",
            f"t[k] = t[0] + k dt with dt = {expected:.9g} s (within {tol:.3g} s)",
            f"t = {float(t[i])!r}, off by {drift[i]:.3g} s at {row(i)}",
            hint="the steps drift: the real period differs from dt",
        )
    return expected


# ------------------------------------------------------------------ memory
def format_bytes(n: float) -> str:
    """``1.5 GiB`` style."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if abs(n) >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def memory_budget() -> int:
    """Bytes a single computation may plan to use: 4 GiB, or ``$PMOL_MEMORY_BUDGET``.

    The variable takes bytes or a number with a ``K``, ``M``, ``G`` or ``T``
    suffix (powers of 1024), e.g. ``PMOL_MEMORY_BUDGET=16G``.
    """
    text = os.environ.get(MEMORY_BUDGET_ENV, "").strip()
    if not text:
        return _DEFAULT_BUDGET
    m = re.fullmatch(r"(\d+(?:\.\d*)?)\s*([KMGT]?)i?B?", text, flags=re.IGNORECASE)
    if not m:
        raise InputError(MEMORY_BUDGET_ENV, "bytes, or a number with K, M, G or T", text)
    scale = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}[m.group(2).upper()]
    return int(float(m.group(1)) * scale)


def check_memory(where: str, planned_bytes: float, found: object, *, what: str = "") -> None:
    """Refuse a size whose planned memory exceeds :func:`memory_budget`, before allocation.

    ``found`` is what the user gave (shown with the size it implies), ``what``
    says what the size is made of, e.g. ``"1.4e+10 samples x 4 flights"``.
    """
    budget = memory_budget()
    if not planned_bytes <= budget:  # also catches nan
        detail = f"{what}: " if what else ""
        raise InputError(
            where,
            f"a size within the memory budget of {format_bytes(budget)}",
            found,
            hint=f"{detail}about {format_bytes(planned_bytes)}; "
            f"raise the budget with {MEMORY_BUDGET_ENV}=... if the machine has it",
        )


def sample_count(
    duration: float,
    dt: float,
    bytes_per_sample: float,
    *,
    where_dt: str = "dt",
    where_duration: str = "duration",
) -> int:
    """``round(duration / dt) + 1`` samples, refused up front if they exceed the budget.

    The error names the one of ``dt`` and ``duration`` further from a usual value
    (0.01 s and 100 s, on a log scale): ``dt = 1e-9`` names ``dt``, a duration of
    ``1e12`` s names the duration.
    """
    n = duration / dt + 1.0
    if not n * bytes_per_sample <= memory_budget():
        off_dt = abs(math.log10(dt / 0.01))
        off_duration = abs(math.log10(duration / 100.0))
        where, found = (where_dt, dt) if off_dt >= off_duration else (where_duration, duration)
        check_memory(
            where,
            n * bytes_per_sample,
            found,
            what=f"{duration:g} s at dt = {dt:g} s is {n:.3g} samples",
        )
    return int(round(duration / dt)) + 1
