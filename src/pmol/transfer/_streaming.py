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
import struct
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.lti import (
    IDENTITY,
    Advance,
    AnticausalStepper,
    CausalStage,
    Chain,
    DiscreteSS,
    HeldStage,
    ZeroPhaseFIR,
    ZeroPhaseStepper,
    stack_inputs,
)
from pmol.models import VehicleModel
from pmol.transfer._design import LawFilters, design_term
from pmol.transfer._laws import apply_term, learned_axes, start_ramp, term_warnings


def lead_of(available: object, where: str = "available") -> int | None:
    """A source's lead as an int, or ``None`` for ``"all"``/``None`` (a recorded source)."""
    if available is None or (isinstance(available, str) and available == "all"):
        return None
    if isinstance(available, bool) or not isinstance(available, (int, np.integer)):
        raise InputError(where, 'a whole number of samples, or "all" (recorded)', available)
    return int(available)


class _Identity(HeldStage):
    """Passes samples through (a robust filter of half-length 0)."""

    def _feed(self, x: NDArray) -> NDArray:
        return x


def _q_stage(q: ZeroPhaseFIR, available: int) -> HeldStage:
    return q.stepper(available) if q.half else _Identity()


class _StartRamp(HeldStage):
    """Sample ``t < K`` times :func:`~pmol.transfer.start_ramp` ``[t]``: the inverse
    starts from rest under a robust filter of half-length ``K`` (as ``apply_term``)."""

    def __init__(self, half: int) -> None:
        super().__init__()
        self._ramp = start_ramp(half).tolist()

    def _feed(self, x: NDArray) -> NDArray:
        np.copyto(self._last, x)
        t = self.fed - 1
        return x * self._ramp[t] if t < len(self._ramp) else x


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
        stages = [CausalStage(pre), Advance(), _q_stage(filters.q, b["q_h"])]
        if filters.q.half:
            stages.append(_StartRamp(filters.q.half))
        self._main = Chain([*stages, filters.inverse.stepper(b["inverse"])])
        self._seed = filters.mid is not None
        if self._seed:
            self._qs = _q_stage(filters.q, b["q_s"])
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
        self._route: list[tuple[_TermGroup | _FastGroup | None, int | None]] = [(None, None)] * len(
            self.terms
        )
        self._groups: list[_TermGroup | _FastGroup] = []
        self._group_parts: list[deque[tuple]] = []
        by_sig: dict[tuple, list[int]] = {}
        for k, t in enumerate(self.terms):
            sig = None if t is None or not batched else _term_signature(t)
            if sig is not None:
                by_sig.setdefault(sig, []).append(k)
        for sig, ks in by_sig.items():
            members = [self.terms[k] for k in ks]
            group = _FastGroup(members) if _fast_chain(sig) else _TermGroup(members)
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


# ---------------------------------------------------------------------------- batched
# Terms of one learner whose filter chains have the same structure (the same stage kinds,
# sizes and previews: typically every live source of a target) are stepped together:
# each stage holds the states of all of them in one array and advances them with one
# product per round of samples, instead of one Python call chain per source. The
# numbers are those of the per-term stages (the same products, summed in another
# order: a few ulp).


class _BatchedStage:
    """Base of the batched stages: one ``(n, c)`` input per call, the last one held.

    ``_hold()`` is the last input (subclasses that keep it anyway, in a ring or a
    state vector, return theirs instead of a copy made at every sample).
    """

    lookahead = 0

    def __init__(self, n: int, channels: int) -> None:
        self.received = 0
        self.emitted = 0
        self.fed = 0
        self._last = np.zeros((n, channels))

    def push(self, x: NDArray) -> NDArray | None:
        self.received += 1
        self.fed += 1
        y = self._feed(x)
        if y is not None:
            self.emitted += 1
        return y

    def _hold(self) -> NDArray:
        return self._last

    def finish(self) -> list[NDArray]:
        out = []
        last = self._hold().copy()
        while self.emitted < self.received:
            self.fed += 1
            y = self._feed(last)
            if y is not None:
                out.append(y.copy())
                self.emitted += 1
        return out

    def _feed(self, x: NDArray) -> NDArray | None:  # pragma: no cover - abstract
        raise NotImplementedError

    def buffer_sizes(self) -> dict[str, int]:
        return {}


class _BatchedSS:
    """Several :class:`DiscreteSS` of the same input and output sizes, stepped together.

    The states are zero-padded to the largest; one sample is one stacked product
    ``[x+; y] = [[A, B], [C, D]] [x; u]`` for all systems (a plain product for one),
    between two buffers used in turn: the new state is written where the next
    product reads it, the next input over the outputs once they are used.
    """

    def __init__(self, systems: Sequence[DiscreteSS]) -> None:
        n = len(systems)
        nx = max(s.n_states for s in systems)
        m, p = systems[0].n_inputs, systems[0].n_outputs
        M = np.zeros((n, nx + p, nx + m))
        for k, s in enumerate(systems):
            r = s.n_states
            M[k, :r, :r], M[k, :r, nx:] = s.A, s.B
            M[k, nx:, :r], M[k, nx:, nx:] = s.C, s.D
        self._nx, self._m, self._p = nx, m, p
        w = nx + max(m, p)
        self._bufs = (np.zeros((n, w)), np.zeros((n, w)))
        self._which = 0
        if n == 1:
            self._M = M[0]
            self._ins = [b[0, : nx + m] for b in self._bufs]
            self._outs = [b[0, : nx + p] for b in self._bufs]
        else:
            self._M = M
            self._ins = [b[:, : nx + m, None] for b in self._bufs]
            self._outs = [b[:, : nx + p, None] for b in self._bufs]
        self._u = [b[:, nx : nx + m] for b in self._bufs]
        self._y = [b[:, nx : nx + p] for b in self._bufs]

    def step(self, u: NDArray) -> NDArray:
        """Feed ``u`` ``(n, m)``; the outputs ``(n, p)`` (a view, valid until the next step)."""
        i = self._which
        self._u[i][...] = u
        np.matmul(self._M, self._ins[i], out=self._outs[1 - i])
        self._which = 1 - i
        return self._y[1 - i]

    @property
    def last_input(self) -> NDArray:
        """The input of the last step ``(n, m)`` (zeros before the first)."""
        return self._u[1 - self._which]


class _BatchedRing:
    """The last ``length`` inputs of ``n`` terms, stored twice so a window is one slice."""

    def __init__(self, length: int, n: int, channels: int) -> None:
        self.length = max(int(length), 1)
        self._buf = np.zeros((n, 2 * self.length, channels))
        self._i = 0

    def append(self, x: NDArray) -> None:
        i, L = self._i, self.length
        self._buf[:, i] = x
        self._buf[:, i + L] = x
        self._i = i + 1 if i + 1 < L else 0

    def newest(self) -> NDArray:
        return self._buf[:, self._i - 1 + self.length]

    def window(self) -> NDArray:
        """``(n, length, channels)``, oldest first (a view)."""
        return self._buf[:, self._i : self._i + self.length]

    def oldest(self) -> NDArray:
        return self._buf[:, self._i]


class _BCausal(_BatchedStage):
    def __init__(self, systems: Sequence[DiscreteSS]) -> None:
        super().__init__(len(systems), systems[0].n_inputs)
        self._ss = _BatchedSS(systems)

    def _feed(self, x: NDArray) -> NDArray:
        return self._ss.step(x)

    def _hold(self) -> NDArray:
        return self._ss.last_input


class _BAdvance(_BatchedStage):
    lookahead = 1

    def _feed(self, x: NDArray) -> NDArray | None:
        np.copyto(self._last, x)
        return x if self.received > 1 else None

    def finish(self) -> list[NDArray]:
        if self.emitted < self.received:
            self.emitted += 1
            return [self._last.copy()]
        return []


class _BFir(_BatchedStage):
    """:class:`~pmol.lti.ZeroPhaseStepper` of every term (the same weights)."""

    def __init__(self, stage: ZeroPhaseStepper, n: int, channels: int) -> None:
        super().__init__(n, channels)
        self.lookahead = stage.lookahead
        self._w = np.array(stage.weights)
        self._ring = _BatchedRing(self._w.size, n, channels)

    def _feed(self, x: NDArray) -> NDArray | None:
        self._ring.append(x)
        if self.fed <= self.lookahead:
            return None
        return np.matmul(self._w, self._ring.window())

    def _hold(self) -> NDArray:
        return self._ring.newest()

    def buffer_sizes(self) -> dict[str, int]:
        return {"ring": self._ring.length}


class _BRamp(_BatchedStage):
    def __init__(self, ramp: list[float], n: int, channels: int) -> None:
        super().__init__(n, channels)
        self._ramp = ramp

    def _feed(self, x: NDArray) -> NDArray:
        t = self.fed - 1
        return x * self._ramp[t] if t < len(self._ramp) else x


class _BAnticausal(_BatchedStage):
    """:class:`~pmol.lti.AnticausalStepper` (preview ``>= 0``) of every term."""

    def __init__(self, stages: Sequence[AnticausalStepper], channels: int) -> None:
        n = len(stages)
        super().__init__(n, channels)
        st = stages[0]
        self.lookahead = st.lookahead
        L = st.lookahead + 1
        self._ring = _BatchedRing(L, n, channels)
        self._W = None
        if st.matrix is not None:
            self._W = np.stack([s.matrix for s in stages])
            self._win = (n, L * channels, 1)
        self._direct = L == 1
        self._par = _BatchedSS([s.parallel for s in stages]) if st.parallel is not None else None
        self._ser = _BatchedSS([s.series for s in stages]) if st.series is not None else None

    def _feed(self, x: NDArray) -> NDArray | None:
        if self._direct:  # no preview: the ring would hold x alone
            if self._par is None:
                np.copyto(self._last, x)
            xs, oldest = x[:, :, None], x
        else:
            ring = self._ring
            ring.append(x)
            if self.fed <= self.lookahead:
                return None
            xs, oldest = ring.window().reshape(self._win), ring.oldest()
        u = None
        if self._W is not None:
            u = np.matmul(self._W, xs)[:, :, 0]
        if self._par is not None:
            c = self._par.step(oldest)
            u = c if u is None else u + c
        return self._ser.step(u) if self._ser is not None else u

    def _hold(self) -> NDArray:
        if self._direct:
            return self._last if self._par is None else self._par.last_input
        return self._ring.newest()

    def buffer_sizes(self) -> dict[str, int]:
        return {"ring": self._ring.length}


def _ss_arrays(sys: DiscreteSS | None, W: NDArray | None = None) -> tuple[NDArray, ...]:
    """``(A, B, C, D)`` of ``sys`` with ``W`` added to ``D`` (``sys`` None: the gain ``W``)."""
    if sys is None:
        m = W.shape[1]
        return np.zeros((0, 0)), np.zeros((0, m)), np.zeros((W.shape[0], 0)), np.array(W)
    D = sys.D if W is None else sys.D + W
    return sys.A, sys.B, sys.C, D


def _cascade(first: tuple, second: tuple) -> tuple[NDArray, ...]:
    """``second`` after ``first`` (state ``[x1; x2]``)."""
    A1, B1, C1, D1 = first
    A2, B2, C2, D2 = second
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.zeros((n1 + n2, n1 + n2))
    A[:n1, :n1], A[n1:, :n1], A[n1:, n1:] = A1, B2 @ C1, A2
    B = np.vstack([B1, B2 @ D1])
    return A, B, np.hstack([D2 @ C1, C2]), D2 @ D1


class _FastGroup:
    """Terms whose chain is ``[causal pre, advance, inverse without preview]``, stepped together.

    The chain of every live source of a minimum-phase learner without a robust filter
    (a causal inverse, ``inverse`` = ``causal`` or ``auto``). After its first sample the
    advance only relabels, so the pre-filter and the inverse run as one system (their
    series connection, state ``[x_pre; x_inv]``). A round of samples is then two
    products for all terms: the weighted sum of their outputs (one row of matrices
    ``[w_k C_k, w_k D_k]`` against every term's ``[x; u]``) and their next states (a
    stacked product). The samples are written straight into the round's buffer
    (``struct``, no numpy call), the output read out the same way: a round touches
    little code, which matters on a processor shared with other work, where the node
    finds its caches cold at every round. The products are the stages', associated
    differently (the tests check 1e-10 against the batch law).

    Rounds wait in a ring of buffers ``[x; u]`` (a term ahead of another writes its
    next samples into the next slots); output ``t`` is out once every term's sample
    ``t + 1`` is in, as with the stages.
    """

    def __init__(self, terms: Sequence[StreamingTerm], rounds: int = 8) -> None:
        self.n = n = len(terms)
        t0 = terms[0]
        self.late = t0.late
        self._use_s = t0._use_s
        pre = [t._main.stages[0].system for t in terms]
        inv = [t._main.stages[-1] for t in terms]
        self.weights = np.array([t.weight for t in terms], dtype=float)
        invs = []
        for st in inv:
            sys = _ss_arrays(st.parallel, st.matrix)
            if st.series is not None:
                sys = _cascade(sys, _ss_arrays(st.series))
            invs.append(sys)
        m, q, pp = pre[0].n_inputs, pre[0].n_outputs, invs[0][3].shape[0]
        n1 = max(s.n_states for s in pre)
        n2 = max(v[0].shape[0] for v in invs)
        N = n1 + n2
        self._N, self._m, self._n1, self._q, self._p = N, m, n1, q, pp
        self._AB = np.zeros((n, N, N + m))  # next state from [x; u]
        self._M0 = np.zeros((n, n1, n1 + m))  # the first sample: the pre-filter alone
        self._CD = np.zeros((n, pp, N + m))  # each term's output from [x; u]
        self._pre_out = np.zeros((n, q, N + m))  # the pre-filter's output (the record's end)
        self._inv_out = np.zeros((n, pp, N + q))  # the inverse's output from [x; y_pre]
        for k, (P, V) in enumerate(zip(pre, invs, strict=True)):
            r1, r2 = P.n_states, V[0].shape[0]
            idx = np.r_[0:r1, n1 : n1 + r2]  # padded state positions
            A, B, C, D = _cascade((P.A, P.B, P.C, P.D), V)
            self._AB[k][np.ix_(idx, idx)] = A
            self._AB[k][idx, N:] = B
            self._M0[k, :r1, :r1], self._M0[k, :r1, n1:] = P.A, P.B
            self._CD[k][:, idx], self._CD[k][:, N:] = C, D
            self._pre_out[k][:, :r1], self._pre_out[k][:, N:] = P.C, P.D
            self._inv_out[k][:, n1 : n1 + r2], self._inv_out[k][:, N:] = V[2], V[3]
        self._single = n == 1
        self._R = max(int(rounds), 2)
        self._alloc(self._R)
        self._y = np.zeros(pp)
        self._ymv = memoryview(self._y).cast("B")
        self._fmt = f"{pp}d"
        self._in_fmt = "6d" if self._use_s else "3d"
        self._count = [0] * self._R
        self._taken = [0] * n
        self._ended = [False] * n
        self._dropped = [False] * n
        self._needed = n
        self.received = 0  # rounds stepped
        self.emitted = 0
        self._pending: deque[tuple] = deque()
        self._last_core: tuple | None = None
        self._finished = False
        self._zero = (0.0,) * pp
        self._set_weights()

    def _alloc(self, R: int) -> None:
        self._slots = np.zeros((R, self.n, self._N + self._m))
        self._mv = memoryview(self._slots).cast("B")

    def _set_weights(self) -> None:
        n, W = self.n, self._N + self._m
        self._out = np.zeros((self._p, n * W))  # [w_1 C_1 D_1, ..., w_n C_n D_n]
        for k in range(n):
            self._out[:, k * W : (k + 1) * W] = self.weights[k] * self._CD[k]

    def reweight(self) -> None:
        """After a change of :attr:`weights` (from the next round on)."""
        self._set_weights()

    def offer(self, g: int, h, s) -> list[tuple]:
        """Term ``g``'s next sample; the group's outputs now ready (a round completed)."""
        if self._finished or self._ended[g]:
            raise InputError("push", "no samples after finish()", None)
        j = self._taken[g]
        if j - self.received >= self._R - 1:  # keep the slot after the current one free
            self._grow()
        slot = j % self._R
        off = ((slot * self.n + g) * (self._N + self._m) + self._N) * 8
        try:
            if self._use_s:
                struct.pack_into("6d", self._mv, off, h[0], h[1], h[2], s[0], s[1], s[2])
            else:
                struct.pack_into("3d", self._mv, off, h[0], h[1], h[2])
        except (TypeError, IndexError, struct.error):
            raise InputError("push(h, s)", "two samples of 3 numbers (x, y, z)", (h, s)) from None
        self._taken[g] = j + 1
        c = self._count[slot] + 1
        if c < self._needed:
            self._count[slot] = c
            return []
        self._count[slot] = 0
        return self._step()

    def _grow(self) -> None:
        """Double the ring of rounds (a term far ahead of another), keeping every slot."""
        R, old, count = self._R, self._slots, self._count
        self._R = 2 * R
        self._alloc(self._R)
        self._count = [0] * self._R
        for j in range(self.received, max(self._taken) + 1):
            self._slots[j % self._R] = old[j % R]
            self._count[j % self._R] = count[j % R]

    def _step(self) -> list[tuple]:
        R, j = self._R, self.received
        cur, nxt = self._slots[j % R], self._slots[(j + 1) % R]
        N, n1 = self._N, self._n1
        if j == 0:  # the advance drops it: the pre-filter alone, from rest
            nxt[:, :N] = 0.0
            xu = np.concatenate([cur[:, :n1], cur[:, N:]], axis=1)
            nxt[:, :n1] = np.matmul(self._M0, xu[:, :, None])[:, :, 0]
            self.received = 1
            return self._drain()
        self._out.dot(cur.reshape(-1), out=self._y)
        if self._single:
            np.matmul(self._AB[0], cur[0], out=nxt[0, :N])
        else:
            np.matmul(self._AB, cur[:, :, None], out=nxt[:, :N, None])
        self.received = j + 1
        self._pending.append(struct.unpack_from(self._fmt, self._ymv))
        return self._drain()

    def rehearse(self) -> None:
        """A round's products on scratch buffers (the state untouched): warms the caches.

        A live node that waits for its next round runs this just before it comes (a
        processor shared with other work evicts its code and data while it sleeps).
        """
        if not hasattr(self, "_scratch"):
            self._scratch = (np.zeros_like(self._slots[0]), np.zeros_like(self._slots[0]),
                             np.zeros_like(self._y))  # fmt: skip
            self._scratch_mv = memoryview(self._scratch[2]).cast("B")
        a, b, y = self._scratch
        struct.pack_into(
            self._in_fmt, memoryview(a).cast("B"), self._N * 8, *([0.0] * (6 if self._use_s else 3))
        )
        self._out.dot(a.reshape(-1), out=y)
        if self._single:
            np.matmul(self._AB[0], a[0], out=b[0, : self._N])
        else:
            np.matmul(self._AB, a[:, :, None], out=b[:, : self._N, None])
        struct.unpack_from(self._fmt, self._scratch_mv)

    def drop(self, g: int) -> list[tuple]:
        """Term ``g`` gets no more samples: zeros from its next round on (its weight 0)."""
        if self._dropped[g]:
            return []
        self._dropped[g] = self._ended[g] = True
        R = self._R
        for j in range(self.received, self._taken[g]):
            self._count[j % R] -= 1  # its samples already in: the round no longer waits for it
        self._slots[:, g, self._N :] = 0.0
        self._taken[g] = self.received
        self._needed -= 1
        out: list[tuple] = []
        while (
            self._needed
            and self._count[self.received % R] >= self._needed
            and (self.received < max(self._taken))
        ):
            self._count[self.received % R] = 0
            out.extend(self._step())
        return out

    def end(self, g: int) -> list[tuple]:
        """Term ``g``'s record ended; once every term's has, the group emits the rest."""
        self._ended[g] = True
        return self.finish() if all(self._ended) else []

    def finish(self) -> list[tuple]:
        if self._finished:
            return []
        if any(
            j != self.received for j, d in zip(self._taken, self._dropped, strict=True) if not d
        ):
            raise InputError(
                "finish",
                "terms stepped together to end with the same number of samples "
                "(StreamingLearner(..., batched=False) runs each term alone)",
                list(self._taken),
            )
        self._finished = True
        if self.received:
            # the advance holds the pre-filter's last output: once more through the inverse
            R, j = self._R, self.received - 1
            last, state = self._slots[j % R], self._slots[(j + 1) % R]
            N = self._N
            y_pre = np.matmul(self._pre_out, last[:, :, None])[:, :, 0]
            xy = np.concatenate([state[:, :N], y_pre], axis=1)
            out = np.matmul(self._inv_out, xy[:, :, None])[:, :, 0]
            self._pending.append(tuple((self.weights @ out).tolist()))
        # the record's last core sample is held at the one before (as apply_term)
        if len(self._pending) >= 2:
            self._pending[-1] = self._pending[-2]
        elif self._pending and self._last_core is not None:
            self._pending[-1] = self._last_core
        return self._drain()

    def _drain(self) -> list[tuple]:
        out = []
        while self.emitted < self.received:
            if self.emitted < self.late:
                out.append(self._zero)
            elif self._pending:
                self._last_core = self._pending.popleft()
                out.append(self._last_core)
            else:
                break
            self.emitted += 1
        if self._finished:
            self._pending.clear()
        return out

    def buffer_sizes(self) -> dict[str, int]:
        return {"state": self._N, "rounds": self._R, "pending": len(self._pending)}


def _stage_signature(st: object) -> tuple | None:
    """What must be equal for stages to be stepped together (None: not batched)."""
    if isinstance(st, CausalStage):
        return ("ss", st.system.n_inputs, st.system.n_outputs)
    if isinstance(st, Advance):
        return ("advance",)
    if isinstance(st, _Identity):
        return ("identity",)
    if isinstance(st, _StartRamp):
        return ("ramp", tuple(st._ramp))
    if isinstance(st, ZeroPhaseStepper):
        return ("fir", st.lookahead, tuple(np.asarray(st.weights).tolist()))
    if isinstance(st, AnticausalStepper) and not st.late:
        w = None if st.matrix is None else st.matrix.shape

        def dims(s: DiscreteSS | None) -> tuple | None:
            return None if s is None else (s.n_inputs, s.n_outputs)

        return ("anticausal", st.lookahead, w, dims(st.parallel), dims(st.series))
    return None


def _term_signature(term: StreamingTerm) -> tuple | None:
    """The batching key of a term (None: it runs alone)."""
    if term._rows is not None or term._seed:
        return None
    sig = [("late", term.late, "s" if term._use_s else "h")]
    for st in term._main.stages:
        s = _stage_signature(st)
        if s is None:
            return None
        sig.append(s)
    return tuple(sig)


def _fast_chain(sig: tuple) -> bool:
    """Whether a signature is ``[pre, advance, inverse without preview]`` (:class:`_FastGroup`)."""
    kinds = [x[0] for x in sig[1:] if x[0] != "identity"]
    if kinds != ["ss", "advance", "anticausal"]:
        return False
    anti = next(x for x in sig[1:] if x[0] == "anticausal")
    return anti[1] == 0  # no preview: the ring would hold one sample


def _batched_stage(stages: Sequence[object], channels: int) -> _BatchedStage | None:
    st, n = stages[0], len(stages)
    if isinstance(st, CausalStage):
        return _BCausal([s.system for s in stages])
    if isinstance(st, Advance):
        return _BAdvance(n, channels)
    if isinstance(st, _Identity):
        return None  # passes samples through
    if isinstance(st, _StartRamp):
        return _BRamp(st._ramp, n, channels)
    if isinstance(st, ZeroPhaseStepper):
        return _BFir(st, n, channels)
    return _BAnticausal(stages, channels)


class _TermGroup:
    """Terms with the same :func:`_term_signature`, stepped together round by round.

    Each term's samples wait in a ring of rounds until every term of the group has
    its sample of that round; the round is then one call through the batched stages,
    and the group's output is the weighted sum of its terms (one part of the shift).
    """

    def __init__(self, terms: Sequence[StreamingTerm], rounds: int = 8) -> None:
        self.n = n = len(terms)
        t0 = terms[0]
        self.late = t0.late
        self._use_s = t0._use_s
        self.weights = np.array([t.filters.weight for t in terms], dtype=float)
        self._stages: list[_BatchedStage] = []
        channels = 6 if self._use_s else 3
        columns = [c for c in zip(*(t._main.stages for t in terms), strict=True)
                   if not isinstance(c[0], _Identity)]  # fmt: skip
        for column in columns:
            st = _batched_stage(column, channels)
            if st is not None:
                self._stages.append(st)
            channels = 3
        self._rounds = np.zeros((max(int(rounds), 2), n, 6))
        self._count = [0] * self._rounds.shape[0]
        self._taken = [0] * n  # samples each term has delivered
        self._ended = [False] * n
        self.received = 0  # rounds stepped
        self.emitted = 0
        self._pending: deque[NDArray] = deque()
        self._last_core: NDArray | None = None
        self._finished = False
        self._zero = (0.0, 0.0, 0.0)
        self._needed = n  # terms a round waits for (the dropped ones run on zeros)
        self._dropped = [False] * n

    def drop(self, g: int) -> list[NDArray[np.float64]]:
        """Term ``g`` gets no more samples: zeros from its next round on (weight it 0)."""
        if self._dropped[g]:
            return []
        self._dropped[g] = True
        self._ended[g] = True
        R = self._rounds.shape[0]
        for j in range(self.received, self._taken[g]):
            self._count[j % R] -= 1  # its samples already in: the round no longer waits for it
        self._rounds[:, g] = 0.0
        self._taken[g] = self.received
        self._needed -= 1
        out: list[NDArray[np.float64]] = []
        if self._needed == 0:
            return out
        while self._count[self.received % R] >= self._needed and self.received < max(self._taken):
            slot = self.received % R
            self._count[slot] = 0
            out.extend(self._step(self._rounds[slot]))
        return out

    def offer(self, g: int, h: ArrayLike, s: ArrayLike) -> list[NDArray[np.float64]]:
        """Term ``g``'s next sample; the group's outputs now ready (a round completed)."""
        if self._finished or self._ended[g]:
            raise InputError("push", "no samples after finish()", None)
        j = self._taken[g]
        R = self._rounds.shape[0]
        if j - self.received >= R:
            self._grow()
            R = self._rounds.shape[0]
        slot = j % R
        row = self._rounds[slot, g]
        try:
            row[:3] = h
            row[3:] = s
        except ValueError:
            raise InputError("push(h, s)", "two samples of 3 numbers (x, y, z)", (h, s)) from None
        self._taken[g] = j + 1
        c = self._count[slot] + 1
        if c < self._needed:
            self._count[slot] = c
            return []
        self._count[slot] = 0
        return self._step(self._rounds[slot])

    def _grow(self) -> None:
        """Double the ring of rounds (a term far ahead of another), keeping each slot."""
        R = self._rounds.shape[0]
        new = np.zeros((2 * R, self.n, 6))
        count = [0] * (2 * R)
        for j in range(self.received, max(self._taken)):
            new[j % (2 * R)] = self._rounds[j % R]
            count[j % (2 * R)] = self._count[j % R]
        self._rounds, self._count = new, count

    def _step(self, U: NDArray) -> list[NDArray[np.float64]]:
        x: NDArray | None = U if self._use_s else U[:, :3]
        for st in self._stages:
            x = st.push(x)
            if x is None:
                break
        self.received += 1
        if x is not None:
            self._pending.append(tuple((self.weights @ x).tolist()))
        return self._drain()

    def rehearse(self) -> None:
        """Nothing to warm here (only :class:`_FastGroup` rehearses)."""

    def reweight(self) -> None:
        """After a change of :attr:`weights` (they are read at every round)."""

    def end(self, g: int) -> list[NDArray[np.float64]]:
        """Term ``g``'s record ended; once every term's has, the group emits the rest."""
        self._ended[g] = True
        return self.finish() if all(self._ended) else []

    def finish(self) -> list[NDArray[np.float64]]:
        if self._finished:
            return []
        if any(
            j != self.received for j, d in zip(self._taken, self._dropped, strict=True) if not d
        ):
            raise InputError(
                "finish",
                "terms stepped together to end with the same number of samples "
                "(StreamingLearner(..., batched=False) runs each term alone)",
                list(self._taken),
            )
        self._finished = True
        carry: list[NDArray] = []
        for st in self._stages:
            out: list[NDArray] = []
            for c in carry:
                y = st.push(c)
                if y is not None:
                    out.append(y.copy())
            out.extend(st.finish())
            carry = out
        self._pending.extend(tuple((self.weights @ c).tolist()) for c in carry)
        # the record's last core sample is held at the one before (as apply_term)
        if len(self._pending) >= 2:
            self._pending[-1] = self._pending[-2]
        elif self._pending and self._last_core is not None:
            self._pending[-1] = self._last_core
        return self._drain()

    def _drain(self) -> list[NDArray[np.float64]]:
        out = []
        while self.emitted < self.received:
            if self.emitted < self.late:
                out.append(self._zero)
            elif self._pending:
                self._last_core = self._pending.popleft()
                out.append(self._last_core)
            else:
                break
            self.emitted += 1
        if self._finished:
            self._pending.clear()
        return out

    def buffer_sizes(self) -> dict[str, int]:
        out = {}
        for i, st in enumerate(self._stages):
            for k, v in st.buffer_sizes().items():
                out[f"{i}.{type(st).__name__}.{k}"] = v
        out["rounds"] = self._rounds.shape[0]
        out["pending"] = len(self._pending)
        return out
