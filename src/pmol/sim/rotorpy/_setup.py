"""Vehicle parameter sets and SE3 gains of RotorPy, with validated overrides.

RotorPy ships its vehicles as modules ``rotorpy.vehicles.<name>_params`` holding a
``quad_params`` dict. The position gains of its SE3 controller are attributes of
:class:`rotorpy.controllers.quadrotor_control.SE3Control` (``kp_pos``, ``kd_pos``);
the attitude gains come from the parameter dict (``kp_att``, ``kd_att``). Defaults
are read from RotorPy itself, never copied here, so they follow its releases.
"""

from __future__ import annotations

import copy
import importlib
import math
import pkgutil
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError, OptionalDependencyError
from pmol.validate import did_you_mean

#: Controller gains that ``overrides`` may set (SE3Control names).
GAIN_NAMES = ("kp_pos", "kd_pos", "kp_att", "kd_att")
#: Parameters of the controller's own vehicle model that ``controller_overrides`` may set.
CONTROLLER_MODEL_NAMES = ("mass", "Ixx", "Iyy", "Izz", "k_eta")
_POSITIVE = ("mass", "Ixx", "Iyy", "Izz", "k_eta", "tau_m", "rotor_speed_max")
_NONNEGATIVE = (
    "c_Dx",
    "c_Dy",
    "c_Dz",
    "k_d",
    "k_z",
    "k_h",
    "k_flap",
    "k_m",
    "rotor_speed_min",
    "motor_noise_std",
)
#: m/s^2, the value RotorPy's Multirotor and SE3Control use
G = 9.81


def import_rotorpy() -> ModuleType:
    """Import RotorPy or raise :class:`OptionalDependencyError`."""
    try:
        import rotorpy  # noqa: F401
        import rotorpy.controllers.quadrotor_control
        import rotorpy.vehicles
        import rotorpy.vehicles.multirotor
    except ImportError as exc:
        raise OptionalDependencyError("rotorpy", "rotorpy", "flying RotorPy vehicles") from exc
    return rotorpy


def rotorpy_vehicles() -> tuple[str, ...]:
    """Names of the vehicle parameter sets shipped with the installed RotorPy.

    Returns
    -------
    tuple of str
        e.g. ``("crazyflie", "crazyfliebrushless", "hummingbird", "px4_sihsim_quadx")``
        for RotorPy 3.0.
    """
    rotorpy = import_rotorpy()
    names = [
        m.name[: -len("_params")]
        for m in pkgutil.iter_modules(rotorpy.vehicles.__path__)
        if m.name.endswith("_params")
    ]
    return tuple(sorted(names))


@dataclass(frozen=True)
class VehicleSetup:
    """A resolved vehicle: the physical parameters, the controller's model and gains.

    Attributes
    ----------
    name
        RotorPy parameter set, e.g. ``"crazyflie"``.
    params
        Physical parameters of the flown vehicle (RotorPy ``quad_params`` layout).
    ctrl_params
        Parameters the SE3 controller believes (``params`` unless
        ``controller_overrides`` changed some).
    kp_pos, kd_pos
        (3,) position P (1/s^2) and D (1/s) gains per axis.
    kp_att, kd_att
        Attitude P (1/s^2) and D (1/s) gains.
    hover_speeds
        (n_rotors,) rotor speeds (rad/s) holding the flown vehicle at rest, level.
    """

    name: str
    params: dict[str, Any]
    ctrl_params: dict[str, Any]
    kp_pos: NDArray[np.float64]
    kd_pos: NDArray[np.float64]
    kp_att: float
    kd_att: float
    hover_speeds: NDArray[np.float64]

    def gains(self) -> dict[str, Any]:
        """The SE3 gains as a plain dict (lists for the per-axis ones)."""
        return {
            "kp_pos": self.kp_pos.tolist(),
            "kd_pos": self.kd_pos.tolist(),
            "kp_att": self.kp_att,
            "kd_att": self.kd_att,
        }


def _base_params(vehicle: object) -> dict[str, Any]:
    names = rotorpy_vehicles()
    if not isinstance(vehicle, str) or vehicle not in names:
        raise InputError(
            "vehicle",
            f"one of the RotorPy parameter sets {list(names)}",
            vehicle,
            hint=did_you_mean(vehicle, names),
        )
    module = importlib.import_module(f"rotorpy.vehicles.{vehicle}_params")
    return copy.deepcopy(module.quad_params)


def _real(where: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InputError(where, "a real number", value)
    out = float(value)
    if not math.isfinite(out):
        raise InputError(where, "a finite number", value)
    return out


def _per_axis(where: str, value: object) -> NDArray[np.float64]:
    arr = np.asarray(value, dtype=float) if not isinstance(value, str) else None
    if arr is None or arr.size not in (1, 3) or arr.ndim > 1:
        raise InputError(where, "a positive number or 3 positive numbers (x, y, z)", value)
    arr = np.broadcast_to(arr.reshape(-1), (3,)).astype(float)
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise InputError(where, "positive finite gains", value)
    return arr


def _check_params(where: str, params: dict[str, Any]) -> None:
    for key in _POSITIVE:
        if key in params and not params[key] > 0:
            raise InputError(f"{where}[{key!r}]", "a positive number", params[key])
    for key in _NONNEGATIVE:
        if key in params and not params[key] >= 0:
            raise InputError(f"{where}[{key!r}]", "a non-negative number", params[key])
    if not params["rotor_speed_max"] > params["rotor_speed_min"]:
        raise InputError(
            f"{where}['rotor_speed_max']",
            f"more than rotor_speed_min = {params['rotor_speed_min']}",
            params["rotor_speed_max"],
        )


def _allocation(params: dict[str, Any]) -> NDArray[np.float64]:
    """Map from rotor thrusts to (collective thrust, body moments), as RotorPy builds it."""
    k = params["k_m"] / params["k_eta"]
    pos = [np.asarray(params["rotor_pos"][key], dtype=float) for key in params["rotor_pos"]]
    arms = np.array([np.cross(r, [0.0, 0.0, 1.0])[:2] for r in pos]).T
    dirs = np.asarray(params["rotor_directions"], dtype=float).reshape(1, -1)
    return np.vstack([np.ones((1, len(pos))), arms, k * dirs])


def hover_speeds(params: dict[str, Any]) -> NDArray[np.float64]:
    """Rotor speeds (rad/s) giving thrust ``m g`` and zero moment."""
    f = np.linalg.solve(_allocation(params), [params["mass"] * G, 0.0, 0.0, 0.0])
    if np.any(f < 0):
        raise InputError("vehicle", "a rotor layout that can hover with positive thrusts", f)
    return np.sqrt(f / params["k_eta"])


def resolve_vehicle(
    vehicle: str,
    overrides: dict[str, Any] | None = None,
    controller_overrides: dict[str, Any] | None = None,
) -> VehicleSetup:
    """Resolve a RotorPy vehicle, its overrides and the SE3 gains.

    Parameters
    ----------
    vehicle
        Name of a parameter set shipped with RotorPy (see :func:`rotorpy_vehicles`).
    overrides
        Parameter overrides of the vehicle (scalar ``quad_params`` keys, e.g.
        ``{"mass": 0.039}``; they apply to the vehicle and to the controller's
        model) and SE3 gains (``kp_pos``, ``kd_pos``: a number or 3 numbers;
        ``kp_att``, ``kd_att``: numbers).
    controller_overrides
        Overrides of the controller's model only (keys in
        :data:`CONTROLLER_MODEL_NAMES`), e.g. ``{"mass": 0.030}`` with
        ``overrides={"mass": 0.039}``: an unmodelled payload.

    Raises
    ------
    InputError
        Unknown vehicle or parameter name, a bad value, or a vehicle that cannot hover.
    """
    import_rotorpy()
    from rotorpy.controllers.quadrotor_control import SE3Control

    params = _base_params(vehicle)
    overrides = {} if overrides is None else overrides
    if not isinstance(overrides, dict):
        raise InputError("overrides", "a dict of parameter names to values", overrides)
    scalar_keys = sorted(
        k
        for k, v in params.items()
        if isinstance(v, (int, float, np.integer, np.floating)) and k != "num_rotors"
    )
    gains: dict[str, Any] = {}
    for key, value in overrides.items():
        if key in ("kp_pos", "kd_pos"):
            gains[key] = _per_axis(f"overrides[{key!r}]", value)
        elif key in ("kp_att", "kd_att"):
            v = _real(f"overrides[{key!r}]", value)
            if v <= 0:
                raise InputError(f"overrides[{key!r}]", "a positive gain", value)
            params[key] = v
        elif key in scalar_keys:
            params[key] = _real(f"overrides[{key!r}]", value)
        else:
            valid = sorted(set(scalar_keys) | set(GAIN_NAMES))
            raise InputError(
                "overrides",
                f"parameter or gain names among {valid}",
                key,
                hint=did_you_mean(key, valid) or f"{vehicle!r} has no scalar parameter {key!r}",
            )
    _check_params("overrides", params)

    ctrl = copy.deepcopy(params)
    controller_overrides = {} if controller_overrides is None else controller_overrides
    if not isinstance(controller_overrides, dict):
        raise InputError(
            "controller_overrides", "a dict of parameter names to values", controller_overrides
        )
    for key, value in controller_overrides.items():
        if key not in CONTROLLER_MODEL_NAMES:
            raise InputError(
                "controller_overrides",
                f"names among {list(CONTROLLER_MODEL_NAMES)}",
                key,
                hint=did_you_mean(key, CONTROLLER_MODEL_NAMES),
            )
        ctrl[key] = _real(f"controller_overrides[{key!r}]", value)
    _check_params("controller_overrides", ctrl)

    se3 = SE3Control(ctrl)  # RotorPy's own defaults for the gains
    kp_pos = gains.get("kp_pos", np.asarray(se3.kp_pos, dtype=float))
    kd_pos = gains.get("kd_pos", np.asarray(se3.kd_pos, dtype=float))
    speeds = hover_speeds(params)
    if np.any(speeds > params["rotor_speed_max"]):
        raise InputError(
            "overrides",
            f"a vehicle that can hover: hover needs rotor speeds {speeds.round(1).tolist()} "
            f"rad/s, above rotor_speed_max = {params['rotor_speed_max']}",
            {k: overrides[k] for k in overrides if k not in GAIN_NAMES} or None,
        )
    return VehicleSetup(
        name=vehicle,
        params=params,
        ctrl_params=ctrl,
        kp_pos=np.array(kp_pos, dtype=float),
        kd_pos=np.array(kd_pos, dtype=float),
        kp_att=float(se3.kp_att),
        kd_att=float(se3.kd_att),
        hover_speeds=speeds,
    )
