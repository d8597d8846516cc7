"""One continuous-time entry ``num(s) / den(s)`` of a vehicle's closed loop, and its checks.

An entry is read from ``{num = [...], den = [...]}`` (coefficients, highest power of
``s`` first) and must be a strictly proper, stable loop; :func:`check_entry` checks
that its zero-order-hold model at a sample period is finite and stable and, for a
diagonal entry, that its DC gain is about 1 m/m. :class:`~pmol.models.VehicleModel`
assembles the 3 x 3 closed loop from these entries.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from pmol.errors import InputError, ModelError
from pmol.lti import zoh_matrices
from pmol.validate import only_keys

#: range of the DC gain of a diagonal entry (position per position setpoint, m/m): about
#: 1 for a position loop (the range identification accepts, :mod:`pmol.identification`);
#: outside it the units are not SI or the loop does not hold position
DC_GAIN_RANGE = (0.5, 2.0)
#: highest order of one entry
MAX_ORDER = 20


def _coeffs(where: str, value: Any) -> NDArray[np.float64]:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, (list, tuple, np.ndarray)) or len(value) == 0:
        raise InputError(where, "a non-empty list of numbers (highest power first)", value)
    if any(isinstance(v, (bool, str)) for v in value):
        raise InputError(where, "a list of numbers", value)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise InputError(where, "a list of numbers", value) from None
    if arr.ndim != 1 or not np.all(np.isfinite(arr)):
        raise InputError(where, "a flat list of finite numbers", value)
    return arr


def check_entry(e: TransferEntry, dt: float, *, diagonal: bool) -> None:
    """An entry whose ZOH model at ``dt`` is finite and stable, with a sane DC gain."""
    found = {"num": list(e.num), "den": list(e.den)}
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy's BadCoefficients: judged below
        try:
            a, b, c, _ = signal.tf2ss(e.num, e.den)
            ad, bd = zoh_matrices(a, b, dt)
            finite = all(np.all(np.isfinite(m)) for m in (a, b, c, ad, bd))
        except (ValueError, np.linalg.LinAlgError, OverflowError):
            finite = False
        if not finite:
            raise InputError(
                e.where, f"coefficients whose model at dt = {dt:g} s is finite (SI units)", found
            )
        radius = np.abs(np.linalg.eigvals(ad)).max() if ad.size else 0.0
        if not radius < 1.0 - 1e-12:
            raise ModelError(
                f"{e.where}: unstable closed loop at dt = {dt:g} s (a discrete pole of radius "
                f"{radius:.15g}; the poles are too close to the imaginary axis)"
            )
    gain = abs(e.dcgain()) if e.den[-1] != 0 else math.inf
    lo, hi = DC_GAIN_RANGE
    if diagonal and not lo <= gain <= hi:
        raise InputError(
            e.where,
            f"a DC gain between {lo:g} and {hi:g} (position per setpoint, about 1 m/m)",
            gain,
        )


@dataclass(frozen=True)
class TransferEntry:
    """One continuous-time entry ``num(s) / den(s)`` of a closed loop.

    Parameters
    ----------
    num, den
        Coefficients, highest power of ``s`` first.
    where
        Name used in error messages, e.g. ``"vehicles.A.x"``.
    """

    num: tuple[float, ...]
    den: tuple[float, ...]
    where: str = "entry"

    @classmethod
    def parse(cls, where: str, table: Any) -> TransferEntry:
        """Read ``{num = [...], den = [...]}`` and validate it."""
        if isinstance(table, TransferEntry):
            return table
        if not isinstance(table, Mapping):
            raise InputError(where, "a table {num = [...], den = [...]}", table)
        for key in ("num", "den"):
            if key not in table:
                raise InputError(f"{where}.{key}", "a list of coefficients (missing)", None)
        only_keys(where, table, ("num", "den"))
        num = np.trim_zeros(_coeffs(f"{where}.num", table["num"]), "f")
        den = _coeffs(f"{where}.den", table["den"])
        if den.size > MAX_ORDER + 1:
            raise InputError(
                f"{where}.den",
                f"at most {MAX_ORDER + 1} coefficients (order <= {MAX_ORDER})",
                f"{den.size} coefficients",
            )
        if den[0] == 0:
            raise InputError(f"{where}.den", "a non-zero leading coefficient", den.tolist())
        if num.size == 0:
            raise InputError(f"{where}.num", "a non-zero numerator", table["num"])
        if num.size >= den.size:
            raise ModelError(
                f"{where}: improper or biproper model (numerator degree {num.size - 1} >= "
                f"denominator degree {den.size - 1}); a closed loop from position setpoint to "
                "position must be strictly proper"
            )
        poles = np.roots(den)
        if np.any(poles.real >= 0):
            raise ModelError(
                f"{where}: unstable closed loop, poles {np.round(poles, 6).tolist()} "
                "(every pole needs a negative real part)"
            )
        return cls(tuple(num.tolist()), tuple(den.tolist()), where)

    def dcgain(self) -> float:
        """Gain at ``s = 0``."""
        return self.num[-1] / self.den[-1]

    def to_table(self) -> dict[str, list[float]]:
        """``{"num": [...], "den": [...]}`` for a TOML file."""
        return {"num": list(self.num), "den": list(self.den)}
