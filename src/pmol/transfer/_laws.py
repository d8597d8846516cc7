r"""The learned shift: every source term run on its data, summed, kept bounded.

The shift is ``s = sum_k w_k s_k^`` (weights sum to one), each term filtered by
the robust filter ``Q`` (a zero-phase low pass) and run under the preview rule.

:func:`apply_term` runs one term's filters (designed by
:func:`pmol.transfer.design_term`, where the laws and their notation are
written) on a source's error and shift, under the preview rule: the lead the source
gives is shared between the inverse and the robust filter, and the inverse starts
from rest (:func:`start_ramp`). :func:`combine_terms` designs and applies the term of
every source (:class:`SourceTerm`), sums them on the axes that can be learned
(:func:`learned_axes`), refuses non-finite values and saturates the sum
(:class:`LearnedShift`).

(:func:`pmol.learn_shift` turns flights into these terms and calls :func:`combine_terms`.)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.lti import IDENTITY, DiscreteSS, ZeroPhaseFIR, apply_with_preview
from pmol.models import VehicleModel
from pmol.results import frame, safe_figure, series_figure
from pmol.transfer._design import LawFilters, design_term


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


def ramp_in(x: NDArray, half: int) -> NDArray:
    """``x`` (``(..., N, 3)``, samples on the second-last axis) times :func:`start_ramp` on
    its first ``half`` samples: the inverse's input under a robust filter of that half-length."""
    N = x.shape[-2]
    if half == 0 or N == 0:
        return x
    n = min(half, N)
    out = x.copy()
    out[..., :n, :] *= start_ramp(half)[:n, None]
    return out


def hold_last(out: NDArray) -> NDArray:
    """The last sample's shift moves no output inside the record (it acts at ``t_N``): hold
    the one before (samples on the second-last axis), instead of what the inverse makes of
    the record's held last sample (a braking jump of up to metres when the record ends in
    motion)."""
    if out.shape[-2] >= 2:
        out[..., -1, :] = out[..., -2, :]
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
    xq = ramp_in(apply_with_preview(x, filters.q, b["q_h"]), filters.q.half)
    out = filters.inverse.apply(xq, b["inverse"])
    if filters.mid is not None:
        y = out + apply_with_preview(s, filters.q, b["q_s"])
        out = filters.post.run(filters.inverse.apply(filters.mid.run(y), b["inverse_outer"]))
    return filters.weight * hold_last(out)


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
    """A learned shift with what was done to keep it bounded (:class:`pmol.Result`).

    :func:`pmol.fly` and :func:`pmol.io.write_shift` take it as it is.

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
    preview : list of dict
        Per source: the preview its filters need and the lead it gives.
    warnings : tuple of str
        What the learner had to do (fallbacks, preview shortfalls).
    axes : ndarray of bool, shape (3,)
        The axes learned on (:func:`learned_axes`); the others have no shift.
    dt : float or None
        Sample period (s) of the shift (the learner's model's).
    fallback_at : int or None
        The first sample where the sum became non-finite (the shift is zero from
        there on); ``None`` when it never did.
    """

    shift: NDArray[np.float64]
    raw: NDArray[np.float64]
    saturated_samples: int
    filters: list[LawFilters]
    preview: list[dict] = field(default_factory=list)
    warnings: tuple[str, ...] = ()
    axes: NDArray[np.bool_] = field(default_factory=lambda: np.ones(3, dtype=bool))
    dt: float | None = None
    fallback_at: int | None = None

    def __post_init__(self) -> None:
        self.warnings = tuple(self.warnings)

    @property
    def t(self) -> NDArray[np.float64]:
        """Sample times ``i dt`` (s) of the shift (``i`` without a ``dt``)."""
        return np.arange(self.shift.shape[0]) * (1.0 if self.dt is None else self.dt)

    @property
    def ok(self) -> bool:
        """True when some axis was learned and the shift stayed finite throughout."""
        return self.fallback_at is None and bool(np.any(self.axes))

    @property
    def message(self) -> str:
        """One line: the shift's size, or why it is not ok."""
        if self.fallback_at is not None:
            return (
                f"the learned shift became non-finite at sample {self.fallback_at} and is zero "
                "from there on"
            )
        if not np.any(self.axes):
            return "no axis could be learned: the shift is zero"
        axes = "".join(a for a, k in zip("xyz", self.axes, strict=True) if k)
        sat = f", saturated on {self.saturated_samples} samples" if self.saturated_samples else ""
        return (
            f"learned shift on axes {axes}: {self.shift.shape[0]} samples, max |shift| "
            f"{float(np.max(np.abs(self.shift), initial=0.0)):.4g} m{sat}"
        )

    def plot(self):
        """The shift per axis (and before saturation, where it was saturated)."""
        series = {"shift": self.shift}
        if self.saturated_samples:
            series["before saturation"] = self.raw
        return safe_figure(
            lambda: series_figure(self.t, series, title=self.message), "the learned shift"
        )

    def to_frame(self):
        """``t``, ``shift_{x,y,z}`` and ``raw_{x,y,z}`` (m) as a DataFrame."""
        cols = {"t": self.t}
        for name, a in (("shift", self.shift), ("raw", self.raw)):
            cols.update({f"{name}_{ax}": a[:, i] for i, ax in enumerate("xyz")})
        return frame(cols, attrs={"dt": self.dt}, what="LearnedShift.to_frame")


def learned_axes(
    learner: VehicleModel, sources: Sequence[VehicleModel], learner_name: str = "target"
) -> tuple[NDArray[np.bool_], list[str]]:
    """The axes a shift can be learned on, and why the others cannot.

    An axis is learned when the learner and every source used have a model for it
    (:attr:`~pmol.models.VehicleModel.missing_axes`); the others get no shift.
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


def combine_terms(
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
    """The learner's shift ``s = sum_k w_k s_k^`` of source terms, saturated at
    ``max_shift`` (m): the law on data already turned into terms (:class:`SourceTerm`);
    :func:`pmol.learn_shift` takes flights.

    ``inverse`` chooses how the learner's loop is inverted
    (:func:`pmol.inverse.make_inverse`). ``post`` is a causal filter run
    on the sum, from rest, before the saturation (a causal robust filter:
    :class:`pmol.transfer.CausalLowpass`).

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
    return finish_shift(total, max_shift, learner_name, used, preview, warnings, mask, learner.dt)


def finish_shift(
    total: NDArray,
    max_shift: float | None,
    who: str,
    used,
    preview,
    warnings: list,
    mask,
    dt: float | None = None,
) -> LearnedShift:
    """The summed terms ``total`` ``(N, 3)`` as the learned shift: zero from the first
    non-finite sample on, saturated at ``max_shift`` (m), each with a warning; ``used``,
    ``preview``, ``mask``, ``warnings`` and ``dt`` go into the :class:`LearnedShift`."""
    N = total.shape[0]
    bad = ~np.all(np.isfinite(total), axis=1)
    first = None
    if np.any(bad):
        first = int(np.argmax(bad))
        total[first:] = 0.0
        warnings.append(
            f"{who}: the learned shift became non-finite at sample {first}; "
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
                f"{who}: the shift was saturated at {max_shift} m on {sat} of {N} samples"
            )
    return LearnedShift(total, raw, sat, used, preview, tuple(warnings), mask, dt, first)
