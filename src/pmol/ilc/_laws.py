"""Trial-to-trial ILC update laws for one vehicle.

A vehicle flies the route ``r`` with the setpoint shift ``s_j`` and makes the error
``h_j = r - P (r + s_j)`` (deviations from the start point). Every law here is ::

    s_{j+1} = Q ( s_j + L h_j^adv ),    h^adv[t] = h[t + 1]

``h^adv`` is the error advanced by one sample: ``P`` is strictly proper, so
``s[t]`` first moves ``y[t + 1]``, and the error at ``t = 0`` is unreachable and is
dropped ("advance, then filter"). ``Q`` is an optional zero-phase low pass
(:class:`~pmol.lti.ZeroPhaseFIR`) applied to the whole trial: the last
trial's record is available in full.

The reachable samples. ``e = h[1:]`` (``N - 1`` samples) is all that any shift
can change, and ``u = s[:N-1]`` all that changes it: ``s[N-1]`` moves no sample
of the trial. The update is therefore made on these ``N - 1`` samples, ::

    u_{j+1} = Q (u_j + L e_j),    s_{j+1} = [u_{j+1}, u_{j+1}[-1]]

(the last shift sample holds the filtered last reachable one), which is the
formula above with ``h^adv``'s last sample dropped instead of held. Holding it
(``h^adv[N-1] = h[N-1]``) makes the laws treat it as an error at ``t = N`` that
does not exist: the norm-optimal trial map then has a largest singular value
above 1 (1.01 measured) on the nominal model, and a free ``s[N-1]`` is a mode of
the iteration that no error measures but that ``Q`` mixes back into the last
reachable samples. On ``N - 1`` samples the shift ``u`` is the whole state of the
iteration and the trial map is exact (see :mod:`pmol.ilc`).

``"p"``
    ``L = k_p``.
``"pd"``
    ``L = k_p + k_d (1 - z^-1) / dt``, run from rest (``e[-1] = 0``).
``"inverse"``
    ``L = gamma (z P)^-1``, the causal inverse of the nominal advanced loop: the
    lifted ``Pa^-1`` of the finite trial (lower triangular, ``C B`` on the diagonal),
    run as a recursion. Its poles are the zeros of ``z P``. Zeros on the unit
    circle (within 1e-6, e.g. the zero at ``z = 1`` of an input-to-position loop
    ``Gu`` with an integrating controller) make it grow at most polynomially over a
    trial: accepted, the finite-trial inverse is exact and bounded. A zero outside
    the circle makes it grow as ``|z|^t``: refused, naming the zeros. On request
    (``noncausal_inverse=True``) the
    stable non-causal inverse of :func:`pmol.inverse.make_inverse`
    (``method="stable"``, over the whole record) is used instead. It is bounded
    but not a cure: on the 3rd-order loop (zero near -3.7) with an exact model it
    leaves 1e-5 of the no-learning error after one trial, its lifted trial map
    has a largest singular value of 1600, and 2 mm of noise drove the shift to
    300 m and the error to 50-100 % of no learning. Prefer ``"norm-optimal"``.
``"norm-optimal"``
    ``L = (Pa' Pa + lam I + mu D' D)^-1 Pa'`` on the lifted trial (``Pa`` the
    lifted ``z P``, ``D`` the lifted first difference, both on the ``N - 1``
    reachable samples), computed exactly by a Riccati recursion
    (:mod:`pmol.ilc`), linear in ``N``. ``rho > 0`` adds the penalty
    ``rho |u_{j+1}|^2`` on the size of the adjustment itself (the peer's ``rho``;
    ``lam`` weights the change ``u_{j+1} - u_j``): the update is then
    ``u_{j+1} = (Pa'Pa + (lam + rho) I + mu D'D)^-1 ((Pa'Pa + lam I + mu D'D) u_j + Pa' e)``
    and leaves an error ``rho``-sized instead of driving it to 0 (robust to noise).
``"gradient"``
    ``L = beta Pa'``, by a backward recursion (:mod:`pmol.ilc`); the
    default ``beta = 1 / ||P||_inf^2``; ``beta >= 2 / ||P||_inf^2`` is refused.
``"model-free"``
    The gradient step measured with two more flights per trial, without a model
    (:mod:`pmol.ilc`); ``alpha`` scales the probe, ``beta`` the step.

``Q`` at the trial's ends: the filter reaches beyond the record; by default the
record is mirrored about its first and last sample (``q_edges="mirror"``), so
``Q`` stays a low pass up to the ends. Holding the end samples instead
(``q_edges="hold"``)
passes high-frequency content at the ends almost unfiltered (half the taps land
on one sample): measured for the inverse law with a 2 Hz ``Q`` on the 3rd-order
truth, the largest singular value of the trial map is 1.27 with held ends (not
monotonic) and 0.48 with mirrored ones.

Gains ``k_p``, ``k_d`` are a number, three numbers (one per axis) or a 3 x 3
matrix; ``k_d`` is in s. ``gamma``, ``lam``, ``mu``, ``rho``, ``alpha`` and ``beta`` are
dimensionless numbers. Where the shift enters (the setpoint or the plant input) does
not change a law: it is designed on the model of that entry (``Gr`` or ``Gu``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, LearningError, PmolError
from pmol.ilc._gradient import adjoint, check_step
from pmol.ilc._model_free import ROLLOUTS, Rollout, model_free_step
from pmol.ilc._norm_optimal import NormOptimalSolver
from pmol.inverse import make_inverse
from pmol.lti import (
    IDENTITY,
    DiscreteSS,
    LQTracking,
    ZeroPhaseFIR,
    apply_with_preview,
    format_zeros,
    one_step_inverse,
    split_zeros,
    static_gain,
)
from pmol.models import VehicleModel
from pmol.validate import gain_matrix, nonnegative, options_of, positive


@dataclass(frozen=True)
class IlcGains:
    """The gains of an ILC law: what :meth:`IlcLaw.design` and :func:`run_trials` take
    (``q`` the robust filter, the gains of each kind: see :meth:`IlcLaw.design`)."""

    q: ZeroPhaseFIR | float | None = None
    kp: ArrayLike | None = None
    kd: ArrayLike | None = None
    gamma: float | None = None
    lam: float | None = None
    mu: float | None = None
    rho: float | None = None
    alpha: float | None = None
    beta: float | None = None


@dataclass(frozen=True, eq=False)
class IlcLaw:
    """One trial-to-trial update ``s_{j+1} = Q (s_j + L h_j^adv)`` (see the module doc).

    Build it with :meth:`design`.

    Attributes
    ----------
    kind
        One of :data:`KINDS`.
    model
        The nominal model the law is designed on.
    q
        The robust filter ``Q`` (identity when not filtered).
    gains
        The gains in use, e.g. ``{"kp": array (3, 3)}`` or ``{"lam": 1e-4, "mu": 0.0}``.
    filter
        ``L`` as a causal system (``None`` for ``"norm-optimal"``, which is not causal).
    q_edges
        ``"mirror"`` or ``"hold"``: how ``Q`` extends the trial beyond its ends.
    inverse_op
        For ``"inverse"`` on a non-minimum-phase model: the stable non-causal
        inverse used instead of ``filter`` (else ``None``).
    notes
        What the design found (e.g. the zeros on the unit circle of an inverse).
    """

    kind: str
    model: VehicleModel
    q: ZeroPhaseFIR
    gains: dict[str, Any]
    filter: DiscreteSS | None
    q_edges: str = "mirror"
    inverse_op: Any = None
    notes: tuple[str, ...] = ()
    _solvers: dict = field(default_factory=dict, repr=False)

    # -- construction ------------------------------------------------------------
    @classmethod
    def design(
        cls,
        kind: str,
        model: VehicleModel,
        options: IlcGains | None = None,
        *,
        q_edges: str = "mirror",
        noncausal_inverse: bool = False,
        **fields: Any,
    ) -> IlcLaw:
        """Design the law ``kind`` on the nominal ``model``.

        Unset gains take the defaults in :data:`GAINS`; a gain the law does not use
        is an error.

        Parameters
        ----------
        options, **fields
            A :class:`IlcGains`, or its fields as keywords (below).
        kind
            One of :data:`KINDS`.
        model
            Nominal loop from the law's signal to the position: the closed loop
            ``Gr`` (shift at the setpoint) or ``Gu`` (at the plant input). For
            ``"model-free"`` it gives ``dt``, the default step and the check only.
        q_edges
            ``"mirror"`` (default) or ``"hold"``: ``Q`` at the trial's ends.
        noncausal_inverse
            ``"inverse"`` on a non-minimum-phase model: use the stable non-causal
            inverse instead of refusing (see the module doc; noise-sensitive).

        Other Parameters
        ----------------
        q : optional
            Robust filter: ``None`` (none), a :class:`ZeroPhaseFIR` or a cutoff in Hz.
        kp, kd : optional
            P and D gains (``"p"``, ``"pd"``); ``kd`` in s.
        gamma : optional
            Learning gain of ``"inverse"``.
        lam, mu, rho : optional
            Weights of ``"norm-optimal"``: on the update, on its first difference and
            on the adjusted shift itself.
        alpha, beta : optional
            Probe scale (``"model-free"``) and step (``"gradient"``, ``"model-free"``;
            default ``1 / ||P||_inf^2`` of ``model``).

        Raises
        ------
        InputError
            Unknown law, a gain of another law, a bad value.
        LearningError
            ``"inverse"`` on a model with zeros outside the unit circle or without
            a one-sample inverse; a gradient step at or above its bound.
        """
        o = options_of(IlcGains, options, fields, "design")
        q, kp, kd, gamma, lam, mu, rho = o.q, o.kp, o.kd, o.gamma, o.lam, o.mu, o.rho
        alpha, beta = o.alpha, o.beta
        if kind not in ILC_LAWS:
            raise InputError("law", f"one of {list(KINDS)}", kind)
        if kind == "norm-optimal-ltv":
            raise InputError(
                "law",
                "an LTI law here: 'norm-optimal-ltv' needs the route and a linearisation "
                "(pmol.ilc.LtvIlcLaw.design_ltv)",
                kind,
            )
        if q_edges not in Q_EDGES:
            raise InputError("q_edges", f"one of {list(Q_EDGES)}", q_edges)
        if not isinstance(model, VehicleModel):
            raise InputError("model", "a VehicleModel (the nominal closed loop)", type(model))
        given = {"kp": kp, "kd": kd, "gamma": gamma, "lam": lam, "mu": mu}
        given |= {"rho": rho, "alpha": alpha, "beta": beta}
        defaults = ILC_LAWS[kind].gains
        wrong = sorted(k for k, v in given.items() if v is not None and k not in defaults)
        if wrong:
            raise InputError(f"gains of law {kind!r}", f"only {sorted(defaults)}", wrong)
        values = {k: (given[k] if given[k] is not None else d) for k, d in defaults.items()}
        dt = model.dt
        qf = as_q_filter(q, dt)
        P = model.discrete
        gains: dict[str, Any] = {}
        filt: DiscreteSS | None
        if kind == "p":
            gains["kp"] = gain_matrix("kp", values["kp"])
            filt = static_gain(gains["kp"], dt, "L[p]")
        elif kind == "pd":
            Kp = gains["kp"] = gain_matrix("kp", values["kp"])
            Kd = gains["kd"] = gain_matrix("kd", values["kd"])
            # y = Kp h + Kd (h - h[t-1]) / dt, state x[t] = h[t-1]
            filt = DiscreteSS(np.zeros((3, 3)), np.eye(3), -Kd / dt, Kp + Kd / dt, dt, "L[pd]")
        elif kind == "inverse":
            g = gains["gamma"] = positive("gamma", values["gamma"])
            filt, op, notes = design_inverse(model, noncausal_inverse)
            if op is not None:
                return cls(kind, model, qf, gains, None, q_edges, op, notes)
            return cls(
                kind, model, qf, gains, filt.scaled(left=g * np.eye(3)), q_edges, None, notes
            )
        elif kind in ("gradient", "model-free"):
            if kind == "model-free":
                gains["alpha"] = positive("alpha", values["alpha"])
            b = values["beta"]
            b = None if b is None else positive("beta", b)
            # model-free: a given step is the user's (no model to refuse it with); the
            # model's bound gives the default and the pre-flight check only
            gains["beta"] = b if kind == "model-free" and b else check_step("beta", b, P, kind)
            filt = None
        else:
            gains["lam"] = nonnegative("lam", values["lam"])
            gains["mu"] = nonnegative("mu", values["mu"])
            gains["rho"] = nonnegative("rho", values["rho"])
            cb = P.markov(2)[1]
            if gains["lam"] + gains["rho"] == 0 and np.linalg.matrix_rank(cb) < 3:
                raise InputError("lam", "a positive weight (C B is singular)", 0.0)
            filt = None
        return cls(kind, model, qf, gains, filt, q_edges)

    # -- properties --------------------------------------------------------------
    @property
    def dt(self) -> float:
        """Sample period (s)."""
        return self.model.dt

    @property
    def causal(self) -> bool:
        """Whether ``L`` is causal (a lower-triangular lifted map): all but norm-optimal."""
        return self.filter is not None

    def describe(self) -> str:
        """One line: the law, its gains and its filter."""
        parts = []
        for k, v in self.gains.items():
            if isinstance(v, np.ndarray):
                d = np.diag(v)
                same = np.allclose(v, d[0] * np.eye(3))
                parts.append(f"{k}={d[0]:g}" if same else f"{k}={np.round(v, 6).tolist()}")
            else:
                parts.append(f"{k}={v:g}")
        if self.q.half == 0:
            qs = "no Q"
        elif self.q.cutoff_hz is None:
            qs = f"Q zero-phase FIR, {2 * self.q.half + 1} taps"
        else:
            qs = f"Q low pass {self.q.cutoff_hz:g} Hz"
        if self.inverse_op is not None:
            qs += "; stable non-causal inverse"
        return f"{self.kind} ({', '.join(parts)}; {qs})"

    # -- the update --------------------------------------------------------------
    def solver(self, samples: int) -> NormOptimalSolver:
        """The Riccati solver of ``"norm-optimal"`` for ``samples`` samples.

        The gains (:class:`~pmol.lti.LQTracking`) are computed once per law and
        serve every trial length.
        """
        if self.kind != "norm-optimal":
            raise InputError("law", "'norm-optimal' for a Riccati solver", self.kind)
        if "lq" not in self._solvers:
            self._solvers["lq"] = LQTracking(
                self.model.discrete.advanced(),
                input_weight=self.gains["lam"],
                rate_weight=self.gains["mu"],
                change_weight=self.gains["rho"],
            )
        return NormOptimalSolver(
            self.model.discrete.advanced(),
            samples,
            self.gains["lam"],
            self.gains["mu"],
            lq=self._solvers["lq"],
        )

    @property
    def rollouts(self) -> int:
        """Extra flights per trial the update needs (2 for ``"model-free"``, else 0)."""
        return ROLLOUTS if self.kind == "model-free" else 0

    @property
    def time_invariant(self) -> bool:
        """Whether the law is one LTI filter (the lifted and frequency conditions apply)."""
        return True

    def start_run(self) -> None:
        """Called by :func:`~pmol.ilc.run_trials` before the first trial (no state here)."""

    def step(
        self, h: ArrayLike, s: ArrayLike | None = None, rollout: Rollout | None = None
    ) -> NDArray[np.float64]:
        """``L e`` ``(N - 1, 3)`` (m), before ``Q``: the update of the reachable samples.

        ``h`` is the measured error ``(N, 3)`` (m); ``e = h[1:]``. ``s`` (the shift
        flown, ``(N, 3)``) is needed by ``"norm-optimal"`` with ``rho > 0`` and by
        ``"model-free"``, which also needs ``rollout`` (see :meth:`update`).
        """
        h = check_signal("h", h)
        if self.filter is not None:
            return self.filter.run(h[1:])
        if self.inverse_op is not None:
            return self.gains["gamma"] * self.inverse_op.apply(h[1:], None)
        if self.kind == "gradient":
            if "adv" not in self._solvers:  # kept: it caches the adjoint's chunk operators
                self._solvers["adv"] = self.model.discrete.advanced()
            return self.gains["beta"] * adjoint(self._solvers["adv"], h[1:])
        s = np.zeros_like(h) if s is None else check_signal("s", s)
        if self.kind == "model-free":
            a, b = self.gains["alpha"], self.gains["beta"]
            return model_free_step(s, h, rollout, a, b)[:-1]
        if self.gains["rho"] > 0:  # the change du is penalised as rho |du + u|^2
            return self.solver(h.shape[0] - 1).lq.solve(h[1:], previous=-s[:-1])
        return self.solver(h.shape[0] - 1).solve(h[1:])

    def apply_q(self, x: ArrayLike) -> NDArray[np.float64]:
        """``Q x`` over the whole record ``(n, c)``, the ends as set by ``q_edges``."""
        return apply_with_preview(x, self.q, None, edges=self.q_edges)

    def update(
        self, s: ArrayLike, h: ArrayLike, rollout: Rollout | None = None
    ) -> NDArray[np.float64]:
        """The next trial's shift ``(N, 3)`` (m): ``u = Q (s[:N-1] + L h[1:])``, ``u[-1]`` held.

        Parameters
        ----------
        s
            The shift flown in this trial, ``(N, 3)`` (m).
        h
            The error measured in this trial, ``(N, 3)`` (m).
        rollout
            ``"model-free"`` only: flies a probe shift ``(N, 3)`` (entering where
            ``s`` enters) and returns the measured position ``(N, 3)`` (m);
            called :attr:`rollouts` times.
        """
        s = check_signal("s", s)
        h = check_signal("h", h)
        if s.shape != h.shape:
            raise InputError("s", f"the shape of h {h.shape}", s.shape)
        u = self.apply_q(s[:-1] + self.step(h, s, rollout))
        return np.vstack([u, u[-1:]])

    # -- operators for the analysis ------------------------------------------------
    def frequency_gain(self, f_hz: ArrayLike) -> NDArray[np.complex128]:
        """``L(e^{j w dt})`` ``(len(f), 3, 3)``; for norm-optimal its long-trial limit.

        The stationary (infinite-trial) norm-optimal gain is
        ``(Pa^H Pa + (lam + mu |1 - e^{-j w dt}|^2) I)^-1 Pa^H`` with
        ``Pa = e^{j w dt} P``.
        """
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        if self.filter is not None:
            return self.filter.freqresp(f)
        if self.inverse_op is not None:
            return self.gains["gamma"] * self.inverse_op.frequency_response(f, None)
        z = np.exp(2j * np.pi * f * self.dt)
        Pa = z[:, None, None] * self.model.discrete.freqresp(f)
        PaH = np.conj(np.transpose(Pa, (0, 2, 1)))
        if self.kind in ("gradient", "model-free"):  # model-free: its model-based equivalent
            return self.gains["beta"] * PaH
        reg = self.gains["lam"] + self.gains["rho"] + self.gains["mu"] * np.abs(1 - 1 / z) ** 2
        return np.linalg.solve(PaH @ Pa + reg[:, None, None] * np.eye(3), PaH)

    def frequency_leak(self, f_hz: ArrayLike) -> NDArray[np.complex128]:
        """``R(e^{j w dt})`` ``(len(f), 3, 3)``, the long-trial limit of :meth:`lifted_leak`.

        ``rho (Pa^H Pa + (lam + rho + mu |1 - e^{-j w dt}|^2) I)^-1`` for norm-optimal
        with ``rho > 0``, else 0.
        """
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        if self.kind != "norm-optimal" or self.gains["rho"] == 0:
            return np.zeros((f.size, 3, 3), dtype=complex)
        z = np.exp(2j * np.pi * f * self.dt)
        Pa = z[:, None, None] * self.model.discrete.freqresp(f)
        PaH = np.conj(np.transpose(Pa, (0, 2, 1)))
        reg = self.gains["lam"] + self.gains["rho"] + self.gains["mu"] * np.abs(1 - 1 / z) ** 2
        return self.gains["rho"] * np.linalg.inv(PaH @ Pa + reg[:, None, None] * np.eye(3))

    def lifted_gain(self, samples: int, axes: list[int] | None = None) -> NDArray[np.float64]:
        """``L`` lifted on the ``n - 1`` reachable samples of a trial of ``n`` samples.

        ``L @ h[1:].ravel()`` is ``step(h).ravel()``. Dense ``(c (n-1), c (n-1))``,
        sample-major (entry ``c t + axis``) for the ``c`` channels ``axes`` (default
        all three; a subset is exact only for an axis-decoupled loop and law).
        Meant for the analysis of short trials.
        """
        m = int(samples) - 1
        ax = [0, 1, 2] if axes is None else list(axes)
        if self.filter is not None:
            return block_toeplitz(self.filter.markov(m)[:, ax][:, :, ax])
        c = len(ax)
        if self.inverse_op is not None:  # linear over the record: apply it to unit inputs
            out = np.empty((c * m, c * m))
            for t in range(m):
                for i, a in enumerate(ax):
                    x = np.zeros((m, 3))
                    x[t, a] = 1.0
                    out[:, c * t + i] = self.step(np.vstack([x[:1], x]))[:, ax].ravel()
            return out
        Pa = block_toeplitz(self.model.discrete.advanced().markov(m)[:, ax][:, :, ax])
        if self.kind in ("gradient", "model-free"):
            return self.gains["beta"] * Pa.T
        return np.linalg.solve(self._lifted_lhs(Pa, c, m), Pa.T)

    def _lifted_lhs(self, Pa: NDArray, c: int, m: int) -> NDArray[np.float64]:
        Dm = np.kron(np.eye(m) - np.eye(m, k=-1), np.eye(c))
        reg = (self.gains["lam"] + self.gains["rho"]) * np.eye(c * m)
        return Pa.T @ Pa + reg + self.gains["mu"] * (Dm.T @ Dm)

    def lifted_leak(self, samples: int, axes: list[int] | None = None) -> NDArray[np.float64]:
        """``R`` of ``u_{j+1} = Q ((I - R) u_j + L e_j)``: ``rho (Pa'Pa + ...)^-1``, else 0."""
        m = int(samples) - 1
        ax = [0, 1, 2] if axes is None else list(axes)
        c = len(ax)
        if self.kind != "norm-optimal" or self.gains["rho"] == 0:
            return np.zeros((c * m, c * m))
        Pa = block_toeplitz(self.model.discrete.advanced().markov(m)[:, ax][:, :, ax])
        return self.gains["rho"] * np.linalg.inv(self._lifted_lhs(Pa, c, m))

    def lifted_q(self, samples: int) -> NDArray[np.float64]:
        """``Q`` lifted over ``samples`` samples, ``(n, n)`` per channel, ends included."""
        return self.apply_q(np.eye(int(samples)))


# -- from kinds ---------------------------------------------------------------------------
@dataclass(frozen=True)
class IlcLawKind:
    """One entry of :data:`ILC_LAWS`: a law's name, gains (with defaults) and summary.

    :meth:`design` is its factory (:meth:`IlcLaw.design` with this name).
    """

    name: str
    gains: Mapping[str, float]
    summary: str

    def design(self, model: VehicleModel, **options: Any) -> Any:
        """``IlcLaw.design(self.name, model, **options)``."""

        return IlcLaw.design(self.name, model, **options)


#: Every ILC law by the name a user writes (``[iterations] law``), in the docs' order.
ILC_LAWS: Mapping[str, IlcLawKind] = MappingProxyType(
    {
        k.name: k
        for k in (
            IlcLawKind("p", MappingProxyType({"kp": 1.0}), "L = kp"),
            IlcLawKind(
                "pd",
                MappingProxyType({"kp": 1.0, "kd": 0.0}),
                "L = kp + kd (1 - z^-1) / dt",
            ),
            IlcLawKind(
                "inverse",
                MappingProxyType({"gamma": 1.0}),
                "L = gamma (z P)^-1, the causal inverse (minimum-phase models)",
            ),
            IlcLawKind(
                "norm-optimal",
                MappingProxyType({"lam": 1e-4, "mu": 0.0, "rho": 0.0}),
                "L = (Pa'Pa + (lam + rho) I + mu D'D)^-1 Pa', rho on |u|, Riccati solver",
            ),
            IlcLawKind(
                "gradient",
                MappingProxyType({"beta": None}),
                "L = beta Pa' by a backward recursion; beta < 2 / ||P||_inf^2",
            ),
            IlcLawKind(
                "model-free",
                MappingProxyType({"alpha": 1.0, "beta": None}),
                "the gradient step from 2 probe flights per trial (time reversal), no model",
            ),
            IlcLawKind(
                "norm-optimal-ltv",
                MappingProxyType({"lam": 1e-4, "mu": 0.0}),
                "norm-optimal on the loop linearised about each trial's flight (RotorPy "
                "targets; pmol.ilc)",
            ),
        )
    }
)


#: The names of :data:`ILC_LAWS`.
KINDS: tuple[str, ...] = tuple(ILC_LAWS)


#: the gains each law takes, with their defaults (from :data:`ILC_LAWS`)
GAINS: dict[str, dict[str, float]] = {k: dict(v.gains) for k, v in ILC_LAWS.items()}


#: how ``Q`` treats the trial's ends (see the module doc and :mod:`pmol.lti`)
Q_EDGES = ("mirror", "hold")


#: how each gain is checked, ``check(where, value)`` (:mod:`pmol.validate`)
GAIN_CHECKS = {
    "kp": gain_matrix,
    "kd": gain_matrix,
    "gamma": positive,
    "lam": nonnegative,
    "mu": nonnegative,
    "rho": nonnegative,
    "alpha": positive,
    "beta": positive,
}


#: zeros within this distance of the unit circle: the finite-trial inverse is bounded
ON_CIRCLE = 1e-6


def as_q_filter(q: ZeroPhaseFIR | float | None, dt: float) -> ZeroPhaseFIR:
    """``None`` -> identity; a number -> a zero-phase low pass with that cutoff (Hz)."""
    if q is None:
        return IDENTITY
    if isinstance(q, ZeroPhaseFIR):
        return q
    if isinstance(q, (int, float)) and not isinstance(q, bool):
        return ZeroPhaseFIR.lowpass(float(q), dt)
    raise InputError("q", "None, a ZeroPhaseFIR or a cutoff frequency in Hz", q)


def design_inverse(model: VehicleModel, noncausal: bool) -> tuple[DiscreteSS | None, Any, tuple]:
    """``inv(zP)`` as a recursion (zeros inside or on the circle), or the stable one."""
    osi = one_step_inverse(model.discrete)
    head = f"law 'inverse' on {model.name!r}"
    if osi.system is None:
        raise LearningError(
            f"{head}: no one-sample inverse ({osi.reason}); use law 'norm-optimal' or "
            "'gradient' (they need no inverse)"
        )
    _, on, out = split_zeros(osi.zeros, ON_CIRCLE)
    notes = ()
    if on.size:
        where = "at z = 1 (an integrator's zero: this input cannot hold a DC offset)"
        if not np.allclose(on, 1.0, atol=ON_CIRCLE):
            where = "on the unit circle"
        notes = (
            f"zeros {format_zeros(on)} {where}: the finite-trial (lifted) inverse, "
            "which grows at most polynomially over a trial",
        )
    if out.size == 0:
        return osi.system, None, notes
    big = f"{head}: zeros {format_zeros(out)} outside the unit circle"
    if not noncausal:
        raise LearningError(
            f"{big} make the causal inverse grow as |z|^t; use law 'norm-optimal' or "
            "'gradient' (bounded), or noncausal_inverse=True (a stable non-causal "
            "inverse, noise-sensitive)"
        )
    if on.size:
        raise LearningError(
            f"{big} and {format_zeros(on)} on it: no stable non-causal inverse exists "
            "(noncausal_inverse=True was given); use law 'norm-optimal' or 'gradient'"
        )
    op = stable_inverse(model)
    if op is None:
        raise LearningError(
            f"{big}: the stable non-causal inverse could not be built "
            "(noncausal_inverse=True was given); use law 'norm-optimal' or 'gradient'"
        )
    return None, op, notes


def stable_inverse(model: VehicleModel) -> Any:
    """The stable non-causal inverse of ``z P`` (:mod:`pmol.inverse`), if any."""
    try:
        return make_inverse(model.discrete, "stable")
    except PmolError:
        return None


def block_toeplitz(H: NDArray[np.float64]) -> NDArray[np.float64]:
    """Lower block-Toeplitz ``T[t, s] = H[t - s]`` from ``H`` ``(n, p, m)``; ``(n p, n m)``."""
    n, p, m = H.shape
    T = np.zeros((n, p, n, m))
    for k in range(n):
        idx = np.arange(n - k)
        T[idx + k, :, idx, :] = H[k]
    return T.reshape(n * p, n * m)


def check_signal(where: str, x: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 2:
        raise InputError(where, "an array of shape (N, 3) with N >= 2", arr.shape)
    if not np.all(np.isfinite(arr)):
        raise InputError(where, "finite values", "non-finite entries")
    return arr
