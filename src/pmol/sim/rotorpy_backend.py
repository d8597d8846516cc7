"""Nonlinear flights of RotorPy vehicles commanded by pmol position setpoints.

pmol shifts a vehicle's position setpoint and models the closed loop from that
setpoint to the position as linear; this module gives the nonlinear truth with
RotorPy (https://github.com/spencerfolk/rotorpy, optional extra ``rotorpy``):
its multirotor dynamics (:class:`rotorpy.vehicles.multirotor.Multirotor`) under
its SE3 controller (:class:`rotorpy.controllers.quadrotor_control.SE3Control`).

Timing follows pmol's convention: setpoint sample ``i`` is held over
``[t_i, t_i + dt)`` and position sample ``i`` is taken at ``t_i = i dt``. The
controller and the dynamics run at an integer multiple of ``1 / dt`` (500 Hz or
the next multiple by default), with the rotor command held over each simulation
step and the state integrated with classic Runge-Kutta 4. Two engines evaluate the
equations: ``"fast"`` (default) is pmol's float port of RotorPy's equations
(:mod:`pmol.sim.rotorpy_dynamics`, checked against RotorPy in the tests),
``"rotorpy"`` calls RotorPy's own ``SE3Control.update`` and ``Multirotor.step``
(its adaptive RK45 integrator), about 15 times slower.

Here: :func:`fly_rotorpy`, its input checks and the limits at which a flight is
stopped. The result type (:mod:`pmol.sim.rotorpy_flight`), the setpoint as a
RotorPy trajectory (:mod:`pmol.sim.rotorpy_trajectory`), the engines
(:mod:`pmol.sim.rotorpy_engines`), the linear model (:mod:`pmol.sim.rotorpy_linear`)
and the parameter sets (:mod:`pmol.sim.rotorpy_params`) live in their modules; the
public names of these (:class:`RotorPyFlight`, :class:`HeldSetpointTrajectory`,
:func:`setpoint_derivatives`, :data:`ENGINES`, :func:`linearize_rotorpy`,
:class:`RotorPyLinearModel`, :func:`rotorpy_vehicles`) are re-exported here, so
``from pmol.sim.rotorpy_backend import RotorPyFlight`` keeps working.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.sim.rotorpy_engines import ENGINES, FastEngine, RotorPyEngine
from pmol.sim.rotorpy_flight import RotorPyFlight
from pmol.sim.rotorpy_linear import FEEDFORWARDS, RotorPyLinearModel, linearize_rotorpy
from pmol.sim.rotorpy_params import import_rotorpy, resolve_vehicle, rotorpy_vehicles
from pmol.sim.rotorpy_trajectory import HeldSetpointTrajectory, setpoint_derivatives
from pmol.validate import positive, sample_period

__all__ = [
    "RotorPyFlight",
    "HeldSetpointTrajectory",
    "fly_rotorpy",
    "linearize_rotorpy",
    "RotorPyLinearModel",
    "rotorpy_vehicles",
    "setpoint_derivatives",
    "DEFAULT_SIM_RATE_HZ",
    "MAX_SPEED",
    "MAX_BODY_RATE",
    "MAX_ERROR",
    "ENGINES",
]

# pmol.sim.stepping builds its engines through this module under these names
_FastEngine, _RotorPyEngine = FastEngine, RotorPyEngine

DEFAULT_SIM_RATE_HZ = 500.0
#: Speed (m/s) beyond which a flight is declared diverged (RotorPy's own limit).
MAX_SPEED = 100.0
#: Body rate (rad/s) beyond which a flight is declared diverged (RotorPy's own limit).
MAX_BODY_RATE = 100.0
#: Default distance (m) from the setpoint beyond which a flight is declared diverged
#: (RotorPy's own fly-away limit).
MAX_ERROR = 20.0


# ---------------------------------------------------------------------------
# input checks


def _array(where: str, value: object, shape: tuple[int | None, ...], what: str) -> NDArray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(where, what, value) from None
    ok = arr.ndim == len(shape) and all(
        s is None or s == d for s, d in zip(shape, arr.shape, strict=False)
    )
    if not ok:
        raise InputError(where, what, arr.shape)
    if not np.all(np.isfinite(arr)):
        raise InputError(where, "finite values", "non-finite entries")
    return arr


def _substeps(dt: float, sim_rate_hz: float | None) -> int:
    if sim_rate_hz is None:
        return max(1, math.ceil(DEFAULT_SIM_RATE_HZ * dt - 1e-9))
    rate = positive("sim_rate_hz", sim_rate_hz)
    k = rate * dt
    if round(k) < 1 or abs(k - round(k)) > 1e-6 * max(1.0, k):
        raise InputError(
            "sim_rate_hz",
            f"an integer multiple of 1/dt = {1 / dt:g} Hz",
            sim_rate_hz,
        )
    return int(round(k))


class _ConstantWind:
    def __init__(self, w: NDArray[np.float64]):
        self.w = w

    def update(self, t: float, position: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.w


def _wind(wind: object, aero: bool) -> Any:
    if wind is None:
        return None
    if not aero:
        raise InputError("wind", "aero=True (wind acts only through RotorPy's aerodynamics)", wind)
    if callable(getattr(wind, "update", None)):
        return wind
    return _ConstantWind(
        _array(
            "wind",
            wind,
            (3,),
            "a (3,) wind velocity (m/s) or a RotorPy wind object with update(t, position)",
        )
    )


def _wind_at(wind: Any, t: float, x: NDArray[np.float64] | list[float]) -> list[float]:
    w = np.asarray(wind.update(t, np.asarray(x, dtype=float)), dtype=float).reshape(-1)
    if w.shape != (3,) or not np.all(np.isfinite(w)):
        raise InputError("wind", "a wind object returning a finite (3,) vector", w)
    return w.tolist()


# ---------------------------------------------------------------------------
# when a flight stops


def _failure(s: list[float], r: list[float], max_error: float) -> tuple[str, str] | None:
    if not all(math.isfinite(c) for c in s):
        return "diverged", "the state became non-finite"
    e0, e1, e2 = s[0] - r[0], s[1] - r[1], s[2] - r[2]
    err = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    if err > max_error:
        return "diverged", (
            f"the vehicle is {err:.3g} m from the setpoint, more than "
            f"max_error = {max_error:g} m (setpoint infeasible or loop unstable)"
        )
    speed = math.sqrt(s[3] * s[3] + s[4] * s[4] + s[5] * s[5])
    if speed > MAX_SPEED:
        return "diverged", f"speed {speed:.1f} m/s exceeds {MAX_SPEED:g} m/s"
    rate = math.sqrt(s[10] * s[10] + s[11] * s[11] + s[12] * s[12])
    if rate > MAX_BODY_RATE:
        return "diverged", f"body rate {rate:.1f} rad/s exceeds {MAX_BODY_RATE:g} rad/s"
    qx, qy = s[6], s[7]
    if 1.0 - 2.0 * (qx * qx + qy * qy) < 0.0:
        return "crashed", "the vehicle flipped over (tilt above 90 deg)"
    return None


class _SampleStep:
    """One sample of flight: ``k`` controller and integrator steps with the setpoint held.

    Shared by :func:`fly_rotorpy` and :class:`pmol.sim.stepping.RotorPyStepper`.
    ``__call__(s, i, row, setpoint) -> (s, saturated, failure)`` with ``failure``
    None or ``(status, message, t_fail)``; ``row`` is the engine's setpoint row.
    """

    def __init__(self, eng, k, h, wind_obj, w_min, w_max, noise, rng, max_err):
        self.eng, self.k, self.h, self.wind = eng, k, h, wind_obj
        self.w_min, self.w_max, self.noise = w_min, w_max, noise
        self.rng, self.max_err = rng, max_err

    def __call__(self, s: list[float], i: int, row: int, setpoint: list[float]):
        eng, k, h, w_min, w_max = self.eng, self.k, self.h, self.w_min, self.w_max
        saturated = False
        for j in range(k):
            t = (i * k + j) * h
            if self.wind is not None:
                s[13:16] = _wind_at(self.wind, t, s[0:3])
            raw = eng.control(row, t, s)
            if not all(math.isfinite(c) for c in raw):
                failure = ("diverged", "the SE3 controller returned non-finite rotor speeds")
                return s, saturated, (*failure, (i * k + j + 1) * h)
            if any(c < w_min or c > w_max for c in raw):
                saturated = True
            cmd = [min(max(c, w_min), w_max) for c in raw]
            s = eng.step(s, cmd, h)
            if self.noise > 0:
                n_rot = len(s) - 16
                om = np.asarray(s[16:]) + self.rng.normal(0.0, self.noise, n_rot)
                s[16:] = np.clip(om, w_min, w_max).tolist()
            failure = _failure(s, setpoint, self.max_err)
            if failure is not None:
                return s, saturated, (*failure, (i * k + j + 1) * h)
        return s, saturated, None


# ---------------------------------------------------------------------------
# the flight


def fly_rotorpy(
    setpoint: ArrayLike,
    dt: float,
    *,
    vehicle: str = "crazyflie",
    overrides: dict[str, Any] | None = None,
    feedforward: str = "none",
    wind: Any = None,
    start: ArrayLike | None = None,
    sim_rate_hz: float | None = None,
    rng: np.random.Generator | None = None,
    aero: bool = True,
    controller_overrides: dict[str, Any] | None = None,
    engine: str = "fast",
    max_error: float | None = MAX_ERROR,
) -> RotorPyFlight:
    """Fly a RotorPy vehicle under its SE3 controller along absolute position setpoints.

    Parameters
    ----------
    setpoint
        (N, 3) absolute position setpoints (m, ENU, z up) at ``t_i = i dt``, N >= 2;
        sample ``i`` is held over ``[t_i, t_i + dt)``.
    dt
        Sample period (s).
    vehicle
        A RotorPy parameter set (see :func:`rotorpy_vehicles`): ``"crazyflie"``,
        ``"crazyfliebrushless"``, ``"hummingbird"``, ``"px4_sihsim_quadx"`` in RotorPy 3.0.
    overrides
        Scalar parameter overrides (e.g. ``{"mass": 0.039}``; the controller's model
        follows them) and SE3 gains ``kp_pos``, ``kd_pos`` (a number or 3 numbers),
        ``kp_att``, ``kd_att``.
    feedforward
        ``"none"``: the controller gets the held setpoint with zero velocity and
        acceleration (an autopilot given positions only); ``"derivatives"``: plus the
        held finite-difference derivatives (:func:`setpoint_derivatives`).
    wind
        None, a constant (3,) wind velocity (m/s, world frame) or a RotorPy wind object
        (``update(t, position) -> (3,)``), sampled at each simulation step. Needs ``aero``.
    start
        (3,) start position (m); the vehicle starts at rest, level, with hover rotor
        speeds. Default ``setpoint[0]``.
    sim_rate_hz
        Controller and integrator rate (Hz), an integer multiple of ``1 / dt``;
        default the smallest multiple at or above 500 Hz.
    rng
        Generator for rotor speed noise; needed only if the vehicle's
        ``motor_noise_std`` > 0 (added after each simulation step, as RotorPy does).
    aero
        RotorPy's aerodynamic wrenches (rotor drag, inflow, parasitic drag,
        translational lift); RotorPy's default is on.
    controller_overrides
        Overrides of the controller's own model only (``mass``, ``Ixx``, ``Iyy``,
        ``Izz``, ``k_eta``), e.g. an unmodelled payload.
    engine
        ``"fast"`` (pmol's port of RotorPy's equations, RK4) or ``"rotorpy"``
        (RotorPy's ``SE3Control.update`` and ``Multirotor.step``).
    max_error
        Distance (m) from the held setpoint beyond which the flight stops as
        diverged (RotorPy's fly-away limit, 20 m); None: no limit.

    Returns
    -------
    RotorPyFlight
        Check ``status``: a flight that flips over or diverges stops there.

    Raises
    ------
    InputError
        Bad setpoint, dt, vehicle, override, wind, start, rate or rng.
    OptionalDependencyError
        RotorPy is not installed.
    """
    import_rotorpy()
    dt = sample_period("dt", dt)
    sp = _array("setpoint", setpoint, (None, 3), "an array of shape (N, 3), N >= 2")
    if sp.shape[0] < 2:
        raise InputError("setpoint", "an array of shape (N, 3), N >= 2", sp.shape)
    if feedforward not in FEEDFORWARDS:
        raise InputError("feedforward", f"one of {list(FEEDFORWARDS)}", feedforward)
    if engine not in ENGINES:
        raise InputError("engine", f"one of {list(ENGINES)}", engine)
    if not isinstance(aero, (bool, np.bool_)):
        raise InputError("aero", "True or False", aero)
    setup = resolve_vehicle(vehicle, overrides, controller_overrides)
    wind_obj = _wind(wind, bool(aero))
    p0 = sp[0].copy() if start is None else _array("start", start, (3,), "a (3,) position (m)")
    k = _substeps(dt, sim_rate_hz)
    max_err = math.inf if max_error is None else positive("max_error", max_error)
    noise = float(setup.params.get("motor_noise_std", 0.0))
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise InputError("rng", "a numpy.random.Generator or None", rng)
    if noise > 0 and rng is None:
        raise InputError("rng", "a numpy.random.Generator (motor_noise_std > 0)", None)

    traj = HeldSetpointTrajectory(sp, dt, feedforward)
    eng: FastEngine | RotorPyEngine = (
        FastEngine(setup, traj, bool(aero))
        if engine == "fast"
        else RotorPyEngine(setup, traj, bool(aero))
    )
    n_rot = setup.hover_speeds.size
    w_min = float(setup.params["rotor_speed_min"])
    w_max = float(setup.params["rotor_speed_max"])
    k_eta = float(setup.params["k_eta"])
    h = dt / k

    N = sp.shape[0]
    states = np.empty((N, 16 + n_rot))
    saturated = np.zeros(N, dtype=bool)
    s = [
        *p0.tolist(),
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        1.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        0.0,
        *setup.hover_speeds.tolist(),
    ]
    status, message, n_ok = "ok", "", N
    rows = sp.tolist()

    tic = time.perf_counter()
    step = _SampleStep(eng, k, h, wind_obj, w_min, w_max, noise, rng, max_err)
    for i in range(N):
        states[i] = s
        if i == N - 1:
            break
        s, saturated[i], failure = step(s, i, i, rows[i])
        if failure is not None:
            status = failure[0]
            message = (
                f"{failure[1]} at t = {failure[2]:.4g} s; kept the {i + 1} samples before it "
                f"(of {N})"
            )
            n_ok = i + 1
            break
    wall = time.perf_counter() - tic
    if status == "ok":
        n_sat = int(saturated.sum())
        message = f"flew {N} samples ({(N - 1) * dt:g} s)" + (
            f"; rotor commands saturated in {n_sat} of them" if n_sat else ""
        )

    st = states[:n_ok]
    return RotorPyFlight(
        t=np.arange(n_ok) * dt,
        pos=st[:, 0:3].copy(),
        vel=st[:, 3:6].copy(),
        setpoint=sp[:n_ok].copy(),
        dt=dt,
        vehicle=setup.name,
        attitude=st[:, 6:10].copy(),
        thrust=k_eta * np.sum(st[:, 16:] ** 2, axis=1),
        saturated=saturated[:n_ok],
        status=status,
        message=message,
        sim_rate_hz=k / dt,
        feedforward=feedforward,
        aero=bool(aero),
        gains=setup.gains(),
        params=setup.params,
        engine=engine,
        wall_time=wall,
    )
