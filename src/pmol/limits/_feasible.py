"""The set of setpoints the limits alone allow, per axis: closed forms and LPs on windows.

Used by :mod:`pmol.limits` (see its docstring for the method). Every function
works on one axis: the route ``r`` ``(N,)``, the setpoint before the flight ``r0``, the
limits ``{"max_shift": a, "max_speed": v, "max_accel": A}`` (``max_shift`` and at least
one other given) and the sample period ``dt``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import sparse

from pmol.limits._problem import ORDER, setpoint_quantities

# -- closed forms (certificates of infeasibility) ---------------------------------------------


def _shift_needed_speed(r: NDArray, r0: float, V: float) -> float:
    """Smallest ``a`` with which ``|c - r| <= a``, ``|dc| <= V`` (per sample) hold (exact)."""
    k = np.arange(r.size)
    g, h = r - k * V, r + k * V
    pair = max(np.max(g - np.minimum.accumulate(g)), np.max(np.maximum.accumulate(h) - h)) / 2
    first = np.max(np.abs(r - r0) - (k + 1) * V)
    return float(max(pair, first, 0.0))


def _first_unreachable(r: NDArray, r0: float, a: float, V: float) -> int | None:
    """First sample where the interval of ``c[t]`` reachable under shift and speed is empty."""
    k = np.arange(r.size)
    lo = np.maximum(r0 - (k + 1) * V, np.maximum.accumulate(r + k * V) - a - k * V)
    hi = np.minimum(r0 + (k + 1) * V, np.minimum.accumulate(r - k * V) + a + k * V)
    bad = np.flatnonzero(lo > hi)
    return int(bad[0]) if bad.size else None


def _speed_needed(r: NDArray, r0: float, a: float, dt: float) -> float:
    """Smallest ``max_speed`` (m/s) with which shift and speed limits hold (bisection)."""
    ext = np.concatenate([[r0], r])
    hi = float(np.max(np.abs(np.diff(ext)))) / dt  # c = r keeps this speed
    lo = 0.0
    if _shift_needed_speed(r, r0, 0.0) <= a:
        return 0.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if _shift_needed_speed(r, r0, mid * dt) <= a:
            hi = mid
        else:
            lo = mid
        if hi - lo <= 1e-12 * hi:
            break
    return hi


def _triangle_sample(r: NDArray, r0: float, a: float, A: float) -> int | None:
    """First sample ``j + 2h`` where ``|r_{j+2h} - 2 r_{j+h} + r_j| > 4 a + A h^2`` (per sample).

    ``A = max_accel dt^2``; samples before the flight are the start point, pinned (no
    ``a``). ``h`` runs over 1..32, then a geometric grid up to where ``A h^2`` exceeds
    every possible second difference. ``None``: no certificate of infeasibility.
    """
    N = r.size
    span = float(np.max(np.abs(r - r0))) if N else 0.0
    h_max = min(N, int(math.ceil(math.sqrt(4.0 * (span + a) / A))) + 1)
    hs = list(range(1, min(h_max, 32) + 1))
    while hs[-1] < h_max:
        hs.append(min(h_max, int(hs[-1] * 1.15) + 1))
    pad = 2 * hs[-1]
    ext = np.concatenate([np.full(pad, r0), r])
    slack = np.concatenate([np.zeros(pad), np.full(N, a)])
    first = None
    for h in hs:
        k = np.arange(pad, pad + N)  # the last of the three samples is in the flight
        j, m = k - 2 * h, k - h
        lhs = np.abs(ext[k] - 2.0 * ext[m] + ext[j]) - (slack[k] + 2.0 * slack[m] + slack[j])
        bad = np.flatnonzero(lhs > A * h * h * (1.0 + 1e-9) + 1e-12 * (span + a))
        if bad.size and (first is None or bad[0] < first):
            first = int(bad[0])
    return first


def certificate(r: NDArray, r0: float, limits: Mapping[str, float], dt: float) -> int | None:
    """A sample by which the closed forms (module doc, 2.) prove the axis infeasible, or None."""
    a = limits["max_shift"]
    found = []
    if "max_speed" in limits:
        V = limits["max_speed"] * dt
        if _shift_needed_speed(r, r0, V) > a:
            found.append(_first_unreachable(r, r0, a, V))
    if "max_accel" in limits:
        t = _triangle_sample(r, r0, a, limits["max_accel"] * dt**2)
        if t is not None:
            found.append(t)
    found = [t for t in found if t is not None]
    return min(found) if found else None


# -- LPs on windows ---------------------------------------------------------------------------


def _window_lp(
    r: NDArray,
    r0: float,
    w0: int,
    w1: int,
    limits: Mapping[str, float],
    dt: float,
    pinned: bool,
    free: str | None = None,
) -> float | None:
    """The LP of one window ``[w0, w1)`` of an axis: ``None`` if infeasible.

    Without ``free``: feasibility, returns 0.0 if feasible. With ``free`` (a limit name):
    that limit is a variable, minimised; returns its smallest value.
    ``pinned``: the setpoint equals the route before and at the end of the window (where
    the window does not reach the flight's start or end); otherwise nothing outside the
    window constrains it (a relaxation), except the real start.
    """
    N = r.size
    K = w1 - w0
    rw = r[w0:w1]
    ext = np.concatenate([[r0, r0], r])  # ext[i + 2] = r[i], before the flight: at rest
    entry = w0 == 0 or pinned
    before = ext[w0 : w0 + 2]  # c[w0-2], c[w0-1] when the entry is fixed
    nv = K + (free is not None)
    rows, lo_r, hi_r, theta_cols = [], [], [], []
    for name in ("max_speed", "max_accel"):
        if name not in limits:
            continue
        o = ORDER[name]
        D = sparse.identity(K, format="csr")
        for _ in range(o):
            D = D @ (sparse.identity(K) - sparse.eye(K, k=-1))
        D = sparse.csr_matrix(D)
        known = np.zeros(K)
        if o == 1:
            known[0] = -before[1]
        else:
            known[0] = -2.0 * before[1] + before[0]
            if K > 1:
                known[1] = before[1]
        first = 0 if entry else o
        D, known = D[first:], known[first:]
        bound = limits[name] * dt**o
        if free == name:
            col = np.full((D.shape[0], 1), -(dt**o))
            rows += [sparse.hstack([D, col]), sparse.hstack([-D, col])]
            lo_r += [np.full(D.shape[0], -np.inf)] * 2
            hi_r += [-known, known]
            theta_cols.append(name)
        else:
            if free is not None:
                D = sparse.hstack([D, sparse.csr_matrix((D.shape[0], 1))])
            rows.append(D)
            lo_r.append(-bound - known)
            hi_r.append(bound - known)
    a = limits["max_shift"]
    lb = np.concatenate([rw - a, [0.0]]) if free is not None else rw - a
    ub = np.concatenate([rw + a, [np.inf]]) if free is not None else rw + a
    if free == "max_shift":
        eye = sparse.identity(K, format="csr")
        col = -np.ones((K, 1))
        rows += [sparse.hstack([eye, col]), sparse.hstack([-eye, col])]
        lo_r += [np.full(K, -np.inf)] * 2
        hi_r += [rw, -rw]
        lb[:K], ub[:K] = -np.inf, np.inf
    if pinned and w1 < N:  # end on the route: following it afterwards keeps every limit
        for i in (K - 2, K - 1):
            if i >= 0:
                lb[i] = ub[i] = rw[i]
    if not rows:
        return 0.0
    A = sparse.vstack(rows, format="csr")
    lo_r, hi_r = np.concatenate(lo_r), np.concatenate(hi_r)
    A_ub = sparse.vstack([A, -A], format="csr")
    b_ub = np.concatenate([hi_r, -lo_r])
    keep = np.isfinite(b_ub)
    cost = np.zeros(nv)
    if free is not None:
        cost[-1] = 1.0
    x = solve_lp(cost, A_ub[keep], b_ub[keep], (lb, ub))
    if x is None:
        return None
    if free is None:
        return 0.0
    return float(x[-1])


def margin(limits: Mapping[str, float], dt: float) -> int:
    """Initial half-width (samples) of a window around a stretch where the route breaks a limit."""
    a = limits["max_shift"]
    v = limits.get("max_speed", math.inf)
    A = limits.get("max_accel", math.inf)
    t = 0.0
    if math.isfinite(A):
        t += 2.0 * math.sqrt(4.0 * a / A)
        if math.isfinite(v):
            t += 4.0 * v / A
    if math.isfinite(v):
        t += 4.0 * a / v
    return int(min(max(20, math.ceil(t / dt) + 10), 10**7))


def _windows(bad: NDArray, width: int, N: int) -> list[tuple[int, int]]:
    """Merged ``[w0, w1)`` covering every bad sample with ``width`` samples on both sides."""
    idx = np.flatnonzero(bad)
    out: list[tuple[int, int]] = []
    for i in idx:
        w0, w1 = max(0, i - width), min(N, i + width + 1)
        if out and w0 <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], w1))
        else:
            out.append((w0, w1))
    return out


def route_breaks(r: NDArray, r0: float, limits: Mapping[str, float], dt: float) -> NDArray:
    q = setpoint_quantities(r[:, None], np.zeros((r.size, 1)), dt, [r0])
    bad = np.zeros(r.size, dtype=bool)
    for name in ("max_speed", "max_accel"):
        if name in limits:
            bad |= np.abs(q[name][:, 0]) > limits[name]
    return bad


_TILE = 2000  # samples per relaxed (free) LP tile: a quick certificate of infeasibility
_EXACT = 4000  # the most samples solved as LPs for an exact smallest value (HiGHS: ~0.1 s each)
_BUDGET = 0.2  # s per limit spent on relaxed tiles for a lower bound beyond that


def _tiles(w0: int, w1: int) -> list[tuple[int, int]]:
    """Overlapping sub-windows of at most ``_TILE`` samples covering ``[w0, w1)``."""
    if w1 - w0 <= _TILE:
        return [(w0, w1)]
    out, s = [], w0
    while True:
        out.append((s, min(s + _TILE, w1)))
        if s + _TILE >= w1:
            return out
        s += _TILE // 2


def decide(
    r: NDArray, r0: float, limits: Mapping[str, float], dt: float
) -> tuple[bool, list[tuple[int, int]]]:
    """``(feasible, windows)`` of one axis.

    Windows: where infeasible, the (sub-)window whose relaxed LP has no solution; where
    feasible, the pinned windows that certify it.
    """
    N = r.size
    bad = route_breaks(r, r0, limits, dt)
    if not bad.any():
        return True, []
    if "max_speed" in limits:
        if _shift_needed_speed(r, r0, limits["max_speed"] * dt) > limits["max_shift"]:
            return False, [(0, N)]
        if "max_accel" not in limits:
            return True, []
    width = margin(limits, dt)
    while True:
        wins = _windows(bad, width, N)
        undecided = False
        for w0, w1 in wins:
            for t0, t1 in _tiles(w0, w1):  # relaxations first: cheap, and decisive if infeasible
                if _window_lp(r, r0, t0, t1, limits, dt, pinned=False) is None:
                    return False, [(t0, t1)]
            if _window_lp(r, r0, w0, w1, limits, dt, pinned=True) is not None:
                continue
            if w1 - w0 > _TILE and _window_lp(r, r0, w0, w1, limits, dt, pinned=False) is None:
                return False, [(w0, w1)]
            undecided = True
        if not undecided:
            return True, wins
        if wins == [(0, N)]:  # pragma: no cover - pinned and free coincide on the whole flight
            return True, wins
        width *= 2


def _trivial(r: NDArray, r0: float, limits: Mapping[str, float], dt: float, name: str):
    """A feasible value of one limit, the others unchanged, from a setpoint that needs no LP.

    ``max_shift``: hold still at the start point (any speed and acceleration). ``max_speed``
    and ``max_accel``: fly the route itself, where it keeps the other limit.
    """
    q = setpoint_quantities(r[:, None], np.zeros((r.size, 1)), dt, [r0])
    if name == "max_shift":
        return float(np.max(np.abs(r - r0)))
    other = "max_accel" if name == "max_speed" else "max_speed"
    if other in limits and np.max(np.abs(q[other])) > limits[other]:
        return None
    return float(np.max(np.abs(q[name])))


def _tile_bound(r, r0, limits, dt, name, wins, first) -> float | None:
    """A lower bound of the smallest ``name``: relaxed LPs on tiles, worst route stretches first.

    Tiles are taken while ``_BUDGET`` seconds last, starting with ``first`` (the window found
    infeasible); ``None`` if a tile admits no value at all.
    """
    q = setpoint_quantities(r[:, None], np.zeros((r.size, 1)), dt, [r0])
    badness = sum(np.abs(q[k][:, 0]) / limits[k] for k in ("max_speed", "max_accel") if k in limits)
    tiles = [t for w0, w1 in first for t in _tiles(w0, w1)]
    rest = [t for w0, w1 in wins for t in _tiles(w0, w1)]
    rest.sort(key=lambda t: -float(np.max(badness[t[0] : t[1]])))
    lo, t_end = 0.0, time.perf_counter() + _BUDGET
    for i, (t0, t1) in enumerate(tiles + rest):
        if i >= len(tiles) and time.perf_counter() > t_end:
            break
        v = _window_lp(r, r0, t0, t1, limits, dt, pinned=False, free=name)
        if v is None:
            return None
        lo = max(lo, v)
    return lo


def smallest_limits(
    r: NDArray,
    r0: float,
    limits: Mapping[str, float],
    dt: float,
    infeasible: list[tuple[int, int]] | None = None,
) -> dict[str, tuple[float | None, float | None]]:
    """Per given limit: ``(lower bound, feasible value)`` of its smallest feasible value.

    One limit at a time, the others unchanged. Exact (both equal) with shift and speed
    limits (closed form), or where pinned and free window LPs agree, or by one LP over the
    flight up to ``_EXACT`` samples; otherwise the lower bound comes from the infeasible
    window ``infeasible`` and the feasible value from pinned windows or a setpoint that needs
    no LP (:func:`_trivial`). ``(None, None)``: no value of that limit alone suffices.
    """
    out: dict[str, tuple[float | None, float | None]] = {}
    a = limits["max_shift"]
    if "max_accel" not in limits:  # exact closed forms
        need = _shift_needed_speed(r, r0, limits["max_speed"] * dt)
        vs = _speed_needed(r, r0, a, dt)
        return {"max_shift": (need, need), "max_speed": (vs, vs)}
    N = r.size
    wins = _windows(route_breaks(r, r0, limits, dt), margin(limits, dt), N)
    small = sum(w1 - w0 for w0, w1 in wins) <= _EXACT
    for name in limits:
        lo = hi = None
        if small:
            los = [
                _window_lp(r, r0, w0, w1, limits, dt, pinned=False, free=name) for w0, w1 in wins
            ]
            his = [_window_lp(r, r0, w0, w1, limits, dt, pinned=True, free=name) for w0, w1 in wins]
            if any(v is None for v in los):
                out[name] = (None, None)
                continue
            lo = max(los, default=0.0)
            hi = None if any(v is None for v in his) else max(his, default=0.0)
            if (hi is None or hi > lo * (1 + 1e-6) + 1e-12) and N <= _EXACT:
                exact = _window_lp(r, r0, 0, N, limits, dt, pinned=False, free=name)
                lo = hi = exact
                if exact is None:
                    out[name] = (None, None)
                    continue
        else:
            lo = _tile_bound(r, r0, limits, dt, name, wins, infeasible or [])
            if lo is None:
                out[name] = (None, None)
                continue
        triv = _trivial(r, r0, limits, dt, name)
        if triv is not None and (hi is None or triv < hi):
            hi = max(triv, lo)
        out[name] = (lo, hi)
    return out


def first_sample(r: NDArray, r0: float, limits: Mapping[str, float], dt: float, wins) -> int:
    """First sample by which no setpoint is left.

    Exact with shift and speed limits only (the interval recursion). With an acceleration
    limit: the first sample at which a window's free LP (a relaxation, bisected on its
    prefixes) already fails, so no setpoint meets the limits up to it.
    """
    a = limits["max_shift"]
    if "max_speed" in limits:
        t = _first_unreachable(r, r0, a, limits["max_speed"] * dt)
        if t is not None:
            if "max_accel" not in limits:
                return t
            wins = [(max(0, t - 4 * margin(limits, dt)), t + 1)]
    for w0, w1 in wins:
        if _window_lp(r, r0, w0, w1, limits, dt, pinned=False) is not None:
            continue
        lo, hi = w0, w1 - 1  # prefix [w0, lo) feasible, [w0, hi] infeasible
        while hi > lo:
            mid = (lo + hi) // 2
            if _window_lp(r, r0, w0, mid + 1, limits, dt, pinned=False) is not None:
                lo = mid + 1
            else:
                hi = mid
        return hi
    return wins[-1][1] - 1 if wins else 0  # pragma: no cover - infeasible axes only


def solve_lp(
    cost: NDArray,
    A_ub: Any,
    b_ub: NDArray,
    bounds: tuple[NDArray, NDArray],
    A_eq: Any = None,
    b_eq: NDArray | None = None,
    *,
    interior_first: bool = False,
) -> NDArray | None:
    """The one feasibility LP of the limits: ``min cost' x`` subject to ``A_ub x <= b_ub``,
    ``A_eq x = b_eq`` and ``lo <= x <= hi`` (``bounds = (lo, hi)``, infinite: open).

    Returns the solution, or ``None`` if the LP is infeasible (or no solver decides).
    HiGHS (scipy's dual simplex) solves it; with ``interior_first``, PIQP's sparse
    interior point is tried first (measured on a whole infeasible-geofence diagnosis:
    feasibility, the side, the smallest value: 0.15 s with PIQP against 1.3 s with
    HiGHS alone at 2,101 samples decoupled, 0.46 s against 1.5 s coupled; at 12,101
    samples 0.8 s against 12.8 s decoupled, 29 s against 157 s coupled), and HiGHS
    decides where PIQP reports neither a solution nor primal infeasibility.
    """
    lo, hi = (np.asarray(v, dtype=float) for v in bounds)
    if interior_first:
        import piqp

        n = cost.size
        solver = piqp.SparseSolver()
        solver.settings.eps_abs = solver.settings.eps_rel = 1e-9
        solver.settings.max_iter = 200
        rows = A_ub.shape[0] > 0
        solver.setup(
            sparse.csc_matrix((n, n)), cost, A_eq.tocsc(), b_eq, A_ub.tocsc() if rows else None,
            np.full(A_ub.shape[0], -np.inf) if rows else None, b_ub if rows else None,
            lo, hi,
        )  # fmt: skip
        status = str(solver.solve()).split(".")[-1]
        if status == "PIQP_SOLVED":
            x = np.array(solver.result.x, dtype=float)
            if np.all(np.isfinite(x)):
                return x
        if status == "PIQP_PRIMAL_INFEASIBLE":
            return None
    from scipy.optimize import linprog

    res = linprog(
        cost, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=np.column_stack([lo, hi]),
        method="highs",
    )  # fmt: skip
    return res.x if res.status == 0 else None
