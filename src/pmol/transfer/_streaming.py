r"""The learning laws sample by sample, for live use, in bounded memory.

:class:`StreamingTerm` runs one source term of a law with the very filter objects
of :func:`pmol.transfer.design_term` (every inverse: causal, stable, ZPETC,
norm-optimal), one source sample at a time; :class:`StreamingLearner` sums the
terms, guards against non-finite values and saturates, like
:func:`~pmol.transfer.combine_terms`. Both give the batch numbers on the same
data (the tests check 1e-10 for every inverse at leads 0, 1, 5 and "all").

The API a live node calls
-------------------------
::

    live = StreamingLearner.design("exact", target_model, sources, q=q, max_shift=5.0)
    for each received sample of source k (in any interleaving):
        for shift_t in live.push(k, h_t, s_t):   # h_t, s_t: (3,) m, deviations
            send(setpoint_t + shift_t)            # shift samples come out in order
    for shift_t in live.finish():                 # every source's record ended
        ...

* ``push(k, h, s) -> list of (3,) arrays``: the learner's shift samples that became
  computable, in order (sample ``emitted``, ``emitted + 1``, ...). With leads
  ``L_k`` the shift for the learner's sample ``t`` is out as soon as every
  source has delivered its sample ``t + L_k``: when the source flies ``L_k``
  samples ahead, the shift is there in time for the learner's sample ``t``.
* ``finish()``: the records ended; returns the remaining samples (the last
  samples held, as the batch law does). No ``push`` after it.
* ``emitted``, ``saturated_samples``, ``warnings``, ``buffer_sizes()``.

As the batch law, an axis without a model in the learner or a source is not
learned (its samples are zeroed, its shift is zero: ``axes``), the inverse's
input starts from rest under a robust filter (the start ramp), and a causal
``post`` filter may run on the summed shift before the saturation.

A lead ``L < 1`` (less than the one sample the inverse needs) makes the shift
``1 - L`` samples late, as in the batch law. A lead ``"all"`` (or ``None``: a
recorded source) means the whole record is needed before the first sample:
that term keeps its source's record (memory grows with it, two rows of 3
numbers per sample) and emits everything at ``finish()``, exactly the batch
result; a learner with such a source emits at ``finish()`` too.

Memory. With finite leads every stage holds fixed buffers: the filters' states,
a ring of ``K + a + 1`` samples for the robust filter (``K`` its half-length,
``a`` its preview) and of ``a' + 1`` samples for each inverse (``a'`` its
preview, at most its anticausal length), whatever the length of the flight
(``buffer_sizes()`` reports them; a test runs 10^6 samples). The learner's
queues of finished term samples hold only what one source is ahead of another
in the interleaving. One sample costs a fixed number of small matrix products,
``O(preview)`` for the norm-optimal receding law.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.lti import (
    IDENTITY,
    Advance,
    CausalStage,
    Chain,
    DiscreteSS,
    ZeroPhaseFIR,
    stack_inputs,
)
from pmol.models import VehicleModel
from pmol.transfer._batched import (
    FastGroup,
    StartRamp,
    TermGroup,
    fast_chain,
    q_stage,
    stage_signature,
)
from pmol.transfer._design import LawFilters, design_term
from pmol.transfer._laws import apply_term, learned_axes, term_warnings


def lead_of(available: object, where: str = "available") -> int | None:
    """A source's lead as an int, or ``None`` for ``"all"``/``None`` (a recorded source)."""
    if available is None or (isinstance(available, str) and available == "all"):
        return None
    if isinstance(available, bool) or not isinstance(available, (int, np.integer)):
        raise InputError(where, 'a whole number of samples, or "all" (recorded)', available)
    return int(available)


class StreamingTerm:
    """One term ``w_k s_k^`` of a law, fed one source sample at a time.

    Parameters
    ----------
    filters
        The term's filters (from :func:`~pmol.transfer.design_term`, designed
        with the same ``available`` for the same inverse as the batch law).
    available
        The source's lead over the learner in samples, or ``"all"`` / ``None``
        (a recorded source: everything is emitted at :meth:`finish`).
    """

    def __init__(self, filters: LawFilters, available: int | str | None) -> None:
        self.filters = filters
        self.weight = float(filters.weight)  # the term's share (a live learner may reweight)
        self.available = lead_of(available)
        self.received = 0
        self.emitted = 0
        self._ended = False
        self._pending: deque[NDArray] = deque()
        self._last_core: NDArray | None = None
        self._zero = np.zeros(3)
        if self.available is None:
            self.late = 0
            self._rows: list[NDArray] | None = []
            return
        self._rows = None
        # with less than the one sample of preview the inverse needs the shift comes late
        self.late = max(0, 1 - self.available)
        b = filters.budget(max(self.available, 1))
        if filters.pre_s is not None:
            pre = stack_inputs([filters.pre_h, filters.pre_s], "pre")
        else:
            pre = filters.pre_h
        self._use_s = filters.pre_s is not None
        stages = [CausalStage(pre), Advance(), q_stage(filters.q, b["q_h"])]
        if filters.q.half:
            stages.append(StartRamp(filters.q.half))
        self._main = Chain([*stages, filters.inverse.stepper(b["inverse"])])
        self._seed = filters.mid is not None
        if self._seed:
            self._qs = q_stage(filters.q, b["q_s"])
            self._outer = Chain(
                [
                    CausalStage(filters.mid),
                    filters.inverse.stepper(b["inverse_outer"]),
                    CausalStage(filters.post),
                ]
            )
            self._inner: deque[NDArray] = deque()
            self._qss: deque[NDArray] = deque()

    def push(self, h: ArrayLike, s: ArrayLike) -> list[NDArray[np.float64]]:
        """Feed source sample ``(h_t, s_t)`` (m, (3,) each); return the term samples now ready."""
        if self._ended:
            raise InputError("push", "no samples after finish()", None)
        hs = np.empty(6)  # a new array each sample: the stages may hold on to it
        try:
            hs[:3] = h
            hs[3:] = s
        except ValueError:
            raise InputError("push(h, s)", "two samples of 3 numbers (x, y, z)", (h, s)) from None
        self.received += 1
        if self._rows is not None:
            self._rows.append(hs)
            return []
        core = self._main.push(hs if self._use_s else hs[:3])
        if self._seed:
            s = hs[3:]
            self._inner.extend(core)
            self._qss.extend(self._qs.push(s))
            core = self._pair()
        self._pending.extend(core)
        return self._drain()

    def finish(self) -> list[NDArray[np.float64]]:
        """The source's record ended: emit the rest (its last sample held)."""
        if self._ended:
            return []
        self._ended = True
        if self._rows is not None:
            if not self._rows:
                return []
            hs = np.array(self._rows)
            h, s = hs[:, :3], hs[:, 3:]
            self._rows = []
            out = apply_term(self.filters, h, s, None)
            self.emitted = out.shape[0]
            return list(out)
        core = self._main.finish()
        if self._seed:
            self._inner.extend(core)
            self._qss.extend(self._qs.finish())
            core = self._pair()
            core.extend(self._outer.finish())
        self._pending.extend(core)
        # the record's last core sample is held at the one before (as apply_term)
        if len(self._pending) >= 2:
            self._pending[-1] = self._pending[-2]
        elif self._pending and self._last_core is not None:
            self._pending[-1] = self._last_core
        return self._drain()

    def _pair(self) -> list[NDArray]:
        out: list[NDArray] = []
        while self._inner and self._qss:
            out.extend(self._outer.push(self._inner.popleft() + self._qss.popleft()))
        return out

    def _drain(self) -> list[NDArray[np.float64]]:
        # term sample t is zero for t < late, else the core sample t - late
        out = []
        w = self.weight
        while self.emitted < self.received:
            if self.emitted < self.late:
                out.append(self._zero.copy())
            elif self._pending:
                self._last_core = self._pending.popleft()
                out.append(w * self._last_core)
            else:
                break
            self.emitted += 1
        if self._ended:
            self._pending.clear()  # the last `late` core samples fall after the record
        return out

    def buffer_sizes(self) -> dict[str, int]:
        """Lengths of every buffer the term holds (fixed for a finite lead)."""
        if self._rows is not None:
            return {"record": len(self._rows)}
        out = {f"main.{k}": v for k, v in self._main.buffer_sizes().items()}
        out["pending"] = len(self._pending)
        if self._seed:
            out.update({f"outer.{k}": v for k, v in self._outer.buffer_sizes().items()})
            out.update({f"q_s.{k}": v for k, v in self._qs.buffer_sizes().items()})
            out["inner"], out["q_s.out"] = len(self._inner), len(self._qss)
        return out


@dataclass(frozen=True)
class LiveSource:
    """A source as a live learner knows it before its data arrive.

    Attributes
    ----------
    model
        Its nominal model.
    scale
        ``Lambda_k`` (3,), its route scaling relative to the learner's route.
    weight
        ``w_k`` (0: not used).
    available
        Its lead over the learner in samples, or ``"all"`` (recorded).
    name
        For messages.
    """

    model: VehicleModel
    scale: ArrayLike
    weight: float = 1.0
    available: int | str | None = 1
    name: str = "source"


class StreamingLearner:
    """The learner's shift from several live sources, sample by sample.

    Parameters
    ----------
    terms
        One :class:`StreamingTerm` per source (``None`` for a source with weight 0:
        its samples are ignored).
    max_shift
        Saturation (m, per axis), or None.
    learner_name
        For messages.
    axes
        The axes learned on (3 booleans, :func:`~pmol.transfer.learned_axes`):
        the sources' samples and the shift are zero on the others (default: all).
    post
        A causal filter run on the summed shift before the saturation, as
        ``combine_terms(post=...)``.
    batched
        Step the terms whose filter chains have the same structure together (one
        product per stage and round of samples for all of them, see
        :meth:`groups`); their records must then end with the same number of
        samples. False: every term alone (its own chain of calls per sample).
    """

    def __init__(
        self,
        terms: Sequence[StreamingTerm | None],
        max_shift: float | None = None,
        *,
        learner_name: str = "target",
        axes: ArrayLike | None = None,
        post: DiscreteSS | None = None,
        batched: bool = True,
    ) -> None:
        self.terms = list(terms)
        if not any(t is not None for t in self.terms):
            raise InputError(f"{learner_name}: sources", "at least one source to learn from", 0)
        self.max_shift = max_shift
        self.learner_name = learner_name
        mask = np.ones(3, dtype=bool) if axes is None else np.asarray(axes, dtype=bool)
        self.axes = mask.reshape(3)
        self._mask = None if self.axes.all() else self.axes
        self._mask_f = tuple(float(x) for x in self.axes)
        self._post = post.stepper().step if post is not None else None
        # where each term's samples go: (group, position) or (None, None): its own chain
        self._route: list[tuple[TermGroup | FastGroup | None, int | None]] = [(None, None)] * len(
            self.terms
        )
        self._groups: list[TermGroup | FastGroup] = []
        self._group_parts: list[deque[tuple]] = []
        by_sig: dict[tuple, list[int]] = {}
        for k, t in enumerate(self.terms):
            sig = None if t is None or not batched else _term_signature(t)
            if sig is not None:
                by_sig.setdefault(sig, []).append(k)
        for sig, ks in by_sig.items():
            members = [self.terms[k] for k in ks]
            group = FastGroup(members) if fast_chain(sig) else TermGroup(members)
            self._groups.append(group)
            self._group_parts.append(deque())
            for g, k in enumerate(ks):
                self._route[k] = (group, g)
        self._parts: list[deque[NDArray] | None] = [
            deque() if t is not None and self._route[k][0] is None else None
            for k, t in enumerate(self.terms)
        ]
        self._part_of = {id(g): p for g, p in zip(self._groups, self._group_parts, strict=True)}
        self._live = [p for p in self._parts if p is not None] + self._group_parts
        self._dropped: set[int] = set()
        # the common case: the group's outputs are the shift (only the checks of _drain)
        self._solo = (
            self._groups[0]
            if len(self._live) == 1 and self._groups and self._mask is None and post is None
            else None
        )
        self._failed = False
        self.saturated_samples = 0
        self.warnings: list[str] = []
        self.emitted = 0

    @classmethod
    def design(
        cls,
        law: str,
        learner: VehicleModel,
        sources: Sequence[LiveSource],
        *,
        q: ZeroPhaseFIR = IDENTITY,
        max_shift: float | None = None,
        inverse: str = "auto",
        inverse_weights: tuple[float, float] = (1e-8, 0.0),
        learner_name: str = "target",
        post: DiscreteSS | None = None,
    ) -> StreamingLearner:
        """Design every term as :func:`~pmol.transfer.combine_terms` does.

        ``push(k, ...)`` then takes the samples of ``sources[k]``; the design
        warnings (axes not learned, late shifts, preview shortfalls) are in
        :attr:`warnings`.
        """
        terms: list[StreamingTerm | None] = []
        used = [src.model for src in sources if src.weight != 0]
        mask, warnings = learned_axes(learner, used, learner_name)
        for k, src in enumerate(sources):
            avail = lead_of(src.available, f"sources[{k}].available")
            if src.weight == 0:
                terms.append(None)
                continue
            filt = design_term(
                law,
                learner,
                src.model,
                src.scale,
                weight=src.weight,
                q=q,
                inverse=inverse,
                available=avail,
                inverse_weights=inverse_weights,
            )
            warnings += term_warnings(filt, avail, f"{learner_name} <- {src.name}")
            terms.append(StreamingTerm(filt, avail))
        out = cls(terms, max_shift, learner_name=learner_name, axes=mask, post=post)
        out.warnings.extend(warnings)
        return out

    def push(self, k: int, h: ArrayLike, s: ArrayLike) -> list[NDArray[np.float64]]:
        """Feed a sample of source ``k``; return the learner's shift samples now ready."""
        return [np.array(v) for v in self.push_values(k, h, s)]

    def push_values(self, k: int, h: ArrayLike, s: ArrayLike) -> list[tuple[float, float, float]]:
        """:meth:`push`, the shift samples as tuples of floats (a live node's path)."""
        if self._solo is not None:  # one group of every term, no mask, no post filter
            out = self._solo.offer(self._route[k][1], h, s) if k not in self._dropped else []
            return self._limit(out) if out else out
        term = self.terms[k]
        if term is None:
            return []
        if self._mask is not None:  # no data enter from axes that are not learned
            h = np.asarray(h, dtype=float) * self._mask
            s = np.asarray(s, dtype=float) * self._mask
        if k in self._dropped:
            return []
        group, g = self._route[k]
        if group is not None:
            ready = group.offer(g, h, s)
            if not ready:
                return []
            self._part_of[id(group)].extend(ready)
        else:
            self._parts[k].extend(tuple(v.tolist()) for v in term.push(h, s))
        return self._drain()

    def drop(self, k: int, weights: Sequence[float] | None = None) -> list[tuple[float, ...]]:
        """Stop learning from source ``k`` (a node that sheds it); return the shifts now ready.

        Its term leaves the sum at once, its weight 0 (its filters run on zeros in a
        batched group, or stop). ``weights``: the new weights of every term (e.g. the
        others' renormalized; default: the others unchanged), in force before the
        rounds that the drop completes. The shift then is that of the remaining
        sources: no longer the batch law's.
        """
        term = self.terms[k]
        if term is None or k in self._dropped:
            return []
        self._dropped.add(k)
        # the new weights first: the rounds the drop completes (the others were ahead)
        # run its term on zeros, which must not count with its old weight
        if weights is not None:
            self.reweight(weights)
        group, g = self._route[k]
        if group is not None:
            if weights is None:
                group.weights[g] = 0.0
                group.reweight()
            ready = group.drop(g)
            if ready:
                self._part_of[id(group)].extend(ready)
        else:
            part = self._parts[k]
            self._live = [p for p in self._live if p is not part]
        if not self._live:
            return []
        return self._drain()

    def reweight(self, weights: Sequence[float]) -> None:
        """Set every term's weight (from the next term sample each makes)."""
        if len(weights) != len(self.terms):
            raise InputError("weights", f"{len(self.terms)} weights", len(weights))
        for k, (term, w) in enumerate(zip(self.terms, weights, strict=True)):
            if term is None:
                continue
            group, g = self._route[k]
            if group is not None:
                group.weights[g] = float(w)
            else:
                term.weight = float(w)
        for group in self._groups:
            group.reweight()

    def rehearse(self) -> None:
        """Run a round's products on scratch buffers: its state is not changed.

        For a live node waiting for its next round (the caches warm when it comes).
        """
        for group in self._groups:
            group.rehearse()

    @property
    def dropped(self) -> set[int]:
        """Sources no longer learned from (:meth:`drop`)."""
        return set(self._dropped)

    @property
    def groups(self) -> list[list[int]]:
        """The terms stepped together (indices into :attr:`terms`), one list per group."""
        out: dict[int, list[int]] = {}
        for k, (group, _) in enumerate(self._route):
            if group is not None:
                out.setdefault(id(group), []).append(k)
        return list(out.values())

    def finish(self, k: int | None = None) -> list[NDArray[np.float64]]:
        """Every source's record ended; or only source ``k``'s (its term emits the rest)."""
        return [np.array(v) for v in self.finish_values(k)]

    def finish_values(self, k: int | None = None) -> list[tuple[float, float, float]]:
        """:meth:`finish`, the shift samples as tuples of floats."""
        for j, term in enumerate(self.terms):
            if term is not None and (k is None or j == k):
                if j in self._dropped and self._route[j][0] is None:
                    continue
                group, g = self._route[j]
                if group is None:
                    self._parts[j].extend(tuple(v.tolist()) for v in term.finish())
                else:
                    self._part_of[id(group)].extend(group.end(g))
        out = self._drain()  # the solo group's outputs went to its part: the same checks
        if k is None and self.saturated_samples:
            self.warnings.append(
                f"{self.learner_name}: the shift was saturated at {self.max_shift} m on "
                f"{self.saturated_samples} of {self.emitted} samples"
            )
        return out

    def _limit(self, values: list[tuple]) -> list[tuple[float, float, float]]:
        """:meth:`_drain`'s checks on the outputs of the only group (the shift itself)."""
        bound = self.max_shift
        out = []
        for a, b, c in values:
            if self._failed or not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
                if not self._failed:
                    self.warnings.append(
                        f"{self.learner_name}: the learned shift became non-finite at sample "
                        f"{self.emitted}; it falls back to zero from there"
                    )
                self._failed = True
                a = b = c = 0.0
            if bound is not None and (abs(a) > bound or abs(b) > bound or abs(c) > bound):
                self.saturated_samples += 1
                a, b, c = (min(max(a, -bound), bound), min(max(b, -bound), bound),
                           min(max(c, -bound), bound))  # fmt: skip
            out.append((a, b, c))
        self.emitted += len(out)
        return out

    def _drain(self) -> list[tuple[float, float, float]]:
        parts = self._live
        if not parts:
            return []
        ready = len(parts[0]) if len(parts) == 1 else min(map(len, parts))
        out = []
        bound = self.max_shift
        for _ in range(ready):
            a, b, c = parts[0].popleft()
            for p in parts[1:]:
                x, y, z = p.popleft()
                a, b, c = a + x, b + y, c + z
            if self._mask is not None:
                m = self._mask_f
                a, b, c = a * m[0], b * m[1], c * m[2]
            if self._post is not None:
                a, b, c = self._post(np.array([a, b, c])).tolist()
            if self._failed or not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
                if not self._failed:
                    self.warnings.append(
                        f"{self.learner_name}: the learned shift became non-finite at sample "
                        f"{self.emitted}; it falls back to zero from there"
                    )
                self._failed = True
                a = b = c = 0.0
            if bound is not None and max(abs(a), abs(b), abs(c)) > bound:
                self.saturated_samples += 1
                a, b, c = (min(max(a, -bound), bound), min(max(b, -bound), bound),
                           min(max(c, -bound), bound))  # fmt: skip
            out.append((a, b, c))
            self.emitted += 1
        return out

    def buffer_sizes(self) -> dict[str, int]:
        """Lengths of every buffer (the terms' and the queues of finished term samples)."""
        out = {}
        for k, (term, part) in enumerate(zip(self.terms, self._parts, strict=True)):
            if term is None or part is None:
                continue
            out.update({f"{k}.{name}": v for name, v in term.buffer_sizes().items()})
            out[f"{k}.queue"] = len(part)
        for i, (group, part) in enumerate(zip(self._groups, self._group_parts, strict=True)):
            out.update({f"group{i}.{name}": v for name, v in group.buffer_sizes().items()})
            out[f"group{i}.queue"] = len(part)
        return out


def _term_signature(term: StreamingTerm) -> tuple | None:
    """The batching key of a term (None: it runs alone)."""
    if term._rows is not None or term._seed:
        return None
    sig = [("late", term.late, "s" if term._use_s else "h")]
    for st in term._main.stages:
        s = stage_signature(st)
        if s is None:
            return None
        sig.append(s)
    return tuple(sig)
