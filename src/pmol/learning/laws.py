r"""The learning laws: the target's setpoint shift from the sources' flights.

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

The shift is ``s = sum_k w_k s_k^`` (weights sum to one), each term filtered by
the robust filter ``Q`` (a zero-phase low pass) and run under the preview rule.

Implementation. Each term is computed as ::

    s_k^ = Post_s Q s_k  +  Post_x Inv( Q adv( Pre_h h_k + Pre_s s_k ) )

where ``Pre``/``Post`` are causal proper systems, ``adv`` drops the first sample
(it cannot be changed by any shift: "advance, then filter"), and ``Inv`` is the
inverse of the learner's one-sample-advanced closed loop ``z P``. ``T`` and
``T_k`` both vanish at ``z = 1`` when the loops have integral action, so the
common factor ``(1 - z^-1)`` is divided out of both exactly (it is a scalar and
commutes with everything) before ``T_k`` is inverted: no marginally stable pole
is left in any filter.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, LearningError, ModelError
from pmol.filters.robust import IDENTITY, ZeroPhaseFIR, apply_with_preview
from pmol.models.lti import DiscreteSS, check_dt, static_gain
from pmol.models.vehicle import VehicleModel

__all__ = [
    "LAWS",
    "LawFilters",
    "SourceTerm",
    "design_term",
    "apply_term",
    "learn_shift",
    "LearnedShift",
]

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


@dataclass(frozen=True)
class LawFilters:
    """The filters of one source term (see the module doc).

    Attributes
    ----------
    pre_h, pre_s
        Causal maps of ``h_k`` and ``s_k`` before the advance (``pre_s`` may be None).
    inverse
        The inverse of ``z P``: biproper, its poles are the learner's zeros.
    post_x, post_s
        Causal maps after the inverse (``post_s``, on ``Q s_k``, may be None).
    preview_needed
        Samples of source data beyond ``t`` that the term needs at ``t``.
    notes
        What the design found (factors divided out, etc.).
    """

    law: str
    pre_h: DiscreteSS
    pre_s: DiscreteSS | None
    inverse: DiscreteSS
    post_x: DiscreteSS
    post_s: DiscreteSS | None
    q: ZeroPhaseFIR
    weight: float
    preview_needed: int
    notes: tuple[str, ...] = ()

    def frequency_maps(self, f_hz: ArrayLike) -> tuple[NDArray, NDArray]:
        """Responses ``(H, S)`` of the term (weight included) from ``h_k`` and ``s_k``.

        Returns two arrays ``(len(f), 3, 3)``.
        """
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        dt = self.inverse.dt
        q = self.q.response(f, dt)[:, None, None]
        adv = np.exp(2j * np.pi * f * dt)[:, None, None]
        inv = self.inverse.freqresp(f)
        post_x = self.post_x.freqresp(f)
        H = post_x @ inv @ (q * adv * self.pre_h.freqresp(f))
        S = np.zeros_like(H)
        if self.pre_s is not None:
            S = S + post_x @ inv @ (q * adv * self.pre_s.freqresp(f))
        if self.post_s is not None:
            S = S + q * self.post_s.freqresp(f)
        return self.weight * H, self.weight * S


def design_term(
    law: str,
    learner: VehicleModel,
    source: VehicleModel,
    scale: ArrayLike,
    *,
    weight: float = 1.0,
    q: ZeroPhaseFIR = IDENTITY,
    learner_name: str = "target",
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

    Raises
    ------
    LearningError
        Where a filter is unstable (a non-minimum-phase learner, an unstable
        open loop of the source).
    """
    if law not in LAWS:
        raise InputError("learning.law", f"one of {list(LAWS)}", law)
    check_dt(learner.dt, source.dt, f"models of {learner.name!r} and {source.name!r}")
    lam = np.asarray(scale, dtype=float).reshape(3)
    if np.any(lam == 0) or not np.all(np.isfinite(lam)):
        raise InputError("scale", "three finite non-zero numbers", lam.tolist())
    dt = learner.dt
    P, Pk = learner.discrete, source.discrete
    Pa = P.advanced("zP")
    try:
        inv = Pa.inverse("inv(zP)")
    except ModelError as exc:
        raise LearningError(
            f"the closed loop of {learner.name!r} has no one-sample inverse ({exc}); it needs more "
            "preview"
        ) from None
    zeros = inv.poles()
    if zeros.size and np.max(np.abs(zeros)) >= 1.0 - 1e-9:
        bad = zeros[np.abs(zeros) >= 1.0 - 1e-9]
        raise LearningError(
            f"the sampled closed loop of {learner.name!r} is non-minimum phase (zeros "
            f"{np.round(bad, 4).tolist()} on or outside the unit circle): its causal inverse "
            "diverges. Use a stable (non-causal) or norm-optimal inverse with preview"
        )
    Ttil, Tktil, r = _common_difference_factor(P, Pk)
    notes = []
    if r:
        notes.append(f"divided (1 - z^-1)^{r} out of T and T_k (integral action in both loops)")
    try:
        Tk_inv = Tktil.inverse("inv(T_k)")
    except ModelError as exc:  # pragma: no cover - T_k has D = I
        raise LearningError(str(exc)) from None
    rho = Tk_inv.spectral_radius()
    if rho >= 1.0 + 1e-9:
        raise LearningError(
            f"the open loop of source {source.name!r} is unstable (pole radius {rho:.4g} after "
            f"removing {r} common integrator(s)): the law's T_k^-1 diverges"
        )
    if rho >= 1.0 - 1e-9:
        notes.append(
            f"T_k^-1 of {source.name!r} keeps a pole on the unit circle (the two loops do not "
            "share their integral action): the shift can drift; saturation applies"
        )
    lam_inv = static_gain(np.diag(1.0 / lam), dt, "inv(Lambda)")
    if law == "exact":
        chain = Ttil @ lam_inv @ Tk_inv  # T~ Lambda^-1 T~_k^-1, causal
        pre_h = chain
        pre_s = chain @ Pk
        post_x = _identity(dt)
        post_s = None
    else:
        Pka = Pk.advanced("zP_k")
        m_inv = Tk_inv @ Pka @ inv @ Ttil  # M_k^-1 = T_k^-1 P_k P^-1 T, causal
        pre_h = _identity(dt)
        pre_s = None
        post_x = lam_inv @ m_inv
        post_s = post_x
    return LawFilters(
        law=law,
        pre_h=pre_h,
        pre_s=pre_s,
        inverse=inv,
        post_x=post_x,
        post_s=post_s,
        q=q,
        weight=float(weight),
        preview_needed=1 + q.half,
        notes=tuple(notes),
    )


def apply_term(
    filters: LawFilters, h: ArrayLike, s: ArrayLike, available: int | None
) -> NDArray[np.float64]:
    """Run one term on the source's error ``h`` and shift ``s`` ``(N, 3)``.

    ``available`` is the source's lead over the learner (samples), ``None`` for
    a recorded flight. The weight is included.
    """
    h = np.asarray(h, dtype=float)
    s = np.asarray(s, dtype=float)
    pre = filters.pre_h.run(h)
    if filters.pre_s is not None:
        pre = pre + filters.pre_s.run(s)
    # advance: x[t] = pre[t + 1], i.e. source sample t + 1 is needed at t
    x = np.vstack([pre[1:], pre[-1:]])
    avail_x = None if available is None else available - 1
    out = filters.inverse.run(apply_with_preview(x, filters.q, avail_x))
    out = filters.post_x.run(out)
    if filters.post_s is not None:
        out = out + filters.post_s.run(apply_with_preview(s, filters.q, available))
    return filters.weight * out


@dataclass(frozen=True)
class SourceTerm:
    """A source's data as the learner sees them.

    Attributes
    ----------
    model
        The source's nominal model.
    scale
        Its route scaling relative to the learner's route.
    h, s
        Its measured tracking error and its own shift, ``(N, 3)`` deviations (m).
    weight
        ``w_k``.
    available
        Its lead over the learner in samples (``None``: recorded beforehand).
    name
        For reports.
    """

    model: VehicleModel
    scale: NDArray[np.float64]
    h: NDArray[np.float64]
    s: NDArray[np.float64]
    weight: float
    available: int | None
    name: str = "source"


@dataclass
class LearnedShift:
    """A learned shift with what was done to keep it bounded.

    Attributes
    ----------
    shift : ndarray, shape (N, 3)
        The shift (m) to add to the learner's setpoint, after saturation.
    raw : ndarray, shape (N, 3)
        Before saturation.
    saturated_samples : int
        Samples where at least one axis hit ``max_shift``.
    filters : list of LawFilters
        The filters used, one per source with non-zero weight.
    warnings : list of str
        What the learner had to do (fallbacks, preview shortfalls).
    """

    shift: NDArray[np.float64]
    raw: NDArray[np.float64]
    saturated_samples: int
    filters: list[LawFilters]
    preview: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def learn_shift(
    law: str,
    learner: VehicleModel,
    sources: Sequence[SourceTerm],
    *,
    q: ZeroPhaseFIR = IDENTITY,
    max_shift: float | None = None,
    learner_name: str = "target",
) -> LearnedShift:
    """The learner's shift ``s = sum_k w_k s_k^``, saturated at ``max_shift`` (m).

    Non-finite values (which only an unstable filter could produce) are never
    emitted: from the first one on, the shift falls back to zero and a warning
    says so.
    """
    if not sources:
        raise InputError(f"{learner_name}: sources", "at least one source to learn from", 0)
    N = sources[0].h.shape[0]
    total = np.zeros((N, 3))
    used: list[LawFilters] = []
    preview: list[dict] = []
    warnings: list[str] = []
    for src in sources:
        if src.h.shape != (N, 3) or src.s.shape != (N, 3):
            raise InputError(f"{src.name}.h", f"shape ({N}, 3)", src.h.shape)
        if src.weight == 0:
            continue
        filt = design_term(law, learner, src.model, src.scale, weight=src.weight, q=q)
        for note in filt.notes:
            if "drift" in note:
                warnings.append(f"{learner_name} <- {src.name}: {note}")
        avail = src.available
        preview.append(
            {"source": src.name, "preview_needed": filt.preview_needed, "preview_available": avail}
        )
        if avail is not None and avail < filt.preview_needed:
            warnings.append(
                f"{learner_name} <- {src.name}: the filters need {filt.preview_needed} samples of "
                f"preview, the source leads by {avail}; the samples not yet flown are held at the "
                "last one flown (the shift is late by the difference)"
            )
        total += apply_term(filt, src.h, src.s, avail)
        used.append(filt)
    bad = ~np.all(np.isfinite(total), axis=1)
    if np.any(bad):
        first = int(np.argmax(bad))
        total[first:] = 0.0
        warnings.append(
            f"{learner_name}: the learned shift became non-finite at sample {first}; "
            "it falls back to zero from there"
        )
    raw = total.copy()
    sat = 0
    if max_shift is not None:
        hit = np.any(np.abs(total) > max_shift, axis=1)
        sat = int(hit.sum())
        total = np.clip(total, -max_shift, max_shift)
        if sat:
            warnings.append(
                f"{learner_name}: the shift was saturated at {max_shift} m on {sat} of {N} samples"
            )
    return LearnedShift(total, raw, sat, used, preview, warnings)
