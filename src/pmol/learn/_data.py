r"""Learning from real flights: the last flights of a route make the next one better.

:func:`learn_from_data` takes one or more flights a vehicle flew (records: route,
setpoint, position, the shift it flew) and the route it flies next, and returns the
shift of the next flight's setpoint, per axis, judged on the data:

1. **Where it flew**: each flight's flying span (:func:`pmol.io.flying_window`: from the
   take-off on, the ground, a crash or an end it did not track cut, said in the warnings)
   or ``window`` (source time, s).
2. **Where the next route lies in it** (:func:`pmol.learn.align_route`): offset,
   coverage, every lap; ``offset`` overrides.
3. **What repeats** (:func:`pmol.learn.repeating_error`): the laps' and flights' errors
   combined, filtered to the band where they repeat.
4. **A light model, chosen on held-out data**: per axis the light models of
   :mod:`pmol.learn._light` (and an identified model when given) fitted on part of the
   source; each learns a shift for the held-out part from its own error, and a model fitted
   on the held-out part alone (never the one being judged) predicts the error that shift
   leaves. The candidate that predicts the lowest error is kept; where none predicts an
   improvement of at least ``min_improvement``, the axis keeps its shift and says why. An
   axis the source does not excite (a setpoint held constant) takes the model of the best
   excited axis, flagged.
5. **The shift, flyable by construction**: the constrained norm-optimal update
   ``s = s_prev + d``, ``d = argmin sum_k w_k |e_k - (G d)_k|^2 + lam |d|^2 +
   mu |d_k - d_{k-1}|^2`` from rest at the route's start, subject to the vehicle's
   :class:`~pmol.limits.FlightEnvelope` on the **predicted flight** ``y_last + G d``: its
   speed, acceleration (tilt), the setpoint's lead on it, and the shift's own speed and
   acceleration; a limit the flight already exceeds without the shift bounds the shift
   not to make it worse. The samples where the route is on the ground keep no shift; the
   take-off climb, until the vehicle first reaches its setpoint, is left out of the
   objective (``w_k = 0``: no shift chases a step). Solved by
   :func:`pmol.limits.solve_tracking_qp` (the one QP path).
6. **Refusals**: an axis whose vehicle held a steady error with a constant setpoint (its
   loop does not reach the setpoint: saturation, a bias, a fault) keeps its shift, and
   says so; a source with a crash is learned from up to it only.

Iterating: where the source flew a shift (``setpoint != route``, or ``applied``), the new
shift builds on it: ``s_next = s_prev + d``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError, OptionalDependencyError
from pmol.io import Flight
from pmol.learn._across import ACROSS_EXPLAINED
from pmol.learn._align import Alignment, align_route
from pmol.learn._choose import choose_model
from pmol.learn._flyable import AxisTarget, flyable_shift, route_parts
from pmol.learn._light import KINDS, LightModel
from pmol.learn._repeat import RepeatEstimate, repeating_error, route_fundamental
from pmol.learn._source import EXCITE_MIN, Source, excited, source_of, steady_error
from pmol.limits import AIRFRAMES, FlightEnvelope, airframe_envelope, envelope_from_parameters
from pmol.transfer import EXPLAIN_FACTOR
from pmol.validate import AXES, options_of

__all__ = ["DataOptions", "AxisLearning", "DataShift", "learn_from_data", "LAP_COVERAGE"]

#: A placement covering at least this fraction of the best one's coverage is a lap.
LAP_COVERAGE = 0.9


@dataclass(frozen=True)
class DataOptions:
    """What :func:`learn_from_data` takes besides the flights and the route.

    Attributes
    ----------
    envelope
        The vehicle's :class:`~pmol.limits.FlightEnvelope`, an airframe name
        (:data:`pmol.limits.AIRFRAMES`), or ``"auto"`` (from the log's format: a
        Crazyflie log -> ``"crazyflie"``, a PX4 ULog -> ``"px4"``, an ArduPilot log ->
        ``"ardupilot"``, else ``"multirotor"``); a preset (named or ``"auto"``) takes the
        limits the log's own parameters set (``MPC_XY_VEL_MAX``, ``MPC_ACC_HOR_MAX``,
        ``MPC_TILTMAX_AIR``, ``WPNAV_SPEED``, ``WPNAV_ACCEL``, ``ANGLE_MAX``).
    offset
        Source time minus route time (s) of the route's placement in the last flight, or
        None (found).
    window
        ``(t0, t1)`` source times (s) to learn from (None for either end), or None (the
        flying window found).
    warp
        Follow the slow drift in time between the flights (see :mod:`pmol.learn._align`).
    axes
        The axes to learn (``"xyz"``, ``"xy"``, ...); the others keep the shift flown.
    kinds
        The light models to try (:data:`pmol.learn.KINDS`).
    folds
        Held-out folds of the validation (2 or more).
    min_improvement
        Smallest predicted relative RMS reduction (0..1) for which an axis is learned.
    lam, mu
        Weights of ``|d|^2`` and of ``|d_k - d_{k-1}|^2`` (m^-2 relative to the error's
        squared sum; small: a regularisation, not a filter).
    applied
        ``(N, 3)`` the shift the last flight flew, on its grid (m), when its record does
        not hold it (``--applied``).
    solver
        The QP solver (:data:`pmol.limits.SOLVERS`).
    """

    envelope: FlightEnvelope | str = "auto"
    offset: float | None = None
    window: tuple[float | None, float | None] | None = None
    warp: bool = True
    axes: str = "xyz"
    kinds: tuple[str, ...] = KINDS
    folds: int = 2
    min_improvement: float = 0.05
    lam: float = 1e-6
    mu: float = 1e-3
    applied: Any = None
    solver: str | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.envelope, FlightEnvelope):
            name = str(self.envelope)
            if name != "auto" and name.lower() not in AIRFRAMES:
                raise InputError("envelope", f"'auto' or one of {', '.join(AIRFRAMES)}", name)
        axes = str(self.axes).lower()
        if not axes or any(a not in AXES for a in axes) or len(set(axes)) != len(axes):
            raise InputError("axes", "some of x, y, z, each once (e.g. 'xy')", self.axes)
        object.__setattr__(self, "axes", "".join(a for a in AXES if a in axes))
        kinds = tuple(self.kinds)
        bad = [k for k in kinds if k not in KINDS]
        if not kinds or bad:
            raise InputError("kinds", f"some of {', '.join(KINDS)}", ", ".join(bad) or "none")
        object.__setattr__(self, "kinds", kinds)
        if int(self.folds) != self.folds or self.folds < 2:
            raise InputError("folds", "an integer >= 2", self.folds)
        if not (0.0 <= float(self.min_improvement) < 1.0):
            raise InputError("min_improvement", "a number in [0, 1)", self.min_improvement)
        for name in ("lam", "mu"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise InputError(name, "a finite number >= 0", getattr(self, name))
        if self.offset is not None and not math.isfinite(float(self.offset)):
            raise InputError("offset", "a finite number of seconds", self.offset)


@dataclass(frozen=True)
class AxisLearning:
    """How one axis was learned.

    Attributes
    ----------
    axis
        ``"x"``, ``"y"`` or ``"z"``.
    learned
        Whether the axis got a new shift (else it keeps the source's).
    reason
        One line: what was learned, or why not.
    model
        The chosen model (:meth:`LightModel.describe`), or ``""``.
    scores
        Held-out predicted error ratio of every candidate (``{kind: ratio}``).
    fallback
        How the model was obtained when the axis is not excited (``""`` otherwise).
    repeat
        The repeating-error estimate (band, placements, repeat fraction).
    error_rms
        RMS of the source's error over the route's covered samples (m).
    predicted_rms
        RMS of the error the shift is predicted to leave (m), by a model that did not
        produce it (the held-out judge class fitted on the whole source).
    shift_max
        Largest ``|shift|`` (m).
    binding
        The envelope limits active at some sample (``{name: samples}``).
    """

    axis: str
    learned: bool
    reason: str
    model: str = ""
    scores: dict[str, float] = field(default_factory=dict)
    fallback: str = ""
    repeat: RepeatEstimate | None = None
    error_rms: float = math.nan
    predicted_rms: float = math.nan
    shift_max: float = 0.0
    binding: dict[str, int] = field(default_factory=dict)

    @property
    def predicted_ratio(self) -> float:
        """``predicted_rms / error_rms``."""
        return self.predicted_rms / self.error_rms if self.error_rms > 0 else math.nan

    def to_dict(self) -> dict[str, Any]:
        """A JSON-able summary."""
        rep = self.repeat
        return {
            "axis": self.axis,
            "learned": self.learned,
            "reason": self.reason,
            "model": self.model,
            "scores": {k: round(v, 4) for k, v in self.scores.items()},
            "fallback": self.fallback,
            "band_hz": None if rep is None else [round(v, 4) for v in rep.band_hz],
            "placements": None if rep is None else rep.placements,
            "repeat_fraction": None
            if rep is None or not math.isfinite(rep.repeat_fraction)
            else round(rep.repeat_fraction, 4),
            "error_rms_m": round(self.error_rms, 6),
            "predicted_rms_m": round(self.predicted_rms, 6),
            "predicted_ratio": round(self.predicted_ratio, 4),
            "shift_max_m": round(self.shift_max, 6),
            "binding": dict(self.binding),
        }


@dataclass(frozen=True, eq=False)
class DataShift:
    """The shift learned from real flights for the next flight of a route.

    Attributes
    ----------
    t
        ``(M,)`` route times (s).
    route
        ``(M, 3)`` the next route (m).
    shift
        ``(M, 3)`` the shift to fly (m): the setpoint is ``route + shift``.
    previous
        ``(M, 3)`` the shift the source flew, placed on the route (m; zeros if none).
    predicted_error
        ``(M, 3)`` the error the shift is predicted to leave (m, NaN where uncovered).
    source_error
        ``(M, 3)`` the source's error placed on the route (m, NaN where uncovered).
    axes
        One :class:`AxisLearning` per axis.
    alignments
        One :class:`~pmol.learn.Alignment` per source flight.
    envelope
        The :class:`~pmol.limits.FlightEnvelope` the shift keeps.
    sources
        The source flights' names.
    warnings
        What the user should know.
    """

    t: NDArray[np.float64]
    dt: float
    route: NDArray[np.float64]
    shift: NDArray[np.float64]
    previous: NDArray[np.float64]
    predicted_error: NDArray[np.float64]
    source_error: NDArray[np.float64]
    axes: tuple[AxisLearning, ...]
    alignments: tuple[Alignment, ...]
    envelope: FlightEnvelope
    sources: tuple[str, ...]
    warnings: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """Whether at least one axis was learned."""
        return any(a.learned for a in self.axes)

    @property
    def message(self) -> str:
        """One line: the axes learned and the predicted error ratio, or why none was."""
        if not self.ok:
            return "no axis learned: " + "; ".join(f"{a.axis}: {a.reason}" for a in self.axes)
        parts = [
            f"{a.axis} {a.predicted_ratio:.2f}" if a.learned else f"{a.axis} kept"
            for a in self.axes
        ]
        return "learned; predicted error / source error: " + ", ".join(parts)

    def setpoint(self) -> NDArray[np.float64]:
        """``route + shift`` (m)."""
        return self.route + self.shift

    def header(self) -> dict[str, Any]:
        """What a shift file's JSON header keeps (alignment, per-axis learning, envelope)."""
        return {
            "learner": "pmol.learn.learn_from_data",
            "sources": list(self.sources),
            "alignment": [a.to_dict() for a in self.alignments],
            "axes": [a.to_dict() for a in self.axes],
            "envelope": self.envelope.to_dict(),
            "warnings": list(self.warnings),
        }

    def to_frame(self) -> Any:
        """The route, shift, source error and predicted error as a pandas DataFrame."""
        try:
            import pandas as pd
        except ImportError as exc:
            raise OptionalDependencyError("pandas", "frame", "DataShift.to_frame") from exc
        cols: dict[str, Any] = {"t": self.t}
        for name, arr in (("ref", self.route), ("shift", self.shift),
                          ("source_error", self.source_error),
                          ("predicted_error", self.predicted_error)):  # fmt: skip
            for i, ax in enumerate(AXES):
                cols[f"{name}_{ax}"] = arr[:, i]
        return pd.DataFrame(cols)

    def plot(self) -> Any:
        """Per axis: the source's error, the error predicted with the shift, and the shift."""
        from matplotlib.figure import Figure

        fig = Figure(figsize=(9.0, 6.5), layout="constrained")
        axs = fig.subplots(3, 1, sharex=True)
        for i, ax in enumerate(axs):
            a = self.axes[i]
            ax.plot(self.t, self.source_error[:, i], lw=1.0, label="error, last flight")
            ax.plot(self.t, self.predicted_error[:, i], lw=1.0, label="error predicted")
            ax.plot(self.t, self.shift[:, i], lw=1.0, ls="--", label="shift")
            ax.set_ylabel(f"{AXES[i]} (m)")
            ax.set_title(f"{AXES[i]}: {a.reason}", fontsize=8, loc="left")
            ax.grid(alpha=0.3)
        axs[0].legend(fontsize=8, ncols=3)
        axs[-1].set_xlabel("t (s)")
        return fig


def _route_array(route: Any, dt: float) -> NDArray:
    """The route as ``(M, 3)`` positions: an array, a sampled route, or a flight (its flown
    part: the rows where its route is finite)."""
    for attr in ("ref", "route", "positions"):
        if hasattr(route, attr) and not isinstance(route, np.ndarray):
            rdt = getattr(route, "dt", None)
            if rdt is not None and abs(float(rdt) - dt) > 1e-9 * dt:
                raise InputError("route", f"a route sampled at dt = {dt:g} s (the flights')",
                                 f"dt = {rdt:g} s")  # fmt: skip
            flight = isinstance(route, Flight)
            route = getattr(route, attr)
            if flight:  # a flight's route is NaN where it was not flown: its flown part
                route = route[np.all(np.isfinite(route), axis=1)]
            break
    r = np.asarray(route, dtype=float)
    if r.ndim != 2 or r.shape[1] != 3 or r.shape[0] < 2:
        raise InputError("route", "an (M, 3) array of positions (m), M >= 2", r.shape)
    if not np.all(np.isfinite(r)):
        bad = int(np.count_nonzero(~np.all(np.isfinite(r), axis=1)))
        want = "finite positions (a flight's route: pass the flight, whose flown part is taken)"
        raise InputError("route", want, f"NaN or inf in {bad} of {r.shape[0]} rows")
    return r


def _envelope(opts: DataOptions, rec: Flight) -> FlightEnvelope:
    """The envelope the shift keeps: the one given, else an airframe's preset (named, or
    from the log's format) with the limits the log's own parameters set (PX4 ``MPC_*``,
    ArduPilot ``WPNAV_*`` / ``ANGLE_MAX``: :func:`pmol.limits.envelope_from_parameters`)."""
    env = opts.envelope
    if isinstance(env, FlightEnvelope):
        return env
    imp = (rec.meta or {}).get("import") or {}
    if str(env) != "auto":
        base = airframe_envelope(str(env))
    else:
        fmt = str(imp.get("format", "")).lower()
        base = airframe_envelope({"crazyflie": "crazyflie", "ulog": "px4", "dataflash": "ardupilot",
                                  "tlog": "ardupilot"}.get(fmt, "multirotor"))  # fmt: skip
    params = (imp.get("notes") or {}).get("parameters") or {}
    return envelope_from_parameters(base, params) if params else base


# -- the learner ------------------------------------------------------------------------------


def learn_from_data(
    vehicle: Any,
    flights: Sequence[Flight],
    *,
    route: Any = None,
    options: DataOptions | None = None,
    **fields: Any,
) -> DataShift:
    """The shift for the next flight of ``route`` from earlier real flights (module doc).

    Parameters
    ----------
    vehicle
        The vehicle that flies next: ``None`` or its name (the flights' vehicle: it
        learns from its own flights), or its identified model (a
        :class:`~pmol.models.VehicleModel`, e.g. from ``pmol identify``: one more
        candidate of the validation, per axis).
    flights
        The earlier flights (:class:`~pmol.io.Flight`), oldest first, on one grid.
    route
        ``(M, 3)`` the next route (m, on the flights' grid), a flight or a sampled route
        (its ``route`` / ``positions`` and ``dt``; a flight: the rows where its route is
        finite, the part it flew); None: the last flight's.
    options, **fields
        A :class:`DataOptions`, or its fields as keywords.

    Returns
    -------
    DataShift

    Raises
    ------
    InputError
        On bad input (naming it), or a route that lies nowhere in the last flight.
    """
    opts = options_of(DataOptions, options, fields, "learn_from_data")
    flights, r, dt = _inputs(flights, route)
    warnings: list[str] = []
    sources = [
        source_of(f, k, window=opts.window,
                  applied=opts.applied if k == len(flights) - 1 else None)
        for k, f in enumerate(flights)
    ]  # fmt: skip
    for s in sources:
        warnings.extend(s.warnings)
    alignments, placed = _place(sources, r, dt, opts, warnings)
    ctx = _context(placed, r, dt, opts, flights[-1], warnings)
    given = _given_models(vehicle, flights, dt)
    models = {}
    for i in range(3):
        if any(excited(src, i) for src, _ in ctx.group):
            chosen = choose_model(ctx.last, i, opts.kinds, given[i], dt, opts.folds)
            if chosen is not None:
                models[i] = chosen
    shift = ctx.prev.copy()
    predicted = np.full(r.shape, np.nan)
    src_err = np.full(r.shape, np.nan)
    axes_out = []
    foreign = _across_reasons(flights)
    for i in range(3):
        if AXES[i] not in opts.axes or i in foreign:
            why = foreign.get(i, "not asked (options.axes)")
            learned, d, pred, err = AxisLearning(AXES[i], False, why), None, src_err[:, i], \
                src_err[:, i]  # fmt: skip
        else:
            learned, d, pred, err = _learn_axis(ctx, i, models)
        axes_out.append(learned)
        src_err[:, i], predicted[:, i] = err, pred
        if learned.learned:
            shift[:, i] = d
    uncovered = ~np.any(np.isfinite(src_err), axis=1) & ~ctx.ground
    if uncovered.any():
        warnings.append(f"{int(uncovered.sum())} route samples ({uncovered.sum() * dt:.2f} s) lie "
                        "outside the flights: no error measured there, the shift only bridges them "
                        "within the limits")  # fmt: skip
    return DataShift(
        t=np.arange(r.shape[0]) * dt, dt=dt, route=r, shift=shift, previous=ctx.prev,
        predicted_error=predicted, source_error=src_err, axes=tuple(axes_out),
        alignments=tuple(alignments), envelope=ctx.env,
        sources=tuple(f.vehicle for f in flights), warnings=tuple(warnings),
    )  # fmt: skip


def _across_reasons(flights: list[Flight]) -> dict[int, str]:
    """Axes not to learn across vehicles (:func:`pmol.learn.flight_for`), with the reason."""
    out: dict[int, str] = {}
    for k, f in enumerate(flights):
        across = (f.meta or {}).get("across") or {}
        for i, frac in enumerate(across.get("explained") or ()):
            if frac < ACROSS_EXPLAINED and i not in out:
                out[i] = (f"across vehicles: {across.get('from')}'s identified loop explains "
                          f"{100 * max(frac, 0.0):.0f} % of its own error on {AXES[i]} "
                          f"(flights[{k}]; at least {100 * ACROSS_EXPLAINED:.0f} % needed): the "
                          "rest (an offset its controller holds, disturbances) is its own and "
                          f"need not carry over to {f.vehicle}")  # fmt: skip
    return out


def _inputs(flights: Any, route: Any) -> tuple[list[Flight], NDArray, float]:
    """The flights (checked: one grid) and the route as an ``(M, 3)`` array."""
    flights = [flights] if isinstance(flights, Flight) else list(flights)
    if not flights or not all(isinstance(f, Flight) for f in flights):
        raise InputError("flights", "one or more flights (pmol.Flight)", type(flights).__name__)
    dt = float(flights[-1].dt)
    for k, f in enumerate(flights):
        if abs(f.dt - dt) > 1e-9 * dt:
            raise InputError(f"flights[{k}].dt", f"{dt:g} s (the last flight's)", f"{f.dt:g} s")
    r = _route_array(flights[-1] if route is None else route, dt)
    return flights, r, dt


def _place(sources, r, dt, opts, warnings) -> tuple[list[Alignment], list]:
    """The route placed in every source (its laps); the last source must hold it."""
    alignments, placed = [], []
    for k, src in enumerate(sources):
        q = np.where(np.all(src.valid, axis=1)[:, None], src.record.route, np.nan)
        is_last = k == len(sources) - 1
        try:
            al = align_route(q, r, dt, offset=opts.offset if is_last else None,
                             warp=opts.warp, where="route")  # fmt: skip
        except InputError:
            if is_last:
                raise
            warnings.append(f"flights[{k}]: the route does not lie in it; not used")
            continue
        alignments.append(al)
        placed.append((src, _laps(al)))
    return alignments, placed


@dataclass
class _Context:
    """What every axis of one learning shares."""

    r: NDArray
    dt: float
    opts: DataOptions
    env: FlightEnvelope
    last: Source
    best: Any  # the last source's best placement
    group: list  # the sources (and their laps) flown with the last one's shift
    prev: NDArray
    base: NDArray
    ground: NDArray
    climb: NDArray
    f0: float


def _context(placed, r, dt, opts, last_flight, warnings) -> _Context:
    src_last, laps_last = placed[-1]
    best = max(laps_last, key=lambda p: (p.n_covered, -p.residual))
    prev = np.nan_to_num(best.take(src_last.applied), nan=0.0)
    base = best.take(src_last.record.pos)
    ground, climb = route_parts(r, dt, base)
    prev[ground] = 0.0

    def same_shift(src, laps) -> bool:
        p = max(laps, key=lambda q: (q.n_covered, -q.residual))
        flown = p.take(src.applied)
        ok = np.all(np.isfinite(flown), axis=1) & ~ground
        return bool(np.allclose(flown[ok], prev[ok], atol=1e-6))

    group = [(src, laps) for src, laps in placed[:-1] if same_shift(src, laps)]
    group.append(placed[-1])
    if len(group) < len(placed):
        warnings.append("flights that flew another shift than the last are not averaged in "
                        "(their errors are of another setpoint)")  # fmt: skip
    f0 = route_fundamental(r[~ground] if (~ground).sum() > 8 else r, dt)
    return _Context(r, dt, opts, _envelope(opts, last_flight), src_last, best, group, prev,
                    base, ground, climb, f0)  # fmt: skip


def _axis_model(models: dict, i: int) -> tuple | None:
    """``(model, scores, note, judge)`` of axis ``i``: its own, or (not excited) the best
    excited axis's, flagged; None if no axis is excited."""
    if i in models:
        model, scores, _, note, judge = models[i]
        return model, scores, note, judge
    if not models:
        return None
    j = max(models, key=lambda k: models[k][0].error_fit)
    model, _, _, _, judge = models[j]
    return model, {}, (f"not identified (its setpoint moves less than {EXCITE_MIN} m, or no "
                       f"model explains its positions): the model of {AXES[j]} is assumed"),\
        judge  # fmt: skip


def _learn_axis(ctx: _Context, i: int, models: dict):
    """Axis ``i``: its :class:`AxisLearning`, shift, predicted and source error (``(M,)``)."""
    ax, r, dt, opts = AXES[i], ctx.r, ctx.dt, ctx.opts
    errors = [p.take(src.record.route[:, i] - src.record.pos[:, i])
              for src, laps in ctx.group for p in laps]  # fmt: skip
    rep = repeating_error(errors, dt, ctx.f0)
    covered = rep.covered & ~ctx.ground
    e_raw = ctx.best.take(ctx.last.record.route[:, i] - ctx.last.record.pos[:, i])
    err = np.where(covered, e_raw, np.nan)
    e_rms = float(np.sqrt(np.nanmean(err**2))) if covered.any() else math.nan
    chosen = _axis_model(models, i)
    if chosen is None:
        return (AxisLearning(ax, False, "no axis of the source is excited: no model",
                             repeat=rep, error_rms=e_rms), None, err, err)  # fmt: skip
    model, scores, note, judge = chosen
    flown = sum(1 for _, laps in ctx.group if laps)
    ri = r[rep.covered, i] if rep.covered.any() else r[:, i]  # its take-off counts
    moves = ri.size > 1 and (
        np.std(ri) >= EXCITE_MIN or np.abs(np.diff(ri)).max() >= 5 * EXCITE_MIN
    )
    if (i not in models or not moves) and flown < 2:
        why = (f"the route does not move {ax} where it is learned from (or no model explains "
               f"its positions): its error there is the vehicle's disturbance, and one flight "
               "cannot tell whether it repeats from flight to flight (its laps share the "
               "flight's offsets and battery): learn from two flights or more")  # fmt: skip
        return (AxisLearning(ax, False, why, model.describe(), scores, note, rep, e_rms,
                             e_rms), None, err, err)  # fmt: skip
    steady = steady_error(ctx.last, i, dt)
    if steady:
        return (AxisLearning(ax, False, steady, model.describe(), scores, note, rep, e_rms,
                             e_rms), None, err, err)  # fmt: skip
    w = (covered & ~ctx.climb).astype(float)
    e_learn = np.where(covered, np.nan_to_num(rep.error), 0.0)
    bax = np.where(np.isfinite(ctx.base[:, i]), ctx.base[:, i], r[:, i] + ctx.prev[:, i])
    target = AxisTarget(e_learn, w, r[:, i], bax, ctx.prev[:, i], ctx.ground)
    d, binding = flyable_shift(
        model, target, ctx.env, i, dt, rep.band_hz[1], lam=opts.lam, solver=opts.solver
    )
    # no trusted model of a real vehicle: an update larger than EXPLAIN_FACTOR x the largest
    # error it cancels is the sign of a wrong one; scaled back to that (every limit still
    # holds: the update's quantities are affine in its scale, and the flown shift keeps them)
    peak_e = float(np.max(np.abs(e_learn[covered]), initial=0.0))
    ask = float(np.max(np.abs(d - ctx.prev[:, i]), initial=0.0))
    if ask > EXPLAIN_FACTOR * peak_e > 0.0:
        a = EXPLAIN_FACTOR * peak_e / ask
        d = ctx.prev[:, i] + a * (d - ctx.prev[:, i])
        binding[f"scaled to {a:.3f}: at most {EXPLAIN_FACTOR:g} x the largest error it "
                f"cancels ({peak_e:.3g} m)"] = 1  # fmt: skip
    pred = e_raw - judge.discrete().run((d - ctx.prev[:, i])[:, None])[:, 0]
    pred = np.where(covered, pred, np.nan)
    p_rms = float(np.sqrt(np.nanmean(pred**2))) if covered.any() else math.nan
    peak = float(np.max(np.abs(d)))
    if not (p_rms <= (1.0 - opts.min_improvement) * e_rms):
        why = (f"the flyable shift is predicted to leave {p_rms / e_rms:.2f} of the error: "
               "not worth flying")  # fmt: skip
        return (AxisLearning(ax, False, why, model.describe(), scores, note, rep, e_rms, e_rms,
                             peak, binding), None, err, err)  # fmt: skip
    reason = (
        f"learned with {model.describe()}; predicted {p_rms / e_rms:.2f} of the "
        f"error ({rep.placements} placement{'s' if rep.placements > 1 else ''})"
    )
    if binding:
        reason += "; limits binding: " + ", ".join(f"{k} ({n})" for k, n in binding.items())
    return (AxisLearning(ax, True, reason, model.describe(), scores, note, rep, e_rms, p_rms,
                         peak, binding), d, pred, err)  # fmt: skip


def _given_models(vehicle: Any, flights: list[Flight], dt: float) -> list[LightModel | None]:
    """Per axis, the identified model given as ``vehicle`` (a candidate of the validation),
    when it models the flights' own vehicle; else None."""
    from pmol.models import VehicleModel

    if not isinstance(vehicle, VehicleModel):
        return [None, None, None]
    if vehicle.name not in {f.vehicle for f in flights}:
        return [None, None, None]
    out: list[LightModel | None] = []
    for i in range(3):
        e = vehicle.entries.get((i, i)) if vehicle.entries else None
        out.append(None if e is None else LightModel.from_tf(e.num, e.den, dt))
    return out


def _laps(al: Alignment) -> list:
    best = al.best.n_covered
    return [p for p in al.placements if p.n_covered >= LAP_COVERAGE * best]
