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
from pmol.inverse.base import Inverse
from pmol.inverse.registry import make_inverse
from pmol.lti.coupling import channel_groups
from pmol.lti.statespace import DiscreteSS, check_dt, static_gain
from pmol.lti.zerophase import IDENTITY, ZeroPhaseFIR, apply_with_preview
from pmol.models.vehicle import VehicleModel

__all__ = [
    "LAWS",
    "LawFilters",
    "SourceTerm",
    "design_term",
    "apply_term",
    "term_warnings",
    "learn_shift",
    "LearnedShift",
    "learned_axes",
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
        The inverse of ``z P`` (:mod:`pmol.inverse.registry`): causal for a
        minimum-phase learner, else stable or norm-optimal with preview; it runs
        in batch and sample by sample (:mod:`pmol.transfer.streaming`).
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
        (:func:`pmol.inverse.registry.make_inverse`).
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
    Ttil, Tktil, r = _common_difference_factor(P, Pk)
    if r:
        notes.append(f"divided (1 - z^-1)^{r} out of T and T_k (integral action in both loops)")
    Tk_inv = Tktil.inverse("inv(T_k)")
    rho = Tk_inv.spectral_radius()
    if rho >= 1.0 + 1e-9:
        raise LearningError(
            f"the open loop of source {source.name!r} is unstable (pole radius {rho:.4g} after "
            f"removing {r} common integrator(s)): the law's T_k^-1 diverges; a closed loop "
            "whose open loop P_k (I - P_k)^-1 is unstable cannot teach another vehicle by this "
            "law: use it as a target, learn from its own flights (the same model), or identify "
            "it again"
        )
    if rho >= 1.0 - 1e-9:
        notes.append(
            f"T_k^-1 of {source.name!r} keeps a pole on the unit circle (the two loops do not "
            "share their integral action): the shift can drift; saturation applies"
        )
    if law == "exact":
        chain = Ttil @ lam_inv @ Tk_inv  # T~ Lambda^-1 T~_k^-1, causal
        pre_h, pre_s, mid, post = chain, chain @ Pk, None, None
        preview = 1 + q.half + need
    else:
        # M_k^-1 = T_k^-1 P_k P^-1 T = (T~_k^-1 zP_k) Inv (T~), then Lambda^-1
        pre_h, pre_s = _identity(dt), None
        mid = Ttil
        post = lam_inv @ Tk_inv @ Pk.advanced("zP_k")
        preview = 1 + q.half + 2 * need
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


def start_ramp(half: int) -> NDArray[np.float64]:
    """The smooth ramp ``w[t]``, ``t = 0 .. half - 1``, from 0 to 1 with every derivative 0.

    With a robust filter of half-length ``K``, the inverse's (low-passed) input is
    multiplied by it on its first ``K`` samples (:func:`apply_term`). The inverse
    starts from rest (the vehicle is at rest before ``t_0``), while the low-passed
    input at ``t_0`` averages ``K`` samples of the record: without the ramp a noisy
    start is a jump at ``t_0``, which the inverse (gain of hundreds near Nyquist)
    turns into metres of ringing. The ramp is ``psi(u) / (psi(u) + psi(1 - u))``,
    ``psi(u) = exp(-1/u)``, ``u = (t + 1) / (K + 1)``: infinitely smooth at both ends,
    since an inverse of a loop of relative degree ``n`` differentiates its input ``n``
    times (a raised cosine, whose curvature jumps where it ends, left a 650 m/s^2
    setpoint spike on the demo). The route starts at rest, so its error there is
    small and the ramp costs little.
    """
    u = (np.arange(half) + 1.0) / (half + 1.0)

    def psi(x: NDArray) -> NDArray:
        return np.exp(-1.0 / x)

    return psi(u) / (psi(u) + psi(1.0 - u))


def _start_from_rest(x: NDArray, half: int) -> NDArray:
    if half == 0 or x.shape[0] == 0:
        return x
    n = min(half, x.shape[0])
    out = x.copy()
    out[:n] *= start_ramp(half)[:n, None]
    return out


def apply_term(
    filters: LawFilters, h: ArrayLike, s: ArrayLike, available: int | None
) -> NDArray[np.float64]:
    """Run one term on the source's error ``h`` and shift ``s`` ``(N, 3)``.

    ``available`` is the source's lead over the learner (samples), ``None`` for
    a recorded flight. The weight is included.
    """
    h = np.asarray(h, dtype=float)
    s = np.asarray(s, dtype=float)
    if available is not None and available < 1:
        # not even the one sample the inverse needs: the shift comes late, by the deficit
        late = 1 - available
        core = apply_term(filters, h, s, 1)
        return np.vstack(
            [np.zeros((min(late, core.shape[0]), 3)), core[: max(0, len(core) - late)]]
        )
    b = filters.budget(available)
    pre = filters.pre_h.run(h)
    if filters.pre_s is not None:
        pre = pre + filters.pre_s.run(s)
    # advance: x[t] = pre[t + 1], i.e. source sample t + 1 is needed at t
    x = np.vstack([pre[1:], pre[-1:]])
    xq = _start_from_rest(apply_with_preview(x, filters.q, b["q_h"]), filters.q.half)
    out = filters.inverse.apply(xq, b["inverse"])
    if filters.mid is not None:
        y = out + apply_with_preview(s, filters.q, b["q_s"])
        out = filters.post.run(filters.inverse.apply(filters.mid.run(y), b["inverse_outer"]))
    return filters.weight * _hold_last(out)


def _hold_last(out: NDArray) -> NDArray:
    """The last sample's shift moves no output inside the record (it acts at ``t_N``): hold
    the one before, instead of what the inverse makes of the record's held last sample (a
    braking jump of up to metres when the record ends in motion)."""
    if out.shape[0] >= 2:
        out[-1] = out[-2]
    return out


def term_warnings(filters: LawFilters, available: int | None, who: str) -> list[str]:
    """What a term designed as ``filters`` warns about with the lead ``available``.

    ``who`` names the learner and the source (``"target <- source0"``).
    """
    out = [f"{who}: {note}" for note in filters.notes if "drift" in note]
    if available is not None and available < 1:
        out.append(
            f"{who}: the inverse needs 1 sample of preview, the source leads by {available}: "
            f"the shift is applied {1 - available} sample(s) late"
        )
    elif available is not None and available < filters.preview_needed:
        out.append(
            f"{who}: the filters need {filters.preview_needed} samples of preview, the source "
            f"leads by {available}: the inverse gets what there is first, the robust filter "
            "holds the samples not yet flown at the last one flown"
        )
    return out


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
    axes : ndarray of bool, shape (3,)
        The axes learned on (:func:`learned_axes`); the others have no shift.
    """

    shift: NDArray[np.float64]
    raw: NDArray[np.float64]
    saturated_samples: int
    filters: list[LawFilters]
    preview: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    axes: NDArray[np.bool_] = field(default_factory=lambda: np.ones(3, dtype=bool))


def learned_axes(
    learner: VehicleModel, sources: Sequence[VehicleModel], learner_name: str = "target"
) -> tuple[NDArray[np.bool_], list[str]]:
    """The axes a shift can be learned on, and why the others cannot.

    An axis is learned when the learner and every source used have a model for it
    (:attr:`~pmol.models.vehicle.VehicleModel.missing_axes`); the others get no shift.
    """
    mask = learner.learned_axes.copy()
    why = []
    for m in [learner, *sources]:
        note = f"{m.name!r} has no model for {', '.join(m.missing_axes)}"
        if m.missing_axes and note not in why:
            why.append(note)
        mask &= m.learned_axes
    notes = []
    if not mask.all():
        off = [a for a, k in zip("xyz", mask, strict=True) if not k]
        notes.append(
            f"{learner_name}: no shift on axis {', '.join(off)} ({'; '.join(why)}): that axis "
            "flies its route unchanged"
        )
        for m in [learner, *sources]:
            for i, j in m.entries:
                if i != j and mask[i] != mask[j]:
                    notes.append(
                        f"{learner_name}: {m.name!r} couples axis {'xyz'[j]} into {'xyz'[i]}, "
                        "one of which is not learned: the shift on the learned one ignores "
                        "that coupling"
                    )
    return mask, notes


def learn_shift(
    law: str,
    learner: VehicleModel,
    sources: Sequence[SourceTerm],
    *,
    q: ZeroPhaseFIR = IDENTITY,
    max_shift: float | None = None,
    inverse: str = "auto",
    learner_name: str = "target",
    inverse_weights: tuple[float, float] = (1e-8, 0.0),
    post: DiscreteSS | None = None,
) -> LearnedShift:
    """The learner's shift ``s = sum_k w_k s_k^``, saturated at ``max_shift`` (m).

    ``inverse`` chooses how the learner's loop is inverted
    (:func:`pmol.inverse.registry.make_inverse`). ``post`` is a causal filter run
    on the sum, from rest, before the saturation (a causal robust filter:
    :class:`pmol.transfer.robust.CausalLowpass`).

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
    mask, notes = learned_axes(learner, [s.model for s in sources if s.weight != 0], learner_name)
    warnings += notes
    for src in sources:
        if src.h.shape != (N, 3) or src.s.shape != (N, 3):
            raise InputError(f"{src.name}.h", f"shape ({N}, 3)", src.h.shape)
        if src.weight == 0:
            continue
        if not mask.all():  # no data enter from axes that are not learned
            src = SourceTerm(
                src.model,
                src.scale,
                src.h * mask,
                src.s * mask,
                src.weight,
                src.available,
                src.name,
            )
        filt = design_term(
            law,
            learner,
            src.model,
            src.scale,
            weight=src.weight,
            q=q,
            inverse=inverse,
            available=src.available,
            inverse_weights=inverse_weights,
        )
        avail = src.available
        preview.append(
            {
                "source": src.name,
                "preview_needed": filt.preview_needed,
                "preview_available": "all" if avail is None else avail,
                "inverse": filt.inverse.method,
            }
        )
        warnings += term_warnings(filt, avail, f"{learner_name} <- {src.name}")
        total += apply_term(filt, src.h, src.s, avail)
        used.append(filt)
    total *= mask
    if post is not None:
        total = post.run(total)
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
    return LearnedShift(total, raw, sat, used, preview, warnings, mask)
