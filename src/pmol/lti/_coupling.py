"""Which channels of square systems interact: the one axis-grouping function.

Channels ``i`` and ``j`` of a set of square systems interact when any system's
transfer from ``j`` to ``i`` or from ``i`` to ``j`` is not identically zero: its
feedthrough or one of its first ``n`` Markov parameters (``n`` states; by
Cayley-Hamilton that decides it) exceeds ``rtol`` times the system's largest
Markov parameter. :func:`channel_groups` returns the connected components of
that relation: an axis-decoupled 3 x 3 loop gives ``[[0], [1], [2]]``, a loop
whose z setpoint moves y gives ``[[0], [1, 2]]``. Problems on decoupled groups
are solved separately (the inverses' per-axis designs, ILC conditions on smaller
lifted maps, limits QPs with a narrower band), with :func:`restrict` giving the
subsystem of one group with only the states its inputs reach and its outputs see.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pmol.errors import ModelError
from pmol.lti._statespace import DiscreteSS

#: Relative size below which a cross transfer counts as zero.
RTOL = 1e-12


def _coupling(sys: DiscreteSS, rtol: float) -> NDArray[np.bool_]:
    H = sys.markov(sys.n_states + 1)  # D, CB, ..., C A^(n-1) B
    mag = np.abs(H).max(axis=0)
    scale = float(np.abs(H).max()) if H.size else 0.0
    return mag > rtol * scale if scale > 0 else np.zeros(mag.shape, dtype=bool)


def channel_groups(*systems: DiscreteSS, rtol: float = RTOL) -> list[list[int]]:
    """Groups of channels that interact (see the module doc), each sorted, in order.

    Every system must be square with the same number of channels.
    """
    if not systems:
        raise ModelError("channel_groups: no system given")
    m = systems[0].n_inputs
    link = np.eye(m, dtype=bool)
    for s in systems:
        if s.n_inputs != m or s.n_outputs != m:
            raise ModelError(
                f"channel_groups: {s.name!r} has {s.n_outputs} outputs and {s.n_inputs} inputs, "
                f"expected {m} and {m}"
            )
        c = _coupling(s, rtol)
        link |= c | c.T
    group = list(range(m))  # union-find on the interaction graph
    for i in range(m):
        for j in range(i + 1, m):
            if link[i, j]:
                gi, gj = group[i], group[j]
                group = [gi if g == gj else g for g in group]
    out: dict[int, list[int]] = {}
    for i, g in enumerate(group):
        out.setdefault(g, []).append(i)
    return sorted(out.values())


def is_decoupled(*systems: DiscreteSS, rtol: float = RTOL) -> bool:
    """Whether every channel is a group of its own (e.g. an axis-decoupled loop)."""
    return all(len(g) == 1 for g in channel_groups(*systems, rtol=rtol))


def restrict(sys: DiscreteSS, channels: list[int]) -> DiscreteSS:
    """The subsystem from the inputs ``channels`` to the outputs ``channels``.

    Keeps only the states those inputs reach and those outputs see (structurally,
    through the non-zero entries of ``A``, ``B``, ``C``); exact for a group of
    :func:`channel_groups`, whose outputs do not depend on the other inputs.
    """
    ch = list(channels)
    A, B, C = sys.A, sys.B[:, ch], sys.C[ch, :]
    n = sys.n_states
    if n:
        step = np.abs(A) > 0  # step[i, j]: state j moves state i

        def closure(start: NDArray[np.bool_], M: NDArray[np.bool_]) -> NDArray[np.bool_]:
            seen = start.copy()
            while True:
                more = seen | np.any(M[:, seen], axis=1)
                if np.array_equal(more, seen):
                    return seen
                seen = more

        reach = closure(np.any(B != 0, axis=1), step)
        see = closure(np.any(C != 0, axis=0), step.T)
        keep = np.flatnonzero(reach & see)
        A, B, C = A[np.ix_(keep, keep)], B[keep], C[:, keep]
    return DiscreteSS(A, B, C, sys.D[np.ix_(ch, ch)], sys.dt, f"{sys.name}{ch}")
