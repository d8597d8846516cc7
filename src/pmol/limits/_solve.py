"""QP solvers for the banded problem: one registry, name -> adapter.

Every adapter takes a :class:`~pmol.limits.BandedQP` once (its matrices) and
then solves it for any number of :class:`~pmol.limits.QPData` (receding
windows of one length share the structure). :data:`SOLVERS` is the one list of
names: a solver choice anywhere (scenario, command line, docs) takes its list from it.

``"auto"`` (the default) is ``"ocp"`` on a QP of at least :data:`AUTO_OCP_SAMPLES`
(3,000) samples when numba is installed, PIQP otherwise. Measured on this machine
(``constrain_shift``, the benchmark's problem, warm process, before the kernels' rework
of the stage loops): ``ocp`` took 0.87-1.3 times PIQP's time decoupled (1.3 at 1,000
samples, 0.87 at 3,000-10,000) and 0.61-0.78 coupled; on the learner's tracking QPs
(3,000-3,600 samples, up to 87 states) 0.55 (``results/limits/learner.md``). Since then, on
the stage-wise problem of ``benchmarks/bench_limits.py`` (``results/limits/limits.md``):
0.71, 0.40 and 0.48 of PIQP's time decoupled at 1,000, 10,000 and 60,000 samples, 0.46,
0.50 and 0.31 coupled. But a
process that uses it pays once for importing numba and loading its cached kernels (0.8 s
here, 1.9 s under load; 12-20 s on the very first use, which compiles them), which a
small problem never earns back: a 300-sample ``constrain_shift`` takes 0.05 s on PIQP and
0.81 s on ``ocp`` in a fresh process. Both reach the same optimum (the tests of every
caller pass with either as the default).

``"piqp"`` (a core dependency) is PIQP, a proximal interior-point
method with a sparse LDL' factorisation. It was chosen by ``benchmarks/bench_limits.py``
(``benchmarks/results/limits/``): on the limits QP at N = 1,000, 10,000 and 60,000
samples, decoupled and coupled, it was the fastest of Clarabel, PIQP, OSQP and ProxQP at
every size, 0.53-0.75 times the time of pmol's former hand-written banded interior point
(0.67 decoupled and 0.53 coupled at N = 60,000), and reached a lower objective than it
(by 6e-10 to 2e-9, relative) without any polish. ``"clarabel"`` (extra ``pmol[qp]``), an
independent interior-point solver, reaches the same objective at 1.3-2.3 times the
baseline's time and is kept as a cross-check. ``"osqp"`` (extra ``pmol[qp]``) is a
first-order (ADMM) method; this QP is badly conditioned (a tiny weight on the shift, a
low-pass model, limits on high-frequency content): at N = 1,000 it stopped at its
iteration limit (300,000) after 80 s, 1.4e-3 above the optimum and breaking a limit by
6.6e-4 before the repair, so it is kept for comparison only (warm started from window to
window). ProxQP needed more than 200 s at N = 1,000 and is not offered. None of these
uses BLAS threads, so no thread limit is needed.

``"ocp"`` (no extra package; fast with numba, extra ``pmol[fast]``) is pmol's stage-wise
interior point (:func:`~pmol.limits.solve_stage_qp`): the same QP in its optimal-control
form, ``O(N)`` per Newton step (a compiled Riccati recursion, or numpy and LAPACK's banded
Cholesky without numba). Its figures against Clarabel and PIQP are in
``benchmarks/results/limits/``.
"""

from __future__ import annotations

import importlib.util
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import sparse

from pmol.errors import InputError, OptionalDependencyError
from pmol.limits._ocp import BandedOCP
from pmol.limits._problem import BandedQP, QPData

ACCEPTED = frozenset({"solved", "solved inaccurate"})
INFEASIBLE = frozenset({"primal infeasible", "primal infeasible inaccurate"})


@dataclass
class QPResult:
    """What one solve gave: ``z`` (``None`` when the solver returned nothing usable)."""

    status: str
    z: NDArray | None
    iterations: int
    time: float
    y: NDArray | None = None  # multipliers (OSQP's warm start only)


def _set_options(settings: Any, options: Mapping[str, Any], solver: str) -> None:
    for key, value in options.items():
        if key.startswith("_") or not hasattr(settings, key):
            raise InputError("solver_options", f"settings of the {solver} solver", key)
        setattr(settings, key, value)


class _PIQP:
    """PIQP's sparse solver; set up once per structure, then only the vectors change."""

    name = "piqp"
    package, extra = "piqp", "core"

    def __init__(self, qp: BandedQP, options: Mapping[str, Any]) -> None:
        import piqp

        self._piqp = piqp
        self.qp = qp
        self.P = sparse.triu(qp.H, format="csc")
        self.E = qp.E.tocsc()
        self.F = qp.F.tocsc()
        self.options = {**DEFAULT_OPTIONS["piqp"], **_gap_tolerance(qp.n_variables), **options}
        self.solver = None
        self._rows: np.ndarray | None = None

    def _new(self, data: QPData):
        piqp = self._piqp
        solver = piqp.SparseSolver()
        _set_options(solver.settings, self.options, "piqp")
        # rows free on both sides are left out (PIQP would zero them and say so on stdout)
        self._rows = _bounded_rows(data)
        F = self.F[self._rows] if self._rows is not None else self.F
        has_rows = F.shape[0] > 0
        solver.setup(
            self.P,
            data.f,
            self.E,
            data.e,
            F if has_rows else None,
            self._take(data.lo) if has_rows else None,
            self._take(data.hi) if has_rows else None,
        )
        return solver

    def _take(self, v: np.ndarray) -> np.ndarray:
        return v if self._rows is None else v[self._rows]

    def solve(self, data: QPData, warm: tuple | None = None) -> QPResult:
        t0 = time.perf_counter()
        rows = _bounded_rows(data) if self.F.shape[0] else None
        same = self.solver is not None and (
            (rows is None and self._rows is None)
            or (rows is not None and self._rows is not None and np.array_equal(rows, self._rows))
        )
        if not same:
            self.solver = self._new(data)
        else:
            kw = {"c": data.f, "b": data.e}
            if self.F.shape[0] and (self._rows is None or self._rows.any()):
                kw.update(h_l=self._take(data.lo), h_u=self._take(data.hi))
            self.solver.update(**kw)
        raw = self.solver.solve()
        elapsed = time.perf_counter() - t0
        res = self.solver.result
        z = np.array(res.x, dtype=float)
        status = _PIQP_STATUS.get(str(raw).split(".")[-1], str(raw))
        info = res.info
        if (
            status == "maximum iterations reached"
            and max(info.primal_res_rel, info.dual_res_rel, info.duality_gap_rel) <= 1e-8
        ):
            status = "solved inaccurate"  # stalled at rounding, short of a tight tolerance
        ok = bool(np.all(np.isfinite(z)))
        return QPResult(status, z if ok else None, int(res.info.iter), elapsed)


def _bounded_rows(data: QPData) -> np.ndarray | None:
    """The rows with a finite bound on some side (None: all of them)."""
    if data.lo is None or data.hi is None or not len(data.lo):
        return None
    keep = np.isfinite(data.lo) | np.isfinite(data.hi)
    return None if keep.all() else keep


def _gap_tolerance(n: int) -> dict[str, float]:
    """PIQP's duality-gap tolerance for ``n`` variables: as tight as rounding allows.

    The gap an interior point can reach is limited by rounding in the objective's ``O(n)``
    terms: measured on the coupled limits QP, it stalls near ``4.6e-16 n`` relative (1.8e-11
    at 39,000 variables), so ``1e-12`` is reached on small problems only and asking for it
    on large ones runs to the iteration limit. The tolerance is four times that floor,
    between ``1e-12`` (small problems: one more iteration, which also settles weakly active
    bounds: KKT residual 1e-13 instead of 3e-7 on a 40-sample coupled problem) and
    ``1e-10``.
    """
    eps = float(min(1e-10, max(1e-12, 2e-15 * n)))
    return {"eps_duality_gap_abs": eps, "eps_duality_gap_rel": eps}


_PIQP_STATUS = {
    "PIQP_SOLVED": "solved",
    "PIQP_MAX_ITER_REACHED": "maximum iterations reached",
    "PIQP_PRIMAL_INFEASIBLE": "primal infeasible",
    "PIQP_DUAL_INFEASIBLE": "dual infeasible",
    "PIQP_NUMERICS": "numerical error",
    "PIQP_UNSOLVED": "unsolved",
}


class _Clarabel:
    """Clarabel: the dynamics as a zero cone, the finite bounds as a non-negative cone."""

    name = "clarabel"
    package, extra = "clarabel", "qp"

    def __init__(self, qp: BandedQP, options: Mapping[str, Any]) -> None:
        try:
            import clarabel
        except ImportError as exc:
            raise OptionalDependencyError("clarabel", "qp", "the clarabel solver") from exc
        self._cl = clarabel
        self.qp = qp
        self.P = sparse.triu(qp.H, format="csc")
        self.E = qp.E.tocsr()
        self.F = qp.F.tocsr()
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        _set_options(settings, {**DEFAULT_OPTIONS["clarabel"], **options}, "clarabel")
        self.settings = settings

    def solve(self, data: QPData, warm: tuple | None = None) -> QPResult:
        cl = self._cl
        up, dn = np.isfinite(data.hi), np.isfinite(data.lo)
        A = sparse.vstack([self.E, self.F[up], -self.F[dn]], format="csc")
        b = np.concatenate([data.e, data.hi[up], -data.lo[dn]])
        cones = [cl.ZeroConeT(self.E.shape[0]), cl.NonnegativeConeT(int(up.sum() + dn.sum()))]
        t0 = time.perf_counter()
        solver = cl.DefaultSolver(self.P, data.f, A, b, cones, self.settings)
        sol = solver.solve()
        elapsed = time.perf_counter() - t0
        z = np.asarray(sol.x, dtype=float)
        raw = str(sol.status).split(".")[-1]
        status = {
            "Solved": "solved",
            "AlmostSolved": "solved inaccurate",
            "PrimalInfeasible": "primal infeasible",
            "AlmostPrimalInfeasible": "primal infeasible inaccurate",
            "MaxIterations": "maximum iterations reached",
            "MaxTime": "time limit reached",
        }.get(raw, raw)
        ok = bool(z.size and np.all(np.isfinite(z)))
        return QPResult(status, z if ok else None, int(sol.iterations), elapsed)


class _OSQP:
    """OSQP on the same structure, factorised once, re-bounded and warm started per window."""

    name = "osqp"
    package, extra = "osqp", "qp"

    def __init__(self, qp: BandedQP, options: Mapping[str, Any]) -> None:
        try:
            import osqp
        except ImportError as exc:
            raise OptionalDependencyError("osqp", "qp", "the osqp solver") from exc
        self.qp = qp
        self.A = sparse.vstack([qp.E, qp.F], format="csc")
        self.n_eq = qp.E.shape[0]
        self.solver = osqp.OSQP()
        zero = np.zeros(self.A.shape[0])
        settings = {**DEFAULT_OSQP_OPTIONS, **options}
        try:
            self.solver.setup(
                sparse.triu(qp.H, format="csc"),
                np.zeros(qp.n_variables),
                self.A,
                zero,
                zero,
                **settings,
            )
        except (TypeError, ValueError) as exc:
            raise InputError("solver_options", "settings of the osqp solver", str(exc)) from None

    def solve(self, data: QPData, warm: tuple | None = None) -> QPResult:
        self.solver.update(
            q=data.f, l=np.concatenate([data.e, data.lo]), u=np.concatenate([data.e, data.hi])
        )
        if warm is not None and warm[0] is not None:
            self.solver.warm_start(x=warm[0], y=warm[1])
        t0 = time.perf_counter()
        res = self.solver.solve(raise_error=False)
        elapsed = time.perf_counter() - t0
        ok = res.x is not None and bool(np.all(np.isfinite(res.x)))
        return QPResult(
            str(res.info.status),
            np.array(res.x) if ok else None,
            int(res.info.iter),
            elapsed,
            np.array(res.y) if ok and res.y is not None else None,
        )

    def shifted(self, r: QPResult, keep: int) -> tuple:
        """Warm start for the window ``keep`` samples later: the previous solution, moved."""
        if r.z is None:
            return (None, None)
        qp = self.qp
        z = np.zeros_like(r.z)
        z[: -keep * qp.block] = r.z[keep * qp.block :]
        y = None
        if r.y is not None:
            y = np.zeros_like(r.y)
            y[: self.n_eq - keep * qp.n] = r.y[keep * qp.n : self.n_eq]
            rows = r.y[self.n_eq :].reshape(-1, qp.L, qp.nu)
            ys = np.zeros_like(rows)
            ys[:, : qp.L - keep] = rows[:, keep:]
            y[self.n_eq :] = ys.ravel()
        return (z, y)


class _OCP:
    """pmol's stage-wise interior point (:func:`~pmol.limits.solve_stage_qp`), same structure."""

    name = "ocp"
    package, extra = "numpy", "core"

    def __init__(self, qp: BandedQP, options: Mapping[str, Any]) -> None:
        self.inner = BandedOCP(qp, options)

    def solve(self, data: QPData, warm: tuple | None = None) -> QPResult:
        r = self.inner.solve(data)
        return QPResult(r.status, r.info.get("z"), r.iterations, r.time)


AUTO_OCP_SAMPLES = 3000
"""Samples per QP from which ``"auto"`` takes ``"ocp"`` (when numba is installed)."""


def _have_numba() -> bool:
    """Whether numba can be imported (found without importing it: that takes a second)."""
    return importlib.util.find_spec("numba") is not None


class _Auto:
    """The default: ``"ocp"`` (compiled) from :data:`AUTO_OCP_SAMPLES` samples, else PIQP."""

    name = "auto"
    package, extra = "piqp", "core"

    def __init__(self, qp: BandedQP, options: Mapping[str, Any]) -> None:
        self.name = "ocp" if _have_numba() and qp.L >= AUTO_OCP_SAMPLES else "piqp"
        self.inner = SOLVERS[self.name](qp, options)

    def solve(self, data: QPData, warm: tuple | None = None) -> QPResult:
        return self.inner.solve(data, warm)


SOLVERS: dict[str, type] = {
    "piqp": _PIQP, "clarabel": _Clarabel, "osqp": _OSQP, "ocp": _OCP, "auto": _Auto,
}  # fmt: skip
"""Registry of the QP solvers, by the name a caller gives (``solver=...``)."""

DEFAULT_SOLVER = "auto"
"""The solver used unless another is named (module doc: ``"ocp"`` or PIQP by size)."""

DEFAULT_OPTIONS: dict[str, dict[str, Any]] = {
    "piqp": {
        "eps_abs": 1e-10,
        "eps_rel": 1e-10,
        "max_iter": 100,
    },
    "clarabel": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
}
"""Settings of the interior-point solvers unless ``solver_options`` overrides them.

PIQP's duality-gap tolerance is set from the problem's size (``_gap_tolerance``)."""

DEFAULT_OSQP_OPTIONS: dict[str, Any] = {
    "eps_abs": 1e-7,
    "eps_rel": 1e-7,
    "max_iter": 100000,
    "polishing": True,
    "polish_refine_iter": 10,
    "verbose": False,
}
"""OSQP settings used with ``solver="osqp"`` unless ``solver_options`` overrides them."""


def make_solver(name: str, qp: BandedQP, options: Mapping[str, Any] | None = None):
    """The adapter of solver ``name`` for the structure ``qp``.

    Raises
    ------
    InputError
        If ``name`` is not in :data:`SOLVERS` or an option is not a setting of that solver.
    OptionalDependencyError
        If the solver's package is not installed (``pip install "pmol[qp]"``).
    """
    if name not in SOLVERS:
        raise InputError("solver", f"one of {list(SOLVERS)}", name)
    return SOLVERS[name](qp, dict(options or {}))


def check_solver(name: str) -> None:
    """Raise as :func:`make_solver` would, before any work: unknown name or missing package."""
    if name not in SOLVERS:
        raise InputError("solver", f"one of {list(SOLVERS)}", name)
    cls = SOLVERS[name]
    try:
        __import__(cls.package)
    except ImportError as exc:
        extra = cls.extra if cls.extra != "core" else "qp"
        raise OptionalDependencyError(cls.package, extra, f"the {name} solver") from exc


# -- the result checked exactly, repaired where the solver left an excess --------------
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
            # a quantity with other columns than the axes (a single-axis group's several
            # outputs) holds or fails as a whole
            ok &= good if self.per_axis and good.shape == ok.shape else np.all(good)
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
            per = self.per_axis and np.shape(need) == lam.shape
            lam = np.maximum(lam, need if per else np.max(need))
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


@dataclass
class Solved:
    """The outcome of :func:`solve_checked`.

    Attributes
    ----------
    shift
        The shift meeting every bound exactly, or ``None``: the solver gave no solution
        (``res.status`` says why) or its repair found no strictly feasible point.
    res
        The solver's result of the first, main solve.
    repaired
        The repair (:class:`Repaired`) when the first result exceeded a bound, else ``None``.
    """

    shift: NDArray | None
    res: QPResult
    repaired: Repaired | None = None


def solve_checked(
    solver: Any,
    data: Callable[[float], QPData],
    decision: Callable[[NDArray], NDArray],
    centre: NDArray,
    check: Check,
    stats: Any,
    *,
    warm: tuple | None = None,
    repairer: Any = None,
    extra: Iterable[NDArray] = (),
) -> Solved:
    """The one solve path of the limits QP: solve, check the result exactly, repair.

    Parameters
    ----------
    solver
        A solver adapter (:func:`make_solver`): ``solve(data, warm) -> QPResult``. The
        solver call is here and only here (a structure-exploiting solver slots in as one
        more adapter of :data:`SOLVERS`).
    data
        ``data(tighten) -> QPData``: the problem's vectors with the bounds tightened by
        ``tighten`` (relative).
    decision, centre
        The shift is ``centre + decision(z)`` for the solver's ``z``.
    check
        The exact bounds the shift must meet (:class:`Check`).
    stats
        Counts solves, iterations and the largest excess (``record(res, main=...)``,
        ``windows``, ``excess``).
    warm
        A warm start for the first solve.
    repairer
        ``repairer() -> adapter`` of the repair's solves, made only when a repair is
        needed (default: ``solver``).
    extra
        Points known to meet the bounds, tried by the repair (:func:`repair`).
    """
    res = solver.solve(data(MARGIN), warm)
    stats.record(res, solver=getattr(solver, "name", None))
    stats.windows += 1
    if res.status in INFEASIBLE or res.z is None:
        return Solved(None, res)
    s0 = centre + decision(res.z)
    q0 = check.evaluate(s0)
    stats.excess = max(stats.excess, check.excess(q0))
    if np.all(check.holds(q0)):
        return Solved(s0, res)
    again = solver if repairer is None else repairer()

    def tighter(margin: float):
        r1 = again.solve(data(margin))
        stats.record(r1, main=False)
        ok = r1.status in ACCEPTED and r1.z is not None
        return (centre + decision(r1.z) if ok else None), r1

    out = repair(check, s0, tighter, extra=list(extra))
    return Solved(out.shift, res, out)
