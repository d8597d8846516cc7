"""Input and output: flight records and their files, flight logs, atomic writes.

Flight records
    :class:`FlightRecord` (one flight on a uniform grid: route, setpoint, position,
    shift, and per sample the flight mode and :class:`Drop` reasons), its
    :class:`Deviation`, its flying :class:`Segment` runs; :func:`read_record` /
    :func:`write_record` (CSV or Parquet; :data:`COLUMNS`, :data:`MODE_COLUMNS`,
    :data:`CSV_PREFIX`).
Flight logs (:mod:`pmol.io.logs`: one module per format)
    :func:`import_log` with :class:`ImportOptions` gives a :class:`LogImport` (the
    record and its :class:`ImportReport`; :class:`LogImportWarning`); :data:`FORMATS`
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
from pmol.io._record import (
    COLUMNS,
    CSV_PREFIX,
    MODE_COLUMNS,
    SHIFT_ATOL,
    Deviation,
    FlightRecord,
    read_record,
    write_record,
)
from pmol.io._segments import REASONS, Drop, Segment, drop_counts, find_segments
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
    "FlightRecord",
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
