r"""Per-sample limits for live flight: a setpoint governor that is feasible by construction.

A live target receives its shift sample by sample; whatever arrives (a jump, NaN,
nothing), its commanded setpoint ``c = r + s`` must keep, per axis and at every sample,

* ``|s[t]| <= max_shift``,
* ``|c[t] - c[t-1]| / dt <= max_speed``,
* ``|c[t] - 2 c[t-1] + c[t-2]| / dt^2 <= max_accel``,

with ``c[-1] = c[-2] = start`` (at rest at the start point), exactly as
:func:`pmol.limits.setpoint_quantities` evaluates them (zero tolerance).

**Assumption on the route.** The route keeps the speed limit and an acceleration bound
``route_accel < max_accel`` (both counted from rest at ``start``). It is checked when the
route is given to the constructor (refused with the field named otherwise) and, sample
by sample, on the references that arrive.

**Invariant.** Write per sample ``V = max_speed dt``, ``A = max_accel dt^2``, the
relative braking authority ``B = (max_accel - route_accel) dt^2 > 0``, and for the shift
``s`` its relative velocity ``w[t] = s[t] - s[t-1]``. With ``D(w) = sum_{k>=1} max(|w| -
k B, 0)`` (the distance the shift still moves while ``|w|`` is brought to zero at ``B``
per sample), the governor keeps, after every sample,

.. math::  -a \le s[t] - D(w[t])\,[w<0] \quad\text{and}\quad s[t] + D(w[t])\,[w>0] \le a .

*Why it can always be kept.* Take ``w >= 0`` (the other sign is symmetric) and brake:
``c[t+1] = c[t] + u_r[t+1] + w'`` with ``w' = max(w - B, 0)`` (``u_r`` the route's
velocity per sample). Its acceleration is ``Δu_r + (w' - w)``, within
``[-(route_accel dt^2 + B), route_accel dt^2]``, inside ``[-A, A]``. Where its velocity
``u_r + w'`` exceeds ``V``, take ``c[t+1] = c[t] + V`` instead: the relative velocity
``V - u_r`` is then in ``[0, w')`` (the route keeps ``|u_r| <= V``) and the acceleration
lies between 0 and the braking step's. Either way ``s + w_new + D(w_new) <= s + w' +
D(w') = s + D(w)``, so the invariant holds again, and ``|s| <= a`` with it. Once
``w = 0`` the setpoint follows the route at a constant shift, which keeps every limit
because the route does. So among the setpoints that meet the three limits at sample
``t`` there is always one that keeps the invariant, whatever the route does next within
its bounds; the governor picks the one closest to what was asked.

**Choice.** ``s[t]`` is the desired shift when it is in that interval (a smooth,
feasible desired shift passes through unchanged, bit for bit). Otherwise the shift moves
towards it along the braking curve of the same ``D`` (the fastest approach that can stop
on the target without overshooting, then clipped to the interval), and takes it again
once it is within one braking step, so a step in the desired shift is followed without
chatter and reached exactly. When the desired shift
is unavailable (``None``) or not finite, the target is 0: the shift ramps to zero within
the limits, with no jump, and stays there.

Rounding: the invariant is kept for a shift bound and a braking authority shrunk by a
relative ``1e-9``, and every choice is re-checked with the exact expressions of the
limits; one that fails by a last-ulp effect is moved by a few ulp until it passes (the
shrunk shift bound leaves the room for that). A route that breaks its bounds is counted
(``counts.route_faults``); the speed and acceleration limits still hold then, the shift
limit is kept wherever it still can be.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError
from pmol.limits._problem import setpoint_quantities
from pmol.validate import sample_period

_SHRINK = 1e-9


@dataclass
class GovernorCounts:
    """What the governor saw: samples, unavailable or non-finite desired shifts, clipped ones."""

    samples: int = 0
    unavailable: int = 0
    nonfinite: int = 0
    limited: int = 0
    route_faults: int = 0
    nudged: int = 0
    notes: list[str] = field(default_factory=list)


def _braking_inverse(d: float, B: float) -> float:
    """Largest relative velocity ``u`` whose move plus braking distance ``u + D(u)`` is ``d``.

    ``F(u) = u + D(u)`` is piecewise linear and increasing: on ``[m B, (m + 1) B)`` it is
    ``(m + 1) u - B m (m + 1) / 2``. For ``d < 0`` the answer is ``d`` (move back).
    """
    if d <= 0.0:
        return d
    m = int((math.sqrt(1.0 + 8.0 * d / B) - 1.0) / 2.0)
    while m > 0 and B * m * (m + 1) / 2.0 > d:
        m -= 1
    while B * (m + 1) * (m + 2) / 2.0 <= d:
        m += 1
    return (d + B * m * (m + 1) / 2.0) / (m + 1)


class SetpointGovernor:
    """Keeps the commanded setpoint within its limits, sample by sample (module doc).

    Parameters
    ----------
    dt
        Sample period (s).
    max_shift, max_speed, max_accel
        The ``[limits]`` (m, m/s, m/s^2), the same on every axis; all three are needed.
    start
        The commanded setpoint before the flight, where the vehicle rests (m, ``(k,)``).
    route
        The planned route ``(N, k)`` (m), if known: its speed and acceleration (from rest
        at ``start``) are checked against the limits and its largest acceleration is the
        route bound.
    route_accel
        The route's acceleration bound (m/s^2, ``< max_accel``) when ``route`` is not given
        (default ``max_accel / 2``).

    Raises
    ------
    InputError
        Naming ``limits.max_speed`` or ``limits.max_accel`` where the route breaks the
        assumption, or a bad argument.
    """

    def __init__(
        self,
        dt: float,
        max_shift: float,
        max_speed: float,
        max_accel: float,
        start: ArrayLike,
        *,
        route: ArrayLike | None = None,
        route_accel: float | None = None,
    ) -> None:
        dt = sample_period("dt", dt)
        given = {"limits.max_shift": max_shift, "limits.max_speed": max_speed,
                 "limits.max_accel": max_accel}  # fmt: skip
        for name, v in given.items():
            if not (isinstance(v, (int, float, np.floating)) and math.isfinite(v) and v > 0):
                raise InputError(name, "a positive finite number", v)
        self.dt = float(dt)
        self.max_shift, self.max_speed, self.max_accel = (
            float(max_shift), float(max_speed), float(max_accel),
        )  # fmt: skip
        st = np.asarray(start, dtype=float).ravel()
        if st.size < 1 or not np.all(np.isfinite(st)):
            raise InputError("start", "a finite point in m", start)
        self.k = st.size
        if route is not None:
            ra = np.asarray(route, dtype=float)
            if ra.ndim != 2 or ra.shape[1] != self.k or not np.all(np.isfinite(ra)):
                raise InputError("route", f"a finite array of shape (N, {self.k})", ra.shape)
            q = setpoint_quantities(ra, np.zeros_like(ra), self.dt, st)
            sp, ac = float(np.max(np.abs(q["max_speed"]))), float(np.max(np.abs(q["max_accel"])))
            if sp > self.max_speed:
                raise InputError(
                    "limits.max_speed", f"at least the route's own speed {sp:.6g} m/s",
                    self.max_speed, hint="the governor lets the setpoint follow the route",
                )  # fmt: skip
            if ac >= self.max_accel:
                raise InputError(
                    "limits.max_accel",
                    f"more than the route's own acceleration {ac:.6g} m/s^2 (from rest at the "
                    "start point)",
                    self.max_accel,
                    hint="the difference is the authority left to brake the shift",
                )
            route_accel = ac
        elif route_accel is None:
            route_accel = self.max_accel / 2.0
        ra_ = float(route_accel)
        if not (math.isfinite(ra_) and 0 <= ra_ < self.max_accel):
            raise InputError("route_accel", f"a bound in [0, max_accel = {max_accel})", ra_)
        self.route_accel = ra_
        dt2 = self.dt**2
        # per-sample bounds; the shift's is shrunk a little, which leaves room for rounding
        # (the exact check of every choice decides)
        self._a = self.max_shift * (1.0 - _SHRINK)
        self._V = self.max_speed * self.dt
        self._A = self.max_accel * dt2
        self._Ar = ra_ * dt2
        # braking authority left by the route (a little less, for rounding)
        self._B = (self._A - self._Ar) * (1.0 - _SHRINK)
        if not self._B > 0:
            raise InputError("route_accel", f"a bound below max_accel = {max_accel}", ra_)
        self._dt2 = dt2
        self.counts = GovernorCounts()
        self._c1 = st.tolist()  # c[t-1]
        self._c2 = st.tolist()  # c[t-2]
        self._r1 = st.tolist()  # r[t-1] (at rest at the start before the flight)
        self._r2 = st.tolist()
        self._s1 = [0.0] * self.k  # s[t-1]
        self._approach = [False] * self.k  # the last sample was limited

    @property
    def shift(self) -> NDArray[np.float64]:
        """The last commanded shift (m)."""
        return np.array(self._s1)

    @property
    def setpoint(self) -> NDArray[np.float64]:
        """The last commanded setpoint ``c = r + s`` (m)."""
        return np.array(self._c1)

    def step(
        self,
        ref_t: ArrayLike,
        desired_shift_t: ArrayLike | None = None,
        ref_ahead: ArrayLike | None = None,
    ) -> NDArray[np.float64]:
        """The shift to command at this sample.

        Parameters
        ----------
        ref_t
            The route at this sample ``(k,)`` (m, finite).
        desired_shift_t
            The shift the learner asks for ``(k,)`` (m), or ``None`` when it is silent; a
            non-finite value counts as unavailable. Unavailable: the shift ramps to zero.
        ref_ahead
            The route's next samples ``(h, k)`` (m), if known: checked against the route
            assumption (a fault counted before it arrives).

        Returns
        -------
        ndarray, shape (k,)
            The shift ``s[t]``; ``ref_t + s[t]`` meets every limit.
        """
        r = np.asarray(ref_t, dtype=float).ravel()
        if r.size != self.k or not np.all(np.isfinite(r)):
            raise InputError("ref_t", f"a finite point of {self.k} coordinates in m", ref_t)
        cnt = self.counts
        cnt.samples += 1
        goal = None
        if desired_shift_t is None:
            cnt.unavailable += 1
        else:
            g = np.asarray(desired_shift_t, dtype=float).ravel()
            if g.size != self.k:
                raise InputError("desired_shift_t", f"{self.k} coordinates in m or None", g.size)
            if np.all(np.isfinite(g)):
                goal = g.tolist()
            else:
                cnt.nonfinite += 1
        if ref_ahead is not None:
            self._check_ahead(r, ref_ahead)
        out = []
        limited = False
        for j in range(self.k):
            gj = 0.0 if goal is None else goal[j]
            s, lim = self._axis(j, float(r[j]), gj)
            limited |= lim
            out.append(s)
        cnt.limited += int(limited and goal is not None)
        return np.array(out)

    def _axis(self, j: int, r: float, g: float) -> tuple[float, bool]:
        a, V, A, B = self._a, self._V, self._A, self._B
        c1, c2, r1, r2, e1 = self._c1[j], self._c2[j], self._r1[j], self._r2[j], self._s1[j]
        u_r = r - r1
        if abs(u_r / self.dt) > self.max_speed or abs(u_r - (r1 - r2)) > self._Ar * (1 + 1e-9):
            self.counts.route_faults += 1
        # the three limits, as an interval of s = c - r
        lo = max(c1 - V, 2.0 * c1 - c2 - A) - r
        hi = min(c1 + V, 2.0 * c1 - c2 + A) - r
        blo, bhi = max(lo, -a), min(hi, a)
        # the invariant: what is left to brake the shift before +-a
        slo = max(blo, e1 - _braking_inverse(a + e1, B))
        shi = min(bhi, e1 + _braking_inverse(a - e1, B))
        if slo > shi:  # rounding (or a route fault): the limits first, the invariant after
            if blo <= bhi:
                slo, shi = blo, bhi
            elif blo - bhi <= 1e-12 * (abs(r) + V + a):  # empty by rounding: the exact check
                slo = shi = min(max(0.5 * (blo + bhi), -a), a)  # nudges within the box's slack
            else:  # the route broke its bounds: keep the speed and acceleration limits
                slo, shi = lo, hi
        # pass the desired shift through where allowed; while approaching a target (after a
        # limited sample) only from within one braking step, so that it is reached at rest
        near = not self._approach[j] or abs(g - e1) <= B
        if slo <= g <= shi and near:
            s, limited = g, False
        else:
            if g > e1:
                want = e1 + _braking_inverse(g - e1, B)
            elif g < e1:
                want = e1 - _braking_inverse(e1 - g, B)
            else:
                want = e1
            s, limited = min(max(want, slo), shi), True
        s = self._exact(j, r, s, slo, shi)
        self._approach[j] = limited
        c = r + s
        self._c2[j], self._c1[j] = c1, c
        self._r2[j], self._r1[j] = r1, r
        self._s1[j] = s
        return s, limited

    def _excess(self, j: int, r: float, s: float) -> tuple[float, float]:
        """Worst excess of the three limits on ``c = r + s`` (> 0: broken), evaluated as
        ``setpoint_quantities`` does, and the sign of the offending quantity."""
        c = r + s
        c1, c2 = self._c1[j], self._c2[j]
        d_now, d_prev = c - c1, c1 - c2
        speed = d_now / self.dt
        accel = (d_now - d_prev) / self._dt2
        worst, sign = -math.inf, 0.0
        for q, lim in ((s, self.max_shift), (speed, self.max_speed), (accel, self.max_accel)):
            ex = abs(q) - lim
            if ex > worst:
                worst, sign = ex, (1.0 if q > 0 else -1.0)
        return worst, sign

    def _exact(self, j: int, r: float, s: float, lo: float, hi: float) -> float:
        """``s``, or the nearest value (a few ulp away) that meets the limits exactly."""
        ex, sign = self._excess(j, r, s)
        if ex <= 0:
            return s
        self.counts.nudged += 1
        step = 4.0 * math.ulp(max(abs(r), abs(s), 1.0))
        for _ in range(60):
            t = s - sign * step  # every offending quantity grows with s in its sign
            if self._excess(j, r, t)[0] <= 0:
                return t
            step *= 2.0
        return min(max(0.5 * (lo + hi), lo), hi)  # pragma: no cover

    def _check_ahead(self, r: NDArray, ref_ahead: ArrayLike) -> None:
        ahead = np.asarray(ref_ahead, dtype=float)
        if ahead.ndim != 2 or ahead.shape[1] != self.k or not np.all(np.isfinite(ahead)):
            raise InputError("ref_ahead", f"a finite array of shape (h, {self.k})", ahead.shape)
        ext = np.vstack([self._r1, r, ahead])
        u = np.diff(ext, axis=0)
        du = np.diff(u, axis=0)
        if np.any(np.abs(u) > self.max_speed * self.dt) or np.any(
            np.abs(du) > self._Ar * (1 + 1e-6)
        ):
            note = "the route ahead breaks its speed or acceleration bound"
            if note not in self.counts.notes:
                self.counts.notes.append(note)
