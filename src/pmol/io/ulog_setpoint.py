"""Which PX4 setpoint topic a ULog import takes (``setpoint_topic="auto"``).

Of ``vehicle_local_position_setpoint`` (the position controller's own) and
``trajectory_setpoint`` (its input), :func:`choose_setpoint` takes the one the
position loop consumed at the higher rate: ``trajectory_setpoint`` only if it is
logged faster (by 20 %) *and* equals the controller's setpoint on samples logged
together (median within :data:`AGREE_M`); it says why in words.
"""

from __future__ import annotations

import math

import numpy as np

from pmol.errors import InputError
from pmol.io.resample import Stream, prepare

__all__ = ["AGREE_M", "PAIR_DT", "choose_setpoint"]

#: trajectory_setpoint counts as consumed when it equals the controller's setpoint
#: to this (m, median over samples logged within PAIR_DT of each other).
AGREE_M = 0.05
PAIR_DT = 0.02


def _finite_rate(s: Stream, source: str) -> tuple[float, float]:
    t, v, st = prepare(s, source)
    fin = np.isfinite(v).any(axis=1)
    span = max(st.t_last - st.t_first, 1e-9)
    return float(fin.sum() / span), st.rate


def _agreement(a: Stream, b: Stream, source: str) -> tuple[int, float]:
    """Pairs of samples of ``a`` and ``b`` logged within PAIR_DT, and the median
    |difference| (m) where both are finite."""
    ta, va, _ = prepare(a, source)
    tb, vb, _ = prepare(b, source)
    j = np.clip(np.searchsorted(tb, ta), 1, tb.size - 1)
    j = np.where(np.abs(tb[j - 1] - ta) < np.abs(tb[j] - ta), j - 1, j)
    close = np.abs(tb[j] - ta) <= PAIR_DT
    d = np.abs(vb[j] - va)[close]
    d = d[np.isfinite(d)]
    return int(close.sum()), float(np.median(d)) if d.size else math.inf


def choose_setpoint(cands: dict[str, Stream], wanted: str, source: str) -> tuple[Stream, str]:
    ctrl, traj = cands.get("vehicle_local_position_setpoint"), cands.get("trajectory_setpoint")
    rates = {k: _finite_rate(s, source) for k, s in cands.items()}

    def desc(k: str) -> str:
        fin, rate = rates[k]
        return f"{k} {rate:.3g} Hz (finite {fin:.3g} Hz)"

    if wanted != "auto":
        if wanted not in cands:
            raise InputError(
                f"{source}: setpoint_topic",
                f"a topic of the log with finite x, y, z: one of {sorted(cands)}",
                wanted,
            )
        return cands[wanted], f"{desc(wanted)}, as asked"
    if ctrl is not None and traj is not None:
        n_pairs, med = _agreement(traj, ctrl, source)
        consumed = n_pairs > 0 and med <= AGREE_M
        how = (
            f"trajectory_setpoint equals the controller's setpoint on {n_pairs} samples logged "
            f"within {1e3 * PAIR_DT:.0f} ms (median |difference| {med:.3g} m)"
            if consumed
            else f"trajectory_setpoint differs from the controller's setpoint "
            f"(median |difference| {med:.3g} m on {n_pairs} samples logged together)"
        )
        pick = (
            "trajectory_setpoint"
            if consumed
            and rates["trajectory_setpoint"][0]
            > (rates["vehicle_local_position_setpoint"][0] * 1.2)
            else "vehicle_local_position_setpoint"
        )
        return cands[pick], (
            f"{pick}: of what the position loop consumed, the higher rate "
            f"({desc('vehicle_local_position_setpoint')}, the controller's own; "
            f"{desc('trajectory_setpoint')}; {how})"
        )
    k = next(iter(cands))
    return cands[k], f"{desc(k)}, the only setpoint topic with finite positions"
