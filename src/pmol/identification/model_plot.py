"""The plot of an identification: measured vs simulated output and Bode plots per axis.

:func:`plot_model` (called by
:meth:`~pmol.identification.model.IdentifiedModel.plot`) draws, for every
identified axis, the measured and the simulated position with the setpoint and
the held-out parts, the gain of the direct path and of the kept couplings with
the response-to-error power ratio, and the phase, with the trusted band shaded.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pmol.errors import ModelError
from pmol.validate import AXES

if TYPE_CHECKING:
    from pmol.identification.model import IdentifiedModel

__all__ = ["plot_model"]


def plot_model(model: IdentifiedModel, path: str | os.PathLike | None = None):
    """Measured vs simulated output and Bode plots with the trusted band shaded.

    Uses matplotlib's object API (no pyplot, safe without a display).
    Saves to ``path`` (atomically) when given. Returns the ``Figure``.
    """
    from matplotlib.figure import Figure

    names = list(model.axes)
    if not names:
        raise ModelError("no axis was identified: nothing to plot")
    fig = Figure(figsize=(4.2 * len(names), 9.0), layout="constrained")
    axs = fig.subplots(3, len(names), squeeze=False)
    t = model.t
    for c, a in enumerate(names):
        m = model.axes[a]
        i = AXES.index(a)
        ax = axs[0, c]
        inside = np.isfinite(model.yhat[:, i])
        meas = np.where(inside, model.y[:, i], np.nan)
        ax.plot(t, meas, lw=0.8, color="0.3", label="measured")
        ax.plot(t, model.yhat[:, i], lw=0.8, color="C0", label="model (simulated)")
        ax.plot(t, model.u[:, i], lw=0.6, color="C1", alpha=0.5, label="setpoint")
        for k, (h0, h1) in enumerate(m.held_out):
            ax.axvspan(h0, h1, color="C2", alpha=0.08, label="held out" if k == 0 else None)
        ax.set_title(f"{a}: fit {m.fit:.1f} %, order {m.order}")
        ax.set_xlabel("t (s)")
        ax.set_ylabel(f"{a} (m)")
        ax.legend(fontsize=7, loc="best")
        f = m._freq if m._freq is not None else np.geomspace(0.01, 0.5 / model.dt, 200)
        s = 2j * np.pi * f
        G = np.polyval(m.num, s) / np.polyval(m.den, s)
        mag, ph = axs[1, c], axs[2, c]
        mag.semilogx(f, 20 * np.log10(np.abs(G)), color="C0", label=f"{a} -> {a}")
        for cm in m.coupling.values():
            Gj = np.polyval(cm.num, s) / np.polyval(cm.den, s)
            mag.semilogx(f, 20 * np.log10(np.abs(Gj) + 1e-300), lw=0.8, label=f"coupling {cm.name}")
        ph.semilogx(f, np.degrees(np.unwrap(np.angle(G))), color="C0")
        if m._snr_db is not None:
            twin = mag.twinx()
            twin.semilogx(f, m._snr_db, color="C1", lw=0.6, alpha=0.6)
            twin.set_ylabel("response / error power (dB)", fontsize=7, color="C1")
            twin.set_ylim(-40, 80)
        lo, hi = m.band_hz
        for axx in (mag, ph):
            if not math.isnan(lo):
                axx.axvspan(lo, hi, color="C2", alpha=0.12)
            axx.grid(True, which="both", lw=0.3)
        band = "no trusted band" if math.isnan(lo) else f"trusted {lo:.3g}-{hi:.3g} Hz"
        mag.set_title(band)
        mag.set_ylabel("magnitude (dB)")
        mag.legend(fontsize=7, loc="lower left")
        ph.set_ylabel("phase (deg)")
        ph.set_xlabel("frequency (Hz)")
    if path is not None:
        from pmol.io.atomic import atomic_path

        path = Path(path)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=110)
    return fig
