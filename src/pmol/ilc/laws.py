r"""Trial-to-trial ILC update laws for one vehicle.

A vehicle flies the route ``r`` with the setpoint shift ``s_j`` and makes the error
``h_j = r - P (r + s_j)`` (deviations from the start point). Every law here is ::

    s_{j+1} = Q ( s_j + L h_j^adv ),    h^adv[t] = h[t + 1]

``h^adv`` is the error advanced by one sample: ``P`` is strictly proper, so
``s[t]`` first moves ``y[t + 1]``, and the error at ``t = 0`` is unreachable and is
dropped ("advance, then filter"). ``Q`` is an optional zero-phase low pass
(:class:`~pmol.lti.zerophase.ZeroPhaseFIR`) applied to the whole trial: the last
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
iteration and the trial map is exact (see :mod:`pmol.ilc.convergence`).

``"p"``
    ``L = k_p``.
``"pd"``
    ``L = k_p + k_d (1 - z^-1) / dt``, run from rest (``e[-1] = 0``).
``"inverse"``
    ``L = gamma (z P)^-1``, the causal inverse of the nominal advanced loop. Its
    poles are the zeros of ``z P``, so for a non-minimum-phase model it would
    diverge and the law is refused. On request (``noncausal_inverse=True``) the
    stable non-causal inverse of :func:`pmol.inverse.registry.make_inverse`
    (``method="stable"``, over the whole record) is used instead. It is bounded
    but not a cure: on the 3rd-order loop (zero near -3.7) with an exact model it
    leaves 1e-5 of the no-learning error after one trial, its lifted trial map
    has a largest singular value of 1600, and 2 mm of noise drove the shift to
    300 m and the error to 50-100 % of no learning. Prefer ``"norm-optimal"``.
``"norm-optimal"``
    ``L = (Pa' Pa + lam I + mu D' D)^-1 Pa'`` on the lifted trial (``Pa`` the
    lifted ``z P``, ``D`` the lifted first difference, both on the ``N - 1``
    reachable samples), computed exactly by a Riccati recursion
    (:mod:`pmol.ilc.norm_optimal`), linear in ``N``.

``Q`` at the trial's ends: the filter reaches beyond the record; by default the
record is mirrored about its first and last sample (``q_edges="mirror"``), so
``Q`` stays a low pass up to the ends. Holding the end samples instead
(``q_edges="hold"``)
passes high-frequency content at the ends almost unfiltered (half the taps land
on one sample): measured for the inverse law with a 2 Hz ``Q`` on the 3rd-order
truth, the largest singular value of the trial map is 1.27 with held ends (not
monotonic) and 0.48 with mirrored ones.

Gains ``k_p``, ``k_d`` are a number, three numbers (one per axis) or a 3 x 3
matrix; ``k_d`` is in s. ``gamma``, ``lam`` and ``mu`` are dimensionless numbers.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, LearningError, PmolError
from pmol.ilc.norm_optimal import NormOptimalSolver
from pmol.inverse.registry import make_inverse
from pmol.lti.lq import LQTracking
from pmol.lti.statespace import DiscreteSS, static_gain
from pmol.lti.zerophase import IDENTITY, ZeroPhaseFIR, apply_with_preview
from pmol.models.vehicle import VehicleModel
from pmol.validate import gain_matrix, nonnegative, positive

__all__ = [
    "ILC_LAWS",
    "IlcLawKind",
    "KINDS",
    "GAINS",
    "GAIN_CHECKS",
    "Q_EDGES",
    "IlcLaw",
    "as_q_filter",
    "block_toeplitz",
]


@dataclass(frozen=True)
class IlcLawKind:
    """One entry of :data:`ILC_LAWS`: a law's name, gains (with defaults) and summary.

    :meth:`design` is its factory (:meth:`IlcLaw.design` with this name).
    """

    name: str
    gains: Mapping[str, float]
    summary: str

    def design(self, model: VehicleModel, **options: Any) -> IlcLaw:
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
                MappingProxyType({"lam": 1e-4, "mu": 0.0}),
                "L = (Pa'Pa + lam I + mu D'D)^-1 Pa', by the LQ-tracking Riccati solver",
            ),
        )
    }
)
#: The names of :data:`ILC_LAWS`.
KINDS: tuple[str, ...] = tuple(ILC_LAWS)
#: the gains each law takes, with their defaults (from :data:`ILC_LAWS`)
GAINS: dict[str, dict[str, float]] = {k: dict(v.gains) for k, v in ILC_LAWS.items()}
#: how ``Q`` treats the trial's ends (see the module doc and :mod:`pmol.lti.zerophase`)
Q_EDGES = ("mirror", "hold")
#: how each gain is checked, ``check(where, value)`` (:mod:`pmol.validate`)
GAIN_CHECKS = {
    "kp": gain_matrix,
    "kd": gain_matrix,
    "gamma": positive,
    "lam": nonnegative,
    "mu": nonnegative,
}


def as_q_filter(q: ZeroPhaseFIR | float | None, dt: float) -> ZeroPhaseFIR:
    """``None`` -> identity; a number -> a zero-phase low pass with that cutoff (Hz)."""
    if q is None:
        return IDENTITY
    if isinstance(q, ZeroPhaseFIR):
        return q
    if isinstance(q, (int, float)) and not isinstance(q, bool):
        return ZeroPhaseFIR.lowpass(float(q), dt)
    raise InputError("q", "None, a ZeroPhaseFIR or a cutoff frequency in Hz", q)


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
    """

    kind: str
    model: VehicleModel
    q: ZeroPhaseFIR
    gains: dict[str, Any]
    filter: DiscreteSS | None
    q_edges: str = "mirror"
    inverse_op: Any = None
    _solvers: dict = field(default_factory=dict, repr=False)

    # -- construction ------------------------------------------------------------
    @classmethod
    def design(
        cls,
        kind: str,
        model: VehicleModel,
        *,
        q: ZeroPhaseFIR | float | None = None,
        kp: ArrayLike | None = None,
        kd: ArrayLike | None = None,
        gamma: float | None = None,
        lam: float | None = None,
        mu: float | None = None,
        q_edges: str = "mirror",
        noncausal_inverse: bool = False,
    ) -> IlcLaw:
        """Design the law ``kind`` on the nominal ``model``.

        Parameters
        ----------
        kind
            ``"p"``, ``"pd"``, ``"inverse"`` or ``"norm-optimal"``.
        model
            Nominal closed loop.
        q
            Robust filter: ``None`` (none), a :class:`ZeroPhaseFIR` or a cutoff in Hz.
        kp, kd
            P and D gains (``"p"``, ``"pd"``); ``kd`` in s.
        gamma
            Learning gain of ``"inverse"``.
        lam, mu
            Weights of ``"norm-optimal"`` (on the update and on its first difference).
        q_edges
            ``"mirror"`` (default) or ``"hold"``: ``Q`` at the trial's ends.
        noncausal_inverse
            ``"inverse"`` on a non-minimum-phase model: use the stable non-causal
            inverse instead of refusing (see the module doc; noise-sensitive).

        Unset gains take the defaults in :data:`GAINS`; a gain the law does not use
        is an error.

        Raises
        ------
        InputError
            Unknown law, a gain of another law, a bad value.
        LearningError
            ``"inverse"`` on a non-minimum-phase model, or a model without a
            one-sample inverse.
        """
        if kind not in ILC_LAWS:
            raise InputError("law", f"one of {list(KINDS)}", kind)
        if q_edges not in Q_EDGES:
            raise InputError("q_edges", f"one of {list(Q_EDGES)}", q_edges)
        if not isinstance(model, VehicleModel):
            raise InputError("model", "a VehicleModel (the nominal closed loop)", type(model))
        given = {"kp": kp, "kd": kd, "gamma": gamma, "lam": lam, "mu": mu}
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
            try:
                filt = cls._inverse(model).scaled(left=g * np.eye(3))
            except LearningError as exc:
                op = _stable_inverse(model) if noncausal_inverse else None
                if op is None:
                    raise exc from None
                return cls(kind, model, qf, gains, None, q_edges, op)
        else:
            gains["lam"] = nonnegative("lam", values["lam"])
            gains["mu"] = nonnegative("mu", values["mu"])
            cb = P.markov(2)[1]
            if gains["lam"] == 0 and np.linalg.matrix_rank(cb) < 3:
                raise InputError("lam", "a positive weight (C B is singular)", 0.0)
            filt = None
        return cls(kind, model, qf, gains, filt, q_edges)

    @staticmethod
    def _inverse(model: VehicleModel) -> DiscreteSS:
        """``inv(zP)``: the causal inverse of :mod:`pmol.inverse` (one check, ILC's advice)."""
        try:
            inv = make_inverse(model.discrete, "causal")
        except LearningError as exc:
            raise LearningError(
                f"law 'inverse' on {model.name!r}: {exc}. For ILC use law 'norm-optimal' (a "
                "bounded lifted inverse), or noncausal_inverse=True (a stable non-causal "
                "inverse, noise-sensitive)"
            ) from None
        return inv.recursion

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
        qs = "no Q" if self.q.half == 0 else f"Q low pass {self.q.cutoff_hz:g} Hz"
        if self.inverse_op is not None:
            qs += "; stable non-causal inverse"
        return f"{self.kind} ({', '.join(parts)}; {qs})"

    # -- the update --------------------------------------------------------------
    def solver(self, samples: int) -> NormOptimalSolver:
        """The Riccati solver of ``"norm-optimal"`` for ``samples`` samples.

        The gains (:class:`~pmol.lti.lq.LQTracking`) are computed once per law and
        serve every trial length.
        """
        if self.kind != "norm-optimal":
            raise InputError("law", "'norm-optimal' for a Riccati solver", self.kind)
        if "lq" not in self._solvers:
            self._solvers["lq"] = LQTracking(
                self.model.discrete.advanced(),
                input_weight=self.gains["lam"],
                rate_weight=self.gains["mu"],
            )
        return NormOptimalSolver(
            self.model.discrete.advanced(),
            samples,
            self.gains["lam"],
            self.gains["mu"],
            lq=self._solvers["lq"],
        )

    def step(self, h: ArrayLike) -> NDArray[np.float64]:
        """``L e`` ``(N - 1, 3)`` (m), before ``Q``: the update of the reachable samples.

        ``h`` is the measured error ``(N, 3)`` (m); ``e = h[1:]``.
        """
        h = _check_signal("h", h)
        if self.filter is not None:
            return self.filter.run(h[1:])
        if self.inverse_op is not None:
            return self.gains["gamma"] * self.inverse_op.apply(h[1:], None)
        return self.solver(h.shape[0] - 1).solve(h[1:])

    def apply_q(self, x: ArrayLike) -> NDArray[np.float64]:
        """``Q x`` over the whole record ``(n, c)``, the ends as set by ``q_edges``."""
        return apply_with_preview(x, self.q, None, edges=self.q_edges)

    def update(self, s: ArrayLike, h: ArrayLike) -> NDArray[np.float64]:
        """The next trial's shift ``(N, 3)`` (m): ``u = Q (s[:N-1] + L h[1:])``, ``u[-1]`` held.

        Parameters
        ----------
        s
            The shift flown in this trial, ``(N, 3)`` (m).
        h
            The error measured in this trial, ``(N, 3)`` (m).
        """
        s = _check_signal("s", s)
        h = _check_signal("h", h)
        if s.shape != h.shape:
            raise InputError("s", f"the shape of h {h.shape}", s.shape)
        u = self.apply_q(s[:-1] + self.step(h))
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
        reg = self.gains["lam"] + self.gains["mu"] * np.abs(1 - 1 / z) ** 2
        return np.linalg.solve(PaH @ Pa + reg[:, None, None] * np.eye(3), PaH)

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
        Dm = np.kron(np.eye(m) - np.eye(m, k=-1), np.eye(c))
        lhs = Pa.T @ Pa + self.gains["lam"] * np.eye(c * m) + self.gains["mu"] * (Dm.T @ Dm)
        return np.linalg.solve(lhs, Pa.T)

    def lifted_q(self, samples: int) -> NDArray[np.float64]:
        """``Q`` lifted over ``samples`` samples, ``(n, n)`` per channel, ends included."""
        return self.apply_q(np.eye(int(samples)))


def _stable_inverse(model: VehicleModel) -> Any:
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


def _check_signal(where: str, x: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 2:
        raise InputError(where, "an array of shape (N, 3) with N >= 2", arr.shape)
    if not np.all(np.isfinite(arr)):
        raise InputError(where, "finite values", "non-finite entries")
    return arr
