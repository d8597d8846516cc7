r"""The closed loop of a RotorPy vehicle linearised about a flown trajectory (LTV).

About hover, :func:`~pmol.sim.rotorpy.linearize_rotorpy` gives the loop from the position
setpoint to the position as one linear time-invariant model. On an aggressive
route the vehicle is tilted, fast and its rotors far from hover, and the
small-signal loop changes along the route. This module gives that time-varying
loop: the sampled closed loop (SE3 controller and multirotor, the setpoint held
over each sample) is the one-step map ::

    x[t + 1] = F(x[t], r[t]),      y[t] = C x[t] = position

with ``x`` the vehicle's state ``[p(3), v(3), q(4), w(3), rotor_speeds(n)]``
(RotorPy's layout without the wind, which is held; the SE3 controller has no state
of its own) and ``r`` the absolute position setpoint (m). About a flown trajectory
``(x_t, r_t)`` its Jacobians ``A_t = dF/dx``, ``B_t = dF/dr`` are taken by central
differences (:func:`jacobians_along`), all samples at once: every perturbed
one-sample flight starts from a recorded state, so the ``N (2 n + 2 m)`` of them
are independent and are flown in vectorised batches (:class:`BatchLoop`: the
equations of every flight, evaluated on arrays).

Steps (absolute, SI): ``1e-6`` m on position
and setpoint, ``1e-6`` m/s on velocity, ``1e-7`` on the quaternion, ``1e-6`` rad/s
on body rates, ``1e-6`` times the hover speed on rotor speeds. Scaling all steps by
0.1, 10 or 100 changes the Jacobians by 1e-8 of their largest entry (measured on
a Crazyflie figure-eight at 2 m/s): truncation and rounding are below that;
a rotor command at its clip limit gives the one-sided slope there.

Only the ``"fast"`` engine's equations (RK4 at the simulation rate), no
derivative feedforward (``feedforward="none"``: the controller gets the held
setpoint only) and a constant or no wind are linearised.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, ModelError
from pmol.sim.rotorpy._dynamics import ARRAYS, FastQuad, FastSE3, rk4
from pmol.sim.rotorpy._flight import RotorPySpec, rig
from pmol.sim.rotorpy._setup import import_rotorpy
from pmol.validate import sample_period

#: the components of the linearised state (``n`` rotor speeds follow)
STATE_NAMES = ("x", "y", "z", "vx", "vy", "vz", "qx", "qy", "qz", "qw", "wx", "wy", "wz")
# steps of the central differences (see the module doc)
_STEP_POS, _STEP_VEL, _STEP_Q, _STEP_W, _STEP_ROTOR = 1e-6, 1e-6, 1e-7, 1e-6, 1e-6


def jacobians_along(
    step: Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]],
    states: ArrayLike,
    inputs: ArrayLike,
    dx: ArrayLike,
    du: ArrayLike,
    *,
    rows: int = 8192,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Central-difference Jacobians of a one-step map along a trajectory.

    Parameters
    ----------
    step
        The map, batched: ``step(X (K, n), U (K, m)) -> X_next (K, n)``, row by row.
    states
        ``(T, n)`` the states ``x_t`` to linearise at.
    inputs
        ``(T, m)`` the inputs ``u_t`` there.
    dx, du
        ``(n,)`` and ``(m,)`` positive steps, in the units of each component.
    rows
        Largest batch per call of ``step`` (the samples are taken in chunks of
        ``rows // (2 n + 2 m)``, which bounds the memory).

    Returns
    -------
    A, B
        ``(T, n, n)`` and ``(T, n, m)``: ``A_t = dF/dx``, ``B_t = dF/du`` at ``(x_t, u_t)``.
        The ``T (2 n + 2 m)`` evaluations are made in a few batched calls of ``step``.
    """
    x = np.asarray(states, dtype=float)
    u = np.asarray(inputs, dtype=float)
    if x.ndim != 2 or u.ndim != 2 or x.shape[0] != u.shape[0]:
        raise InputError(
            "states, inputs", "arrays (T, n) and (T, m) of one length", (x.shape, u.shape)
        )
    T, n = x.shape
    m = u.shape[1]
    hx = np.asarray(dx, dtype=float).reshape(n)
    hu = np.asarray(du, dtype=float).reshape(m)
    if np.any(hx <= 0) or np.any(hu <= 0):
        raise InputError("dx, du", "positive steps", (hx.tolist(), hu.tolist()))
    d = n + m
    E = np.diag(np.concatenate([hx, hu]))  # (d, d): perturbation j along row j
    pert = np.concatenate([E, -E])  # (2 d, d)
    base = np.concatenate([x, u], axis=1)  # (T, d)
    out = np.empty((T, 2, d, n))
    chunk = max(1, rows // (2 * d))  # samples per call of ``step``: bounded memory
    for a in range(0, T, chunk):
        b = min(T, a + chunk)
        W = (base[a:b, None, :] + pert[None, :, :]).reshape((b - a) * 2 * d, d)
        y = np.asarray(step(W[:, :n], W[:, n:]), dtype=float)
        if y.shape != (W.shape[0], n):
            raise InputError("step", f"a map returning ({W.shape[0]}, {n}) states", y.shape)
        out[a:b] = y.reshape(b - a, 2, d, n)
    J = (out[:, 0] - out[:, 1]) / (2.0 * np.concatenate([hx, hu]))[None, :, None]  # (T, d, n)
    J = np.transpose(J, (0, 2, 1))  # (T, n, d)
    return J[:, :, :n].copy(), J[:, :, n:].copy()


class BatchLoop:
    """RotorPy's multirotor under its SE3 controller, flown for many states at once.

    The equations of :class:`~pmol.sim.rotorpy.FastQuad` and
    :class:`~pmol.sim.rotorpy.FastSE3` (yaw 0, no feedforward), evaluated on arrays
    ``(K, 16 + n)`` of full RotorPy states (one array per state component), and the
    sample map of :func:`~pmol.sim.rotorpy.fly_rotorpy` with the ``"fast"`` engine
    (``substeps`` controller and RK4 steps, the setpoint held).

    Parameters
    ----------
    setup
        A resolved vehicle (:func:`~pmol.sim.rotorpy.resolve_vehicle`).
    aero
        RotorPy's aerodynamic wrenches.
    dt
        Sample period (s).
    substeps
        Controller and integrator steps per sample.
    """

    def __init__(self, setup: Any, aero: bool, dt: float, substeps: int):
        self.quad = FastQuad(setup.params, aero)
        self.ctrl = FastSE3(
            setup.ctrl_params, setup.kp_pos, setup.kd_pos, setup.kp_att, setup.kd_att
        )
        self.n = self.quad.n
        self.hover = np.asarray(setup.hover_speeds, dtype=float)
        self.dt = float(dt)
        self.substeps = int(substeps)

    def sample(self, S: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]:
        """Full states ``(K, 16 + n)`` one sample later, setpoints ``r`` ``(K, 3)`` held."""
        h = self.dt / self.substeps
        s = list(np.ascontiguousarray(np.asarray(S, dtype=float).T))
        rr = list(np.ascontiguousarray(np.asarray(r, dtype=float).T))
        zero = [0.0, 0.0, 0.0]
        w_min, w_max = self.quad.w_min, self.quad.w_max
        with np.errstate(all="ignore"):
            for _ in range(self.substeps):
                raw = self.ctrl.update(s, rr, zero, zero, ARRAYS)
                cmd = [np.minimum(np.maximum(c, w_min), w_max) for c in raw]
                s = rk4(self.quad.deriv, s, cmd, h, ARRAYS)
        return np.column_stack(np.broadcast_arrays(*s))

    # -- the reduced state (no wind) ------------------------------------------------
    def keep(self) -> NDArray[np.intp]:
        """Indices of the linearised state in RotorPy's full state (the wind left out)."""
        return np.r_[0:13, 16 : 16 + self.n]

    def steps(self) -> NDArray[np.float64]:
        """The central-difference steps of the linearised state (see the module doc)."""
        return np.concatenate(
            [
                np.full(3, _STEP_POS),
                np.full(3, _STEP_VEL),
                np.full(4, _STEP_Q),
                np.full(3, _STEP_W),
                _STEP_ROTOR * self.hover,
            ]
        )


@dataclass(frozen=True, eq=False)
class RotorPyLtv:
    """The closed loop linearised about one flight (from :func:`linearize_flight`).

    Attributes
    ----------
    A, B
        ``(N - 1, n, n)``, ``(N - 1, n, 3)``: to first order
        ``x[t+1] - x_{t+1} = A_t (x[t] - x_t) + B_t (r[t] - r_t)``, ``t = 0 .. N - 2``;
        states in SI (m, m/s, quaternion, rad/s, rotor rad/s).
    C
        ``(3, n)``: the position.
    states
        ``(N, n)`` the flown states ``x_t``.
    setpoint
        ``(N, 3)`` the absolute setpoints flown (m).
    dt
        Sample period (s).
    vehicle
        RotorPy parameter set.
    saturated
        ``(N,)`` True where a rotor command was clipped in the nominal flight.
    """

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    C: NDArray[np.float64]
    states: NDArray[np.float64]
    setpoint: NDArray[np.float64]
    dt: float
    vehicle: str
    saturated: NDArray[np.bool_]

    @property
    def positions(self) -> NDArray[np.float64]:
        """``(N, 3)`` the flown positions (m)."""
        return self.states[:, 0:3]


def linearize_flight(
    setpoint: ArrayLike,
    dt: float,
    *,
    vehicle: str = "crazyflie",
    overrides: dict[str, Any] | None = None,
    controller_overrides: dict[str, Any] | None = None,
    aero: bool = True,
    start: ArrayLike | None = None,
    sim_rate_hz: float | None = None,
    wind: ArrayLike | None = None,
) -> RotorPyLtv:
    """Fly ``setpoint`` (the ``"fast"`` engine) and linearise the closed loop about the flight.

    Parameters
    ----------
    setpoint
        ``(N, 3)`` absolute position setpoints (m), held over each sample.
    dt
        Sample period (s).
    vehicle, overrides, controller_overrides, aero, start, sim_rate_hz
        As for :func:`~pmol.sim.rotorpy.fly_rotorpy` (no motor noise:
        the vehicle's ``motor_noise_std`` must be 0).
    wind
        ``None`` or a constant ``(3,)`` wind velocity (m/s).

    Returns
    -------
    RotorPyLtv

    Raises
    ------
    InputError
        Bad arguments, as for ``fly_rotorpy``, or a vehicle with motor noise.
    ModelError
        The nominal flight did not complete (crashed or diverged).
    """
    import_rotorpy()
    dt = sample_period("dt", dt)
    sp = np.asarray(setpoint, dtype=float)
    if sp.ndim != 2 or sp.shape[1] != 3 or sp.shape[0] < 2 or not np.all(np.isfinite(sp)):
        raise InputError("setpoint", "a finite array of shape (N, 3), N >= 2", sp.shape)
    w = np.zeros(3) if wind is None else np.asarray(wind, dtype=float).reshape(3)
    spec = RotorPySpec(
        vehicle,
        dict(overrides or {}),
        dict(controller_overrides or {}),
        wind=None if wind is None else w,
        aero=bool(aero),
        sim_rate_hz=sim_rate_hz,
    )
    setup = spec.resolve()
    if float(setup.params.get("motor_noise_std", 0.0)) > 0:
        raise InputError("overrides", "motor_noise_std = 0 (a deterministic flight)", "noise")
    nominal = rig(spec, sp, dt, max_error=None, setup=setup)
    k = nominal.step.k
    p0 = sp[0] if start is None else np.asarray(start, dtype=float).reshape(3)
    full, sat, failure = nominal.fly(sp, p0)
    if failure is not None:
        raise ModelError(f"linearize_flight: the nominal flight {failure[0]}: {failure[1]}")
    n_full = full.shape[1]
    loop = BatchLoop(setup, bool(aero), dt, k)
    keep = loop.keep()

    def one_sample(X: NDArray[np.float64], U: NDArray[np.float64]) -> NDArray[np.float64]:
        S = np.empty((X.shape[0], n_full))
        S[:, keep] = X
        S[:, 13:16] = w
        return loop.sample(S, U)[:, keep]

    x = full[:, keep]
    A, B = jacobians_along(one_sample, x[:-1], sp[:-1], loop.steps(), np.full(3, _STEP_POS))
    C = np.zeros((3, keep.size))
    C[:, 0:3] = np.eye(3)
    return RotorPyLtv(A, B, C, x, sp.copy(), float(dt), setup.name, sat)
