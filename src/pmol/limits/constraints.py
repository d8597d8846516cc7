r"""Physical limits on the commanded setpoint, enforced by a quadratic program.

A learned shift ``s_hat`` (m) is added to the route ``r``: the vehicle is
commanded ``c = r + s`` at ``t_i = i dt`` (held between samples). Real vehicles
limit, per axis,

* the shift itself, ``|s[t]| <= max_shift`` (m);
* the speed of the commanded setpoint, ``|c[t] - c[t-1]| / dt <= max_speed`` (m/s);
* its acceleration, ``|c[t] - 2 c[t-1] + c[t-2]| / dt^2 <= max_accel`` (m/s^2),

for every sample ``t = 0 .. N-1``, with the vehicle at rest at the start point
before the flight: ``c[-1] = c[-2] = r[0]`` (so the first step, from the start
point to ``c[0]``, is limited too).

Clipping ``s_hat`` throws away what the learner knows about the dynamics.
:func:`constrain_shift` instead returns the shift whose *nominal output* is as
close as possible to the one ``s_hat`` aims for,

.. math::

    \min_s \; \sum_{t=1}^{N-1} |(P (s - \hat s))[t]|^2
          + w \sum_{t=0}^{N-1} |s[t] - \hat s[t]|^2

subject to the limits, where ``P`` is the learner's nominal closed loop (from
rest) and ``w = weight_shift`` (a small regulariser: it also fixes ``s[N-1]``,
which moves no output inside the horizon). Output sample ``t_0`` is left out: no
shift can move it.

Formulation. The QP is posed in the variables ``d = s - s_hat`` and the model
states of ``P`` driven by ``d``, in stage order ``z_k = (d_k, x_{k+1})``. The
dynamics ``x[k+1] = A x[k] + B d[k]`` are sparse equality rows, the objective is
block-diagonal (``C^T C`` per sample) and each limit is one sparse row per
sample and axis (the shift, a first or a second difference), normalised by the
limit. Every matrix has ``O(N)`` non-zeros and nothing ``N x N`` is ever formed.
A closed loop without cross-coupling (block-diagonal ``A``, each block fed and
read by one axis) is solved axis by axis: same optimum, narrower band. With no
limit violated by ``s_hat`` nothing is solved: ``s_hat`` is the exact minimiser.

Solvers. The default, ``solver="interior-point"``, is a primal-dual
(Mehrotra) interior-point method whose Newton systems are banded: one LAPACK band
Cholesky per iteration, ``O(N)``, typically 15-40 iterations to residuals of
``1e-12``; its active set is then solved exactly as an equality-constrained QP
(kept only if it meets every limit and is at least as good), which removes the
interior point's error along the flat directions of the objective. OpenBLAS is
held to one thread meanwhile (its threads slow a narrow band Cholesky down
several times). ``solver="osqp"`` hands the same sparse QP to OSQP (extra
``pmol[qp]``). OSQP is a first-order (ADMM) method, and this QP is badly
conditioned (the weight on ``s - s_hat`` is tiny and ``P`` is a low pass, while
the limits act on high-frequency content): it can need 10^4-10^5 iterations and
still stop visibly away from the optimum, so it is kept for comparison and for
users who prefer it, not as the default.

Receding windows (``window=W``). The horizon is cut into QPs on
``[t0, t0 + W)``; the first ``keep`` samples (default ``W // 2``) of each
solution are committed and the next window starts at ``t0 + keep``. The
matrices of every full window are the same and are built once; OSQP factorises
them once and is warm started from the shifted previous solution (the
interior-point method starts afresh: it gains little from a warm start). The
window starting at ``t0`` sees only ``ref`` and ``s_hat`` on samples
``t0 .. t0 + W - 1``, the committed setpoints
``c[t0-2], c[t0-1]`` and the nominal state at ``t0`` that the committed
deviations left. So the shift at a sample ``t`` is computed from data at most
``W - 1`` and at least ``W - keep`` samples ahead of ``t`` (``W - 1`` for the
first sample of a window; the last window reaches the end of the flight). A
window too short to foresee a conflict (e.g. to brake in time) can leave the
next one without a feasible solution: that raises :class:`LearningError`.

Guarantee. A solver stops at a tolerance. The QP is solved with every limit
tightened by a relative ``1e-9`` and the commanded setpoint is then checked with
zero tolerance. If a violation remains, a second QP with tighter limits gives a
strictly feasible point, and the result is moved towards it along the segment
between the two, per axis, just far enough (a step that can only reduce each
violation: every limit row is affine in the shift). The returned shift never
exceeds a limit on ``c = ref + shift``, as
computed by :func:`setpoint_quantities`.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import sparse
from scipy.linalg import cho_solve_banded, cholesky_banded

from pmol.errors import InputError, LearningError, ModelError, OptionalDependencyError
from pmol.lti.statespace import DiscreteSS, check_dt
from pmol.validate import AXES, sample_period

__all__ = [
    "LIMITS",
    "ACTIVE_RTOL",
    "DEFAULT_OSQP_OPTIONS",
    "SOLVERS",
    "LimitActivity",
    "SolverInfo",
    "ConstrainedShift",
    "LimitsInfeasibleError",
    "constrain_shift",
    "setpoint_quantities",
    "tracking_cost",
    "shift_objective",
]

LIMITS = ("max_shift", "max_speed", "max_accel")
_ORDER = {"max_shift": 0, "max_speed": 1, "max_accel": 2}
_UNIT = {"max_shift": "m", "max_speed": "m/s", "max_accel": "m/s^2"}

ACTIVE_RTOL = 1e-6
"""A limit counts as active at a sample where the quantity is within this relative distance."""

_MARGIN = 1e-9  # relative tightening of every limit in the main QP
_REPAIR_MARGIN = 1e-6  # smallest relative tightening of the repair QP

DEFAULT_OSQP_OPTIONS: dict[str, Any] = {
    "eps_abs": 1e-7,
    "eps_rel": 1e-7,
    "max_iter": 100000,
    "polishing": True,
    "polish_refine_iter": 10,
    "verbose": False,
}
"""OSQP settings used with ``solver="osqp"`` unless ``solver_options`` overrides them."""

SOLVERS = ("clarabel", "interior-point", "osqp")


@contextmanager
def _single_thread_blas():
    """Run OpenBLAS on one thread inside the block (best effort, restored on exit).

    LAPACK's band Cholesky on a narrow band is many times slower with OpenBLAS's
    threads (their start-up dominates the tiny level-3 calls). ``threadpoolctl`` is
    used when installed; otherwise the OpenBLAS libraries already loaded are found in
    ``/proc/self/maps`` (Linux) and set through their C API. Elsewhere: no change.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        threadpool_limits = None
    if threadpool_limits is not None:
        with threadpool_limits(limits=1, user_api="blas"):
            yield
        return
    saved = []
    for lib in _openblas_libraries():
        try:
            before = int(lib[1]())
            lib[0](1)
            saved.append((lib[0], before))
        except Exception:  # pragma: no cover - an unexpected build: leave it alone
            continue
    try:
        yield
    finally:
        for setter, before in saved:
            setter(before)


_OPENBLAS: list | None = None


def _openblas_libraries() -> list:
    """``(set_num_threads, get_num_threads)`` of every loaded OpenBLAS (cached)."""
    global _OPENBLAS
    if _OPENBLAS is not None:
        return _OPENBLAS
    import ctypes

    found = []
    try:
        with open("/proc/self/maps") as fh:
            paths = {ln.split()[-1] for ln in fh if "openblas" in ln.lower() and ".so" in ln}
    except OSError:
        paths = set()
    for path in sorted(paths):
        try:
            lib = ctypes.CDLL(path)
        except OSError:  # pragma: no cover
            continue
        for suffix in ("", "64_"):
            for prefix in ("openblas", "scipy_openblas"):
                setter = getattr(lib, f"{prefix}_set_num_threads{suffix}", None)
                getter = getattr(lib, f"{prefix}_get_num_threads{suffix}", None)
                if setter is not None and getter is not None:
                    setter.argtypes = [ctypes.c_int]
                    getter.restype = ctypes.c_int
                    found.append((setter, getter))
    _OPENBLAS = found
    return found


def _import_osqp():
    try:
        import osqp
    except ImportError as exc:
        raise OptionalDependencyError("osqp", "qp", "limits on the setpoint") from exc
    return osqp


# -- the constrained quantities --------------------------------------------------------------


def _quantities(ext: NDArray, shift: NDArray, dt: float) -> dict[str, NDArray]:
    """``shift``, speed and acceleration from ``ext = [c[-2], c[-1], c[0], ...]``."""
    d1 = np.diff(ext, axis=0)
    return {
        "max_shift": shift,
        "max_speed": d1[1:] / dt,
        "max_accel": np.diff(d1, axis=0) / dt**2,
    }


def setpoint_quantities(
    ref: ArrayLike, shift: ArrayLike, dt: float, start: ArrayLike | None = None
) -> dict[str, NDArray]:
    """The quantities the limits bound, for the commanded setpoint ``c = ref + shift``.

    Parameters
    ----------
    ref, shift
        Route and shift, ``(N, 3)`` (m).
    dt
        Sample period (s).

    Returns
    -------
    dict
        ``{"max_shift": s, "max_speed": v, "max_accel": a}``, each ``(N, 3)``:
        ``s[t]`` (m), ``v[t] = (c[t] - c[t-1]) / dt`` (m/s) and
        ``a[t] = ((c[t] - c[t-1]) - (c[t-1] - c[t-2])) / dt^2`` (m/s^2), with
        ``c[-1] = c[-2] = start`` (at rest at the start point; default ``ref[0]``).
    """
    ref = np.asarray(ref, dtype=float)
    shift = np.asarray(shift, dtype=float)
    c = ref + shift
    s0 = ref[:1] if start is None else np.asarray(start, dtype=float).reshape(1, -1)
    ext = np.vstack([s0, s0, c])
    return _quantities(ext, shift, dt)


def shift_objective(
    P: DiscreteSS, shift: ArrayLike, s_hat: ArrayLike, weight_shift: float
) -> float:
    """The QP objective ``sum_{t>=1} |P (s - s_hat)|^2 + w sum_t |s - s_hat|^2`` (m^2)."""
    d = np.asarray(shift, dtype=float) - np.asarray(s_hat, dtype=float)
    y = P.run(d)
    return float(np.sum(y[1:] ** 2) + weight_shift * np.sum(d**2))


def tracking_cost(
    P: DiscreteSS, ref: ArrayLike, shift: ArrayLike, start: ArrayLike | None = None
) -> float:
    """Nominal tracking cost ``sum_{t>=1} |e[t]|^2`` (m^2) of the commanded ``ref + shift``.

    ``e = (ref - start) - P (ref - start + shift)``: the nominal closed loop starts
    at rest at ``start`` (default ``ref[0]``).
    """
    ref = np.asarray(ref, dtype=float)
    rd = ref - (ref[:1] if start is None else np.asarray(start, dtype=float).reshape(1, -1))
    e = rd - P.run(rd + np.asarray(shift, dtype=float))
    return float(np.sum(e[1:] ** 2))


# -- results -------------------------------------------------------------------------------


@dataclass(frozen=True)
class LimitActivity:
    """How one limit on one axis was used.

    Attributes
    ----------
    limit
        ``"max_shift"``, ``"max_speed"`` or ``"max_accel"``.
    axis
        ``"x"``, ``"y"`` or ``"z"``.
    bound
        The limit (m, m/s or m/s^2).
    active_samples
        Samples where the constrained quantity of the result is within
        :data:`ACTIVE_RTOL` (relative) of the bound.
    peak_before
        Largest ``|quantity|`` with ``s_hat`` (same unit as ``bound``).
    peak_after
        Largest ``|quantity|`` with the returned shift (never above ``bound``).
    """

    limit: str
    axis: str
    bound: float
    active_samples: int
    peak_before: float
    peak_after: float


@dataclass(frozen=True)
class SolverInfo:
    """What the solver did.

    Attributes
    ----------
    solver
        ``"interior-point"`` or ``"osqp"``.
    status
        The solver's status of the main solve (the worst over the windows), or
        ``"not needed"`` when ``s_hat`` already met every limit.
    iterations
        Solver iterations (interior-point or ADMM), summed over the QPs solved,
        repair solves included.
    time
        Wall time of the whole call (s), set-up and checks included.
    solve_time
        Time spent inside the solver (s), summed over the QPs.
    objective
        The QP objective of the returned shift (m^2), see :func:`shift_objective`.
    windows
        Number of QPs solved: windows times independent axis groups (a decoupled
        closed loop is solved axis by axis: 3 for the whole horizon).
    polished
        QPs whose solution was polished: the interior point's exact active-set
        solve (see ``_InteriorPoint._polish``) or OSQP's polishing succeeded.
    repaired
        QPs whose solution needed the feasibility repair (module doc).
    notes
        Anything worth knowing.
    """

    solver: str
    status: str
    iterations: int
    time: float
    solve_time: float
    objective: float
    windows: int
    polished: int
    repaired: int
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class ConstrainedShift:
    """A shift that keeps the commanded setpoint within its limits.

    Attributes
    ----------
    shift : ndarray, shape (N, 3)
        The shift (m) to add to the route.
    activity : tuple of LimitActivity
        One entry per given limit and axis.
    solver : SolverInfo
        Solver statistics.
    cost_unconstrained, cost_constrained
        Nominal tracking cost (m^2, :func:`tracking_cost`) with ``s_hat`` and with
        ``shift``.
    limits : dict
        The limits used (``None`` where not given).
    """

    shift: NDArray[np.float64]
    activity: tuple[LimitActivity, ...]
    solver: SolverInfo
    cost_unconstrained: float
    cost_constrained: float
    limits: dict[str, float | None] = field(default_factory=dict)

    def activity_of(self, limit: str, axis: str) -> LimitActivity:
        """The :class:`LimitActivity` of ``limit`` on ``axis``."""
        for a in self.activity:
            if a.limit == limit and a.axis == axis:
                return a
        raise InputError("limit", f"one of the given limits {sorted(self.limits)}", limit)

    @property
    def active_samples(self) -> int:
        """Limit-axis-samples active, summed."""
        return sum(a.active_samples for a in self.activity)

    def to_frame(self):
        """The activity as a pandas DataFrame (one row per limit and axis).

        Raises
        ------
        OptionalDependencyError
            If pandas is not installed (extra ``pmol[frame]``).
        """
        try:
            import pandas as pd
        except ImportError as exc:
            raise OptionalDependencyError("pandas", "frame", "ConstrainedShift.to_frame") from exc
        df = pd.DataFrame([a.__dict__ for a in self.activity])
        df.attrs.update(
            {
                "status": self.solver.status,
                "cost_unconstrained": self.cost_unconstrained,
                "cost_constrained": self.cost_constrained,
            }
        )
        return df


class LimitsInfeasibleError(InputError):
    """No commanded setpoint meets the limits (the route needs a larger ``max_shift``).

    Attributes
    ----------
    limit, axis, sample
        The limit that cannot hold, the axis and the first sample (from 0).
    conflicts
        The other limits it conflicts with there.
    needed
        The smallest ``max_shift`` (m) with which that axis is feasible, if computed.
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
    ):
        self.limit = limit
        self.axis = axis
        self.sample = sample
        self.conflicts = conflicts
        self.needed = needed
        with_ = " and ".join(conflicts)
        super().__init__(
            limit,
            f"a limit that axis {axis} can keep from sample {sample} (t = {sample * dt:.6g} s) on "
            f"together with {with_}",
            value,
            hint=hint,
        )


# -- the QP on one window ------------------------------------------------------------------


@dataclass
class _Structure:
    """The sparse QP on ``L`` samples in stage order ``z_k = (d_k, x_{k+1})``.

    ``min 1/2 z' H z`` subject to ``E z = e`` (the dynamics) and ``lo <= G z <= hi``
    (one row per limit, sample and axis, normalised by the limit).
    """

    L: int
    n: int
    H: sparse.csr_matrix
    E: sparse.csr_matrix
    G: sparse.csr_matrix
    limits: dict[str, float]
    dt: float
    A: NDArray
    B: NDArray

    @property
    def na(self) -> int:
        """Number of axes (inputs) of the problem: 3, or 1 for one axis of a decoupled loop."""
        return self.B.shape[1]

    @property
    def block(self) -> int:
        return self.na + self.n

    @classmethod
    def build(cls, P: DiscreteSS, L: int, limits: Mapping[str, float], dt: float, w: float):
        n, na = P.n_states, P.n_inputs
        b = na + n
        I_L = sparse.identity(L, format="csr")
        # selections z -> d (na L) and z -> x_1..x_L (n L)
        Sd = sparse.kron(I_L, sparse.hstack([sparse.identity(na), sparse.csr_matrix((na, n))]))
        Sx = sparse.kron(I_L, sparse.hstack([sparse.csr_matrix((n, na)), sparse.identity(n)]))
        Sd, Sx = Sd.tocsr(), Sx.tocsr()
        out_w = np.ones(L)
        out_w[-1] = 0.0  # x_L gives the output at t0 + L, outside the window
        CtC = sparse.csr_matrix(P.C.T @ P.C)
        H = 2.0 * w * (Sd.T @ Sd) + 2.0 * (Sx.T @ sparse.kron(sparse.diags(out_w), CtC) @ Sx)
        E = Sx - sparse.kron(sparse.eye(L, k=-1), sparse.csr_matrix(P.A)) @ Sx
        E = E - sparse.kron(I_L, sparse.csr_matrix(P.B)) @ Sd
        rows = []
        S1 = sparse.eye(L, k=-1, format="csr")
        for name in LIMITS:
            if name not in limits:
                continue
            order = _ORDER[name]
            D = I_L
            for _ in range(order):
                D = D @ (I_L - S1)
            rows.append(sparse.kron(D, sparse.identity(na)) @ Sd / (limits[name] * dt**order))
        G = sparse.vstack(rows, format="csr") if rows else sparse.csr_matrix((0, L * b))
        return cls(L, n, H.tocsr(), E.tocsr(), G, dict(limits), dt, P.A, P.B)

    def bounds(
        self, ref_w: NDArray, shat_w: NDArray, cp: NDArray, x0: NDArray, tighten: float
    ) -> tuple[NDArray, NDArray, NDArray]:
        """``(e, lo, hi)``; ``cp = [c[t0-2], c[t0-1]]`` (2, na), ``x0`` the state at ``t0``."""
        e = np.zeros(self.n * self.L)
        e[: self.n] = self.A @ x0
        g_ext = np.vstack([cp, ref_w + shat_w])
        known = {
            "max_shift": shat_w,
            "max_speed": np.diff(g_ext, axis=0)[1:],
            "max_accel": np.diff(g_ext, n=2, axis=0),
        }
        lo, hi = [], []
        for name in LIMITS:
            if name not in self.limits:
                continue
            off = known[name].ravel() / (self.limits[name] * self.dt ** _ORDER[name])
            lo.append(-(1.0 - tighten) - off)
            hi.append((1.0 - tighten) - off)
        if not lo:
            return e, np.zeros(0), np.zeros(0)
        return e, np.concatenate(lo), np.concatenate(hi)

    def shift_of(self, z: NDArray) -> NDArray:
        """``d`` (L, na) from the stacked variables."""
        return z.reshape(self.L, self.block)[:, : self.na].copy()


@dataclass
class _Result:
    status: str
    z: NDArray | None
    y: NDArray | None
    iterations: int
    time: float
    polished: bool = False


class _InteriorPoint:
    """Mehrotra predictor-corrector on the banded structure of :class:`_Structure`.

    Each Newton system ``[H + G' W G, E'; E, 0]`` is solved through the banded
    positive-definite matrix ``H + G' W G + E' E / delta`` (LAPACK band Cholesky),
    then refined on the unregularised system; its bandwidth is about ``2 (3 + n)``,
    so one iteration costs ``O(L)``.
    """

    name = "interior-point"

    def __init__(self, st: _Structure, options: Mapping[str, Any]) -> None:
        opts = {"tol": 1e-12, "tol_dual": 1e-7, "max_iter": 200, "delta": 1e-8, "refine": 2}
        unknown = set(options) - set(opts)
        if unknown:
            raise InputError("solver_options", f"keys among {sorted(opts)}", sorted(unknown))
        opts.update(options)
        self.tol, self.max_iter = float(opts["tol"]), int(opts["max_iter"])
        self.tol_dual = float(opts["tol_dual"])
        self.delta, self.refine = float(opts["delta"]), int(opts["refine"])
        self.st = st
        self.Gs = sparse.vstack([st.G, -st.G], format="csr")
        self.GsT = self.Gs.T.tocsr()
        self.ET = st.E.T.tocsr()
        self.GtT = st.G.T.tocsr()
        EtE = (self.ET @ st.E).tocsr() / self.delta
        pattern = (st.H + st.G.T @ st.G + EtE).tocoo()
        self.bw = int(np.max(pattern.col - pattern.row)) if pattern.nnz else 0
        self.nz = st.H.shape[0]
        # band storage: entry (i, j), i <= j, of the upper band at (bw + i - j, j), flat
        base = (st.H + EtE).tocoo()
        up = base.col >= base.row
        self.base = np.zeros((self.bw + 1) * self.nz)
        np.add.at(self.base, self._flat(base.row[up], base.col[up]), base.data[up])
        # G' diag(W) G = T @ W: the outer product of each row of G, into the band
        Gc = st.G.tocsr()
        counts = np.diff(Gc.indptr)
        rows_t, cols_t, vals_t = [], [], []
        for a in range(int(counts.max(initial=0))):
            for b in range(int(counts.max(initial=0))):
                r = np.flatnonzero(counts > max(a, b))
                ia = Gc.indices[Gc.indptr[r] + a]
                ib = Gc.indices[Gc.indptr[r] + b]
                keep = ia <= ib
                rows_t.append(self._flat(ia[keep], ib[keep]))
                cols_t.append(r[keep])
                vals_t.append(Gc.data[Gc.indptr[r] + a][keep] * Gc.data[Gc.indptr[r] + b][keep])
        self.T = sparse.csr_matrix(
            (np.concatenate(vals_t), (np.concatenate(rows_t), np.concatenate(cols_t))),
            shape=(self.base.size, Gc.shape[0]),
        )

    def _flat(self, i: NDArray, j: NDArray) -> NDArray:
        return (self.bw + i - j) * self.nz + j

    def _factor(self, Wsum: NDArray):
        """The band Cholesky factor of ``H + G' W G + E' E / delta``."""
        ab = (self.base + self.T @ Wsum).reshape(self.bw + 1, self.nz)
        ab[self.bw] += 1e-14 * max(1.0, float(ab[self.bw].max()))
        return cholesky_banded(ab, lower=False, check_finite=False)

    def _kkt_solve(self, Wsum, chol, r1: NDArray, r2: NDArray) -> tuple[NDArray, NDArray]:
        """``[K11 E'; E 0] [dz; dv] = [r1; r2]``, ``K11 = H + G' W G``: regularised, refined."""
        st, dlt = self.st, self.delta
        E, G = st.E, st.G

        def reg(a, b):
            dz = cho_solve_banded((chol, False), a + self.ET @ b / dlt, check_finite=False)
            return dz, (E @ dz - b) / dlt

        dz, dv = reg(r1, r2)
        for _ in range(self.refine):
            e1 = r1 - st.H @ dz - self.GtT @ (Wsum * (G @ dz)) - self.ET @ dv
            e2 = r2 - E @ dz
            c1, c2 = reg(e1, e2)
            dz, dv = dz + c1, dv + c2
        return dz, dv

    def _direction(self, rc, s, lam, W, rd, re, ri, Wsum, chol):
        Gs = self.Gs
        r1 = -rd - self.GsT @ (rc / s + W * ri)
        dz, dv = self._kkt_solve(Wsum, chol, r1, -re)
        ds = -ri - Gs @ dz
        dl = (rc - lam * ds) / s
        return dz, dv, ds, dl

    def solve(self, e, lo, hi, warm=None) -> _Result:
        t_start = time.perf_counter()
        st, Gs = self.st, self.Gs
        H, E = st.H, st.E
        h = np.concatenate([hi, -lo])
        m = h.size
        z = np.zeros(self.nz)
        v = np.zeros(e.size)
        s = np.maximum(h - Gs @ z, 1.0)
        lam = np.ones(m)
        scale_h = 1.0 + np.max(np.abs(h), initial=0.0)
        scale_e = 1.0 + np.max(np.abs(e), initial=0.0)
        status = "maximum iterations reached"
        it = 0
        for it in range(1, self.max_iter + 1):  # noqa: B007
            rd = H @ z + self.ET @ v + self.GsT @ lam
            re = E @ z - e
            ri = Gs @ z + s - h
            mu = float(s @ lam) / m
            # the dual residual is measured against its terms: the Newton systems get
            # ill-conditioned (W spans many decades) as the iterates converge
            scale_d = 1.0 + max(
                np.max(np.abs(H @ z), initial=0.0),
                np.max(np.abs(self.GsT @ lam), initial=0.0),
                np.max(np.abs(self.ET @ v), initial=0.0),
            )
            primal_ok = (
                np.max(np.abs(re), initial=0.0) <= self.tol * scale_e
                and np.max(np.abs(ri), initial=0.0) <= self.tol * scale_h
                and mu <= self.tol
            )
            dual = np.max(np.abs(rd), initial=0.0) / scale_d
            if primal_ok and dual <= self.tol_dual:
                status = "solved"
                break
            if primal_ok and dual <= 1e-4:
                status = "solved inaccurate"  # the Newton systems lose accuracy from here
                break
            if mu > 1e30 or np.max(lam) > 1e30 or not np.isfinite(mu):
                status = "primal infeasible"
                break
            W = lam / s
            half = m // 2
            Wsum = W[:half] + W[half:]
            chol = self._factor(Wsum)

            args = (s, lam, W, rd, re, ri, Wsum, chol)
            dz, dv, ds, dl = self._direction(-s * lam, *args)
            a_aff = min(_step(s, ds), _step(lam, dl))
            mu_aff = float((s + a_aff * ds) @ (lam + a_aff * dl)) / m
            sigma = (mu_aff / mu) ** 3 if mu > 0 else 0.0
            dz, dv, ds, dl = self._direction(-s * lam + sigma * mu - ds * dl, *args)
            alpha = min(1.0, 0.995 * min(_step(s, ds), _step(lam, dl)))
            z += alpha * dz
            v += alpha * dv
            s += alpha * ds
            lam += alpha * dl
            if alpha < 1e-10 and it > 20:
                status = "primal infeasible"
                break
        half = m // 2
        y = np.concatenate([v, lam[:half] - lam[half:]])
        polished = False
        if status in _ACCEPTED and m:
            zp = self._polish(z, s, lam, e, h)
            if zp is not None:
                z, polished = zp, True
        return _Result(status, z, y, it, time.perf_counter() - t_start, polished=polished)

    def _polish(self, z, s, lam, e, h) -> NDArray | None:
        """The exact minimiser for the active set the interior point found, if it is better.

        The interior point leaves ``O(mu)`` errors along directions where the objective
        is flat (``weight_shift`` is tiny). With the rows where ``lam > s`` held as
        equalities the QP is an equality-constrained one, solved to rounding (banded,
        with refinement; dependent rows, e.g. a speed limit reached exactly by a full
        acceleration, are fine). The result is kept if every row holds and its
        objective is not above the interior point's: it is then the optimum for that
        active set, at least as good as the interior point, and exact.
        """
        obj_ipm = z @ (self.st.H @ z) * (1.0 + 1e-12) + 1e-300
        # two guesses of the active set: lam > s, and (where the multipliers are tiny,
        # e.g. where only weight_shift acts) a slack below 1e-3 of the normalised limit
        guess = lam > s
        zp = self._polish_from(guess, e, h, obj_ipm)
        other = s < 1e-3
        if zp is None and np.any(other != guess):
            zp = self._polish_from(other, e, h, obj_ipm)
        return zp

    def _polish_from(self, active, e, h, obj_ipm) -> NDArray | None:
        Gs, H = self.Gs, self.st.H
        scale = 1.0 + np.max(np.abs(h))
        active = active.copy()
        for _ in range(10):  # add the rows the guess missed, then solve again
            zp = self._equality_solve(active, e, h)
            if zp is None or zp @ (H @ zp) > obj_ipm:
                return None  # a row held that should not be: the interior point is better
            broken = Gs @ zp - h > self.tol * scale
            if not broken.any():
                return zp
            active |= broken
        return None

    def _equality_solve(self, active: NDArray, e: NDArray, h: NDArray) -> NDArray | None:
        """``min 1/2 z' H z`` with the dynamics and the ``active`` rows as equalities."""
        st, Gs, H = self.st, self.Gs, self.st.H
        half = h.size // 2
        scale = 1.0 + np.max(np.abs(h))
        idx = np.flatnonzero(active)
        wa = active.astype(float) / self.delta
        chol = self._factor(wa[:half] + wa[half:])
        C = sparse.vstack([st.E, Gs[idx]], format="csr")
        CT = C.T.tocsr()
        rhs = np.concatenate([e, h[idx]])

        def reg(a, b):
            dz = cho_solve_banded((chol, False), a + CT @ b / self.delta, check_finite=False)
            return dz, (C @ dz - b) / self.delta

        zp, yp = reg(np.zeros(self.nz), rhs)
        best = np.inf
        for _ in range(200):
            r1, r2 = -(H @ zp) - CT @ yp, rhs - C @ zp
            res = max(np.max(np.abs(r1)), np.max(np.abs(r2)))
            if res <= 1e-13 * scale or res > 0.9 * best:
                break
            best = res
            c1, c2 = reg(r1, r2)
            zp, yp = zp + c1, yp + c2
        if not np.all(np.isfinite(zp)):
            return None
        if np.max(np.abs(C @ zp - rhs), initial=0.0) > self.tol * scale:
            return None  # the active rows cannot all hold
        return zp


def _step(x: NDArray, dx: NDArray) -> float:
    """Largest step in (0, 1] keeping ``x + a dx >= 0``."""
    neg = dx < 0
    if not np.any(neg):
        return 1.0
    return float(min(1.0, np.min(-x[neg] / dx[neg])))


class _OSQP:
    """OSQP on the same structure, factorised once and re-bounded per window."""

    name = "osqp"

    def __init__(self, st: _Structure, options: Mapping[str, Any]) -> None:
        osqp = _import_osqp()
        settings = dict(DEFAULT_OSQP_OPTIONS)
        settings.update(options)
        self.st = st
        self.A = sparse.vstack([st.E, st.G], format="csc")
        self.n_eq = st.E.shape[0]
        self.solver = osqp.OSQP()
        zero = np.zeros(self.A.shape[0])
        self.solver.setup(
            sparse.triu(st.H, format="csc"), np.zeros(st.H.shape[0]), self.A, zero, zero, **settings
        )

    def solve(self, e, lo, hi, warm=None) -> _Result:
        self.solver.update(l=np.concatenate([e, lo]), u=np.concatenate([e, hi]))
        if warm is not None and warm[0] is not None:
            self.solver.warm_start(x=warm[0], y=warm[1])
        res = self.solver.solve(raise_error=False)
        info = res.info
        ok = res.x is not None and np.all(np.isfinite(res.x))
        return _Result(
            str(info.status),
            res.x if ok else None,
            res.y if ok and res.y is not None else None,
            int(info.iter),
            float(info.run_time),
            polished=info.status_polish == 1,
        )

    def shifted(self, r: _Result, keep: int) -> tuple:
        """Warm start for the window ``keep`` samples later (OSQP only)."""
        if r.z is None:
            return (None, None)
        st = self.st
        z = np.zeros_like(r.z)
        z[: -keep * st.block] = r.z[keep * st.block :]
        y = None
        if r.y is not None:
            y = np.zeros_like(r.y)
            y[: self.n_eq - keep * st.n] = r.y[keep * st.n : self.n_eq]
            rows = r.y[self.n_eq :].reshape(-1, st.L, st.na)
            ys = np.zeros_like(rows)
            ys[:, : st.L - keep] = rows[:, keep:]
            y[self.n_eq :] = ys.ravel()
        return (z, y)


class _Clarabel:
    """Clarabel (a maintained interior-point conic solver) on the same sparse QP.

    ``min 1/2 z' H z`` with the dynamics as a zero cone and the two-sided limit
    rows as a non-negative cone: ``[E; G; -G] z + s = [e; hi; -lo]``.
    """

    name = "clarabel"

    def __init__(self, st: _Structure, options: Mapping[str, Any]) -> None:
        try:
            import clarabel
        except ImportError as exc:
            raise OptionalDependencyError("clarabel", "qp", "limits on the setpoint") from exc
        self._clarabel = clarabel
        self.st = st
        self.A = sparse.vstack([st.E, st.G, -st.G], format="csc")
        self.P = sparse.triu(st.H, format="csc")
        self.n_eq, self.n_in = st.E.shape[0], st.G.shape[0]
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.tol_gap_abs = settings.tol_gap_rel = 1e-10
        settings.tol_feas = 1e-10
        for key, value in options.items():
            setattr(settings, key, value)
        self.settings = settings

    def solve(self, e, lo, hi, warm=None) -> _Result:
        cl = self._clarabel
        b = np.concatenate([e, hi, -lo])
        cones = [cl.ZeroConeT(self.n_eq), cl.NonnegativeConeT(2 * self.n_in)]
        solver = cl.DefaultSolver(
            self.P, np.zeros(self.P.shape[0]), self.A, b, cones, self.settings
        )
        t0 = time.perf_counter()
        sol = solver.solve()
        elapsed = time.perf_counter() - t0
        z = np.asarray(sol.x, dtype=float)
        raw = str(sol.status).split(".")[-1]
        status = {
            "Solved": "solved",
            "AlmostSolved": "solved inaccurate",
            "PrimalInfeasible": "primal infeasible",
            "AlmostPrimalInfeasible": "primal infeasible inaccurate",
        }.get(raw, raw)
        ok = status in _ACCEPTED and bool(np.all(np.isfinite(z)))
        y = None
        if ok:
            dual = np.asarray(sol.z, dtype=float)
            # one multiplier per two-sided row, as OSQP gives: upper minus lower
            y = np.concatenate(
                [
                    dual[: self.n_eq],
                    dual[self.n_eq : self.n_eq + self.n_in] - dual[self.n_eq + self.n_in :],
                ]
            )
        return _Result(status, z if ok else None, y, int(sol.iterations), elapsed)

    def shifted(self, r: _Result, keep: int) -> tuple:
        """No warm start (interior-point methods gain little from one)."""
        return (None, None)


_BACKENDS = {
    "interior-point": _InteriorPoint,
    "ipm": _InteriorPoint,
    "clarabel": _Clarabel,
    "osqp": _OSQP,
}


def _violation(q: dict[str, NDArray], limits: Mapping[str, float]) -> NDArray:
    """Largest relative excess ``|q| / limit - 1`` per axis; <= 0 where all hold."""
    worst = np.full(next(iter(q.values())).shape[1], -np.inf)
    for name, lim in limits.items():
        qv = q[name]
        if qv.shape[0]:
            worst = np.maximum(worst, np.max(np.abs(qv), axis=0) / lim - 1.0)
    return worst


def _feasible(q: dict[str, NDArray], limits: Mapping[str, float]) -> NDArray:
    """Per axis: every limit holds exactly (no tolerance)."""
    ok = np.ones(next(iter(q.values())).shape[1], dtype=bool)
    for name, lim in limits.items():
        ok &= np.all(np.abs(q[name]) <= lim, axis=0)
    return ok


def _combine_factor(q0: dict, q1: dict, limits: Mapping[str, float]) -> NDArray:
    """Smallest ``lam`` per axis with ``(1 - lam) q0 + lam q1`` within the limits.

    ``q1`` holds every limit; the rows are affine in the shift.
    """
    lam = np.zeros(next(iter(q0.values())).shape[1])
    for name, lim in limits.items():
        a, b = q0[name], q1[name]
        with np.errstate(divide="ignore", invalid="ignore"):
            up = np.where(a > lim, (a - lim) / (a - b), 0.0)
            dn = np.where(a < -lim, (-lim - a) / (b - a), 0.0)
        if a.shape[0]:
            lam = np.maximum(lam, np.max(np.maximum(up, dn), axis=0))
    return np.clip(np.nan_to_num(lam, nan=1.0), 0.0, 1.0)


_INFEASIBLE = {"primal infeasible", "primal infeasible inaccurate"}
_ACCEPTED = {"solved", "solved inaccurate"}


class _Infeasible(Exception):
    """A window without a solution; ``failure`` is set where the solver just failed."""

    def __init__(self, t0: int, status: str, failure: str | None = None):
        self.t0, self.status, self.failure = t0, status, failure


@dataclass
class _Stats:
    iterations: int = 0
    solve_time: float = 0.0
    windows: int = 0
    polished: int = 0
    repaired: int = 0
    statuses: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def _solve_window(
    solver: Any,
    ref_w: NDArray,
    shat_w: NDArray,
    cp: NDArray,
    x0: NDArray,
    warm: tuple | None,
    t0: int,
    stats: _Stats,
    label: str = "",
) -> tuple[NDArray, _Result]:
    """Solve one window; return its shift ``(L, na)`` that meets every limit exactly."""
    st = solver.st
    dt, limits = st.dt, st.limits
    e, lo, hi = st.bounds(ref_w, shat_w, cp, x0, _MARGIN)
    res = solver.solve(e, lo, hi, warm)
    _record(res, stats)
    stats.windows += 1
    status = res.status
    if status in _INFEASIBLE:
        raise _Infeasible(t0, status)
    if res.z is None:
        raise _Infeasible(t0, status)
    stats.polished += int(res.polished)
    s0 = shat_w + st.shift_of(res.z)

    def quantities(s):
        return _quantities(np.vstack([cp, ref_w + s]), s, dt)

    q0 = quantities(s0)
    if np.all(_feasible(q0, limits)):
        if status not in _ACCEPTED:
            stats.notes.append(
                f"window at sample {t0}{label}: the solver stopped with status {status!r}; "
                "the result meets the limits but may be suboptimal"
            )
        return s0, res
    # repair: a strictly feasible point from tighter limits, then move towards it; the
    # tighter QPs are solved by the interior point (reliable where OSQP was loose)
    viol = float(np.max(_violation(q0, limits)))
    repairer = solver if isinstance(solver, _InteriorPoint) else _repairer(solver)
    start = (res.z, res.y)
    tight_infeasible = False
    for mu in (max(_REPAIR_MARGIN, min(10.0 * viol, 1e-3)), 1e-3, 1e-2, 1e-1):
        e, lo, hi = st.bounds(ref_w, shat_w, cp, x0, mu)
        res1 = repairer.solve(e, lo, hi, start)
        _record(res1, stats)
        if res1.status in _INFEASIBLE:
            tight_infeasible = True
            break
        if res1.z is None:
            continue
        s1 = shat_w + st.shift_of(res1.z)
        q1 = quantities(s1)
        if not np.all(_feasible(q1, limits)):
            continue
        lam = _combine_factor(q0, q1, limits)
        s = s1
        for _ in range(60):
            s = (1.0 - lam[None, :]) * s0 + lam[None, :] * s1
            ok = _feasible(quantities(s), limits)
            if np.all(ok):
                break
            lam = np.minimum(np.where(ok, lam, lam + 0.5 * (1.0 - lam) + 1e-16), 1.0)
        else:  # pragma: no cover - lam reaches 1, where s1 is feasible
            s = s1
        stats.repaired += 1
        if viol > 1e-3:
            stats.notes.append(
                f"window at sample {t0}{label}: the {solver.name} result exceeded a limit by "
                f"{viol:.3g} (relative, status {status!r}); it was replaced by the nearest "
                "point towards a strictly feasible interior-point solution"
            )
        return s, res
    if tight_infeasible:
        raise _Infeasible(t0, "no strictly feasible point")
    raise _Infeasible(
        t0,
        status,
        f"the {solver.name} solver failed on the window starting at sample {t0}{label} "
        f"(status {status!r}): its result exceeds a limit by {viol:.3g} (relative) and no "
        "strictly feasible point was found; try solver_options={'max_iter': ...}",
    )


def _repairer(solver: Any) -> _InteriorPoint:
    if getattr(solver, "_repairer", None) is None:
        solver._repairer = _InteriorPoint(solver.st, {})
    return solver._repairer


def _record(res: _Result, stats: _Stats) -> None:
    stats.iterations += int(res.iterations)
    stats.solve_time += float(res.time)
    stats.statuses.append(str(res.status))


# -- feasibility diagnosis (error path only) -----------------------------------------------


def _lp_feasible(
    r: NDArray, limits: Mapping[str, float], dt: float, r0: float | None = None
) -> bool:
    """Whether one axis of the route admits a commanded setpoint within ``limits`` (HiGHS).

    ``r0``: the commanded setpoint before the flight (default ``r[0]``).
    """
    from scipy.optimize import linprog

    k = r.shape[0]
    r0 = r[0] if r0 is None else r0
    A, b = _difference_rows(k, r0, limits, dt)
    a = limits.get("max_shift")
    bounds = np.column_stack([r - a, r + a]) if a is not None else (None, None)
    if A is None:
        return True
    res = linprog(np.zeros(k), A_ub=A, b_ub=b, bounds=bounds, method="highs")
    return res.status == 0


def _difference_rows(k: int, r0: float, limits: Mapping[str, float], dt: float):
    """Two-sided normalised speed/acceleration rows ``A c <= b`` on ``c[0..k-1]``."""
    rows, rhs = [], []
    for name in ("max_speed", "max_accel"):
        if name not in limits:
            continue
        order = _ORDER[name]
        D = sparse.identity(k) - sparse.eye(k, k=-1)
        known = np.zeros(k)  # D c - known = the difference with c[-1] = c[-2] = r0
        known[0] = r0
        if order == 2:
            D = D - sparse.eye(k, k=-1) @ (sparse.identity(k) - sparse.eye(k, k=-1))
            if k > 1:
                known[1] = -r0
        scale = 1.0 / (limits[name] * dt**order)
        rows += [scale * D, -scale * D]
        rhs += [1.0 + scale * known, 1.0 - scale * known]
    if not rows:
        return None, None
    return sparse.vstack(rows, format="csr"), np.concatenate(rhs)


def _needed_shift(
    r: NDArray, limits: Mapping[str, float], dt: float, r0: float | None = None
) -> float | None:
    """Smallest ``max_shift`` (m) with which one axis is feasible (an LP), or None."""
    from scipy.optimize import linprog

    k = r.shape[0]
    A, b = _difference_rows(k, r[0] if r0 is None else r0, limits, dt)
    if A is None:
        return None
    A = sparse.hstack([A, sparse.csr_matrix((A.shape[0], 1))])
    eye = sparse.identity(k)
    col = -np.ones((k, 1))
    box = sparse.vstack([sparse.hstack([eye, col]), sparse.hstack([-eye, col])])
    A_ub = sparse.vstack([A, box], format="csr")
    b_ub = np.concatenate([b, r, -r])
    cost = np.zeros(k + 1)
    cost[-1] = 1.0
    res = linprog(cost, A_ub=A_ub, b_ub=b_ub, bounds=(None, None), method="highs")
    return float(res.x[-1]) if res.status == 0 else None


def _diagnose(
    ref: NDArray, limits: Mapping[str, float], dt: float, start: NDArray | None = None
) -> LimitsInfeasibleError | None:
    """The error to raise if the limits are infeasible for the route, else None."""
    start = ref[0] if start is None else start
    if "max_shift" not in limits or len(limits) == 1:
        return None  # c = r0 (no shift limit) or c = r (only the shift limit) is feasible
    found = []
    for ax in range(3):
        r = ref[:, ax]
        if _lp_feasible(r, limits, dt, start[ax]):
            continue
        lo, hi = -1, r.shape[0] - 1  # prefix 0..lo feasible, 0..hi infeasible
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if _lp_feasible(r[: mid + 1], limits, dt, start[ax]):
                lo = mid
            else:
                hi = mid
        found.append((hi, ax))
    if not found:
        return None
    hi, ax = min(found)
    r = ref[:, ax]
    prefix = r[: hi + 1]
    conflicts = tuple(
        f"{name} = {limits[name]:g} {_UNIT[name]}"
        for name in ("max_speed", "max_accel")
        if name in limits
        and (
            len(limits) == 2
            or _lp_feasible(prefix, {k: v for k, v in limits.items() if k != name}, dt, start[ax])
        )
    )
    if not conflicts:
        conflicts = tuple(
            f"{name} = {limits[name]:g} {_UNIT[name]}" for name in ("max_speed", "max_accel")
        )
    q = setpoint_quantities(ref[: hi + 1], np.zeros((hi + 1, 3)), dt, start)
    needed = _needed_shift(r, limits, dt, start[ax])
    hint = (
        f"the route there moves at {abs(q['max_speed'][hi, ax]):.4g} m/s and accelerates at "
        f"{abs(q['max_accel'][hi, ax]):.4g} m/s^2"
    )
    if needed is not None:
        hint += f"; axis {AXES[ax]} needs max_shift >= {needed:.4g} m with these limits"
    others = sorted({AXES[a] for _, a in found} - {AXES[ax]})
    if others:
        hint += f"; {'axes' if len(others) > 1 else 'axis'} {' and '.join(others)} "
        hint += f"{'are' if len(others) > 1 else 'is'} infeasible too"
    return LimitsInfeasibleError(
        "max_shift", limits["max_shift"], AXES[ax], hi, dt, conflicts, hint, needed
    )


# -- the public entry ------------------------------------------------------------------------


def _check_limit(name: str, value: float | None) -> float | None:
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(name, f"a positive number in {_UNIT[name]} or None", value) from None
    if not (np.isfinite(v) and v > 0):
        raise InputError(name, f"a positive finite number in {_UNIT[name]} or None", value)
    return v


def _check_window(window: int | tuple[int, int] | None, N: int) -> tuple[int, int]:
    if window is None:
        return N, N
    if isinstance(window, tuple):
        if len(window) != 2:
            raise InputError("window", "an int or a pair (length, keep)", window)
        length, keep = window
    else:
        length, keep = window, None
    if isinstance(length, bool) or not isinstance(length, (int, np.integer)) or length < 2:
        raise InputError("window", "an integer number of samples >= 2 (or None)", window)
    keep = max(1, int(length) // 2) if keep is None else keep
    if isinstance(keep, bool) or not isinstance(keep, (int, np.integer)) or not 1 <= keep <= length:
        raise InputError("window", f"keep between 1 and the length {length}", window)
    length = min(int(length), N)
    return length, min(int(keep), length)


def constrain_shift(
    P: DiscreteSS,
    ref: ArrayLike,
    s_hat: ArrayLike,
    dt: float,
    *,
    max_shift: float | None = None,
    max_speed: float | None = None,
    max_accel: float | None = None,
    weight_shift: float = 1e-6,
    window: int | tuple[int, int] | None = None,
    solver: str = "interior-point",
    solver_options: Mapping[str, Any] | None = None,
    start: ArrayLike | None = None,
) -> ConstrainedShift:
    """The shift closest in nominal output to ``s_hat`` whose commanded setpoint meets the limits.

    Solves ``min sum_{t>=1} |P (s - s_hat)|^2 + weight_shift sum_t |s - s_hat|^2``
    subject to, per axis and for every sample ``t = 0 .. N-1`` with ``c = ref + s``
    and ``c[-1] = c[-2] = ref[0]``: ``|s[t]| <= max_shift``,
    ``|c[t] - c[t-1]| / dt <= max_speed``, ``|c[t] - 2 c[t-1] + c[t-2]| / dt^2 <=
    max_accel`` (see the module doc for the formulation and the guarantee).

    Parameters
    ----------
    P
        The learner's nominal closed loop (3 inputs, 3 outputs, ``D = 0``, period ``dt``);
        a :class:`~pmol.models.vehicle.VehicleModel` is accepted too (its ``discrete``).
    ref
        Route ``(N, 3)`` (m).
    s_hat
        The learned shift ``(N, 3)`` (m).
    dt
        Sample period (s).
    max_shift, max_speed, max_accel
        Limits (m, m/s, m/s^2) on every axis; ``None`` leaves that limit out.
    weight_shift
        Weight ``w >= 0`` of ``|s - s_hat|^2`` (dimensionless, relative to the output term).
    window
        ``None``: one QP over the whole flight. ``W`` (int): receding windows of ``W``
        samples, keeping the first ``W // 2``; ``(W, keep)`` sets both. The shift at
        sample ``t`` then uses data at most ``W - 1`` samples ahead (module doc).
    solver
        ``"interior-point"`` (default, no extra package): a primal-dual interior-point
        method on the banded sparse QP with an exact active-set polish (KKT residual
        about 1e-11). ``"clarabel"`` (extra ``pmol[qp]``): the Clarabel interior-point
        solver on the same sparse QP, an independent maintained solver: measured the
        same optimal cost to 1e-9 relative at 1.2 to 1.9 times the time, with
        shifts differing by up to 1e-3 m along directions where the cost is flat (no
        polish). ``"osqp"``:
        OSQP (ADMM, extra ``pmol[qp]``) on the same sparse QP, warm started from window
        to window; first-order, so it can need many iterations on this ill-conditioned
        problem (its result is repaired to meet the limits all the same).
    start
        The commanded setpoint before the flight (m), where the vehicle rests:
        ``c[-1] = c[-2] = start`` (default ``ref[0]``; a route that jumps at ``t_0``,
        such as a step route, starts from its start point, not its first sample).
    solver_options
        Settings of the solver: for ``"osqp"`` OSQP's, overriding
        :data:`DEFAULT_OSQP_OPTIONS`; for ``"interior-point"`` ``tol`` (1e-12, primal
        residuals and complementarity, relative), ``tol_dual`` (1e-7, dual residual,
        relative), ``max_iter`` (200), ``delta`` (1e-8, regularisation of the dynamics
        rows) and ``refine`` (2, refinement steps per Newton system).

    Returns
    -------
    ConstrainedShift

    Raises
    ------
    LimitsInfeasibleError
        (an :class:`~pmol.errors.InputError`) where no setpoint meets the limits; it names
        the limit, the axis and the first sample where it cannot hold.
    LearningError
        Where a receding window is too short to stay feasible, or the solver fails.
    OptionalDependencyError
        With ``solver="osqp"``, if ``osqp`` is not installed (``pip install "pmol[qp]"``).
    """
    t_start = time.perf_counter()
    P = getattr(P, "discrete", P)
    if not isinstance(P, DiscreteSS):
        raise InputError("P", "a DiscreteSS (or VehicleModel) closed loop", type(P).__name__)
    if (P.n_inputs, P.n_outputs) != (3, 3):
        raise InputError(
            "P", "a closed loop with 3 inputs and 3 outputs", (P.n_outputs, P.n_inputs)
        )
    if np.any(P.D != 0):
        raise ModelError(
            f"{P.name}: the closed loop must be strictly proper (D = 0): a setpoint at t moves "
            "the position from t + 1 on"
        )
    dt = sample_period("dt", dt)
    check_dt(P.dt, float(dt), "constrain_shift: the model P and the data")
    dt = float(dt)
    ref = np.asarray(ref, dtype=float)
    s_hat = np.asarray(s_hat, dtype=float)
    if ref.ndim != 2 or ref.shape[1] != 3 or ref.shape[0] < 1:
        raise InputError("ref", "an array of shape (N, 3) with N >= 1", ref.shape)
    if s_hat.shape != ref.shape:
        raise InputError("s_hat", f"an array of shape {ref.shape} (as ref)", s_hat.shape)
    for name, arr in (("ref", ref), ("s_hat", s_hat)):
        if not np.all(np.isfinite(arr)):
            bad = int(np.argmax(~np.all(np.isfinite(arr), axis=1)))
            raise InputError(name, "finite values", f"non-finite at sample {bad}")
    w = float(weight_shift)
    if not (np.isfinite(w) and w >= 0):
        raise InputError("weight_shift", "a finite number >= 0", weight_shift)
    given = {
        "max_shift": _check_limit("max_shift", max_shift),
        "max_speed": _check_limit("max_speed", max_speed),
        "max_accel": _check_limit("max_accel", max_accel),
    }
    limits = {k: v for k, v in given.items() if v is not None}
    N = ref.shape[0]
    length, keep = _check_window(window, N)
    if solver not in _BACKENDS:
        raise InputError("solver", f"one of {list(SOLVERS)}", solver)
    backend = _BACKENDS[solver]
    if solver == "osqp":
        _import_osqp()
    settings = dict(solver_options or {})

    start = ref[0].copy() if start is None else np.asarray(start, dtype=float).reshape(3)
    if not np.all(np.isfinite(start)):
        raise InputError("start", "a finite point (3,) in m", start.tolist())
    q_hat = setpoint_quantities(ref, s_hat, dt, start)
    stats = _Stats()
    if np.all(_feasible(q_hat, limits)):
        shift = s_hat.copy()
        status = "not needed"
    else:
        try:
            with _single_thread_blas():
                shift = _receding(
                    backend, P, ref, s_hat, dt, limits, w, settings, length, keep, stats, start
                )
        except _Infeasible as exc:
            err = _diagnose(ref, limits, dt, start)
            if err is not None:
                raise err from None
            if exc.failure is not None:
                raise LearningError(exc.failure) from None
            if length < N:
                raise LearningError(
                    f"the receding window starting at sample {exc.t0} (t = {exc.t0 * dt:.6g} s) "
                    f"has no feasible solution: windows of {length} samples (keeping {keep}) are "
                    "too short to foresee the limits (the whole flight is feasible); use a "
                    "longer window"
                ) from None
            raise LearningError(
                f"the {solver} solver finds the limits infeasible (status {exc.status!r}) but a "
                "feasibility "
                "check (an LP) finds a setpoint that meets them: the limits leave almost no room; "
                "relax them slightly"
            ) from None
        status = _worst(stats.statuses)
    q = setpoint_quantities(ref, shift, dt, start)
    if not np.all(_feasible(q, limits)):  # pragma: no cover - guaranteed by the windows
        raise LearningError("internal error: the constrained shift exceeds a limit")
    activity = []
    for name, lim in limits.items():
        for ax in range(3):
            a = np.abs(q[name][:, ax])
            activity.append(
                LimitActivity(
                    limit=name,
                    axis=AXES[ax],
                    bound=lim,
                    active_samples=int(np.sum(a >= lim * (1.0 - ACTIVE_RTOL))),
                    peak_before=float(np.max(np.abs(q_hat[name][:, ax]))),
                    peak_after=float(np.max(a)),
                )
            )
    info = SolverInfo(
        solver=backend.name,
        status=status,
        iterations=stats.iterations,
        time=time.perf_counter() - t_start,
        solve_time=stats.solve_time,
        objective=shift_objective(P, shift, s_hat, w),
        windows=stats.windows,
        polished=stats.polished,
        repaired=stats.repaired,
        notes=tuple(stats.notes),
    )
    return ConstrainedShift(
        shift=shift,
        activity=tuple(activity),
        solver=info,
        cost_unconstrained=tracking_cost(P, ref, s_hat, start),
        cost_constrained=tracking_cost(P, ref, shift, start),
        limits=given,
    )


_RANK = {"solved": 0, "solved inaccurate": 1}


def _worst(statuses: list[str]) -> str:
    main = [s for s in statuses if s in _RANK] or statuses or ["not needed"]
    return max(main, key=lambda s: _RANK.get(s, 2))


def _axis_groups(P: DiscreteSS) -> list[tuple[list[int], DiscreteSS]]:
    """Independent sub-problems: one per axis where ``P`` is decoupled, else all three.

    The states are split into the connected components of ``A``'s sparsity graph; a
    component fed by input ``j`` and read only by output ``j`` (or by none) belongs to
    axis ``j``. Any component that links two axes keeps the problem whole. The
    objective and the limits are then separable, so the split gives the same optimum
    with a three times narrower band.
    """
    n = P.n_states
    A, B, C = P.A, P.B, P.C
    whole = [([0, 1, 2], P)]
    if n == 0:
        return whole
    from scipy.sparse.csgraph import connected_components

    graph = sparse.csr_matrix((np.abs(A) + np.abs(A.T)) > 0)
    count, label = connected_components(graph, directed=False)
    states: list[list[int]] = [[], [], []]
    for c in range(count):
        idx = np.flatnonzero(label == c)
        ins = np.flatnonzero(np.any(B[idx] != 0, axis=0))
        outs = np.flatnonzero(np.any(C[:, idx] != 0, axis=1))
        if ins.size == 0 or outs.size == 0:
            continue  # moves no output from rest
        if ins.size > 1 or np.any(outs != ins[0]):
            return whole
        states[int(ins[0])].extend(idx.tolist())
    groups = []
    for j in range(3):
        idx = np.array(sorted(states[j]), dtype=int)
        sub = DiscreteSS(
            A[np.ix_(idx, idx)],
            B[idx][:, [j]],
            C[[j]][:, idx],
            np.zeros((1, 1)),
            P.dt,
            f"{P.name}[{AXES[j]}]",
        )
        groups.append(([j], sub))
    return groups


def _receding(
    backend: Any,
    P: DiscreteSS,
    ref: NDArray,
    s_hat: NDArray,
    dt: float,
    limits: Mapping[str, float],
    w: float,
    settings: Mapping[str, Any],
    length: int,
    keep: int,
    stats: _Stats,
    start: NDArray,
) -> NDArray:
    shift = np.empty_like(s_hat)
    groups = _axis_groups(P)
    for axes, sub in groups:
        label = f" (axis {AXES[axes[0]]})" if len(groups) > 1 else ""
        shift[:, axes] = _receding_group(
            backend,
            sub,
            ref[:, axes],
            s_hat[:, axes],
            dt,
            limits,
            w,
            settings,
            length,
            keep,
            stats,
            label,
            start[axes],
        )
    return shift


def _receding_group(
    backend: Any,
    P: DiscreteSS,
    ref: NDArray,
    s_hat: NDArray,
    dt: float,
    limits: Mapping[str, float],
    w: float,
    settings: Mapping[str, Any],
    length: int,
    keep: int,
    stats: _Stats,
    label: str = "",
    start: NDArray | None = None,
) -> NDArray:
    N, na = ref.shape
    shift = np.empty_like(s_hat)
    c_ext = np.empty((N + 2, na))  # c[-2], c[-1], c[0], ...
    c_ext[:2] = ref[0] if start is None else start
    x = np.zeros(P.n_states)
    qps: dict[int, Any] = {}
    warm: tuple | None = None
    t0 = 0
    while t0 < N:
        L = min(length, N - t0)
        last = t0 + L >= N
        k = L if last else keep
        if L not in qps:
            qps[L] = backend(_Structure.build(P, L, limits, dt, w), settings)
            warm = None if L != length else warm
        qp = qps[L]
        s_w, res = _solve_window(
            qp,
            ref[t0 : t0 + L],
            s_hat[t0 : t0 + L],
            c_ext[t0 : t0 + 2],
            x,
            warm,
            t0,
            stats,
            label,
        )
        shift[t0 : t0 + k] = s_w[:k]
        c_ext[t0 + 2 : t0 + 2 + k] = ref[t0 : t0 + k] + s_w[:k]
        if not last:
            d = s_w[:k] - s_hat[t0 : t0 + k]
            _, x = P.run(d, x0=x, return_state=True)
            warm = qp.shifted(res, k) if hasattr(qp, "shifted") else None
        t0 += k
    return shift
