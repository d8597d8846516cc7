"""Neural-Fly experiment files: the CSV layout of the Neural-Fly data set (Caltech, 2022).

One file per flight, named ``<VEHICLE>_<TRAJECTORY>_<METHOD>_<CONDITION>.csv``, written
by pandas: an unnamed index column, then ``t`` (s), and vector fields as list cells
(``"[0.12, -0.40, 1.01]"``): ``p`` (position, m), ``p_d`` (desired position, m), ``v``,
``v_d``, ``q``, ``R``, ``w``, ``T_sp``, ``q_sp``, ``hover_throttle``, ``fa``, ``pwm``.

The record's setpoint is ``p_d`` (the position the controller tracks: the one a shift
moves), its position ``p``. The data set does not say which way its z axis points, and
its figure-8 (``z = 0.75 sin 2t``) is flown about the origin, so its height cannot tell:
the file's axes are taken as ENU unless ``--frame ned`` says otherwise (a shift learned
from the file is written in the same axes, so it applies to the same vehicle either way;
only the tilt check and the take-off search use the direction of gravity). The report
states the choice, and the file name's four fields when it has them.
"""

from __future__ import annotations

import os
from pathlib import Path

from pmol.io.logs._import import ImportOptions, LogImport

__all__ = ["NEURALFLY_FIELDS", "looks_like_neuralfly", "import_neuralfly"]

#: The file name's fields, in order (the data set's naming scheme).
NEURALFLY_FIELDS = ("vehicle", "trajectory", "method", "condition")
_NEEDED = ("t", "p", "p_d")


def looks_like_neuralfly(names: list[str]) -> bool:
    """Whether a header is a Neural-Fly experiment's (columns ``t``, ``p`` and ``p_d``)."""
    have = {n.strip().strip('"') for n in names}
    return all(k in have for k in _NEEDED)


def _name_fields(path: Path) -> dict[str, str]:
    parts = path.stem.split("_")
    return dict(zip(NEURALFLY_FIELDS, parts, strict=True)) if len(parts) == 4 else {}


def import_neuralfly(source: str | os.PathLike, options: ImportOptions) -> LogImport:
    """Read a Neural-Fly experiment file (module doc) into a record; the reader of
    ``--format neuralfly`` (:func:`pmol.io.import_log`).

    Parameters
    ----------
    source
        The CSV file.
    options
        :class:`~pmol.io.ImportOptions` (``frame``: the file's axes, default ENU;
        ``dt``, gaps, window, record fields; the columns are known).
    """
    from pmol.errors import InputError
    from pmol.io.logs._csv import import_table, read_header
    from pmol.io.logs._import import log_path

    path = log_path(source)
    names, _, _ = read_header(path, options.delimiter)
    if not looks_like_neuralfly(names):
        raise InputError(f"{path.name}: --format neuralfly", "columns t, p and p_d", names)
    cmap = {"t": "t"}
    for k, a in enumerate("xyz"):
        cmap[f"pos_{a}"] = f"p[{k}]"
        cmap[f"setpoint_{a}"] = f"p_d[{k}]"
    frame = str(options.frame).lower()
    notes = {
        "neuralfly": {
            **_name_fields(path),
            "position": "p (m)",
            "setpoint": "p_d, the desired position (m)",
            "frame": f"the file's axes taken as {frame.upper()} (the data set does not say; "
            "--frame ned if its z points down)",
        }
    }
    return import_table(
        path,
        cmap,
        options,
        fmt="neuralfly",
        setpoint_choice="the desired position p_d",
        time_unit="s",
        notes=notes,
    )
