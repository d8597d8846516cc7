"""Checks shared by :mod:`pmol.io.records` and :mod:`pmol.io.record_files` (private)."""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from pmol.errors import InputError

AXES = ("x", "y", "z")
#: Allowed deviation of every time step (and of every ``t[k]`` from
#: ``t[0] + k dt``) from ``dt``, relative to ``dt``: 0.1 %. Loose enough for
#: times written with a few decimals, tight enough to catch a jittery log.
TIME_RTOL = 1e-3


def _row(i: int) -> str:
    return f"row {i}"


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64, copy=True)
    a.setflags(write=False)
    return a


def _as_float_array(value: Any, where: str, shape: tuple[int, ...]) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(where, "an array of numbers", type(value).__name__) from exc
    if a.shape != shape:
        want = "(" + ", ".join(str(s) for s in shape) + (",)" if len(shape) == 1 else ")")
        raise InputError(where, f"shape {want}", a.shape)
    return a


def _check_finite(
    a: np.ndarray,
    name: str,
    where: str,
    row: Callable[[int], str],
    allowed: np.ndarray | None = None,
) -> None:
    """Raise an InputError naming the column and first row of a non-finite value.

    ``allowed`` (same shape as ``a``) marks entries that may be NaN (dropped samples).
    """
    bad = ~np.isfinite(a)
    if allowed is not None:
        bad &= ~allowed
    if not bad.any():
        return
    i, j = np.argwhere(bad)[0] if a.ndim == 2 else (int(np.flatnonzero(bad)[0]), None)
    col = name if j is None else f"{name}_{AXES[j]}"
    value = a[i] if j is None else a[i, j]
    what = "finite values" if allowed is None else "finite values on samples that are kept"
    raise InputError(f"{where}column {col!r}", what, f"{value} at {row(int(i))}")


def _check_time(t: np.ndarray, dt: float | None, where: str, row: Callable[[int], str]) -> float:
    """Check that ``t`` is strictly increasing and uniform; return ``dt``.

    With ``dt=None`` the period is inferred: the median step to locate a bad
    step, then ``(t[-1] - t[0]) / (N - 1)``.
    """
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


def _check_meta(meta: Any, where: str) -> dict:
    if not isinstance(meta, Mapping):
        raise InputError(where, "a dict", type(meta).__name__)
    try:
        text = json.dumps(dict(meta), allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise InputError(where, "a JSON-able dict (str keys, finite numbers)", str(exc)) from exc
    return json.loads(text)


def _check_mode_names(value: Any, where: str) -> dict[int, str]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise InputError(where, "a dict {mode code: name}", type(value).__name__)
    out = {}
    for k, v in value.items():
        try:
            code = int(k)
        except (TypeError, ValueError):
            raise InputError(where, "integer mode codes", k) from None
        if not isinstance(v, str):
            raise InputError(f"{where}[{code}]", "a mode name (str)", v)
        out[code] = v
    return dict(sorted(out.items()))


def _as_int_array(value: Any, where: str, shape: tuple[int, ...], lo: int, hi: int) -> np.ndarray:
    a = _as_float_array(value, where, shape)
    if not np.all(np.isfinite(a)) or np.any(a != np.round(a)) or a.min() < lo or a.max() > hi:
        bad = np.flatnonzero(~(np.isfinite(a) & (a == np.round(a)) & (a >= lo) & (a <= hi)))
        found = a.ravel()[bad[0]] if bad.size else None
        raise InputError(where, f"integers in {lo}..{hi}", found)
    return a.astype(np.int64)
