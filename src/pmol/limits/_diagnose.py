"""Whether the limits can hold at all, decided before any QP, and what would make them hold.

The limits constrain the commanded setpoint ``c`` of each axis on its own:
``|c[t] - r[t]| <= max_shift``, ``|c[t] - c[t-1]| <= max_speed dt``,
``|c[t] - 2 c[t-1] + c[t-2]| <= max_accel dt^2`` with ``c[-1] = c[-2] = start``.
With ``max_shift`` alone (``c = r``) or without it (``c = start``) they always hold;
together they can exclude every setpoint. Per axis, from cheap to exact:

1. **The route itself.** Where the route (from rest at ``start``) keeps the speed and
   acceleration limits, ``c = r`` holds: nothing else is needed (O(N)).
2. **Closed forms, before the QP.** The set of ``c[t]`` reachable under the shift and
   speed limits is an interval, so they hold together iff, for all ``j < k``,
   ``|r_k - r_j| - (k - j) v dt <= 2 a`` and ``|r_k - start| - (k + 1) v dt <= a``;
   the smallest feasible ``max_shift`` is the largest left side (O(N) with running
   extrema), the first sample without a reachable setpoint follows from the interval
   recursion, and the smallest ``max_speed`` by bisection on that test: exact without an
   acceleration limit. With one, every three samples ``j, j + h, j + 2h`` give the
   necessary condition ``|r_{j+2h} - 2 r_{j+h} + r_j| <= 4 a + max_accel (h dt)^2``
   (the second difference over ``h`` is a sum of ``h^2`` one-sample ones; samples
   before the flight are pinned at ``start``), checked for ``h`` on a geometric grid.
   These certify infeasibility in O(N log N) and are all that runs before the QP.
3. **LPs on windows, for the answer.** Around every stretch where the route breaks a
   limit, a window with a margin is solved as an LP (HiGHS): *pinned* (the setpoint
   equals the route at the window's ends, so that following the route outside
   completes it: a certificate of feasibility) and *free* (nothing outside: a
   relaxation, so infeasible means infeasible); undecided windows are widened. This
   decides what the closed forms leave open when a QP reports no solution, finds the
   first sample without a setpoint, and the smallest feasible value of each limit (an
   LP with the limit as a variable: the largest pinned optimum over the windows is
   feasible, the largest free one a lower bound; both are reported when they differ).

:func:`check_limits` raises :class:`LimitsInfeasibleError` (an
:class:`~pmol.errors.InputError` naming the scenario field, e.g. ``limits.max_shift``)
with the smallest feasible value of each limit, one limit at a time.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError
from pmol.limits._feasible import (
    certificate,
    decide,
    first_sample,
    margin,
    route_breaks,
    smallest_limits,
)
from pmol.limits._problem import UNIT, setpoint_quantities
from pmol.validate import AXES


class LimitsInfeasibleError(InputError):
    """No commanded setpoint meets the limits on some axis.

    Attributes
    ----------
    limit
        The limit that cannot hold (``"max_shift"``): the setpoint cannot stay within it
        of the route while keeping the others.
    axis, sample
        The axis and the first sample (from 0) where no setpoint is left.
    conflicts
        The limits it conflicts with there (``"max_speed = 1.5 m/s"``, ...).
    needed
        The smallest ``max_shift`` (m) with which the axis is feasible (others unchanged).
    smallest
        ``{limit: value or None}``: the smallest feasible value of each given limit, one at
        a time (``None``: no value of that limit alone makes it feasible).
    """

    def __init__(
        self,
        limit: str,
        value: float,
        axis: str,
        sample: int,
        dt: float,
        conflicts: tuple[str, ...],
        hint: str,
        needed: float | None,
        smallest: Mapping[str, float | None] | None = None,
    ):
        self.limit = limit
        self.axis = axis
        self.sample = sample
        self.conflicts = conflicts
        self.needed = needed
        self.smallest = dict(smallest or {})
        with_ = " and ".join(conflicts)
        super().__init__(
            f"limits.{limit}",
            f"a value that axis {axis} can keep from sample {sample} (t = {sample * dt:.6g} s) "
            f"on together with {with_}",
            value,
            hint=hint,
        )


def _fmt(value: float, unit: str) -> str:
    """``value`` rounded up to 4 significant digits (so that the value shown is feasible)."""
    if value <= 0:
        return f"0 {unit}"
    e = math.floor(math.log10(value)) - 3
    up = math.ceil(value / 10.0**e - 1e-6) * 10.0**e  # not raised by the value's rounding
    return f"{up:.4g} {unit}"


def check_limits(
    ref: NDArray,
    limits: Mapping[str, float],
    dt: float,
    start: NDArray | None = None,
    *,
    exact: bool = False,
) -> None:
    """Raise :class:`LimitsInfeasibleError` if no commanded setpoint meets the limits.

    Parameters
    ----------
    ref
        Route ``(N, k)`` (m).
    limits
        The given limits (``{"max_shift": ..., "max_speed": ..., "max_accel": ...}``).
    dt
        Sample period (s).
    start
        The setpoint before the flight (default ``ref[0]``).
    exact
        ``False``: the closed forms only (module doc, 2.: fast, and what they find is
        infeasible for certain; a QP decides the rest). ``True``: decided exactly by the
        window LPs (3.), as after a QP found no solution.
    """
    ref = np.asarray(ref, dtype=float)
    start = ref[0] if start is None else np.asarray(start, dtype=float)
    if "max_shift" not in limits or len(limits) == 1:
        return  # c = start (no shift limit) or c = r (only the shift limit) holds
    found = []
    for ax in range(ref.shape[1]):
        r, r0 = ref[:, ax], float(start[ax])
        if not route_breaks(r, r0, limits, dt).any():
            continue
        if exact:
            ok, wins = decide(r, r0, limits, dt)
            if not ok:
                found.append((ax, wins))
            continue
        t = certificate(r, r0, limits, dt)
        if t is not None:
            m = margin(limits, dt)
            found.append((ax, [(max(0, t - 4 * m), min(r.size, t + 1))]))
    if not found:
        return
    firsts = [(first_sample(ref[:, ax], float(start[ax]), limits, dt, w), ax) for ax, w in found]
    sample, ax = min(firsts)
    r, r0 = ref[:, ax], float(start[ax])
    conflicts = _conflicts(r, r0, limits, dt)
    smallest = smallest_limits(r, r0, limits, dt, dict(found)[ax])
    q = setpoint_quantities(ref[:, [ax]], np.zeros((r.size, 1)), dt, [r0])
    speed, accel = abs(q["max_speed"][sample, 0]), abs(q["max_accel"][sample, 0])
    accel = 0.0 if accel < 1e-9 * limits.get("max_accel", 1.0) else accel  # rounding of a ramp
    hint = (
        f"the route there moves at {speed:.4g} m/s and accelerates at {accel:.4g} m/s^2; "
        "smallest feasible values, one at a time: "
    )
    parts = []
    for name in ("max_shift", "max_speed", "max_accel"):
        if name not in smallest:
            continue
        lo, hi = smallest[name]
        if hi is None and lo is None:
            parts.append(f"no limits.{name} alone suffices")
        elif hi is None:
            parts.append(f"limits.{name} at least {lo:.4g} {UNIT[name]}")
        elif hi > lo * (1 + 1e-6) + 1e-12:
            parts.append(f"limits.{name} between {lo:.4g} and {_fmt(hi, UNIT[name])}")
        else:
            parts.append(f"limits.{name} >= {_fmt(hi, UNIT[name])}")
    hint += ", ".join(parts)
    others = sorted({AXES[a] for a, _ in found} - {AXES[ax]})
    if others:
        hint += f"; {'axes' if len(others) > 1 else 'axis'} {' and '.join(others)} "
        hint += f"{'are' if len(others) > 1 else 'is'} infeasible too"
    needed = smallest.get("max_shift", (None, None))[1]
    raise LimitsInfeasibleError(
        "max_shift",
        limits["max_shift"],
        AXES[ax],
        sample,
        dt,
        conflicts,
        hint,
        needed,
        {k: v[1] for k, v in smallest.items()},
    )


def _conflicts(r: NDArray, r0: float, limits: Mapping[str, float], dt: float) -> tuple[str, ...]:
    """The speed/acceleration limits without which the axis would be feasible."""
    names = [n for n in ("max_speed", "max_accel") if n in limits]
    if len(names) > 1:
        a = limits["max_shift"]
        alone = [n for n in names if not decide(r, r0, {"max_shift": a, n: limits[n]}, dt)[0]]
        names = alone or names
    return tuple(f"{n} = {limits[n]:g} {UNIT[n]}" for n in names)
