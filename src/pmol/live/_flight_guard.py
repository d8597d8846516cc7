"""The physics guard live: every shift checked on the flight it produces, and repaired.

:class:`FlightPredictor` is the streaming form of :func:`pmol.limits.check_flight` for
one learning vehicle. It keeps the state of the target's model augmented with the
envelope's channels (:func:`pmol.limits.flight_channels`: the positions, their speed and
acceleration, the setpoint's lead, the shift's own rates) and advances it **once per
sample** with the shift sent, so that every quantity ``check_flight`` measures at sample
``i`` is known at sample ``i`` exactly (the flight without the shift, which the limits
exempt, is advanced the same way, a fixed horizon ahead).

A shift for sample ``i`` is accepted when the flight it produces keeps the envelope at
sample ``i`` **and** over a horizon after it if the vehicle then had to fly its fallback
(:class:`~pmol.live.ShiftFallback`: the shift held, then decayed to zero, the flight a
lost link gives): that horizon is what lets the guard brake in time (a speed or a
geofence is reached long after the setpoint that causes it). Every quantity is affine
in the shift of sample ``i``, so both checks are one matrix product per sample. A shift
that breaks a limit is **repaired**: projected (the nearest shift, Euclidean) onto the
shifts that keep every limit with a small ``margin`` (the tilt through a 16-sided inner
polygon of its cone), or, where that projection fails, moved from the shift the vehicle
flew last (which the previous check accepted) towards the learned one as far as the
limits allow. Never a NaN, never a jump beyond the shift's rate limits. The limits that
bind are counted by name (:meth:`FlightPredictor.status`), and so is a sample where the
flight breaks a limit that no shift could keep (the past made it unavoidable).

Limits the flight without the shift already exceeds, or that the route itself asks
for, bound the shift not to make it worse there, as in ``check_flight``. Where the
guard does not bind, the shift is sent unchanged: live equals batch.

**The uncertainty band.** Given a model uncertainty (``uncertainty``, a
:class:`~pmol.models.UncertaintyWeight`; :func:`node_guard` passes the scenario's
``[learning] uncertainty``), speed, accel, lead and tilt are checked with the band, as
``check_flight`` checks them: ``|q| + |W q| <= limit``, ``W`` the weight's high pass
``bound s / (s + wc)`` discretised by ``scipy.signal.bilinear`` and run causally from zero
at sample 0 (``w_n = b0 q_n + xi_n``, ``xi_(n+1) = g q_n + p xi_n``); the limits the
flight without the shift exceeds with its band exempt as there. For speed, accel and
lead ``W q`` is linear: the filter's state rides on the model's (9 more states), and
``|q| + |W q| <= A`` is ``U = q + W q`` and ``V = q - W q`` within ``[-A, A]``, 18 more
channel rows, affine in the shift, **exact** at the sample and over the horizon (O(1) a
sample; the repair projects onto them as onto the others). The tilt is not linear: at the
sample itself its band is exact, ``t + |b0 t + xi| <= T`` with ``xi`` the filter's state
from the tilts flown (the repair's cone takes the cap on ``t`` this gives, exact for
``b0 < 1``); at the horizon's points ``k`` the state is bounded, **conservatively**, from
``p^k xi`` and the largest tilt at the points before (``xi_k`` lies within
``p^k xi - lneg_k t_max, p^k xi + lpos_k t_max``; the tilts between points, as every
quantity's, are not checked). Cost, the guard stage per shift (check and
:meth:`~FlightPredictor.prepare`, best of 5 on a shared core, the 351-sample flight of
``tests/test_live_guard.py``): 73 us without the band, 91 us with it where nothing binds
(the check itself 1.4 and 1.7 us, in the prepared box); 59 us and 95 us with a speed limit
1 % above the flight's peak (8, then 29 shifts repaired).

:class:`FlightGuard` is the node's :class:`~pmol.live.ShiftGuard`: a predictor per
learning vehicle with a model and an envelope, :class:`~pmol.live.BoundGuard` for the
others; :func:`node_guard` builds the node's default.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError
from pmol.limits import G_ACCEL, FlightEnvelope, OutputBox, flight_channels
from pmol.live._guard import BoundGuard, ShiftFallback
from pmol.lti import DiscreteSS

__all__ = ["FlightPredictor", "FlightGuard", "node_guard", "guard_status", "GUARD_LIMITS"]

Vec3 = tuple[float, float, float]

#: The limits the guard checks, in the order of its counts.
GUARD_LIMITS = ("geofence", "speed", "accel", "lead", "shift_speed", "shift_accel", "tilt",
                "max_shift")  # fmt: skip
#: Relative tolerance of a quantity over its bound (that of :func:`pmol.limits.check_flight`).
TOL = 1e-6
#: Sides of the inner polygon of the tilt cone in the repair.
TILT_SIDES = 16
#: Samples of the flight without the shift computed at once (ahead of the horizon).
CHUNK = 32
#: Iterations of the repair's active-set projection, and of its bisection fallback.
PROJECT_ITERS = 40
BISECT_STEPS = 24
# the channel blocks of flight_channels (3 rows each): position, speed, accel, lead,
# shift_speed, shift_accel (the shift itself, block 6, is not checked)
_CH = 18
# the unit directions of the tilt cone's inner polygon in the repair, (TILT_SIDES, 2)
_SIDES = np.stack([np.cos(np.arange(TILT_SIDES) * 2 * np.pi / TILT_SIDES),
                   np.sin(np.arange(TILT_SIDES) * 2 * np.pi / TILT_SIDES)], axis=1)  # fmt: skip
_NAMES = ("geofence", "speed", "accel", "lead", "shift_speed", "shift_accel")
# with a band, the channel rows 18:36 are U = q + W q (9) and V = q - W q (9) of speed,
# accel and lead: |q| + |W q| <= A is U and V in [-A, A]; the name of each block of 3 rows
_BLOCK_NAMES = (0, 1, 2, 3, 4, 5, 1, 2, 3, 1, 2, 3)


def _band_filter(uncertainty: Any, dt: float) -> tuple[float, float, float, NDArray, NDArray]:
    """The uncertainty weight's high pass as :func:`pmol.limits.check_flight` applies it
    (:meth:`~pmol.models.UncertaintyWeight.high_pass`): ``(b0, p, g, b, a)``, the
    recursion ``w_n = b0 q_n + xi_n``, ``xi_(n+1) = g q_n + p xi_n`` (``lfilter``'s state)."""
    b, a = uncertainty.high_pass(dt)
    b0, b1, a1 = float(b[0]), float(b[1]), float(a[1])
    return b0, -a1, b1 - a1 * b0, b, a


def _banded_channels(model: DiscreteSS, dt: float, band: tuple | None) -> DiscreteSS:
    """The 18 channel rows of :func:`pmol.limits.flight_channels` and, with a band (from
    :func:`_band_filter`), the rows ``U``, ``V`` of speed, accel and lead, the filter's
    state (9) appended to the model's."""
    Ga = flight_channels(model, dt)
    A, B, C, D = Ga.A, Ga.B, Ga.C[:_CH], Ga.D[:_CH]
    if band is None:
        return DiscreteSS(A, B, C, D, dt, name=Ga.name)
    b0, p, g = band[:3]
    na, Cq, Dq = A.shape[0], C[3:12], D[3:12]
    eye, z = np.eye(9), np.zeros((na, 9))
    Ab = np.block([[A, z], [g * Cq, p * eye]])
    Bb = np.vstack([B, g * Dq])
    Cb = np.block([[C, np.zeros((_CH, 9))], [(1 + b0) * Cq, eye], [(1 - b0) * Cq, -eye]])
    Db = np.vstack([D, (1 + b0) * Dq, (1 - b0) * Dq])
    return DiscreteSS(Ab, Bb, Cb, Db, dt, name=f"{Ga.name} with the uncertainty band")


def _horizon_points(n: int) -> NDArray[np.int64]:
    """Sample offsets checked ahead: every one up to 8, then about 30 % apart, and ``n``
    (few rows: the products stay in the processor's caches)."""
    pts = list(range(min(n, 8) + 1))
    k = 8.0
    while k < n:
        k *= 1.3
        pts.append(min(int(round(k)), n))
    return np.unique(np.array(pts, dtype=np.int64))


def _tilt1(ax: float, ay: float, az: float) -> float:
    """:func:`_tilt` of one acceleration (plain floats)."""
    return math.degrees(math.atan2(math.hypot(ax, ay), max(G_ACCEL + az, 1e-9)))


def _tilt(ax, ay, az):
    """The tilt (deg) an acceleration needs: ``atan(|a_xy| / (g + a_z))``."""
    return np.degrees(np.arctan2(np.hypot(ax, ay), np.maximum(G_ACCEL + az, 1e-9)))


class _Plan:
    """One way on after a sample, checked with it: the rows ``K z + M s`` of the flight's
    channels at the sample offsets ``points`` (``"hold"``: the shift held; ``"fallback"``:
    the vehicle's fallback, held then decayed), ``tail`` s past its end."""

    __slots__ = ("kind", "horizon", "points", "K", "M", "accel_rows", "KM", "inv_w", "k_acc",
                 "live", "u_ma", "ma_z", "pk", "lpos", "lneg")  # fmt: skip

    def __init__(self, kind: str, Ga: DiscreteSS, dt: float, fb: ShiftFallback, tail: float,
                 band: tuple | None = None):  # fmt: skip
        self.kind = kind
        span = tail + (fb.hold + fb.decay if kind == "fallback" else 0.0)
        self.horizon = H = max(1, int(math.ceil(span / dt)))
        self.points = pts = _horizon_points(H)
        C, D = Ga.C, Ga.D
        ch = C.shape[0]
        # out(i + k) = C A^k z + [C sum_j A^(k-1-j) B f_j + D f_k] s, f the shift's profile
        na = Ga.A.shape[0]
        P, V = np.eye(na), np.zeros((na, 3))
        K, M, want = [], [], set(pts.tolist())
        for k in range(H + 1):
            f = 1.0 if k == 0 or kind == "hold" else fb.factor(k, dt)
            if k in want:
                K.append(C @ P)
                M.append(C @ V + D * f)
            V = Ga.A @ V + Ga.B * f
            P = Ga.A @ P
        npts = len(pts)
        self.K = np.vstack(K).reshape(npts, ch, na)
        self.M = np.vstack(M).reshape(npts, ch, 3)
        # the shift's rates are checked at the sample itself only: their rows further on
        # are zero (within any bound)
        self.K[1:, 12:18] = 0.0
        self.M[1:, 12:18] = 0.0
        self.K = self.K.reshape(npts * ch, na)
        self.M = self.M.reshape(npts * ch, 3)
        self.accel_rows = (np.arange(npts)[:, None] * ch + 6 + np.arange(3)).ravel()
        # for prepare(): one product gives the channels with a shift, and each row's reach
        # in a box of half-width 1 (its |M| row sum; inf where the shift has no part)
        self.KM = np.hstack([self.K, self.M])
        w = np.abs(self.M).sum(axis=1).reshape(npts, ch)
        with np.errstate(divide="ignore"):
            self.inv_w = np.where(w > 0, 1.0 / np.where(w > 0, w, 1.0), np.inf)
        self.k_acc = np.abs(self.M[self.accel_rows]).sum(axis=1).reshape(-1, 3)
        # for the repair: the rows the shift reaches, the tilt polygon's directions applied
        # to the accelerations' rows
        self.live = np.abs(self.M).max(axis=1) > 1e-12 * max(float(np.abs(self.M).max()), 1e-300)
        ma = self.M[self.accel_rows].reshape(-1, 3, 3)
        self.u_ma = np.einsum("sk,pkj->psj", _SIDES, ma[:, :2, :])
        self.ma_z = ma[:, 2, :]
        # the tilt's band at the points k: its filter state there is p^k xi_0 plus the
        # horizon's tilts weighted g p^m (m < k), within [-lneg, lpos] x their largest
        if band is not None:
            b0, p, g = band[:3]
            c = g * p ** np.arange(H + 1, dtype=float)
            cpos = np.concatenate([[0.0], np.cumsum(np.maximum(c, 0.0))])
            cneg = np.concatenate([[0.0], np.cumsum(np.maximum(-c, 0.0))])
            self.pk, self.lpos, self.lneg = p ** pts.astype(float), cpos[pts], cneg[pts]


class FlightPredictor:
    """The streaming physics guard of one learning vehicle (see the module doc).

    Parameters
    ----------
    model
        The vehicle's closed loop from setpoint to position ``(3, 3)`` (discrete, period
        ``dt``: a :class:`~pmol.models.VehicleModel`'s ``discrete``).
    envelope
        Its :class:`~pmol.limits.FlightEnvelope`.
    route_at
        ``route_at(i)``: its route at sample ``i`` (absolute, m), for ``0 <= i < length``.
    length
        Samples of the route.
    start
        Where it rests before the flight (m; the deviations are from it).
    options
        ``max_shift`` (m per axis, or None), ``box`` (an :class:`~pmol.limits.OutputBox`,
        the geofence), ``ahead`` (the flight checked after the sample: ``"hold"``, the shift
        held for ``tail`` s, default, or ``"fallback"``, the vehicle's fallback, held and
        decayed, then ``tail`` s), ``fallback`` (the vehicle's
        :class:`~pmol.live.ShiftFallback`), ``tail`` (s, default 0.5), ``margin``
        (relative, how far inside a limit a repaired shift is put, default 0.005),
        ``uncertainty`` (a :class:`~pmol.models.UncertaintyWeight`: speed, accel, lead and
        tilt are checked with its band, ``|q| + |W q|``, as in ``check_flight``; module
        doc), ``repair`` (default True; False: every finite shift is sent as given and
        only counted, in ``breaches``, where its flight breaks a limit at its sample).
    """

    def __init__(
        self,
        model: DiscreteSS,
        envelope: FlightEnvelope,
        route_at: Callable[[int], Vec3],
        length: int,
        start: Vec3,
        **options: Any,
    ) -> None:
        known = {"max_shift", "box", "fallback", "tail", "margin", "ahead", "uncertainty",
                 "repair"}  # fmt: skip
        unknown = set(options) - known
        if unknown:
            raise InputError("FlightPredictor", ", ".join(sorted(known)), sorted(unknown))
        if model.n_inputs != 3 or model.n_outputs != 3:
            raise InputError("model", "a (3, 3) closed loop", (model.n_outputs, model.n_inputs))
        self.envelope = envelope
        self.dt = dt = float(model.dt)
        self.route_at, self.length = route_at, int(length)
        self.start = np.asarray(start, dtype=float).reshape(3)
        ms = options.get("max_shift")
        self.max_shift = None if ms is None else float(ms)
        self.box: OutputBox | None = options.get("box")
        if self.box is not None and not self.box.any:
            self.box = None
        fb: ShiftFallback = options.get("fallback") or ShiftFallback()
        self.margin = float(options.get("margin", 0.005))
        tail = float(options.get("tail", 0.5))
        ahead = options.get("ahead", "both")
        if ahead not in ("both", "hold", "fallback"):
            raise InputError("ahead", "'both', 'hold' or 'fallback'", ahead)
        self.ahead = ahead
        self.repair_shifts = bool(options.get("repair", True))
        self.uncertainty = unc = options.get("uncertainty")
        self._band = band = None if unc is None else _band_filter(unc, dt)
        Ga = _banded_channels(model, dt, band)
        self._ch = ch = Ga.C.shape[0]  # 18, or 36 with the band's rows U and V
        self._block_names = _BLOCK_NAMES[: ch // 3]
        self._A, self._B, self._C, self._D = Ga.A, Ga.B, Ga.C, Ga.D
        kinds = ("fallback", "hold") if ahead == "both" else (ahead,)
        self._plans = [_Plan(kind, Ga, dt, fb, tail, band) for kind in kinds]
        self.horizon = H = max(p.horizon for p in self._plans)
        na = Ga.A.shape[0]
        # limits per channel row (inf: none); the shift's rates at the point k = 0 only
        lim = np.full(ch, np.inf)
        for b, name in ((1, "speed"), (3, "lead"), (4, "shift_speed"), (5, "shift_accel")):
            v = getattr(envelope, name)
            if v is not None:
                lim[3 * b : 3 * b + 3] = v
        for j in range(3):
            a = envelope.axis_accel(j)
            if a is not None:
                lim[6 + j] = a
        if band is not None:  # speed, accel and lead bounded through U and V only
            lim[18:27] = lim[27:36] = lim[3:12]
            lim[3:12] = np.inf
        self._lim = lim
        self._tilt_lim = envelope.tilt
        # the flight without the shift (and the route's own rates) a horizon ahead, with
        # the bounds it gives every sample (check: the limits with check_flight's tolerance;
        # repair: ``margin`` inside them), in rings of H + 1 samples
        # the flight without the shift is computed CHUNK samples at a time (one product
        # with the model's Markov parameters, O(1) a sample), the ring holds H + CHUNK
        self._ring_n = rn = H + CHUNK + 1
        self._chunk_maps(Ga)
        # one ring, gathered once a sample: base | lo_c | hi_c | lo_r | hi_r | tilts
        self._ring = np.zeros((rn, 5 * ch + 3))
        r = self._ring
        self._base, self._lo_c, self._hi_c, self._lo_r, self._hi_r = (
            r[:, k * ch : (k + 1) * ch] for k in range(5)
        )
        self._tan2_c, self._tilt_c, self._tilt_r = r[:, 5 * ch], r[:, 5 * ch + 1], r[:, 5 * ch + 2]
        # the check ring: lo - base, hi - base (ch each), base accel, tan^2 tilt, tilt
        self._fast_ring = np.zeros((rn + H + 1, 2 * ch + 5))
        self._na = na
        self._zc = np.zeros(na + 3)  # the state and a shift, for one product in prepare()
        self.counts = {name: 0 for name in GUARD_LIMITS}
        self.breach_counts = {name: 0 for name in GUARD_LIMITS}
        self.checked = self.repaired = self.infeasible = self.breaches = 0
        self.non_finite = self.gaps = self.restarts = 0
        self.largest_change = 0.0
        self.in_box = 0
        self._reset()

    # ------------------------------------------------------------------ state
    def _reset(self) -> None:
        self._z = np.zeros(self._na)
        self._zb = np.zeros(self._na)
        self._next = 0
        self._base_upto = -1  # the last sample of the flight without the shift in the ring
        self._last = np.zeros(3)
        self._prev = self._last
        self._last_i = -1
        self._pending: tuple[int, NDArray] | None = None
        self._box: tuple | None = None
        self._now = np.zeros(self._ch)
        # the band's filter states: of the tilt flown (its xi at the next sample), and of
        # the exempt flight's quantities (speed, accel, lead; tilt) as _store goes
        self._xt = 0.0
        self._ex_zi, self._ext_zi = np.zeros((1, 9)), np.zeros(1)
        self._advance_base(self.horizon)

    def _dev(self, j: int) -> NDArray[np.float64]:
        j = min(max(j, 0), self.length - 1)
        return np.asarray(self.route_at(j), dtype=float) - self.start

    def _chunk_maps(self, Ga: DiscreteSS) -> None:
        """The maps of :meth:`_advance_base`: ``CHUNK`` samples of the channels from the state
        and the route's deviations, and the state after them."""
        A, B, C, D = Ga.A, Ga.B, Ga.C, Ga.D
        na, L, ch = A.shape[0], CHUNK, self._ch
        O = np.zeros((L * ch, na))
        T = np.zeros((L * ch, L * 3))
        P = np.eye(na)
        markov = [D]  # the response at lag 0, 1, ...: D, C B, C A B, ...
        Ak_B = B
        for k in range(L):
            O[k * ch : (k + 1) * ch] = C @ P
            P = A @ P
            if k + 1 < L:
                markov.append(C @ Ak_B)
                Ak_B = A @ Ak_B
        for k in range(L):
            for m in range(k + 1):
                T[k * ch : (k + 1) * ch, m * 3 : (m + 1) * 3] = markov[k - m]
        W = np.zeros((na, L * 3))
        Ak_B = B
        for m in range(L - 1, -1, -1):
            W[:, m * 3 : (m + 1) * 3] = Ak_B
            Ak_B = A @ Ak_B
        self._chunk = (O, T, P, W)

    def _advance_base(self, upto: int) -> None:
        """The flight without the shift (flight_channels on the route's deviation: its
        position, speed, accel, lead and, in the shift's blocks, the route's own rates)
        and its bounds, into the ring up to sample ``upto`` at least."""
        O, T, AL, W = self._chunk
        while self._base_upto < upto:
            j0 = self._base_upto + 1
            last, at = self.length - 1, self.route_at
            d = np.array([at(min(j, last)) for j in range(j0, j0 + CHUNK)])
            d = (d - self.start).ravel()
            b = (O @ self._zb + T @ d).reshape(CHUNK, self._ch)
            self._zb = AL @ self._zb + W @ d
            self._store(j0, b)
            self._base_upto = j0 + CHUNK - 1

    def _store(self, j0: int, b: NDArray) -> None:
        """Samples ``j0, j0 + 1, ...`` of the flight without the shift (rows of ``b``) and
        their bounds into the ring."""
        k = (j0 + np.arange(len(b))) % self._ring_n
        lim, m = self._lim, self.margin
        ex = np.abs(b)
        ex[:, 3:9] = np.maximum(ex[:, 3:9], ex[:, 12:18])  # the route's own speed and accel
        ex[:, 12:18] = 0.0
        band = self._band
        if band is not None:  # the exempt flight with its band (causal, as check_flight)
            from scipy.signal import lfilter

            q = ex[:, 3:12].copy()
            q[:, 6:9] = b[:, 9:12]  # the lead's band is that of the signed lead
            w, self._ex_zi = lfilter(band[3], band[4], q, axis=0, zi=self._ex_zi)
            ex[:, 18:27] = ex[:, 27:36] = ex[:, 3:12] + np.abs(w)
            ex[:, 3:12] = 0.0
        exempt = ex > lim
        allowed = np.where(exempt, ex * (1 + TOL) + 1e-9, lim)
        hi_c = allowed * (1 + TOL)
        hi_r = np.where(exempt, allowed, allowed * (1 - m))
        lo_c, lo_r = -hi_c, -hi_r
        lo_c[:, :3] = lo_r[:, :3] = -np.inf
        hi_c[:, :3] = hi_r[:, :3] = np.inf
        if self.box is not None:  # the geofence, from t_1 (as check_flight)
            lo, hi = self.box.lo - self.start, self.box.hi - self.start
            on = j0 + np.arange(len(b)) >= 1
            lo_c[on, :3], hi_c[on, :3] = lo - 1e-9, hi + 1e-9
            lo_r[on, :3], hi_r[on, :3] = lo + 1e-6, hi - 1e-6
        self._lo_c[k], self._hi_c[k], self._lo_r[k], self._hi_r[k] = lo_c, hi_c, lo_r, hi_r
        if self._tilt_lim is not None:
            tl = self._tilt_lim
            tb = np.maximum(_tilt(b[:, 6], b[:, 7], b[:, 8]), _tilt(b[:, 15], b[:, 16], b[:, 17]))
            if band is not None:
                from scipy.signal import lfilter

                w, self._ext_zi = lfilter(band[3], band[4], tb, zi=self._ext_zi)
                tb = tb + np.abs(w)
            over = tb > tl
            T = np.where(over, tb * (1 + TOL) + 1e-9, tl)
            self._tilt_c[k] = T * (1 + TOL)
            self._tan2_c[k] = np.tan(np.radians(np.minimum(T * (1 + TOL), 89.99))) ** 2
            self._tilt_r[k] = np.where(over, T, T * (1 - m))
        b = b.copy()
        b[:, 12:18] = 0.0  # the shift's rates have no part without the shift
        self._base[k] = b
        ch = self._ch
        fast = np.empty((len(b), 2 * ch + 5))
        fast[:, :ch] = lo_c - b
        fast[:, ch : 2 * ch] = hi_c - b
        fast[:, 2 * ch : 2 * ch + 3] = b[:, 6:9]
        tl = self._tilt_lim is not None
        fast[:, 2 * ch + 3] = self._tan2_c[k] if tl else np.inf
        fast[:, 2 * ch + 4] = self._tilt_c[k] if tl else np.inf
        self._fast_ring[k] = fast
        twin = k + self._ring_n < len(self._fast_ring)  # the doubled ring: no modulo to read
        self._fast_ring[k[twin] + self._ring_n] = fast[twin]

    def _step(self, s: NDArray) -> None:
        self._z = self._A @ self._z + self._B @ s

    # ------------------------------------------------------------------ bounds
    def _gather(self, plan: _Plan, i: int):
        """``(idx, q0, check bounds, repair bounds)`` of every row at sample ``i``: the
        quantities without this sample's shift (``q0 + M s`` with it); bounds are
        ``(lo, hi, tilt)`` (tilt in deg per point, or None)."""
        idx = (i + plan.points) % self._ring_n
        g = self._ring[idx]
        ch = self._ch
        q0 = plan.K @ self._z
        q0 += g[:, :ch].ravel()
        tl = self._tilt_lim is not None
        chk = (g[:, ch : 2 * ch].ravel(), g[:, 2 * ch : 3 * ch].ravel(),
               g[:, 5 * ch + 1] if tl else None)  # fmt: skip
        rep = (g[:, 3 * ch : 4 * ch].ravel(), g[:, 4 * ch : 5 * ch].ravel(),
               g[:, 5 * ch + 2] if tl else None)  # fmt: skip
        return q0, chk, rep

    def _tilt_band(self, plan: _Plan, t: NDArray) -> NDArray[np.float64]:
        """The tilt at the points with its band's bound (deg; ``t`` without a band): at the
        sample itself exactly ``t + |b0 t + xi|``; further on the filter's state is bounded
        by the largest tilt at the points before (module doc)."""
        if self._band is None:
            return t
        b0 = self._band[0]
        before = np.zeros_like(t)
        before[1:] = np.maximum.accumulate(t[:-1])
        w = b0 * t + plan.pk * self._xt
        return t + np.maximum(w + plan.lpos * before, plan.lneg * before - w)

    def _tilt_caps(self, plan: _Plan, T: NDArray) -> NDArray[np.float64]:
        """Caps on the tilt at the points (deg) that keep :meth:`_tilt_band` within ``T``
        (the repair's cone; ``T`` itself without a band)."""
        if self._band is None:
            return T
        b0, c = self._band[0], plan.pk * self._xt
        c1 = (T - c) / (1 + b0)  # no tilt above it keeps T
        before = np.zeros_like(c1)
        before[1:] = np.maximum.accumulate(c1[:-1])
        cap = (T - c - plan.lpos * before) / (1 + b0)
        if b0 < 1:
            cap = np.minimum(cap, (T + c - plan.lneg * before) / (1 - b0))
        return np.maximum(cap, 0.0)

    def _fast(self, plan: _Plan, i: int, s: NDArray) -> NDArray | None:
        """The predicted channels less the flight without the shift, ``(P, 18)``, when
        ``s`` keeps every limit on ``plan`` (None when it does not): a few array operations
        on the check ring (bounds less that flight, its accelerations, the tilt's tan^2)."""
        g = self._fast_ring[plan.points + i % self._ring_n]
        ch = self._ch
        q = plan.K @ self._z
        q += plan.M @ s
        q = q.reshape(-1, ch)
        if (q < g[:, :ch]).any() or (q > g[:, ch : 2 * ch]).any():
            return None
        if self._tilt_lim is not None:
            a = q[:, 6:9] + g[:, 2 * ch : 2 * ch + 3]
            gz = a[:, 2] + G_ACCEL
            if self._band is not None:
                t = self._tilt_band(plan, _tilt(a[:, 0], a[:, 1], a[:, 2]))
                if (t > g[:, 2 * ch + 4]).any():
                    return None
            else:
                tan2 = g[:, 2 * ch + 3]
                if (gz <= 0).any() or (a[:, 0] ** 2 + a[:, 1] ** 2 > tan2 * gz * gz).any():
                    return None
        return q

    def _violation(self, plan: _Plan, s, q0, lo, hi, tilt) -> NDArray[np.float64]:
        """Per limit in :data:`GUARD_LIMITS`, the worst excess of ``s`` over the bounds
        (relative; the geofence in m; <= 0: kept)."""
        q = q0 + plan.M @ s
        scale = np.maximum(np.abs(np.where(q > 0, hi, lo)), 1e-12)
        scale[np.isinf(scale)] = 1.0
        ch = self._ch
        scale.reshape(-1, ch)[:, :3] = 1.0
        over = (np.maximum(q - hi, lo - q) / scale).reshape(-1, ch // 3, 3)  # -inf: no bound
        out = np.full(len(GUARD_LIMITS), -1.0)
        out[:6] = -np.inf
        for b, worst in zip(self._block_names, over.max(axis=(0, 2)), strict=True):
            out[b] = max(out[b], worst)
        if tilt is not None:
            a = q[plan.accel_rows].reshape(-1, 3)
            t = self._tilt_band(plan, _tilt(a[:, 0], a[:, 1], a[:, 2]))
            out[6] = float(np.max(t / tilt - 1.0))
        if self.max_shift is not None:
            out[7] = float(np.max(np.abs(s)) / self.max_shift - 1.0)
        return out

    # ------------------------------------------------------------------ check
    def check(self, i: int, ref: Vec3, shift: Vec3) -> Vec3:
        """The shift to send for sample ``i``: ``shift`` when its predicted flight keeps
        every limit, else its repair (module doc). Advances the prediction by one sample
        (the model's step itself waits for :meth:`prepare` or the next check)."""
        self._flush()
        if i != self._next:
            self._catch_up(i)
        self.checked += 1
        a, b, c = shift
        box = self._box
        if box is not None and box[0] == i:  # prepared: a box of shifts that keep every limit
            _, c0, c1, c2, r = box
            if -r <= a - c0 <= r and -r <= b - c1 <= r and -r <= c - c2 <= r:
                self.in_box += 1
                self._last_i, self._next, self._pending = i, i + 1, (i, shift)
                return (float(a), float(b), float(c))
        self._advance_base(i + self.horizon)
        s = np.array(shift, dtype=float)
        if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
            self.non_finite += 1
            s = self._last.copy()
        ms = self.max_shift
        q = None
        if ms is None or max(abs(s[0]), abs(s[1]), abs(s[2])) <= ms * (1 + 1e-12):
            for plan in self._plans:  # kept now and on one way on: sent as learned
                q = self._fast(plan, i, s)
                if q is not None:
                    break
        if q is None:
            if self.repair_shifts:
                s = self._repair(i, s)
            plan = self._plans[0]
            q0, chk, _ = self._gather(plan, i)
            self._count_now(q0 + plan.M @ s, chk)  # a breach no shift could avoid (or, not
            # repairing, the shift's own)
        self._last_i, self._next, self._pending = i, i + 1, (i, s)
        return (float(s[0]), float(s[1]), float(s[2]))

    def _flush(self) -> None:
        """The model's step with the shift of the last check (and what it predicts there)."""
        if self._pending is None:
            return
        i, s = self._pending
        self._pending = None
        s = np.asarray(s, dtype=float)
        self._prev, self._last = self._last, s
        change = float(np.abs(s - self._prev).max())
        if change > self.largest_change:
            self.largest_change = change
        self._now = self._C @ self._z + self._D @ s + self._base[i % self._ring_n]
        self._flown(self._now)
        self._step(s)

    def _flown(self, q: NDArray) -> None:
        """The tilt's band filter, one sample on with the flight's channels ``q`` there."""
        if self._band is not None and self._tilt_lim is not None:
            _, p, g = self._band[:3]
            self._xt = g * _tilt1(q[6], q[7], q[8]) + p * self._xt

    @property
    def now(self) -> NDArray[np.float64]:
        """The predicted flight at the last sample checked, ``(18,)``: position (deviation
        from ``start``), speed, accel, lead, the shift's speed and accel (3 each)."""
        self._flush()
        return self._now[:_CH]

    def prepare(self) -> None:
        """Get the next check ready (call it after the last shift left): the model's step,
        the unshifted flight a horizon ahead, and a box around the shift extrapolated from
        the last two within which every shift keeps every limit on the fallback's way on
        (:meth:`check` then takes a shift in it with six comparisons)."""
        self._flush()
        i = self._next
        self._advance_base(i + self.horizon)
        self._box = None
        plan = self._plans[0]
        g = self._fast_ring[plan.points + i % self._ring_n]
        c = 2.0 * self._last - self._prev
        self._zc[: self._na] = self._z
        self._zc[self._na :] = c
        ch = self._ch
        q = (plan.KM @ self._zc).reshape(-1, ch)  # the channels with the shift c
        slack = np.minimum(g[:, ch : 2 * ch] - q, q - g[:, :ch])
        if (slack < 0).any():
            return
        with np.errstate(invalid="ignore"):
            rho = float(np.nanmin(slack * plan.inv_w))  # a row |M d| <= |M| rho
        if self.max_shift is not None:
            rho = min(rho, self.max_shift - float(np.abs(c).max()))
        if self._tilt_lim is not None:
            rho = self._tilt_box(plan, q, g, rho)
        if rho > 0:
            self._box = (i, float(c[0]), float(c[1]), float(c[2]), min(rho * (1 - 1e-9), 1e9))

    def _tilt_box(self, plan: _Plan, q, g, rho: float) -> float:
        """``rho`` halved until every acceleration within the box keeps the tilt."""
        ch = self._ch
        a = q[:, 6:9] + g[:, 2 * ch : 2 * ch + 3]
        k = plan.k_acc
        tan2, tilt = g[:, 2 * ch + 3], g[:, 2 * ch + 4]
        if self._band is not None and self._band[0] >= 1:
            return 0.0  # the band's bound is not monotone in the tilt: no box
        for _ in range(8):
            r = min(rho, 1e3)
            ax, ay = np.abs(a[:, 0]) + k[:, 0] * r, np.abs(a[:, 1]) + k[:, 1] * r
            gz = G_ACCEL + a[:, 2] - k[:, 2] * r
            if (gz > 0).all():
                if self._band is None:
                    if (ax * ax + ay * ay <= tan2 * gz * gz).all():
                        return rho
                else:  # the largest tilt in the box at every point, with its band
                    t = np.degrees(np.arctan2(np.hypot(ax, ay), gz))
                    if (self._tilt_band(plan, t) <= tilt).all():
                        return rho
            rho = r * 0.25
        return 0.0

    def _count_now(self, q, chk) -> None:
        ch = self._ch
        lo, hi, tilt = chk[0][:ch], chk[1][:ch], chk[2]
        q = q[:ch]
        over = (q > hi) | (q < lo)
        t_over = False
        if tilt is not None:
            t = _tilt1(q[6], q[7], q[8])
            if self._band is not None:  # exactly t + |W t| at the sample itself
                t += abs(self._band[0] * t + self._xt)
            t_over = t > tilt[0]
        if not (over.any() or t_over):
            return
        self.breaches += 1
        blocks = over.reshape(-1, 3).any(axis=1)
        for name in {_NAMES[n] for n, hit in zip(self._block_names, blocks, strict=True) if hit}:
            self.breach_counts[name] += 1
        if t_over:
            self.breach_counts["tilt"] += 1

    def _catch_up(self, i: int) -> None:
        """A sample not the next: after a gap (shifts withheld upstream) the vehicle flew its
        fallback; a rewind (the learner restarted its flight) starts the prediction again."""
        if i < self._next:
            self.restarts += 1
            self._reset()
        self._box = None
        fb = ShiftFallback()
        while self._next < i:
            j = self._next
            self._advance_base(j + self.horizon)
            f = fb.factor(j - self._last_i, self.dt) if self._last_i >= 0 else 0.0
            s = self._last * f
            self._flown(self._C @ self._z + self._D @ s + self._base[j % self._ring_n])
            self._step(s)
            self._next = j + 1
            self.gaps += 1
        if self._last_i >= 0:
            self._last = self._prev = self._last * fb.factor(i - self._last_i, self.dt)

    # ------------------------------------------------------------------ repair
    def _repair(self, i: int, s_hat: NDArray) -> NDArray[np.float64]:
        """The nearest shift that keeps every limit now and on one of the ways on (each
        plan's projection in turn), else the farthest towards ``s_hat`` from the last shift
        (bisection), else the least breaking; the binding limits counted."""
        self.repaired += 1
        tried = []
        for plan in self._plans:
            q0, chk, rep = self._gather(plan, i)
            chk = chk[:3]
            v = self._violation(plan, s_hat, q0, *chk)
            tried.append((plan, q0, chk, rep, v))
            # the tilt's polygon only where the tilt comes near its limit (the result is
            # checked on the exact cone below)
            near = v[6] > -0.2
            caps = self._tilt_caps(plan, rep[2]) if near else None
            s = self._project(plan, s_hat, q0, *rep[:2], caps)
            if s is not None:
                after = self._violation(plan, s, q0, *chk)
                if not np.any(after > 0):
                    return self._note(s, v, after)
        for plan, q0, chk, rep, v in tried:
            s = self._bisect(plan, s_hat, q0, chk, rep)
            if s is not None:
                return self._note(s, v, self._violation(plan, s, q0, *chk))
        self.infeasible += 1
        plan, q0, chk, _, v = tried[0]
        a = self._violation(plan, self._last, q0, *chk)
        s = self._last.copy() if a.max() <= v.max() else s_hat
        return self._note(s, v, a if s is not s_hat else v)

    def _note(self, s, v, after) -> NDArray[np.float64]:
        """Count the limits ``s_hat`` broke (``v``) or ``s`` reaches (``after``)."""
        for name, before, a in zip(GUARD_LIMITS, v, after, strict=True):
            if before > 0 or a > -2.5 * self.margin:
                self.counts[name] += 1
        return s

    def _rows(self, plan: _Plan, q0, lo, hi, tilt):
        """The repair's constraints ``G s <= h``."""
        M = plan.M
        up = plan.live & np.isfinite(hi)
        dn = plan.live & np.isfinite(lo)
        rows_g = [M[up], -M[dn]]
        rows_h = [hi[up] - q0[up], q0[dn] - lo[dn]]
        if tilt is not None:
            a0 = q0[plan.accel_rows].reshape(-1, 3)
            c = np.tan(np.radians(np.minimum(tilt, 89.0))) * math.cos(math.pi / TILT_SIDES)
            g = plan.u_ma - c[:, None, None] * plan.ma_z[:, None, :]
            h = c[:, None] * (G_ACCEL + a0[:, None, 2]) - a0[:, :2] @ _SIDES.T
            keep = np.abs(g).max(axis=2) > 1e-12
            rows_g.append(g[keep])
            rows_h.append(h[keep])
        if self.max_shift is not None:
            e = np.eye(3)
            rows_g += [e, -e]
            rows_h += [np.full(3, self.max_shift * (1 - 1e-9))] * 2
        return np.vstack(rows_g), np.concatenate(rows_h)

    def _project(self, plan: _Plan, s_hat, q0, lo, hi, tilt) -> NDArray | None:
        """``argmin |s - s_hat|`` subject to ``G s <= h`` (a dual active set, three unknowns)."""
        G, h = self._rows(plan, q0, lo, hi, tilt)
        norm = np.linalg.norm(G, axis=1)
        norm[norm == 0] = 1.0
        G, h = G / norm[:, None], h / norm
        s = s_hat.copy()
        active: list[int] = []
        for _ in range(PROJECT_ITERS):
            r = G @ s - h
            j = int(np.argmax(r))
            if r[j] <= 1e-12:
                return s
            if j in active:
                return None
            active.append(j)
            while True:
                Ga = G[active]
                lam = np.linalg.lstsq(Ga @ Ga.T, Ga @ s_hat - h[active], rcond=None)[0]
                if len(active) > 1 and lam.min() < 0:
                    active.pop(int(np.argmin(lam)))
                    continue
                break
            s = s_hat - Ga.T @ lam
        return None

    def _bisect(self, plan: _Plan, s_hat, q0, exact, shrunk) -> NDArray[np.float64] | None:
        """From the shift flown last towards ``s_hat``, as far as the limits allow (None:
        the last shift itself no longer keeps them)."""
        safe = self._last
        if np.any(self._violation(plan, safe, q0, *shrunk) > 0):
            return None
        lo_t, hi_t = 0.0, 1.0
        for _ in range(BISECT_STEPS):
            mid = 0.5 * (lo_t + hi_t)
            if np.any(self._violation(plan, safe + mid * (s_hat - safe), q0, *shrunk) > 0):
                hi_t = mid
            else:
                lo_t = mid
        return safe + lo_t * (s_hat - safe)

    # ------------------------------------------------------------------ report
    def status(self) -> dict[str, Any]:
        """Counts: shifts checked, repaired (and the limits that bound, by name), those no
        shift could repair, samples whose flight broke a limit, gaps, restarts; the
        envelope's description names the uncertainty band it is checked with."""
        band = self.uncertainty
        env = self.envelope.describe()
        if band is not None:
            env += f"; band {band.bound:g} above {band.above_hz:g} Hz"
        return {
            "envelope": env,
            "horizon_s": round(self.horizon * self.dt, 6),
            "checked": self.checked,
            "in_box": self.in_box,
            "repaired": self.repaired,
            "binding": {k: v for k, v in self.counts.items() if v},
            "infeasible": self.infeasible,
            "breaches": self.breaches,
            "breached": {k: v for k, v in self.breach_counts.items() if v},
            "non_finite": self.non_finite,
            "gap_samples": self.gaps,
            "restarts": self.restarts,
            "largest_change_m": self.largest_change,
        }


class FlightGuard:
    """The node's guard: a :class:`FlightPredictor` per vehicle that has one, else
    :class:`~pmol.live.BoundGuard` at ``max_shift``."""

    def __init__(self, predictors: Mapping[str, FlightPredictor], max_shift: float | None) -> None:
        self.predictors = dict(predictors)
        self.bound = BoundGuard(max_shift)

    def check(self, vehicle: str, i: int, ref: Vec3, shift: Vec3) -> Vec3 | None:
        p = self.predictors.get(vehicle)
        if p is None:
            return self.bound.check(vehicle, i, ref, shift)
        return p.check(i, ref, shift)

    def prepare(self) -> None:
        """:meth:`FlightPredictor.prepare` of every vehicle that was checked since."""
        for p in self.predictors.values():
            if p._pending is not None:
                p.prepare()

    def status(self) -> dict[str, Any]:
        """``kind`` and, per guarded vehicle, :meth:`FlightPredictor.status`."""
        return {"kind": "flight", "vehicles": {k: p.status() for k, p in self.predictors.items()}}


def node_guard(sc: Any, learners: Mapping[str, tuple[str, Callable[[int], Vec3], Vec3, bool]],
               length: int) -> FlightGuard | BoundGuard:  # fmt: skip
    """The learner node's default guard.

    Parameters
    ----------
    sc
        The scenario.
    learners
        ``{wire name: (vehicle, route_at, start, is_target)}`` of the node's learners.
    length
        Samples of the flight.

    Returns
    -------
    FlightGuard | BoundGuard
        A :class:`FlightGuard` where some learner has a model and an envelope
        (:meth:`~pmol.scenario.Scenario.envelope_of`), else a :class:`BoundGuard`; its
        predictors check the band of the scenario's ``[learning] uncertainty`` (if any), as
        the batch guard does.
    """
    from pmol.models import UncertaintyWeight

    unc = UncertaintyWeight.parse(sc.learning.uncertainty)
    preds: dict[str, FlightPredictor] = {}
    for wire, (vehicle, route_at, start, is_target) in learners.items():
        env = sc.envelope_of(vehicle)
        model = sc.vehicles.get(vehicle)
        if env is None or model is None:
            continue
        box = None
        lim = sc.limits
        if is_target and lim.bounds_outputs:
            from pmol.limits import output_box

            route = np.array([route_at(j) for j in range(length)])
            box = output_box(route, np.asarray(start, float), geofence_min=lim.geofence_min,
                             geofence_max=lim.geofence_max,
                             max_overshoot=lim.max_overshoot)  # fmt: skip
        preds[wire] = FlightPredictor(model.discrete, env, route_at, length, start,
                                      max_shift=lim.max_shift, box=box,
                                      uncertainty=unc)  # fmt: skip
    if not preds:
        return BoundGuard(sc.limits.max_shift)
    return FlightGuard(preds, sc.limits.max_shift)


def guard_status(guard: Any, *, compact: bool = False) -> dict[str, Any]:
    """What a node's status says of its guard: ``kind`` (``flight``, ``bound`` or the
    class's name) and, for the physics guard, its counts per vehicle (``compact``: shifts
    repaired, infeasible and breaches only)."""
    if isinstance(guard, FlightGuard):
        st = guard.status()
        if compact:
            keep = ("repaired", "infeasible", "breaches", "binding")
            st["vehicles"] = {v: {k: d[k] for k in keep} for v, d in st["vehicles"].items()}
        return st
    if isinstance(guard, BoundGuard):
        return {"kind": "bound", "max_shift": guard.max_shift}
    status = getattr(guard, "status", None)
    out = {"kind": type(guard).__name__}
    if callable(status):
        out.update(status())
    return out
