"""Live learning over Zenoh: the learner and vehicle nodes, their wire contract and tools.

The target learns while its sources fly a few samples ahead. Every node is a plain
object driven by messages and time (transport-free); the same objects run on Zenoh
(``pmol node``) and on a virtual clock (tests, benchmarks).

Nodes
    :class:`LearnerNode` (:class:`LearnerOptions`, :class:`ShedPolicy`,
    :func:`split_learners` for a fleet over several learner nodes),
    :class:`VehicleNode` (:class:`VehicleOptions`, :class:`SimIO`, :class:`VehicleIO`),
    :func:`live_names`, :func:`learner_names`, :func:`check_live_scenario`,
    :func:`robust_choices`, :func:`vehicle_route`.
Per-sample hooks
    :class:`ShiftGuard` (the guard of every shift): :class:`FlightGuard` (the physics
    guard, the node's default where a learner has a model and an envelope: a
    :class:`FlightPredictor` per vehicle, :func:`node_guard`, :func:`guard_status`,
    :data:`GUARD_LIMITS`), :class:`BoundGuard` (finite and within ``max_shift``),
    :class:`ShiftFallback` (a vehicle without shift: hold, then decay),
    :class:`PriorShift` and :func:`load_prior` (a shift from a previous flight),
    :func:`make_governor` (:class:`Governor`, :class:`TimedGovernor`).
Wire contract (version 1)
    :func:`key_expr`, :func:`parse_key`, :func:`encode`, :func:`decode`,
    :func:`decode_sample`, :func:`encode_shift`, :class:`Sample`, :class:`Shift`,
    :class:`Request`, :class:`Status`, :class:`WireError`; keys and signatures:
    :class:`KeyRing`, :class:`Signer`, :func:`load_keys`, :func:`write_keys`,
    :func:`development_keys`, :class:`SeqCounter`, :class:`ReplayWindow`;
    :class:`Sender`, :class:`Gate`, :class:`Drops`, :class:`Packet`.
Links
    :class:`ZenohTransport` (:func:`loopback_config`, :func:`load_config`,
    :func:`tls_config`), :func:`run_node`, :func:`run_learner_node`,
    :class:`VirtualBus`, :func:`virtual_fleet`, :class:`FaultPlan`, :class:`Fault`.
Running from the command line
    :func:`run_learner`, :func:`run_vehicle` (:class:`NodeLink`, :class:`NodeRun`,
    :class:`VehicleFlight`, :class:`StatusWriter`), :func:`live_demo`.
Measuring
    :class:`StageTimes` (per-stage times of a node), :class:`Histogram`,
    :func:`end_to_end`, :func:`summarize`; :class:`RecordWriter`.
Autopilots
    :class:`MavlinkIO` and its helpers; :class:`OffboardAutopilot` (a PX4-like
    offboard autopilot to test it). :class:`CrazyflieIO` (a Crazyflie over cflib:
    :class:`CrazyflieOptions`, :class:`CrazyflieGuard`, the emergency stop
    :class:`CrazyflieStopped`), :func:`fly_crazyflie`, :func:`check_crazyflie_uri`;
    :class:`CrazyflieSim` (a CRTP peer on cflib's UDP driver to test it).
"""

from pmol.live._auth import (
    MIN_KEY_BYTES,
    TAG_BYTES,
    KeyRing,
    ReplayWindow,
    SeqCounter,
    Signer,
    development_keys,
    load_keys,
    write_keys,
)
from pmol.live._autopilot_sim import OffboardAutopilot, ReceivedSetpoint
from pmol.live._bus import VirtualBus
from pmol.live._crazyflie import (
    COMMANDERS,
    POSITION_VARIABLES,
    WDT_SHUTDOWN,
    WDT_STABILIZE,
    CrazyflieError,
    CrazyflieGuard,
    CrazyflieIO,
    CrazyflieOptions,
    CrazyflieStopped,
    fly_crazyflie,
    log_period_ms,
)
from pmol.live._crazyflie_sim import LOG_TOC, PROTOCOL_VERSION, CrazyflieSim
from pmol.live._demo import LiveDemo, demo_limits, free_port, live_demo
from pmol.live._faults import FAULTS, Fault, FaultPlan
from pmol.live._fleet import VirtualFleet, virtual_fleet
from pmol.live._flight_guard import (
    GUARD_LIMITS,
    FlightGuard,
    FlightPredictor,
    guard_status,
    node_guard,
)
from pmol.live._governor import Governor, TimedGovernor, governor_kind, make_governor
from pmol.live._guard import BoundGuard, ShiftFallback, ShiftGuard
from pmol.live._latency import end_to_end, summarize
from pmol.live._launch import (
    CRAZYFLIE_SCHEMES,
    NodeLink,
    NodeRun,
    StatusWriter,
    VehicleFlight,
    check_crazyflie_uri,
    make_simulator,
    node_keys,
    run_learner,
    run_vehicle,
    write_json,
    zenoh_config,
)
from pmol.live._learner import LearnerNode
from pmol.live._link import Drops, Gate, Packet, Sender, signer_of
from pmol.live._mavlink import (
    MASK_POS,
    MASK_POS_VEL_ACC,
    PROOF_OF_LIFE,
    PX4_AUTO_LOITER,
    PX4_OFFBOARD,
    MavlinkError,
    MavlinkIO,
    enu_to_ned,
    import_mavutil,
    px4_custom_mode,
    route_derivatives,
    type_mask,
)
from pmol.live._prior import PRIOR_COLUMNS, PriorShift, load_prior
from pmol.live._recorder import RecordWriter
from pmol.live._reorder import ReorderWindow
from pmol.live._runtime import Doorbell, run_learner_node, run_node
from pmol.live._setup import (
    DEFAULT_MAX_ERROR,
    LearnerOptions,
    ShedPolicy,
    check_live_scenario,
    learner_names,
    live_names,
    robust_choices,
    split_learners,
)
from pmol.live._stats import STAGES, Histogram, StageTimes
from pmol.live._transport import (
    DEFAULT_ENDPOINT,
    ZenohTransport,
    import_zenoh,
    load_config,
    loopback_config,
    tls_config,
)
from pmol.live._vehicle import PACINGS, SimIO, VehicleIO, VehicleNode, VehicleOptions, vehicle_route
from pmol.live._wire import (
    KINDS,
    LEARNER,
    MAX_MESSAGE_BYTES,
    TARGET,
    VERSION,
    Request,
    Sample,
    SampleDecoder,
    Shift,
    ShiftEncoder,
    Status,
    WireError,
    check_name,
    decode,
    decode_sample,
    encode,
    encode_shift,
    key_expr,
    parse_key,
)

__all__ = [
    # nodes
    "LearnerNode",
    "LearnerOptions",
    "ShedPolicy",
    "split_learners",
    "VehicleNode",
    "VehicleOptions",
    "VehicleIO",
    "SimIO",
    "live_names",
    "learner_names",
    "check_live_scenario",
    "robust_choices",
    "vehicle_route",
    "DEFAULT_MAX_ERROR",
    "PACINGS",
    # per-sample hooks
    "ShiftGuard",
    "BoundGuard",
    "FlightGuard",
    "FlightPredictor",
    "node_guard",
    "guard_status",
    "GUARD_LIMITS",
    "ShiftFallback",
    "PriorShift",
    "load_prior",
    "PRIOR_COLUMNS",
    "Governor",
    "TimedGovernor",
    "make_governor",
    "governor_kind",
    # wire contract
    "VERSION",
    "MAX_MESSAGE_BYTES",
    "KINDS",
    "LEARNER",
    "TARGET",
    "WireError",
    "Sample",
    "Shift",
    "Request",
    "Status",
    "key_expr",
    "parse_key",
    "encode",
    "decode",
    "decode_sample",
    "encode_shift",
    "SampleDecoder",
    "ShiftEncoder",
    "check_name",
    "KeyRing",
    "Signer",
    "load_keys",
    "write_keys",
    "development_keys",
    "SeqCounter",
    "ReplayWindow",
    "TAG_BYTES",
    "MIN_KEY_BYTES",
    "Packet",
    "Sender",
    "Drops",
    "Gate",
    "signer_of",
    "ReorderWindow",
    # links
    "ZenohTransport",
    "DEFAULT_ENDPOINT",
    "import_zenoh",
    "loopback_config",
    "load_config",
    "tls_config",
    "run_node",
    "run_learner_node",
    "Doorbell",
    "VirtualBus",
    "VirtualFleet",
    "virtual_fleet",
    "Fault",
    "FaultPlan",
    "FAULTS",
    # command line
    "NodeLink",
    "NodeRun",
    "VehicleFlight",
    "run_learner",
    "run_vehicle",
    "node_keys",
    "zenoh_config",
    "make_simulator",
    "write_json",
    "StatusWriter",
    "LiveDemo",
    "live_demo",
    "free_port",
    "demo_limits",
    # measuring
    "StageTimes",
    "STAGES",
    "Histogram",
    "end_to_end",
    "summarize",
    "RecordWriter",
    # autopilots
    "MavlinkIO",
    "MavlinkError",
    "enu_to_ned",
    "type_mask",
    "MASK_POS",
    "MASK_POS_VEL_ACC",
    "PROOF_OF_LIFE",
    "PX4_OFFBOARD",
    "PX4_AUTO_LOITER",
    "px4_custom_mode",
    "import_mavutil",
    "route_derivatives",
    "OffboardAutopilot",
    "ReceivedSetpoint",
    "CrazyflieIO",
    "CrazyflieGuard",
    "CrazyflieOptions",
    "CrazyflieStopped",
    "CrazyflieError",
    "fly_crazyflie",
    "log_period_ms",
    "POSITION_VARIABLES",
    "WDT_STABILIZE",
    "WDT_SHUTDOWN",
    "COMMANDERS",
    "CrazyflieSim",
    "check_crazyflie_uri",
    "CRAZYFLIE_SCHEMES",
    "LOG_TOC",
    "PROTOCOL_VERSION",
]
