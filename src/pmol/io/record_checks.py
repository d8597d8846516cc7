"""Checks of flight records (private): every field of a :class:`~pmol.io.records.FlightRecord`
(:func:`_validate_record`, run at construction) and the column checks
:mod:`pmol.io.record_files` shares with it."""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from pmol.errors import InputError
from pmol.io.record_layout import GROUPS
from pmol.io.segments import Drop
from pmol.validate import AXES, TIME_RTOL, sample_period, uniform_times  # noqa: F401  (TIME_RTOL re-exported)

if TYPE_CHECKING:
    from pmol.io.records import FlightRecord

#: ``shift`` must equal ``setpoint - ref`` to this many metres per metre of
#: the largest coordinate (at least 1 m): float round-off only.
SHIFT_ATOL = 1e-9
_ALL_DROPS = sum(int(d) for d in Drop)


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


def _validate_record(rec: FlightRecord, *, where: str, row: Callable[[int], str]) -> None:
    """Coerce and check every field of ``rec`` (called by ``__post_init__``)."""
    set_ = object.__setattr__
    if not isinstance(rec.vehicle, str) or not rec.vehicle.strip():
        raise InputError(f"{where}vehicle", "a non-empty name", rec.vehicle)
    t = np.asarray(rec.t, dtype=np.float64)
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"{where}t", "shape (N,) with N >= 2", t.shape)
    n = t.size
    _check_finite(t, "t", where, row)
    mode = None
    if rec.mode is not None:
        mode = _as_int_array(rec.mode, f"{where}mode", (n,), -1, 2**31 - 1)
    drop, allowed = None, None
    if rec.drop is not None:
        drop = _as_int_array(rec.drop, f"{where}drop", (n, 3), 0, _ALL_DROPS)
        allowed = drop != 0
    arrays = {}
    for g in GROUPS:
        a = _as_float_array(getattr(rec, g), f"{where}{g}", (n, 3))
        _check_finite(a, g, where, row, allowed)
        arrays[g] = a
    dt = rec.dt
    if isinstance(dt, (np.floating, np.integer)):
        dt = float(dt)
    dt = sample_period(f"{where}dt", dt)
    _check_time(t, float(dt), where, row)
    finite = {g: np.isfinite(a) for g, a in arrays.items()}
    both = finite["setpoint"] & finite["ref"]
    if np.any(finite["shift"] != both):
        i, j = np.argwhere(finite["shift"] != both)[0]
        raise InputError(
            f"{where}shift",
            "shift = setpoint - ref (NaN exactly where setpoint or ref is NaN)",
            f"{arrays['shift'][i, j]} in 'shift_{AXES[j]}' at {row(int(i))}",
        )
    big = max(
        float(np.max(np.abs(arrays["setpoint"]), initial=0.0, where=finite["setpoint"])),
        float(np.max(np.abs(arrays["ref"]), initial=0.0, where=finite["ref"])),
    )
    scale_ref = max(1.0, big)
    err = np.where(both, np.abs(arrays["shift"] - (arrays["setpoint"] - arrays["ref"])), 0.0)
    if err.max() > SHIFT_ATOL * scale_ref:
        i, j = np.unravel_index(int(np.argmax(err)), err.shape)
        raise InputError(
            f"{where}shift",
            "shift = setpoint - ref",
            f"a difference of {err[i, j]:.3g} m in 'shift_{AXES[j]}' at {row(int(i))}",
        )
    vec = {}
    kept_rows = np.flatnonzero(np.isfinite(arrays["ref"]).all(axis=1))
    r0 = arrays["ref"][kept_rows[0]] if kept_rows.size else np.zeros(3)
    for name, default in (("scale", np.ones(3)), ("start", r0), ("origin", r0)):
        value = getattr(rec, name)
        v = default if value is None else _as_float_array(value, f"{where}{name}", (3,))
        if not np.all(np.isfinite(v)):
            raise InputError(f"{where}{name}", "3 finite numbers", v.tolist())
        vec[name] = v
    if np.any(vec["scale"] == 0):
        raise InputError(f"{where}scale", "non-zero factors", vec["scale"].tolist())
    meta = _check_meta(rec.meta, f"{where}meta")
    names = _check_mode_names(rec.mode_names, f"{where}mode_names")
    set_(rec, "t", _frozen(t))
    for g, a in arrays.items():
        set_(rec, g, _frozen(a))
    for name, v in vec.items():
        set_(rec, name, _frozen(v))
    for name, v in (("mode", mode), ("drop", drop)):
        if v is not None:
            v = v.copy()
            v.setflags(write=False)
        set_(rec, name, v)
    set_(rec, "dt", float(dt))
    set_(rec, "vehicle", rec.vehicle)
    set_(rec, "meta", meta)
    set_(rec, "mode_names", names)
