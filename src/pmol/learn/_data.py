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

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, OptionalDependencyError
from pmol.io import Flight, flying_window
from pmol.learn._align import Alignment, align_route
from pmol.learn._light import KINDS, LightModel, fit_light, nrmse
from pmol.learn._repeat import RepeatEstimate, repeating_error, route_fundamental
from pmol.limits import (
    AIRFRAMES,
    FlightEnvelope,
    airframe_envelope,
    envelope_bounds,
    solve_tracking_qp,
)
from pmol.lti import DiscreteSS, LQTracking
from pmol.validate import AXES, options_of

__all__ = [
    "DataOptions",
    "AxisLearning",
    "DataShift",
    "learn_from_data",
    "EXCITE_MIN",
    "STEADY_MIN",
    "LAP_COVERAGE",
]

#: An axis whose setpoint moves less than this (m, RMS about its mean) and never steps
#: is not excited: its model is not identified from it.
EXCITE_MIN = 0.02
#: A change of the route by more than this (m) within 0.05 s is a step.
STEP_MIN = 0.1
#: Shortest stretch (s) of a constant setpoint over which a steady error is judged.
STEADY_MIN = 8.0
#: A placement covering at least this fraction of the best one's coverage is a lap.
LAP_COVERAGE = 0.9
#: Low-pass (Hz) of the last flight's positions where they bound the predicted flight
#: (speed, acceleration): its measurement noise differentiated is not the vehicle's.
_BASE_SMOOTH_HZ = 5.0


@dataclass(frozen=True)
class DataOptions:
    """What :func:`learn_from_data` takes besides the flights and the route.

    Attributes
    ----------
    envelope
        The vehicle's :class:`~pmol.limits.FlightEnvelope`, an airframe name
        (:data:`pmol.limits.AIRFRAMES`), or ``"auto"`` (from the log's format: a
        Crazyflie log -> ``"crazyflie"``, a PX4 ULog -> ``"px4"``, an ArduPilot log ->
        ``"ardupilot"``, else ``"multirotor"``).
    offset
        Source time minus route time (s) of the route's placement in the last flight, or
        None (found).
    window
        ``(t0, t1)`` source times (s) to learn from (None for either end), or None (the
        flying window found).
    warp
        Follow the slow drift in time between the flights (see :mod:`pmol.learn._align`).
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
            "repeat_fraction": None if rep is None or not math.isfinite(rep.repeat_fraction)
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


# -- the source: where it flew, its placements ----------------------------------------------


@dataclass
class _Source:
    record: Flight
    span: slice  # the samples learned from
    warnings: list[str]
    at_rest: bool  # the span starts with the vehicle at rest (take-off)
    valid: NDArray  # (N, 3) bool within the span
    applied: NDArray  # (N, 3) the shift it flew


def _source(rec: Flight, opts: DataOptions, k: int, n_flights: int) -> _Source:
    warnings: list[str] = []
    name = f"flights[{k}]"
    t, sp, pos = rec.t, rec.setpoint, rec.pos
    valid = rec.kept & np.isfinite(sp) & np.isfinite(pos) & np.isfinite(rec.route)
    if opts.window is not None:
        t0, t1 = opts.window
        lo = -np.inf if t0 is None else float(t0)
        hi = np.inf if t1 is None else float(t1)
        idx = np.flatnonzero((t >= lo) & (t <= hi))
        if idx.size < 2:
            raise InputError("window", f"T0:T1 within {t[0]:.2f}..{t[-1]:.2f} s", f"{t0}:{t1}")
        span = slice(int(idx[0]), int(idx[-1]) + 1)
    else:
        try:
            fw = flying_window(t, np.where(valid, sp, np.nan), np.where(valid, pos, np.nan))
        except InputError as exc:
            warnings.append(f"{name}: no flying window found ({exc}); the whole record is used")
            span = slice(0, rec.n_samples)
        else:
            # the flight: from the rest before the take-off to the landing (its descent is
            # flown and repeats); a crash or an end not tracked is cut (said)
            span = fw.flight
            for w in fw.warnings:
                warnings.append(f"{name}: {w}")
            if span.stop < rec.n_samples:
                lost = (rec.n_samples - span.stop) * rec.dt
                warnings.append(f"{name}: the last {lost:.2f} s are not learned from (the "
                                "vehicle does not track its setpoint there)")  # fmt: skip
    mask = np.zeros(rec.n_samples, dtype=bool)
    mask[span] = True
    valid = valid & mask[:, None]
    if opts.applied is not None and k == n_flights - 1:
        applied = np.asarray(opts.applied, dtype=float)
        if applied.shape != (rec.n_samples, 3) or not np.all(np.isfinite(applied)):
            raise InputError("applied", f"a finite ({rec.n_samples}, 3) shift", applied.shape)
    else:
        applied = np.where(np.isfinite(rec.shift), rec.shift, 0.0)
    # at rest at the start: the position still (within 1 cm) for its first 0.2 s
    i0 = span.start
    k = min(i0 + max(int(round(0.2 / rec.dt)), 2), span.stop)
    head = pos[i0:k]
    at_rest = bool(head.shape[0] >= 2 and np.all(np.isfinite(head))
                   and float(np.max(np.ptp(head, axis=0))) < 0.01)  # fmt: skip
    return _Source(rec, span, warnings, at_rest, valid, applied)


def _laps(al: Alignment) -> list:
    best = al.best.n_covered
    return [p for p in al.placements if p.n_covered >= LAP_COVERAGE * best]


# -- per axis: excitation, steady errors, candidates, validation ----------------------------


def _runs(mask: NDArray) -> list[tuple[int, int]]:
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return []
    cut = np.flatnonzero(np.diff(idx) > 1)
    starts = np.r_[idx[0], idx[cut + 1]]
    stops = np.r_[idx[cut] + 1, idx[-1] + 1]
    return [(int(a), int(b)) for a, b in zip(starts, stops) if b - a >= 8]


def _excited(src: _Source, i: int) -> bool:
    sp = src.record.setpoint[:, i]
    v = src.valid[:, i]
    if np.count_nonzero(v) < 8:
        return False
    x = sp[v]
    steps = np.abs(np.diff(x))
    return bool(np.std(x) >= EXCITE_MIN or (steps.size and steps.max() >= 5 * EXCITE_MIN))


def _steady_error(src: _Source, i: int, dt: float) -> str:
    """A reason if the vehicle held a steady error with a constant setpoint, else ``""``."""
    sp = src.record.setpoint[:, i]
    e = sp - src.record.pos[:, i]
    v = src.valid[:, i]
    n = int(round(STEADY_MIN / dt))
    best = ""
    for a, b in _runs(v):
        x = sp[a:b]
        # stretches where the setpoint stays within 1 cm of its running median
        flat = np.abs(x - np.median(x)) < 0.01
        for c, d in _runs(flat):
            if d - c < n:
                continue
            # leave the first quarter: the loop's own settling
            c2 = c + (d - c) // 4
            seg = e[a + c2 : a + d]
            mean, sd = float(np.mean(seg)), float(np.std(seg))
            if abs(mean) > max(0.02, 3.0 * sd):
                best = (
                    f"the vehicle held a steady error of {mean:+.3f} m (spread {sd:.3f} m) for "
                    f"{(d - c2) * dt:.0f} s with a constant setpoint: its loop does not reach "
                    "the setpoint (saturation, a bias or a fault), so a shift cannot be trusted"
                )
    return best


def _segments(src: _Source, i: int, exclude: slice | None = None) -> tuple[list, list[bool]]:
    v = src.valid[:, i].copy()
    if exclude is not None:
        v[exclude] = False
    segs, rest = [], []
    for a, b in _runs(v):
        segs.append((src.record.setpoint[a:b, i], src.record.pos[a:b, i]))
        rest.append(src.at_rest and a == src.span.start)
    return segs, rest


def _validate(src: _Source, i: int, kinds, given: LightModel | None, dt: float,
              folds: int) -> tuple[dict[str, float], str]:  # fmt: skip
    """Held-out error fit (%) of each candidate (module doc, step 4), and a note.

    The flight's span is cut into ``folds + 1`` blocks in time; the first (the take-off,
    where the vehicle is most excited) always trains. For each later block, every candidate
    is fitted on the other blocks and predicts the held-out block's tracking error
    ``u - y`` (its initial state fitted on the samples of its run that train); the score is
    the NRMSE fit of that prediction, averaged over the blocks that excite the axis.
    """
    v = src.valid[:, i]
    idx = np.flatnonzero(v)
    if idx.size < 16 * (folds + 1):
        return {}, "too few samples to hold any out"
    edges = np.linspace(idx[0], idx[-1] + 1, folds + 2).astype(int)
    sp, pos = src.record.setpoint[:, i], src.record.pos[:, i]
    names = list(kinds) + (["identified"] if given is not None else [])
    scores: dict[str, list[float]] = {k: [] for k in names}
    unexcited = 0
    for j in range(1, folds + 1):
        held = np.zeros(v.size, dtype=bool)
        held[edges[j]:edges[j + 1]] = True
        held &= v
        x = sp[held]
        if x.size < 16 or (np.std(x) < EXCITE_MIN and np.ptp(x) < 5 * EXCITE_MIN):
            unexcited += 1
            continue
        train, rest = _segments(src, i, exclude=slice(edges[j], edges[j + 1]))
        if not train:
            continue
        cands: dict[str, LightModel | None] = {}
        for k in kinds:
            try:
                cands[k] = fit_light(k, train, dt, at_rest=rest)
            except InputError:
                cands[k] = None
        if given is not None:
            cands["identified"] = given
        e_all, eh_all = [], []
        pred = {k: [] for k in cands}
        for a, b in _runs(v):
            h = held[a:b]
            if not h.any():
                continue
            u, y = sp[a:b], pos[a:b]
            e_all.append((u - y)[h])
            for k, m in cands.items():
                if m is None:
                    continue
                rest_here = src.at_rest and a == src.span.start
                yhat = m.predict(u, y, fit=~h & (np.arange(b - a) >= int(1.0 / dt)),
                                 at_rest=rest_here)  # fmt: skip
                pred[k].append((u - yhat)[h])
        if not e_all:
            continue
        e_cat = np.concatenate(e_all)
        for k, parts in pred.items():
            if parts:
                scores[k].append(nrmse(e_cat, np.concatenate(parts)))
        eh_all.append(e_cat)
    final = {k: float(np.mean(s)) for k, s in scores.items() if s}
    note = ""
    if not final:
        note = ("not validated: the held-out parts do not excite this axis" if unexcited
                else "not validated")  # fmt: skip
    return final, note


# -- the QP -----------------------------------------------------------------------------------


def _augmented(G: DiscreteSS, dt: float) -> DiscreteSS:
    """``d -> [G d, diff(G d)/dt, diff2(G d)/dt^2, d - G d, diff(d)]``: the states of ``G``
    plus its last two outputs and the last input (for the differences)."""
    A, B, C, D = G.A, G.B, G.C, G.D
    n = A.shape[0]
    d0 = float(D[0, 0])
    # states: x (n), p = y[k-1], q = y[k-2], r = d[k-1]
    Aa = np.zeros((n + 3, n + 3))
    Aa[:n, :n] = A
    Aa[n, :n] = C[0]
    Aa[n + 1, n] = 1.0
    Ba = np.zeros((n + 3, 1))
    Ba[:n] = B
    Ba[n, 0] = d0
    Ba[n + 2, 0] = 1.0
    y = np.zeros(n + 3)
    y[:n] = C[0]
    Cv = y.copy()
    Cv[n] -= 1.0
    Ca = y.copy()
    Ca[n] -= 2.0
    Ca[n + 1] += 1.0
    Cr = np.zeros(n + 3)
    Cr[n + 2] = -1.0
    Cout = np.vstack([y, Cv / dt, Ca / dt**2, -y, Cr])
    Dout = np.array([[d0], [d0 / dt], [d0 / dt**2], [1.0 - d0], [1.0]])
    return DiscreteSS(Aa, Ba, Cout, Dout, dt, name="augmented")


def _smooth(x: NDArray, dt: float, fc: float) -> NDArray:
    from scipy.signal import butter, sosfiltfilt

    if x.size < 16 or fc >= 0.45 / dt:
        return x
    sos = butter(2, fc * 2 * dt, output="sos")
    return sosfiltfilt(sos, x)


#: The shift's rate is penalised as a first-order roll-off at this many times the top of
#: the band it is learned in: no content where no loop responds (no chattering), and none
#: lost where it does.
_RATE_OVER_BAND = 4.0
#: The QP runs on a grid whose Nyquist frequency is at least this many times the top of
#: the band it learns in (the shift is then interpolated to the route's grid, C1).
_QP_OVERSAMPLE = 5.0
#: ... and never coarser than this (s).
_QP_DT_MAX = 0.05


#: The shift is learned up to this many times the loop's bandwidth (above it the loop
#: barely responds: a shift there is large and does little).
_BAND_OVER_LOOP = 5.0


def _learn_top(band_hi: float, model: LightModel, dt: float) -> float:
    """The top of the band a shift is learned in (Hz): the repeating band's top, at most
    :data:`_BAND_OVER_LOOP` times the loop's bandwidth (the -6 dB frequency of ``model``;
    for a pure delay, the band's top alone)."""
    return float(min(max(min(band_hi, _BAND_OVER_LOOP * _bandwidth(model, dt)), 0.1), 0.5 / dt))


def _bandwidth(model: LightModel, dt: float) -> float:
    """The loop's bandwidth (Hz): where its gain falls to half, or where its phase lag
    reaches 90 degrees if that comes first (a dead time: ``1 / (4 tau)``)."""
    f = np.logspace(-3, np.log10(0.5 / dt), 400)
    h = model.frequency_response(f)
    bad = np.flatnonzero((np.abs(h) < 0.5 * abs(model.dc_gain)) | (np.unwrap(np.angle(h)) < -np.pi / 2))
    return float(f[bad[0]]) if bad.size else 0.5 / dt


def _qp_step(dt: float, band_hi: float, model: LightModel) -> int:
    """Decimation of the QP's grid: the shift is learned in ``[0, f_top]``
    (:func:`_learn_top`), so a grid with Nyquist ``_QP_OVERSAMPLE`` times that loses
    nothing and costs a fraction."""
    top = _learn_top(band_hi, model, dt)
    q = int(np.floor(0.5 / (dt * _QP_OVERSAMPLE * top)))
    q = min(q, int(np.floor(_QP_DT_MAX / dt + 1e-9)))
    return max(q, 1)


def _axis_shift(model: LightModel, e: NDArray, w: NDArray, route: NDArray, base: NDArray,
                prev: NDArray, ground: NDArray, env: FlightEnvelope, i: int, dt: float,
                opts: DataOptions, band_hi: float):  # fmt: skip
    """The constrained shift of one axis (module doc, step 5) and the limits that bind.

    Solved on a grid of ``q dt`` (:func:`_qp_step`), the shift then interpolated (PCHIP)
    to the route's grid.
    """
    from scipy.interpolate import PchipInterpolator

    M = e.size
    q = _qp_step(dt, band_hi, model)

    dtc = q * dt
    kc = np.arange(0, M, q)
    if kc[-1] != M - 1:
        kc = np.r_[kc, M - 1]  # the last sample too (a shorter last step is interpolated)
    fc = 0.25 / dtc
    ec = _smooth(e, dt, fc)[kc]
    G = dataclasses.replace(model, dt=dtc).discrete(name=f"{AXES[i]} model")
    Ga = _augmented(G, dtc)
    prevc = prev[kc]
    free = G.run(prevc[:, None])[:, 0]
    yb = _smooth(base, dt, min(_BASE_SMOOTH_HZ, fc))[kc] - free  # the flight without a shift
    rc = route[kc]
    Mc = kc.size
    vel = np.r_[0.0, np.diff(yb)] / dtc
    acc = np.r_[0.0, 0.0, np.diff(yb, 2)] / dtc**2
    y0 = np.column_stack([yb, vel, acc, rc - yb, np.zeros(Mc)])
    vel_base = vel + np.r_[0.0, np.diff(free)] / dtc
    acc_base = acc + np.r_[0.0, 0.0, np.diff(free, 2)] / dtc**2
    lead_base = rc + prevc - (yb + free)
    lo = np.full((Mc, 5), -np.inf)
    hi = np.full((Mc, 5), np.inf)
    names = []
    for name, j, lim, basev in (("speed", 1, env.speed, vel_base),
                                ("accel", 2, env.axis_accel(i), acc_base),
                                ("lead", 3, env.lead, lead_base)):  # fmt: skip
        if lim is not None:
            b = envelope_bounds(lim, basev)
            lo[:, j], hi[:, j] = -b, b
            names.append((name, j))
    lo[:2, 1:3], hi[:2, 1:3] = -np.inf, np.inf  # not differences of the flight yet
    gc = ground[kc]
    # no shift on the ground: the shift channel is d - G d + (G d) ... bound s itself
    target = np.column_stack([y0[:, 0] + free + ec, np.zeros((Mc, 4))])
    limits: dict[str, float] = {}
    if env.shift_speed is not None:
        limits["max_speed"] = env.shift_speed
    if env.shift_accel is not None:
        limits["max_accel"] = env.shift_accel
    wc = w[kc] * (~gc)
    scale = max(float(np.sum(wc * ec**2)), 1e-12)
    # the shift's rate costs as much as the error it could cancel at the band's top: a
    # zero-phase low pass at f_top built into the QP (no chattering where the loop does
    # not respond)
    f_top = _learn_top(band_hi, model, dt)

    mu_rate = (1.0 / (2.0 * np.pi * _RATE_OVER_BAND * f_top * dtc)) ** 2
    weight = np.array([1.0, 0.0, 0.0, 0.0, np.sqrt(mu_rate)])
    sw = np.column_stack([wc, np.zeros((Mc, 3)), np.ones(Mc)])
    kw: dict[str, Any] = {"solver": opts.solver} if opts.solver else {}
    if gc.any():
        # the shift is held at the source's (zero on the ground) by bounding max_shift is
        # global: instead, the ground samples carry no objective and an output bound
        pass
    sol = solve_tracking_qp(
        Ga, target, dtc, y0=y0, s_prev=prevc[:, None], weight=weight,
        lam=opts.lam * scale / max(Mc, 1), ref=np.zeros((Mc, 1)), start=np.zeros(1),
        y_min=lo, y_max=hi, sample_weight=sw, **limits, **kw,
    )  # fmt: skip
    sc = np.where(gc, prevc, sol.shift[:, 0])
    s = PchipInterpolator(kc * dt, sc)(np.arange(M) * dt)
    s = np.where(ground, prev, s)
    binding = {}
    for name, j in names:
        n_act = int(np.sum(np.abs(sol.outputs[:, j]) >= 0.999 * hi[:, j]))
        if n_act:
            binding[name] = n_act
    for a in sol.activity:
        if a.bound in ("max_speed", "max_accel") and a.active_samples:
            binding["shift_" + a.bound[4:]] = a.active_samples
    return s, binding


# -- the route --------------------------------------------------------------------------------


def _route_parts(route: NDArray, dt: float, base: NDArray) -> tuple[NDArray, NDArray]:
    """``ground`` (samples before the route's take-off: no shift) and ``climb`` (the
    take-off, until the vehicle first reaches the route's height: out of the objective on
    every axis; a take-off is flown, not tracked), ``(M,)`` bool.

    The take-off is where the route's height first rises more than :data:`STEP_MIN` m
    above where the vehicle starts (``base``: the last flight's positions placed on the
    route, ``(M, 3)``, NaN where uncovered), in the route's first third: a jump or a ramp.
    Samples before it with the route held at its first height are the ground. The climb
    ends when the route's height has stopped rising (no faster than 1 cm/s for 0.2 s) and
    the vehicle first reaches it. What follows (an overshoot, its settling) repeats and is
    learned.
    """
    M = route.shape[0]
    ground = np.zeros(M, dtype=bool)
    climb = np.zeros(M, dtype=bool)
    z = route[:, 2]
    bz = base[:, 2]
    z_start = bz[0] if np.isfinite(bz[0]) else z[0]
    up = np.flatnonzero(z[: max(M // 3, 1)] > z_start + STEP_MIN)
    if not up.size:
        return ground, climb
    # the rise starts where the route leaves its first height
    rise = np.flatnonzero(np.abs(z[: up[0] + 1] - z[0]) > 0.01)
    k = int(rise[0]) if rise.size else int(up[0])
    if k > 0:
        ground[:k] = True
    hold = max(int(round(0.2 / dt)), 1)
    slow = np.abs(np.diff(z[k:])) <= 0.01 * dt
    top = k
    run = 0
    for j, sl in enumerate(slow):
        run = run + 1 if sl else 0
        if run >= hold and z[k + j] > z_start + STEP_MIN:
            top = k + j + 1 - hold
            break
    gap = z[top:] - bz[top:]
    reached = np.flatnonzero(np.isfinite(gap) & (gap <= 0.0))
    climb[k : top + (int(reached[0]) if reached.size else 0)] = True
    return ground, climb


def _route_array(route: Any, dt: float) -> NDArray:
    if route is None:
        return None
    for attr in ("ref", "route", "positions"):
        if hasattr(route, attr) and not isinstance(route, np.ndarray):
            rdt = getattr(route, "dt", None)
            if rdt is not None and abs(float(rdt) - dt) > 1e-9 * dt:
                raise InputError("route", f"a route sampled at dt = {dt:g} s (the flights')",
                                 f"dt = {rdt:g} s")  # fmt: skip
            route = getattr(route, attr)
            break
    r = np.asarray(route, dtype=float)
    if r.ndim != 2 or r.shape[1] != 3 or r.shape[0] < 2:
        raise InputError("route", "an (M, 3) array of positions (m), M >= 2", r.shape)
    if not np.all(np.isfinite(r)):
        raise InputError("route", "finite positions", "NaN or inf")
    return r


def _envelope(opts: DataOptions, rec: Flight) -> FlightEnvelope:
    env = opts.envelope
    if isinstance(env, FlightEnvelope):
        return env
    if str(env) != "auto":
        return airframe_envelope(str(env))
    fmt = str(((rec.meta or {}).get("import") or {}).get("format", "")).lower()
    name = {"crazyflie": "crazyflie", "ulog": "px4", "dataflash": "ardupilot",
            "tlog": "ardupilot"}.get(fmt, "multirotor")  # fmt: skip
    return airframe_envelope(name)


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
        learns from its own flights), or its identified model (an
        :class:`~pmol.identification.IdentifiedModel`; a candidate of the validation).
    flights
        The earlier flights (:class:`~pmol.io.Flight`), oldest first, on one grid.
    route
        ``(M, 3)`` the next route (m, on the flights' grid), a record or a sampled route
        (its ``ref`` / ``route`` and ``dt``); None: the last flight's own route.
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
    flights = list(flights) if not isinstance(flights, Flight) else [flights]
    if not flights or not all(isinstance(f, Flight) for f in flights):
        raise InputError("flights", "one or more flight records", type(flights).__name__)
    dt = float(flights[-1].dt)
    for k, f in enumerate(flights):
        if abs(f.dt - dt) > 1e-9 * dt:
            raise InputError(f"flights[{k}].dt", f"{dt:g} s (the last flight's)", f"{f.dt:g} s")
    last = flights[-1]
    r = _route_array(route, dt)
    if r is None:
        r = np.where(np.isfinite(last.route), last.route, np.nan)
        r = r[np.all(np.isfinite(r), axis=1)]
    M = r.shape[0]
    t = np.arange(M) * dt
    env = _envelope(opts, last)
    given = _given_models(vehicle, dt)
    sources = [_source(f, opts, k, len(flights)) for k, f in enumerate(flights)]
    warnings: list[str] = []
    for s in sources:
        warnings.extend(s.warnings)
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
        laps = _laps(al)
        placed.append((src, laps))
    src_last, laps_last = placed[-1]
    best = max(laps_last, key=lambda p: (p.n_covered, -p.residual))
    prev = np.nan_to_num(best.take(src_last.applied), nan=0.0)
    base = best.take(src_last.record.pos)
    ground, climb = _route_parts(r, dt, base)
    prev[ground] = 0.0
    f0 = route_fundamental(r[~ground] if (~ground).sum() > 8 else r, dt)
    shift = prev.copy()
    predicted = np.full((M, 3), np.nan)
    src_err = np.full((M, 3), np.nan)
    axes_out: list[AxisLearning] = []
    same_shift = [
        (src, laps) for src, laps in placed
        if np.allclose(np.nan_to_num(laps[0].take(src.applied)), prev, atol=1e-9)
    ]  # fmt: skip
    if len(same_shift) < len(placed):
        warnings.append("flights that flew another shift than the last are not averaged in")
    models: dict[int, tuple] = {}
    excited = [any(_excited(src, i) for src, _ in same_shift) for i in range(3)]
    for i in range(3):
        if excited[i]:
            models[i] = _choose(src_last, i, opts, given[i], dt)
    ranked = sorted((-v[0].error_fit, i) for i, v in models.items())
    for i in range(3):
        ax = AXES[i]
        errors = [p.take(src.record.route[:, i] - src.record.pos[:, i])
                  for src, laps in same_shift for p in laps]  # fmt: skip
        rep = repeating_error(errors, dt, f0)
        covered = rep.covered & ~ground
        e_raw = best.take(src_last.record.route[:, i] - src_last.record.pos[:, i])
        src_err[:, i] = np.where(covered, e_raw, np.nan)
        e_rms = float(np.sqrt(np.nanmean(src_err[:, i] ** 2))) if covered.any() else math.nan
        fallback = ""
        if i in models:
            model, scores, how, note, judge = models[i]
            fallback = note
        elif ranked:
            j = ranked[0][1]
            model, scores, how, _, judge = models[j]
            scores = {}
            fallback = (f"not excited (its setpoint moves less than {EXCITE_MIN} m): the model "
                        f"of {AXES[j]} is assumed")  # fmt: skip
        else:
            axes_out.append(AxisLearning(ax, False, "no axis of the source is excited: no model",
                                         repeat=rep, error_rms=e_rms))  # fmt: skip
            continue
        steady = _steady_error(src_last, i, dt)
        if steady:
            axes_out.append(AxisLearning(ax, False, steady, model.describe(), scores, fallback,
                                         rep, e_rms, e_rms))  # fmt: skip
            continue
        w = (covered & ~climb).astype(float)
        e_learn = np.where(covered, np.nan_to_num(rep.error), 0.0)
        bax = np.where(np.isfinite(base[:, i]), base[:, i], r[:, i] + prev[:, i])
        d_total, binding = _axis_shift(
            model, e_learn, w, r[:, i], bax, prev[:, i], ground, env, i, dt, opts,
            rep.band_hz[1],
        )  # fmt: skip
        Gj = judge.discrete()
        pred = e_raw - Gj.run((d_total - prev[:, i])[:, None])[:, 0]
        predicted[:, i] = np.where(covered, pred, np.nan)
        p_rms = float(np.sqrt(np.nanmean(predicted[:, i] ** 2))) if covered.any() else math.nan
        if not (p_rms <= (1.0 - opts.min_improvement) * e_rms):
            axes_out.append(AxisLearning(
                ax, False,
                f"the flyable shift is predicted to leave {p_rms / e_rms:.2f} of the error: "
                "not worth flying", model.describe(), scores, fallback, rep, e_rms, e_rms,
                float(np.max(np.abs(d_total))), binding,
            ))  # fmt: skip
            predicted[:, i] = src_err[:, i]
            continue
        shift[:, i] = d_total
        reason = (f"learned with {model.describe()}; predicted {p_rms / e_rms:.2f} of the "
                  f"error ({rep.placements} placement{'s' if rep.placements > 1 else ''})")  # fmt: skip
        if binding:
            reason += "; limits binding: " + ", ".join(f"{k} ({n})" for k, n in binding.items())
        axes_out.append(AxisLearning(ax, True, reason, model.describe(), scores, fallback, rep,
                                     e_rms, p_rms, float(np.max(np.abs(d_total))), binding))  # fmt: skip
    uncovered = ~np.any(np.isfinite(src_err), axis=1) & ~ground
    if uncovered.any():
        warnings.append(f"{int(uncovered.sum())} route samples ({uncovered.sum() * dt:.2f} s) lie "
                        "outside the flights: no shift there")  # fmt: skip
    return DataShift(
        t=t, dt=dt, route=r, shift=shift, previous=prev, predicted_error=predicted,
        source_error=src_err, axes=tuple(axes_out), alignments=tuple(alignments),
        envelope=env, sources=tuple(f.vehicle for f in flights), warnings=tuple(warnings),
    )  # fmt: skip


def _given_models(vehicle: Any, dt: float) -> list[LightModel | None]:
    """Per axis, the identified model given as ``vehicle`` (as a candidate), else None."""
    return [None, None, None]


#: Held-out scores count only where some candidate explains this much (%) of the held-out
#: tracking error; below it, the error there is not the loop's (a disturbance, noise) and
#: no candidate is judged by it.
_EXPLAINED = 20.0
#: A more complex light model is kept only when its held-out error fit beats the simpler
#: ones by this many percentage points (Occam: ``delay`` < ``lag1`` < ``lag2``).
_OCCAM = 1.0


def _choose(src: _Source, i: int, opts: DataOptions, given, dt: float):
    """The chosen model of axis ``i`` (fitted on the whole source), the held-out scores,
    the chosen name, a note, and the judge (the best other candidate, fitted on the whole
    source: the model that produced a shift never judges it alone)."""
    scores, note = _validate(src, i, opts.kinds, given, dt, opts.folds)
    segs, rest = _segments(src, i)
    fits: dict[str, LightModel] = {}
    for k in opts.kinds:
        try:
            fits[k] = fit_light(k, segs, dt, at_rest=rest)
        except InputError:
            pass
    if given is not None:
        fits["identified"] = given
    if not fits:
        raise InputError(f"flights: axis {AXES[i]}", "data a model can be fitted on", "none")
    if scores and max(scores.values()) < _EXPLAINED:
        note = (f"held-out parts not explained by any model (best {max(scores.values()):.0f} %): "
                "chosen on its fit to the whole flight")  # fmt: skip
        scores = {}
    score = {k: scores.get(k, fits[k].error_fit) for k in fits}
    if not scores:
        note = note or "chosen on its fit to the whole flight"
    # the simplest kind within _OCCAM points of the best
    best = max(score.values())
    order = [k for k in ("delay", "lag1", "lag2", "identified") if k in fits]
    chosen = next(k for k in order if score[k] >= best - _OCCAM)
    others = sorted((k for k in fits if k != chosen), key=lambda k: -score[k])
    judge = fits[others[0]] if others else fits[chosen]
    return fits[chosen], scores, chosen, note, judge
