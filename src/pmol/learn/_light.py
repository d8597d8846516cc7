r"""Light closed-loop models for real data: a rough inverse is all learning needs.

Per axis, from position setpoint ``u`` to position ``y`` (m), continuous time, sampled
with a zero-order hold at ``dt``, each with a dead time ``tau`` (s, fractional samples by
linear interpolation of the held input):

``"delay"``
    ``e^{-tau s}``: a unit gain with the measured delay (``tau`` only).
``"lag1"``
    ``K e^{-tau s} / (T s + 1)``.
``"lag2"``
    ``K e^{-tau s} w^2 / (s^2 + 2 zeta w s + w^2)``.

:func:`fit_light` fits one kind by output error on one or more segments of a flight (the
residual of each segment is counted from :data:`SETTLE` s after its start unless the
segment starts at rest), with each segment's initial state estimated (linear in the
residual, solved inside every evaluation: variable projection), the input before a
segment held at its first value, on the data averaged down to :data:`FIT_DT` (the same
moving average on ``u`` and ``y``: no delay between them). Parameters are bounded
(:data:`BOUNDS`); a fit that ends on a bound the kind cannot reach by turning into a
simpler one (:data:`SUSPECT_BOUNDS`: a gain of 0.5 or 2, the lightest damping, the slowest
mode, the longest lag or dead time) says so (:attr:`LightModel.at_bound`): the family does
not describe the data there, and the learner (:func:`~pmol.learn.learn_from_data`)
prefers the others. The fit is scored by the NRMSE fit of the position and of the
tracking error ``u - y`` (:attr:`LightModel.fit`, :attr:`LightModel.error_fit`, %).

A :class:`LightModel` gives its discrete state space (:meth:`LightModel.discrete`, the
delay as a chain of states), its response (:meth:`LightModel.run`) and frequency response.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares
from scipy.signal import lfilter

from pmol.errors import InputError
from pmol.lti import DiscreteSS, expm_small

__all__ = [
    "KINDS",
    "BOUNDS",
    "SUSPECT_BOUNDS",
    "SETTLE",
    "FIT_DT",
    "LightModel",
    "fit_light",
    "nrmse",
]

#: The kinds of light model, simplest first.
KINDS = ("delay", "lag1", "lag2")
#: Parameter bounds: dead time (s), gain, time constant (s), natural frequency (rad/s),
#: damping ratio.
BOUNDS = {
    "tau": (0.0, 1.5),
    "K": (0.5, 2.0),
    "T": (0.01, 5.0),
    "w": (0.2, 60.0),
    "zeta": (0.05, 3.0),
}
#: The bounds a fit may not end on without saying so (name -> "lo" / "hi"): those where the
#: model does not simply become a simpler kind (no dead time, no lag, a mode faster than the
#: sampling resolves, an overdamped mode are that, and are not listed).
SUSPECT_BOUNDS = {"K": ("lo", "hi"), "T": ("hi",), "w": ("lo",), "zeta": ("lo",),
                  "tau": ("hi",)}  # fmt: skip
#: Relative distance to a bound (of the bound's span) that counts as on it.
BOUND_TOL = 1e-3
#: A segment that does not start at rest is scored from this long after its start (s).
SETTLE = 1.0
#: Fits run on the data averaged down to this period (s) at most: the loops they describe
#: roll off below 2 Hz, and a fit at 50 Hz costs half of one at 100 Hz.
FIT_DT = 0.02

_PARAMS = {"delay": ("tau",), "lag1": ("tau", "K", "T"), "lag2": ("tau", "K", "w", "zeta")}


def nrmse(y: ArrayLike, yhat: ArrayLike) -> float:
    """NRMSE fit (%): ``100 (1 - |y - yhat| / |y - mean(y)|)``; -inf for a constant ``y``."""
    y = np.asarray(y, dtype=float)
    yhat = np.asarray(yhat, dtype=float)
    den = float(np.linalg.norm(y - y.mean()))
    if den == 0.0:
        return -math.inf
    return 100.0 * (1.0 - float(np.linalg.norm(y - yhat)) / den)


def _tf(kind: str, p: dict[str, float], num=(), den=()) -> tuple[NDArray, NDArray]:
    """Continuous numerator and denominator (highest power first), without the dead time."""
    if kind == "tf":
        return np.asarray(num, dtype=float), np.asarray(den, dtype=float)
    if kind == "delay":
        return np.array([1.0]), np.array([1.0])
    if kind == "lag1":
        return np.array([p["K"]]), np.array([p["T"], 1.0])
    w, z = p["w"], p["zeta"]
    return np.array([p["K"] * w * w]), np.array([1.0, 2.0 * z * w, w * w])


def _zoh_core(kind: str, p: dict[str, float], dt: float, num=(), den=()
              ) -> tuple[NDArray, NDArray, NDArray, NDArray]:  # fmt: skip
    """ZOH state space of the rational part (controllable canonical form)."""
    num, den = _tf(kind, p, num, den)
    n = den.size - 1
    if n == 0:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[num[0] / den[0]]])
    num, den = num / den[0], den / den[0]
    d_direct = 0.0
    if num.size == den.size:  # biproper: the direct term, then the strictly proper rest
        d_direct = float(num[0])
        num = (
            np.trim_zeros(num - d_direct * den, "f")[-(den.size - 1) :]
            if num.size > 1
            else np.zeros(1)
        )
    Ac = np.zeros((n, n))
    Ac[0, :] = -den[1:]
    Ac[1:, :-1] = np.eye(n - 1)
    Bc = np.zeros((n, 1))
    Bc[0, 0] = 1.0
    Cc = np.zeros((1, n))
    Cc[0, n - num.size :] = num  # strictly proper: num of degree < n
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = Ac * dt
    M[:n, n:] = Bc * dt
    E = expm_small(M)
    return E[:n, :n], E[:n, n:], Cc, np.array([[d_direct]])


def _delay_weights(tau: float, dt: float) -> tuple[int, float]:
    """``tau / dt`` as whole samples ``m`` and a fraction ``f`` in ``[0, 1)`` (a delay within
    1e-9 of a sample is that sample: no fraction of either sign from rounding)."""
    x = tau / dt
    m = int(math.floor(x + 1e-9))
    f = x - m
    return m, (0.0 if f < 1e-9 else f)


def _delayed(u: NDArray, tau: float, dt: float, before: float | None = None) -> NDArray:
    """``u(t - tau)`` on the grid, the input before the start held at ``before``
    (default ``u[0]``)."""
    m, f = _delay_weights(tau, dt)
    pad = np.concatenate([np.full(m + 1, u[0] if before is None else before), u])
    a = pad[1 : u.size + 1]  # u[k - m]
    b = pad[0 : u.size]  # u[k - m - 1]
    return (1.0 - f) * a + f * b


@dataclass(frozen=True)
class LightModel:
    """One light model of one axis (see the module doc)."""

    kind: str
    params: tuple[tuple[str, float], ...]
    dt: float
    fit: float = math.nan
    error_fit: float = math.nan
    n_samples: int = 0
    num: tuple[float, ...] = ()
    den: tuple[float, ...] = ()
    #: The parameters that ended on a bound of :data:`SUSPECT_BOUNDS` (``"zeta"``, ...).
    at_bound: tuple[str, ...] = ()

    @property
    def p(self) -> dict[str, float]:
        """The parameters by name."""
        return dict(self.params)

    @property
    def tau(self) -> float:
        """Dead time (s)."""
        return self.p["tau"]

    @property
    def dc_gain(self) -> float:
        """Steady-state gain."""
        if self.kind == "tf":
            return float(self.num[-1] / self.den[-1]) if self.den[-1] != 0 else math.inf
        return 1.0 if self.kind == "delay" else self.p["K"]

    @classmethod
    def from_tf(cls, num, den, dt: float, tau: float = 0.0) -> LightModel:
        """An identified continuous transfer function ``num / den`` (highest power first)
        with a dead time ``tau`` (s), as a light model of kind ``"tf"``."""
        return cls("tf", (("tau", float(tau)),), float(dt), num=tuple(float(v) for v in num),
                   den=tuple(float(v) for v in den))  # fmt: skip

    def describe(self) -> str:
        """One line: kind and parameters with units."""
        if self.kind == "tf":
            return f"identified (order {len(self.den) - 1}, DC gain {self.dc_gain:.3g})"
        p = self.p
        units = {"tau": "s", "K": "", "T": "s", "w": "rad/s", "zeta": ""}
        parts = [f"{k} {v:.3g}{(' ' + units[k]) if units[k] else ''}" for k, v in p.items()]
        flag = f"; at its bound: {', '.join(self.at_bound)}" if self.at_bound else ""
        return f"{self.kind} ({', '.join(parts)}{flag})"

    def _filter(self) -> tuple[NDArray, NDArray]:
        """Discrete transfer function ``b/a`` (in ``z^-1``) of the rational part."""
        A, B, C, D = _zoh_core(self.kind, self.p, self.dt, self.num, self.den)
        n = A.shape[0]
        if n == 0:
            return np.array([D[0, 0]]), np.array([1.0])
        a = np.poly(A)
        # numerator: C adj(zI - A) B + D a; via Markov parameters
        h = [D[0, 0]]
        x = B[:, 0]
        for _ in range(n):
            h.append(float(C[0] @ x))
            x = A @ x
        b = np.convolve(a, h)[: n + 1]
        return b, a

    def run(self, u: ArrayLike, zi_basis: bool = False, y0: float | None = None
            ) -> NDArray | tuple[NDArray, NDArray]:  # fmt: skip
        """Response to ``u`` (``(N,)`` m) from rest: at the steady state of the input
        ``u[0]`` held before the start, or (``y0``) at rest at the position ``y0`` (the
        input before the start ``y0 / dc_gain``: a vehicle on the ground, a hover).

        With ``zi_basis``, also the ``(N, n)`` free responses of the rational part's
        states (the initial-state basis of an output-error fit).
        """
        u = np.asarray(u, dtype=float)
        b, a = self._filter()
        dc = float(np.sum(b) / np.sum(a))
        before = u[0] if y0 is None else float(y0) / dc
        ud = _delayed(u, self.tau, self.dt, before)
        y = lfilter(b, a, ud - before) + dc * before
        if not zi_basis:
            return y
        n = a.size - 1
        basis = np.zeros((u.size, n))
        for i in range(n):
            zi = np.zeros(n)
            zi[i] = 1.0
            basis[:, i] = lfilter(b, a, np.zeros(u.size), zi=zi)[0]
        return y, basis

    def predict(self, u: ArrayLike, y: ArrayLike, fit: ArrayLike | None = None,
                at_rest: bool = False) -> NDArray:  # fmt: skip
        """The response to ``u`` over a segment whose measured positions are ``y``: from
        rest at ``u[0]`` when ``at_rest``, else with the initial state fitted (least
        squares) on the samples where ``fit`` is true (default all, from :data:`SETTLE` s)."""
        u = np.asarray(u, dtype=float)
        y = np.asarray(y, dtype=float)
        yhat, basis = self.run(u, zi_basis=True, y0=y[0] if at_rest else None)
        if at_rest or not basis.shape[1]:
            return yhat
        if fit is None:
            fit = np.zeros(u.size, dtype=bool)
            fit[min(int(round(SETTLE / self.dt)), u.size // 4) :] = True
        fit = np.asarray(fit, dtype=bool)
        if np.count_nonzero(fit) < basis.shape[1]:
            return yhat
        coef, *_ = np.linalg.lstsq(basis[fit], (y - yhat)[fit], rcond=None)
        return yhat + basis @ coef

    def discrete(self, name: str = "light") -> DiscreteSS:
        """The model as a :class:`~pmol.lti.DiscreteSS` (the dead time as states)."""
        A, B, C, D = _zoh_core(self.kind, self.p, self.dt, self.num, self.den)
        n = A.shape[0]
        m, f = _delay_weights(self.tau, self.dt)
        nd = m + 1 if f > 0 else m  # states u[k-1] .. u[k-m-1]
        N = n + nd
        Aa = np.zeros((N, N))
        Ba = np.zeros((N, 1))
        if nd:
            Ba[n, 0] = 1.0
            for j in range(1, nd):
                Aa[n + j, n + j - 1] = 1.0
        # the rational part's input w[k] = (1 - f) u[k - m] + f u[k - m - 1]
        cw = np.zeros(N)
        dw = 0.0
        for lag, wt in ((m, 1.0 - f), (m + 1, f)):
            if wt == 0.0:
                continue
            if lag == 0:
                dw += wt
            else:
                cw[n + lag - 1] += wt
        if n:
            Aa[:n, :n] = A
            Aa[:n, :] += B @ cw[None, :]
            Ba[:n, 0] += B[:, 0] * dw
            Ca = np.zeros((1, N))
            Ca[0, :n] = C[0]
            Ca[0, :] += D[0, 0] * cw
            Da = np.array([[D[0, 0] * dw]])
        else:  # pure delay: y = w
            Ca = cw[None, :] * D[0, 0]
            Da = np.array([[dw * D[0, 0]]])
        return DiscreteSS(Aa, Ba, Ca, Da, self.dt, name=name)

    def frequency_response(self, f_hz: ArrayLike) -> NDArray[np.complex128]:
        """Continuous-time response at ``f_hz`` (Hz), dead time included."""
        s = 2j * np.pi * np.asarray(f_hz, dtype=float)
        num, den = _tf(self.kind, self.p, self.num, self.den)
        return np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * self.tau)


def _unpack(kind: str, x: NDArray) -> dict[str, float]:
    return dict(zip(_PARAMS[kind], (float(v) for v in x), strict=False))


def _residuals(kind, x, dt, segments, scored):
    model = LightModel(kind, tuple(_unpack(kind, x).items()), dt)
    out = []
    for (u, y), sc in zip(segments, scored, strict=False):
        yhat, basis = model.run(u, zi_basis=True, y0=y[0] if sc.start_at_rest else None)
        r = y - yhat
        if basis.shape[1] and not sc.start_at_rest:
            # initial state by least squares on the scored samples (variable projection)
            Bs = basis[sc.slice]
            coef, *_ = np.linalg.lstsq(Bs, r[sc.slice], rcond=None)
            r = r - basis @ coef
        out.append(r[sc.slice])
    return np.concatenate(out)


@dataclass(frozen=True)
class _Scored:
    slice: slice
    start_at_rest: bool


def _average_down(x: NDArray, q: int) -> NDArray:
    """``x`` averaged over ``q`` samples and taken every ``q``-th (the first sample kept
    as it is: a rest before a take-off stays a rest)."""
    if q == 1 or x.size < 2 * q:
        return x
    n = (x.size // q) * q
    avg = x[:n].reshape(-1, q).mean(axis=1)
    avg[0] = x[0]
    return avg


def _grid_starts(kind: str, dt: float, segments, scored, keep: int = 3) -> list[NDArray]:
    """A coarse grid over the parameters; the ``keep`` best points start local searches."""
    taus = [0.0, 0.05, 0.15, 0.3, 0.5, 0.8]
    grids = {
        "delay": [[t] for t in taus],
        "lag1": [[t, 1.0, T] for t in taus for T in (0.1, 0.3, 0.7, 1.5)],
        "lag2": [[t, 1.0, w, z] for t in taus for w in (0.7, 1.5, 3.0, 6.0, 12.0)
                 for z in (0.4, 0.7, 1.0)],
    }[kind]  # fmt: skip
    costs = []
    for g in grids:
        x = np.array(g, dtype=float)
        costs.append((float(np.sum(_residuals(kind, x, dt, segments, scored) ** 2)), x))
    costs.sort(key=lambda c: c[0])
    return [c[1] for c in costs[:keep]]


def fit_light(
    kind: str,
    segments: list[tuple[ArrayLike, ArrayLike]],
    dt: float,
    *,
    at_rest: list[bool] | None = None,
    where: str = "model",
) -> LightModel:
    """Fit one light model (see the module doc) on ``segments`` of one axis.

    Parameters
    ----------
    kind
        One of :data:`KINDS`.
    segments
        ``[(u, y), ...]``: setpoint and position (m) of each segment, finite.
    dt
        Sample period (s).
    at_rest
        Per segment: it starts at rest (the vehicle still at its first position ``y[0]``,
        e.g. on the ground before a take-off: no initial state to estimate, scored from the
        first sample).
    where
        Name in error messages.
    """
    if kind not in KINDS:
        raise InputError(where, f"one of {', '.join(KINDS)}", kind)
    segs, scored = [], []
    at_rest = at_rest or [False] * len(segments)
    q = max(1, int(FIT_DT / dt + 1e-9))
    fdt = dt * q
    settle = int(round(SETTLE / fdt))
    for (u, y), rest in zip(segments, at_rest, strict=False):
        u = _average_down(np.asarray(u, dtype=float), q)
        y = _average_down(np.asarray(y, dtype=float), q)
        if (
            u.size < 8
            or u.size != y.size
            or not (np.all(np.isfinite(u)) and np.all(np.isfinite(y)))
        ):
            continue
        start = 0 if rest else min(settle, u.size // 4)
        segs.append((u, y))
        scored.append(_Scored(slice(start, u.size), bool(rest)))
    if not segs:
        raise InputError(where, "at least one finite segment of 8 samples or more", "none")
    names = _PARAMS[kind]
    lo = np.array([BOUNDS[n][0] for n in names])
    hi = np.array([BOUNDS[n][1] for n in names])
    if "w" in names:  # a mode the sampling resolves: at most half the Nyquist frequency
        k = names.index("w")
        hi[k] = max(lo[k] * 2, min(hi[k], 0.5 * math.pi / fdt))
    sol = None
    for x0 in _grid_starts(kind, fdt, segs, scored):
        x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
        r = least_squares(
            lambda x: _residuals(kind, x, fdt, segs, scored),
            x0,
            bounds=(lo, hi),
            x_scale="jac",
            max_nfev=60 * (len(names) + 1),
        )
        if sol is None or r.cost < sol.cost:
            sol = r
    params = tuple(_unpack(kind, sol.x).items())
    tol = BOUND_TOL * (hi - lo)
    sides = {"lo": sol.x <= lo + tol, "hi": sol.x >= hi - tol}
    at_bound = tuple(n for j, n in enumerate(names)
                     if any(sides[side][j] for side in SUSPECT_BOUNDS.get(n, ())))  # fmt: skip
    model = LightModel(kind, params, fdt)
    ys, yh, es, eh = [], [], [], []
    for (u, y), sc in zip(segs, scored, strict=False):
        yhat, basis = model.run(u, zi_basis=True, y0=y[0] if sc.start_at_rest else None)
        r = y - yhat
        if basis.shape[1] and not sc.start_at_rest:
            coef, *_ = np.linalg.lstsq(basis[sc.slice], r[sc.slice], rcond=None)
            yhat = yhat + basis @ coef
        ys.append(y[sc.slice])
        yh.append(yhat[sc.slice])
        es.append((u - y)[sc.slice])
        eh.append((u - yhat)[sc.slice])
    y_all, yh_all = np.concatenate(ys), np.concatenate(yh)
    e_all, eh_all = np.concatenate(es), np.concatenate(eh)
    return LightModel(
        kind,
        params,
        dt,
        fit=nrmse(y_all, yh_all),
        error_fit=nrmse(e_all, eh_all),
        n_samples=int(y_all.size),
        at_bound=at_bound,
    )
