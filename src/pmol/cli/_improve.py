"""``pmol improve LOG... [--route ROUTE.csv] --out SHIFT.csv``: the next flight from the last.

One command for the whole flow on real flights: import the logs (any format
:func:`pmol.load_flight` reads, or flight records), learn the shift for the next route
from them (:func:`pmol.learn.learn_from_data`) and write ``SHIFT.csv`` with its report
(the same outputs as ``pmol learn`` on real records).
"""

from __future__ import annotations

import argparse
import warnings

import numpy as np

from pmol.cli._args import add_input, add_output, add_quiet
from pmol.cli._learn_data import (
    add_data_options,
    finish,
    learn_on_route,
    route_from,
)

COMMAND = "improve"
HELP = (
    "Learn the next flight's shift from the last real flight(s) of a route (any log "
    "format) and write it with a report"
)
WHERE = {"flights": "LOG", "route": "--route", "axes": "--axes"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    from pmol.io.logs import FORMATS

    add_input(p, "logs", nargs="+", metavar="LOG",
              help="The last flight(s) of the route, oldest first: logs of any format pmol "
              "imports, or flight records")  # fmt: skip
    add_input(p, "--route", default=None, metavar="ROUTE",
              help="The next route: CSV t, ref_x, ref_y, ref_z, TOML, or a flight record (its "
              "route; default: the last flight's own route)")  # fmt: skip
    add_output(p, kind="file", required=True, metavar="SHIFT.csv",
               help="CSV to write: t, ref_*, setpoint_*, shift_* (with SHIFT.json, the "
               "figure and SHIFT.html beside it)")  # fmt: skip
    p.add_argument("--format", dest="log_format", default="auto", choices=("auto", *FORMATS),
                   help="Log format (auto: detected)")  # fmt: skip
    p.add_argument("--map", default=None, metavar="KEY=COLUMN,...",
                   help="CSV logs: the column map (as pmol import --map; default: the names "
                   "found)")  # fmt: skip
    p.add_argument("--vehicle", default=None, metavar="NAME",
                   help="Vehicle name (default: the file stem)")  # fmt: skip
    add_input(p, "--model", default=None, metavar="MODEL.toml",
              help="The vehicle's identified model (pmol identify): one more candidate of "
              "the held-out validation (default: none)")  # fmt: skip
    add_data_options(p)
    p.add_argument("--fig-format", choices=("png", "svg", "pdf"), default="png",
                   help="Format of the figure written beside SHIFT.csv")  # fmt: skip
    p.add_argument("--no-figures", action="store_true", help="Write no figure")
    add_quiet(p)


def run(args: argparse.Namespace) -> int:
    from pmol.io import ImportOptions, LogImportWarning, load_flight
    from pmol.models import load_vehicle_models
    from pmol.progress import cli_progress

    progress = cli_progress(args.quiet)
    try:
        flights = []
        with warnings.catch_warnings():  # the import's warnings reach the learner's lines
            warnings.simplefilter("ignore", LogImportWarning)
            for path in args.logs:
                if progress is not None:
                    progress(f"importing {path}")
                opts = ImportOptions(columns=args.map, vehicle=args.vehicle)
                flights.append(load_flight(path, opts, format=args.log_format))
        if args.route is not None:
            route, dt_route = route_from(args.route)
        else:
            r = flights[-1].route
            route, dt_route = r[np.all(np.isfinite(r), axis=1)], flights[-1].dt
        vehicle = None
        if args.model is not None:
            models = load_vehicle_models([args.model], flights[-1].dt)
            vehicle = next(iter(models.values()))
        if progress is not None:
            progress(f"learning from {len(flights)} flight(s), {route.shape[0]} samples")
        res, shift, notes = learn_on_route(vehicle, flights, route, dt_route, args)
    finally:
        if progress is not None:
            progress.close()
    return finish(args, res, route, shift, dt_route, [str(f) for f in args.logs], notes)
