"""The figure of a flight: route, position and error per axis, against another flight."""

from __future__ import annotations

from typing import Any

import numpy as np

from pmol.results import safe_figure
from pmol.validate import AXES

_ROUTE = dict(color="0.72", lw=3.0, solid_capstyle="round")
_THIS, _OTHER = "#1f5fbf", "#d1495b"


def flight_figure(flight: Any, compare: Any = None, title: str | None = None):
    """Per axis (rows x, y, z): the route and the position (left), the error
    ``route - pos`` (right); ``compare`` (another flight) in a second colour.

    A figure that fails to draw shows why (:func:`pmol.results.safe_figure`).
    """
    return safe_figure(
        lambda: _draw(flight, compare, title), f"the figure of flight {flight.label!r}"
    )


def _name(f: Any) -> str:
    return f.label if f.label == f.vehicle else f"{f.label} ({f.vehicle})"


def _draw(flight: Any, compare: Any, title: str | None):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 6.0), layout="constrained")
    axs = fig.subplots(3, 2, sharex=True, squeeze=False)
    flights = [(flight, _THIS)] + ([(compare, _OTHER)] if compare is not None else [])
    for i, ax in enumerate(AXES):
        left, right = axs[i]
        left.plot(flight.t, flight.route[:, i], label="route", **_ROUTE)
        for f, color in flights:
            left.plot(f.t, f.pos[:, i], color=color, lw=1.1, label=_name(f))
            right.plot(f.t, f.error[:, i], color=color, lw=1.0, label=_name(f))
        left.set_ylabel(f"{ax} (m)", fontsize=9)
        right.set_ylabel(f"error {ax} (m)", fontsize=9)
        right.axhline(0.0, color="0.6", lw=0.6)
        for a in (left, right):
            a.grid(True, color="0.9", lw=0.6)
            a.tick_params(labelsize=8)
    for a in axs[-1]:
        a.set_xlabel("t (s)", fontsize=9)
    axs[0][0].legend(fontsize=8, loc="best")
    rms = ", ".join(f"{_name(f)}: {1e3 * float(np.nanmax(f.rms_error)):.3g} mm" for f, _ in flights)
    fig.suptitle(title or f"flight {_name(flight)}; largest RMS error per axis {rms}", fontsize=10)
    return fig
