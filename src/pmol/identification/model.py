"""Result of an identification: per-axis models, their quality, TOML output, plots."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError, ModelError, OptionalDependencyError
from pmol.io.atomic import atomic_write_text
from pmol.validate import AXES

__all__ = ["AxisModel", "IdentifiedModel", "nrmse_fit"]


def nrmse_fit(y: NDArray, yhat: NDArray) -> float:
    """NRMSE fit in %: ``100 (1 - |y - yhat| / |y - mean(y)|)`` (1-D arrays)."""
    y = np.asarray(y, dtype=float)
    den = np.linalg.norm(y - y.mean())
    if den == 0:
        return -math.inf
    return float(100.0 * (1.0 - np.linalg.norm(y - yhat) / den))


@dataclass
class AxisModel:
    """The identified closed loop of one position axis.

    Attributes
    ----------
    axis : str
        ``"x"``, ``"y"`` or ``"z"`` (the output).
    order : int
        Number of poles of the identified dynamics (dead-time approximation excluded).
    den : ndarray
        Continuous denominator (s), highest power first, monic; includes the
        first-order Padé factor of the dead time when ``dead_time > 0``.
    nums : dict
        Input axis -> continuous numerator (same convention); the axis itself
        is the diagonal entry, the others are coupling entries.
    poles : ndarray
        Continuous poles of the identified dynamics (rad/s).
    pole_std : ndarray
        1-sigma uncertainty of each pole (rad/s, same order), from the
        coefficient covariance (white residuals assumed).
    dc_gain : float
        Gain of the diagonal entry at ``s = 0``.
    fit : float
        NRMSE fit (%) of the simulated output on the held-out samples (on the
        estimation samples when ``holdout = 0``).
    fit_estimation : float
        The same on the estimation samples.
    band_hz : tuple of float
        Trusted band ``(f_lo, f_hi)`` Hz (see :mod:`pmol.identification.band`).
    offset : float
        Constant output offset (m) estimated with the model.
    dead_time : float
        Dead time (s) beyond the zero-order hold (``(delay - 1) dt``).
    residual_rms : float
        RMS of the simulation error on the estimation samples (m).
    dropped : dict
        Cross terms left out, input axis -> reason.
    order_scan : dict
        Order -> held-out fit (%) or the reason it was refused (``order="auto"``).
    """

    axis: str
    order: int
    den: NDArray
    nums: dict[str, NDArray]
    poles: NDArray
    pole_std: NDArray
    dc_gain: float
    fit: float
    fit_estimation: float
    band_hz: tuple[float, float]
    offset: float
    dead_time: float
    residual_rms: float
    dropped: dict[str, str] = field(default_factory=dict)
    order_scan: dict[int, Any] = field(default_factory=dict)
    # for plots: frequency grid (Hz), response-to-error power ratio (dB), relative uncertainty
    _freq: NDArray | None = field(default=None, repr=False)
    _snr_db: NDArray | None = field(default=None, repr=False)
    _rel_std: NDArray | None = field(default=None, repr=False)

    @property
    def coupling(self) -> list[str]:
        """Entry names ``"<input><output>"`` of the kept cross terms."""
        return [f"{j}{self.axis}" for j in self.nums if j != self.axis]

    def entries(self) -> dict[str, tuple[NDArray, NDArray]]:
        """Entry name -> (num, den): ``"x"`` for the diagonal, ``"zy"`` for couplings."""
        out = {}
        for j, num in self.nums.items():
            out[self.axis if j == self.axis else f"{j}{self.axis}"] = (num, self.den)
        return out


def _check_name(name: object) -> str:
    ok = isinstance(name, str) and name and all(c.isalnum() or c in "_-" for c in name)
    if not ok:
        raise InputError("name", "a vehicle name of letters, digits, '_' or '-'", name)
    return name


@dataclass
class IdentifiedModel:
    """Closed-loop model of a vehicle identified from one record.

    Attributes
    ----------
    axes : dict
        Output axis -> :class:`AxisModel` (the identified axes only).
    dt : float
        Sample period of the data (s).
    method : str
        Identification method (``"oe"``, ``"arx"``, ...).
    holdout : float
        Fraction of samples (at the end) held out for validation.
    n_samples, n_estimation : int
        Samples in the record and used for the fit.
    delay : int
        Input-output delay in samples (1: zero-order hold only).
    source : str
        Where the data came from (file name), for the metadata.
    u, y, yhat : ndarray
        ``(N, 3)`` input and output deviations (m) and the model's simulated output.
    """

    axes: dict[str, AxisModel]
    dt: float
    method: str
    holdout: float
    n_samples: int
    n_estimation: int
    delay: int
    source: str
    u: NDArray = field(repr=False)
    y: NDArray = field(repr=False)
    yhat: NDArray = field(repr=False)

    # ------------------------------------------------------------- reports
    @property
    def fit(self) -> dict[str, float]:
        """Axis -> held-out NRMSE fit (%)."""
        return {a: m.fit for a, m in self.axes.items()}

    @property
    def poles(self) -> dict[str, NDArray]:
        """Axis -> continuous poles (rad/s)."""
        return {a: m.poles for a, m in self.axes.items()}

    @property
    def dc_gain(self) -> dict[str, float]:
        """Axis -> DC gain of the diagonal entry."""
        return {a: m.dc_gain for a, m in self.axes.items()}

    @property
    def band_hz(self) -> dict[str, tuple[float, float]]:
        """Axis -> trusted band (Hz)."""
        return {a: m.band_hz for a, m in self.axes.items()}

    def summary(self) -> str:
        """Per-axis fit, poles and trusted band, as lines of text."""
        fit_on = "held-out" if self.holdout > 0 else "estimation"
        lines = [
            f"{self.method} model from {self.n_samples} samples at dt = {self.dt:g} s "
            f"({self.n_samples - self.n_estimation} held out)"
        ]
        for a, m in self.axes.items():
            order_ = np.lexsort((m.poles.imag, np.abs(m.poles)))
            poles = ", ".join(
                f"{_pole_str(p)} (+-{sd:.2g})"
                for p, sd in zip(m.poles[order_], m.pole_std[order_], strict=True)
            )
            lo, hi = m.band_hz
            band = "none" if math.isnan(lo) else f"{lo:.3g}-{hi:.3g} Hz"
            lines.append(
                f"  {a}: fit {m.fit:.1f} % ({fit_on}), order {m.order}, DC gain {m.dc_gain:.3f}, "
                f"poles [{poles}] rad/s, trusted {band}"
            )
            if m.dead_time > 0:
                lines.append(f"     dead time {m.dead_time:g} s (first-order Pade in the model)")
            for c in m.coupling:
                lines.append(f"     coupling {c} kept")
            for j, why in m.dropped.items():
                lines.append(f"     coupling {j}{a} dropped: {why}")
        return "\n".join(lines)

    def to_frame(self):
        """One row per axis (fit, order, DC gain, band, poles); needs pandas."""
        try:
            import pandas as pd
        except ImportError as exc:
            raise OptionalDependencyError("pandas", "frame", "IdentifiedModel.to_frame") from exc
        rows = []
        for a, m in self.axes.items():
            rows.append(
                {
                    "axis": a,
                    "fit_percent": m.fit,
                    "order": m.order,
                    "dc_gain": m.dc_gain,
                    "band_lo_hz": m.band_hz[0],
                    "band_hi_hz": m.band_hz[1],
                    "poles": [complex(p) for p in _sorted_poles(m.poles)],
                    "coupling": ",".join(m.coupling),
                    "dead_time": m.dead_time,
                }
            )
        return pd.DataFrame(rows).set_index("axis")

    # -------------------------------------------------------- conversions
    def transfer_functions(self) -> dict[str, Any]:
        """Entry name -> continuous python-control ``TransferFunction``.

        Names are ``"x"``, ``"y"``, ``"z"`` for the diagonal and ``"<input><output>"``
        (e.g. ``"zy"``) for couplings, as in the model file.
        """
        import control

        out = {}
        for m in self.axes.values():
            for name, (num, den) in m.entries().items():
                out[name] = control.tf(np.trim_zeros(np.asarray(num), "f"), den)
        return out

    def transfer_matrix(self):
        """The 3 x 3 continuous ``TransferFunction`` (outputs x, y, z; inputs x, y, z).

        Raises
        ------
        ModelError
            If an axis was not identified.
        """
        import control

        missing = [a for a in AXES if a not in self.axes]
        if missing:
            raise ModelError(f"axes {missing} were not identified: no 3 x 3 model")
        num = [[[0.0] for _ in AXES] for _ in AXES]
        den = [[[1.0] for _ in AXES] for _ in AXES]
        for i, a in enumerate(AXES):
            m = self.axes[a]
            for j, b in enumerate(AXES):
                if b in m.nums:
                    num[i][j] = list(np.trim_zeros(np.asarray(m.nums[b]), "f"))
                    den[i][j] = list(m.den)
        return control.tf(
            num, den, inputs=[f"sp_{a}" for a in AXES], outputs=[f"pos_{a}" for a in AXES]
        )

    def to_table(self) -> dict[str, Any]:
        """The ``[vehicles.NAME]`` table as a dict (entries and identification metadata)."""
        out: dict[str, Any] = {}
        coupling = {}
        for m in self.axes.values():
            for name, (num, den) in m.entries().items():
                tab = {
                    "num": [float(v) for v in np.trim_zeros(np.asarray(num), "f")],
                    "den": [float(v) for v in den],
                }
                if len(name) == 1:
                    out[name] = tab
                else:
                    coupling[name] = tab
        if coupling:
            out["coupling"] = coupling
        out["identification"] = self._metadata()
        return out

    def _metadata(self) -> dict[str, Any]:
        from pmol import __version__

        meta: dict[str, Any] = {
            "method": self.method,
            "source": self.source,
            "dt": self.dt,
            "samples": self.n_samples,
            "holdout": self.holdout,
            "fit_on": "held-out" if self.holdout > 0 else "estimation",
            "pmol_version": __version__,
        }
        for key, get in (
            ("fit_percent", lambda m: round(m.fit, 3)),
            ("order", lambda m: m.order),
            ("dc_gain", lambda m: m.dc_gain),
            ("band_hz", lambda m: [m.band_hz[0], m.band_hz[1]]),
            ("poles", lambda m: [[float(p.real), float(p.imag)] for p in _sorted_poles(m.poles)]),
            ("dead_time", lambda m: m.dead_time),
            ("offset", lambda m: m.offset),
        ):
            meta[key] = {a: get(m) for a, m in self.axes.items()}
        dropped = {f"{j}{a}": why for a, m in self.axes.items() for j, why in m.dropped.items()}
        if dropped:
            meta["dropped_coupling"] = dropped
        missing = [a for a in AXES if a not in self.axes]
        if missing:
            meta["not_identified"] = missing
        return meta

    def to_toml(self, name: str) -> str:
        """The model file text: ``[vehicles.NAME]`` entries and ``.identification``.

        Written with ``tomli_w``; floats keep full precision (``repr``).
        Axes that were not identified are missing (noted in a comment and in
        ``identification.not_identified``): such a file is not a full vehicle.
        """
        import tomli_w

        name = _check_name(name)
        lines = [
            f"# Closed loop of {name!r} identified by pmol ({self.method}) from "
            f"{self.source or 'data'}",
            "# continuous-time transfer functions from position setpoint to position,",
            "# coefficients highest power of s first; pmol discretises them with ZOH.",
        ]
        missing = [a for a in AXES if a not in self.axes]
        if missing:
            lines.append(f"# NOT identified (no excitation): {', '.join(missing)}")
        body = tomli_w.dumps({"vehicles": {name: _plain(self.to_table())}})
        return "\n".join(lines) + "\n" + body

    def write(self, path: str | os.PathLike, name: str) -> Path:
        """Write :meth:`to_toml` to ``path`` atomically (nothing is left on error)."""
        text = self.to_toml(name)
        path = Path(path)
        atomic_write_text(path, text)
        return path

    def vehicle_model(self, name: str = "identified", dt: float | None = None):
        """A :class:`pmol.models.vehicle.VehicleModel` from the model file table.

        ``dt`` defaults to the data's sample period.
        """
        from pmol.models.vehicle import VehicleModel

        return VehicleModel.from_table(name, self.to_table(), self.dt if dt is None else dt)

    # ---------------------------------------------------------------- plot
    def plot(self, path: str | os.PathLike | None = None):
        """Measured vs simulated output and Bode plots with the trusted band shaded.

        Uses matplotlib's object API (no pyplot, safe without a display).
        Saves to ``path`` (atomically) when given. Returns the ``Figure``.
        """
        from matplotlib.figure import Figure

        names = list(self.axes)
        fig = Figure(figsize=(4.2 * len(names), 9.0), layout="constrained")
        axs = fig.subplots(3, len(names), squeeze=False)
        t = np.arange(self.n_samples) * self.dt
        t_split = self.n_estimation * self.dt
        for c, a in enumerate(names):
            m = self.axes[a]
            i = AXES.index(a)
            ax = axs[0, c]
            ax.plot(t, self.y[:, i], lw=0.8, color="0.3", label="measured")
            ax.plot(t, self.yhat[:, i], lw=0.8, color="C0", label="model (simulated)")
            ax.plot(t, self.u[:, i], lw=0.6, color="C1", alpha=0.5, label="setpoint")
            if self.n_estimation < self.n_samples:
                ax.axvspan(t_split, t[-1], color="C2", alpha=0.08, label="held out")
            ax.set_title(f"{a}: fit {m.fit:.1f} %, order {m.order}")
            ax.set_xlabel("t (s)")
            ax.set_ylabel(f"{a} deviation (m)")
            ax.legend(fontsize=7, loc="best")
            f = m._freq if m._freq is not None else np.geomspace(0.01, 0.5 / self.dt, 200)
            num, den = m.nums[a], m.den
            s = 2j * np.pi * f
            G = np.polyval(num, s) / np.polyval(den, s)
            mag, ph = axs[1, c], axs[2, c]
            mag.semilogx(f, 20 * np.log10(np.abs(G)), color="C0", label=f"{a} -> {a}")
            for j, numj in m.nums.items():
                if j != a:
                    Gj = np.polyval(numj, s) / np.polyval(den, s)
                    mag.semilogx(
                        f, 20 * np.log10(np.abs(Gj) + 1e-300), lw=0.8, label=f"coupling {j}{a}"
                    )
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


def _sorted_poles(p: NDArray) -> NDArray:
    p = np.asarray(p, dtype=complex)
    return p[np.lexsort((p.imag, np.abs(p)))]


def _pole_str(p: complex) -> str:
    if abs(p.imag) < 1e-9 * max(1.0, abs(p)):
        return f"{p.real:.4g}"
    return f"{p.real:.4g}{p.imag:+.4g}j"


def _plain(v: Any) -> Any:
    """``v`` with numpy scalars and tuples turned into the types ``tomli_w`` writes."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_plain(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    return v
