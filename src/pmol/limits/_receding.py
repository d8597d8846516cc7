"""The limits QP over the flight: independent axis groups and receding windows.

Axis groups. A closed loop without cross-coupling (block-diagonal ``A``, each block fed
and read by one axis) gives three independent QPs, one per axis: the objective and the
limits are separable, so the optimum is the same and each band is three times
narrower (:func:`axis_groups`).

Receding windows (``window=W``). The horizon is cut into QPs on ``[t0, t0 + W)``; the
first ``keep`` samples (default ``W // 2``) of each solution are committed and the next
window starts at ``t0 + keep``. The matrices of every full window are the same and are
built (and, for PIQP and OSQP, factorised symbolically) once; OSQP is warm started from
the shifted previous solution. The window starting at ``t0`` sees only ``ref`` and
``s_hat`` on samples ``t0 .. t0 + W - 1``, the committed setpoints ``c[t0-2], c[t0-1]``
and the nominal state at ``t0`` that the committed deviations left. So the shift at a
sample ``t`` is computed from data at most ``W - 1`` and at least ``W - keep`` samples
ahead of ``t`` (the last window reaches the end of the flight). A window too short to
foresee a conflict (e.g. to brake in time) can leave the next one without a feasible
solution: :class:`WindowInfeasible` (the entry point turns it into a
:class:`~pmol.errors.LearningError`).

Every window's result is checked and, if needed, repaired (:mod:`pmol.limits`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import sparse

from pmol.limits._problem import BandedQP, quantities
from pmol.limits._solve import (
    ACCEPTED,
    DEFAULT_SOLVER,
    Check,
    make_solver,
    solve_checked,
)
from pmol.lti import DiscreteSS
from pmol.validate import AXES


def axis_groups(P: DiscreteSS) -> list[tuple[list[int], DiscreteSS]]:
    """Independent sub-problems: one per axis where ``P`` is decoupled, else one of all axes.

    The states are split into the connected components of ``A``'s sparsity graph; a
    component fed by input ``j`` and read only by output ``j`` (or by none) belongs to
    axis ``j``. Any component that links two axes keeps the problem whole.
    """
    n, na = P.n_states, P.n_inputs
    A, B, C = P.A, P.B, P.C
    whole = [(list(range(na)), P)]
    if n == 0 or na != P.n_outputs or na == 1:
        return whole
    from scipy.sparse.csgraph import connected_components

    graph = sparse.csr_matrix((np.abs(A) + np.abs(A.T)) > 0)
    count, label = connected_components(graph, directed=False)
    states: list[list[int]] = [[] for _ in range(na)]
    for c in range(count):
        idx = np.flatnonzero(label == c)
        ins = np.flatnonzero(np.any(B[idx] != 0, axis=0))
        outs = np.flatnonzero(np.any(C[:, idx] != 0, axis=1))
        if ins.size == 0 or outs.size == 0:
            continue  # moves no output from rest
        if ins.size > 1 or np.any(outs != ins[0]):
            return whole
        states[int(ins[0])].extend(idx.tolist())
    if np.any(P.D - np.diag(np.diag(P.D)) != 0):
        return whole
    groups = []
    for j in range(na):
        idx = np.array(sorted(states[j]), dtype=int)
        sub = DiscreteSS(
            A[np.ix_(idx, idx)],
            B[idx][:, [j]],
            C[[j]][:, idx],
            P.D[[j]][:, [j]],
            P.dt,
            f"{P.name}[{AXES[j] if na == 3 else j}]",
        )
        groups.append(([j], sub))
    return groups


@dataclass
class Stats:
    """Counts over the QPs of one call."""

    iterations: int = 0
    solve_time: float = 0.0
    windows: int = 0
    repaired: int = 0
    excess: float = -np.inf  # largest relative violation of a main solve's result (<= 0: none)
    statuses: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    solvers: list[str] = field(default_factory=list)  # the solvers of the main solves

    def record(self, res: Any, main: bool = True, solver: str | None = None) -> None:
        """Count one solve; ``main``: a window's own QP (repair QPs only add their effort)."""
        self.iterations += int(res.iterations)
        self.solve_time += float(res.time)
        if main:
            self.statuses.append(str(res.status))
            if solver is not None and solver not in self.solvers:
                self.solvers.append(solver)

    def solver_name(self, requested: str) -> str:
        """The solver(s) that ran the main solves (``"auto"`` resolved), else ``requested``."""
        return ", ".join(self.solvers) or requested


class WindowInfeasible(Exception):
    """A window without a solution; ``failure`` is set where the solver just failed."""

    def __init__(self, t0: int, status: str, failure: str | None = None):
        super().__init__(status)
        self.t0, self.status, self.failure = t0, status, failure


_RANK = {"solved": 0, "solved inaccurate": 1}


def worst_status(statuses: list[str]) -> str:
    """The worst status of the main solves (``solved`` < ``solved inaccurate`` < any other)."""
    return max(statuses or ["not needed"], key=lambda s: _RANK.get(s, 2))


class _Window:
    """One window length's structure and solvers (the main one and the repairer)."""

    def __init__(self, P, L, limits, dt, w, solver, options):
        self.qp = BandedQP(P, L, dt=dt, limits=limits, input_weight=w)
        self.solver = make_solver(solver, self.qp, options)
        self._repairer = None
        self._solver_name = solver

    def repairer(self):
        """The default solver, default settings (reliable where a first-order one is loose)."""
        if self._solver_name == DEFAULT_SOLVER:
            return self.solver
        if self._repairer is None:
            self._repairer = make_solver(DEFAULT_SOLVER, self.qp, {})
        return self._repairer


def _solve_window(
    win: _Window,
    ref_w: NDArray,
    shat_w: NDArray,
    cp: NDArray,
    x0: NDArray,
    warm: tuple | None,
    t0: int,
    stats: Stats,
    label: str,
) -> tuple[NDArray, Any]:
    """Solve one window; return its shift ``(L, na)``, which meets every limit exactly."""
    qp = win.qp
    dt, limits = qp.dt, qp.limits
    c_known = ref_w + shat_w

    def data(tighten):
        return qp.vectors(x0=x0, centre=shat_w, c_known=c_known, cp=cp, tighten=tighten)

    check = Check(
        evaluate=lambda s: quantities(np.vstack([cp, ref_w + s]), s, dt),
        bounds={k: (-v, v) for k, v in limits.items()},
        per_axis=True,
        na=qp.nu,
    )
    route = [np.zeros_like(shat_w)]  # the route itself, where it connects to what was committed
    solved = solve_checked(
        win.solver, data, qp.decision, shat_w, check, stats, warm=warm,
        repairer=win.repairer, extra=route,
    )  # fmt: skip
    res, out = solved.res, solved.repaired
    status = res.status
    if solved.shift is None and out is None:
        raise WindowInfeasible(t0, status)
    if out is None:
        if status not in ACCEPTED:
            stats.notes.append(
                f"window at sample {t0}{label}: the solver stopped with status {status!r}; "
                "the result meets the limits but may be suboptimal"
            )
        return solved.shift, res
    if out.shift is not None:
        stats.repaired += 1
        if out.excess > 1e-3:
            stats.notes.append(
                f"window at sample {t0}{label}: the {win.solver.name} result exceeded a limit by "
                f"{out.excess:.3g} (relative, status {status!r}); it was replaced by the nearest "
                "point towards a strictly feasible solution"
            )
        return out.shift, res
    if out.infeasible:
        raise WindowInfeasible(t0, "no strictly feasible point")
    raise WindowInfeasible(
        t0,
        status,
        f"the {win.solver.name} solver failed on the window starting at sample {t0}{label} "
        f"(status {status!r}): its result exceeds a limit by {out.excess:.3g} (relative) and "
        "no strictly feasible point was found, although the limits admit a setpoint",
    )


def solve_receding(
    solver: str,
    options: Mapping[str, Any],
    P: DiscreteSS,
    ref: NDArray,
    s_hat: NDArray,
    dt: float,
    limits: Mapping[str, float],
    w: float,
    length: int,
    keep: int,
    stats: Stats,
    start: NDArray,
) -> NDArray:
    """The constrained shift ``(N, 3)`` over the flight: per axis group, window by window."""
    shift = np.empty_like(s_hat)
    groups = axis_groups(P)
    for axes, sub in groups:
        label = f" (axis {AXES[axes[0]]})" if len(groups) > 1 else ""
        shift[:, axes] = _solve_group(
            solver, options, sub, ref[:, axes], s_hat[:, axes], dt, limits, w,
            (length, keep), stats, label, start[axes],
        )  # fmt: skip
    return shift


def _solve_group(
    solver, options, P, ref, s_hat, dt, limits, w, window, stats, label, start
) -> NDArray:
    length, keep = window
    N, na = ref.shape
    shift = np.empty_like(s_hat)
    c_ext = np.empty((N + 2, na))  # c[-2], c[-1], c[0], ...
    c_ext[:2] = start
    x = np.zeros(P.n_states)
    wins: dict[int, _Window] = {}
    warm: tuple | None = None
    t0 = 0
    while t0 < N:
        L = min(length, N - t0)
        last = t0 + L >= N
        k = L if last else keep
        if L not in wins:
            wins[L] = _Window(P, L, limits, dt, w, solver, options)
            warm = None if L != length else warm
        win = wins[L]
        s_w, res = _solve_window(
            win, ref[t0 : t0 + L], s_hat[t0 : t0 + L], c_ext[t0 : t0 + 2], x, warm, t0, stats,
            label,
        )  # fmt: skip
        shift[t0 : t0 + k] = s_w[:k]
        c_ext[t0 + 2 : t0 + 2 + k] = ref[t0 : t0 + k] + s_w[:k]
        if not last:
            d = s_w[:k] - s_hat[t0 : t0 + k]
            _, x = P.run(d, x0=x, return_state=True)
            shifted = getattr(win.solver, "shifted", None)
            warm = shifted(res, k) if shifted is not None else None
        t0 += k
    return shift
