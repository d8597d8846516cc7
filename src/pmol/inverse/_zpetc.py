"""Tomizuka's zero-phase-error tracking controller, per axis.

Helper of :mod:`pmol.inverse`.

For one axis, ``z P = B(z^-1) / A(z^-1)`` (biproper after the one-sample advance)
with ``B = B_s B_u``, ``B_u(z^-1) = prod (1 - zeta z^-1)`` over the zeros on or
outside the unit circle. ZPETC (Tomizuka 1987) is ::

    u = A(q^-1) / B_s(q^-1) * B_u(q) / B_u(1)^2 * x

(``B_u(q)``: ``q^-1`` replaced by the advance ``q``): the causal stable part
``F_1 = A / B_s`` after an anticausal FIR of degree ``s = deg B_u``, so it needs
``s`` samples of preview. ``zP F`` is ``|B_u(e^-jw)|^2 / B_u(1)^2``: zero phase,
unit gain at DC, a gain error at high frequency.

``F_1`` is built without polynomials: ``inv(zP) = d + H_s + H_u`` (stable and
anti-stable parts, :func:`~pmol.inverse.stable_split`), so
``F_1 = inv(zP) B_u(q^-1) = (d + H_s) B_u(q^-1) + H_u B_u(q^-1)`` where the last
term is an FIR of degree ``s`` (Cayley-Hamilton: ``B_u(z^-1) = z^-s det(zI - T22)``).
The anticausal factor is then moved into the taps of a
:class:`~pmol.inverse.SplitOperator`: ``q^k F_1`` is the causal
``(A_1, B_1, C_1 A_1^k, f_k)`` plus ``sum_{j<k} f_j q^(k-j)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from pmol.errors import ModelError
from pmol.inverse._split import SplitOperator, stable_split
from pmol.lti import AntiCausal, DiscreteSS, block_diag, one_step_inverse, split_zeros


def fir_system(c: NDArray, dt: float, name: str = "FIR") -> DiscreteSS:
    """SISO ``y[t] = sum_k c_k x[t - k]`` as a delay line."""
    c = np.asarray(c, dtype=float).ravel()
    s = c.size - 1
    A = np.eye(s, k=-1)
    B = np.zeros((s, 1))
    if s:
        B[0, 0] = 1.0
    return DiscreteSS(A, B, c[1:].reshape(1, s), c[:1].reshape(1, 1), dt, name)


def zpetc_axis(inv: DiscreteSS) -> tuple[DiscreteSS, NDArray, NDArray]:
    """``(F_1, beta, zeta_u)`` for a SISO inverse ``inv = inv(zP_ii)``.

    ``beta`` are the coefficients of ``B_u(z^-1)`` (``beta[0] = 1``), ``zeta_u`` the
    unstable zeros. Raises :class:`~pmol.errors.ModelError` for zeros on the circle.
    """
    split, eig = stable_split(inv)
    if split.anti is None:
        return inv, np.ones(1), np.zeros(0, dtype=complex)
    zeta = split_zeros(eig)[2]
    beta = np.real(np.poly(zeta))
    s = beta.size - 1
    dt = inv.dt
    part1 = split.causal @ fir_system(beta, dt)
    anti = split.anti
    T22 = np.linalg.inv(anti.M)
    Cu, Bu = -anti.Ca, T22 @ anti.Ba  # H_u(z) = Cu (zI - T22)^-1 Bu
    hu = np.zeros(s + 1)
    X = Bu.copy()
    for k in range(1, s + 1):
        hu[k] = (Cu @ X)[0, 0]
        X = T22 @ X
    phi = np.convolve(hu, beta)[: s + 1]
    F1 = part1 + fir_system(phi, dt)
    return F1, beta, zeta


def zpetc_split(P: DiscreteSS) -> tuple[SplitOperator, list[NDArray]]:
    """ZPETC of a diagonal square ``P`` per axis, as a :class:`SplitOperator`.

    Returns the operator and the unstable zeros of each axis.
    """
    m = P.n_inputs
    causal = []
    taps_axis = []
    zetas = []
    for i in range(m):
        Pi = DiscreteSS(P.A, P.B[:, [i]], P.C[[i], :], np.zeros((1, 1)), P.dt, f"{P.name}[{i}]")
        inv = one_step_inverse(Pi).system
        if inv is None:  # pragma: no cover - refused by the caller (singular C B)
            raise ModelError(f"{Pi.name}: no one-sample inverse (C B = 0)")
        F1, beta, zeta = zpetc_axis(inv)
        zetas.append(zeta)
        s = beta.size - 1
        bbar = beta / beta.sum() ** 2
        f = F1.markov(s + 1)[:, 0, 0]
        Cc = np.zeros((1, F1.n_states))
        Ak = np.eye(F1.n_states)
        for k in range(s + 1):
            Cc = Cc + bbar[k] * (F1.C @ Ak)
            Ak = F1.A @ Ak
        Dc = np.array([[float(bbar @ f)]])
        causal.append(DiscreteSS(F1.A, F1.B, Cc, Dc, P.dt, f"ZPETC[{i}]"))
        g = np.zeros(s + 1)
        for mm in range(1, s + 1):
            g[mm] = sum(bbar[k] * f[k - mm] for k in range(mm, s + 1))
        taps_axis.append(g)
    L = max(g.size for g in taps_axis)
    taps = np.zeros((L, m, m))
    for i, g in enumerate(taps_axis):
        taps[: g.size, i, i] = g
    anti = AntiCausal(taps) if L > 1 else None
    return SplitOperator(block_diag(causal, f"ZPETC({P.name})"), anti), zetas
