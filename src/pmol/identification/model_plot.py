"""The plot of an identification: measured vs simulated output and Bode plots per axis.

:func:`plot_model` (called by
:meth:`~pmol.identification.model.IdentifiedModel.plot`) draws, for every
identified axis, the setpoint, the measured and the simulated position with the
held-out parts on the record's clock, then the gain and phase of the direct path
(and the gain of the kept couplings) with the response measured from the data
(:func:`~pmol.identification.empirical.empirical_response`), the trusted band
shaded and resonances outside it flagged
(:func:`~pmol.identification.quality.resonances_outside_band`).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pmol.errors import ModelError
from pmol.identification.empirical import empirical_response
from pmol.identification.quality import resonances_outside_band
from pmol.validate import AXES

if TYPE_CHECKING:
    from pmol.identification.model import IdentifiedModel

__all__ = ["plot_model"]


def plot_model(model: IdentifiedModel, path: str | os.PathLike | None = None):
    """Measured vs simulated output and Bode plots with the trusted band shaded.

    Times are the record's own clock (``model.t``). The Bode panels show the
    model, the response measured from the data (dots, where the data are
    coherent) and flag resonances outside the trusted band. Uses matplotlib's
    object API (no pyplot, safe without a display). Saves to ``path``
    (atomically) when given. Returns the ``Figure``.
    """
    from matplotlib.figure import Figure

    names = list(model.axes)
    if not names:
        raise ModelError("no axis was identified: nothing to plot")
    fig = Figure(figsize=(4.4 * len(names), 9.0), layout="constrained")
    axs = fig.subplots(3, len(names), squeeze=False)
    t = model.t
    f_meas, H_meas, coh = empirical_response(model.u, model.y, model.dt)
    for c, a in enumerate(names):
        m = model.axes[a]
        i = AXES.index(a)
        ax = axs[0, c]
        inside = np.isfinite(model.yhat[:, i])
        meas = np.where(inside, model.y[:, i], np.nan)
        ax.plot(t, model.u[:, i], lw=0.8, color="C1", alpha=0.6, label="setpoint")
        ax.plot(t, meas, lw=0.9, color="0.2", label="measured position")
        ax.plot(t, model.yhat[:, i], lw=0.9, color="C0", ls="--", label="model (simulated)")
        for k, (h0, h1) in enumerate(m.held_out):
            lab = "held out for the fit" if k == 0 else None
            ax.axvspan(h0, h1, color="C2", alpha=0.08, label=lab)
        ax.set_title(f"{a}: held-out fit {m.fit:.1f} %, {m.order} poles", fontsize=10)
        ax.set_xlabel("time (s, the record's clock)")
        ax.set_ylabel(f"{a}, change from the first sample (m)")
        ax.legend(fontsize=7, loc="best")
        f = m._freq if m._freq is not None else np.geomspace(0.01, 0.5 / model.dt, 200)
        s = 2j * np.pi * f
        G = np.polyval(m.num, s) / np.polyval(m.den, s)
        mag, ph = axs[1, c], axs[2, c]
        mag.semilogx(f, 20 * np.log10(np.abs(G)), color="C0", label=f"model, {a} setpoint")
        for cm in m.coupling.values():
            Gj = np.polyval(cm.num, s) / np.polyval(cm.den, s)
            mag.semilogx(f, 20 * np.log10(np.abs(Gj) + 1e-300), lw=0.8, label=f"coupling {cm.name}")
        ph.semilogx(f, np.degrees(np.unwrap(np.angle(G))), color="C0")
        if H_meas is not None:
            ok = (coh[:, i] > 0.8) & (f_meas < 0.8 * 0.5 / model.dt)
            if np.any(ok):
                h = H_meas[ok, i, i]
                mag.semilogx(
                    f_meas[ok],
                    20 * np.log10(np.abs(h)),
                    "o",
                    ms=3,
                    color="0.35",
                    label="measured (coherence > 0.8)",
                )
                ph.semilogx(f_meas[ok], np.degrees(np.angle(h)), "o", ms=3, color="0.35")
        lo, hi = m.band_hz
        for axx in (mag, ph):
            if not math.isnan(lo):
                lab = "trusted band" if axx is mag else None
                axx.axvspan(lo, hi, color="C2", alpha=0.12, label=lab)
            axx.grid(True, which="both", lw=0.3)
        for fn, peak in resonances_outside_band(m.num, m.den, m.band_hz, 0.5 / model.dt):
            right = fn > np.sqrt(f[0] * f[-1])  # label on the side with room
            for axx in (mag, ph):
                axx.axvline(fn, color="C3", ls=":", lw=1.2)
            mag.annotate(
                f"resonance {peak:+.1f} dB at {fn:.2g} Hz\n"
                "outside the trusted band:\nnot supported by the data",
                (fn, 0.97),
                xycoords=("data", "axes fraction"),
                ha="right" if right else "left",
                va="top",
                fontsize=7,
                color="C3",
                xytext=(-3 if right else 3, 0),
                textcoords="offset points",
            )
        band = "no trusted band" if math.isnan(lo) else f"trusted {lo:.3g}-{hi:.3g} Hz"
        mag.set_title(f"{band} (shaded): {a} setpoint to position", fontsize=10)
        mag.set_ylabel("magnitude (dB)")
        mag.legend(fontsize=7, loc="lower left")
        ph.set_ylabel("phase (deg)")
        ph.set_xlabel("frequency (Hz)")
    if path is not None:
        from pmol.io import atomic_path

        path = Path(path)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=110)
    return fig
