r"""The closed loop of a RotorPy vehicle linearised about a flown trajectory (LTV).

About hover, :mod:`pmol.sim.rotorpy_linear` gives the loop from the position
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
are independent and are flown in vectorised batches (:class:`BatchLoop`, a
numpy port of :mod:`pmol.sim.rotorpy_dynamics`, checked against it in the tests).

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

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, ModelError
from pmol.validate import sample_period

__all__ = [
    "BatchLoop",
    "RotorPyLtv",
    "jacobians_along",
    "linearize_flight",
    "STATE_NAMES",
]

_G = 9.81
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


def _rot(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(K, 3, 3)`` rotation matrices of the quaternions ``q`` ``(K, 4)`` [x, y, z, w]."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=1,
    )


class BatchLoop:
    """RotorPy's multirotor under its SE3 controller, vectorised over many states.

    The equations of :class:`pmol.sim.rotorpy_dynamics.FastQuad` and
    :class:`~pmol.sim.rotorpy_dynamics.FastSE3` (yaw 0, no feedforward) on arrays
    ``(K, 16 + n)`` of full RotorPy states, and the sample map of
    :func:`~pmol.sim.rotorpy_backend.fly_rotorpy` with the ``"fast"`` engine
    (``substeps`` controller and RK4 steps, the setpoint held).

    Parameters
    ----------
    setup
        A resolved vehicle (:func:`pmol.sim.rotorpy_params.resolve_vehicle`).
    aero
        RotorPy's aerodynamic wrenches.
    dt
        Sample period (s).
    substeps
        Controller and integrator steps per sample.
    """

    def __init__(self, setup: Any, aero: bool, dt: float, substeps: int):
        p, c = setup.params, setup.ctrl_params
        self.n = int(setup.hover_speeds.size)
        self.hover = np.asarray(setup.hover_speeds, dtype=float)
        self.m = float(p["mass"])
        J = np.array(
            [
                [p["Ixx"], p["Ixy"], p["Ixz"]],
                [p["Ixy"], p["Iyy"], p["Iyz"]],
                [p["Ixz"], p["Iyz"], p["Izz"]],
            ],
            dtype=float,
        )
        self.J, self.Ji = J, np.linalg.inv(J)
        self.rpos = np.array([p["rotor_pos"][k] for k in p["rotor_pos"]], dtype=float)
        self.dirs = np.asarray(p["rotor_directions"], dtype=float)
        self.k_eta, self.k_m = float(p["k_eta"]), float(p["k_m"])
        self.k_d, self.k_z, self.k_h, self.k_flap = (
            float(p.get(k, 0.0)) for k in ("k_d", "k_z", "k_h", "k_flap")
        )
        self.cD = np.array([float(p.get(k, 0.0)) for k in ("c_Dx", "c_Dy", "c_Dz")])
        self.tau = float(p["tau_m"])
        self.w_min, self.w_max = float(p["rotor_speed_min"]), float(p["rotor_speed_max"])
        self.aero = bool(aero)
        # the controller's model
        self.mc = float(c["mass"])
        self.Jc = np.array(
            [
                [c["Ixx"], c["Ixy"], c["Ixz"]],
                [c["Ixy"], c["Iyy"], c["Iyz"]],
                [c["Ixz"], c["Iyz"], c["Izz"]],
            ],
            dtype=float,
        )
        self.kp, self.kd = np.asarray(setup.kp_pos, float), np.asarray(setup.kd_pos, float)
        self.kp_att, self.kd_att = float(setup.kp_att), float(setup.kd_att)
        self.k_eta_c = float(c["k_eta"])
        cpos = np.array([c["rotor_pos"][k] for k in c["rotor_pos"]], dtype=float)
        f_to_TM = np.vstack(
            (
                np.ones((1, self.n)),
                np.cross(cpos, [0.0, 0.0, 1.0])[:, :2].T,
                (c["k_m"] / c["k_eta"] * np.asarray(c["rotor_directions"], float)).reshape(1, -1),
            )
        )
        self.TM_to_f = np.linalg.inv(f_to_TM)
        self.dt = float(dt)
        self.substeps = int(substeps)

    def deriv(self, S: NDArray[np.float64], cmd: NDArray[np.float64]) -> NDArray[np.float64]:
        """``dS/dt`` ``(K, 16 + n)`` under the rotor commands ``cmd`` ``(K, n)`` (rad/s)."""
        v, q, w, wind, om = S[:, 3:6], S[:, 6:10], S[:, 10:13], S[:, 13:16], S[:, 16:]
        R = _rot(q)
        qx, qy, qz, qw = q.T
        w0, w1, w2 = w.T
        dq = 0.5 * np.stack(
            [
                qw * w0 - qz * w1 + qy * w2,
                qz * w0 + qw * w1 - qx * w2,
                -qy * w0 + qx * w1 + qw * w2,
                -qx * w0 - qy * w1 - qz * w2,
            ],
            axis=1,
        )
        b = np.einsum("kji,kj->ki", R, v - wind)  # body airspeed R^T (v - wind)
        T = self.k_eta * om**2  # (K, n)
        K = S.shape[0]
        if self.aero:
            loc = b[:, None, :] + np.cross(w[:, None, :], self.rpos[None, :, :])  # (K, n, 3)
            T = T + self.k_h * (loc[..., 0] ** 2 + loc[..., 1] ** 2)
            f = np.stack(
                [
                    -om * self.k_d * loc[..., 0],
                    -om * self.k_d * loc[..., 1],
                    T - om * self.k_z * loc[..., 2],
                ],
                axis=-1,
            )
            flap = self.k_flap * np.stack(
                [-(om * loc[..., 1]).sum(1), (om * loc[..., 0]).sum(1), np.zeros(K)], axis=1
            )
        else:
            f = np.zeros((K, self.n, 3))
            f[..., 2] = T
            flap = 0.0
        F = f.sum(axis=1)
        M = np.cross(self.rpos[None, :, :], f).sum(axis=1) + flap
        M[:, 2] += (self.dirs * self.k_m * om**2).sum(axis=1)
        if self.aero:
            F = F - np.linalg.norm(b, axis=1, keepdims=True) * self.cD * b
        dv = np.einsum("kij,kj->ki", R, F) / self.m
        dv[:, 2] -= _G
        Jw = w @ self.J.T
        dw = (M - np.cross(w, Jw)) @ self.Ji.T
        drot = (cmd - om) / self.tau
        return np.concatenate([v, dv, dq, dw, np.zeros((K, 3)), drot], axis=1)

    def control(self, S: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]:
        """Raw rotor speed commands ``(K, n)`` (rad/s) of the SE3 controller for setpoints ``r``."""
        x, v, w = S[:, 0:3], S[:, 3:6], S[:, 10:13]
        Fd = self.mc * (-self.kp * (x - r) - self.kd * v)
        Fd[:, 2] += self.mc * _G
        R = _rot(S[:, 6:10])
        u1 = np.einsum("ki,ki->k", Fd, R[:, :, 2])
        b3 = Fd / np.linalg.norm(Fd, axis=1, keepdims=True)
        nb = np.hypot(b3[:, 2], b3[:, 1])
        b2 = np.stack([np.zeros_like(nb), b3[:, 2] / nb, -b3[:, 1] / nb], axis=1)
        b1 = np.cross(b2, b3)
        Bd = np.stack([b1, b2, b3], axis=1)  # rows: the desired body axes
        Mx = np.einsum("kia,kaj->kij", Bd, R)  # R_des^T R
        err = np.stack(
            [
                -0.5 * (Mx[:, 1, 2] - Mx[:, 2, 1]),
                0.5 * (Mx[:, 0, 2] - Mx[:, 2, 0]),
                -0.5 * (Mx[:, 0, 1] - Mx[:, 1, 0]),
            ],
            axis=1,
        )
        acc = -self.kp_att * err - self.kd_att * w
        Jw = w @ self.Jc.T
        TM = np.concatenate([u1[:, None], acc @ self.Jc.T + np.cross(w, Jw)], axis=1)
        f = TM @ self.TM_to_f.T / self.k_eta_c
        return np.sign(f) * np.sqrt(np.abs(f))

    def rk4(
        self, S: NDArray[np.float64], cmd: NDArray[np.float64], h: float
    ) -> NDArray[np.float64]:
        """One classic Runge-Kutta 4 step of ``h`` s, the quaternion renormalised."""
        f = self.deriv
        k1 = f(S, cmd)
        k2 = f(S + 0.5 * h * k1, cmd)
        k3 = f(S + 0.5 * h * k2, cmd)
        k4 = f(S + h * k3, cmd)
        out = S + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out[:, 6:10] /= np.linalg.norm(out[:, 6:10], axis=1, keepdims=True)
        return out

    def sample(self, S: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]:
        """Full states ``(K, 16 + n)`` one sample later, setpoints ``r`` ``(K, 3)`` held."""
        h = self.dt / self.substeps
        for _ in range(self.substeps):
            cmd = np.clip(self.control(S, r), self.w_min, self.w_max)
            S = self.rk4(S, cmd, h)
        return S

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
        As for :func:`pmol.sim.rotorpy_backend.fly_rotorpy` (no motor noise:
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
    from pmol.sim.rotorpy_backend import _SampleStep, _substeps, _wind
    from pmol.sim.rotorpy_engines import FastEngine
    from pmol.sim.rotorpy_params import import_rotorpy, resolve_vehicle
    from pmol.sim.rotorpy_trajectory import HeldSetpointTrajectory

    import_rotorpy()
    dt = sample_period("dt", dt)
    sp = np.asarray(setpoint, dtype=float)
    if sp.ndim != 2 or sp.shape[1] != 3 or sp.shape[0] < 2 or not np.all(np.isfinite(sp)):
        raise InputError("setpoint", "a finite array of shape (N, 3), N >= 2", sp.shape)
    setup = resolve_vehicle(vehicle, overrides, controller_overrides)
    if float(setup.params.get("motor_noise_std", 0.0)) > 0:
        raise InputError("overrides", "motor_noise_std = 0 (a deterministic flight)", "noise")
    k = _substeps(dt, sim_rate_hz)
    w = np.zeros(3) if wind is None else np.asarray(wind, dtype=float).reshape(3)
    wind_obj = None if wind is None else _wind(w, bool(aero))
    p0 = sp[0] if start is None else np.asarray(start, dtype=float).reshape(3)
    eng = FastEngine(setup, HeldSetpointTrajectory(sp, dt, "none"), bool(aero))
    w_min, w_max = float(setup.params["rotor_speed_min"]), float(setup.params["rotor_speed_max"])
    step = _SampleStep(eng, k, dt / k, wind_obj, w_min, w_max, 0.0, None, math.inf)
    N = sp.shape[0]
    n_full = 16 + setup.hover_speeds.size
    full = np.empty((N, n_full))
    sat = np.zeros(N, dtype=bool)
    s = [*p0.tolist(), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, *w.tolist()]
    s += setup.hover_speeds.tolist()
    rows = sp.tolist()
    for i in range(N):
        full[i] = s
        if i == N - 1:
            break
        s, sat[i], failure = step(s, i, i, rows[i])
        if failure is not None:
            raise ModelError(f"linearize_flight: the nominal flight {failure[0]}: {failure[1]}")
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
