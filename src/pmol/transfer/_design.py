r"""The learning laws, and the design of one source term's filters.

Notation (all operators are discrete-time, 3 x 3, signals are deviations from
each flight's start point): ``P`` is the learner's closed loop, ``T = I - P``,
``F = -P``; source ``k`` has ``P_k``, flies the route ``Lambda_k r_d`` with its
own shift ``s_k`` and makes the error ``h_k = T_k Lambda_k r_d + F_k s_k``. For
a learner that is itself a source, ``Lambda_k`` is the *relative* scaling
``Lambda_k Lambda_learner^-1``.

``seed``
    The seed's unified law ``s_k^ = Lambda_k^-1 M_k^-1 (alpha_k s_k + L_k h_k)``
    with ``L_k = -alpha_k F^-1 = alpha_k P^-1`` (the sign corrected) and
    ``M_k = G G_k^-1``, ``G = T^-1 P`` (open loop), so
    ``M_k^-1 = T_k^-1 P_k P^-1 T``.
``exact``
    No high-gain approximation: ``s_k^ = -F^-1 T Lambda_k^-1 T_k^-1 (h_k - F_k s_k)``.
    With exact models, ``h_k - F_k s_k = T_k Lambda_k r_d`` so the bracket maps the
    source's data back to the learner's reference and ``F s^ = -T r_d``: zero
    error from the first sample a shift can reach.

Implementation. Each term is computed as ::

    s_k^ = Post_s Q s_k  +  Post_x Inv( Q adv( Pre_h h_k + Pre_s s_k ) )

where ``Pre``/``Post`` are causal proper systems, ``adv`` drops the first sample
(it cannot be changed by any shift: "advance, then filter"), and ``Inv`` is the
inverse of the learner's one-sample-advanced closed loop ``z P``. ``T`` and
``T_k`` both vanish at ``z = 1`` when the loops have integral action, so the
common factor ``(1 - z^-1)`` is divided out of both exactly (it is a scalar and
commutes with everything) before ``T_k`` is inverted: no marginally stable pole
is left in any filter.

:func:`design_term` builds these filters for one source (:class:`LawFilters`,
which also gives the term's frequency response and shares the source's lead
between its stages); :mod:`pmol.transfer` runs them and sums the terms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, LearningError, ModelError
from pmol.inverse import Inverse, make_inverse
from pmol.lti import IDENTITY, DiscreteSS, ZeroPhaseFIR, channel_groups, check_dt, static_gain
from pmol.models import VehicleModel

LAWS = ("seed", "exact")


def _identity(dt: float) -> DiscreteSS:
    return static_gain(np.eye(3), dt, "I")


def _sensitivity(P: DiscreteSS, name: str) -> DiscreteSS:
    """``T = I - P`` as a system."""
    return DiscreteSS(P.A, P.B, -P.C, np.eye(3) - P.D, P.dt, name)


def _common_difference_factor(P: DiscreteSS, Pk: DiscreteSS) -> tuple[DiscreteSS, DiscreteSS, int]:
    """``(T~, T~_k, r)`` with ``T = (1 - z^-1)^r T~`` and the same ``r`` for ``T_k``."""
    T = _sensitivity(P, "T")
    Tk = _sensitivity(Pk, "T_k")
    r = 0
    while r < 3:
        try:
            T2, Tk2 = T.divide_by_difference("T~"), Tk.divide_by_difference("T~_k")
        except ModelError:
            break
        T, Tk, r = T2, Tk2, r + 1
    return T, Tk, r


def _same_loop(P: DiscreteSS, Pk: DiscreteSS) -> bool:
    """Whether two closed loops are the same system (the same matrices)."""
    if P is Pk:
        return True
    return all(
        a.shape == b.shape and np.array_equal(a, b)
        for a, b in ((P.A, Pk.A), (P.B, Pk.B), (P.C, Pk.C), (P.D, Pk.D))
    )


def _take(need: int, budget: int | None) -> tuple[int | None, int | None]:
    """Give a stage ``need`` samples of preview out of ``budget``: ``(given, rest)``."""
    if budget is None:
        return None, None
    given = min(need, budget) if budget >= 0 else budget
    return given, budget - given


@dataclass(frozen=True)
class LawFilters:
    """The filters of one source term (see the module doc).

    ``exact``: ``s^ = w Inv(Q adv(pre_h h + pre_s s))``.
    ``seed``: ``s^ = w post( Inv( mid( Q s + Inv(Q adv h) ) ) )``.

    Attributes
    ----------
    pre_h, pre_s
        Causal maps of ``h_k`` and ``s_k`` before the advance (``pre_s`` may be None).
    inverse
        The inverse of ``z P`` (:mod:`pmol.inverse`): causal for a
        minimum-phase learner, else stable or norm-optimal with preview; it runs
        in batch and sample by sample (:mod:`pmol.transfer`).
    mid, post
        Causal maps around the seed law's second inverse (None for ``exact``).
    preview_needed
        Samples of source data beyond ``t`` that the term needs at ``t`` for
        the stated accuracy of every stage.
    notes
        What the design found (factors divided out, the inverse chosen, ...).
    """

    law: str
    pre_h: DiscreteSS
    pre_s: DiscreteSS | None
    inverse: Inverse
    mid: DiscreteSS | None
    post: DiscreteSS | None
    q: ZeroPhaseFIR
    weight: float
    preview_needed: int
    notes: tuple[str, ...] = ()

    @property
    def dt(self) -> float:
        """Sample period (s)."""
        return self.pre_h.dt

    def frequency_maps(self, f_hz: ArrayLike) -> tuple[NDArray, NDArray]:
        """Responses ``(H, S)`` of the term (weight included) from ``h_k`` and ``s_k``.

        Returns two arrays ``(len(f), 3, 3)``.
        """
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        dt = self.dt
        q = self.q.response(f, dt)[:, None, None]
        adv = np.exp(2j * np.pi * f * dt)[:, None, None]
        inv = self.inverse.frequency_response(f)
        H = inv @ (q * adv * self.pre_h.freqresp(f))
        S = np.zeros_like(H)
        if self.pre_s is not None:
            S = inv @ (q * adv * self.pre_s.freqresp(f))
        if self.mid is not None:
            outer = self.post.freqresp(f) @ inv @ self.mid.freqresp(f)
            H = outer @ H
            S = outer @ (q * np.eye(3))
        return self.weight * H, self.weight * S

    def budget(self, available: int | None) -> dict[str, int | None]:
        """How the source's lead is shared between the stages (samples of preview).

        The inverses are served first (their accuracy decides the shift), the
        robust filter gets the rest.
        """
        need = int(self.inverse.preview_needed)
        rest = None if available is None else available - 1
        second = None
        if self.mid is not None:
            second, rest = _take(need, rest)
        first, rest = _take(need, rest)
        q_h = rest
        q_s = None if available is None else available - (second or 0)
        return {"inverse_outer": second, "inverse": first, "q_h": q_h, "q_s": q_s}

    def describe(self) -> dict:
        """JSON-able summary of the term's design."""
        return {
            "law": self.law,
            "weight": self.weight,
            "preview_needed": self.preview_needed,
            "inverse": self.inverse.method,
            "inverse_preview_needed": int(self.inverse.preview_needed),
            "robust_filter_half_length": self.q.half,
            "notes": list(self.notes),
        }


def _through_sensitivities(
    law: str,
    P: DiscreteSS,
    Pk: DiscreteSS,
    lam_inv: DiscreteSS,
    half: int,
    need: int,
    source_name: str,
    notes: list[str],
) -> tuple[DiscreteSS, DiscreteSS | None, DiscreteSS | None, DiscreteSS | None, int]:
    """``(pre_h, pre_s, mid, post, preview)`` of ``law`` through ``T~`` and ``T~_k^-1``.

    ``half`` is the robust filter's half-length, ``need`` the inverse's preview
    (samples); what the design finds is appended to ``notes``.
    """
    dt = P.dt
    Ttil, Tktil, r = _common_difference_factor(P, Pk)
    if r:
        notes.append(f"divided (1 - z^-1)^{r} out of T and T_k (integral action in both loops)")
    Tk_inv = Tktil.inverse("inv(T_k)")
    rho = Tk_inv.spectral_radius()
    if rho >= 1.0 + 1e-9:
        raise LearningError(
            f"the open loop of source {source_name!r} is unstable (pole radius {rho:.4g} after "
            f"removing {r} common integrator(s)): the law's T_k^-1 diverges; a closed loop "
            "whose open loop P_k (I - P_k)^-1 is unstable cannot teach another vehicle by this "
            "law: use it as a target, learn from its own flights (the same model), or identify "
            "it again"
        )
    if rho >= 1.0 - 1e-9:
        notes.append(
            f"T_k^-1 of {source_name!r} keeps a pole on the unit circle (the two loops do not "
            "share their integral action): the shift can drift; saturation applies"
        )
    if law == "exact":
        chain = Ttil @ lam_inv @ Tk_inv  # T~ Lambda^-1 T~_k^-1, causal
        pre_h, pre_s, mid, post = chain, chain @ Pk, None, None
        preview = 1 + half + need
    else:
        # M_k^-1 = T_k^-1 P_k P^-1 T = (T~_k^-1 zP_k) Inv (T~), then Lambda^-1
        pre_h, pre_s = _identity(dt), None
        mid = Ttil
        post = lam_inv @ Tk_inv @ Pk.advanced("zP_k")
        preview = 1 + half + 2 * need
    return pre_h, pre_s, mid, post, preview


def design_term(
    law: str,
    learner: VehicleModel,
    source: VehicleModel,
    scale: ArrayLike,
    *,
    weight: float = 1.0,
    q: ZeroPhaseFIR = IDENTITY,
    inverse: str = "auto",
    available: int | None = None,
    inverse_weights: tuple[float, float] = (1e-8, 0.0),
) -> LawFilters:
    """Design the filters of one source term of ``law``.

    Parameters
    ----------
    law
        ``"seed"`` or ``"exact"``.
    learner, source
        Nominal models of the vehicle that learns and of the source.
    scale
        ``Lambda_k`` (3,), the source's route scaling relative to the learner's.
    weight
        ``w_k``; the term is multiplied by it.
    q
        Robust filter.
    inverse
        ``"auto"``, ``"causal"``, ``"zpetc"``, ``"stable"`` or ``"norm-optimal"``
        (:func:`pmol.inverse.make_inverse`).
    available
        The source's lead (samples; ``None``: recorded), for the choice of the inverse.
    inverse_weights
        ``(w_s, w_d)`` of the norm-optimal inverse (``|u|^2`` and ``|Delta u|^2``
        against ``|x - zP u|^2``): larger values trade accuracy for less noise
        amplification.

    Raises
    ------
    LearningError
        Where a filter would be unstable (a causal inverse of a non-minimum-phase
        learner, an unstable open loop of the source).
    """
    if law not in LAWS:
        raise InputError("learning.law", f"one of {list(LAWS)}", law)
    check_dt(learner.dt, source.dt, f"models of {learner.name!r} and {source.name!r}")
    lam = np.asarray(scale, dtype=float).reshape(3)
    if np.any(lam == 0) or not np.all(np.isfinite(lam)):
        raise InputError("scale", "three finite non-zero numbers", lam.tolist())
    dt = learner.dt
    P, Pk = learner.discrete, source.discrete
    rest = None if available is None else available - 1 - (q.half if law == "exact" else 0)
    inv = make_inverse(
        P, inverse, preview=None if rest is None else max(rest, 0), weights=inverse_weights
    )
    notes = [f"inverse of z P[{learner.name}]: {inv.method}"]
    notes += [str(n) for n in getattr(inv, "notes", ())]
    lam_inv = static_gain(np.diag(1.0 / lam), dt, "inv(Lambda)")
    need = int(inv.preview_needed)
    same = _same_loop(P, Pk) and (np.ptp(lam) == 0 or channel_groups(P) == [[0], [1], [2]])
    if law == "exact" and same:
        # the source is the learner's own loop: T~ Lambda^-1 T~_k^-1 = Lambda^-1 exactly
        # (Lambda commutes with T), whatever the stability of T_k^-1 on its own
        notes.append("the source's model is the learner's: T Lambda^-1 T_k^-1 = Lambda^-1")
        pre_h, pre_s, mid, post = lam_inv, lam_inv @ Pk, None, None
        preview = 1 + q.half + need
    else:
        pre_h, pre_s, mid, post, preview = _through_sensitivities(
            law, P, Pk, lam_inv, q.half, need, source.name, notes
        )
    return LawFilters(
        law=law,
        pre_h=pre_h,
        pre_s=pre_s,
        inverse=inv,
        mid=mid,
        post=post,
        q=q,
        weight=float(weight),
        preview_needed=preview,
        notes=tuple(notes),
    )
