"""Flight logs of every autopilot, read into flight records: one module per format.

Entry point
    :func:`import_log` (any format; :func:`detect_format` from the first bytes, then the
    extension) with :class:`ImportOptions`; it gives a :class:`LogImport` (the record
    and its :class:`ImportReport`; problems also issued as :class:`LogImportWarning`).
The registry
    :data:`FORMATS` (name -> :class:`LogFormat`: how a format is recognised and what
    reads it). The CLI's ``--format`` choices come from it; a new format is one new
    private module here and one entry in :data:`FORMATS`.
The readers (``reader(source, options) -> LogImport``)
    :func:`import_ulog` (PX4 ULog; :data:`SETPOINT_TOPICS`, :data:`POSITION_TOPIC`,
    :func:`ned_to_enu`, :func:`ulog_intact_bytes`), :func:`import_dataflash` (ArduPilot
    DataFlash ``.bin``; :func:`dataflash_intact`), :func:`import_tlog` (MAVLink
    telemetry), :func:`import_csv` (any CSV through a column map:
    :func:`parse_column_map`, :data:`MAP_KEYS`, :data:`TIME_UNITS`,
    :data:`LENGTH_UNITS`), :func:`import_crazyflie` (Crazyflie logs: cflib's log
    variable names or NanoBench's columns, found by name: :func:`crazyflie_columns`,
    :func:`looks_like_crazyflie`), :func:`import_neuralfly` (the Neural-Fly data set's
    experiment files: :func:`looks_like_neuralfly`, :data:`NEURALFLY_FIELDS`),
    :func:`import_rosbag` (ROS
    bags without ROS: rosbag2 SQLite3/MCAP and ROS 1; :func:`list_bag` lists a bag's
    topics, :func:`read_topic` reads one, :data:`POSITION_TYPES` the message types read).
The report
    :class:`ImportReport` (streams as :class:`StreamStats`, gaps as :class:`Gap`, modes
    as :class:`ModeSpan`).

Every reader resamples its streams the same way (setpoints held, positions
interpolated, nothing across gaps) and marks why samples are dropped
(:class:`pmol.io.Drop`).
"""

from pmol.io.logs._crazyflie import (
    CrazyflieColumns,
    crazyflie_columns,
    import_crazyflie,
    looks_like_crazyflie,
)
from pmol.io.logs._csv import LENGTH_UNITS, MAP_KEYS, TIME_UNITS, import_csv, parse_column_map
from pmol.io.logs._dataflash import dataflash_intact, import_dataflash
from pmol.io.logs._formats import FORMATS, LogFormat, detect_format, import_log
from pmol.io.logs._import import (
    ImportOptions,
    ImportReport,
    LogImport,
    LogImportWarning,
    ModeSpan,
)
from pmol.io.logs._neuralfly import NEURALFLY_FIELDS, import_neuralfly, looks_like_neuralfly
from pmol.io.logs._resample import Gap, StreamStats
from pmol.io.logs._rosbag import (
    POSITION_TYPES,
    BagInfo,
    BagTopic,
    TopicInfo,
    import_rosbag,
    list_bag,
    read_topic,
)
from pmol.io.logs._tlog import import_tlog
from pmol.io.logs._ulog import (
    POSITION_TOPIC,
    SETPOINT_TOPICS,
    import_ulog,
    ned_to_enu,
    ulog_intact_bytes,
)

__all__ = [
    "import_log",
    "detect_format",
    "ImportOptions",
    "LogImport",
    "ImportReport",
    "LogImportWarning",
    "ModeSpan",
    "StreamStats",
    "Gap",
    "FORMATS",
    "LogFormat",
    "import_ulog",
    "SETPOINT_TOPICS",
    "POSITION_TOPIC",
    "ned_to_enu",
    "ulog_intact_bytes",
    "import_dataflash",
    "dataflash_intact",
    "import_tlog",
    "import_csv",
    "parse_column_map",
    "MAP_KEYS",
    "TIME_UNITS",
    "LENGTH_UNITS",
    "import_crazyflie",
    "crazyflie_columns",
    "looks_like_crazyflie",
    "import_neuralfly",
    "looks_like_neuralfly",
    "NEURALFLY_FIELDS",
    "CrazyflieColumns",
    "import_rosbag",
    "list_bag",
    "read_topic",
    "BagInfo",
    "BagTopic",
    "TopicInfo",
    "POSITION_TYPES",
]
