"""``pmol node learner|vehicle|keys``: live nodes on Zenoh (see the README's live section)."""

from __future__ import annotations

import argparse
import logging
import sys

from pmol.errors import InputError

COMMAND = "node"
HELP = "run a live node: the learner, or a vehicle (simulated or over MAVLink)"


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--scenario", required=True, help="scenario file (TOML), the same for every node"
    )
    p.add_argument("--keys", default=None, help="key file (TOML [keys]: name = hex secret)")
    p.add_argument("--zenoh", default=None, help="Zenoh config file (JSON5): endpoints, TLS")
    p.add_argument(
        "--endpoint",
        default="tcp/127.0.0.1:7447",
        help="without --zenoh: the learner listens here, vehicles connect here "
        "(default tcp/127.0.0.1:7447)",
    )
    p.add_argument("--fleet", default="pmol", help="<fleet> of the key expressions (default pmol)")
    p.add_argument("--out", default=None, help="directory for the record and status files")
    p.add_argument("--timeout", type=float, default=None, help="give up after this many seconds")
    p.add_argument("--quiet", action="store_true", help="no log lines on stderr")


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="role", metavar="ROLE")
    sub.required = True
    lp = sub.add_parser("learner", help="learn every vehicle's shift from the sources' samples")
    _common(lp)
    lp.add_argument("--window", type=int, default=64, help="reorder window per source (samples)")
    lp.add_argument(
        "--handshake",
        action="store_true",
        help="print ready on stdout once listening (for orchestration)",
    )
    vp = sub.add_parser("vehicle", help="fly one vehicle of the scenario")
    _common(vp)
    vp.add_argument("--name", required=True, help='"target" or a source\'s name (source0, ...)')
    how = vp.add_mutually_exclusive_group()
    how.add_argument(
        "--sim", choices=["lti", "rotorpy"], default=None, help="fly a simulator (default lti)"
    )
    how.add_argument(
        "--mavlink",
        default=None,
        metavar="URL",
        help="fly a PX4/ArduPilot autopilot, e.g. udpout:127.0.0.1:14540",
    )
    vp.add_argument(
        "--fast",
        action="store_true",
        help="virtual clock: fly as fast as the messages allow (simulators only)",
    )
    vp.add_argument(
        "--start-at",
        type=_start_at,
        default=None,
        help="Unix time (s) of the target's sample 0 (default: 2 s from now); "
        "give every vehicle of the fleet the same; 'stdin': print ready once connected, "
        "then read it from stdin",
    )
    vp.add_argument(
        "--max-speed",
        type=float,
        default=None,
        help="speed limit of the commanded setpoint (m/s; default [limits])",
    )
    vp.add_argument(
        "--max-accel",
        type=float,
        default=None,
        help="acceleration limit of the commanded setpoint (m/s^2; default [limits])",
    )
    vp.add_argument(
        "--wait",
        type=float,
        default=None,
        help="seconds a sample waits for its shift (default dt/2)",
    )
    vp.add_argument(
        "--linger",
        type=float,
        default=1.0,
        help="seconds to keep answering requests after the flight (default 1)",
    )
    vp.add_argument("--timing", action="store_true", help="write <name>_timing.json in --out")
    vp.add_argument(
        "--feedforward",
        choices=["route", "none"],
        default="route",
        help="MAVLink: velocity and acceleration feedforward from the route",
    )
    vp.add_argument(
        "--yaw-deg",
        type=float,
        default=None,
        help="MAVLink: yaw setpoint (deg, ENU: 0 = east); default: hold heading",
    )
    kp = sub.add_parser("keys", help="write a key file with fresh secrets for every node")
    kp.add_argument("--scenario", required=True, help="scenario file (TOML)")
    kp.add_argument("--out", required=True, help="key file to write (TOML, mode 0600)")


def _start_at(text: str) -> float | str:
    if text == "stdin":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError("a Unix time in seconds, or 'stdin'") from None


def _logging(quiet: bool) -> None:
    if not quiet:
        logging.basicConfig(
            level=logging.WARNING, format="pmol node: %(message)s", stream=sys.stderr
        )


def run(args: argparse.Namespace) -> int:
    from pmol.live.learner import live_names
    from pmol.scenario.schema import load_scenario

    sc = load_scenario(args.scenario)
    if args.role == "keys":
        from pmol.live.auth import write_keys

        path = write_keys(args.out, live_names(sc))
        print(f"wrote {path} with keys for {', '.join(live_names(sc))}")
        return 0
    _logging(args.quiet)
    if args.role == "learner":
        from pmol.live.launch import run_learner

        st = run_learner(
            sc,
            keys=args.keys,
            zenoh=args.zenoh,
            endpoint=args.endpoint,
            fleet=args.fleet,
            out=args.out,
            window=args.window,
            timeout=args.timeout,
            handshake=args.handshake,
        )
        done = "done" if st["done"] else "stopped"
        print(
            f"pmol node learner: {done}; "
            + ", ".join(f"{k}: {v['published']} shifts" for k, v in st["learners"].items())
            + f"; {st['drops']['total']} messages dropped"
        )
        return 0 if st["done"] else 1
    from pmol.live.launch import run_vehicle

    if args.fast and args.mavlink is not None:
        raise InputError("--fast", "a simulator (a real vehicle flies in real time)", "--mavlink")
    st = run_vehicle(
        sc,
        args.name,
        sim=args.sim,
        mavlink=args.mavlink,
        fast=args.fast,
        start_at=args.start_at,
        keys=args.keys,
        zenoh=args.zenoh,
        endpoint=args.endpoint,
        fleet=args.fleet,
        out=args.out,
        max_speed=args.max_speed,
        max_accel=args.max_accel,
        wait=args.wait,
        linger=args.linger,
        timeout=args.timeout,
        timing=args.timing,
        mavlink_options={"feedforward": args.feedforward, "yaw_deg": args.yaw_deg},
    )
    print(
        f"pmol node vehicle {args.name}: flew {st['flown']} of {st['samples']} samples; "
        f"{st['shifts_applied']} shifts applied, {st['flown_without_shift']} samples without; "
        f"{st['drops']['total']} messages dropped"
    )
    return 0 if st["flown"] == st["samples"] else 1
