"""The ``[vehicles.NAME]`` table of a scenario or model file, read into entries.

The table holds one ``{num, den}`` entry per axis (``x``, ``y``, ``z``) and optional
coupling entries named ``"<input><output>"`` (``"zy"``: z setpoint to y position,
the entry ``P[y, z]``). An axis listed under ``identification.not_identified`` is
*missing*: it has no entry and gets a placeholder loop (:func:`placeholder_entry`).
``identification.AXIS.band_hz`` is the band where an identified model is trusted.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pmol.errors import InputError
from pmol.models.entry import TransferEntry, check_entry
from pmol.validate import AXES, only_keys, sample_period

__all__ = [
    "AXIS_INDEX",
    "PLACEHOLDER_RAD_S",
    "TABLE_KEYS",
    "band_of",
    "missing_axes_of",
    "parse_entries",
    "placeholder_entry",
]

#: axis name -> index (x 0, y 1, z 2)
AXIS_INDEX = {a: i for i, a in enumerate(AXES)}
#: the keys of a ``[vehicles.NAME]`` table (``identification``: metadata written by
#: ``pmol identify``; ``identify``: see the scenario format)
TABLE_KEYS = ("x", "y", "z", "coupling", "identification", "identify", "description")
#: bandwidth (rad/s) of the placeholder loop of a missing axis: any stable, minimum-phase,
#: decoupled loop works, since its axis is never learned on
PLACEHOLDER_RAD_S = 10.0


def placeholder_entry(where: str) -> TransferEntry:
    """The loop of a missing axis: a unit-gain first-order lag at :data:`PLACEHOLDER_RAD_S`."""
    return TransferEntry((PLACEHOLDER_RAD_S,), (1.0, PLACEHOLDER_RAD_S), where)


def band_of(where: str, table: Mapping[str, Any]) -> dict[str, tuple[float, float]]:
    """The trusted band (Hz) per axis of an identified model: ``identification.AXIS.band_hz``.

    ``pmol identify`` writes it per axis; ``identification.band_hz = {axis = [lo, hi]}``
    is read too.
    """
    ident = table.get("identification", {})
    if not isinstance(ident, Mapping):
        return {}
    found: dict[str, tuple[str, Any]] = {}
    flat = ident.get("band_hz", {})
    if isinstance(flat, Mapping):
        found.update({ax: (f"identification.band_hz.{ax}", v) for ax, v in flat.items()})
    for ax in AXES:
        sub = ident.get(ax)
        if isinstance(sub, Mapping) and "band_hz" in sub:
            found[ax] = (f"identification.{ax}.band_hz", sub["band_hz"])
    out = {}
    for ax, (field, v) in found.items():
        ok = (
            ax in AXES
            and isinstance(v, (list, tuple))
            and len(v) == 2
            and all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in v)
            and 0 <= v[0] < v[1]
        )
        if not ok:
            raise InputError(f"{where}.{field}", "[low, high] in Hz, 0 <= low < high", v)
        out[ax] = (float(v[0]), float(v[1]))
    return out


def missing_axes_of(where: str, table: Mapping[str, Any]) -> tuple[str, ...]:
    """Axes a model table declares as not identified (``identification.not_identified``).

    ``not_identified`` may be a list of axis names or a table ``axis = "reason"``.
    """
    ident = table.get("identification", {})
    if not isinstance(ident, Mapping) or "not_identified" not in ident:
        return ()
    value = ident["not_identified"]
    names = list(value) if isinstance(value, (list, tuple, Mapping)) else None
    if names is None or any(n not in AXES for n in names) or len(set(names)) != len(names):
        raise InputError(
            f"{where}.identification.not_identified",
            'a list of distinct axis names among "x", "y", "z" (or a table axis = "reason")',
            value,
        )
    return tuple(a for a in AXES if a in names)


def parse_entries(
    where: str, table: Mapping[str, Any], dt: float
) -> tuple[dict[tuple[int, int], TransferEntry], tuple[str, ...], float]:
    """Read and check a ``[vehicles.NAME]`` table.

    Parameters
    ----------
    where
        The table's field name in error messages, e.g. ``"vehicles.A"``.
    table
        The table (see the module doc).
    dt
        Sample period (s) at which every entry's zero-order-hold model is checked.

    Returns
    -------
    entries : dict
        Entries keyed by ``(output, input)`` axis indices.
    missing : tuple of str
        The axes listed as not identified.
    dt : float
        The checked sample period (s).
    """
    if not isinstance(table, Mapping):
        raise InputError(where, "a table with x, y, z entries", table)
    dt = sample_period("dt", dt)
    only_keys(where, table, TABLE_KEYS)
    if not isinstance(table.get("description", ""), str):
        raise InputError(f"{where}.description", "a string", table["description"])
    if not isinstance(table.get("identification", {}), Mapping):
        raise InputError(f"{where}.identification", "a table", table["identification"])
    entries: dict[tuple[int, int], TransferEntry] = {}
    missing = missing_axes_of(where, table)
    for i, ax in enumerate(AXES):
        if ax in missing:
            if ax in table:
                raise InputError(
                    f"{where}.{ax}",
                    "no entry for an axis listed in identification.not_identified",
                    table[ax],
                )
            continue
        if ax not in table:
            raise InputError(
                f"{where}.{ax}",
                "a table {num = [...], den = [...]} (missing)",
                hint="or list the axis in identification.not_identified",
            )
        entries[(i, i)] = TransferEntry.parse(f"{where}.{ax}", table[ax])
    coupling = table.get("coupling", {})
    if not isinstance(coupling, Mapping):
        raise InputError(f"{where}.coupling", "a table of entries like zy = {num, den}", coupling)
    for key, val in coupling.items():
        if len(key) != 2 or key[0] not in AXES or key[1] not in AXES or key[0] == key[1]:
            raise InputError(
                f"{where}.coupling.{key}",
                "a name '<input><output>' of two different axes, e.g. 'zy'",
                key,
            )
        j, i = AXIS_INDEX[key[0]], AXIS_INDEX[key[1]]
        entries[(i, j)] = TransferEntry.parse(f"{where}.coupling.{key}", val)
    for (i, j), e in entries.items():
        check_entry(e, dt, diagonal=i == j)
    return entries, missing, dt
