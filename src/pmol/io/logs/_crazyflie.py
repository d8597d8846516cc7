"""Crazyflie logs: CSV files with the firmware's log variables, found by name.

Two spellings are read, in any column order:

* cflib's log variable names, ``group.name``: ``stateEstimate.x`` (the onboard
  estimator), ``ctrltarget.x`` (the setpoint the controller holds), ``locSrv.x`` (the
  external (motion-capture) position sent to the Crazyflie), ``kalman.stateX``,
  ``posCtl.targetX``; cfclient's "log to file" writes them with a ``Timestamp`` column
  (ms since the Crazyflie started, 24 bits: it wraps every 4.66 h, unwrapped here);
* the NanoBench data set's columns: ``px, py, pz`` (Vicon), ``est_stateEstimate_x``,
  ``sp_ctrltarget_x``, ``sp_ctrltarget_yaw``: ``group_name`` with any prefix ending in
  ``_``.

The position is the motion capture's when the file has it on all three axes
(``px, py, pz``, or ``locSrv.x/y/z``), else the estimator's (``stateEstimate``, then
``kalman.stateX``); the setpoint is ``ctrltarget`` (else ``posCtl.target``). The choice
is stated in the import report. The firmware's yaw setpoint ``ctrltarget.yaw`` is in
degrees (the generic commander's ``positionDecoder``; the yaw of a
``send_position_setpoint``): it is summarised in the report, and not part of the record
(which holds positions only). Times: a column named ``t``, ``time``, ``timestamp`` or
``Timestamp``; cfclient's ``Timestamp`` is in ms, others in s unless the name says
(``t_ms``, ``time_us``) or the samples are more than 2 units apart (ms then).
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = [
    "CrazyflieColumns",
    "crazyflie_columns",
    "looks_like_crazyflie",
    "import_crazyflie",
    "POSITION_SOURCES",
]

#: Position sources, in order of preference: (label, variable per axis).
POSITION_SOURCES: tuple[tuple[str, tuple[str, str, str]], ...] = (
    ("motion capture", ("px", "py", "pz")),
    ("motion capture sent to the Crazyflie (locSrv)", ("locSrv.x", "locSrv.y", "locSrv.z")),
    ("the onboard estimator (stateEstimate)", tuple(f"stateEstimate.{a}" for a in "xyz")),
    ("the onboard Kalman filter (kalman.state)", tuple(f"kalman.state{a.upper()}" for a in "XYZ")),
)
SETPOINT_SOURCES: tuple[tuple[str, tuple[str, str, str]], ...] = (
    ("the controller's target (ctrltarget)", tuple(f"ctrltarget.{a}" for a in "xyz")),
    (
        "the position controller's target (posCtl.target)",
        ("posCtl.targetX", "posCtl.targetY", "posCtl.targetZ"),
    ),
)
YAW_SETPOINT = "ctrltarget.yaw"
TIME_NAMES = ("t", "time", "timestamp", "t_s", "time_s", "t_ms", "time_ms", "t_us", "time_us")


def _canon(name: str) -> str:
    return name.strip().strip('"').strip("'").lower().replace(".", "_")


def _find(names: list[str], var: str) -> str | None:
    """The column holding log variable ``var`` (``group.name``), or None."""
    target = _canon(var)
    exact = [n for n in names if _canon(n) == target]
    if exact:
        return exact[0]
    if "_" not in target:  # a bare name (px): no prefix matching
        return None
    pref = [n for n in names if _canon(n).endswith("_" + target)]
    return pref[0] if len(pref) == 1 else None


@dataclass(frozen=True)
class CrazyflieColumns:
    """Which columns of a Crazyflie log hold what (:func:`crazyflie_columns`)."""

    map: dict[str, str]
    time_unit: str
    time_note: str
    position_source: str
    setpoint_source: str
    yaw_column: str | None
    others: dict[str, tuple[str, ...]] = field(default_factory=dict)
    wraps: bool = False

    def notes(self) -> dict:
        """What the import report states."""
        return {
            "position_source": self.position_source,
            "setpoint_source": self.setpoint_source,
            "time": self.time_note,
            "yaw_setpoint": self.yaw_column,
            "also_in_the_file": {k: list(v) for k, v in self.others.items()},
        }


def looks_like_crazyflie(names: list[str]) -> bool:
    """Whether a header holds a Crazyflie setpoint and a position (detection)."""
    has_sp = any(all(_find(names, v) for v in vs) for _, vs in SETPOINT_SOURCES)
    has_pos = any(all(_find(names, v) for v in vs) for label, vs in POSITION_SOURCES[1:])
    return has_sp and has_pos


def crazyflie_columns(names: list[str], time_values=None, where: str = "--format crazyflie"):
    """The column map of a Crazyflie log with header ``names``.

    ``time_values`` (the time column's numbers, optional) decide an unnamed unit.

    Raises
    ------
    InputError
        If the header has no time column, no setpoint or no position on all three axes.
    """
    import numpy as np

    from pmol.errors import InputError

    setpoint = next(
        (
            (label, [_find(names, v) for v in vs])
            for label, vs in SETPOINT_SOURCES
            if all(_find(names, v) for v in vs)
        ),
        None,
    )
    if setpoint is None:
        raise InputError(
            where,
            "setpoint columns ctrltarget.x/y/z (or sp_ctrltarget_x/y/z, posCtl.targetX/Y/Z)",
            names,
        )
    found = [
        (label, [_find(names, v) for v in vs])
        for label, vs in POSITION_SOURCES
        if all(_find(names, v) for v in vs)
    ]
    if not found:
        raise InputError(
            where,
            "position columns (px/py/pz, locSrv.x/y/z, stateEstimate.x/y/z or kalman.stateX/Y/Z)",
            names,
        )
    pos_label, pos_cols = found[0]
    tcol = next((n for n in names if _canon(n) in TIME_NAMES), None)
    if tcol is None:
        raise InputError(where, f"a time column (one of {', '.join(TIME_NAMES)})", names)
    canon_t = _canon(tcol)
    wraps = False
    if canon_t.endswith("_ms") or tcol.strip() == "Timestamp":
        unit = "ms"
        note = f"{tcol} in ms" + (
            " (cfclient's Crazyflie clock)" if tcol.strip() == "Timestamp" else ""
        )
        wraps = tcol.strip() == "Timestamp"
    elif canon_t.endswith("_us"):
        unit, note = "us", f"{tcol} in us"
    else:
        unit, note = "s", f"{tcol} in s"
        if time_values is not None:
            v = np.asarray(time_values, dtype=float)
            v = v[np.isfinite(v)]
            if v.size > 2 and np.median(np.abs(np.diff(v))) > 2.0:
                unit, note = (
                    "ms",
                    f"{tcol} in ms (its samples are {np.median(np.diff(v)):.0f} apart)",
                )
    cmap = {"t": tcol}
    for a, c in zip("xyz", pos_cols, strict=True):
        cmap[f"pos_{a}"] = c
    for a, c in zip("xyz", setpoint[1], strict=True):
        cmap[f"setpoint_{a}"] = c
    others = {label: tuple(cols) for label, cols in found[1:]}
    also = "".join(f"; also in the file: {k} ({', '.join(v)})" for k, v in others.items())
    return CrazyflieColumns(
        map=cmap,
        time_unit=unit,
        time_note=note,
        position_source=f"{pos_label} ({', '.join(pos_cols)})" + also,
        setpoint_source=f"{setpoint[0]} ({', '.join(setpoint[1])})",
        yaw_column=_find(names, YAW_SETPOINT),
        others=others,
        wraps=wraps,
    )


def unwrap_timestamp_ms(values):
    """cfclient's 24-bit ms ``Timestamp``, unwrapped (it restarts at 2**24 ms)."""
    import numpy as np

    v = np.asarray(values, dtype=float).copy()
    d = np.diff(v)
    jumps = np.flatnonzero(d < -(2**23))
    for k in jumps:
        v[k + 1 :] += 2**24
    return v


def import_crazyflie(source, options):
    """Read a Crazyflie log (see the module doc) into a record; the reader of
    ``--format crazyflie`` (:func:`pmol.io.import_log`).

    Parameters
    ----------
    source
        The CSV file.
    options
        :class:`~pmol.io.ImportOptions` (``delimiter``, ``dt``, gaps, window, record
        fields; the columns are found by name).
    """
    import numpy as np

    from pmol.io.logs._csv import import_table, parse_numbers, read_header, read_table
    from pmol.io.logs._import import log_path

    path = log_path(source)
    names, _, _ = read_header(path, options.delimiter)
    cols = crazyflie_columns(names, where=f"{path.name}: --format crazyflie")
    if cols.time_unit == "s":  # an unnamed unit: the samples' spacing decides
        cells, lines = read_table(path, [cols.map["t"]], options.delimiter)
        tv = parse_numbers(cells[cols.map["t"]], cols.map["t"], path, lines)
        cols = crazyflie_columns(names, time_values=tv, where=f"{path.name}: --format crazyflie")
    notes = {"crazyflie": cols.notes(), "position_source": cols.position_source}
    if cols.yaw_column is not None:
        cells, lines = read_table(path, [cols.yaw_column], options.delimiter)
        yaw = parse_numbers(cells[cols.yaw_column], cols.yaw_column, path, lines)
        if np.any(np.isfinite(yaw)):
            notes["crazyflie"]["yaw_setpoint"] = (
                f"{cols.yaw_column} in degrees (the firmware's unit), "
                f"{np.nanmin(yaw):.3g} to {np.nanmax(yaw):.3g} deg; not part of the record"
            )
    return import_table(
        path,
        cols.map,
        options,
        fmt="crazyflie",
        setpoint_choice=cols.setpoint_source,
        time_unit=cols.time_unit,
        times=unwrap_timestamp_ms if cols.wraps else None,
        notes=notes,
    )
