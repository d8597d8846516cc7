"""End-to-end latency of a live flight: source sample published -> target shift received.

The shift for the target's sample ``i`` needs sample ``i + L_k`` of every source ``k``
it learns from (``L_k`` its lead); its latency is the time from the publication of the
last of those samples to the reception of the shift, on one machine's monotonic clock
(``CLOCK_MONOTONIC`` is shared by the processes of a machine). Samples whose shift
needed the end of a source's flight (the last ``L_k``) are left out.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError

__all__ = ["end_to_end", "summarize"]


def end_to_end(
    sent: Mapping[str, Sequence[float]],
    received: Mapping[int, float],
    leads: Mapping[str, int],
    *,
    since: str = "last",
) -> NDArray[np.float64]:
    """Latencies (s) of the target's shifts, in sample order.

    Parameters
    ----------
    sent
        Per source name, the monotonic time each sample ``0, 1, ...`` was published.
    received
        Per target sample ``i``, the monotonic time its shift was received.
    leads
        Per source the target learns from, its lead (samples).
    since
        ``"last"``: from the publication of the last of the samples the shift needs (the
        chain's own latency); ``"first"``: from the first of them (what a vehicle that
        waits for the shift sees when its sources publish at the same instant).
    """
    if since not in ("last", "first"):
        raise InputError("since", "'last' or 'first'", since)
    pick = max if since == "last" else min
    out = []
    for i in sorted(received):
        need = []
        for name, lead in leads.items():
            j = i + lead
            times = sent.get(name, ())
            if j >= len(times):
                need = None
                break
            need.append(times[j])
        if need:
            out.append(received[i] - pick(need))
    return np.asarray(out, dtype=float)


def summarize(latency_s: Sequence[float]) -> dict:
    """``{"count", "p50_ms", "p99_ms", "max_ms"}`` (ms, exact percentiles)."""
    x = np.asarray(latency_s, dtype=float)
    if x.size == 0:
        return {"count": 0}
    return {
        "count": int(x.size),
        "p50_ms": float(np.percentile(x, 50) * 1e3),
        "p99_ms": float(np.percentile(x, 99) * 1e3),
        "max_ms": float(x.max() * 1e3),
    }
