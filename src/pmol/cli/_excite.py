"""``pmol excite``: design an excitation route for identification and write it as CSV."""

from __future__ import annotations

import argparse

from pmol.cli._args import add_output, axes, count, positive, sample_period
from pmol.identification import KINDS, PHASES

COMMAND = "excite"
HELP = "Design an excitation route (multisine or PRBS) within speed and acceleration limits"
#: library argument names -> options, for the errors the library raises
WHERE = {"band_hz": "--band"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``pmol excite``."""
    parser.add_argument("--dt", type=sample_period, required=True, help="Sample period (s)")
    parser.add_argument("--duration", type=positive, required=True, help="Length (s)")
    parser.add_argument(
        "--band",
        type=positive,
        nargs=2,
        metavar=("F_LO", "F_HI"),
        default=(0.1, 2.0),
        help="Band to excite (Hz)",
    )
    parser.add_argument(
        "--amplitude", type=positive, default=0.5, help="Largest deviation per axis (m)"
    )
    parser.add_argument(
        "--max-speed", type=positive, default=2.0, help="Limit on the speed norm (m/s)"
    )
    parser.add_argument(
        "--max-accel", type=positive, default=4.0, help="Limit on the acceleration norm (m/s^2)"
    )
    parser.add_argument(
        "--kind",
        choices=KINDS,
        default="multisine",
        help="Signal: a multisine (chosen lines, lowest crest factor) or a smoothed PRBS",
    )
    parser.add_argument(
        "--phases", choices=PHASES, default="schroeder", help="Phases of the multisine"
    )
    parser.add_argument("--axes", type=axes, default="xyz", help="Axes to excite")
    parser.add_argument(
        "--seed",
        type=count(0),
        default=0,
        help="Seed of the random generator (random phases, PRBS)",
    )
    add_output(
        parser,
        kind="file",
        required=True,
        metavar="EXCITE.csv",
        help="CSV to write: t, ref_x.., setpoint_x.. (equal)",
    )


def run(args: argparse.Namespace) -> int:
    """Design the route, write it atomically, print its properties."""
    import numpy as np

    from pmol.errors import InputError
    from pmol.identification import design_excitation

    if args.dt >= args.duration:
        raise InputError("--dt", f"a period shorter than --duration = {args.duration:g} s", args.dt)
    ex = design_excitation(
        args.dt,
        args.duration,
        kind=args.kind,
        band_hz=tuple(args.band),
        amplitude=args.amplitude,
        max_speed=args.max_speed,
        max_accel=args.max_accel,
        axes=args.axes,
        phases=args.phases,
        rng=np.random.default_rng(args.seed),
    )
    path = ex.write_csv(args.out)
    print(ex.summary())
    print(f"wrote {path}")
    return 0
