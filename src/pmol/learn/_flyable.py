"""The flyable shift: the constrained update of one axis on the flight it will produce.

:func:`flyable_shift` solves ``min sum_k w_k |e_k - (G d)_k|^2 + lam |d|^2`` with the shift's
rate penalised (a first-order roll-off at :data:`RATE_OVER_BAND` times the top of the band it
is learned in, :func:`learn_top`), subject to the vehicle's
:class:`~pmol.limits.FlightEnvelope` on the predicted flight (its speed, acceleration, the
setpoint's lead on it) and on the shift's own rates, through the one QP path
(:func:`pmol.limits.solve_tracking_qp`) with the model augmented by the envelope's channels
(:func:`pmol.limits.flight_channels`); on a grid
decimated to what the band needs (:func:`qp_step`), the shift then interpolated (a C2
cubic spline) and scaled back where the route's grid needs it (:func:`fine_scale`).
:func:`route_parts` finds the ground and the take-off climb of a route.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError, LearningError, OptionalDependencyError
from pmol.learn._light import LightModel
from pmol.limits import (
    DEFAULT_SOLVER,
    FlightEnvelope,
    envelope_bounds,
    flight_channels,
    flight_quantities,
    solve_tracking_qp,
)
from pmol.lti import DiscreteSS
from pmol.validate import AXES

__all__ = ["flyable_shift", "smooth", "learn_top", "bandwidth", "qp_step",
           "route_parts",
    "fine_scale",
    "QP_FALLBACK",
    "FINE_SLACK",
    "CLIMB_MAX", "STEP_MIN", "BASE_SMOOTH_HZ", "RATE_OVER_BAND", "QP_OVERSAMPLE",
           "QP_DT_MAX", "BAND_OVER_LOOP"]  # fmt: skip

#: Low-pass (Hz) of the last flight's positions where they bound the predicted flight
#: (speed, acceleration): its measurement noise differentiated is not the vehicle's.
BASE_SMOOTH_HZ = 5.0
#: Solvers tried, in order, after the one asked for, where a solver fails on a problem the
#: flown shift (feasible by construction) shows to be feasible, or stops short of its
#: tolerance.
QP_FALLBACK = ("ocp", "piqp", "clarabel")
#: On the route's grid, a bound the flown shift already meets or was relaxed to may be
#: exceeded by this fraction of the limit (the QP's grid samples the flight more coarsely).
FINE_SLACK = 0.02
#: A take-off climb lasts at most this long (s) after the route's height stops rising.
CLIMB_MAX = 5.0
#: A change of the route by more than this (m) within 0.05 s is a step.
STEP_MIN = 0.1


def smooth(x: NDArray, dt: float, fc: float) -> NDArray:
    from scipy.signal import butter, sosfiltfilt

    if x.size < 16 or fc >= 0.45 / dt:
        return x
    sos = butter(2, fc * 2 * dt, output="sos")
    return sosfiltfilt(sos, x)


#: The shift's rate is penalised as a first-order roll-off at this many times the top of
#: the band it is learned in: no content where no loop responds (no chattering), and none
#: lost where it does.
RATE_OVER_BAND = 4.0
#: The QP runs on a grid whose Nyquist frequency is at least this many times the top of
#: the band it learns in (the shift is then interpolated to the route's grid, C1).
QP_OVERSAMPLE = 10.0
#: ... and never coarser than this (s; the route's own grid where it is as coarse: a shift
#: interpolated from a coarser grid breaks the envelope between its knots, measured).
QP_DT_MAX = 0.01


#: The shift is learned up to this many times the loop's bandwidth (above it the loop
#: barely responds: a shift there is large and does little).
BAND_OVER_LOOP = 5.0


def learn_top(band_hi: float, model: LightModel, dt: float) -> float:
    """The top of the band a shift is learned in (Hz): the repeating band's top, at most
    :data:`BAND_OVER_LOOP` times the loop's bandwidth (the -6 dB frequency of ``model``;
    for a pure delay, the band's top alone)."""
    return float(min(max(min(band_hi, BAND_OVER_LOOP * bandwidth(model, dt)), 0.1), 0.5 / dt))


def bandwidth(model: LightModel, dt: float) -> float:
    """The loop's bandwidth (Hz): where its gain falls to half, or where its phase lag
    reaches 90 degrees if that comes first (a dead time: ``1 / (4 tau)``)."""
    f = np.logspace(-3, np.log10(0.5 / dt), 400)
    h = model.frequency_response(f)
    bad = np.flatnonzero(
        (np.abs(h) < 0.5 * abs(model.dc_gain)) | (np.unwrap(np.angle(h)) < -np.pi / 2)
    )
    return float(f[bad[0]]) if bad.size else 0.5 / dt


def qp_step(dt: float, band_hi: float, model: LightModel) -> int:
    """Decimation of the QP's grid: the shift is learned in ``[0, f_top]``
    (:func:`_learn_top`), so a grid with Nyquist ``QP_OVERSAMPLE`` times that loses
    nothing and costs a fraction."""
    top = learn_top(band_hi, model, dt)
    q = int(np.floor(0.5 / (dt * QP_OVERSAMPLE * top)))
    q = min(q, int(np.floor(QP_DT_MAX / dt + 1e-9)))
    return max(q, 1)


@dataclass(frozen=True)
class AxisTarget:
    """What one axis's shift is learned for, on the route's samples (``(M,)`` each).

    Attributes
    ----------
    error
        The error to cancel (m): the repeating error.
    weight
        Its weight per sample (0: out of the objective).
    route
        The route (m).
    base
        The last flight's positions (m): the flight without a new shift.
    prev
        The shift the last flight flew (m).
    ground
        Samples on the ground (no shift).
    """

    error: NDArray
    weight: NDArray
    route: NDArray
    base: NDArray
    prev: NDArray
    ground: NDArray


def flyable_shift(
    model: LightModel,
    target: AxisTarget,
    env: FlightEnvelope,
    i: int,
    dt: float,
    band_hi: float,
    *,
    lam: float = 1e-6,
    solver: str | None = None,
) -> tuple[NDArray, dict[str, int]]:
    """The constrained shift of axis ``i`` (module doc) and the limits that bind.

    Solved on a grid of ``q dt`` (:func:`qp_step`), the shift then interpolated (a C2
    cubic spline) to the route's grid.

    Parameters
    ----------
    model
        The axis's light model (the learning filter's inverse).
    target
        The error to cancel and the flight it is cancelled on.
    env
        The vehicle's envelope.
    i
        The axis (0, 1, 2: x, y, z).
    dt
        Sample period (s).
    band_hi
        Top of the band the error repeats in (Hz).
    lam, solver
        Weight of ``|d|^2`` (relative) and the QP solver.

    Returns
    -------
    shift : ndarray, shape (M,)
        The new shift (m), ``prev`` plus the update.
    binding : dict
        ``{limit: samples}`` of the envelope limits active.
    """
    from scipy.interpolate import CubicSpline

    e, w, route, base = target.error, target.weight, target.route, target.base
    prev, ground = target.prev, target.ground
    M = e.size
    q = qp_step(dt, band_hi, model)

    dtc = q * dt
    kc = np.arange(0, M, q)
    if kc[-1] != M - 1:
        kc = np.r_[kc, M - 1]  # the last sample too (a shorter last step is interpolated)
    fc = 0.25 / dtc
    ec = smooth(e, dt, fc)[kc]
    G = dataclasses.replace(model, dt=dtc).discrete(name=f"{AXES[i]} model")
    Ga = flight_channels(G, dtc)  # [y, dy, d2y, lead, dd/dt, d2d/dt2, d]
    prevc = prev[kc]
    free = G.run(prevc[:, None])[:, 0]
    yb = smooth(base, dt, min(BASE_SMOOTH_HZ, fc))[kc] - free  # the flight without a shift
    rc = route[kc]
    Mc = kc.size
    vel = np.r_[0.0, np.diff(yb)] / dtc
    acc = np.r_[0.0, 0.0, np.diff(yb, 2)] / dtc**2
    y0 = np.column_stack([yb, vel, acc, rc - yb, np.zeros((Mc, 3))])
    vel_base = vel + np.r_[0.0, np.diff(free)] / dtc
    acc_base = acc + np.r_[0.0, 0.0, np.diff(free, 2)] / dtc**2
    lead_base = rc + prevc - (yb + free)
    lo = np.full((Mc, 7), -np.inf)
    hi = np.full((Mc, 7), np.inf)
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
    target = np.column_stack([y0[:, 0] + free + ec, np.zeros((Mc, 6))])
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
    f_top = learn_top(band_hi, model, dt)

    mu_rate = (1.0 / (2.0 * np.pi * RATE_OVER_BAND * f_top * dtc)) ** 2
    weight = np.array([1.0, 0.0, 0.0, 0.0, np.sqrt(mu_rate) * dtc, 0.0, 0.0])  # on dd
    sw = np.column_stack([wc, np.zeros((Mc, 3)), np.ones(Mc), np.zeros((Mc, 2))])
    # the shift itself: the flown one on the ground and at the first sample (the vehicle
    # flies the route from there: the shift starts from it)
    fixed = gc.copy()
    fixed[0] = True
    lo[fixed, 6] = prevc[fixed] - 1e-9
    hi[fixed, 6] = prevc[fixed] + 1e-9
    args = dict(
        y0=y0, s_prev=prevc[:, None], weight=weight, lam=lam * scale / max(Mc, 1),
        ref=np.zeros((Mc, 1)), start=np.zeros(1), y_min=lo, y_max=hi, sample_weight=sw,
        **limits,
    )  # fmt: skip
    sol = None
    ran: set[str] = set()  # the solvers that ran ("auto" resolved): none is tried twice
    for name in dict.fromkeys([solver or DEFAULT_SOLVER, *QP_FALLBACK]):
        if name in ran:
            continue
        try:
            got = solve_tracking_qp(Ga, target, dtc, solver=name, **args)
        except (InputError, LearningError, OptionalDependencyError):
            continue  # a solver that fails on a problem the flown shift meets: the next one
        ran.update(got.solver.solver.split(", "))
        if got.solver.status == "solved":
            sol = got
            break
        # short of its tolerance (inaccurate, its iteration limit): the next solver, the
        # lowest objective so far kept (on a 0.3 s dead time PIQP and Clarabel both stopped
        # "inaccurate" at a quarter of the shift that the Riccati solver found in 18 steps)
        if sol is None or got.objective < sol.objective:
            sol = got
    if sol is None:  # the flown shift keeps every bound: keep it
        return prev.copy(), {"no solver solved the QP: the flown shift is kept": 1}
    sc = np.where(gc, prevc, sol.shift[:, 0])
    s = CubicSpline(kc * dt, sc, bc_type="clamped")(np.arange(M) * dt)
    # the envelope on the route's own grid: the interpolated shift is scaled back towards
    # the flown one (which keeps it: every bound holds there or was relaxed to it) as far
    # as any bound needs (exact: every quantity is affine in the scale)
    alpha = fine_scale(model, s, prev, route, base, env, i, dt, fc=min(BASE_SMOOTH_HZ, fc))
    s = prev + alpha * (s - prev)
    binding = {} if alpha >= 1.0 - 1e-6 else {f"scaled to {alpha:.3f} on the route's grid": 1}
    for name, j in names:
        n_act = int(np.sum(np.abs(sol.outputs[:, j]) >= 0.999 * hi[:, j]))
        if n_act:
            binding[name] = n_act
    for a in sol.activity:
        if a.bound in ("max_speed", "max_accel") and a.active_samples:
            binding["shift_" + a.bound[4:]] = a.active_samples
    return s, binding


def fine_scale(model: LightModel, s: NDArray, prev: NDArray, route: NDArray, base: NDArray,
               env: FlightEnvelope, i: int, dt: float, fc: float = BASE_SMOOTH_HZ
               ) -> float:  # fmt: skip
    """The largest ``alpha`` in [0, 1] for which ``prev + alpha (s - prev)`` keeps the
    envelope on the route's grid (bounds relaxed where the flown shift exceeds them).

    ``fc`` (Hz) is the low pass of the last flight's positions, as the QP's (its noise
    differentiated is not the vehicle's: on a 10 Hz log, unfiltered, it scaled good shifts
    back to a fifth)."""
    G = model.discrete()
    yb = smooth(base, dt, fc) - G.run(prev[:, None])[:, 0]
    q0, q1 = (_quantities(G, d, yb, route, dt) for d in (prev, s))
    limits = {"speed": env.speed, "accel": env.axis_accel(i), "lead": env.lead,
              "shift_speed": env.shift_speed, "shift_accel": env.shift_accel}  # fmt: skip
    alpha = 1.0
    for name, lim in limits.items():
        if lim is None:
            continue
        skip = 2 if name in ("speed", "accel") else 0  # not differences of the flight yet
        a, b = q0[name][skip:, 0], q1[name][skip:, 0]
        bound = envelope_bounds(lim, a) + FINE_SLACK * lim
        step = b - a
        with np.errstate(divide="ignore", invalid="ignore"):
            up = np.where(step > 0, (bound - a) / step, np.inf)
            dn = np.where(step < 0, (-bound - a) / step, np.inf)
        alpha = min(alpha, float(np.min(np.minimum(up, dn), initial=np.inf)))
    return float(np.clip(alpha, 0.0, 1.0) * (1.0 - 1e-9))


def _quantities(G: DiscreteSS, s: NDArray, yb: NDArray, route: NDArray, dt: float) -> dict:
    """The envelope's quantities (:func:`pmol.limits.flight_quantities`, one axis) of the
    shift ``s`` (``(M,)`` m) through ``G`` on the flight ``yb`` without a shift."""
    y = yb + G.run(s[:, None])[:, 0]

    def col(v):  # the axis in the first column (the others, and the tilt, unused)
        return np.column_stack([v, np.zeros((v.size, 2))])

    return flight_quantities(col(y), col(route + s - y), col(s), dt)


def route_parts(route: NDArray, dt: float, base: NDArray) -> tuple[NDArray, NDArray]:
    """``ground`` (samples before the route's take-off: no shift) and ``climb`` (the
    take-off, until the vehicle first reaches the route's height: out of the objective on
    every axis; a take-off is flown, not tracked: ground effect, skids), ``(M,)`` bool.

    The take-off is where the route's height first rises more than :data:`STEP_MIN` m
    above where the vehicle starts (``base``: the last flight's positions placed on the
    route, ``(M, 3)``, NaN where uncovered), in the route's first third: a jump or a ramp.
    Samples before it with the route held at its first height are the ground. The climb
    ends when the route's height has stopped rising (no faster than 1 cm/s for 0.2 s) and
    the vehicle first reaches it (or settles below it: its height still to 1 cm over
    0.2 s for 0.5 s), at most :data:`CLIMB_MAX` s later. What follows (an overshoot, its
    settling) repeats and is learned.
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
    # or it has settled below (a vehicle that holds an offset): its height moved less than
    # 1 cm in 0.2 s for 0.5 s
    lag = max(int(round(0.2 / dt)), 1)
    still = np.abs(bz[top + lag :] - bz[top : bz.size - lag]) < 0.01
    hold_s = max(int(round(0.5 / dt)), 1)
    run_len = np.convolve(still.astype(float), np.ones(hold_s), "valid") >= hold_s - 0.5
    settled = np.flatnonzero(run_len)
    most = int(round(CLIMB_MAX / dt))  # a vehicle that never gets there: its climb is over
    ends = [most] + [int(v[0]) + extra for v, extra in ((reached, 0), (settled, lag + hold_s))
                     if v.size]  # fmt: skip
    end = top + min(ends)
    climb[k:end] = True
    return ground, climb
