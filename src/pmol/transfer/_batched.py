"""Batched streaming: terms of one learner stepped together, one product per round.

Terms whose filter chains have the same structure (the same stage kinds, sizes and
previews: typically every live source of a target) are stepped together: each stage
holds the states of all of them in one array and advances them with one product per
round of samples, instead of one Python call chain per source. The numbers are those of
the per-term stages (the same products, summed in another order: a few ulp).

:class:`TermGroup` runs any such chain (batched stages of :func:`batched_stage`);
:class:`FastGroup` the common ``[pre-filter, advance, causal inverse]`` chain as one fused
state-space system (:func:`fast_chain`). :class:`PassStage` and :class:`StartRamp` are
stages of :class:`~pmol.transfer.StreamingTerm` the groups recognize;
:func:`stage_signature` says which stages can be stepped together.
"""

from __future__ import annotations

import struct
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.lti import (
    Advance,
    AnticausalStepper,
    CausalStage,
    DiscreteSS,
    HeldStage,
    ZeroPhaseFIR,
    ZeroPhaseStepper,
)
from pmol.transfer._laws import start_ramp


class PassStage(HeldStage):
    """Passes samples through (a robust filter of half-length 0)."""

    def _feed(self, x: NDArray) -> NDArray:
        return x


def q_stage(q: ZeroPhaseFIR, available: int) -> HeldStage:
    """The robust filter's stage (:class:`PassStage` for half-length 0)."""
    return q.stepper(available) if q.half else PassStage()


class StartRamp(HeldStage):
    """Sample ``t < K`` times :func:`~pmol.transfer.start_ramp` ``[t]``: the inverse
    starts from rest under a robust filter of half-length ``K`` (as ``apply_term``)."""

    def __init__(self, half: int) -> None:
        super().__init__()
        self._ramp = start_ramp(half).tolist()

    def _feed(self, x: NDArray) -> NDArray:
        np.copyto(self._last, x)
        t = self.fed - 1
        return x * self._ramp[t] if t < len(self._ramp) else x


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


class _Outputs:
    """What the groups share: the rounds' outputs queue until every term's next sample is
    in (zeros for the samples before the learner can act, ``late``), and at the record's
    end its last core sample is held at the one before (as ``apply_term``)."""

    late: int

    def _init_outputs(self, zero: tuple) -> None:
        self.received = 0  # rounds stepped
        self.emitted = 0
        self._pending: deque[tuple] = deque()
        self._last_core: tuple | None = None
        self._finished = False
        self._zero = zero

    def _hold_last(self) -> None:
        if len(self._pending) >= 2:
            self._pending[-1] = self._pending[-2]
        elif self._pending and self._last_core is not None:
            self._pending[-1] = self._last_core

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


class FastGroup(_Outputs):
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

    def __init__(self, terms: Sequence[Any], rounds: int = 8) -> None:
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
        self._init_outputs((0.0,) * pp)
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
        self._hold_last()
        return self._drain()

    def buffer_sizes(self) -> dict[str, int]:
        return {"state": self._N, "rounds": self._R, "pending": len(self._pending)}


def stage_signature(st: object) -> tuple | None:
    """What must be equal for stages to be stepped together (None: not batched)."""
    if isinstance(st, CausalStage):
        return ("ss", st.system.n_inputs, st.system.n_outputs)
    if isinstance(st, Advance):
        return ("advance",)
    if isinstance(st, PassStage):
        return ("identity",)
    if isinstance(st, StartRamp):
        return ("ramp", tuple(st._ramp))
    if isinstance(st, ZeroPhaseStepper):
        return ("fir", st.lookahead, tuple(np.asarray(st.weights).tolist()))
    if isinstance(st, AnticausalStepper) and not st.late:
        w = None if st.matrix is None else st.matrix.shape

        def dims(s: DiscreteSS | None) -> tuple | None:
            return None if s is None else (s.n_inputs, s.n_outputs)

        return ("anticausal", st.lookahead, w, dims(st.parallel), dims(st.series))
    return None


def fast_chain(sig: tuple) -> bool:
    """Whether a signature is ``[pre, advance, inverse without preview]`` (:class:`FastGroup`)."""
    kinds = [x[0] for x in sig[1:] if x[0] != "identity"]
    if kinds != ["ss", "advance", "anticausal"]:
        return False
    anti = next(x for x in sig[1:] if x[0] == "anticausal")
    return anti[1] == 0  # no preview: the ring would hold one sample


def batched_stage(stages: Sequence[object], channels: int) -> _BatchedStage | None:
    st, n = stages[0], len(stages)
    if isinstance(st, CausalStage):
        return _BCausal([s.system for s in stages])
    if isinstance(st, Advance):
        return _BAdvance(n, channels)
    if isinstance(st, PassStage):
        return None  # passes samples through
    if isinstance(st, StartRamp):
        return _BRamp(st._ramp, n, channels)
    if isinstance(st, ZeroPhaseStepper):
        return _BFir(st, n, channels)
    return _BAnticausal(stages, channels)


class TermGroup(_Outputs):
    """Terms with the same signature (:func:`stage_signature` of every stage), stepped
    together round by round.

    Each term's samples wait in a ring of rounds until every term of the group has
    its sample of that round; the round is then one call through the batched stages,
    and the group's output is the weighted sum of its terms (one part of the shift).
    """

    def __init__(self, terms: Sequence[Any], rounds: int = 8) -> None:
        self.n = n = len(terms)
        t0 = terms[0]
        self.late = t0.late
        self._use_s = t0._use_s
        self.weights = np.array([t.filters.weight for t in terms], dtype=float)
        self._stages: list[_BatchedStage] = []
        channels = 6 if self._use_s else 3
        columns = [c for c in zip(*(t._main.stages for t in terms), strict=True)
                   if not isinstance(c[0], PassStage)]  # fmt: skip
        for column in columns:
            st = batched_stage(column, channels)
            if st is not None:
                self._stages.append(st)
            channels = 3
        self._rounds = np.zeros((max(int(rounds), 2), n, 6))
        self._count = [0] * self._rounds.shape[0]
        self._taken = [0] * n  # samples each term has delivered
        self._ended = [False] * n
        self._init_outputs((0.0, 0.0, 0.0))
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
        """Nothing to warm here (only :class:`FastGroup` rehearses)."""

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
        self._hold_last()
        return self._drain()

    def buffer_sizes(self) -> dict[str, int]:
        out = {}
        for i, st in enumerate(self._stages):
            for k, v in st.buffer_sizes().items():
                out[f"{i}.{type(st).__name__}.{k}"] = v
        out["rounds"] = self._rounds.shape[0]
        out["pending"] = len(self._pending)
        return out
