"""``pmol excite``: design an excitation route for identification and write it as CSV."""

from __future__ import annotations

import argparse

COMMAND = "excite"
HELP = "Design an excitation route (multisine or PRBS) within speed/acceleration limits; CSV."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``pmol excite``."""
    parser.add_argument("--dt", type=float, required=True, help="sample period (s)")
    parser.add_argument("--duration", type=float, required=True, help="length (s)")
    parser.add_argument(
        "--band",
        type=float,
        nargs=2,
        metavar=("F_LO", "F_HI"),
        default=(0.1, 2.0),
        help="band to excite in Hz (default 0.1 2)",
    )
    parser.add_argument(
        "--amplitude", type=float, default=0.5, help="largest deviation per axis (m, default 0.5)"
    )
    parser.add_argument(
        "--max-speed", type=float, default=2.0, help="limit on the speed norm (m/s, default 2)"
    )
    parser.add_argument(
        "--max-accel",
        type=float,
        default=4.0,
        help="limit on the acceleration norm (m/s^2, default 4)",
    )
    parser.add_argument("--kind", choices=("multisine", "prbs"), default="multisine")
    parser.add_argument(
        "--phases",
        choices=("schroeder", "random"),
        default="schroeder",
        help="multisine phases (default schroeder)",
    )
    parser.add_argument("--axes", default="xyz", help="axes to excite (default xyz)")
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the random generator (random phases, PRBS)"
    )
    parser.add_argument(
        "--out",
        required=True,
        metavar="EXCITE.csv",
        help="CSV to write: t, ref_x.., setpoint_x.. (equal)",
    )


def run(args: argparse.Namespace) -> int:
    """Design the route, write it atomically, print its properties."""
    import numpy as np

    from pmol.identification.excitation import design_excitation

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
