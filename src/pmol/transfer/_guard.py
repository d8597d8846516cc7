r"""The flyability guard: judge a learned shift before anyone flies it.

A shift can look harmless in the predicted tracking error and still be one no
pilot would fly: noise through a model inverse puts its content near the
Nyquist frequency, where the vehicle's loop barely responds (so the predicted
error stays small) while the setpoint jumps by metres from sample to sample.
:func:`assess_shift` therefore measures the shift itself, beside the predicted
error on the target's nominal model:

* its size, ``max_t |s_i[t]|`` over the axes, against a bound tied to the route:
  the route's *excursion* (the largest distance of the route from its start
  point, 3-D) or, when given, ``max_shift``;
* its roughness: how much the shift adds to the commanded setpoint's content
  above a quarter of the sample rate (``f > 1 / (4 dt)``, where no position loop
  worth learning on responds): the RMS of that content in ``r + s`` less the
  route's own (``chatter_rms_m``; a step route's jump, which the shift smooths,
  is the route's, not chatter), and the fraction of samples where the shift's
  first difference changes sign (``sign_flip_fraction``, counted where the
  difference is not negligible);
* its speed, and the commanded setpoint's speed and acceleration;
* the predicted tracking error on the nominal model, ``r - P (r + s)`` from rest
  at the route's start, with and without the shift, RMS from ``t_1`` (the error
  at ``t_0`` is out of reach of any shift), over the learned axes.

* with output bounds (a geofence box, an overshoot bound: :mod:`pmol.limits`),
  the predicted flight ``r_0 + P (r - r_0 + s)`` from ``t_1`` against them
  (``geofence_excess_m``, the largest distance outside, ``<= 0`` inside).

The shift is refused (:class:`ShiftRefusedError`, exit 2 on the command line)
when it makes the predicted error worse (unless the flight without it leaves the
output bounds: then the bounds, not that flight, are the standard), exceeds the bound, chatters
(``chatter_rms_m`` above :data:`CHATTER_FRACTION` of the bound), is not finite, or
its predicted flight leaves the output bounds by more than :data:`GEOFENCE_TOL`.
The message names the measured values and the fixes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import LearningError
from pmol.limits import (
    FlightCheck,
    FlightEnvelope,
    FlightRepair,
    OutputBox,
    check_flight,
    repair_shift,
)
from pmol.models import VehicleModel
from pmol.results import ResultBase, one_line
from pmol.validate import AXES

#: a shift chatters when its RMS content above a quarter of the sample rate exceeds this
#: fraction of the bound (1 %: 3 cm on a route that reaches 3 m from its start; a position
#: loop with a gain of 1 /s turns that into a velocity setpoint jitter of 3 cm/s)
CHATTER_FRACTION = 0.01
#: a shift saturated at max_shift on more than this fraction of the samples is refused
SATURATED_FRACTION = 0.1
#: distance (m) by which the predicted flight may leave the output bounds (rounding: the
#: limits QP meets them with zero tolerance on its own evaluation of the prediction)
GEOFENCE_TOL = 1e-9
#: relative margin by which the predicted error with the shift may exceed the one without
#: before the shift counts as making it worse (rounding)
WORSE_RTOL = 1e-9


class ShiftRefusedError(LearningError):
    """A learned shift failed the flyability guard (see :func:`assess_shift`)."""


def route_excursion(route: ArrayLike) -> float:
    """The route's largest distance from its start point, 3-D (m)."""
    r = np.asarray(route, dtype=float)
    return float(np.max(np.linalg.norm(r - r[0], axis=1))) if r.size else 0.0


def _high_band_rms(s: NDArray, dt: float) -> float:
    """RMS (3-D) of the content of ``s`` above ``1 / (4 dt)``.

    The line through the first and last samples is removed first, so that the
    record's ends meet and its periodic extension has no jump to leak into the band.
    """
    n = s.shape[0]
    if n < 8:
        return 0.0
    ramp = np.linspace(0.0, 1.0, n)[:, None]
    d = s - s[0] - ramp * (s[-1] - s[0])
    spec = np.fft.rfft(d, axis=0)
    f = np.fft.rfftfreq(n, dt)
    spec[f <= 0.25 / dt] = 0.0
    high = np.fft.irfft(spec, n=n, axis=0)
    return float(np.sqrt(np.mean(np.sum(high**2, axis=1))))


def _sign_flips(s: NDArray) -> float:
    """Largest per-axis fraction of samples where ``diff(s)`` changes sign (non-negligibly)."""
    d = np.diff(s, axis=0)
    if d.shape[0] < 3:
        return 0.0
    worst = 0.0
    for a in range(d.shape[1]):
        x = d[:, a]
        big = np.abs(x) > 1e-3 * max(np.abs(x).max(), 1e-12)
        pairs = big[1:] & big[:-1]
        if pairs.sum() == 0:
            continue
        flips = (np.sign(x[1:]) != np.sign(x[:-1])) & pairs
        worst = max(worst, float(flips.sum() / pairs.sum()))
    return worst


def _rms_from_t1(e: NDArray, mask: NDArray) -> float:
    e = e[1:, mask]
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1)))) if e.size else 0.0


def _difference(c: NDArray, start: NDArray, dt: float, order: int) -> NDArray:
    ext = np.vstack([np.repeat(start[None, :], order, axis=0), c])
    return np.diff(ext, n=order, axis=0) / dt**order


@dataclass
class ShiftAssessment(ResultBase):
    """What the guard measured on a shift, and its verdict (see the module doc).

    Lengths in m, speeds in m/s, accelerations in m/s^2. ``ok`` when the shift passed
    every check; ``warnings`` are the failed checks (:class:`pmol.Result`).
    """

    samples: int
    dt: float
    axes: tuple[str, ...]
    excursion_m: float
    bound_m: float
    bound_from: str
    max_abs_shift_m: float
    max_shift_speed_mps: float
    max_setpoint_speed_mps: float
    max_setpoint_accel_mps2: float
    chatter_rms_m: float
    chatter_limit_m: float
    saturated_fraction: float
    sign_flip_fraction: float
    predicted_rms_with_m: float
    predicted_rms_without_m: float
    problems: list[str] = field(default_factory=list)
    geofence_excess_m: float | None = None
    predicted_max_m: list[float] | None = None
    predicted_min_m: list[float] | None = None
    #: the problem "it makes the predicted RMS error worse" was found
    error_worse: bool = False
    #: the physics guard on the predicted flight (None without an envelope)
    flight: FlightCheck | None = None
    #: how the shift was repaired (None: not asked to)
    repair: FlightRepair | None = None

    @property
    def ok(self) -> bool:
        """Whether the shift passed every check."""
        return not self.problems

    @property
    def predicted_ratio(self) -> float:
        """Predicted RMS error with the shift over without (from ``t_1``)."""
        if self.predicted_rms_without_m == 0:
            return 0.0 if self.predicted_rms_with_m == 0 else float("inf")
        return self.predicted_rms_with_m / self.predicted_rms_without_m

    def to_dict(self) -> dict:
        """JSON-able fields (``metrics.json`` ``guard``)."""
        out = asdict(self)
        out["axes"] = list(self.axes)
        out["flight"] = None if self.flight is None else self.flight.to_dict()
        out["repair"] = None if self.repair is None else {
            "status": self.repair.status, "binding": self.repair.binding,
            "rms_given_m": self.repair.rms_given, "rms_repaired_m": self.repair.rms_repaired,
            "rms_without_m": self.repair.rms_without, "message": self.repair.message,
        }  # fmt: skip
        out["ok"] = self.ok
        out["predicted_ratio"] = self.predicted_ratio
        return out

    def problem_text(self) -> str:
        """The failed checks with their figures, ``"; "``-separated."""
        return "; ".join(self.problems)

    @property
    def warnings(self) -> tuple[str, ...]:
        """The failed checks, with their figures."""
        return tuple(self.problems)

    @property
    def message(self) -> str:
        """One line: the verdict with the shift's size and the predicted error ratio."""
        if not self.ok:
            return self.refusal()
        return (
            f"the shift is flyable: max |shift| {self.max_abs_shift_m:.4g} m of "
            f"{self.bound_m:.4g} m, chatter {self.chatter_rms_m:.3g} m RMS, predicted RMS "
            f"error ratio {self.predicted_ratio:.3g}"
        )

    def _figure(self):
        from matplotlib.figure import Figure

        fig = Figure(figsize=(6.5, 3.0), layout="constrained")
        ax = fig.add_subplot()
        rows = [
            ("max |shift| (m)", self.max_abs_shift_m, self.bound_m),
            ("chatter RMS (m)", self.chatter_rms_m, self.chatter_limit_m),
            ("predicted RMS error (m)", self.predicted_rms_with_m, self.predicted_rms_without_m),
        ]
        y = np.arange(len(rows))
        ax.barh(y, [r[1] for r in rows], color="#1f5fbf", label="the shift")
        ax.plot([r[2] for r in rows], y, "k|", ms=18, mew=2, label="limit / without the shift")
        ax.set_yticks(y, [r[0] for r in rows], fontsize=8)
        ax.legend(fontsize=8)
        ax.set_title(one_line(self.message)[:110], fontsize=8)
        return fig

    def refusal(self, fixes: Sequence[str] = (), where: str = "") -> str:
        """One line: what failed, with the figures, and the fixes."""
        text = f"{where + ': ' if where else ''}the shift is not flyable: {self.problem_text()}"
        if fixes:
            text += "; fix: " + ", or ".join(fixes)
        return text

    def enforce(self, *, fixes: Sequence[str] = (), where: str = "") -> None:
        """Raise :class:`ShiftRefusedError` naming the problems and ``fixes`` unless :attr:`ok`."""
        if not self.ok:
            raise ShiftRefusedError(self.refusal(fixes, where))


def assess_shift(
    route: ArrayLike,
    shift: ArrayLike,
    model: VehicleModel,
    *,
    max_shift: float | None = None,
    start: ArrayLike | None = None,
    axes: ArrayLike | None = None,
    saturated_samples: int = 0,
    output_box: OutputBox | None = None,
    check_error: bool = True,
    flight: Mapping[str, Any] | None = None,
) -> ShiftAssessment:
    """Measure a shift on the target's route and nominal model, and judge it.

    Parameters
    ----------
    route
        The target's route ``(N, 3)``, absolute (m), sampled at ``model.dt``.
    shift
        The shift to add to it ``(N, 3)`` (m).
    model
        The target's nominal closed loop.
    max_shift
        The user's bound on the shift (m, per axis); default: the route's excursion.
    start
        Where the vehicle rests before the flight (m); default ``route[0]``.
    axes
        ``(3,)`` mask of the axes learned on (default: the model's
        :attr:`~pmol.models.VehicleModel.learned_axes`); the others are
        left out of the predicted error.
    saturated_samples
        Samples on which the learner saturated the shift at ``max_shift``: a shift
        that sits on its bound on more than :data:`SATURATED_FRACTION` of the
        samples is refused (the bound hides what the learner wanted).
    output_box
        Output bounds on the predicted flight (:func:`pmol.limits.output_box`,
        absolute m): a predicted breach from ``t_1`` on is a problem.
    check_error
        Whether a shift that makes the predicted error worse is a problem (off for
        ILC trials, which learn from measured errors where the nominal model is what
        they correct); the predicted errors are measured either way.
    flight
        The physics guard's settings (:func:`pmol.limits.check_flight`): ``envelope``
        (a :class:`~pmol.limits.FlightEnvelope`; without it the predicted flight is not
        checked), ``uncertainty``, ``base_shift``; and ``measured_error`` ``(N, 3)`` (m,
        the error the shift cancels, on real data without a trusted model: a shift that
        asks for more than :data:`EXPLAIN_FACTOR` times it is a problem).

    Returns
    -------
    ShiftAssessment
    """
    r = np.asarray(route, dtype=float)
    s = np.asarray(shift, dtype=float)
    dt = model.dt
    mask = model.learned_axes if axes is None else np.asarray(axes, dtype=bool).reshape(3)
    r0 = r[0] if start is None else np.asarray(start, dtype=float).reshape(3)
    excursion = route_excursion(np.vstack([r0[None, :], r]))
    bound, bound_from = (
        (float(max_shift), "max_shift") if max_shift is not None else (excursion, "excursion")
    )
    problems: list[str] = []
    finite = bool(np.all(np.isfinite(s)))
    if not finite:
        problems.append("it has non-finite samples")
        s = np.nan_to_num(s, nan=0.0, posinf=0.0, neginf=0.0)
    c = r + s
    dev = r - r0
    y_free, y_with = model.discrete.run(dev), model.discrete.run(dev + s)  # nominal flights
    e_without, e_with = dev - y_free, dev - y_with
    with_, without = _rms_from_t1(e_with, mask), _rms_from_t1(e_without, mask)
    biggest = float(np.abs(s).max()) if s.size else 0.0
    chatter = max(0.0, _high_band_rms(c, dt) - _high_band_rms(r, dt))
    limit = CHATTER_FRACTION * bound
    a = ShiftAssessment(
        samples=int(s.shape[0]),
        dt=dt,
        axes=tuple(ax for ax, k in zip(AXES, mask, strict=True) if k),
        excursion_m=excursion,
        bound_m=bound,
        bound_from=bound_from,
        max_abs_shift_m=biggest,
        max_shift_speed_mps=float(np.abs(np.diff(s, axis=0)).max() / dt) if len(s) > 1 else 0.0,
        max_setpoint_speed_mps=float(np.abs(_difference(c, r0, dt, 1)).max()),
        max_setpoint_accel_mps2=float(np.abs(_difference(c, r0, dt, 2)).max()),
        chatter_rms_m=chatter,
        chatter_limit_m=limit,
        saturated_fraction=saturated_samples / max(int(s.shape[0]), 1),
        sign_flip_fraction=_sign_flips(s),
        predicted_rms_with_m=with_,
        predicted_rms_without_m=without,
        problems=problems,
    )
    bounded = output_box is not None and output_box.any
    # a flight without the shift that leaves the output bounds is no standard to keep
    free_inside = not bounded or bool(
        np.all((r0 + y_free)[1:] <= output_box.hi) and np.all((r0 + y_free)[1:] >= output_box.lo)
    )
    if check_error and free_inside and with_ > without * (1 + WORSE_RTOL) + 1e-15:
        a.error_worse = True
        problems.append(
            f"it makes the predicted RMS error worse ({without:.4g} m -> {with_:.4g} m on the "
            "nominal model)"
        )
    if bound_from == "max_shift" and biggest > bound * (1 + 1e-9):
        problems.append(f"it reaches {biggest:.4g} m, beyond max_shift of {bound:.4g} m")
    _physics(a, r, s, model, r0, output_box, flight or {})
    if a.saturated_fraction > SATURATED_FRACTION:
        problems.append(
            f"it sits on max_shift = {bound:.4g} m on {100 * a.saturated_fraction:.0f} % of "
            "the samples"
        )
    if chatter > limit:
        problems.append(
            f"it chatters ({chatter:.3g} m RMS above {0.25 / dt:.4g} Hz, limit {limit:.3g} m; "
            f"its steps change sign on {100 * a.sign_flip_fraction:.0f} % of the samples)"
        )
    if bounded:  # named by the bounds' fields (the physics guard's own geofence line is left out)
        y = (r0 + y_with)[1:]
        over_hi, over_lo = y - output_box.hi, output_box.lo - y
        excess = float(max(over_hi.max(initial=-np.inf), over_lo.max(initial=-np.inf)))
        a.geofence_excess_m = excess
        a.predicted_max_m = [float(v) for v in y.max(axis=0)] if y.size else None
        a.predicted_min_m = [float(v) for v in y.min(axis=0)] if y.size else None
        if excess > GEOFENCE_TOL:
            hi = over_hi.max(axis=0) >= over_lo.max(axis=0)
            j = int(np.argmax(np.maximum(over_hi.max(axis=0), over_lo.max(axis=0))))
            side = "hi" if hi[j] else "lo"
            frm = (output_box.hi_from if side == "hi" else output_box.lo_from)[j]
            bound = (output_box.hi if side == "hi" else output_box.lo)[j]
            peak = y[:, j].max() if side == "hi" else y[:, j].min()
            problems.append(
                f"its predicted flight breaks {output_box.names[frm]} on {AXES[j]}: it reaches "
                f"{peak:.4g} m, {excess:.3g} m beyond {bound:.4g} m (nominal model)"
            )
    return a


#: On real data without a trusted model, a shift may ask for at most this many times the
#: largest measured error it cancels (per axis): more is the sign of a wrong model.
EXPLAIN_FACTOR = 2.0


def _physics(a: ShiftAssessment, r, s, model: VehicleModel, r0, box, flight) -> None:
    """The physics guard's problems on ``a``: the predicted flight against the envelope,
    and the shift against the measured error it cancels."""
    env: FlightEnvelope | None = flight.get("envelope")
    if env is not None:
        a.flight = check_flight(
            model.discrete, r, s, env, start=r0, box=box,
            uncertainty=flight.get("uncertainty"), base_shift=flight.get("base_shift"),
        )  # fmt: skip
        a.problems.extend(f"its predicted flight breaks {b}" for b in a.flight.breaches
                          if not b.startswith("geofence"))  # fmt: skip
    measured = flight.get("measured_error")
    if measured is not None:
        e = np.abs(np.nan_to_num(np.asarray(measured, dtype=float))).max(axis=0)
        ask = np.abs(s).max(axis=0)
        for i in np.flatnonzero(ask > EXPLAIN_FACTOR * e + 1e-9):
            a.problems.append(
                f"on {AXES[i]} it asks for {ask[i]:.4g} m, more than {EXPLAIN_FACTOR:g} x the "
                f"largest measured error it cancels ({e[i]:.4g} m): the model is not trusted"
            )


def guard_shift(
    route: ArrayLike,
    shift: ArrayLike,
    model: VehicleModel,
    envelope: FlightEnvelope,
    **options: Any,
) -> tuple[NDArray[np.float64], ShiftAssessment]:
    """The physics guard with repair: the shift to fly and its assessment.

    A shift whose predicted flight keeps every limit is returned as it is; one that
    breaks a limit is replaced by the constrained optimum
    (:func:`pmol.limits.repair_shift`: the binding limits and the tracking they cost are
    in ``assessment.repair``), and so is one that keeps every limit but chatters (its
    optimum drops the content no loop responds to); when no feasible shift beats no
    shift, the zero shift is returned and ``assessment`` is not ``ok`` (its one-line
    reason in ``problems``). Call it per window in live flight with that window's route and shift.

    Parameters
    ----------
    route, shift, model
        As in :func:`assess_shift`.
    envelope
        The vehicle's envelope.
    **options
        ``start``, ``axes``, ``max_shift``, ``output_box``, ``saturated_samples``,
        ``check_error`` (as in :func:`assess_shift`), ``uncertainty`` (a
        :class:`~pmol.models.UncertaintyWeight`), ``solver``, ``raw`` (the shift before
        ``max_shift`` clipped it: clipped on more than :data:`SATURATED_FRACTION` of the
        samples, its constrained optimum with ``max_shift`` as a bound is flown).

    Returns
    -------
    shift : ndarray, shape (N, 3)
        The shift to fly (m).
    assessment : ShiftAssessment
    """
    start, axes = options.get("start"), options.get("axes")
    box, unc = options.get("output_box"), options.get("uncertainty")
    mask = model.learned_axes if axes is None else np.asarray(axes, dtype=bool).reshape(3)
    r = np.asarray(route, dtype=float)
    sat, raw = options.get("saturated_samples", 0), options.get("raw")
    max_shift = options.get("max_shift")
    # a shift clipped at max_shift on many samples: the constrained optimum of the raw one
    clipped = raw is not None and max_shift is not None and sat > SATURATED_FRACTION * len(r)

    def repair(s: NDArray, force: bool) -> FlightRepair:
        return repair_shift(
            model.discrete, r, s, envelope, start=r[0] if start is None else start, box=box,
            uncertainty=unc, axes=mask, max_shift=max_shift, solver=options.get("solver"),
            force=force,
        )  # fmt: skip

    def assess(rep: FlightRepair) -> ShiftAssessment:  # saturation counts unless repaired
        return assess_shift(
            r, rep.shift, model, max_shift=max_shift, start=start, axes=mask,
            saturated_samples=sat if rep.status == "not needed" else 0, output_box=box,
            check_error=options.get("check_error", True),
            flight={"envelope": envelope, "uncertainty": unc},
        )  # fmt: skip

    rep = repair(raw if clipped else shift, clipped)
    a = assess(rep)
    if rep.status == "not needed" and a.chatter_rms_m > a.chatter_limit_m:
        # inside the envelope but rough: its constrained optimum (the repair's objective
        # weighs the shift's rate) is the same shift less the content no loop responds to
        rep = repair(shift, True)
        a = assess(rep)
    a.repair = rep
    if not rep.ok:
        a.problems.insert(0, rep.reason)
    return rep.shift, a
