"""Lifted (Toeplitz) reference computations, written independently of pmol.

Everything here goes from the continuous-time transfer-function entries through
scipy's transfer-function ZOH discretisation and an impulse response by
``scipy.signal.lfilter``: no state space, no pmol code. Signals are stacked
sample-major: entry ``3 t + axis``.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

AX = {"x": 0, "y": 1, "z": 2}


def entries_of(table: dict) -> dict[tuple[int, int], tuple[list, list]]:
    """``{(out, in): (num, den)}`` from a scenario-style vehicle table."""
    out = {}
    for a in "xyz":
        out[(AX[a], AX[a])] = (table[a]["num"], table[a]["den"])
    for key, e in table.get("coupling", {}).items():
        out[(AX[key[1]], AX[key[0]])] = (e["num"], e["den"])
    return out


def markov(table: dict, dt: float, n: int) -> np.ndarray:
    """Markov parameters ``H[k]`` (n, 3, 3) of the ZOH-discretised closed loop."""
    H = np.zeros((n, 3, 3))
    imp = np.zeros(n)
    imp[0] = 1.0
    for (i, j), (num, den) in entries_of(table).items():
        numd, dend, _ = signal.cont2discrete((num, den), dt, method="zoh")
        H[:, i, j] = signal.lfilter(np.ravel(numd), dend, imp)
    return H


def toeplitz(H: np.ndarray, offset: int = 0) -> np.ndarray:
    """Lower block-Toeplitz ``L[t, s] = H[t - s + offset]`` (zero where the index < 0)."""
    n = H.shape[0]
    L = np.zeros((3 * n, 3 * n))
    for t in range(n):
        for s in range(n):
            k = t - s + offset
            if 0 <= k < n:
                L[3 * t : 3 * t + 3, 3 * s : 3 * s + 3] = H[k]
    return L


def lifted(table: dict, dt: float, n: int) -> np.ndarray:
    """``P`` lifted over ``n`` samples (3n x 3n)."""
    return toeplitz(markov(table, dt, n))


def lifted_advanced(table: dict, dt: float, n: int) -> np.ndarray:
    """``z P`` lifted: ``Pa[t, s] = H[t - s + 1]``, invertible (``H[1] = CB`` on the diagonal)."""
    return toeplitz(markov(table, dt, n + 1)[1:])


def advance(x: np.ndarray) -> np.ndarray:
    """``x[t + 1]``, the last sample held (stacked vectors)."""
    v = x.reshape(-1, 3)
    return np.vstack([v[1:], v[-1:]]).ravel()


def stack(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=float).reshape(-1)


def unstack(v: np.ndarray) -> np.ndarray:
    return np.asarray(v).reshape(-1, 3)


def diag_scale(lam, n: int) -> np.ndarray:
    return np.kron(np.eye(n), np.diag(lam))


def exact_law(P_tab, Pk_tab, dt, lam, h, s):
    """``s^ = Pa^-1 adv(T Lambda^-1 T_k^-1 (h + P_k s))`` in lifted form."""
    n = h.shape[0]
    P, Pk = lifted(P_tab, dt, n), lifted(Pk_tab, dt, n)
    Pa = lifted_advanced(P_tab, dt, n)
    eye = np.eye(3 * n)
    w = (eye - P) @ np.linalg.solve(
        diag_scale(lam, n), np.linalg.solve(eye - Pk, stack(h) + Pk @ stack(s))
    )
    return unstack(np.linalg.solve(Pa, advance(w)))


def seed_law(P_tab, Pk_tab, dt, lam, h, s):
    """``s^ = Lambda^-1 T_k^-1 P_k P^-1 T (s_k + P^-1 h_k)`` in lifted form."""
    n = h.shape[0]
    P, Pk = lifted(P_tab, dt, n), lifted(Pk_tab, dt, n)
    Pa, Pka = lifted_advanced(P_tab, dt, n), lifted_advanced(Pk_tab, dt, n)
    eye = np.eye(3 * n)
    inner = stack(s) + np.linalg.solve(Pa, advance(stack(h)))
    m_inv = np.linalg.solve(eye - Pk, Pka @ np.linalg.solve(Pa, (eye - P) @ inner))
    return unstack(np.linalg.solve(diag_scale(lam, n), m_inv))


def fly(table, dt, setpoint_dev):
    """Positions (deviation) of the lifted closed loop."""
    n = setpoint_dev.shape[0]
    return unstack(lifted(table, dt, n) @ stack(setpoint_dev))
