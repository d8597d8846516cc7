"""Identify a vehicle's closed loop (position setpoint -> position) from a flight.

Every axis is treated on its own: the segments of the record that identify
it are picked (:mod:`pmol.identification`: finite, position
controlled, airborne, excited; the last ``holdout`` of each segment is held
out, more when that tail would be a quiet hover), its direct path is fitted
by output error with the initial state of every segment estimated
(:mod:`pmol.identification`), coupling paths are added only when the
held-out data ask for them, and the model is checked the way a
flight-control engineer would (:mod:`pmol.identification`). An axis
that cannot be identified is reported with the reason; the call fails only
when no axis is identified.

Model
-----
Per output axis ``i``: ``y_i = P_ii u_i + sum_j P_ij u_j + x_0 transient``,
every path ``P_ij`` with its own continuous dynamics, sampled with a
zero-order hold as pmol uses it. By default ``P(0) = I`` (a position loop
with integral action: direct DC gain 1, couplings 0); ``free_dc=True``
fits the DC gains. A constant per segment (``offset``) takes a steady
disturbance between setpoint and position, e.g. the bias of a position
estimate under GPS interference (7-10 cm on the shared offboard log); it is
not a substitute for the initial state, which is always estimated.

Why output error by default
---------------------------
``benchmarks/bench_identification.py`` fits one axis of known loops simulated
at 100 Hz (python-control ZOH), 60 s of the default multisine (0.1-5 Hz,
0.5 m, 2 m/s, 8 m/s^2), 2 mm white measurement noise, true order given,
scored on the last 30 % (see its results file for today's figures).
Equation-error ARX and the subspace methods weight the high frequencies,
where at 100 Hz there is only noise: their discrete poles land near ``z = 0``
or on the negative real axis (no continuous model has that ZOH
discretisation), or outside the unit circle. The output-error fit is the
maximum-likelihood estimate for white measurement noise, fits the continuous
coefficients directly and is stable by construction. Hence ``"oe"`` is the
default; ``"arx"`` and, with their optional packages, ``"n4sid"``,
``"moesp"`` (sippy_unipi) and ``"nfoursid"`` give the poles of the direct
path (the numerator and initial states are then fitted by least squares);
coupling paths need ``"oe"``.

Where the steps live
--------------------
* :mod:`pmol.identification`: the checks of every argument;
* :mod:`pmol.identification`: the data of one axis and a scored fit;
* :mod:`pmol.identification`: the order scan of the direct path and its
  zeros (``order="auto"``);
* :mod:`pmol.identification`: the selection of coupling paths;
* :mod:`pmol.identification`: one axis from its segments to a model (the
  checks before it is accepted, its warnings);
* here: :func:`identify` (a :class:`~pmol.io.Flight`, or arrays).

The constants that govern these steps (:data:`METHODS`, :data:`MAX_ORDER`,
:data:`ORDER_TOLERANCE`, :data:`COUPLING_P`, :data:`COUPLING_GAIN`,
:data:`COUPLING_ORDER`, :data:`COLLINEAR`, :data:`MIN_EXCITATION`,
:data:`MIN_SAMPLES`) live in those modules and are re-exported here, so
``from pmol.identification import MAX_ORDER`` keeps working.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError, ModelError
from pmol.identification._arguments import (
    MAX_ORDER,
    MIN_SAMPLES,
    axes_arg,
    check_args,
    segments_arg,
)
from pmol.identification._axis import identify_axis
from pmol.identification._candidate import FitContext
from pmol.identification._model import AxisModel, AxisStatus, IdentifiedModel
from pmol.validate import AXES, options_of


def _delayed(u: NDArray, samples: int) -> NDArray:
    if samples <= 0:
        return u
    out = np.empty_like(u)
    out[samples:] = u[:-samples]
    out[:samples] = u[0]
    return out


# -------------------------------------------------------------- the driver
@dataclass(frozen=True)
class IdentifyOptions:
    """What :func:`identify` takes as options (its keywords; see there)."""

    order: int | str = "auto"
    coupling: bool = True
    holdout: float = 0.3
    method: str = "oe"
    delay: int = 1
    axes: str | None = None
    coupling_threshold: float = 0.01
    min_fit: float = 50.0
    free_dc: bool = False
    offset: bool = True
    dc_gain_range: tuple[float, float] | None = (0.5, 2.0)
    allow_resonance: bool = False


def identify(
    u: Any,
    y: Any = None,
    dt: float | None = None,
    options: IdentifyOptions | None = None,
    *,
    segments: Any = "auto",
    controlled: Any = None,
    ground: Any = None,
    t: Any = None,
    source: str = "",
    **fields: Any,
) -> IdentifiedModel:
    """Identify the closed loop from position setpoints ``u`` to positions ``y``.

    ``identify(flight)`` identifies from a :class:`pmol.Flight` (a log imported with
    :func:`pmol.load_flight`, a simulated flight): ``u`` is its setpoint, ``y`` its
    position, ``t`` its times, and a flight imported from a log says per sample and axis
    why the position loop did not track there (``flight.drop``): samples on the ground
    (``LANDED``) count as ground contact, every other reason as "not
    position-controlled" (``controlled`` and ``ground`` override it); ``source``
    defaults to its source file or vehicle.

    Parameters
    ----------
    options, **fields
        An :class:`IdentifyOptions`, or its fields as keywords (below).
    u
        A :class:`~pmol.io.Flight` (then no ``y`` or ``dt``), or ``(N, 3)`` commanded
        position setpoint (m); NaN where not defined.
    y
        ``(N, 3)`` measured position (m), in the same frame and origin as
        ``u`` (any common origin: each segment is taken relative to its first
        setpoint, and its initial state is estimated).
    dt
        Sample period (s).
    segments
        ``"auto"`` (:func:`~pmol.identification.pick_segments`),
        ``None`` (the whole record is one segment) or a list of
        ``(start, stop)`` sample ranges.
    controlled
        ``(N, 3)`` bool: the position loop of that axis tracked the setpoint
        (flight modes); used by ``segments="auto"``.
    ground
        ``(N,)`` bool: the vehicle was on the ground (a land detector); added to
        the ground contact found in the data; used by ``segments="auto"``.
    t
        ``(N,)`` sample times (s) for the reports; default ``k dt``.
    source
        Where the data came from, written into the metadata.

    Other Parameters
    ----------------
    order : optional
        ``"auto"`` (1..4, see :mod:`pmol.identification`) or the number of poles
        of each direct path.
    coupling : optional
        Try coupling paths from the other excited setpoint axes (kept only when
        significant on held-out data).
    holdout : optional
        Fraction of every segment, at its end, held out: the model is fitted on
        the rest and its fit is reported on these (the simulation runs through
        the whole segment). 0 reports the fit on the estimation samples.
    method : optional
        ``"oe"`` (default), ``"arx"``, or with optional packages ``"n4sid"``,
        ``"moesp"`` (sippy_unipi) and ``"nfoursid"``.
    delay : optional
        Samples from a setpoint change to its first effect on the position: 1
        is the zero-order hold alone; ``d > 1`` adds a dead time of ``(d - 1)
        dt``, exported as a first-order Padé factor.
    axes : optional
        Output axes to look at, e.g. ``"z"``; default ``"xyz"``.
    coupling_threshold : optional
        Smallest RMS of a kept coupling path's contribution, relative to the
        RMS deviation of the output.
    min_fit : optional
        Axes whose fit (%) is below this are not identified.
    free_dc : optional
        Fit the DC gains instead of ``P(0) = I``.
    offset : optional
        Estimate a constant per segment: a steady disturbance between setpoint
        and position (an estimator bias, wind). The initial state of every
        segment is estimated in any case.
    dc_gain_range : optional
        With ``free_dc``: accepted DC gains of the direct paths; ``None`` accepts any.
    allow_resonance : optional
        Keep models that resonate (damping below 0.2 or a gain peak above
        6 dB) with a warning instead of refusing that order.

    Returns
    -------
    IdentifiedModel
        The identified axes in ``axes`` and, in ``status``, every axis looked
        at with the reason when it was not identified.

    Raises
    ------
    InputError
        Bad arguments (named), too few samples.
    ModelError
        When no axis could be identified; the message gives every axis' reason.
    """
    from pmol.io import Flight

    if isinstance(u, Flight):
        if y is not None or dt is not None:
            raise InputError("y, dt", "nothing beside a Flight (its pos and dt are used)", (y, dt))
        u, y, dt, t, controlled, ground, source = _flight_signals(u, t, controlled, ground, source)
    elif y is None or dt is None:
        raise InputError("u", "a Flight, or setpoints u with positions y and dt", type(u).__name__)
    o = options_of(IdentifyOptions, options, fields, "identify")
    order, coupling, holdout, method, delay = o.order, o.coupling, o.holdout, o.method, o.delay
    axes, coupling_threshold, min_fit, free_dc = o.axes, o.coupling_threshold, o.min_fit, o.free_dc
    offset, dc_gain_range, allow_resonance = o.offset, o.dc_gain_range, o.allow_resonance
    u, y, dt, order, holdout, delay = check_args(
        u, y, dt, order, holdout, method, delay, coupling_threshold, min_fit
    )
    outputs = axes_arg(axes)
    N = u.shape[0]
    tt = np.arange(N) * dt if t is None else np.asarray(t, dtype=float)
    if tt.shape != (N,):
        raise InputError("t", f"shape ({N},)", tt.shape)
    if dc_gain_range is not None and not (
        len(dc_gain_range) == 2 and 0 < dc_gain_range[0] < dc_gain_range[1]
    ):
        raise InputError("dc_gain_range", "(low, high) with 0 < low < high, or None", dc_gain_range)
    seginfo = segments_arg(segments, u, y, dt, controlled, ground, outputs)
    longest = max((b - a for s in seginfo.values() for a, b in s.segments), default=N)
    ctx = FitContext(
        dt=dt,
        method=method,
        holdout=holdout,
        free_dc=bool(free_dc),
        offset=bool(offset),
        allow_resonance=bool(allow_resonance),
        w_min=1.0 / (longest * dt),
        w_max=0.9 * math.pi / dt,
        delay=delay,
    )
    orders = list(range(1, MAX_ORDER + 1)) if order == "auto" else [order]
    ud = _delayed(u, delay - 1)
    status: dict[str, AxisStatus] = {}
    results: dict[str, AxisModel] = {}
    yhat = np.full_like(y, np.nan)
    for i in outputs:
        st, m, yh = identify_axis(
            i,
            seginfo[AXES[i]],
            u,
            ud,
            y,
            tt,
            ctx,
            orders,
            coupling,
            coupling_threshold,
            min_fit,
            dc_gain_range,
        )
        status[AXES[i]] = st
        if m is not None:
            results[AXES[i]] = m
            yhat[:, i] = yh
    if not results:
        why = "; ".join(f"{a}: {s.reason}" for a, s in status.items())
        raise ModelError(f"no axis could be identified ({why})")
    return IdentifiedModel(
        axes=results,
        status=status,
        dt=dt,
        method=method,
        holdout=holdout,
        n_samples=N,
        delay=delay,
        source=source,
        free_dc=bool(free_dc),
        t=tt,
        u=u,
        y=y,
        yhat=yhat,
    )


def _flight_signals(flight: Any, t: Any, controlled: Any, ground: Any, source: str):
    """``u, y, dt, t, controlled, ground, source`` of a flight for :func:`identify`."""
    from pmol.io import Drop

    if flight.n_samples < MIN_SAMPLES:
        raise InputError("flight", f"at least {MIN_SAMPLES} samples", f"{flight.n_samples} samples")
    source = source or str(flight.meta.get("source", flight.vehicle))
    t = np.asarray(flight.t, dtype=float) if t is None else t
    if flight.drop is not None:
        drop = np.asarray(flight.drop, dtype=np.int64)
        controlled = (drop & ~int(Drop.LANDED)) == 0 if controlled is None else controlled
        ground = np.any(drop & int(Drop.LANDED), axis=1) if ground is None else ground
    u = np.asarray(flight.setpoint, dtype=float)
    y = np.asarray(flight.pos, dtype=float)
    return u, y, float(flight.dt), t, controlled, ground, source
