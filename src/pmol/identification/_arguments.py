"""The arguments of :func:`pmol.identification.identify`, checked and normalised.

Every bad value is an :class:`~pmol.errors.InputError` naming the argument as the
user wrote it. Also the limits the checks apply: the methods, the highest order,
the fewest samples and the least excitation of an axis.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError
from pmol.identification._segments import AxisSegments, pick_segments
from pmol.identification._subspace import SUBSPACE_METHODS
from pmol.validate import AXES, axis_letters, sample_period

METHODS = ("oe", "arx", *SUBSPACE_METHODS)
#: Highest order of a direct path tried by ``order="auto"`` (and accepted as an int).
MAX_ORDER = 4
#: An axis whose setpoint moves less than this (m, peak to peak) is not excited.
MIN_EXCITATION = 0.01
#: Fewest samples accepted in a record.
MIN_SAMPLES = 40


def _as_signal(name: str, value: Any) -> NDArray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(name, "an (N, 3) array of numbers (m)", type(value).__name__) from None
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(name, "shape (N, 3) (x, y, z columns, m)", a.shape)
    if np.isinf(a).any():
        k, j = np.argwhere(np.isinf(a))[0]
        raise InputError(f"{name}[{k}, {j}]", "finite values or NaN (not usable)", a[k, j])
    return a


def check_args(u, y, dt, order, holdout, method, delay, coupling_threshold, min_fit):
    """The checked ``(u, y, dt, order, holdout, delay)`` of ``identify``."""
    u = _as_signal("u", u)
    y = _as_signal("y", y)
    if u.shape[0] != y.shape[0]:
        raise InputError("y", f"as many samples as u ({u.shape[0]})", y.shape[0])
    if u.shape[0] < MIN_SAMPLES:
        raise InputError("u", f"at least {MIN_SAMPLES} samples", f"{u.shape[0]} samples")
    dt = sample_period("dt", dt)
    if order != "auto":
        if (
            isinstance(order, bool)
            or not isinstance(order, (int, np.integer))
            or not (1 <= order <= MAX_ORDER)
        ):
            raise InputError("order", f"'auto' or an integer 1..{MAX_ORDER}", order)
        order = int(order)
    if (
        isinstance(holdout, bool)
        or not isinstance(holdout, (int, float))
        or not (0 <= holdout <= 0.8)
    ):
        raise InputError("holdout", "a fraction in [0, 0.8]", holdout)
    if method not in METHODS:
        raise InputError("method", f"one of {list(METHODS)}", method)
    if (
        isinstance(delay, bool)
        or not isinstance(delay, (int, np.integer))
        or not (1 <= delay <= 50)
    ):
        raise InputError("delay", "an integer number of samples 1..50 (1: ZOH only)", delay)
    if not (isinstance(coupling_threshold, (int, float)) and 0 <= coupling_threshold < 1):
        raise InputError("coupling_threshold", "a fraction in [0, 1)", coupling_threshold)
    if not (isinstance(min_fit, (int, float)) and min_fit <= 100):
        raise InputError("min_fit", "a fit in % (at most 100)", min_fit)
    return u, y, float(dt), order, float(holdout), int(delay)


def axes_arg(axes: Any) -> list[int]:
    """The output axes (letters of ``"xyz"``) as sorted indices; all three for ``None``."""
    if axes is None:
        return [0, 1, 2]
    return axis_letters("axes", axes)


def segments_arg(segments, u, y, dt, controlled, ground, axes) -> dict[str, AxisSegments]:
    """The segments of every axis in ``axes``: picked (``"auto"``), the whole record
    (``None``) or the given ranges, with the reason where an axis has none."""
    N = u.shape[0]
    names = "".join(AXES[i] for i in axes)
    if controlled is not None:
        controlled = np.asarray(controlled)
        if controlled.shape != (N, 3) or controlled.dtype != bool:
            raise InputError("controlled", f"a bool array of shape ({N}, 3)", controlled.shape)
    if ground is not None:
        ground = np.asarray(ground)
        if ground.shape != (N,) or ground.dtype != bool:
            raise InputError("ground", f"a bool array of shape ({N},)", ground.shape)
    if isinstance(segments, str) and segments == "auto":
        return pick_segments(
            u,
            y,
            dt,
            controlled=controlled,
            ground=ground,
            min_excitation=MIN_EXCITATION,
            axes=names,
        )
    if segments is None:
        segments = [(0, N)]
    try:
        pairs = [(int(a), int(b)) for a, b in segments]
    except (TypeError, ValueError):
        raise InputError(
            "segments", "'auto', None or a list of (start, stop) indices", segments
        ) from None
    for a, b in pairs:
        if not (0 <= a < b <= N):
            raise InputError("segments", f"ranges 0 <= start < stop <= {N}", (a, b))
    out = {}
    for i in axes:
        ok = []
        for a, b in pairs:
            if np.all(np.isfinite(u[a:b, i])) and np.all(np.isfinite(y[a:b, i])):
                ok.append((a, b))
        ex = max((float(np.ptp(u[a:b, i])) for a, b in ok), default=0.0)
        reason = None
        if not ok:
            reason = "no segment with finite setpoint and position"
        elif ex < MIN_EXCITATION:
            reason = (
                f"no excitation: the setpoint moves by {ex:.3g} m peak to peak "
                f"(needs {MIN_EXCITATION:g} m)"
            )
        out[AXES[i]] = AxisSegments(AXES[i], tuple(ok) if reason is None else (), ex, reason)
    return out
