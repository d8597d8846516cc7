"""The test cases of IterativeLearningControl2.jl (baggepinnen), rebuilt for pmol's tests.

Re-derived from the peer's ``test/runtests.jl`` (no code copied):

* plant: a double-mass servo, states ``[motor angle, motor speed, load angle, load
  speed]``, torque on the motor, the motor angle measured; ``Jm = Jl = 1``,
  ``k = 100``, ``c0 = c1 = c2 = 1``; the truth has ``Jl = 1.5``;
* controller: the series PID ``Kc (1 + 1 / (Ti s)) (1 + Td s)`` with ``Kc = 10``,
  ``Ti = Td = 1`` (ControlSystemsBase's ``pid(10, 1, 1, form=:series)``) in
  series with the low pass ``1 / (0.02 s + 1)``;
* ``Gr = G C / (1 + G C)`` (reference to position) and ``Gu = G / (1 + G C)``
  (plant input to position), both formed in continuous time and sampled with a
  zero-order hold at ``Ts = 0.02`` s;
* ``t = 0 : Ts : 3 pi`` (472 samples), ``r = funnysin(t)``;
* the peer's measure: the 2-norm of the last trial's error vector ``r - y`` over all
  samples (``norm(sol.E[end])``).

Signals here are SISO arrays ``(N,)`` for the dense reference computations and
``(N, 3)`` with the route on x (y and z at rest) for pmol's 3-axis laws: the loops
are decoupled, so the y and z errors stay 0 and the 3-axis 2-norm is the peer's.

The peer's values (its tests' asserts; the issue re-derived them from its source):
:data:`PEER`.
"""

from __future__ import annotations

import numpy as np
from scipy import linalg, signal

from pmol.lti import DiscreteSS, zoh
from pmol.models import VehicleModel

TS = 0.02
#: samples of ``0 : Ts : 3 pi``
N = int(np.floor(3 * np.pi / TS)) + 1

#: the peer's last-trial error 2-norms (its ``runtests.jl``)
PEER = {
    "heuristic_ref": 0.6358364794186305,  # Q tau 0.05, L = 0.5 inv(Gr), 5 trials
    "norm_optimal_input": 0.5615131021547797,  # rho 1e-5, lambda 1e-4, 5 trials
    "heuristic_input": 1.416392979780404,  # Q tau 0.1, L = 0.5 inv(Gu), 5 trials
    "gradient": 0.8851911872861579,  # beta 500, 10 trials, at the input
    "model_free": 0.9347317369952786,  # alpha 1, beta 500, 10 trials, at the input
    "constrained": 4.4544077312015835,  # |a| <= 25, |y| <= 1.1, Q 1000, R 0.001, 5 trials
}


def double_mass(jl: float = 1.0) -> tuple[np.ndarray, ...]:
    """``(A, B, C, D)`` of the double-mass servo (continuous), load inertia ``jl``."""
    jm, k, c0, c1, c2 = 1.0, 100.0, 1.0, 1.0, 1.0
    A = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-k / jm, -(c1 + c0) / jm, k / jm, c1 / jm],
            [0.0, 0.0, 0.0, 1.0],
            [k / jl, c1 / jl, -k / jl, -(c1 + c2) / jl],
        ]
    )
    B = np.array([[0.0], [1.0 / jm], [0.0], [0.0]])
    C = np.array([[1.0, 0.0, 0.0, 0.0]])
    return A, B, C, np.zeros((1, 1))


def controller() -> tuple[np.ndarray, ...]:
    """``(A, B, C, D)`` of ``10 (1 + 1/s)(1 + s) / (0.02 s + 1)`` (continuous)."""
    num = 10.0 * np.polymul([1.0, 1.0], [1.0, 1.0])  # 10 (s + 1)^2
    den = np.polymul([1.0, 0.0], [0.02, 1.0])  # s (0.02 s + 1)
    return tuple(np.atleast_2d(m) for m in signal.tf2ss(num, den))


def closed_loops(jl: float = 1.0) -> dict[str, tuple[np.ndarray, ...]]:
    """Continuous ``{"Gr": (A, B, C, D), "Gu": ...}``: the loop ``u = C (r - y) + a``.

    One state vector ``[plant x; controller xc]``; ``Gr`` from ``r``, ``Gu`` from ``a``.
    """
    Ap, Bp, Cp, _ = double_mass(jl)
    Ac, Bc, Cc, Dc = controller()
    # u = Cc xc + Dc (r - Cp x) + a;  x' = Ap x + Bp u;  xc' = Ac xc + Bc (r - Cp x)
    A = np.block([[Ap - Bp @ Dc @ Cp, Bp @ Cc], [-Bc @ Cp, Ac]])
    Br = np.vstack([Bp @ Dc, Bc])
    Bu = np.vstack([Bp, np.zeros((Ac.shape[0], 1))])
    Cy = np.hstack([Cp, np.zeros((1, Ac.shape[0]))])
    D = np.zeros((1, 1))
    return {"Gr": (A, Br, Cy, D), "Gu": (A, Bu, Cy, D)}


def discrete(which: str, truth: bool = False) -> DiscreteSS:
    """The peer's ``Gr``/``Gu`` (``truth``: ``Gract``/``Guact``, ``Jl = 1.5``), ZOH at Ts."""
    A, B, C, D = closed_loops(1.5 if truth else 1.0)[which]
    return zoh(A, B, C, D, TS, name=f"{which}{'act' if truth else ''}")


def vehicle(which: str, truth: bool = False) -> VehicleModel:
    """The same loop on each of x, y, z (decoupled) as a pmol :class:`VehicleModel`."""
    A, B, C, D = closed_loops(1.5 if truth else 1.0)[which]
    I3 = np.eye(3)
    cont = (np.kron(I3, A), np.kron(I3, B), np.kron(I3, C), np.zeros((3, 3)))
    return VehicleModel(f"peer-{which}{'-truth' if truth else ''}", None, TS, continuous=cont)


def funnysin(x: np.ndarray) -> np.ndarray:
    """``sign(sin x) ((|sin x| + 0.01)^0.2 - 0.01^0.2)``."""
    s = np.sin(x)
    return np.sign(s) * ((np.abs(s) + 0.01) ** 0.2 - 0.01**0.2)


def time() -> np.ndarray:
    """``0 : Ts : 3 pi`` (s), 472 samples."""
    return np.arange(N) * TS


def reference() -> np.ndarray:
    """The peer's route ``funnysin(t)`` ``(N,)``."""
    return funnysin(time())


def reference3() -> np.ndarray:
    """The route on x, y and z at rest, ``(N, 3)`` (m)."""
    r = np.zeros((N, 3))
    r[:, 0] = reference()
    return r


def error_norm(e: np.ndarray) -> float:
    """The peer's measure: the 2-norm of the error over all samples (and channels)."""
    return float(np.linalg.norm(np.asarray(e, dtype=float).ravel()))


# -- dense lifted reference implementations (SISO, the peer's algorithms) -------------


def markov(sys: DiscreteSS, n: int) -> np.ndarray:
    """``D, CB, CAB, ...`` ``(n,)`` of a SISO system, by powers of ``A`` (no pmol code)."""
    out = np.empty(n)
    out[0] = sys.D[0, 0]
    x = sys.B[:, 0].copy()
    for k in range(1, n):
        out[k] = sys.C[0] @ x
        x = sys.A @ x
    return out


def toeplitz(h: np.ndarray) -> np.ndarray:
    """Lower-triangular Toeplitz ``T[t, s] = h[t - s]``: the lifted system over ``len(h)``."""
    return linalg.toeplitz(h, np.zeros_like(h))


def lifted(which: str, truth: bool = False, n: int = N) -> np.ndarray:
    """``Gr``/``Gu`` lifted over ``n`` samples (the peer's ``hankel_operator``)."""
    return toeplitz(markov(discrete(which, truth), n))


def first_order_q(tau: float, n: int = N) -> np.ndarray:
    """``c2d(1 / (tau s + 1), Ts)`` (ZOH, ``(1 - p) / (z - p)``) lifted over ``n``."""
    p = np.exp(-TS / tau)
    h = np.zeros(n)
    h[1:] = (1 - p) * p ** np.arange(n - 1)
    return toeplitz(h)


def zero_phase(Tq: np.ndarray) -> np.ndarray:
    """The peer's forward-backward filtering (backward pass first): ``Tq J Tq J = Tq Tq'``."""
    return Tq @ Tq.T


def noncausal_inverse(T: np.ndarray, gain: float) -> np.ndarray:
    """``gain inv(G)`` run as the peer runs it (one-sample advance, last sample held).

    ``inv(G)`` has one zero in excess; the peer simulates ``inv(G) z^-1`` from rest
    and shifts the result one sample earlier, holding the last sample.
    """
    n = T.shape[0]
    Pa = toeplitz(np.r_[T[1:, 0], 0.0])  # z G: h[1], h[2], ... on the diagonal and below
    W = linalg.solve_triangular(Pa, np.eye(n), lower=True)  # inv(G) z^-1 = (z G)^-1
    S = np.eye(n, k=1)  # out[k] = w[k + 1], and the last sample held: out[N-1] = w[N-1]
    S[-1, -1] = 1.0
    return gain * (S @ W)


def heuristic_dense(at: str, tau: float, gain: float, trials: int = 5) -> tuple[float, list[float]]:
    """The peer's ``HeuristicILC`` on dense lifted matrices: last norm, every trial's.

    ``at`` is ``"ref"`` (``a`` added to ``r``, ``L = gain inv(Gr)``) or ``"input"``
    (``a`` added to the plant input, ``L = gain inv(Gu)``); the truth flies.
    """
    r = reference()
    Gr_t, Gu_t = lifted("Gr", True), lifted("Gu", True)
    model = lifted("Gr" if at == "ref" else "Gu")
    L = noncausal_inverse(model, gain)
    Qzp = zero_phase(first_order_q(tau))
    into = Gr_t if at == "ref" else Gu_t
    a = np.zeros(N)
    norms = []
    for _ in range(trials):
        e = r - Gr_t @ r - into @ a
        norms.append(error_norm(e))
        a = Qzp @ (a + L @ e)
    return norms[-1], norms


def norm_optimal_dense(rho: float, lam: float, trials: int = 5) -> tuple[float, list[float]]:
    """The peer's ``OptimizationILC`` at the input on dense matrices.

    ``a' = argmin |e - Tu (a' - a)|^2 + rho |a'|^2 + lam |a' - a|^2``
    ``= ((rho + lam) I + Tu'Tu)^-1 ((lam I + Tu'Tu) a + Tu' e)``.
    """
    r = reference()
    Gr_t, Gu_t = lifted("Gr", True), lifted("Gu", True)
    Tu = lifted("Gu")
    TT = Tu.T @ Tu
    lhs = (rho + lam) * np.eye(N) + TT
    a = np.zeros(N)
    norms = []
    for _ in range(trials):
        e = r - Gr_t @ r - Gu_t @ a
        norms.append(error_norm(e))
        a = np.linalg.solve(lhs, (lam * np.eye(N) + TT) @ a + Tu.T @ e)
    return norms[-1], norms


def gradient_dense(beta: float, trials: int = 10, model_truth: bool = False) -> list[float]:
    """``a += beta Tu' e`` at the input (``model_truth``: ``Tu`` of the truth, i.e. the
    model-free law's exact equivalent on a linear plant); every trial's norm."""
    r = reference()
    Gr_t, Gu_t = lifted("Gr", True), lifted("Gu", True)
    Tu = Gu_t if model_truth else lifted("Gu")
    a = np.zeros(N)
    norms = []
    for _ in range(trials):
        e = r - Gr_t @ r - Gu_t @ a
        norms.append(error_norm(e))
        a = a + beta * (Tu.T @ e)
    return norms
