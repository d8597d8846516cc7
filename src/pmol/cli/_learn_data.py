"""Learning from real flights on the command line: ``pmol learn`` (real records), ``improve``.

Both call :func:`pmol.learn.learn_from_data` and write the same outputs: ``SHIFT.csv``
(:func:`pmol.io.write_shift`, one row per route sample, with the learning's header lines),
``SHIFT.json`` (the same header and per-axis figures), the figure and ``SHIFT.html``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from pmol.cli._args import add_input, seconds, time_span
from pmol.errors import InputError
from pmol.io import Flight, read_shift, write_shift
from pmol.learn import DataOptions, DataShift, learn_from_data, place_shift
from pmol.limits import AIRFRAMES
from pmol.validate import AXES


def axes_arg(text: str) -> str:
    """Some of x, y, z, each once, for ``--axes``."""
    t = text.strip().lower()
    if not t or any(c not in "xyz" for c in t) or len(set(t)) != len(t):
        raise argparse.ArgumentTypeError(f"expected some of x, y, z (e.g. xy), found {text!r}")
    return t


def add_data_options(p: argparse.ArgumentParser) -> None:
    """The options of learning from real flights (``--offset``, ``--window``, ...)."""
    p.add_argument(
        "--offset",
        type=seconds,
        default=None,
        metavar="SECONDS",
        help="Where the route lies in the last flight: flight time minus route time (s; "
        "default: found from the setpoints)",
    )
    p.add_argument(
        "--window",
        type=time_span,
        default=None,
        metavar="T0:T1",
        help="The part of the flights to learn from (s, flight time; default: the flying "
        "window found by the import: not on the ground, not in the take-off step)",
    )
    add_input(
        p,
        "--applied",
        default=None,
        metavar="SHIFT.csv",
        help="The shift file the last flight flew (when its log holds only the setpoint): "
        "the next shift builds on it (default: the shift its record holds, or none)",
    )
    p.add_argument(
        "--axes",
        type=axes_arg,
        default="xyz",
        metavar="AXES",
        help="The axes to learn, e.g. xy (the others keep the shift flown)",
    )
    p.add_argument(
        "--envelope",
        choices=("auto", *sorted(AIRFRAMES)),
        default="auto",
        help="The vehicle's flight envelope the shift keeps (auto: from the log's format)",
    )


def options_from(args: argparse.Namespace, flights: list[Flight], dt: float) -> DataOptions:
    """The :class:`DataOptions` of the command's arguments."""
    applied = None
    if args.applied is not None:
        sf = read_shift(args.applied, where="--applied")
        if not np.isclose(sf.dt, dt, rtol=1e-6):
            raise InputError("--applied", f"a shift file at dt = {dt:g} s (the flight's)",
                             f"dt = {sf.dt:g} s")  # fmt: skip
        applied = place_shift(flights[-1].setpoint, sf.setpoint, sf.shift, dt,
                              where="--applied")  # fmt: skip
    return DataOptions(envelope=args.envelope, offset=args.offset, window=args.window,
                       applied=applied, axes=args.axes)  # fmt: skip


def route_from(path: str) -> tuple[np.ndarray, float]:
    """The next route of ``--route``: a route file (CSV ``t,ref_x,ref_y,ref_z`` or TOML), or
    a flight record (the route it flew, where it is known)."""
    from pmol.io import is_record_file, read_record
    from pmol.references import load_route

    if not is_record_file(path):
        return load_route(path)
    rec = read_record(path)
    keep = np.all(np.isfinite(rec.route), axis=1)
    if np.count_nonzero(keep) < 2:
        raise InputError("--route", "a record with a route (ref_x, ref_y, ref_z)", "none")
    return rec.route[keep], rec.dt


def on_grid(route: np.ndarray, dt_route: float, dt: float) -> np.ndarray:
    """``route`` (period ``dt_route``) resampled onto period ``dt`` (linear)."""
    if np.isclose(dt_route, dt, rtol=1e-9):
        return route
    t = np.arange(route.shape[0]) * dt_route
    tq = np.arange(int(np.floor(t[-1] / dt + 1e-9)) + 1) * dt
    return np.column_stack([np.interp(tq, t, route[:, i]) for i in range(3)])


def learn_on_route(
    vehicle: Any, flights: list[Flight], route: np.ndarray, dt_route: float, args: Any
) -> tuple[DataShift, np.ndarray, list[str]]:
    """Learn on the flights' grid; return the result, the shift on the route's grid, notes."""
    dt = float(flights[-1].dt)
    notes = []
    r = on_grid(route, dt_route, dt)
    if r is not route:
        notes.append(f"--route: resampled from dt = {dt_route:g} s to the flights' {dt:g} s and "
                     "the shift back")  # fmt: skip
    res = learn_from_data(vehicle, flights, route=r, options=options_from(args, flights, dt))
    shift = res.shift
    if r is not route:
        t, tq = np.arange(r.shape[0]) * dt, np.arange(route.shape[0]) * dt_route
        shift = np.column_stack([np.interp(tq, t, res.shift[:, i]) for i in range(3)])
    return res, shift, notes


def write_outputs(
    out: str, res: DataShift, route: np.ndarray, shift: np.ndarray, dt_route: float,
    files: list[str], notes: list[str], figures: bool, fig_format: str,
) -> Path:  # fmt: skip
    """``SHIFT.csv`` with its header lines, ``SHIFT.json``, the figure and the page."""
    from pmol.io import atomic_write_text
    from pmol.reports import data_learn_report, json_dumps

    path = Path(out)
    head = res.header()
    head["warnings"] = [*notes, *head["warnings"]]
    write_shift(path, shift, route, dt=dt_route, header={
        "learner": head["learner"], "sources": files,
        "alignment": head["alignment"], "axes": [
            {k: a[k] for k in ("axis", "learned", "model", "predicted_ratio", "shift_max_m")}
            for a in head["axes"]],
    })  # fmt: skip
    meta = {**head, "files": files, "dt": dt_route, "samples": int(route.shape[0]),
            "max_abs_shift_m": float(np.abs(shift).max()) if shift.size else 0.0}  # fmt: skip
    atomic_write_text(path.with_suffix(".json"), json_dumps(meta))
    if figures:
        from pmol.reports import save_figure

        try:
            save_figure(res.plot(), path.with_suffix(f".{fig_format}"))
        except Exception as exc:  # a figure never takes the result with it
            notes.append(f"the figure was not drawn: {type(exc).__name__}: {exc}")
    return data_learn_report(path).write(path.with_suffix(".html"))


def print_summary(res: DataShift, shift: np.ndarray, files: list[str], notes: list[str]) -> None:
    """What was found and learned, one line each."""
    print(f"pmol: learned from {len(files)} flight(s) ({', '.join(files)}) for the next route")
    for f, al in zip(files, res.alignments, strict=True):
        for k, p in enumerate(al.placements):
            d = p.to_dict(al.dt)
            print(f"  {f}: lap {k + 1} of {al.laps}: offset {d['offset_s']:.3f} s, covers "
                  f"{d['covered_s'][0]:.2f}-{d['covered_s'][1]:.2f} s of the route, route "
                  f"residual {d['residual']:.3g}" + (", warped" if p.warped else ""))  # fmt: skip
    for a in res.axes:
        if a.learned:
            print(f"  {a.axis}: error {a.error_rms:.4g} m -> predicted {a.predicted_rms:.4g} m "
                  f"({a.predicted_ratio:.2f}), model {a.model}, max |shift| {a.shift_max:.3g} m"
                  + (f", binding {', '.join(a.binding)}" if a.binding else ""))  # fmt: skip
        else:
            print(f"  {a.axis}: kept (no new shift): {a.reason}")
    for w in [*notes, *res.warnings]:
        print(f"warning: {w}")
    print(f"max |shift| {float(np.abs(shift).max()) if shift.size else 0.0:.4g} m on "
          f"{' '.join(AXES)}")  # fmt: skip


def finish(args: Any, res: DataShift, route: np.ndarray, shift: np.ndarray, dt_route: float,
           files: list[str], notes: list[str]) -> int:  # fmt: skip
    """Write the outputs (:func:`write_outputs`), print the summary; the exit status."""
    report = write_outputs(args.out, res, route, shift, dt_route, files, notes,
                           not args.no_figures, args.fig_format)  # fmt: skip
    print_summary(res, shift, files, notes)
    print(f"wrote {args.out} and {report}")
    return 0
