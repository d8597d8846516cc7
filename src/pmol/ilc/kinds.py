"""The registry of ILC laws (names, gains, checks) and the helpers every law shares.

:mod:`pmol.ilc.laws` holds the laws themselves (:class:`~pmol.ilc.laws.IlcLaw`);
this module is its table of names and the pieces that do not depend on a law:
the ``Q`` filter's construction, the lifted block-Toeplitz matrix, the signal
check and the design of the inverse law's ``inv(zP)`` (see the laws' module doc).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, LearningError, PmolError
from pmol.inverse import make_inverse
from pmol.lti import IDENTITY, DiscreteSS, ZeroPhaseFIR, format_zeros, one_step_inverse, split_zeros
from pmol.models import VehicleModel
from pmol.validate import gain_matrix, nonnegative, positive

__all__ = [
    "ILC_LAWS",
    "IlcLawKind",
    "KINDS",
    "GAINS",
    "GAIN_CHECKS",
    "Q_EDGES",
    "ON_CIRCLE",
    "as_q_filter",
    "block_toeplitz",
    "check_signal",
    "design_inverse",
    "stable_inverse",
]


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
        from pmol.ilc.laws import IlcLaw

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
                "targets; pmol.ilc.ltv)",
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
