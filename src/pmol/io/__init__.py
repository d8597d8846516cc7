"""Input and output: flights and their files, flight logs, shift files, atomic writes.

Flights
    :class:`Flight` (one flight on a uniform grid, simulated or recorded: route,
    setpoint, position, shift, measured positions, the model that flew it, and per
    sample the flight mode and :class:`Drop` reasons), its :class:`Deviation`, its
    flying :class:`Segment` runs; :meth:`Flight.save` / :meth:`Flight.load`, or
    :func:`write_record` / :func:`read_record` (CSV or Parquet; :data:`COLUMNS`,
    :data:`MODE_COLUMNS`, :data:`CSV_PREFIX`); :func:`load_flight` (any file: a
    flight's own, or a log of any format; :func:`is_record_file` tells them apart).
Shift files
    :func:`write_shift` (a learned shift on its route: :data:`SHIFT_COLUMNS`),
    :func:`read_shift` (:class:`ShiftFile`).
Flight logs (:mod:`pmol.io.logs`: one module per format)
    :func:`import_log` with :class:`ImportOptions` gives a :class:`LogImport` (the
    flight and its :class:`ImportReport`; :class:`LogImportWarning`); :data:`FORMATS`
    is the registry of formats, :func:`detect_format` recognises one.
The flying window (where in a log the vehicle flies; every import applies it or says
why not)
    :func:`flying_window` gives a :class:`FlyingWindow` (its span, the ground level,
    and every :class:`Cut` with its reason); :func:`window_between` is an override.
Files written whole or not at all
    :func:`atomic_path`, :func:`atomic_write_text`, :func:`atomic_write_bytes`,
    :func:`staged_directory`; :func:`check_output_file`, :func:`check_output_dir`.
"""

from pmol.io._atomic import (
    atomic_path,
    atomic_write_bytes,
    atomic_write_text,
    check_output_dir,
    check_output_file,
    staged_directory,
)
from pmol.io._load import is_record_file, load_flight
from pmol.io._record import (
    COLUMNS,
    CSV_PREFIX,
    MODE_COLUMNS,
    SHIFT_ATOL,
    Deviation,
    Flight,
    read_record,
    write_record,
)
from pmol.io._segments import REASONS, Drop, Segment, drop_counts, find_segments
from pmol.io._shift import SHIFT_COLUMNS, ShiftFile, read_shift, write_shift
from pmol.io._window import Cut, FlyingWindow, flying_window, window_between
from pmol.io.logs import (
    FORMATS,
    ImportOptions,
    ImportReport,
    LogImport,
    LogImportWarning,
    detect_format,
    import_log,
)

__all__ = [
    "Flight",
    "load_flight",
    "is_record_file",
    "write_shift",
    "SHIFT_COLUMNS",
    "ShiftFile",
    "read_shift",
    "Deviation",
    "read_record",
    "write_record",
    "COLUMNS",
    "MODE_COLUMNS",
    "CSV_PREFIX",
    "SHIFT_ATOL",
    "Drop",
    "REASONS",
    "Segment",
    "find_segments",
    "drop_counts",
    "flying_window",
    "window_between",
    "FlyingWindow",
    "Cut",
    "import_log",
    "ImportOptions",
    "LogImport",
    "ImportReport",
    "LogImportWarning",
    "FORMATS",
    "detect_format",
    "atomic_path",
    "atomic_write_text",
    "atomic_write_bytes",
    "staged_directory",
    "check_output_file",
    "check_output_dir",
]
