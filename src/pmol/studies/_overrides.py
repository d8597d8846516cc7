"""Dotted-key overrides of a scenario and the distributions a sweep draws from.

A sweep varies a scenario through **dotted keys** into its TOML tables:
``sources.0.lead`` (the ``lead`` of the first ``[[sources]]`` entry),
``truth.noise_std``, ``truth.vehicles.B.x.den.2`` (the third denominator
coefficient of the truth's x axis). A list is indexed by a whole number. A key
whose last part does not exist in the base is created (the scenario parser then
accepts it if it names a valid optional field, and rejects it otherwise); a
missing table on the way is created too; indexing into a missing list or past
its end is an error. A key under ``truth.vehicles.NAME`` when the base has no
truth for ``NAME`` starts from a copy of the nominal ``vehicles.NAME``:
``truth.vehicles.B.x.den.2`` perturbs one coefficient of what B really flies.

A value at a key is one of

* a literal (number, string, boolean, list, table): it replaces the base value;
* a **distribution** (in ``[random]``), a table with one key:

  ============================  ============================================
  ``{ uniform = [lo, hi] }``     uniform on ``[lo, hi)``
  ``{ normal = [mean, std] }``   normal
  ``{ log_uniform = [lo, hi] }`` ``exp(uniform(log lo, log hi))``, ``lo > 0``
  ``{ integers = [lo, hi] }``    a whole number in ``lo .. hi`` (both included)
  ``{ choice = [a, b, ...] }``   one of the values, equally likely
  ============================  ============================================

* a **transform** of the base value, a table with one key whose argument is a
  number or a distribution:

  ===========================  ===================================================
  ``{ times = X }``             multiply (each element of a list: one draw each)
  ``{ plus = X }``              add (likewise per element)
  ``{ relative = r }``          ``times = { uniform = [1 - r, 1 + r] }``: +- r
  ``{ wn_scale = k }``          on a ``{num, den}`` entry or a vehicle table: every
                                natural frequency times ``k``, damping and DC gain
                                kept (``P(s) -> P(s / k)``): ``wn +- 20 %`` is
                                ``wn_scale = { uniform = [0.8, 1.2] }``
  ``{ extra_pole = p }``        an unmodelled lag ``p / (s + p)`` (``p`` in rad/s) in
                                series with the entry (or every entry of a vehicle)
  ===========================  ===================================================

  A transform of a ``truth.vehicles.NAME...`` key that the base does not have
  starts from the nominal ``vehicles.NAME...`` value: ``"truth.vehicles.B" =
  { wn_scale = 1.2 }`` flies a B 20 % faster than its model.

Every draw comes from a passed :class:`numpy.random.Generator`.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from pmol.errors import InputError

DISTRIBUTIONS = ("uniform", "normal", "log_uniform", "integers", "choice")
TRANSFORMS = ("times", "plus", "relative", "wn_scale", "extra_pole")


def _one_key(value: Any, names: tuple[str, ...]) -> str | None:
    if isinstance(value, Mapping) and len(value) == 1:
        (k,) = value
        if k in names:
            return str(k)
    return None


def is_distribution(value: Any) -> bool:
    """Whether ``value`` is a distribution table such as ``{normal = [0, 1]}``."""
    return _one_key(value, DISTRIBUTIONS) is not None


def is_transform(value: Any) -> bool:
    """Whether ``value`` is a transform table such as ``{wn_scale = 1.2}``."""
    return _one_key(value, TRANSFORMS) is not None


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _check_distribution(where: str, spec: Mapping[str, Any]) -> None:
    (kind,) = spec
    arg = spec[kind]
    if kind == "choice":
        if not isinstance(arg, list) or not arg:
            raise InputError(f"{where}.choice", "a non-empty list of values", arg)
        return
    if not (isinstance(arg, list) and len(arg) == 2 and all(_is_number(a) for a in arg)):
        raise InputError(f"{where}.{kind}", "two numbers [a, b]", arg)
    a, b = arg
    if kind == "normal" and b < 0:
        raise InputError(f"{where}.normal", "[mean, std] with std >= 0", arg)
    if kind in ("uniform", "log_uniform", "integers") and not a <= b:
        raise InputError(f"{where}.{kind}", "[lo, hi] with lo <= hi", arg)
    if kind == "log_uniform" and a <= 0:
        raise InputError(f"{where}.log_uniform", "[lo, hi] with lo > 0", arg)
    if kind == "integers" and not (float(a).is_integer() and float(b).is_integer()):
        raise InputError(f"{where}.integers", "two whole numbers [lo, hi]", arg)


def check_value(where: str, value: Any, *, random: bool) -> None:
    """Validate a value's form (a literal, a distribution or a transform).

    ``random``: the value is in ``[random]`` and must draw (a distribution, or a
    transform whose argument is one or a number).
    """
    if is_distribution(value):
        if not random:
            raise InputError(where, "a value (distributions belong in [random])", value)
        _check_distribution(where, value)
        return
    kind = _one_key(value, TRANSFORMS)
    if kind is not None:
        arg = value[kind]
        if is_distribution(arg):
            _check_distribution(f"{where}.{kind}", arg)
        elif not _is_number(arg):
            raise InputError(f"{where}.{kind}", "a number or a distribution", arg)
        if kind == "relative" and not (_is_number(arg) and 0 <= arg < 1):
            raise InputError(f"{where}.relative", "a fraction r in [0, 1): +- r", arg)
        if kind in ("wn_scale", "extra_pole") and _is_number(arg) and arg <= 0:
            raise InputError(f"{where}.{kind}", "a positive number", arg)
        return
    if random:
        raise InputError(
            where,
            f"a distribution (one of {list(DISTRIBUTIONS)}) or a transform (one of "
            f"{list(TRANSFORMS)})",
            value,
        )


def draw(spec: Mapping[str, Any], rng: np.random.Generator, size: int | None = None) -> Any:
    """One draw (or ``size`` draws, a list) from a distribution table."""
    (kind,) = spec
    arg = spec[kind]
    n = 1 if size is None else size
    if kind == "uniform":
        out = rng.uniform(arg[0], arg[1], n).tolist()
    elif kind == "normal":
        out = rng.normal(arg[0], arg[1], n).tolist()
    elif kind == "log_uniform":
        out = np.exp(rng.uniform(np.log(arg[0]), np.log(arg[1]), n)).tolist()
    elif kind == "integers":
        out = [int(v) for v in rng.integers(int(arg[0]), int(arg[1]) + 1, n)]
    else:  # choice
        out = [copy.deepcopy(arg[int(i)]) for i in rng.integers(0, len(arg), n)]
    return out[0] if size is None else out


def resolve(value: Any, rng: np.random.Generator, base: Any = None) -> Any:
    """A concrete override from a value: a draw of a distribution, a transform's argument.

    Transforms stay transforms with a concrete argument (a number, or a list of
    numbers, one per element of the list ``base``, for ``times``/``plus``/``relative``).
    """
    if is_distribution(value):
        return draw(value, rng)
    kind = _one_key(value, TRANSFORMS)
    if kind is None:
        return copy.deepcopy(value)
    arg = value[kind]
    if kind == "relative":
        kind, arg = "times", {"uniform": [1.0 - arg, 1.0 + arg]}
    if is_distribution(arg):
        per_element = kind in ("times", "plus") and isinstance(base, list)
        arg = draw(arg, rng, len(base)) if per_element else draw(arg, rng)
    return {kind: arg}


def split_key(key: str) -> list[str | int]:
    """``"sources.0.lead"`` -> ``["sources", 0, "lead"]`` (whole numbers index lists)."""
    if not isinstance(key, str) or not key or any(p == "" for p in key.split(".")):
        raise InputError("sweep key", 'a dotted key such as "sources.0.lead"', key)
    return [int(p) if p.isdigit() else p for p in key.split(".")]


def column_name(key: str, value: Any) -> str:
    """The results column of a swept key: the key, or ``KEY:TRANSFORM`` for a transform."""
    kind = _one_key(value, TRANSFORMS)
    if kind == "relative":
        kind = "times"
    return f"{key}:{kind}" if kind else key


def _walk(data: Any, parts: list[str | int], key: str, *, create: bool) -> tuple[Any, str | int]:
    """The container holding the last part of ``parts`` (created on the way if allowed)."""
    node = data
    for i, part in enumerate(parts[:-1]):
        here = ".".join(str(p) for p in parts[: i + 1])
        if isinstance(node, list):
            if not isinstance(part, int) or not 0 <= part < len(node):
                raise InputError(key, f"an index below {len(node)} at {here!r}", part)
            node = node[part]
        elif isinstance(node, dict):
            if part not in node:
                if not create or isinstance(parts[i + 1], int):
                    raise InputError(key, f"a key the base scenario has ({here!r} is missing)")
                node[part] = {}
            node = node[part]
        else:
            raise InputError(key, f"a table or list at {here!r}", node)
    last = parts[-1]
    if isinstance(node, list):
        if not isinstance(last, int) or not 0 <= last < len(node):
            raise InputError(key, f"an index below {len(node)} into the list", last)
    elif not isinstance(node, dict) or isinstance(last, int):
        raise InputError(key, "a key inside a table, or an index inside a list", node)
    return node, last


def _get(data: Any, parts: list[str | int]) -> Any:
    node = data
    for part in parts:
        if isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            return None
    return node


def base_value(data: Mapping[str, Any], key: str) -> Any:
    """The value at ``key`` in ``data``; for a missing ``truth.vehicles.N...``, the nominal one."""
    parts = split_key(key)
    v = _get(data, parts)
    if v is None and parts[:2] == ["truth", "vehicles"] and len(parts) > 2:
        v = _get(data, ["vehicles", *parts[2:]])
    return v


def _entry(where: str, e: Any) -> tuple[list[float], list[float]]:
    if not (isinstance(e, Mapping) and "num" in e and "den" in e):
        raise InputError(where, "a {num, den} entry (or a vehicle table of them)", e)
    num = [float(c) for c in np.atleast_1d(e["num"])]
    den = [float(c) for c in np.atleast_1d(e["den"])]
    return num, den


def _entries(where: str, v: Any) -> list[tuple[str, Mapping]]:
    """The ``{num, den}`` entries of an entry or a vehicle table (with its coupling)."""
    if isinstance(v, Mapping) and "num" in v:
        return [("", v)]
    if isinstance(v, Mapping) and any(a in v for a in ("x", "y", "z")):
        out = [(a, v[a]) for a in ("x", "y", "z") if a in v]
        out += [(f"coupling.{k}", e) for k, e in dict(v.get("coupling", {})).items()]
        return out
    raise InputError(where, "a {num, den} entry or a vehicle table with x, y, z", v)


def _wn_scale(num: list[float], den: list[float], k: float) -> tuple[list, list]:
    """``P(s / k)`` normalised: coefficient of ``s^i`` times ``k^(n - i)``."""
    n = len(den) - 1
    den2 = [c * k**j for j, c in enumerate(den)]
    off = n - (len(num) - 1)
    num2 = [c * k ** (off + j) for j, c in enumerate(num)]
    return num2, den2


def _transform(where: str, kind: str, arg: Any, base: Any) -> Any:
    if base is None:
        raise InputError(where, f"a value in the base scenario to apply {kind} to (missing)")
    if kind in ("times", "plus"):
        op = (lambda a, b: a * b) if kind == "times" else (lambda a, b: a + b)
        if isinstance(base, list):
            args = arg if isinstance(arg, list) else [arg] * len(base)
            if len(args) != len(base) or not all(_is_number(b) for b in base):
                raise InputError(where, f"a list of {len(args)} numbers to apply {kind} to", base)
            return [op(b, a) for b, a in zip(base, args, strict=True)]
        if not _is_number(base):
            raise InputError(where, f"a number to apply {kind} to", base)
        return op(base, arg)
    out = copy.deepcopy(base)
    for sub, e in _entries(where, base):
        num, den = _entry(f"{where}.{sub}" if sub else where, e)
        if kind == "wn_scale":
            num, den = _wn_scale(num, den, float(arg))
        else:  # extra_pole
            p = float(arg)
            num, den = [c * p for c in num], np.convolve(den, [1.0, p]).tolist()
        if not sub:
            out = {**out, "num": num, "den": den}
        elif sub.startswith("coupling."):
            out["coupling"][sub.split(".", 1)[1]] = {"num": num, "den": den}
        else:
            out[sub] = {"num": num, "den": den}
    return out


def _fresh(obj: Any) -> Any:
    """A deep copy that shares nothing, not even what the original shares with itself."""
    if isinstance(obj, Mapping):
        return {k: _fresh(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_fresh(v) for v in obj]
    return copy.deepcopy(obj)


def _truth_from_nominal(data: dict[str, Any], name: str) -> None:
    """Start ``truth.vehicles.NAME`` from a copy of the nominal ``vehicles.NAME`` if missing."""
    truth = data.get("truth", {})
    if not isinstance(truth, dict) or name in dict(truth.get("vehicles", {})):
        return
    nominal = _get(data, ["vehicles", name])
    if isinstance(nominal, Mapping) and "identify" not in nominal:
        data.setdefault("truth", {}).setdefault("vehicles", {})[name] = _fresh(nominal)


def apply_overrides(data: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """A deep copy of the scenario ``data`` with concrete ``overrides`` applied in order.

    Values are literals or transforms with concrete arguments (see :func:`resolve`).
    """
    out = _fresh(data)
    for key, value in overrides.items():
        parts = split_key(key)
        if parts[:2] == ["truth", "vehicles"] and len(parts) > 3:
            _truth_from_nominal(out, str(parts[2]))
        kind = _one_key(value, TRANSFORMS)
        if kind is not None:
            new = _transform(key, kind, value[kind], base_value(out, key))
        else:
            new = _fresh(value)
        node, last = _walk(out, parts, key, create=True)
        node[last] = new
    return out
