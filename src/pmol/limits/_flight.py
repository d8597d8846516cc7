r"""The physics guard: the flight a shifted setpoint produces, checked and repaired.

A shift is flyable when the **flight it produces** keeps the vehicle's
:class:`~pmol.limits.FlightEnvelope`, not when the setpoint stays near the route.
:func:`check_flight` predicts that flight through the target's model, from rest at
``start`` (deviations ``y = P (r - r_0 + s)``), and measures, per axis and sample:

``speed`` (m/s), ``accel`` / ``accel_z`` (m/s^2)
    first and second differences of the predicted positions (from rest);
``tilt`` (deg)
    ``atan(|a_xy| / (g + a_z))``, the attitude the horizontal acceleration needs;
``lead`` (m)
    the commanded setpoint's lead on the predicted position, ``r + s - y``;
``shift_speed`` (m/s), ``shift_accel`` (m/s^2)
    the shift's own rates (from zero before the flight);
``geofence`` (m)
    the predicted positions against an :class:`~pmol.limits.OutputBox`.

A limit the flight **without the shift** already exceeds (a take-off step, a route faster
than the vehicle) bounds the shift not to make it worse there
(:func:`~pmol.limits.envelope_bounds`); so does a speed, acceleration or tilt the
route itself asks for (:func:`exempt_quantities`). With a model uncertainty
(:class:`~pmol.models.UncertaintyWeight`, ``P_true = (1 + Delta W) P``) each quantity is
checked with its band: ``|q| + |W q|`` (``W`` the weight's first-order high pass).

:func:`repair_shift` replaces a shift that breaks a limit by the **constrained optimum**:
the shift nearest to it in predicted flight (``min |P (s - s_hat)|^2`` with a small rate
penalty) whose predicted flight keeps every limit, through the one limits QP
(:func:`~pmol.limits.solve_tracking_qp`) on the model augmented with the envelope's
channels (:func:`flight_channels`); a limit that still breaks on the full check (the
tilt, which couples the axes, or the uncertainty band) is tightened and the QP solved
again (and, as a last resort, the result scaled back towards no shift, which keeps every
limit, as far as needed). It names the limits that bind and what that costs in predicted
tracking error, and refuses (``ok`` False, one line) only when that optimum (the nearest
shift within the limits) does not beat no shift.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, LearningError, OptionalDependencyError
from pmol.limits._envelope import G_ACCEL, FlightEnvelope, envelope_bounds
from pmol.limits._outputs import OutputBox
from pmol.lti import DiscreteSS
from pmol.results import StaticResult

__all__ = [
    "flight_channels",
    "flight_quantities",
    "exempt_quantities",
    "check_flight",
    "FlightCheck",
    "repair_shift",
    "FlightRepair",
    "CHANNELS",
    "FLIGHT_TOL",
]

#: The channels of :func:`flight_channels`, in order (one block of ``m`` outputs each).
CHANNELS = ("position", "speed", "accel", "lead", "shift_speed", "shift_accel", "shift")
#: Bisection steps of the last resort, the repaired shift scaled back towards no shift.
SCALE_STEPS = 20
#: Relative margin by which a predicted quantity may exceed its bound (rounding).
FLIGHT_TOL = 1e-6
#: Tightening rounds of :func:`repair_shift` after the first solve.
REPAIR_ROUNDS = 6
#: Solvers tried after the one asked for, where one fails on the repair QP (which the zero
#: shift shows to be feasible).
FALLBACK = ("piqp", "clarabel")
#: Weight of the shift's rate in the repair's objective (relative, s^2): no chattering.
RATE_WEIGHT = 1e-4
_UNIT = {"speed": "m/s", "accel": "m/s^2", "accel_z": "m/s^2", "tilt": "deg", "lead": "m",
         "shift_speed": "m/s", "shift_accel": "m/s^2", "geofence": "m"}  # fmt: skip


def flight_channels(G: DiscreteSS, dt: float) -> DiscreteSS:
    """``G`` (``m`` inputs and outputs, from rest) augmented with the envelope's channels.

    Parameters
    ----------
    G
        The closed loop from the shift to the positions (m inputs, m outputs).
    dt
        Sample period (s).

    Returns
    -------
    DiscreteSS
        Inputs the shift ``d`` (m); outputs the blocks of :data:`CHANNELS`:
        ``G d`` (m), its first and second differences over ``dt`` (m/s, m/s^2), the lead
        ``d - G d`` (m), the shift's first and second differences (m/s, m/s^2) and ``d``
        (m); states those of ``G``, its last two outputs and the last two inputs.
    """
    A, B, C, D = G.A, G.B, G.C, G.D
    n, m = A.shape[0], G.n_inputs
    if G.n_outputs != m:
        raise InputError("G", "a model with as many outputs as inputs", (G.n_outputs, m))
    z, eye = np.zeros((m, m)), np.eye(m)
    na = n + 4 * m
    Aa = np.zeros((na, na))
    Aa[:n, :n] = A
    Aa[n : n + m, :n] = C
    Aa[n + m : n + 2 * m, n : n + m] = eye
    Aa[n + 3 * m :, n + 2 * m : n + 3 * m] = eye
    Ba = np.vstack([B, D, z, eye, z])
    zc = np.zeros((m, n))
    y = np.hstack([C, z, z, z, z])
    Cout = np.vstack([
        y,
        (y - np.hstack([zc, eye, z, z, z])) / dt,
        (y - np.hstack([zc, 2 * eye, -eye, z, z])) / dt**2,
        -y,
        -np.hstack([zc, z, z, eye, z]) / dt,
        np.hstack([zc, z, z, -2 * eye, eye]) / dt**2,
        np.zeros((m, na)),
    ])  # fmt: skip
    Dout = np.vstack([D, D / dt, D / dt**2, eye - D, eye / dt, eye / dt**2, eye])
    return DiscreteSS(Aa, Ba, Cout, Dout, dt, name=f"{G.name} with the envelope's channels")


def _diff(x: NDArray, dt: float, order: int) -> NDArray:
    ext = np.vstack([np.zeros((order, x.shape[1])), x])
    return np.diff(ext, n=order, axis=0) / dt**order


def flight_quantities(y: ArrayLike, lead: ArrayLike, shift: ArrayLike, dt: float
                      ) -> dict[str, NDArray[np.float64]]:  # fmt: skip
    """The quantities the envelope bounds, from a predicted flight.

    Parameters
    ----------
    y
        Predicted positions as deviations from rest at the start ``(N, 3)`` (m).
    lead
        The commanded setpoint less the predicted position ``(N, 3)`` (m).
    shift
        The shift ``(N, 3)`` (m), zero before the flight.
    dt
        Sample period (s).

    Returns
    -------
    dict
        ``speed``, ``accel`` ``(N, 3)`` (m/s, m/s^2), ``tilt`` ``(N, 1)`` (deg), ``lead``
        ``(N, 3)`` (m), ``shift_speed``, ``shift_accel`` ``(N, 3)`` (m/s, m/s^2).
    """
    y, s = np.asarray(y, dtype=float), np.asarray(shift, dtype=float)
    acc = _diff(y, dt, 2)
    tilt = np.degrees(np.arctan2(np.hypot(acc[:, 0], acc[:, 1]),
                                 np.maximum(G_ACCEL + acc[:, 2], 1e-9)))  # fmt: skip
    return {
        "speed": _diff(y, dt, 1),
        "accel": acc,
        "tilt": tilt[:, None],
        "lead": np.asarray(lead, dtype=float),
        "shift_speed": _diff(s, dt, 1),
        "shift_accel": _diff(s, dt, 2),
    }


def exempt_quantities(model: DiscreteSS, dev: NDArray, base_shift: NDArray
                      ) -> dict[str, NDArray[np.float64]]:  # fmt: skip
    """What the limits exempt: per quantity the larger of the flight without the shift
    (``base_shift``) and the route's own (``dev``, the pilot's request: a flight that
    tracks the route is never judged by limits the route itself exceeds)."""
    dt = model.dt
    y_b = model.run(dev + base_shift)
    qb = flight_quantities(y_b, dev + base_shift - y_b, base_shift, dt)
    qr = flight_quantities(dev, np.zeros_like(dev), np.zeros_like(dev), dt)
    for name in ("speed", "accel", "tilt"):
        qb[name] = np.maximum(np.abs(qb[name]), np.abs(qr[name]))
    return qb


def _band(q: NDArray, dt: float, uncertainty: Any) -> NDArray:
    """``|W q|`` per column: the uncertainty weight's high pass on a quantity (0 without)."""
    if uncertainty is None:
        return np.zeros_like(q)
    from scipy.signal import lfilter

    b, a = uncertainty.high_pass(dt)
    return np.abs(lfilter(b, a, q, axis=0))


def _limit_array(env: FlightEnvelope, name: str) -> NDArray | None:
    """The limit of ``name`` per axis ``(3,)`` (inf where none; None: no limit at all)."""
    if name == "accel":
        v = [env.axis_accel(i) for i in range(3)]
    elif name == "tilt":
        v = [env.tilt]
    else:
        v = [getattr(env, name)] * 3
    if all(x is None for x in v):
        return None
    return np.array([np.inf if x is None else float(x) for x in v])


@dataclass(frozen=True)
class FlightCheck(StaticResult):
    """What :func:`check_flight` measured: per limit the peak, its bound and the breaches.

    Attributes
    ----------
    peaks
        ``{limit: (peak, bound at the peak)}`` (the units of :data:`_UNIT`: m, m/s, m/s^2,
        deg), for every limit the envelope (or the box) sets.
    breaches
        One line per broken limit, with its figures.
    excess
        ``{limit: worst ratio of quantity to bound}`` (> 1 where broken).
    """

    peaks: dict[str, tuple[float, float]]
    breaches: tuple[str, ...]
    excess: dict[str, float] = field(default_factory=dict)
    envelope: str = ""

    @property
    def ok(self) -> bool:
        """Whether the predicted flight keeps every limit."""
        return not self.breaches

    @property
    def message(self) -> str:
        """One line: the verdict."""
        if self.ok:
            return f"the predicted flight keeps the envelope ({self.envelope})"
        return "the predicted flight breaks " + "; ".join(self.breaches)

    def to_dict(self) -> dict[str, Any]:
        """JSON-able fields."""
        return {"ok": self.ok, "envelope": self.envelope, "breaches": list(self.breaches),
                "peaks": {k: list(v) for k, v in self.peaks.items()}}  # fmt: skip


def _judge(name, q, q_base, lim, band, band_base, peaks, excess, breaches) -> None:
    """Compare one quantity with its bound (base exemption and band), record the result."""
    b = np.abs(q_base) + band_base
    lim = lim[None, : q.shape[1]]
    allowed = np.where(b > lim, b * (1 + FLIGHT_TOL) + 1e-9, lim)
    val = np.abs(q) + band
    ratio = val / allowed
    k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    peaks[name] = (float(val[k, j]), float(allowed[k, j]))
    excess[name] = float(ratio[k, j])
    if ratio[k, j] > 1 + FLIGHT_TOL:
        axis = "" if name == "tilt" else f" on {'xyz'[j]}"
        breaches.append(
            f"{name}{axis}: {val[k, j]:.4g} {_UNIT[name]} at t = {k} samples, beyond "
            f"{allowed[k, j]:.4g} {_UNIT[name]}"
        )


def check_flight(model: DiscreteSS, route: ArrayLike, shift: ArrayLike,
                 envelope: FlightEnvelope, **options: Any) -> FlightCheck:  # fmt: skip
    """Predict the flight ``route + shift`` produces and check it against ``envelope``.

    Parameters
    ----------
    model
        The target's closed loop ``(3, 3)``, period ``dt`` (a
        :class:`~pmol.models.VehicleModel`'s ``discrete``).
    route
        The route ``(N, 3)`` (absolute, m).
    shift
        The shift ``(N, 3)`` (m).
    envelope
        The vehicle's envelope.
    **options
        ``start`` (``(3,)``, m: where the vehicle rests, default ``route[0]``), ``box``
        (an :class:`~pmol.limits.OutputBox`: the geofence and overshoot bounds),
        ``uncertainty`` (a :class:`~pmol.models.UncertaintyWeight`), ``base_shift``
        (``(N, 3)`` m: the shift of the flight the limits exempt, default zero).

    Returns
    -------
    FlightCheck
    """
    unknown = set(options) - {"start", "box", "uncertainty", "base_shift"}
    if unknown:
        raise InputError("check_flight", "start, box, uncertainty, base_shift", sorted(unknown))
    r = np.asarray(route, dtype=float)
    s = np.nan_to_num(np.asarray(shift, dtype=float))
    dt = model.dt
    start = options.get("start")
    r0 = r[0] if start is None else np.asarray(start, dtype=float).reshape(3)
    sb = options.get("base_shift")
    sb = np.zeros_like(s) if sb is None else np.asarray(sb, dtype=float)
    dev = r - r0
    y = model.run(dev + s)
    q = flight_quantities(y, dev + s - y, s, dt)
    qb = exempt_quantities(model, dev, sb)
    unc = options.get("uncertainty")
    peaks: dict[str, tuple[float, float]] = {}
    excess: dict[str, float] = {}
    breaches: list[str] = []
    for name in ("speed", "accel", "tilt", "lead", "shift_speed", "shift_accel"):
        lim = _limit_array(envelope, name)
        if lim is None:
            continue
        band = _band(q[name], dt, unc) if name in ("speed", "accel", "tilt", "lead") else 0.0
        band_b = _band(qb[name], dt, unc) if name in ("speed", "accel", "tilt", "lead") else 0.0
        _judge(name, q[name], qb[name], lim, band, band_b, peaks, excess, breaches)
    box: OutputBox | None = options.get("box")
    if box is not None and box.any:
        pos = (r0 + y)[1:]
        over = np.maximum(pos - box.hi, box.lo - pos)
        k, j = np.unravel_index(int(np.argmax(over)), over.shape)
        peaks["geofence"] = (float(over[k, j]), 0.0)
        excess["geofence"] = float(over[k, j])
        if over[k, j] > 1e-9:
            breaches.append(f"geofence on {'xyz'[j]}: {over[k, j]:.3g} m outside at t = "
                            f"{k + 1} samples")  # fmt: skip
    return FlightCheck(peaks, tuple(breaches), excess, envelope.describe())


@dataclass(frozen=True)
class FlightRepair(StaticResult):
    """What :func:`repair_shift` did.

    Attributes
    ----------
    shift
        The shift to fly ``(N, 3)`` (m): the given one when it kept every limit, else the
        constrained optimum; zero when refused.
    status
        ``"not needed"``, ``"repaired"`` or ``"refused"``.
    check
        The :class:`FlightCheck` of ``shift``.
    before
        The :class:`FlightCheck` of the given shift.
    binding
        ``{limit: peak / bound}`` of the limits the repaired flight reaches.
    rms_given, rms_repaired, rms_without
        Predicted RMS tracking error (m, from ``t_1``, on the model) with the given shift,
        with ``shift`` and without a shift.
    """

    shift: NDArray[np.float64]
    status: str
    check: FlightCheck
    before: FlightCheck
    binding: dict[str, float]
    rms_given: float
    rms_repaired: float
    rms_without: float
    reason: str = ""

    @property
    def ok(self) -> bool:
        """Whether a shift is to be flown (not refused)."""
        return self.status != "refused"

    def to_dict(self) -> dict[str, Any]:
        """JSON-able fields (not the shift)."""
        return {"status": self.status, "binding": dict(self.binding),
                "rms_given_m": self.rms_given, "rms_repaired_m": self.rms_repaired,
                "rms_without_m": self.rms_without, "reason": self.reason,
                "before": self.before.to_dict(), "after": self.check.to_dict()}  # fmt: skip

    @property
    def message(self) -> str:
        """One line: what was done, the limits that bind and what they cost."""
        if self.status == "not needed":
            return "the shift keeps every limit: flown as learned"
        if self.status == "refused":
            return f"no shift is flown: {self.reason}"
        bind = ", ".join(k for k, v in self.binding.items()) or "none"
        broke = "; ".join(self.before.breaches) or "max_shift, clipped"
        return (
            f"repaired to the constrained optimum (it broke {broke}): "
            f"binding {bind}; predicted RMS error {self.rms_given:.4g} m as learned -> "
            f"{self.rms_repaired:.4g} m repaired ({self.rms_without:.4g} m without a shift)"
        )


def _rms(e: NDArray) -> float:
    e = e[1:]
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1)))) if e.size else 0.0


def _group_bounds(ctx: dict, axes: list[int], scale: dict[str, float]) -> tuple[NDArray, NDArray]:
    """Bounds ``(N, 7 m)`` on the augmented channels of the axis group ``axes``."""
    env, qb, N, m = ctx["env"], ctx["qb"], ctx["N"], len(axes)
    lo, hi = np.full((N, 7 * m), -np.inf), np.full((N, 7 * m), np.inf)
    for c, name in ((1, "speed"), (2, "accel"), (3, "lead"), (4, "shift_speed"),
                    (5, "shift_accel")):  # fmt: skip
        lim = _limit_array(env, name)
        if lim is None:
            continue
        for k, i in enumerate(axes):
            if not np.isfinite(lim[i]):
                continue
            key = "accel_z" if name == "accel" and i == 2 else name
            if name == "accel" and i < 2:
                key = "accel_xy"
            base = np.abs(qb[name][:, i]) + ctx["bb"][name][:, i]
            b = envelope_bounds(lim[i] * scale.get(key, 1.0), base)
            lo[:, c * m + k], hi[:, c * m + k] = -b, b
    box: OutputBox | None = ctx["box"]
    if box is not None and box.any:
        for k, i in enumerate(axes):
            lo[1:, k] = box.lo[i] - ctx["r0"][i]
            hi[1:, k] = box.hi[i] - ctx["r0"][i]
    return lo, hi


def _solve_groups(model: DiscreteSS, ctx: dict, scale: dict[str, float], solver: str) -> NDArray:
    from pmol.limits._receding import axis_groups
    from pmol.limits._tracking import solve_tracking_qp

    dt, N, dev, s_hat = model.dt, ctx["N"], ctx["dev"], ctx["s_hat"]
    out = np.zeros((N, 3))
    for axes, sub in axis_groups(model):
        m = len(axes)
        Ga = flight_channels(sub, dt)
        y_b = sub.run(dev[:, axes])
        y0 = np.hstack([y_b, _diff(y_b, dt, 1), _diff(y_b, dt, 2), dev[:, axes] - y_b,
                        np.zeros((N, 3 * m))])  # fmt: skip
        target = np.zeros_like(y0)
        if ctx["objective"] == "tracking":
            target[:, :m] = dev[:, axes]
        else:
            target[:, :m] = y_b + sub.run(s_hat[:, axes])
        w = np.zeros(7 * m)
        w[:m] = 1.0
        w[4 * m : 5 * m] = math.sqrt(RATE_WEIGHT) * dt
        sw = np.ones((N, 7 * m))
        sw[0, :m] = 0.0
        lo, hi = _group_bounds(ctx, axes, scale)
        scale_obj = max(float(np.sum(target[1:, :m] ** 2)), 1e-12)
        extra = {} if ctx["max_shift"] is None else {"max_shift": ctx["max_shift"]}
        failure: Exception | None = None
        for name in dict.fromkeys([solver, *FALLBACK]):
            try:
                sol = solve_tracking_qp(
                    Ga, target, dt, y0=y0, weight=w, lam=1e-9 * scale_obj / N, y_min=lo,
                    y_max=hi, sample_weight=sw, solver=name, **extra,
                )  # fmt: skip
                break
            except (InputError, LearningError, OptionalDependencyError) as exc:
                failure = exc  # the zero shift meets every bound: the next solver
        else:
            raise LearningError(f"no solver solved the repair QP ({failure})")
        out[:, axes] = sol.shift
    return out


def _binding(check: FlightCheck) -> dict[str, float]:
    """The limits the repaired flight reaches (within 0.5 %): ``{limit: peak / bound}``."""
    out = {k: v for k, v in check.excess.items() if k != "geofence" and v >= 0.995}
    if check.excess.get("geofence", -1.0) >= -1e-6:
        out["geofence"] = 1.0
    return out


def repair_shift(model: DiscreteSS, route: ArrayLike, shift: ArrayLike,
                 envelope: FlightEnvelope, **options: Any) -> FlightRepair:  # fmt: skip
    """The shift to fly: ``shift`` if its predicted flight keeps every limit, else the
    constrained optimum (module doc); refused when that optimum does not beat no shift.

    Parameters
    ----------
    model, route, shift, envelope
        As in :func:`check_flight`.
    **options
        ``start``, ``box``, ``uncertainty`` as in :func:`check_flight`; ``solver`` (a name
        in :data:`~pmol.limits.SOLVERS`, default ``"auto"``); ``axes`` (``(3,)`` mask of the
        axes whose tracking error counts, default all).

    Returns
    -------
    FlightRepair
    """
    from pmol.limits._solve import DEFAULT_SOLVER

    options = dict(options)
    solver = options.pop("solver", None) or DEFAULT_SOLVER
    axes = options.pop("axes", None)
    max_shift = options.pop("max_shift", None)
    objective = options.pop("objective", "nearest")
    mask = np.ones(3, bool) if axes is None else np.asarray(axes, dtype=bool).reshape(3)
    r = np.asarray(route, dtype=float)
    s_hat = np.nan_to_num(np.asarray(shift, dtype=float))
    start = options.get("start")
    r0 = r[0] if start is None else np.asarray(start, dtype=float).reshape(3)
    dev = r - r0
    dt = model.dt

    def rms(s):
        return _rms((dev - model.run(dev + s))[:, mask])

    force = bool(options.pop("force", False))
    before = check_flight(model, r, s_hat, envelope, **options)
    e_given, e_none = rms(s_hat), rms(np.zeros_like(s_hat))
    if before.ok and not force:
        return FlightRepair(s_hat, "not needed", before, before, {}, e_given, e_given, e_none)
    qb = exempt_quantities(model, dev, np.zeros_like(dev))
    unc = options.get("uncertainty")
    bb = {k: (_band(v, dt, unc) if k in ("speed", "accel", "lead") else np.zeros_like(v))
          for k, v in qb.items()}  # fmt: skip
    ctx = dict(env=envelope, qb=qb, bb=bb, N=r.shape[0], box=options.get("box"), r0=r0,
               dev=dev, s_hat=s_hat, max_shift=max_shift,
               objective=objective)  # fmt: skip
    scale: dict[str, float] = {}
    s, check = s_hat, before
    for _ in range(REPAIR_ROUNDS + 1):
        try:
            s = _solve_groups(model, ctx, scale, solver)
        except (InputError, LearningError) as exc:
            return _refused(s_hat, before, e_given, e_none, f"the repair QP failed ({exc})")
        check = check_flight(model, r, s, envelope, **options)
        if check.ok:
            break
        _tighten(scale, check)
    if not check.ok:  # scaled back towards no shift (which keeps every limit) as far as needed
        s, check = _scaled_back(model, r, s, envelope, options)
    e_rep = rms(s)
    if not check.ok:
        return _refused(
            s_hat,
            before,
            e_given,
            e_none,
            "its constrained optimum still breaks " + "; ".join(check.breaches),
        )
    if e_rep >= e_none:
        return _refused(s_hat, before, e_given, e_none,
                        f"the nearest shift within the limits does not beat no shift "
                        f"(predicted RMS error {e_rep:.4g} m with it, {e_none:.4g} m "
                        "without)")  # fmt: skip
    return FlightRepair(s, "repaired", check, before, _binding(check), e_given, e_rep, e_none)


def _scaled_back(model, r, s, envelope, options) -> tuple[NDArray, FlightCheck]:
    """The largest ``alpha s`` (``0 <= alpha <= 1``, bisection) whose predicted flight keeps
    the envelope: the zero shift does (the limits exempt the flight without a shift)."""
    lo, hi = 0.0, 1.0
    best = check_flight(model, r, 0.0 * s, envelope, **options)
    for _ in range(SCALE_STEPS):
        mid = 0.5 * (lo + hi)
        c = check_flight(model, r, mid * s, envelope, **options)
        if c.ok:
            lo, best = mid, c
        else:
            hi = mid
    return lo * s, best


def _tighten(scale: dict[str, float], check: FlightCheck) -> None:
    """Tighten, in place, the bounds of the QP whose limits the full check still finds
    broken (the tilt couples the axes: its tangent's ratio scales the horizontal
    acceleration, and the vertical one a little)."""
    for name, ratio in check.excess.items():
        if ratio <= 1 + FLIGHT_TOL or name == "geofence":
            continue
        if name == "tilt":
            val, lim = check.peaks["tilt"]
            r = math.tan(math.radians(min(val, 89.0))) / math.tan(math.radians(lim))
            changes = {"accel_xy": r * 1.01, "accel_z": 1.05}
        elif name == "accel":
            changes = {"accel_xy": ratio * 1.001, "accel_z": ratio * 1.001}
        else:
            changes = {name: ratio * 1.001}
        for key, f in changes.items():
            scale[key] = scale.get(key, 1.0) / f


def _refused(s_hat, before, e_given, e_none, reason) -> FlightRepair:
    zero = np.zeros_like(s_hat)
    return FlightRepair(zero, "refused", before, before, {}, e_given, e_none, e_none, reason)
