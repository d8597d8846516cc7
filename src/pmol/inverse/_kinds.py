r"""The four bounded inverses of ``z P`` and how each is built.

``causal``
    ``inv(zP)`` (:func:`pmol.lti.one_step_inverse`), a recursion whose poles
    are the zeros of ``P``. Exact, needs no preview beyond ``x[t]``; refused for a
    non-minimum-phase ``P`` (it diverges).
``stable``
    Stable non-causal inversion: ``inv(zP)`` split (ordered real Schur form and a
    Sylvester equation, MIMO) into a stable part run forwards and an anti-stable
    part given its bounded solution, an anticausal sum over the preview. Exact
    for the whole record; with ``a`` samples of preview the truncation error
    decays like ``|zeta|^-a`` for the unstable zero ``zeta`` nearest the circle.
``zpetc``
    Tomizuka's zero-phase-error tracking controller per axis (axis-decoupled
    ``P`` only, :func:`pmol.lti.is_decoupled`): zero phase, unit DC gain,
    ``s`` samples of preview for ``s`` unstable zeros; not exact at higher
    frequencies.
``norm-optimal``
    ``min |x - zP u|^2 + w_s |u|^2 + w_d |Delta u|^2`` by LQ tracking with preview
    (:class:`pmol.lti.LQTracking`, linear in ``N``): over the whole record it is
    exactly the lifted ``(P'P + w_s I + w_d D'D)^-1 P' x``; with a finite preview
    it is the receding-horizon law whose model state follows the shift it has
    already output. Bounded for every ``P`` and preview.

``causal``, ``stable`` and ``zpetc`` output at ``t`` the operator applied to the
record held beyond the preview (:mod:`pmol.inverse`). Every output is
finite for finite input; no unstable recursion is ever run forwards.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pmol.errors import LearningError
from pmol.inverse._base import InverseBase, pairs
from pmol.inverse._split import SplitOperator, stable_split
from pmol.inverse._zpetc import zpetc_split
from pmol.lti import (
    DiscreteSS,
    LQTracking,
    OneStepInverse,
    Stage,
    format_zeros,
    is_decoupled,
    needed_preview,
)


class _SplitInverse(InverseBase):
    """An inverse held as a :class:`~pmol.inverse.SplitOperator`."""

    def __init__(self, P: DiscreteSS, op: SplitOperator, **kw) -> None:
        self.operator = op
        super().__init__(P, **kw)

    def _run(self, x, a):
        return self.operator.apply(x, a)

    def _stepper(self, a) -> Stage:
        return self.operator.stepper(a)

    def _response(self, f, a):
        return self.operator.response(f, a)

    def _truncation(self, a):
        return self.operator.truncation_error(a)

    def _extra(self) -> dict:
        return {
            "causal_states": self.operator.causal.n_states,
            "anticausal_taps": self.operator.anti_length(),
        }


class CausalInverse(_SplitInverse):
    """``inv(zP)``: exact with ``x[t]`` at ``t``; only for minimum-phase loops."""

    method = "causal"

    @property
    def recursion(self) -> DiscreteSS:
        """``inv(zP)`` as a :class:`DiscreteSS` (what the ILC ``inverse`` law runs)."""
        return self.operator.causal


class StableInverse(_SplitInverse):
    """Stable non-causal inversion: forward stable part, anticausal anti-stable part."""

    method = "stable"

    def _extra(self) -> dict:
        out = super()._extra()
        z = np.abs(self.unstable_zeros)
        out["slowest_unstable_zero_magnitude"] = float(z.min()) if z.size else None
        out["error_decay_per_sample"] = float(1.0 / z.min()) if z.size else 0.0
        return out


class ZPETCInverse(_SplitInverse):
    """Tomizuka's ZPETC per axis (axis-decoupled loops only)."""

    method = "zpetc"

    def __init__(self, P: DiscreteSS, op: SplitOperator, axis_zeros: list, **kw) -> None:
        self.axis_zeros = axis_zeros
        super().__init__(P, op, **kw)

    def _extra(self) -> dict:
        out = super()._extra()
        out["unstable_zeros_per_axis"] = [pairs(z) for z in self.axis_zeros]
        out["exact"] = False
        out["gain_error"] = "zP F = |B_u(e^-jw)|^2 / B_u(1)^2: zero phase, 1 at DC only"
        return out


class NormOptimalInverse(InverseBase):
    """``min |x - zP u|^2 + w_s |u|^2 + w_d |Delta u|^2`` (LQ tracking with preview).

    ``available=None``: the minimiser over the whole record (the lifted
    solution). A finite ``available = a``: at each ``t`` the infinite-horizon
    problem from the model state, ``x`` held at ``x[t + a]`` beyond the preview;
    only its first sample is output (receding horizon).
    """

    method = "norm-optimal"

    def __init__(self, P: DiscreteSS, lq: LQTracking, weights: tuple[float, float], **kw) -> None:
        self.lq = lq
        self.weights = weights
        super().__init__(P, **kw)

    def _run(self, x, a):
        return self.lq.solve(x) if a is None else self.lq.receding(x, a)

    def _stepper(self, a) -> Stage:
        return self.lq.stepper(a)

    def _response(self, f, a):
        return self.lq.response(f, a)

    def _truncation(self, a):
        if a is None:
            return 0.0
        norms = self.lq.anti.tap_norms()
        loop, dc = _lq_scales(self.lq)
        if a < 0:
            return float(loop * norms.sum() / dc)
        return float(loop * norms[a + 1 :].sum() / dc)

    def _extra(self) -> dict:
        return {
            "weights": list(self.weights),
            "riccati_steps": self.lq.riccati_steps,
            "closed_loop_radius": float(np.max(np.abs(np.linalg.eigvals(self.lq.Acl)))),
            "exact": False,
            "horizon": "whole record (lifted solution)"
            if self.preview is None
            else "receding, x held beyond the preview",
        }


def _lq_scales(lq: LQTracking) -> tuple[float, float]:
    """``|T_cl(1)|`` (the loop from feedforward to shift) and ``|F(1)|`` (steady state)."""
    loop = float(np.linalg.norm(lq.closed_loop.evaluate(1.0)[0]))
    dc = float(np.linalg.norm(lq.response(np.zeros(1), None)[0]))
    return loop, dc if dc > 0 else 1.0


# -- construction -------------------------------------------------------------------------
@dataclass(frozen=True)
class Design:
    """What every builder needs: the loop, its one-sample inverse and the options.

    Attributes
    ----------
    P
        The closed loop (checked: square, strictly proper, stable).
    osi
        ``inv(zP)`` and the zeros (:func:`pmol.lti.one_step_inverse`).
    preview, tol, weights
        As given to :func:`pmol.inverse.make_inverse`.
    chosen_by
        ``"user"`` or ``"auto"``.
    """

    P: DiscreteSS
    osi: OneStepInverse
    preview: int | None
    tol: float
    weights: tuple[float, float]
    chosen_by: str = "user"

    def common(self, notes: tuple[str, ...]) -> dict:
        return dict(
            preview=self.preview,
            tol=self.tol,
            zeros=self.osi.zeros if self.osi.system is not None else None,
            notes=notes,
            chosen_by=self.chosen_by,
        )

    def need_inverse(self, method: str) -> DiscreteSS:
        """``inv(zP)``, or the error saying that ``method`` needs it."""
        if self.osi.system is None:
            raise LearningError(
                f"{self.P.name}: {method} inversion needs an invertible first Markov parameter CB "
                f"({self.osi.reason}); use method='norm-optimal'"
            )
        return self.osi.system

    def refuse_on_circle(self, method: str) -> None:
        on = self.osi.on_circle
        if on.size:
            raise LearningError(
                f"{self.P.name} has zeros {format_zeros(on)} on the unit circle: no bounded "
                f"{method} inverse exists; use method='norm-optimal'"
            )


def build_causal(d: Design, notes: tuple[str, ...] = ()) -> CausalInverse:
    """``inv(zP)``; refused unless ``P`` is minimum phase."""
    inv = d.need_inverse("causal")
    if not d.osi.minimum_phase:
        raise LearningError(
            f"{d.P.name} is non-minimum phase: zeros {format_zeros(d.osi.unstable)} on or "
            "outside the unit circle, so its causal inverse diverges; use method='stable' "
            "(with preview), 'norm-optimal' or 'auto'"
        )
    return CausalInverse(d.P, SplitOperator(inv), preview_needed=0, **d.common(notes))


def build_stable(d: Design, notes: tuple[str, ...] = ()) -> StableInverse:
    """The stable non-causal split of ``inv(zP)``; refused for zeros on the circle."""
    inv = d.need_inverse("stable")
    d.refuse_on_circle("stable")
    op, _ = stable_split(inv)
    return StableInverse(d.P, op, preview_needed=op.preview_needed(d.tol), **d.common(notes))


def build_zpetc(d: Design, notes: tuple[str, ...] = ()) -> ZPETCInverse:
    """ZPETC per axis; refused for coupled loops and zeros on the circle."""
    d.need_inverse("zpetc")
    d.refuse_on_circle("zpetc")
    if not is_decoupled(d.P):
        raise LearningError(
            f"{d.P.name} is coupled (off-diagonal entries are non-zero): ZPETC is a per-axis "
            "(SISO) design; use method='stable' or 'norm-optimal', which invert the coupled "
            "loop exactly"
        )
    op, axis_zeros = zpetc_split(d.P)
    need = max((z.size for z in axis_zeros), default=0)
    return ZPETCInverse(d.P, op, axis_zeros, preview_needed=need, **d.common(notes))


def build_norm_optimal(d: Design, notes: tuple[str, ...] = ()) -> NormOptimalInverse:
    """LQ tracking of ``x`` by ``zP u`` with the weights ``(w_s, w_d)``."""
    w_s, w_d = d.weights
    lq = LQTracking(d.P.advanced(), input_weight=w_s, rate_weight=w_d)
    loop, dc = _lq_scales(lq)
    need = needed_preview(lq.anti.tap_norms(), d.tol * dc / max(loop, 1e-300))
    return NormOptimalInverse(
        d.P, lq, (float(w_s), float(w_d)), preview_needed=need, **d.common(notes)
    )
