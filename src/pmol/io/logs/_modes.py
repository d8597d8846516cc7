"""Flight modes of PX4 and ArduCopter, and which axes each closes by position.

The axes are used only where a log does not say it directly (PX4 logs without
``vehicle_control_mode``, ArduPilot logs, MAVLink telemetry), and are stated in
the import report. "Position-controlled" means the autopilot's position loop
tracks a position target on that axis; a mode in which the pilot's sticks
command attitude or climb rate directly does not count.
"""

from __future__ import annotations

#: PX4 ``vehicle_status.nav_state`` (msg/VehicleStatus.msg).
PX4_NAV_STATES: dict[int, str] = {
    0: "MANUAL",
    1: "ALTCTL",
    2: "POSCTL",
    3: "MISSION",
    4: "LOITER",
    5: "RTL",
    6: "POSITION_SLOW",
    7: "AUTO_RTGS",
    8: "AUTO_LANDENGFAIL",
    9: "AUTO_LANDGPSFAIL",
    10: "ACRO",
    12: "DESCEND",
    13: "TERMINATION",
    14: "OFFBOARD",
    15: "STAB",
    16: "RATTITUDE",
    17: "TAKEOFF",
    18: "LAND",
    19: "FOLLOW_TARGET",
    20: "PRECLAND",
    21: "ORBIT",
    22: "VTOL_TAKEOFF",
    **{23 + k: f"EXTERNAL{k + 1}" for k in range(8)},
}

#: Axes each nav_state closes by position, when ``vehicle_control_mode`` is not
#: logged. OFFBOARD depends on what the offboard side sent (NaN setpoints mark
#: the rest); 6 is POSITION_SLOW in PX4 >= 1.14 (AUTO_RCRECOVER before: no).
PX4_NAV_STATE_AXES: dict[int, str] = {
    1: "z",
    2: "xyz",
    3: "xyz",
    4: "xyz",
    5: "xyz",
    6: "xyz",
    14: "xyz",
    17: "xyz",
    18: "xyz",
    19: "xyz",
    20: "xyz",
    21: "xyz",
    22: "xyz",
}

#: ArduCopter mode numbers (``MODE.Mode``/``ModeNum``, ``HEARTBEAT.custom_mode``).
ARDUCOPTER_MODES: dict[int, str] = {
    0: "STABILIZE",
    1: "ACRO",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    7: "CIRCLE",
    9: "LAND",
    11: "DRIFT",
    13: "SPORT",
    14: "FLIP",
    15: "AUTOTUNE",
    16: "POSHOLD",
    17: "BRAKE",
    18: "THROW",
    19: "AVOID_ADSB",
    20: "GUIDED_NOGPS",
    21: "SMART_RTL",
    22: "FLOWHOLD",
    23: "FOLLOW",
    24: "ZIGZAG",
    25: "SYSTEMID",
    26: "AUTOROTATE",
    27: "AUTO_RTL",
    28: "TURTLE",
}

#: Axes each ArduCopter mode closes by position. ALT_HOLD, SPORT, DRIFT,
#: AUTOTUNE, FLOWHOLD hold altitude only; POSHOLD mixes the pilot's lean angles
#: into the horizontal loop while the sticks move, so only z counts there.
ARDUCOPTER_MODE_AXES: dict[int, str] = {
    2: "z",
    3: "xyz",
    4: "xyz",
    5: "xyz",
    6: "xyz",
    7: "xyz",
    9: "xyz",
    11: "z",
    13: "z",
    15: "z",
    16: "z",
    17: "xyz",
    19: "xyz",
    21: "xyz",
    22: "z",
    23: "xyz",
    24: "xyz",
    27: "xyz",
}

#: PX4 main modes (``custom_mode >> 16 & 0xff``) and AUTO sub modes (``>> 24``),
#: for MAVLink ``HEARTBEAT.custom_mode``: name, axes.
_PX4_MAIN = {
    1: ("MANUAL", ""),
    2: ("ALTCTL", "z"),
    3: ("POSCTL", "xyz"),
    5: ("ACRO", ""),
    6: ("OFFBOARD", "xyz"),
    7: ("STAB", ""),
    8: ("RATTITUDE", ""),
}
_PX4_AUTO = {
    1: ("READY", "xyz"),
    2: ("TAKEOFF", "xyz"),
    3: ("LOITER", "xyz"),
    4: ("MISSION", "xyz"),
    5: ("RTL", "xyz"),
    6: ("LAND", "xyz"),
    8: ("FOLLOW_TARGET", "xyz"),
    9: ("PRECLAND", "xyz"),
    10: ("VTOL_TAKEOFF", "xyz"),
}


def px4_custom_mode(custom_mode: int) -> tuple[str, str]:
    """Name and position-controlled axes of a PX4 ``HEARTBEAT.custom_mode``."""
    main = (int(custom_mode) >> 16) & 0xFF
    sub = (int(custom_mode) >> 24) & 0xFF
    if main == 4:
        name, axes = _PX4_AUTO.get(sub, (f"AUTO.{sub}", ""))
        return name, axes
    return _PX4_MAIN.get(main, (f"MAIN{main}", ""))


def axes_mask(axes: str) -> tuple[bool, bool, bool]:
    """``"xz"`` -> ``(True, False, True)``."""
    return ("x" in axes, "y" in axes, "z" in axes)
