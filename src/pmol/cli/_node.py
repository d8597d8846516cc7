"""``pmol node learner|vehicle|keys``: live nodes on Zenoh (see the README's live section)."""

from __future__ import annotations

import argparse
import logging
import math
import sys

from pmol.cli._args import add_input, add_output, count, finite, name, nonnegative, positive
from pmol.errors import InputError

COMMAND = "node"
HELP = "Run a live node: the learner, or a vehicle (simulated, over MAVLink, or a Crazyflie)"


def _common(p: argparse.ArgumentParser) -> None:
    add_input(p, "--scenario", required=True, help="Scenario file (TOML), the same for every node")
    add_input(p, "--keys", default=None, help="Key file (TOML [keys]: name = hex secret)")
    add_input(p, "--zenoh", default=None, help="Zenoh config file (JSON5): endpoints, TLS")
    p.add_argument(
        "--endpoint",
        default="tcp/127.0.0.1:7447",
        help="Without --zenoh: the learner listens here, vehicles connect here",
    )
    p.add_argument("--fleet", type=name, default="pmol", help="The <fleet> of the key expressions")
    p.add_argument("--out", default=None, help="Directory for the record and status files")
    p.add_argument("--timeout", type=positive, default=None, help="Give up after this many s")
    p.add_argument("--quiet", action="store_true", help="No log lines on stderr")


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="role", metavar="ROLE", help="The node to run")
    sub.required = True
    _learner_arguments(sub)
    _vehicle_arguments(sub)
    kp = sub.add_parser("keys", help="Write a key file with fresh secrets for every node")
    add_input(kp, "--scenario", required=True, help="Scenario file (TOML)")
    add_output(kp, kind="file", required=True, help="Key file to write (TOML, mode 0600)")


def _learner_arguments(sub) -> None:
    lp = sub.add_parser("learner", help="Learn every vehicle's shift from the sources' samples")
    _common(lp)
    lp.add_argument(
        "--window", type=count(1), default=64, help="Reorder window per source (samples)"
    )
    lp.add_argument(
        "--handshake",
        action="store_true",
        help="Print ready on stdout once listening (for orchestration)",
    )
    lp.add_argument(
        "--stats",
        action="store_true",
        help="Print the time of every stage (receive ... publish) at the end",
    )
    part = lp.add_mutually_exclusive_group()
    part.add_argument(
        "--learners",
        default=None,
        metavar="NAMES",
        help="Serve only these learning vehicles (comma-separated, e.g. target,source3)",
    )
    part.add_argument(
        "--partition",
        default=None,
        metavar="I/N",
        help="Serve share I of N of the learning vehicles (0-based; N nodes split the fleet)",
    )
    lp.add_argument(
        "--prior",
        action="append",
        default=None,
        metavar="NAME=SHIFT.csv",
        help="Add a shift learned from NAME's previous flight to what is learned for it",
    )
    lp.add_argument(
        "--no-shed", action="store_true", help="Never shed load (a node behind then only queues)"
    )


def _vehicle_arguments(sub) -> None:
    vp = sub.add_parser("vehicle", help="Fly one vehicle of the scenario")
    _common(vp)
    vp.add_argument(
        "--name",
        type=name,
        required=True,
        help="The vehicle: target or a source's name (source0, ...)",
    )
    how = vp.add_mutually_exclusive_group()
    how.add_argument(
        "--sim",
        choices=["lti", "rotorpy"],
        default=None,
        help="Fly a simulator (lti unless --mavlink or --crazyflie)",
    )
    how.add_argument(
        "--mavlink",
        default=None,
        metavar="URL",
        help="Fly a PX4/ArduPilot autopilot, e.g. udpout:127.0.0.1:14540",
    )
    how.add_argument(
        "--crazyflie",
        type=_crazyflie_uri,
        default=None,
        metavar="URI",
        help="Fly a Crazyflie (cflib), e.g. radio://0/80/2M/E7E7E7E7E7 or udp://127.0.0.1:19850",
    )
    vp.add_argument(
        "--fast",
        action="store_true",
        help="Virtual clock: fly as fast as the messages allow (simulators only)",
    )
    vp.add_argument(
        "--start-at",
        type=_start_at,
        default=None,
        help="Unix time (s) of the target's sample 0, the same for the whole fleet; stdin: "
        "print ready once connected, then read it from stdin (default: 2 s from now)",
    )
    vp.add_argument(
        "--max-speed",
        type=positive,
        default=None,
        help="Speed limit of the commanded setpoint (m/s; default: [limits])",
    )
    vp.add_argument(
        "--max-accel",
        type=positive,
        default=None,
        help="Acceleration limit of the commanded setpoint (m/s^2; default: [limits])",
    )
    vp.add_argument(
        "--wait",
        type=positive,
        default=None,
        help="Seconds a sample waits for its shift (default: dt/2)",
    )
    vp.add_argument(
        "--linger",
        type=nonnegative,
        default=1.0,
        help="Seconds to keep answering requests after the flight",
    )
    vp.add_argument("--timing", action="store_true", help="Write <name>_timing.json in --out")
    vp.add_argument(
        "--stats", action="store_true", help="Print the time of a sample flown and of the governor"
    )
    vp.add_argument(
        "--prior",
        default=None,
        metavar="SHIFT.csv",
        help="Add the shift learned from this vehicle's previous flight of the route",
    )
    vp.add_argument(
        "--hold",
        type=nonnegative,
        default=0.05,
        help="Seconds the last safe shift is held when no shift comes (then it decays)",
    )
    vp.add_argument(
        "--decay",
        type=nonnegative,
        default=0.5,
        help="Seconds of the linear decay of a held shift to zero",
    )
    vp.add_argument(
        "--feedforward",
        choices=["route", "none"],
        default="route",
        help="MAVLink: velocity and acceleration feedforward from the route",
    )
    vp.add_argument(
        "--yaw-deg",
        type=finite,
        default=None,
        help="MAVLink: yaw setpoint (deg, ENU: 0 = east; default: hold heading); "
        "Crazyflie: yaw setpoint (deg, its frame; default 0)",
    )
    _crazyflie_arguments(vp)


def _crazyflie_arguments(vp: argparse.ArgumentParser) -> None:
    """The Crazyflie's options (``--crazyflie URI`` only; defaults of CrazyflieOptions)."""
    vp.add_argument(
        "--commander",
        choices=["low", "high"],
        default=None,
        help="Crazyflie: the low-level commander (send_position_setpoint, default) or the "
        "high-level one (go_to)",
    )
    vp.add_argument(
        "--takeoff",
        action="store_true",
        help="Crazyflie: take off and fly to the route's start (default: it must already "
        "fly within 0.3 m of it)",
    )
    vp.add_argument(
        "--max-error",
        type=positive,
        default=None,
        help="Crazyflie: emergency stop when the position is further than this from the "
        "setpoint on any axis (m; default 1)",
    )
    vp.add_argument(
        "--link-timeout",
        type=positive,
        default=None,
        help="Crazyflie: seconds without a position that count as a lost link, an "
        "emergency stop (default 0.5)",
    )
    vp.add_argument(
        "--box",
        type=_box,
        default=None,
        metavar="XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX",
        help="Crazyflie: emergency stop when the position or the setpoint leaves this box (m)",
    )


def _crazyflie_uri(text: str) -> str:
    from pmol.live import check_crazyflie_uri

    try:
        return check_crazyflie_uri(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc).partition(": ")[2]) from None


def _box(text: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    expected = "six numbers XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX (m) with each min < max"
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if (
        len(v) != 6
        or not all(math.isfinite(x) for x in v)
        or any(v[k] >= v[k + 3] for k in range(3))
    ):
        raise argparse.ArgumentTypeError(f"expected {expected}, found {text!r}")
    return tuple(v[:3]), tuple(v[3:])


def _start_at(text: str) -> float | str:
    if text == "stdin":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a Unix time (s) or stdin, found {text!r}"
        ) from None


def _logging(quiet: bool) -> None:
    """pmol's log lines on stderr (none with ``--quiet``, not even warnings); cflib's are
    not shown (its link errors are multi-line; the node says what failed in one line)."""
    if quiet:
        logging.getLogger().addHandler(logging.NullHandler())  # no last-resort printing
    else:
        logging.basicConfig(
            level=logging.WARNING, format="pmol node: %(message)s", stream=sys.stderr
        )
    logging.getLogger("cflib").setLevel(logging.CRITICAL)


def run(args: argparse.Namespace) -> int:
    from pmol.live import live_names
    from pmol.scenario import load_scenario

    sc = load_scenario(args.scenario)
    if args.role == "keys":
        from pmol.live import write_keys

        path = write_keys(args.out, live_names(sc))
        print(f"wrote {path} with keys for {', '.join(live_names(sc))}")
        return 0
    _logging(args.quiet)
    if args.role == "learner":
        return _learner(args, sc)
    return _vehicle(args, sc)


def _link(args):
    from pmol.live import NodeLink

    return NodeLink(keys=args.keys, zenoh=args.zenoh, endpoint=args.endpoint, fleet=args.fleet)


def _served(args, sc) -> tuple[str, ...] | None:
    from pmol.live import split_learners

    if args.learners is not None:
        return tuple(n.strip() for n in args.learners.split(",") if n.strip())
    if args.partition is None:
        return None
    try:
        i, n = (int(x) for x in args.partition.split("/"))
    except ValueError:
        raise InputError(
            "--partition", "I/N with whole numbers, e.g. 0/2", args.partition
        ) from None
    if not 0 <= i < n:
        raise InputError("--partition", "I/N with 0 <= I < N", args.partition)
    return split_learners(sc, n)[i]


def _priors(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        name, sep, path = item.partition("=")
        if not sep or not name or not path:
            raise InputError("--prior", "NAME=SHIFT.csv", item)
        out[name] = path
    return out


def _learner(args, sc) -> int:
    from pmol.live import LearnerOptions, NodeRun, ShedPolicy, run_learner

    options = LearnerOptions(
        window=args.window,
        learners=_served(args, sc),
        shed=ShedPolicy(enabled=not args.no_shed),
    )
    st = run_learner(
        sc,
        link=_link(args),
        run=NodeRun(out=args.out, timeout=args.timeout, handshake=args.handshake, stats=args.stats),
        options=options,
        priors=_priors(args.prior or []),
    )
    done = "done" if st["done"] else "stopped"
    shed = st["shed"]["sources"]
    print(
        f"pmol node learner: {done}; "
        + ", ".join(f"{v['vehicle']}: {v['published']} shifts" for v in st["learners"].values())
        + f"; {st['drops']['total']} messages dropped"
        + (f"; shed {len(shed)} source(s) to keep up: {', '.join(shed)}" if shed else "")
    )
    return 0 if st["done"] else 1


#: The Crazyflie's options on the command line, and their CrazyflieGuard fields.
CRAZYFLIE_FLAGS = {
    "commander": "--commander",
    "takeoff": "--takeoff",
    "max_error": "--max-error",
    "link_timeout": "--link-timeout",
    "box": "--box",
}


def _crazyflie_options(args):
    """The :class:`~pmol.live.CrazyflieOptions` of the command line (None without
    ``--crazyflie``; its options without it are refused, naming the first)."""
    given = {k: getattr(args, k) for k in CRAZYFLIE_FLAGS if getattr(args, k) not in (None, False)}
    if args.crazyflie is None:
        if given:
            k = next(iter(given))
            raise InputError(CRAZYFLIE_FLAGS[k], "--crazyflie URI (a Crazyflie option)", given[k])
        return None
    from pmol.live import CrazyflieGuard, CrazyflieOptions

    guard = {k: given[k] for k in ("max_error", "link_timeout", "box") if k in given}
    return CrazyflieOptions(
        commander=args.commander or "low",
        yaw_deg=0.0 if args.yaw_deg is None else args.yaw_deg,
        takeoff=args.takeoff,
        guard=CrazyflieGuard(**guard),
    )


def _vehicle(args, sc) -> int:
    from pmol.live import NodeRun, ShiftFallback, VehicleFlight, run_vehicle

    flight = VehicleFlight(
        sim=args.sim,
        mavlink=args.mavlink,
        mavlink_options={"feedforward": args.feedforward, "yaw_deg": args.yaw_deg},
        crazyflie=args.crazyflie,
        crazyflie_options=_crazyflie_options(args),
        fast=args.fast,
        start_at=args.start_at,
        max_speed=args.max_speed,
        max_accel=args.max_accel,
        wait=args.wait,
        fallback=ShiftFallback(hold=args.hold, decay=args.decay),
        prior=args.prior,
        timing=args.timing,
    )
    st = run_vehicle(
        sc,
        args.name,
        link=_link(args),
        run=NodeRun(out=args.out, timeout=args.timeout, linger=args.linger),
        flight=flight,
    )
    if args.stats:
        for label, key in (("fly", "fly_time_us"), ("governor", None)):
            d = st[key] if key else st.get("governor", {}).get("step_time_us", {})
            if d.get("count"):
                print(f"{label:<9} {d['count']:>9} p50 {d['p50']:.1f} us, p99 {d['p99']:.1f} us")
    stop = st.get("crazyflie", {}).get("emergency_stop")
    print(
        f"pmol node vehicle {args.name}: flew {st['flown']} of {st['samples']} samples; "
        f"{st['shifts_applied']} shifts applied, {st['flown_without_shift']} samples without "
        f"(held {st['held']}, decaying {st['decayed']}, at zero {st['zeroed']}); "
        f"{st['drops']['total']} messages dropped"
        + ("" if stop is None else f"; emergency stop: {stop}")
    )
    return 0 if st["flown"] == st["samples"] else 1
