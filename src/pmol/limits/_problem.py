r"""The banded QP that every limits problem is: formulation, sparse matrices, bounded quantities.

A shift ``s`` (``(L, nu)``, m) drives a model ``G`` (``x[k+1] = A x[k] + B s[k]``,
``y[k] = C x[k] + D s[k]``) and is added to a route ``r``: the vehicle is commanded
``c = r + s``. Every problem of this package is

.. math::

    \min_s \; \sum_k m_k |W (q_k - (G d)_k)|^2 + \sum_k |R^{1/2} (d_k - p_k)|^2

over the deviation ``d = s - s_c`` from a centre ``s_c`` (the learned shift, or the last
trial's), subject to, per axis and sample,

* ``|s[k]| <= max_shift`` (m),
* ``|c[k] - c[k-1]| / dt <= max_speed`` (m/s),
* ``|c[k] - 2 c[k-1] + c[k-2]| / dt^2 <= max_accel`` (m/s^2),
* ``y_lo <= y_free[k] + (G d)[k] <= y_hi`` (predicted outputs, optional),

with ``c[-1], c[-2]`` given (the vehicle at rest at its start point, or what an earlier
window committed) and ``G``'s state at the first sample ``x0`` given.

Formulation. The variables are ``d`` and the states of ``G`` driven by ``d``, in stage
order ``z = (d_0, x_1, d_1, x_2, ..., d_{L-1}, x_L)``. The dynamics are sparse equality
rows ``E z = e``, the objective ``1/2 z' H z + f' z`` is block-banded (``C' W' W C`` per
sample), and each bound is one sparse row per sample and channel (the shift, a first
or a second difference, an output), normalised by its bound: ``lo <= F z <= hi``. Every
matrix has ``O(L)`` non-zeros; nothing ``L x L`` is formed. The matrices depend only on
the model, the horizon, the weights and which bounds are present (:class:`BandedQP`);
the data enter through the vectors (:meth:`BandedQP.vectors`), so receding windows of
one length share one structure (and one symbolic factorisation).

The limits problem (:func:`pmol.limits.constrain_shift`) is the case
``G = P`` (the nominal closed loop), ``s_c = s_hat``, ``q = 0``, ``p = 0``, ``R = w I``,
``m_0 = 0``; norm-optimal ILC with constraints
(:func:`pmol.limits.solve_tracking_qp`) is ``s_c = s_prev``,
``q = y_target - y0 - G s_prev``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import sparse

from pmol.errors import InputError
from pmol.lti import DiscreteSS

LIMITS = ("max_shift", "max_speed", "max_accel")
ORDER = {"max_shift": 0, "max_speed": 1, "max_accel": 2}
UNIT = {"max_shift": "m", "max_speed": "m/s", "max_accel": "m/s^2"}

ACTIVE_RTOL = 1e-6
"""A limit counts as active at a sample where the quantity is within this relative distance."""


# -- the bounded quantities ------------------------------------------------------------------


def quantities(ext: NDArray, shift: NDArray, dt: float) -> dict[str, NDArray]:
    """``shift``, speed and acceleration from ``ext = [c[-2], c[-1], c[0], ...]``.

    The one evaluation every check of this package uses (zero tolerance is applied to
    exactly these numbers).
    """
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
        Route and shift, ``(N, k)`` (m).
    dt
        Sample period (s).
    start
        The commanded setpoint before the flight (m, default ``ref[0]``).

    Returns
    -------
    dict
        ``{"max_shift": s, "max_speed": v, "max_accel": a}``, each ``(N, k)``:
        ``s[t]`` (m), ``v[t] = (c[t] - c[t-1]) / dt`` (m/s) and
        ``a[t] = ((c[t] - c[t-1]) - (c[t-1] - c[t-2])) / dt^2`` (m/s^2), with
        ``c[-1] = c[-2] = start`` (at rest at the start point).
    """
    ref = np.asarray(ref, dtype=float)
    shift = np.asarray(shift, dtype=float)
    c = ref + shift
    s0 = ref[:1] if start is None else np.asarray(start, dtype=float).reshape(1, -1)
    return quantities(np.vstack([s0, s0, c]), shift, dt)


def shift_objective(
    P: DiscreteSS, shift: ArrayLike, s_hat: ArrayLike, weight_shift: float
) -> float:
    """The limits QP's objective ``sum_{t>=1} |P (s - s_hat)|^2 + w sum_t |s - s_hat|^2`` (m^2)."""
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


# -- the sparse structure --------------------------------------------------------------------


def _select(L: int, block: int, offset: int, width: int) -> sparse.csr_matrix:
    """Rows ``k * width + i`` pick column ``k * block + offset + i`` (``k < L``, ``i < width``)."""
    rows = np.arange(L * width)
    k, i = np.divmod(rows, width) if width else (rows, rows)
    cols = k * block + offset + i
    return sparse.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(L * width, L * block))


def _difference(L: int, order: int) -> sparse.csr_matrix:
    """``order``-th backward difference on ``L`` samples (earlier samples taken as zero)."""
    eye = sparse.identity(L, format="csr")
    D = eye
    for _ in range(order):
        D = D @ (eye - sparse.eye(L, k=-1, format="csr"))
    return D.tocsr()


@dataclass
class QPData:
    """The vectors of one QP: ``min 1/2 z'Hz + f'z + const``, ``E z = e``, ``lo <= F z <= hi``."""

    f: NDArray
    e: NDArray
    lo: NDArray
    hi: NDArray
    const: float = 0.0


@dataclass(frozen=True)
class RowBlock:
    """One kind of bound in ``F``: rows ``start:stop``, ``channels`` per sample from ``first``."""

    name: str
    start: int
    stop: int
    channels: int
    first: int
    scale: NDArray  # per channel: the normalisation (the limit, or the output bound's size)


class BandedQP:
    """The matrices of the banded QP on ``L`` samples (module doc).

    Parameters
    ----------
    G
        The model driven by the shift (``nu`` inputs, ``ny`` outputs, period ``dt``).
    L
        Horizon (samples).
    dt
        Sample period (s).
    limits
        ``{"max_shift": a, "max_speed": v, "max_accel": A}`` (any subset; m, m/s, m/s^2).
    input_weight
        ``R``: ``(nu,)`` diagonal weight of ``|d - p|^2`` (>= 0).
    output_weight
        ``W``: ``(ny, ny)`` (or ``(ny,)`` diagonal) weight of the output residual.
    output_mask
        ``m``: ``(L,)`` weight per sample of the output term (default 1 from sample 1 on,
        0 at sample 0, which no shift moves when ``D = 0``), or ``(L, ny)``: per sample and
        output channel (``|diag(m_k)^(1/2) W r_k|^2``).
    output_scale
        ``(ny,)`` normalisation of the output bound rows, ``nan`` for a channel without
        bounds; ``None``: no output bounds.
    """

    def __init__(
        self,
        G: DiscreteSS,
        L: int,
        *,
        dt: float,
        limits: Mapping[str, float],
        input_weight: ArrayLike,
        output_weight: ArrayLike | None = None,
        output_mask: ArrayLike | None = None,
        output_scale: ArrayLike | None = None,
    ) -> None:
        n, nu, ny = G.n_states, G.n_inputs, G.n_outputs
        b = nu + n
        self.L, self.n, self.nu, self.ny, self.block = L, n, nu, ny, b
        self.dt = float(dt)
        self.limits = {k: float(limits[k]) for k in LIMITS if k in limits}
        self.A, self.B, self.C, self.D = G.A, G.B, G.C, G.D
        self.direct = bool(np.any(G.D != 0))
        Sd = _select(L, b, 0, nu)
        Sx = _select(L, b, nu, n)
        # x_k for k = 0..L-1 (x_0 is data: its row block is zero here)
        Xprev = (sparse.kron(sparse.eye(L, k=-1), sparse.identity(n)) @ Sx).tocsr()
        Y = sparse.kron(sparse.identity(L), sparse.csr_matrix(G.C)) @ Xprev
        if self.direct:
            Y = Y + sparse.kron(sparse.identity(L), sparse.csr_matrix(G.D)) @ Sd
        self.Y = Y.tocsr()  # y_k = Y z + (C x0 at k = 0)
        self.Sd = Sd
        r = np.broadcast_to(np.asarray(input_weight, dtype=float), (nu,))
        W = np.eye(ny) if output_weight is None else np.asarray(output_weight, dtype=float)
        if W.ndim == 1:
            W = np.diag(W)
        self.W = W
        if output_mask is None:
            mask = np.ones(L)
            mask[0] = 0.0 if not self.direct else 1.0
        else:
            mask = np.asarray(output_mask, dtype=float)
        self.mask = mask
        if mask.ndim == 2:  # a weight per sample and output channel: W' diag(m_k) W
            blocks = np.einsum("ci,kc,cj->kij", W, mask, W)  # one (ny, ny) block per sample
            self.M = sparse.bsr_matrix(
                (blocks, np.arange(L), np.arange(L + 1)), shape=(L * ny, L * ny)
            ).tocsr()
        else:
            self.M = sparse.kron(sparse.diags(mask), sparse.csr_matrix(W.T @ W)).tocsr()
        YtM = (self.Y.T @ self.M).tocsr()
        self._YtM = YtM
        self.Rd = sparse.kron(sparse.identity(L), sparse.diags(r)).tocsr()
        H = 2.0 * (YtM @ self.Y) + 2.0 * (Sd.T @ self.Rd @ Sd)
        self.H = H.tocsr()
        E = Sx - sparse.kron(sparse.eye(L, k=-1), sparse.csr_matrix(G.A)) @ Sx
        self.E = (E - sparse.kron(sparse.identity(L), sparse.csr_matrix(G.B)) @ Sd).tocsr()
        rows, blocks, at = [], [], 0
        for name in LIMITS:
            if name not in self.limits:
                continue
            order = ORDER[name]
            scale = np.full(nu, self.limits[name] * self.dt**order)
            Dk = sparse.kron(_difference(L, order), sparse.identity(nu)) @ Sd
            rows.append(Dk / scale[0])
            blocks.append(RowBlock(name, at, at + L * nu, nu, 0, scale))
            at += L * nu
        self.y_channels = np.zeros(0, dtype=int)
        if output_scale is not None:
            ys = np.broadcast_to(np.asarray(output_scale, dtype=float), (ny,))
            ch = np.flatnonzero(np.isfinite(ys))
            first = 0 if self.direct else 1
            if ch.size and first < L:
                self.y_channels = ch
                pick = np.concatenate([k * ny + ch for k in range(first, L)])
                scale = ys[ch]
                Yb = self.Y[pick]
                Yb = sparse.diags(np.tile(1.0 / scale, L - first)) @ Yb
                rows.append(Yb)
                blocks.append(RowBlock("outputs", at, at + pick.size, ch.size, first, scale))
                at += pick.size
        self.F = sparse.vstack(rows, format="csr") if rows else sparse.csr_matrix((0, L * b))
        self.blocks = tuple(blocks)

    @property
    def n_variables(self) -> int:
        """Number of variables ``L (nu + n)``."""
        return self.L * self.block

    def vectors(
        self,
        *,
        x0: NDArray,
        centre: NDArray,
        c_known: NDArray | None = None,
        cp: NDArray | None = None,
        q: NDArray | None = None,
        p: NDArray | None = None,
        y_free: NDArray | None = None,
        y_lo: ArrayLike | None = None,
        y_hi: ArrayLike | None = None,
        tighten: float = 0.0,
    ) -> QPData:
        """The vectors of the QP for one horizon of data.

        Parameters
        ----------
        x0
            ``(n,)`` state of ``G`` driven by ``d`` at the first sample.
        centre
            ``(L, nu)`` the centre ``s_c`` (``s = s_c + d``; m).
        c_known
            ``(L, nu)`` ``ref + s_c`` (needed with speed or acceleration limits).
        cp
            ``(2, nu)`` the commanded ``c[-2], c[-1]`` before the horizon.
        q
            ``(L, ny)`` output target for ``G d`` (default 0).
        p
            ``(L, nu)`` input target for ``d`` (default 0).
        y_free, y_lo, y_hi
            ``(L, ny)`` output without ``d`` and its bounds (broadcastable; output bounds only).
        tighten
            Relative tightening of every bound (the rows are normalised: ``1`` is the bound).
        """
        L, nu, ny = self.L, self.nu, self.ny
        e = np.zeros(self.n * L)
        e[: self.n] = self.A @ x0
        yc = np.zeros((L, ny))
        yc[0] = self.C @ x0
        qq = np.zeros((L, ny)) if q is None else np.asarray(q, dtype=float)
        pp = np.zeros((L, nu)) if p is None else np.asarray(p, dtype=float)
        res = (qq - yc).ravel()
        f = -2.0 * (self._YtM @ res) - 2.0 * (self.Sd.T @ (self.Rd @ pp.ravel()))
        const = float(res @ (self.M @ res) + pp.ravel() @ (self.Rd @ pp.ravel()))
        lo, hi = [], []
        for blk in self.blocks:
            if blk.name == "outputs":
                ch = self.y_channels
                yf = np.broadcast_to(np.asarray(y_free, dtype=float), (L, ny))
                yl = np.broadcast_to(np.asarray(y_lo, dtype=float), (L, ny))
                yh = np.broadcast_to(np.asarray(y_hi, dtype=float), (L, ny))
                base = (yf + yc)[blk.first :, ch]
                scale = blk.scale
                lo.append(((yl[blk.first :, ch] - base) / scale + tighten).ravel())
                hi.append(((yh[blk.first :, ch] - base) / scale - tighten).ravel())
                continue
            if blk.name == "max_shift":
                known = np.asarray(centre, dtype=float)
            else:
                ext = np.vstack([cp, c_known])
                known = np.diff(ext, axis=0)[1:] if blk.name == "max_speed" else None
                if blk.name == "max_accel":
                    known = np.diff(ext, n=2, axis=0)
            off = known.ravel() / blk.scale[0]
            lo.append(-(1.0 - tighten) - off)
            hi.append((1.0 - tighten) - off)
        if not lo:
            return QPData(f, e, np.zeros(0), np.zeros(0), const)
        return QPData(f, e, np.concatenate(lo), np.concatenate(hi), const)

    def decision(self, z: NDArray) -> NDArray:
        """``d`` ``(L, nu)`` from the stacked variables."""
        return z.reshape(self.L, self.block)[:, : self.nu].copy()

    def objective(self, z: NDArray, data: QPData) -> float:
        """``1/2 z'Hz + f'z + const`` (the objective of the module doc)."""
        return float(0.5 * z @ (self.H @ z) + data.f @ z + data.const)


def check_limit_value(name: str, value: float | None) -> float | None:
    """A limit as given (``None``: not given) checked to be positive and finite."""
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(name, f"a positive number in {UNIT[name]} or None", value) from None
    if not (np.isfinite(v) and v > 0):
        raise InputError(name, f"a positive finite number in {UNIT[name]} or None", value)
    return v


@dataclass(frozen=True)
class Limits:
    """The limits on a shift: the fields of a scenario's ``[limits]`` table.

    Attributes
    ----------
    max_shift, max_speed, max_accel
        Limits (m, m/s, m/s^2) on every axis of the shift and of the commanded setpoint's
        speed and acceleration; ``None`` leaves that limit out (checked positive and
        finite here, naming the field).
    geofence_min, geofence_max, max_overshoot
        Output bounds (m, a number or one per axis) on the predicted flight: the geofence
        box (absolute positions) and how far it may leave the range of the route and its
        start point (checked with the route, :func:`~pmol.limits.output_box`).
    """

    max_shift: float | None = None
    max_speed: float | None = None
    max_accel: float | None = None
    geofence_min: Any = None
    geofence_max: Any = None
    max_overshoot: Any = None

    def __post_init__(self) -> None:
        for name in LIMITS:
            object.__setattr__(self, name, check_limit_value(name, getattr(self, name)))

    @property
    def setpoint(self) -> dict[str, float]:
        """The setpoint limits given, by name (``max_shift``, ``max_speed``, ``max_accel``)."""
        return {k: getattr(self, k) for k in LIMITS if getattr(self, k) is not None}

    @property
    def bounded(self) -> bool:
        """Whether any output bound (geofence, overshoot) is given."""
        return any(v is not None for v in (self.geofence_min, self.geofence_max,
                                             self.max_overshoot))  # fmt: skip
