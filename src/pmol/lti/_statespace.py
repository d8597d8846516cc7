"""Discrete-time linear systems that run as recursions, in batch or sample by sample.

:class:`DiscreteSS` is the one object every model, learning filter and inverse in
pmol is made of. It holds ``x[t+1] = A x[t] + B u[t]``, ``y[t] = C x[t] + D u[t]``
with its sample period ``dt`` and runs

* in batch, :meth:`DiscreteSS.run`, on ``(samples, inputs)`` arrays, by a
  chunked recursion (the state is carried from chunk to chunk, inside a chunk
  the response is one matrix product), linear in the number of samples;
* sample by sample, :meth:`DiscreteSS.stepper`, holding its state, for live use.

Both give the same numbers (to rounding); the tests check them against lifted
(Toeplitz) matrices built independently.

The algebra needed by the learning laws lives here too: series and parallel
connection, static gains, inversion of a biproper system, the one-sample
advance of a strictly proper one and the removal of a common ``(1 - z^-1)``
factor (see :func:`divide_by_difference`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, ModelError
from pmol.validate import sample_period

_CHUNK = 64


def check_dt(dt_a: float, dt_b: float, what: str) -> None:
    """Raise :class:`ModelError` unless two sample periods agree (relative 1e-9)."""
    if not np.isclose(dt_a, dt_b, rtol=1e-9, atol=0.0):
        raise ModelError(
            f"{what}: sample periods differ, expected dt = {dt_a!r} s, found {dt_b!r} s"
        )


def _as2d(name: str, a: ArrayLike, shape: tuple[int | None, int | None]) -> NDArray[np.float64]:
    arr = np.asarray(a, dtype=float)
    if arr.ndim != 2:
        raise InputError(name, f"a 2-D array of shape {shape}", arr.shape)
    for want, got in zip(shape, arr.shape, strict=True):
        if want is not None and want != got:
            raise InputError(name, f"shape {shape}", arr.shape)
    return arr


@dataclass(frozen=True, eq=False)
class DiscreteSS:
    """A discrete-time state-space system with sample period ``dt`` (s).

    Parameters
    ----------
    A, B, C, D
        State matrices of shapes ``(n, n)``, ``(n, m)``, ``(p, n)``, ``(p, m)``;
        ``n`` may be 0 (a static gain).
    dt
        Sample period in seconds, positive.
    name
        Used in messages.
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    D: NDArray[np.float64]
    dt: float
    name: str = "system"
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        D = _as2d(f"{self.name}.D", self.D, (None, None))
        p, m = D.shape
        A = np.asarray(self.A, dtype=float)
        if A.size == 0:
            A = np.zeros((0, 0))
        n = A.shape[0] if A.ndim == 2 else -1
        A = _as2d(f"{self.name}.A", A, (n, n))
        B = _as2d(f"{self.name}.B", np.asarray(self.B, dtype=float).reshape(n, m), (n, m))
        C = _as2d(f"{self.name}.C", np.asarray(self.C, dtype=float).reshape(p, n), (p, n))
        sample_period(f"{self.name}.dt", self.dt)
        for key, val in (("A", A), ("B", B), ("C", C), ("D", D)):
            if not np.all(np.isfinite(val)):
                raise ModelError(f"{self.name}: matrix {key} has non-finite entries")
            val.setflags(write=False)
            object.__setattr__(self, key, val)
        object.__setattr__(self, "dt", float(self.dt))

    # -- sizes -------------------------------------------------------------
    @property
    def n_states(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        return self.B.shape[1]

    @property
    def n_outputs(self) -> int:
        """Number of outputs."""
        return self.C.shape[0]

    # -- analysis ------------------------------------------------------------
    def poles(self) -> NDArray[np.complex128]:
        """Eigenvalues of ``A`` (the poles, with all modes, minimal or not)."""
        if self.n_states == 0:
            return np.zeros(0, dtype=complex)
        return np.linalg.eigvals(self.A)

    def spectral_radius(self) -> float:
        """Largest pole magnitude (0 for a static gain)."""
        p = self.poles()
        return float(np.max(np.abs(p))) if p.size else 0.0

    def is_stable(self, margin: float = 1e-9) -> bool:
        """Whether every pole is strictly inside the unit circle."""
        return self.spectral_radius() < 1.0 - margin

    def evaluate(self, z: complex | NDArray) -> NDArray[np.complex128]:
        """Transfer matrix at the points ``z``; shape ``(len(z), p, m)``."""
        zs = np.atleast_1d(np.asarray(z, dtype=complex))
        out = np.empty((zs.size, self.n_outputs, self.n_inputs), dtype=complex)
        eye = np.eye(self.n_states)
        for i, zi in enumerate(zs):
            if self.n_states:
                out[i] = self.C @ np.linalg.solve(zi * eye - self.A, self.B) + self.D
            else:
                out[i] = self.D
        return out

    def freqresp(self, f_hz: ArrayLike) -> NDArray[np.complex128]:
        """Frequency response at ``f_hz`` (Hz); shape ``(len(f), p, m)``."""
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        return self.evaluate(np.exp(2j * np.pi * f * self.dt))

    def dcgain(self) -> NDArray[np.float64]:
        """Gain at ``z = 1``; ``(p, m)``. Raises where a pole sits at 1."""
        return self.evaluate(1.0)[0].real

    def markov(self, count: int) -> NDArray[np.float64]:
        """Markov parameters ``D, CB, CAB, ...``; shape ``(count, p, m)``."""
        out = np.empty((count, self.n_outputs, self.n_inputs))
        if count == 0:
            return out
        out[0] = self.D
        X = self.B.copy()
        for k in range(1, count):
            out[k] = self.C @ X
            X = self.A @ X
        return out

    # -- running -------------------------------------------------------------
    def _chunk_ops(self, m: int) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        key = ("chunk", m)
        if key not in self._cache:
            n, p, q = self.n_states, self.n_outputs, self.n_inputs
            H = self.markov(m)  # (m, p, q)
            toep = np.zeros((m * p, m * q))
            for i in range(m):
                for j in range(i + 1):
                    toep[i * p : (i + 1) * p, j * q : (j + 1) * q] = H[i - j]
            obs = np.empty((m * p, n))
            ctrb = np.empty((n, m * q))
            Ak = np.eye(n)
            for i in range(m):
                obs[i * p : (i + 1) * p] = self.C @ Ak
                Ak = self.A @ Ak
            Am = Ak
            X = np.eye(n)
            for j in range(m - 1, -1, -1):
                ctrb[:, j * q : (j + 1) * q] = X @ self.B
                X = self.A @ X
            self._cache[key] = (toep, obs, ctrb, Am)
        return self._cache[key]

    def run(
        self, u: ArrayLike, x0: ArrayLike | None = None, *, return_state: bool = False
    ) -> NDArray[np.float64] | tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Response to the input ``u`` of shape ``(samples, inputs)``.

        Parameters
        ----------
        u
            Input samples, ``(N, m)``.
        x0
            Initial state (default: at rest, zeros).
        return_state
            Also return the state after the last sample.

        Returns
        -------
        y : ndarray, shape (N, p)
            Output samples; ``y[t]`` depends on ``u[0..t]``.
        """
        u = np.asarray(u, dtype=float)
        if u.ndim != 2 or u.shape[1] != self.n_inputs:
            raise InputError(
                f"{self.name}.run(u)", f"an array of shape (N, {self.n_inputs})", u.shape
            )
        N = u.shape[0]
        n, p, q = self.n_states, self.n_outputs, self.n_inputs
        x = np.zeros(n) if x0 is None else np.asarray(x0, dtype=float).reshape(n)
        if N == 0:
            y = np.zeros((0, p))
            return (y, x) if return_state else y
        if n == 0:
            y = u @ self.D.T
            return (y, x) if return_state else y
        m = min(_CHUNK, N)
        toep, obs, ctrb, Am = self._chunk_ops(m)
        full = N // m
        y = np.empty((N, p))
        if full:
            U = u[: full * m].reshape(full, m * q)
            Y = U @ toep.T  # forced response of every chunk, (full, m p)
            Ux = U @ ctrb.T  # each chunk's input contribution to the next state, (full, n)
            xs = np.empty((full, n))
            for c in range(full):
                xs[c] = x
                x = Am @ x + Ux[c]
            Y += xs @ obs.T
            y[: full * m] = Y.reshape(full * m, p)
        rest = N - full * m
        if rest:
            ur = u[full * m :].reshape(rest * q)
            # the leading rest x rest block of the chunk operators is the operator for rest samples
            y[full * m :] = (toep[: rest * p, : rest * q] @ ur + obs[: rest * p] @ x).reshape(
                rest, p
            )
            x = np.linalg.matrix_power(self.A, rest) @ x + ctrb[:, (m - rest) * q :] @ ur
        return (y, x) if return_state else y

    def stepper(self, x0: ArrayLike | None = None) -> Stepper:
        """A sample-by-sample runner of this system that holds its state."""
        return Stepper(self, x0)

    # -- algebra ---------------------------------------------------------------
    def _same_dt(self, other: DiscreteSS) -> None:
        check_dt(self.dt, other.dt, f"combining {self.name!r} and {other.name!r}")

    def series(self, first: DiscreteSS, name: str | None = None) -> DiscreteSS:
        """The system ``self(first(u))``: ``first`` acts first."""
        self._same_dt(first)
        if first.n_outputs != self.n_inputs:
            raise ModelError(
                f"series {first.name!r} -> {self.name!r}: expected {self.n_inputs} outputs "
                f"of {first.name!r}, found {first.n_outputs}"
            )
        n1, n2 = first.n_states, self.n_states
        A = np.block(
            [
                [first.A, np.zeros((n1, n2))],
                [self.B @ first.C, self.A],
            ]
        )
        B = np.vstack([first.B, self.B @ first.D])
        C = np.hstack([self.D @ first.C, self.C])
        D = self.D @ first.D
        return DiscreteSS(A, B, C, D, self.dt, name or f"{self.name}*{first.name}")

    def __matmul__(self, other: DiscreteSS) -> DiscreteSS:
        return self.series(other)

    def __add__(self, other: DiscreteSS) -> DiscreteSS:
        self._same_dt(other)
        if (self.n_inputs, self.n_outputs) != (other.n_inputs, other.n_outputs):
            raise ModelError(f"adding {self.name!r} and {other.name!r}: shapes differ")
        return DiscreteSS(
            _bd(self.A, other.A),
            np.vstack([self.B, other.B]),
            np.hstack([self.C, other.C]),
            self.D + other.D,
            self.dt,
            f"({self.name}+{other.name})",
        )

    def __neg__(self) -> DiscreteSS:
        return DiscreteSS(self.A, self.B, -self.C, -self.D, self.dt, f"-{self.name}")

    def __sub__(self, other: DiscreteSS) -> DiscreteSS:
        return self + (-other)

    def scaled(self, left: ArrayLike | None = None, right: ArrayLike | None = None) -> DiscreteSS:
        """``left @ self @ right`` for static matrices (either may be omitted)."""
        A, B, C, D = self.A, self.B, self.C, self.D
        if right is not None:
            R = np.atleast_2d(np.asarray(right, dtype=float))
            B, D = B @ R, D @ R
        if left is not None:
            L = np.atleast_2d(np.asarray(left, dtype=float))
            C, D = L @ C, L @ D
        return DiscreteSS(A, B, C, D, self.dt, self.name)

    def inverse(self, name: str | None = None) -> DiscreteSS:
        """The inverse of a square system with invertible ``D`` (biproper).

        Its poles are the transmission zeros of ``self``.
        """
        if self.n_inputs != self.n_outputs:
            raise ModelError(f"{self.name}: only a square system can be inverted")
        cond = np.linalg.cond(self.D) if self.D.size else np.inf
        if not np.isfinite(cond) or cond > 1e12:
            raise ModelError(
                f"{self.name}: the feedthrough D is singular (condition {cond:.3g}); the inverse "
                "needs more preview (a higher relative degree)"
            )
        Di = np.linalg.inv(self.D)
        return DiscreteSS(
            self.A - self.B @ Di @ self.C,
            self.B @ Di,
            -Di @ self.C,
            Di,
            self.dt,
            name or f"inv({self.name})",
        )

    def advanced(self, name: str | None = None) -> DiscreteSS:
        """``z * self`` for a strictly proper system (``D == 0``): ``(A, B, C A, C B)``.

        ``y_adv[t] = y[t + 1]``: the response one sample earlier.
        """
        if np.any(self.D != 0):
            raise ModelError(f"{self.name}: only a strictly proper system (D = 0) can be advanced")
        return DiscreteSS(
            self.A, self.B, self.C @ self.A, self.C @ self.B, self.dt, name or f"z*{self.name}"
        )

    def divide_by_difference(self, name: str | None = None) -> DiscreteSS:
        """``self / (1 - z^-1)`` for a system that vanishes at ``z = 1``.

        With ``S(z) = D + C (zI - A)^-1 B`` and ``S(1) = 0``,
        ``S(z) = (1 - z) C (zI - A)^-1 (I - A)^-1 B``, so ``S(z) / (1 - z^-1)`` is
        the proper system ``(A, B~, -C A, -C B~)`` with ``B~ = (I - A)^-1 B``.
        This removes the integrator exactly instead of cancelling it numerically.
        """
        n = self.n_states
        if n == 0 or abs(np.linalg.det(np.eye(n) - self.A)) < 1e-300:
            raise ModelError(f"{self.name}: a pole at z = 1 prevents the division")
        gain = self.dcgain()
        if not np.allclose(gain, 0.0, atol=1e-9 * max(1.0, float(np.abs(self.D).max()))):
            raise ModelError(f"{self.name}: does not vanish at z = 1 (gain {gain.tolist()})")
        Bt = np.linalg.solve(np.eye(n) - self.A, self.B)
        return DiscreteSS(self.A, Bt, -self.C @ self.A, -self.C @ Bt, self.dt, name or self.name)


def _bd(*mats: NDArray) -> NDArray:
    rows = sum(m.shape[0] for m in mats)
    cols = sum(m.shape[1] for m in mats)
    out = np.zeros((rows, cols))
    r = c = 0
    for m in mats:
        out[r : r + m.shape[0], c : c + m.shape[1]] = m
        r += m.shape[0]
        c += m.shape[1]
    return out


def static_gain(K: ArrayLike, dt: float, name: str = "gain") -> DiscreteSS:
    """A memoryless system ``y = K u``."""
    K = np.atleast_2d(np.asarray(K, dtype=float))
    return DiscreteSS(
        np.zeros((0, 0)), np.zeros((0, K.shape[1])), np.zeros((K.shape[0], 0)), K, dt, name
    )


def block_diag(systems: list[DiscreteSS], name: str = "blockdiag") -> DiscreteSS:
    """Systems side by side: inputs and outputs stacked in order."""
    for s in systems[1:]:
        check_dt(systems[0].dt, s.dt, f"block_diag of {systems[0].name!r} and {s.name!r}")
    return DiscreteSS(
        _bd(*[s.A for s in systems]),
        _bd(*[s.B for s in systems]),
        _bd(*[s.C for s in systems]),
        _bd(*[s.D for s in systems]),
        systems[0].dt,
        name,
    )


def stack_inputs(systems: list[DiscreteSS], name: str = "sum") -> DiscreteSS:
    """``y = S_1 u_1 + S_2 u_2 + ...`` with the inputs stacked: ``[u_1; u_2; ...]``."""
    bd = block_diag(systems, name)
    p = systems[0].n_outputs
    for s in systems:
        if s.n_outputs != p:
            raise ModelError(
                f"{name}: every system needs {p} outputs, {s.name!r} has {s.n_outputs}"
            )
    summer = np.hstack([np.eye(p)] * len(systems))
    return bd.scaled(left=summer)


class Stepper:
    """Runs a :class:`DiscreteSS` one sample at a time, holding its state.

    ``step(u_t)`` returns ``y_t`` and advances the state; the sequence of
    outputs equals :meth:`DiscreteSS.run` on the stacked inputs. One sample is
    one product ``[x+; y] = [[A, B], [C, D]] [x; u]`` on a preallocated vector.
    """

    __slots__ = ("system", "_M", "_n", "_xu", "samples")

    def __init__(self, system: DiscreteSS, x0: ArrayLike | None = None) -> None:
        self.system = system
        n = system.n_states
        self._M = np.block([[system.A, system.B], [system.C, system.D]])
        self._n = n
        self._xu = np.zeros(n + system.n_inputs)
        if x0 is not None:
            self._xu[:n] = np.asarray(x0, dtype=float).reshape(n)
        self.samples = 0

    @property
    def x(self) -> NDArray[np.float64]:
        """The state (a copy)."""
        return self._xu[: self._n].copy()

    def step(self, u: ArrayLike) -> NDArray[np.float64]:
        """Feed one input sample ``(m,)``; return the output sample ``(p,)``."""
        xu = self._xu
        xu[self._n :] = u
        out = self._M @ xu
        xu[: self._n] = out[: self._n]
        self.samples += 1
        return out[self._n :]

    def reset(self) -> None:
        """Back to rest."""
        self._xu[:] = 0.0
        self.samples = 0
