"""What a PX4 vehicle was doing, per sample: flight mode, arming, position control, ground.

:func:`flight_states` reads ``vehicle_status`` (``nav_state``: the record's mode;
``arming_state``), ``vehicle_control_mode`` (which axes the position loop closed;
from the nav_state, with a warning, when the log lacks it) and
``vehicle_land_detected`` (ground contact), and marks the samples that are not
"the position loop tracking a position setpoint" in the drop masks
(:class:`pmol.io.segments.Drop`).
"""

from __future__ import annotations

import numpy as np

from pmol.io.modes import PX4_NAV_STATE_AXES, PX4_NAV_STATES, axes_mask
from pmol.io.report import mode_spans
from pmol.io.resample import state_at
from pmol.io.segments import Drop
from pmol.io.ulog_file import find_topic, topic_field, topic_times

__all__ = ["flight_states"]


def flight_states(ulog, start_us, t, drop, name, warns) -> tuple[np.ndarray, tuple, str]:
    """Apply arming, land detector and control-mode drops; return (mode per sample, spans)."""
    vs = find_topic(ulog, "vehicle_status")
    nav = topic_field(vs, "nav_state")
    if nav is None:
        warns.append("no vehicle_status.nav_state: flight modes unknown, no sample kept")
        drop |= int(Drop.NOT_POSITION_MODE)
        return np.full(t.size, -1, dtype=np.int64), (), "unknown"
    tv = topic_times(vs.data, start_us)
    mode = state_at(tv, nav.astype(np.int64), t, -1).astype(np.int64)
    modes = mode_spans(tv, nav.astype(np.int64), PX4_NAV_STATES, float(t[0]), float(t[-1]))
    arming = topic_field(vs, "arming_state")
    if arming is not None:
        armed = state_at(tv, (arming == 2).astype(np.int8), t, 0).astype(bool)
        drop[~armed] |= int(Drop.DISARMED)
    else:
        warns.append("no vehicle_status.arming_state: arming not checked")

    vcm = find_topic(ulog, "vehicle_control_mode")
    xy, z = (
        topic_field(vcm, "flag_control_position_enabled"),
        topic_field(vcm, "flag_control_altitude_enabled"),
    )
    if xy is not None and z is not None:
        tc = topic_times(vcm.data, start_us)
        on = np.column_stack(
            [
                state_at(tc, xy.astype(np.int8), t, 0),
                state_at(tc, xy.astype(np.int8), t, 0),
                state_at(tc, z.astype(np.int8), t, 0),
            ]
        ).astype(bool)
        how = (
            "vehicle_control_mode.flag_control_position_enabled (x, y), "
            "flag_control_altitude_enabled (z)"
        )
    else:
        missing = (
            "vehicle_control_mode"
            if vcm is None
            else "vehicle_control_mode.flag_control_position_enabled/altitude_enabled"
        )
        warns.append(
            f"no {missing} in the log: position-controlled axes taken from nav_state "
            "(POSCTL, MISSION, LOITER, RTL, OFFBOARD, TAKEOFF, LAND, ...: x, y, z; ALTCTL: z)"
        )
        table = np.array([axes_mask(PX4_NAV_STATE_AXES.get(int(m), "")) for m in range(64)])
        on = np.where((mode >= 0)[:, None], table[np.clip(mode, 0, 63)], False)
        how = "vehicle_status.nav_state (no vehicle_control_mode)"
    drop[~on] |= int(Drop.NOT_POSITION_MODE)
    drop[mode < 0] |= int(Drop.NOT_POSITION_MODE)

    ld = find_topic(ulog, "vehicle_land_detected")
    landed = topic_field(ld, "landed")
    if landed is not None:
        tl = topic_times(ld.data, start_us)
        on_ground = state_at(tl, landed.astype(np.int8), t, 1).astype(bool)
        drop[on_ground] |= int(Drop.LANDED)
    else:
        warns.append("no vehicle_land_detected.landed: ground contact not detected")
    return mode, modes, how
