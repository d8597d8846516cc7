"""Checks shared by :mod:`pmol.io.records` and :mod:`pmol.io.record_files` (private)."""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from pmol.errors import InputError
from pmol.validate import AXES, TIME_RTOL, uniform_times  # noqa: F401  (TIME_RTOL re-exported)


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


#: one rule for uniform sampling (:func:`pmol.validate.uniform_times`)
_check_time = uniform_times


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
