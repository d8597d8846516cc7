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
(checked against RotorPy in the tests), ``"rotorpy"`` calls RotorPy's own
``SE3Control.update`` and ``Multirotor.step`` (its adaptive RK45 integrator), about
15 times slower.

Here: what is flown (:class:`RotorPySpec`), the one set-up of a flight (:func:`rig`:
the vehicle resolved, its engine, the sample step and the limits at which a flight is
stopped), the flight loop (:meth:`Rig.fly`), :func:`fly_rotorpy` and its result
:class:`RotorPyFlight`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, ModelError, OptionalDependencyError
from pmol.results import safe_figure, series_figure
from pmol.sim.rotorpy._engines import ENGINES, FastEngine, RotorPyEngine
from pmol.sim.rotorpy._linear import FEEDFORWARDS
from pmol.sim.rotorpy._setup import VehicleSetup, import_rotorpy, resolve_vehicle
from pmol.sim.rotorpy._trajectory import HeldSetpointTrajectory
from pmol.validate import AXES, positive, sample_period

DEFAULT_SIM_RATE_HZ = 500.0
#: Speed (m/s) beyond which a flight is declared diverged (RotorPy's own limit).
MAX_SPEED = 100.0
#: Body rate (rad/s) beyond which a flight is declared diverged (RotorPy's own limit).
MAX_BODY_RATE = 100.0
#: Default distance (m) from the setpoint beyond which a flight is declared diverged
#: (RotorPy's own fly-away limit).
MAX_ERROR = 20.0


@dataclass(frozen=True)
class RotorPySpec:
    """A RotorPy vehicle as flown: the parameter set, its overrides and the flight options.

    Attributes
    ----------
    vehicle
        A RotorPy parameter set (see :func:`rotorpy_vehicles`): ``"crazyflie"``,
        ``"crazyfliebrushless"``, ``"hummingbird"``, ``"px4_sihsim_quadx"`` in RotorPy 3.0.
    overrides
        Scalar parameter overrides (e.g. ``{"mass": 0.039}``; the controller's model
        follows them) and SE3 gains ``kp_pos``, ``kd_pos`` (a number or 3 numbers),
        ``kp_att``, ``kd_att``.
    controller_overrides
        Overrides of the controller's own model only (``mass``, ``Ixx``, ``Iyy``,
        ``Izz``, ``k_eta``), e.g. an unmodelled payload.
    feedforward
        ``"none"``: the controller gets the held setpoint with zero velocity and
        acceleration (an autopilot given positions only); ``"derivatives"``: plus the
        held finite-difference derivatives (:func:`setpoint_derivatives`).
    wind
        None, a constant (3,) wind velocity (m/s, world frame) or a RotorPy wind object
        (``update(t, position) -> (3,)``), sampled at each simulation step. Needs ``aero``.
    aero
        RotorPy's aerodynamic wrenches (rotor drag, inflow, parasitic drag,
        translational lift); RotorPy's default is on.
    sim_rate_hz
        Controller and integrator rate (Hz), an integer multiple of ``1 / dt``;
        default the smallest multiple at or above 500 Hz.
    engine
        ``"fast"`` (pmol's port of RotorPy's equations, RK4) or ``"rotorpy"``
        (RotorPy's ``SE3Control.update`` and ``Multirotor.step``).
    """

    vehicle: str = "crazyflie"
    overrides: dict[str, Any] = field(default_factory=dict)
    controller_overrides: dict[str, Any] = field(default_factory=dict)
    feedforward: str = "none"
    wind: Any = None
    aero: bool = True
    sim_rate_hz: float | None = None
    engine: str = "fast"

    def __post_init__(self) -> None:
        if self.feedforward not in FEEDFORWARDS:
            raise InputError("feedforward", f"one of {list(FEEDFORWARDS)}", self.feedforward)
        if self.engine not in ENGINES:
            raise InputError("engine", f"one of {list(ENGINES)}", self.engine)
        if not isinstance(self.aero, (bool, np.bool_)):
            raise InputError("aero", "True or False", self.aero)

    def resolve(self) -> VehicleSetup:
        """The vehicle's parameters, the controller's model and gains (needs RotorPy)."""
        return resolve_vehicle(
            self.vehicle, self.overrides or None, self.controller_overrides or None
        )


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


def substeps(dt: float, sim_rate_hz: float | None) -> int:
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


def wind_source(wind: object, aero: bool) -> Any:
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


class SampleStep:
    """One sample of flight: ``k`` controller and integrator steps with the setpoint held.

    Made by :func:`rig` for every flight (:func:`fly_rotorpy`, the linearisation and the
    sample-by-sample stepper).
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


class Rig:
    """A RotorPy vehicle ready to fly: its set-up, engine and sample step (:func:`rig`)."""

    def __init__(self, setup: VehicleSetup, traj: HeldSetpointTrajectory, engine, step):
        self.setup, self.traj, self.engine, self.step = setup, traj, engine, step

    def initial_state(self, start: NDArray[np.float64]) -> list[float]:
        """At rest at ``start``, level, no wind, rotors at hover speed (RotorPy's layout:
        position, velocity, attitude [x, y, z, w], body rates, wind, rotor speeds)."""
        return (
            [*start.tolist(), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
            + [0.0] * 6
            + (self.setup.hover_speeds.tolist())
        )

    def fly(self, setpoint: NDArray[np.float64], start: NDArray[np.float64]):
        """The flight loop: ``(states (M, 16 + n), saturated (N,), failure)``.

        ``M = N`` unless the flight failed (``failure = (status, message, t)``, ``M`` the
        samples before it).
        """
        N = setpoint.shape[0]
        states = np.empty((N, 16 + self.setup.hover_speeds.size))
        saturated = np.zeros(N, dtype=bool)
        s = self.initial_state(start)
        rows = setpoint.tolist()
        for i in range(N):
            states[i] = s
            if i == N - 1:
                break
            s, saturated[i], failure = self.step(s, i, i, rows[i])
            if failure is not None:
                return states[: i + 1], saturated, failure
        return states, saturated, None


def rig(
    spec: RotorPySpec,
    setpoint: NDArray[np.float64],
    dt: float,
    *,
    rng: np.random.Generator | None = None,
    max_error: float | None = MAX_ERROR,
    setup: VehicleSetup | None = None,
) -> Rig:
    """The one set-up of a RotorPy flight: the vehicle resolved, its engine, the sample step.

    ``setup``: the vehicle already resolved (``spec.resolve()``), else resolved here.

    Raises
    ------
    InputError
        Bad vehicle, override, wind, rate or rng (with motor noise and no rng).
    OptionalDependencyError
        RotorPy is not installed.
    """
    import_rotorpy()
    setup = spec.resolve() if setup is None else setup
    aero = bool(spec.aero)
    wind_obj = wind_source(spec.wind, aero)
    k = substeps(dt, spec.sim_rate_hz)
    max_err = math.inf if max_error is None else positive("max_error", max_error)
    noise = float(setup.params.get("motor_noise_std", 0.0))
    if rng is not None and not isinstance(rng, np.random.Generator):
        raise InputError("rng", "a numpy.random.Generator or None", rng)
    if noise > 0 and rng is None:
        raise InputError("rng", "a numpy.random.Generator (motor_noise_std > 0)", None)
    traj = HeldSetpointTrajectory(setpoint, dt, spec.feedforward)
    engine = FastEngine if spec.engine == "fast" else RotorPyEngine
    eng = engine(setup, traj, aero)
    w_min = float(setup.params["rotor_speed_min"])
    w_max = float(setup.params["rotor_speed_max"])
    step = SampleStep(eng, k, dt / k, wind_obj, w_min, w_max, noise, rng, max_err)
    return Rig(setup, traj, eng, step)


def fly_rotorpy(
    setpoint: ArrayLike,
    dt: float,
    vehicle: str | RotorPySpec = "crazyflie",
    *,
    start: ArrayLike | None = None,
    rng: np.random.Generator | None = None,
    max_error: float | None = MAX_ERROR,
    **spec: Any,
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
        A RotorPy parameter set (``"crazyflie"``, ...) or a whole :class:`RotorPySpec`.
    start
        (3,) start position (m); the vehicle starts at rest, level, with hover rotor
        speeds. Default ``setpoint[0]``.
    rng
        Generator for rotor speed noise; needed only if the vehicle's
        ``motor_noise_std`` > 0 (added after each simulation step, as RotorPy does).
    max_error
        Distance (m) from the held setpoint beyond which the flight stops as
        diverged (RotorPy's fly-away limit, 20 m); None: no limit.
    **spec
        With a parameter-set name: the other fields of :class:`RotorPySpec`
        (``overrides``, ``controller_overrides``, ``feedforward``, ``wind``, ``aero``,
        ``sim_rate_hz``, ``engine``).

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
    spec = _spec(vehicle, spec)
    p0 = sp[0].copy() if start is None else _array("start", start, (3,), "a (3,) position (m)")
    flight = rig(spec, sp, dt, rng=rng, max_error=max_error)
    N = sp.shape[0]
    tic = time.perf_counter()
    states, saturated, failure = flight.fly(sp, p0)
    wall = time.perf_counter() - tic
    n_ok = states.shape[0]
    if failure is None:
        status = "ok"
        n_sat = int(saturated.sum())
        message = f"flew {N} samples ({(N - 1) * dt:g} s)" + (
            f"; rotor commands saturated in {n_sat} of them" if n_sat else ""
        )
    else:
        status = failure[0]
        message = (
            f"{failure[1]} at t = {failure[2]:.4g} s; kept the {n_ok} samples before it (of {N})"
        )
    setup, k = flight.setup, flight.step.k
    return RotorPyFlight(
        t=np.arange(n_ok) * dt,
        pos=states[:, 0:3].copy(),
        vel=states[:, 3:6].copy(),
        setpoint=sp[:n_ok].copy(),
        dt=dt,
        vehicle=setup.name,
        attitude=states[:, 6:10].copy(),
        thrust=float(setup.params["k_eta"]) * np.sum(states[:, 16:] ** 2, axis=1),
        saturated=saturated[:n_ok],
        status=status,
        message=message,
        sim_rate_hz=k / dt,
        feedforward=spec.feedforward,
        aero=bool(spec.aero),
        gains=setup.gains(),
        params=setup.params,
        engine=spec.engine,
        wall_time=wall,
    )


def _spec(vehicle: str | RotorPySpec, fields: dict[str, Any]) -> RotorPySpec:
    """``vehicle`` as a :class:`RotorPySpec` (a name plus the other fields, or a spec)."""
    if isinstance(vehicle, RotorPySpec):
        if fields:
            raise InputError("vehicle", "a RotorPySpec or a name with options, not both", fields)
        return vehicle
    known = set(RotorPySpec.__dataclass_fields__) - {"vehicle"}
    for key in fields:
        if key not in known:
            raise TypeError(f"fly_rotorpy() got an unexpected keyword argument {key!r}")
    fields = {
        k: ({} if v is None else v) if k.endswith("overrides") else v for k, v in fields.items()
    }
    return RotorPySpec(vehicle, **fields)


@dataclass(frozen=True, eq=False)
class RotorPyFlight:
    """One RotorPy flight sampled at pmol's sample times.

    All series have the same length ``M``: ``M = N`` (the setpoint length) when
    ``status == "ok"``, fewer when the flight was stopped (samples after the
    failure are dropped, never filled with NaN).

    Attributes
    ----------
    t
        (M,) sample times ``i dt`` (s).
    pos, vel
        (M, 3) position (m) and velocity (m/s), world frame ENU, at ``t``.
    setpoint
        (M, 3) absolute position setpoint (m), sample ``i`` held over ``[t_i, t_i + dt)``.
    dt
        Sample period (s).
    vehicle
        RotorPy parameter set flown.
    attitude
        (M, 4) attitude quaternion ``[x, y, z, w]`` (body to world), as RotorPy.
    thrust
        (M,) collective rotor thrust ``k_eta sum(w_i^2)`` (N).
    saturated
        (M,) True where some rotor command was clipped to its speed limits during
        ``[t_i, t_i + dt)``: the linear model does not hold there.
    status
        ``"ok"``, ``"crashed"`` (flipped over) or ``"diverged"`` (non-finite state or
        command, speed above :data:`MAX_SPEED`, body rate
        above :data:`MAX_BODY_RATE` or farther than
        ``max_error`` from the setpoint).
    message
        What happened, in words.
    sim_rate_hz
        Rate (Hz) of the controller and the integrator.
    feedforward
        ``"none"`` or ``"derivatives"``.
    aero
        Whether RotorPy's aerodynamic wrenches were on.
    gains
        SE3 gains flown (``kp_pos``, ``kd_pos``, ``kp_att``, ``kd_att``).
    params
        Physical parameters of the flown vehicle (RotorPy ``quad_params`` layout).
    engine
        ``"fast"`` or ``"rotorpy"``.
    wall_time
        Wall-clock time the simulation took (s).
    """

    t: NDArray[np.float64]
    pos: NDArray[np.float64]
    vel: NDArray[np.float64]
    setpoint: NDArray[np.float64]
    dt: float
    vehicle: str
    attitude: NDArray[np.float64]
    thrust: NDArray[np.float64]
    saturated: NDArray[np.bool_]
    status: str
    message: str
    sim_rate_hz: float
    feedforward: str
    aero: bool
    gains: dict[str, Any] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict, repr=False)
    engine: str = "fast"
    wall_time: float = 0.0

    @property
    def ok(self) -> bool:
        """True when the whole flight was simulated (``status`` says what else happened)."""
        return self.status == "ok"

    @property
    def warnings(self) -> tuple[str, ...]:
        """Samples where a rotor command was clipped (the linear model does not hold)."""
        n = int(np.count_nonzero(self.saturated))
        if not n:
            return ()
        return (
            f"rotor speed commands clipped on {n} of {self.t.size} samples: the linear model "
            "does not hold there",
        )

    def plot(self) -> Any:
        """Setpoint and position per axis (a figure that cannot be drawn shows why)."""
        series = {"setpoint": self.setpoint, "position": self.pos}
        return safe_figure(
            lambda: series_figure(self.t, series, title=f"RotorPy {self.vehicle}: {self.message}"),
            "the figure of the RotorPy flight",
        )

    def raise_for_status(self) -> RotorPyFlight:
        """Return ``self`` if ok, else raise :class:`~pmol.errors.ModelError` with the message."""
        if not self.ok:
            raise ModelError(f"RotorPy flight of {self.vehicle!r} {self.status}: {self.message}")
        return self

    def to_frame(self) -> Any:
        """A pandas DataFrame indexed by ``t`` (needs the ``frame`` extra)."""
        try:
            import pandas as pd
        except ImportError as exc:
            raise OptionalDependencyError("pandas", "frame", "RotorPyFlight.to_frame") from exc
        cols: dict[str, Any] = {}
        for name, arr in (("", self.pos), ("v", self.vel), ("sp_", self.setpoint)):
            for k, ax in enumerate(AXES):
                cols[f"{name}{ax}"] = arr[:, k]
        for k, c in enumerate(("qx", "qy", "qz", "qw")):
            cols[c] = self.attitude[:, k]
        cols["thrust"] = self.thrust
        cols["saturated"] = self.saturated
        return pd.DataFrame(cols, index=pd.Index(self.t, name="t"))
