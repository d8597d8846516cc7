"""The feasibility guarantee: a returned shift never exceeds a bound, with zero tolerance.

A solver stops at a tolerance. Every QP of this package is solved with its bounds
tightened by a relative ``1e-9``; the result is then checked exactly (zero tolerance,
on the numbers :func:`pmol.limits.problem.quantities` computes, or the predicted
outputs). If a violation remains, a QP with tighter bounds gives a strictly feasible
point ``s1`` and the result ``s0`` is moved towards it along the segment between them,
just far enough: every bounded quantity is affine in the shift, so on the segment it
is ``(1 - lam) q0 + lam q1`` and the smallest ``lam`` that meets every bound is
computed in closed form (per axis where every quantity of an axis depends on that
axis alone, one ``lam`` otherwise), then confirmed on the exact evaluation.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["Check", "REPAIR_MARGINS", "MARGIN", "repair"]

MARGIN = 1e-9
"""Relative tightening of every bound in the main QP."""

REPAIR_MARGIN = 1e-6
"""Smallest relative tightening of a repair QP."""

REPAIR_MARGINS = (1e-3, 1e-2, 1e-1)
"""Further tightenings tried, in order, when a repair QP's result still breaks a bound."""


@dataclass
class Check:
    """The exact test of a candidate shift ``s`` ``(L, na)``.

    Attributes
    ----------
    evaluate
        ``s -> {name: values (L, ch)}``: every bounded quantity.
    bounds
        ``{name: (lo, hi)}``, each broadcastable to the values.
    per_axis
        Whether column ``j`` of every quantity depends on axis ``j`` of ``s`` alone (so the
        repair may move each axis by its own amount).
    """

    evaluate: Callable[[NDArray], dict[str, NDArray]]
    bounds: Mapping[str, tuple[NDArray, NDArray]]
    per_axis: bool = True
    na: int = 3
    scales: dict[str, NDArray] = field(default_factory=dict)

    def holds(self, q: Mapping[str, NDArray]) -> NDArray:
        """Per axis (or one flag broadcast to every axis): every bound holds exactly."""
        ok = np.ones(self.na if self.per_axis else 1, dtype=bool)
        for name, (lo, hi) in self.bounds.items():
            v = q[name]
            if not v.shape[0]:
                continue
            good = np.all((v >= lo) & (v <= hi), axis=0)
            ok &= good if self.per_axis else np.all(good)
        return np.broadcast_to(ok, (self.na,)).copy()

    def excess(self, q: Mapping[str, NDArray]) -> float:
        """Largest violation relative to the bound's size (<= 0 where every bound holds)."""
        worst = -np.inf
        for name, (lo, hi) in self.bounds.items():
            v = q[name]
            if not v.shape[0]:
                continue
            scale = self._scale(name, lo, hi)
            worst = max(worst, float(np.max(np.maximum(v - hi, lo - v) / scale)))
        return worst

    def _scale(self, name: str, lo: NDArray, hi: NDArray) -> NDArray:
        if name not in self.scales:
            size = np.maximum(
                np.abs(np.where(np.isfinite(lo), lo, 0.0)),
                np.abs(np.where(np.isfinite(hi), hi, 0.0)),
            )
            self.scales[name] = np.where(size > 0, size, 1.0)
        return self.scales[name]

    def factor(self, q0: Mapping[str, NDArray], q1: Mapping[str, NDArray]) -> NDArray:
        """Smallest ``lam`` (per axis, or common) with ``(1 - lam) q0 + lam q1`` within bounds.

        ``q1`` meets every bound; the quantities are affine in the shift.
        """
        lam = np.zeros(self.na)
        for name, (lo, hi) in self.bounds.items():
            a, b = q0[name], q1[name]
            if not a.shape[0]:
                continue
            with np.errstate(divide="ignore", invalid="ignore"):
                up = np.where(a > hi, (a - hi) / (a - b), 0.0)
                dn = np.where(a < lo, (lo - a) / (b - a), 0.0)
            need = np.max(np.maximum(up, dn), axis=0)
            lam = np.maximum(lam, need if self.per_axis else np.max(need))
        return np.clip(np.nan_to_num(lam, nan=1.0), 0.0, 1.0)


def _toward(check: Check, s0: NDArray, q0: dict, s1: NDArray, q1: dict) -> NDArray:
    """The point on ``[s0, s1]`` nearest ``s0`` (per axis where allowed) that meets every bound."""
    lam = check.factor(q0, q1)
    for _ in range(60):
        s = (1.0 - lam[None, :]) * s0 + lam[None, :] * s1
        ok = check.holds(check.evaluate(s))
        if np.all(ok):
            return s
        # rounding: step a little further towards s1 where a bound still fails
        lam = np.minimum(np.where(ok, lam, lam + 0.5 * (1.0 - lam) + 1e-16), 1.0)
    return s1  # pragma: no cover - lam reaches 1, where s1 holds


@dataclass
class Repaired:
    """The outcome of :func:`repair`: the shift (``None``: no strictly feasible point found)."""

    shift: NDArray | None
    excess: float
    infeasible: bool = False  # a tighter QP was infeasible (the bounds leave no room)
    solves: list = field(default_factory=list)


def repair(
    check: Check,
    s0: NDArray,
    tighter: Callable[[float], tuple[NDArray | None, object]],
    extra: Iterable[NDArray] = (),
) -> Repaired:
    """Move ``s0`` towards a strictly feasible point until every bound holds exactly.

    Parameters
    ----------
    check
        The exact test.
    s0
        The solver's shift, which breaks some bound.
    tighter
        ``margin -> (shift or None, solver result)``: the QP with every bound tightened
        by ``margin`` (relative); ``shift`` is ``None`` where that QP had no solution
        (the result's ``status`` says whether it was infeasible).
    extra
        Further candidates known to be feasible (e.g. the route itself), tried last.
    """
    q0 = check.evaluate(s0)
    viol = check.excess(q0)
    out = Repaired(None, viol)
    margins = (max(REPAIR_MARGIN, min(10.0 * max(viol, 0.0), 1e-3)), *REPAIR_MARGINS)
    candidates: list = [lambda m=m: tighter(m) for m in margins]
    candidates += [lambda s=s: (s, None) for s in extra]
    for i, make in enumerate(candidates):
        if out.infeasible and i < len(margins):
            continue  # tighter still is infeasible too: only the extra candidates are left
        s1, res = make()
        if res is not None:
            out.solves.append(res)
            if s1 is None and "infeasible" in str(getattr(res, "status", "")):
                out.infeasible = True
        if s1 is None:
            continue
        q1 = check.evaluate(s1)
        if not np.all(check.holds(q1)):
            continue
        out.shift = _toward(check, s0, q0, s1, q1)
        return out
    return out
