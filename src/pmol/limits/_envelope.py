"""The vehicle's flight envelope: what the flight that a shift produces may ask of it.

A shifted setpoint is flyable when the **flight it produces** stays inside the vehicle's
envelope, not when the setpoint stays near the route. :class:`FlightEnvelope` holds, per
axis, in ENU:

``speed`` (m/s), ``accel`` (m/s^2, horizontal), ``accel_z`` (m/s^2, vertical)
    of the predicted flight; ``accel`` defaults to ``g tan(tilt)`` (a multirotor's
    horizontal acceleration is its tilt).
``tilt`` (deg)
    the largest tilt (the attitude limit of the controller).
``lead`` (m)
    how far the commanded setpoint may run ahead of the predicted position. A cascaded
    position controller commands a velocity ``kp (setpoint - position)`` and saturates
    it at its maximum speed: beyond ``lead = max_speed / kp`` the loop is no longer the
    linear one a model of it describes, and a shift there does not do what was
    predicted.
``shift_speed`` (m/s), ``shift_accel`` (m/s^2)
    the rate of the shift itself (no chattering: the shift changes no faster than the
    vehicle could follow it).

``None`` leaves a limit out. A flight that already exceeds a limit without the shift (a
take-off step, a route faster than the vehicle) is not refused for it: the shift may not
make it worse there (:func:`pmol.limits.envelope_bounds`).

Presets (:data:`AIRFRAMES`, :func:`airframe_envelope`) come from the vehicles' own
firmware defaults, cited per entry; a PX4 or ArduPilot log's parameters override them
where the log holds them (:func:`envelope_from_parameters`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError

__all__ = [
    "FlightEnvelope",
    "AIRFRAMES",
    "airframe_envelope",
    "envelope_from_parameters",
    "envelope_bounds",
    "envelope_of",
    "G_ACCEL",
]

#: Standard gravity (m/s^2).
G_ACCEL = 9.80665

_UNITS = {
    "speed": "m/s",
    "accel": "m/s^2",
    "accel_z": "m/s^2",
    "tilt": "deg",
    "lead": "m",
    "shift_speed": "m/s",
    "shift_accel": "m/s^2",
}


@dataclass(frozen=True)
class FlightEnvelope:
    """The vehicle's flight envelope (see the module doc); every field positive or None."""

    speed: float | None = None
    accel: float | None = None
    accel_z: float | None = None
    tilt: float | None = None
    lead: float | None = None
    shift_speed: float | None = None
    shift_accel: float | None = None
    name: str = "custom"
    source: str = ""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.name in _UNITS:
                v = getattr(self, f.name)
                if v is None:
                    continue
                try:
                    x = float(v)
                except (TypeError, ValueError):
                    raise InputError(f.name, f"a positive number in {_UNITS[f.name]} or None",
                                     v) from None  # fmt: skip
                if not (math.isfinite(x) and x > 0):
                    raise InputError(f.name, f"a positive finite number in {_UNITS[f.name]}", v)
                if f.name == "tilt" and x >= 90.0:
                    raise InputError("tilt", "a tilt below 90 deg", v)
                object.__setattr__(self, f.name, x)

    @property
    def horizontal_accel(self) -> float | None:
        """The horizontal acceleration limit (m/s^2): ``accel``, else ``g tan(tilt)``."""
        if self.accel is not None:
            return self.accel
        if self.tilt is not None:
            return G_ACCEL * math.tan(math.radians(self.tilt))
        return None

    def axis_accel(self, axis: int) -> float | None:
        """The acceleration limit of axis ``axis`` (0, 1: horizontal; 2: vertical)."""
        return self.accel_z if axis == 2 else self.horizontal_accel

    def replace(self, **changes: Any) -> FlightEnvelope:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """The envelope as a JSON-able dict (units in the keys' documentation)."""
        d = {k: getattr(self, k) for k in _UNITS}
        d["horizontal_accel"] = self.horizontal_accel
        d["name"] = self.name
        d["source"] = self.source
        return d

    def describe(self) -> str:
        """One line: the limits given, with units."""
        parts = [f"{k} {getattr(self, k):g} {u}" for k, u in _UNITS.items()
                 if getattr(self, k) is not None]  # fmt: skip
        return f"{self.name}: " + (", ".join(parts) if parts else "no limits")


def _crazyflie() -> FlightEnvelope:
    # Crazyflie 2.x stock firmware, position_controller_pid.c and platform_defaults_cf2.h:
    # PID_POS_VEL_{X,Y,Z}_MAX = 1.0 m/s with velMaxOverhead = 1.10 (the position loop's
    # velocity command saturates at 1.1 m/s), PID_POS_{X,Y,Z}_KP = 2.0 /s (so the loop
    # leaves its linear range when the setpoint leads the position by 1.1 / 2.0 = 0.55 m),
    # PID_VEL_{ROLL,PITCH}_MAX = 20 deg with rpLimitOverhead = 1.10 (22 deg).
    speed = 1.0 * 1.10
    return FlightEnvelope(
        speed=speed,
        accel_z=5.0,
        tilt=20.0 * 1.10,
        lead=speed / 2.0,
        shift_speed=speed,
        shift_accel=G_ACCEL * math.tan(math.radians(22.0)),
        name="crazyflie",
        source="Crazyflie firmware defaults (position_controller_pid.c, platform_defaults_cf2.h)",
    )


def _px4() -> FlightEnvelope:
    # PX4 multicopter position control defaults (mc_pos_control_params.c / module.yaml):
    # MPC_XY_VEL_MAX 12 m/s, MPC_Z_VEL_MAX_UP 3 m/s, MPC_ACC_HOR_MAX 5 m/s^2 (the
    # trajectory limits), MPC_TILTMAX_AIR 45 deg, MPC_XY_P 0.95 /s.
    return FlightEnvelope(
        speed=12.0,
        accel=5.0,
        accel_z=4.0,
        tilt=45.0,
        lead=12.0 / 0.95,
        shift_speed=12.0,
        shift_accel=5.0,
        name="px4",
        source="PX4 multicopter defaults (MPC_XY_VEL_MAX, MPC_ACC_HOR_MAX, MPC_TILTMAX_AIR, "
        "MPC_XY_P)",
    )


def _ardupilot() -> FlightEnvelope:
    # ArduCopter defaults: WPNAV_SPEED 10 m/s (1000 cm/s), WPNAV_ACCEL 2.5 m/s^2
    # (250 cm/s/s), ANGLE_MAX 30 deg (3000 cdeg), PSC_POSXY_P 1.0 /s.
    return FlightEnvelope(
        speed=10.0,
        accel=2.5,
        accel_z=2.5,
        tilt=30.0,
        lead=10.0,
        shift_speed=10.0,
        shift_accel=2.5,
        name="ardupilot",
        source="ArduCopter defaults (WPNAV_SPEED, WPNAV_ACCEL, ANGLE_MAX, PSC_POSXY_P)",
    )


def _generic() -> FlightEnvelope:
    # A multirotor of unknown make: a 35 deg tilt, 5 m/s, no lead limit (the position
    # loop's gain is unknown).
    return FlightEnvelope(
        speed=5.0,
        accel_z=4.0,
        tilt=35.0,
        shift_speed=5.0,
        shift_accel=G_ACCEL * math.tan(math.radians(35.0)),
        name="multirotor",
        source="pmol's defaults for a multirotor of unknown make",
    )


def _rotorpy_crazyflie() -> FlightEnvelope:
    # RotorPy's Crazyflie (rotorpy/vehicles/crazyflie_params.py: mass 0.03 kg, k_eta 2.3e-8
    # N/(rad/s)^2, rotor_speed_max 2500 rad/s, 4 rotors): thrust / weight 1.954, so the
    # tilt at which the thrust still holds the weight is acos(1 / 1.954) = 59.2 deg and the
    # vertical acceleration at most (1.954 - 1) g. Its SE3 controller saturates no velocity
    # and takes any setpoint: no lead and no setpoint rate limit.
    tw = 4 * 2.3e-8 * 2500.0**2 / (0.03 * G_ACCEL)
    return FlightEnvelope(
        accel_z=(tw - 1.0) * G_ACCEL,
        tilt=math.degrees(math.acos(1.0 / tw)),
        name="rotorpy-crazyflie",
        source="RotorPy crazyflie_params.py (thrust / weight 1.95; SE3Control: no velocity "
        "saturation)",
    )


#: The presets by airframe class.
AIRFRAMES: Mapping[str, FlightEnvelope] = {
    "crazyflie": _crazyflie(),
    "rotorpy-crazyflie": _rotorpy_crazyflie(),
    "px4": _px4(),
    "ardupilot": _ardupilot(),
    "multirotor": _generic(),
}


def airframe_envelope(name: str) -> FlightEnvelope:
    """The preset of an airframe class (:data:`AIRFRAMES`)."""
    key = str(name).lower()
    if key not in AIRFRAMES:
        raise InputError("airframe", f"one of {', '.join(AIRFRAMES)}", name)
    return AIRFRAMES[key]


# PX4 / ArduPilot parameter name -> (field, scale to SI)
_PARAMS = {
    "MPC_XY_VEL_MAX": ("speed", 1.0),
    "MPC_ACC_HOR_MAX": ("accel", 1.0),
    "MPC_TILTMAX_AIR": ("tilt", 1.0),
    "WPNAV_SPEED": ("speed", 0.01),
    "WPNAV_ACCEL": ("accel", 0.01),
    "ANGLE_MAX": ("tilt", 0.01),
}


def envelope_from_parameters(base: FlightEnvelope, params: Mapping[str, Any]) -> FlightEnvelope:
    """``base`` with the limits a log's parameters set (PX4 ``MPC_*``, ArduPilot ``WPNAV_*``,
    ``ANGLE_MAX``); the lead follows a new speed (``MPC_XY_P`` or ``PSC_POSXY_P`` if given)."""
    changes: dict[str, float] = {}
    for key, (fieldname, scale) in _PARAMS.items():
        if key in params:
            try:
                v = float(params[key]) * scale
            except (TypeError, ValueError):
                continue
            if math.isfinite(v) and v > 0:
                changes[fieldname] = v
    if not changes:
        return base
    gain = None
    for key in ("MPC_XY_P", "PSC_POSXY_P"):
        if key in params:
            try:
                gain = float(params[key])
            except (TypeError, ValueError):
                gain = None
    speed = changes.get("speed", base.speed)
    if speed is not None and gain and gain > 0:
        changes["lead"] = speed / gain
    if "speed" in changes:
        changes["shift_speed"] = changes["speed"]
    used = ", ".join(k for k in _PARAMS if k in params)
    return base.replace(**changes, source=f"{base.source}; from the log's parameters ({used})")


def envelope_bounds(limit: float, base: ArrayLike) -> NDArray[np.float64]:
    """Per-sample bound on ``|quantity|``: ``limit``, or the unshifted flight's own value
    where that already exceeds it (the shift may not make it worse there)."""
    b = np.abs(np.asarray(base, dtype=float))
    # a margin above the flown value wider than any solver's tightening of its bounds
    return np.maximum(float(limit), b * (1.0 + 1e-6) + 1e-9)


def envelope_of(spec: Any, where: str = "envelope") -> FlightEnvelope:
    """An envelope from a :class:`FlightEnvelope`, an airframe's name (:data:`AIRFRAMES`)
    or a table (a scenario's ``[envelope]``): ``airframe`` (the preset it starts from,
    default none) and any field (a number, or ``"none"`` / ``false`` to leave it out).

    Every value is checked before anything is solved: a negative, zero or NaN limit, a
    tilt of 90 deg or more, or an unknown field raises :class:`~pmol.errors.InputError`
    naming ``where`` and the field.
    """
    if isinstance(spec, FlightEnvelope):
        return spec
    if isinstance(spec, str):
        try:
            return airframe_envelope(spec)
        except InputError:
            raise InputError(where, f"one of {', '.join(AIRFRAMES)} or a table", spec) from None
    if not isinstance(spec, Mapping):
        raise InputError(where, "an airframe's name or a table of limits", spec)
    data = dict(spec)
    base = FlightEnvelope()
    if "airframe" in data:
        name = data.pop("airframe")
        if str(name).lower() not in AIRFRAMES:
            raise InputError(f"{where}.airframe", f"one of {', '.join(AIRFRAMES)}", name)
        base = AIRFRAMES[str(name).lower()]
    unknown = sorted(set(data) - set(_UNITS) - {"name", "source"})
    if unknown:
        raise InputError(f"{where}.{unknown[0]}", f"one of airframe, {', '.join(_UNITS)}",
                         data[unknown[0]])  # fmt: skip
    changes: dict[str, Any] = {}
    for key, v in data.items():
        if key in ("name", "source"):
            changes[key] = str(v)
        elif v is None or v is False or (isinstance(v, str) and v.lower() == "none"):
            changes[key] = None
        else:
            try:
                FlightEnvelope(**{key: v})
            except InputError as exc:
                raise InputError(f"{where}.{key}", f"a positive finite number in {_UNITS[key]} "
                                 "(or none)", v) from exc  # fmt: skip
            changes[key] = float(v)
    if "name" not in changes and changes:
        changes["name"] = f"{base.name} (changed: {', '.join(sorted(changes))})"
    return base.replace(**changes)
