r"""Norm-optimal ILC on a linear time-varying (LTV) model, re-linearised every trial.

The laws of :mod:`pmol.ilc` are designed once on one LTI closed loop ``P``.
A nonlinear vehicle on an aggressive route is not one LTI loop: tilted, fast and
with its rotors far from hover, its small-signal response changes along the
route. Here the loop is linearised about the trajectory the last trial flew ::

    x[t+1] = A_t x[t] + B_t u[t],     y[t] = C_t x[t]      (deviations, x[0] = 0)

(:class:`LtvModel`; for RotorPy by :func:`pmol.sim.rotorpy.linearize_flight`),
and the shift update of trial ``j`` is the norm-optimal one on that model ::

    du = argmin ||e - Pa du||^2 + lam ||du||^2 + mu ||D du||^2,   s_{j+1} = Q (s_j + du)

on the ``N - 1`` reachable samples, as :mod:`pmol.ilc` (``e = h[1:]``,
``u = s[:N-1]``, the last shift sample held), with the lifted LTV map
``Pa[t, s] = C_{t+1} A_t ... A_{s+1} B_s`` (``s <= t``; lower block-triangular,
not Toeplitz). :meth:`LtvModel.lifted` builds it densely (``O(N^2)`` memory, for
checks); :func:`ltv_norm_optimal` solves the same minimiser exactly by a
time-varying Riccati recursion on the state ``[x[t], u[t-1]]``, linear in ``N``.
For an LTI model both equal the LTI law's update to rounding (the tests check
this on pmol's linear simulator).

:class:`LtvIlcLaw` is an :class:`~pmol.ilc.IlcLaw` whose ``update(s, h)``
re-linearises about the setpoint flown (the route plus ``s``) before solving, so
:func:`pmol.ilc.run_trials` runs it unchanged (it skips the convergence
check, with a note: the LTI conditions do not apply; :attr:`LtvIlcLaw.time_invariant`).
The linearisation is about the model's flight of the setpoint flown (for RotorPy
a deterministic re-simulation), not about the measured positions, so the
measurement noise does not enter the model.

Measured (``benchmarks/results/ilc/ltv.md``): on a 2 m/s figure-eight (8 s at
100 Hz) the LTV law reaches 0.6 mm RMS after 3 trials where the same law on the
hover linearisation is at 2.1 mm (Crazyflie with a payload) and 0.9 mm
(Hummingbird), 5-6x lower after 2 trials; its first update, linearised about the
no-learning flight that is far from the route, is worse than the hover model's.
Cost per update: one re-simulation and ``N (2 n + 2 m)`` batched one-sample
flights for the Jacobians (1-3 s for 800 samples), 0.1 s for the recursion.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.ilc._laws import Q_EDGES, IlcLaw, as_q_filter
from pmol.ilc._trials import TrialsResult, run_trials
from pmol.lti import DiscreteSS
from pmol.models import VehicleModel
from pmol.validate import nonnegative


@dataclass(frozen=True, eq=False)
class LtvModel:
    """A linear time-varying loop over one trial of ``N`` samples, strictly proper.

    Attributes
    ----------
    A
        ``(N - 1, n, n)``: ``x[t+1] = A_t x[t] + B_t u[t]``, ``t = 0 .. N - 2``.
    B
        ``(N - 1, n, m)``.
    C
        ``(N, p, n)``: ``y[t] = C_t x[t]`` (a ``(p, n)`` matrix is repeated).
    dt
        Sample period (s).
    outputs
        ``(N, p)`` or ``None``: the nonlinear flight the model was linearised about
        (deviations, m), when the linearisation flew it (the trust region reuses it).
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    dt: float
    outputs: NDArray[np.float64] | None = None

    def __post_init__(self) -> None:
        A = np.asarray(self.A, dtype=float)
        B = np.asarray(self.B, dtype=float)
        C = np.asarray(self.C, dtype=float)
        if A.ndim != 3 or A.shape[1] != A.shape[2] or A.shape[0] < 1:
            raise InputError("A", "an array (N - 1, n, n), N >= 2", A.shape)
        M, n = A.shape[:2]
        if B.ndim != 3 or B.shape[:2] != (M, n):
            raise InputError("B", f"an array ({M}, {n}, m)", B.shape)
        if C.ndim == 2:
            C = np.broadcast_to(C, (M + 1, *C.shape))
        if C.ndim != 3 or C.shape[0] != M + 1 or C.shape[2] != n:
            raise InputError("C", f"an array ({M + 1}, p, {n}) or (p, {n})", C.shape)
        for key, val in (("A", A), ("B", B), ("C", C)):
            if not np.all(np.isfinite(val)):
                raise InputError(key, "finite entries", "non-finite entries")
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "B", B)
        object.__setattr__(self, "C", C)
        object.__setattr__(self, "dt", float(self.dt))
        if self.outputs is not None:
            y = np.asarray(self.outputs, dtype=float)
            if y.shape != (M + 1, C.shape[1]) or not np.all(np.isfinite(y)):
                raise InputError("outputs", f"a finite array ({M + 1}, {C.shape[1]})", y.shape)
            object.__setattr__(self, "outputs", y)

    @classmethod
    def from_discrete(cls, system: DiscreteSS | VehicleModel, samples: int) -> LtvModel:
        """The LTI ``system`` (``D = 0``) repeated over ``samples`` samples."""
        ss = system.discrete if isinstance(system, VehicleModel) else system
        if not isinstance(ss, DiscreteSS):
            raise InputError("system", "a DiscreteSS or a VehicleModel", type(system))
        if np.any(ss.D != 0):
            raise InputError("system", "a strictly proper system (D = 0)", "D != 0")
        N = int(samples)
        if N < 2:
            raise InputError("samples", "at least 2 samples", samples)
        M = N - 1
        return cls(
            np.broadcast_to(ss.A, (M, *ss.A.shape)).copy(),
            np.broadcast_to(ss.B, (M, *ss.B.shape)).copy(),
            ss.C,
            ss.dt,
        )

    @property
    def samples(self) -> int:
        """Trial length ``N``."""
        return self.A.shape[0] + 1

    @property
    def n_states(self) -> int:
        return self.A.shape[1]

    @property
    def n_inputs(self) -> int:
        return self.B.shape[2]

    @property
    def n_outputs(self) -> int:
        return self.C.shape[1]

    def response(self, u: ArrayLike) -> NDArray[np.float64]:
        """Output ``y`` ``(N, p)`` for the input ``u`` ``(N, m)`` from ``x[0] = 0``.

        ``y[0] = 0``; ``u[N - 1]`` moves no sample of the trial.
        """
        u = np.asarray(u, dtype=float)
        N, m = self.samples, self.n_inputs
        if u.shape != (N, m):
            raise InputError("u", f"an array of shape ({N}, {m})", u.shape)
        y = np.zeros((N, self.n_outputs))
        x = np.zeros(self.n_states)
        for t in range(N - 1):
            x = self.A[t] @ x + self.B[t] @ u[t]
            y[t + 1] = self.C[t + 1] @ x
        return y

    def lifted(self) -> NDArray[np.float64]:
        """Dense ``Pa`` ``(p (N-1), m (N-1))`` on the reachable samples, sample-major.

        ``Pa @ u[:N-1].ravel() == response(u)[1:].ravel()``. ``O(N^2)`` memory: for
        checks and short trials.
        """
        M, n, m, p = self.samples - 1, self.n_states, self.n_inputs, self.n_outputs
        out = np.zeros((M * p, M * m))
        X = np.zeros((n, M * m))  # column block s: x[t + 1] for a unit u[s]
        for t in range(M):
            X[:, : t * m] = self.A[t] @ X[:, : t * m]
            X[:, t * m : (t + 1) * m] = self.B[t]
            out[t * p : (t + 1) * p, : (t + 1) * m] = self.C[t + 1] @ X[:, : (t + 1) * m]
        return out


def ltv_norm_optimal(
    model: LtvModel, e: ArrayLike, lam: float, mu: float = 0.0
) -> NDArray[np.float64]:
    """The norm-optimal update ``du`` ``(N - 1, m)`` on ``model`` for the advanced error ``e``.

    Minimises ``||e - Pa du||^2 + lam ||du||^2 + mu ||D du||^2`` (``D`` the first
    difference, ``du[-1] = 0``) exactly, by a backward Riccati recursion on
    ``z[t] = [x[t], du[t-1]]`` and a forward pass: ``O(N (n + m)^3)``.

    Parameters
    ----------
    model
        The LTV loop over a trial of ``N`` samples.
    e
        ``(N - 1, p)``: the error at ``t = 1 .. N - 1`` (m).
    lam, mu
        Weights (dimensionless, ``lam > 0`` unless every ``C_{t+1} B_t`` has full column rank).
    """
    lam = nonnegative("lam", lam)
    mu = nonnegative("mu", mu)
    e = np.asarray(e, dtype=float)
    M, n, m, p = model.samples - 1, model.n_states, model.n_inputs, model.n_outputs
    if e.shape != (M, p):
        raise InputError("e", f"an array of shape ({M}, {p})", e.shape)
    nz = n + m
    # w = [x, u_prev, u]; z_next = F w = [A x + B u, u]; residual e - G w
    Eu = np.zeros((m, nz + m))
    Eu[:, nz:] = np.eye(m)
    Ed = Eu.copy()
    Ed[:, n:nz] = -np.eye(m)
    Hreg = lam * (Eu.T @ Eu) + mu * (Ed.T @ Ed)
    Ks = np.empty((M, m, nz))
    ks = np.empty((M, m))
    F = np.zeros((M, nz, nz + m))
    F[:, :n, :n] = model.A
    F[:, :n, nz:] = model.B
    F[:, n:, nz:] = np.eye(m)
    P = np.zeros((nz, nz))
    pv = np.zeros(nz)
    for t in range(M - 1, -1, -1):
        C1 = model.C[t + 1]
        G = np.zeros((p, nz + m))
        G[:, :n] = C1 @ model.A[t]
        G[:, nz:] = C1 @ model.B[t]
        Ft = F[t]
        Q = G.T @ G + Hreg + Ft.T @ P @ Ft
        q = G.T @ e[t] + Ft.T @ pv
        Quu, Quz = Q[nz:, nz:], Q[nz:, :nz]
        try:
            sol = np.linalg.solve(Quu, np.concatenate([-Quz, q[nz:, None]], axis=1))
        except np.linalg.LinAlgError:
            raise InputError("lam", "a positive weight (C B is singular)", lam) from None
        K, k = sol[:, :nz], sol[:, nz]
        Ks[t], ks[t] = K, k
        P = Q[:nz, :nz] + Quz.T @ K
        P = 0.5 * (P + P.T)
        pv = q[:nz] + K.T @ q[nz:]
    du = np.empty((M, m))
    z = np.zeros(nz)
    for t in range(M):
        du[t] = Ks[t] @ z + ks[t]
        z = F[t] @ np.concatenate([z, du[t]])
    return du


Linearizer = Callable[[NDArray[np.float64]], LtvModel]
#: ``predict(setpoint_dev (N, 3)) -> pos_dev (N, 3)``: the nonlinear model's flight (m)
Predictor = Callable[[NDArray[np.float64]], NDArray[np.float64]]


@dataclass(frozen=True, eq=False)
class LtvIlcLaw(IlcLaw):
    """Norm-optimal ILC re-linearised each trial about the last trial's flight.

    Build it with :meth:`design_ltv`. ``update(s, h)`` linearises the loop about
    the setpoint flown, ``route + s`` (deviations from the start point), with
    ``linearize`` and applies :func:`ltv_norm_optimal`; then ``Q`` and the held
    last sample, as every law. ``model`` (an LTI nominal loop) gives ``dt`` and a
    name only. The models used are kept in ``history`` (one per update).

    Attributes
    ----------
    route
        ``(N, 3)`` the route (deviation from the start point, m).
    linearize
        ``linearize(setpoint_dev (N, 3)) -> LtvModel``.
    history
        The :class:`LtvModel` of each update so far (``N n^2`` numbers each: 1.8 MB
        for 800 samples of a quadrotor's 17 states).
    """

    route: NDArray[np.float64] | None = None
    linearize: Linearizer | None = None
    history: list = field(default_factory=list, repr=False)
    predict: Predictor | None = None
    max_raises: int = 6
    steps: list = field(default_factory=list, repr=False)
    first_update: str = "linearised"

    @classmethod
    def design_ltv(
        cls,
        nominal: VehicleModel,
        route: ArrayLike,
        linearize: Linearizer,
        *,
        lam: float = 1e-4,
        mu: float = 0.0,
        q: Any = None,
        q_edges: str = "mirror",
        predict: Predictor | None = None,
        max_raises: int = 6,
        first_update: str = "linearised",
    ) -> LtvIlcLaw:
        """The law for ``route`` ``(N, 3)`` (m, deviations), linearised by ``linearize``.

        Parameters
        ----------
        nominal
            An LTI model of the vehicle (its ``dt`` and name are used).
        route
            The route flown every trial, deviation from the start point (m).
        linearize
            ``linearize(setpoint_dev) -> LtvModel`` about the flight of that
            setpoint (e.g. :func:`rotorpy_linearizer`).
        lam, mu
            Norm-optimal weights (dimensionless).
        q, q_edges
            Robust filter and its ends, as :meth:`IlcLaw.design`.
        predict
            ``predict(setpoint_dev) -> pos_dev``, the nonlinear model's flight (e.g.
            :func:`rotorpy_predictor`). With it every update is a trust region
            (Levenberg-Marquardt): ``lam`` is raised tenfold (up to ``max_raises``
            times) until the error the model predicts for the next trial,
            ``h - (f(r + s + du) - f(r + s))``, is below the measured one; if none
            passes, the shift is kept. A full step on a linearisation can diverge
            where the rotors saturate (measured: a 2.8 m/s, 8.7 m/s^2 route on the
            Crazyflie, RMS error 130 -> 188 -> 338 mm over trials 1-3 without it).
            The ``lam`` of each update is in :attr:`steps` (``inf``: kept).
        max_raises
            Tenfold raises of ``lam`` tried before the shift is kept (>= 0).
        first_update
            ``"linearised"`` (every update on the linearisation) or ``"nominal"``: the
            first update on ``nominal`` (an LTI model: the no-learning flight it would
            linearise about is far from the route), the later ones linearised.
            Measured (``benchmarks/results/ilc/ltv.md``, payload): trials 1-3 at 34.7,
            2.08, 0.61 mm linearised, 22.5, 0.96, 0.60 mm nominal first.
        """
        if not isinstance(nominal, VehicleModel):
            raise InputError("nominal", "a VehicleModel", type(nominal))
        if not callable(linearize):
            raise InputError("linearize", "a callable setpoint_dev -> LtvModel", linearize)
        r = np.asarray(route, dtype=float)
        if r.ndim != 2 or r.shape[1] != 3 or r.shape[0] < 2 or not np.all(np.isfinite(r)):
            raise InputError("route", "a finite array (N, 3), N >= 2", r.shape)
        if q_edges not in Q_EDGES:
            raise InputError("q_edges", f"one of {list(Q_EDGES)}", q_edges)
        gains = {"lam": nonnegative("lam", lam), "mu": nonnegative("mu", mu)}
        if first_update not in ("linearised", "nominal"):
            raise InputError("first_update", 'one of ["linearised", "nominal"]', first_update)
        if predict is not None and not callable(predict):
            raise InputError("predict", "None or a callable setpoint_dev -> pos_dev", predict)
        if not (isinstance(max_raises, int) and 0 <= max_raises <= 30):
            raise InputError("max_raises", "a whole number 0 .. 30", max_raises)
        return cls(
            kind="norm-optimal-ltv",
            model=nominal,
            q=as_q_filter(q, nominal.dt),
            gains=gains,
            filter=None,
            q_edges=q_edges,
            route=r.copy(),
            linearize=linearize,
            predict=predict,
            max_raises=max_raises,
            first_update=first_update,
        )

    def update(self, s: ArrayLike, h: ArrayLike, rollout: Any = None) -> NDArray[np.float64]:
        """The next shift ``(N, 3)`` (m): re-linearise about ``route + s``, then the update.

        ``rollout`` (probe flights) is not used: the law flies no probes.
        """
        s = np.asarray(s, dtype=float)
        h = np.asarray(h, dtype=float)
        if self.route is None or self.linearize is None:
            raise InputError("law", "an LtvIlcLaw built by LtvIlcLaw.design_ltv", "no route")
        if s.shape != self.route.shape or h.shape != self.route.shape:
            raise InputError("s, h", f"arrays of the route's shape {self.route.shape}", s.shape)
        if self.first_update == "nominal" and not self.history:
            model = LtvModel.from_discrete(self.model, s.shape[0])
        else:
            model = self.linearize(self.route + s)
        if not isinstance(model, LtvModel) or model.samples != s.shape[0]:
            raise InputError("linearize", f"an LtvModel over {s.shape[0]} samples", model)
        self.history.append(model)
        lam, mu = self.gains["lam"], self.gains["mu"]
        if self.predict is None:
            self.steps.append(lam)
            return self._shift(s, ltv_norm_optimal(model, h[1:], lam, mu))
        return self._trust_region(model, s, h)

    def _shift(self, s: NDArray[np.float64], du: NDArray[np.float64]) -> NDArray[np.float64]:
        u = self.apply_q(s[:-1] + du)
        return np.vstack([u, u[-1:]])

    def _trust_region(
        self, model: LtvModel, s: NDArray[np.float64], h: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The update with the smallest ``lam 10^k`` whose model-predicted error falls."""
        from pmol.sim import SimulationError

        if self.predict is None or self.route is None:
            raise InputError("law", "an LtvIlcLaw with a route and predict", "none")
        if model.outputs is not None:  # the linearisation flew route + s already
            y0 = np.asarray(model.outputs, dtype=float)
        else:
            y0 = np.asarray(self.predict(self.route + s), dtype=float)
        now = float(np.sqrt(np.mean(h[1:] ** 2)))
        lam, mu = self.gains["lam"], self.gains["mu"]
        for k in range(self.max_raises + 1):
            weight = max(lam, 1e-12) * 10.0**k
            cand = self._shift(s, ltv_norm_optimal(model, h[1:], weight, mu))
            try:
                y = np.asarray(self.predict(self.route + cand), dtype=float)
            except SimulationError:  # the model crashes on this setpoint: a shorter step
                continue
            pred = h - (y - y0)
            if np.all(np.isfinite(pred)) and float(np.sqrt(np.mean(pred[1:] ** 2))) < now:
                self.steps.append(weight)
                return cand
        self.steps.append(float("inf"))
        return s.copy()

    @property
    def time_invariant(self) -> bool:
        """``False``: re-linearised every trial, the LTI conditions do not apply."""
        return False

    def start_run(self) -> None:
        """A new run: forget the last run's models and steps (``first_update`` counts anew)."""
        self.history.clear()
        self.steps.clear()

    def step(self, h: ArrayLike) -> NDArray[np.float64]:
        """Not defined without the trajectory: use :meth:`update`."""
        raise InputError("law", "update(s, h) (the LTV law linearises about route + s)", "step")

    def lifted_gain(self, samples: int, axes: list[int] | None = None) -> NDArray[np.float64]:
        raise InputError("law", "an LTI law for a lifted gain", self.kind)

    def frequency_gain(self, f_hz: ArrayLike) -> NDArray[np.complex128]:
        raise InputError("law", "an LTI law for a frequency gain", self.kind)


def rotorpy_linearizer(origin: ArrayLike, dt: float, **vehicle: Any) -> Linearizer:
    """``linearize(setpoint_dev) -> LtvModel`` for a RotorPy vehicle flown from ``origin``.

    ``vehicle`` goes to :func:`pmol.sim.rotorpy.linearize_flight` (``vehicle``,
    ``overrides``, ``controller_overrides``, ``aero``, ``sim_rate_hz``, ``wind``).
    The linearised state starts at rest at ``origin`` (the deviation is zero there).
    """
    from pmol.sim.rotorpy import linearize_flight

    o = np.asarray(origin, dtype=float).reshape(3)

    def linearize(setpoint_dev: NDArray[np.float64]) -> LtvModel:
        lin = linearize_flight(o + setpoint_dev, dt, start=o, **vehicle)
        return LtvModel(lin.A, lin.B, lin.C, lin.dt, outputs=lin.positions - o)

    return linearize


def rotorpy_predictor(origin: ArrayLike, dt: float, **vehicle: Any) -> Predictor:
    """``predict(setpoint_dev) -> pos_dev``: the RotorPy vehicle's flight from ``origin`` (m).

    ``vehicle`` as :func:`rotorpy_linearizer` (the ``"fast"`` engine, no feedforward).
    A flight that crashes raises :class:`~pmol.errors.SimulationError`.
    """
    from pmol.sim import RotorPySimulator

    o = np.asarray(origin, dtype=float).reshape(3)
    wind = vehicle.get("wind")
    sim = RotorPySimulator(
        "model",
        dt,
        vehicle.get("vehicle", "crazyflie"),
        overrides=dict(vehicle.get("overrides") or {}),
        controller_overrides=dict(vehicle.get("controller_overrides") or {}),
        wind=None if wind is None else tuple(float(w) for w in wind),
        aero=vehicle.get("aero", True),
        sim_rate_hz=vehicle.get("sim_rate_hz"),
    )

    def predict(setpoint_dev: NDArray[np.float64]) -> NDArray[np.float64]:
        return sim.fly(o + setpoint_dev, o) - o

    return predict


def run_ltv_trials(fly: Any, law: LtvIlcLaw, *, trials: int, **options: Any) -> TrialsResult:
    """:func:`pmol.ilc.run_trials` with ``law`` on its route (no LTI check applies).

    ``options``: ``s0``, ``noise_std``, ``rng``, ``max_shift``, ``baseline``.
    Returns the :class:`~pmol.ilc.TrialsResult`.
    """
    if not isinstance(law, LtvIlcLaw):
        raise InputError("law", "an LtvIlcLaw (LtvIlcLaw.design_ltv)", type(law))
    options.setdefault("check", "off")
    return run_trials(fly, law.model, law.route, trials=trials, law=law, **options)
