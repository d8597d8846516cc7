"""Which samples of a flight identify which axis.

A sample can identify axis ``i`` when

1. its setpoint and position on ``i`` are finite;
2. the position loop of ``i`` tracked the setpoint (the record's flight-mode
   mask when it has one, or the ``controlled`` argument; all samples otherwise);
3. the vehicle is not in ground contact (see :func:`ground_contact`; it
   applies to every axis: on the ground no axis follows its setpoint).

The runs of such samples are then trimmed to their excitation: from
:data:`LEAD_S` before the setpoint first leaves its starting value to
:data:`TAIL_S` after it last moved (a quiet hover before or after a
manoeuvre carries noise, not dynamics). A run is kept when it is at least
:data:`MIN_SEGMENT_S` long (and :data:`MIN_SEGMENT_SAMPLES` samples) and its
setpoint moves by at least ``min_excitation`` peak to peak. When no run is
kept, the reason says why: not position-controlled, only ground contact, no
excitation, or too short.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from pmol.validate import AXES

#: Seconds kept before the setpoint first moves in a run.
LEAD_S = 2.0
#: Seconds kept after the setpoint last moved in a run (the response settles).
TAIL_S = 10.0
#: Shortest segment kept (s) ...
MIN_SEGMENT_S = 4.0
#: ... and in samples.
MIN_SEGMENT_SAMPLES = 40
#: Ground contact: the z setpoint is off the position by more than this (m) ...
GROUND_ERROR = 0.10
#: ... while z moves slower than this (m/s, averaged over 0.5 s) ...
GROUND_SPEED = 0.05
#: ... within this height (m) of the lowest z of the record ...
GROUND_HEIGHT = 0.5
#: ... for at least this long (s); the mask is widened by ``GROUND_MARGIN_S`` on each side.
GROUND_MIN_S = 0.5
GROUND_MARGIN_S = 0.5


@dataclass(frozen=True)
class AxisSegments:
    """The segments that identify one axis, or why there are none.

    Attributes
    ----------
    axis : str
    segments : tuple of (int, int)
        Sample ranges ``[start, stop)`` of the record.
    excitation : float
        Setpoint peak to peak (m) within the segments (largest over them).
    reason : str or None
        Why no segment was kept (``None`` when there are segments).
    dropped : dict
        Samples left out, by cause (``"non-finite"``, ``"not position-controlled"``,
        ``"ground contact"``, ``"quiet"``, ``"too short"``).
    """

    axis: str
    segments: tuple[tuple[int, int], ...]
    excitation: float
    reason: str | None = None
    dropped: dict[str, int] = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        """Samples in the segments."""
        return sum(b - a for a, b in self.segments)


def runs(mask: NDArray) -> list[tuple[int, int]]:
    """Index ranges ``[start, stop)`` where ``mask`` is true."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _dilate(mask: NDArray, k: int) -> NDArray:
    if k <= 0 or not mask.any():
        return mask
    c = np.convolve(mask.astype(float), np.ones(2 * k + 1), mode="same")
    return c > 0.5


def ground_contact(z_setpoint: NDArray, z_pos: NDArray, dt: float) -> NDArray:
    """Samples where the vehicle sits on the ground, from the z setpoint and position alone.

    The vehicle is on the ground when z is near its lowest value of the
    record (within :data:`GROUND_HEIGHT`), does not move (slower than
    :data:`GROUND_SPEED`) and its setpoint is off the position by more than
    :data:`GROUND_ERROR` for at least :data:`GROUND_MIN_S`: a setpoint below
    the ground it cannot reach (landing) or above it before the motors lift it
    (take-off). A closed loop in the air would move. Still and low without a
    setpoint counts too when within 1 s of such an unreachable setpoint (the
    log stops the setpoint at touch-down). The mask
    then extends on both sides while the error is above half
    :data:`GROUND_ERROR` (the touch-down, where the vehicle stops following,
    and the lift-off), and by :data:`GROUND_MARGIN_S` more. Samples without a
    position are not ground contact.
    """
    zs = np.asarray(z_setpoint, dtype=float)
    zp = np.asarray(z_pos, dtype=float)
    pos_ok = np.isfinite(zp)
    both = pos_ok & np.isfinite(zs)
    out = np.zeros(zp.size, dtype=bool)
    if pos_ok.sum() < 3:
        return out
    zmin = float(np.min(zp[pos_ok]))
    k = np.arange(zp.size)
    zf = np.interp(k, k[pos_ok], zp[pos_ok])  # positions only, bridged where missing
    w = max(1, int(round(0.5 / dt)))
    speed = np.convolve(np.abs(np.gradient(zf, dt)), np.ones(w) / w, mode="same")
    err = np.abs(np.where(both, zs - zp, 0.0))
    cand = pos_ok & (zp <= zmin + GROUND_HEIGHT) & (speed < GROUND_SPEED)
    cand &= (err > GROUND_ERROR) | ~both
    need = max(1, int(math.ceil(GROUND_MIN_S / dt)))
    strong = both & (err > GROUND_ERROR)
    building = both & (err > 0.5 * GROUND_ERROR)  # touch-down / lift-off
    near = int(round(1.0 / dt))
    for a, b in runs(cand):
        if b - a < need:
            continue
        if not strong[a:b].any():
            # still, low, no setpoint: on the ground only next to a setpoint it could not reach
            # (a hover under velocity control is still and low too, and tracks before and after)
            if not (strong[max(0, a - near) : a].any() or strong[b : b + near].any()):
                continue
        while a > 0 and building[a - 1]:
            a -= 1
        while b < zp.size and building[b]:
            b += 1
        out[a:b] = True
    return _dilate(out, int(round(GROUND_MARGIN_S / dt))) & pos_ok


def _trim(sp: NDArray, a: int, b: int, dt: float, min_excitation: float) -> tuple[int, int]:
    """``[a, b)`` trimmed to LEAD_S before the first and TAIL_S after the last setpoint motion."""
    s = sp[a:b]
    q = max(0.5 * min_excitation, 0.01 * float(np.ptp(s)))
    moved = np.flatnonzero(np.abs(s - s[0]) >= q)
    if moved.size == 0:
        return a, b
    first = int(moved[0])
    left = np.flatnonzero(np.abs(s - s[-1]) >= q)
    last = int(left[-1]) + 1 if left.size else s.size
    lo = max(0, first - int(round(LEAD_S / dt)))
    hi = min(s.size, last + int(round(TAIL_S / dt)))
    return a + lo, a + hi


def pick_segments(
    setpoint: NDArray,
    pos: NDArray,
    dt: float,
    *,
    controlled: NDArray | None = None,
    min_excitation: float = 0.01,
    ground: NDArray | None = None,
    axes: str = "xyz",
) -> dict[str, AxisSegments]:
    """The segments of every axis in ``axes`` (see the module doc).

    Parameters
    ----------
    setpoint, pos
        ``(N, 3)`` m (any common origin; non-finite values allowed).
    dt
        Sample period (s).
    controlled
        ``(N, 3)`` bool: the position loop of that axis tracked the setpoint
        (flight modes); ``None``: every sample.
    min_excitation
        Least setpoint peak to peak (m) of a kept segment.
    ground
        ``(N,)`` bool: on the ground by another account (a land detector), added
        to :func:`ground_contact`.
    axes
        Axes to look at.
    """
    sp = np.asarray(setpoint, dtype=float)
    po = np.asarray(pos, dtype=float)
    N = sp.shape[0]
    ctrl = np.ones((N, 3), dtype=bool) if controlled is None else np.asarray(controlled, bool)
    gnd = ground_contact(sp[:, 2], po[:, 2], dt)
    if ground is not None:
        gnd = gnd | np.asarray(ground, dtype=bool)
    need = max(MIN_SEGMENT_SAMPLES, int(math.ceil(MIN_SEGMENT_S / dt)))
    out: dict[str, AxisSegments] = {}
    for a in axes:
        i = AXES.index(a)
        finite = np.isfinite(sp[:, i]) & np.isfinite(po[:, i])
        usable = finite & ctrl[:, i] & ~gnd
        dropped = {
            "non-finite": int((~finite).sum()),
            "not position-controlled": int((finite & ~ctrl[:, i]).sum()),
            "ground contact": int((finite & ctrl[:, i] & gnd).sum()),
            "quiet": 0,
            "too short": 0,
        }
        segs, best = [], 0.0
        short_excited = 0.0
        run_ptp = 0.0
        for lo, hi in runs(usable):
            run_ptp = max(run_ptp, float(np.ptp(sp[lo:hi, i])))
            t0, t1 = _trim(sp[:, i], lo, hi, dt, min_excitation)
            dropped["quiet"] += (hi - lo) - (t1 - t0)
            ex = float(np.ptp(sp[t0:t1, i]))
            if ex < min_excitation:
                dropped["quiet"] += t1 - t0
                continue
            if t1 - t0 < need:
                dropped["too short"] += t1 - t0
                short_excited = max(short_excited, ex)
                continue
            segs.append((t0, t1))
            best = max(best, ex)
        reason = None
        if not segs:
            longest = max((hi - lo for lo, hi in runs(usable)), default=0)
            reason = _why_none(
                sp[:, i], finite, ctrl[:, i], gnd, usable, min_excitation, longest, need, run_ptp
            )
            if reason is None:
                reason = (
                    f"too short: the excited runs are shorter than {need} samples "
                    f"({need * dt:.3g} s)"
                    if short_excited >= min_excitation
                    else _no_excitation(run_ptp, min_excitation)
                )
        out[a] = AxisSegments(a, tuple(segs), best, reason, dropped)
    return out


def _ptp(x: NDArray) -> float:
    return float(np.ptp(x)) if x.size else 0.0


def _no_excitation(ptp: float, min_excitation: float) -> str:
    return (
        f"no excitation: the setpoint moves by {ptp:.3g} m peak to peak at most in a usable "
        f"run (needs {min_excitation:g} m)"
    )


def _why_none(sp, finite, ctrl, gnd, usable, min_excitation, longest, need, run_ptp):
    if not finite.any():
        return "no setpoint or no position on this axis anywhere in the record"
    if not (finite & ctrl).any():
        return "not position-controlled anywhere in the record (velocity or manual control)"
    if not usable.any():
        return "only ground contact: the vehicle is on the ground whenever the axis is controlled"
    on_ground = _ptp(sp[finite & ctrl & gnd])
    if on_ground < min_excitation:
        return None
    if longest < need:
        return (
            "only ground contact: the setpoint moves while the vehicle is on the ground; "
            f"no run in the air lasts {need} samples"
        )
    if run_ptp < min_excitation:
        return (
            f"{_no_excitation(run_ptp, min_excitation)}; it moves by {on_ground:.3g} m only "
            "during ground contact"
        )
    return None
