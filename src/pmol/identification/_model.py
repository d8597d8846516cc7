"""Result of an identification: per-axis models or why not, their quality, conversions.

:class:`IdentifiedModel` holds, per axis, an :class:`AxisModel` (the direct path,
its couplings, fit, poles, bands, warnings) or an :class:`AxisStatus` saying why
the axis was not identified, with the data; its text summary, a frame, and the
python-control and pmol model conversions are here. Its model file lives in
:mod:`pmol.identification`, its plot in
:mod:`pmol.identification` (the methods ``to_table``, ``to_toml``,
``write`` and ``plot`` call them). :func:`resonances_outside_band`
(:mod:`pmol.identification`) and :func:`empirical_response`
(:mod:`pmol.identification`) are re-exported here.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError, ModelError, OptionalDependencyError
from pmol.identification._empirical import empirical_response
from pmol.identification._quality import (
    damping,
    natural_frequency_hz,
    resonances_outside_band,
    sorted_poles,
)
from pmol.io import atomic_write_text
from pmol.results import safe_figure
from pmol.signals import EXPLAINED_MIN, fit_percent
from pmol.validate import AXES


def nrmse_fit(y: NDArray, yhat: NDArray) -> float:
    """NRMSE fit in %: ``100 (1 - |y - yhat| / |y - mean(y)|)`` (1-D arrays)."""
    return fit_percent([np.asarray(y, dtype=float)], [np.asarray(yhat, dtype=float)])


@dataclass
class CouplingModel:
    """A kept coupling path ``input -> output``, with its own dynamics.

    Attributes
    ----------
    name : str
        ``"<input><output>"``, e.g. ``"zy"``.
    num, den : ndarray
        Continuous transfer function (highest power of s first).
    poles, pole_std : ndarray
        Its poles (rad/s) and their 1-sigma uncertainty.
    dc_gain : float
    contribution : float
        RMS of its simulated response relative to the output's RMS deviation.
    p_value : float
        Wald test of "the path is zero" on the estimation data.
    held_out_gain : float
        Relative drop of the held-out RMS error when the path is added.
    """

    name: str
    num: NDArray
    den: NDArray
    poles: NDArray
    pole_std: NDArray
    dc_gain: float
    contribution: float
    p_value: float
    held_out_gain: float


@dataclass
class AxisModel:
    """The identified closed loop of one position axis.

    Attributes
    ----------
    axis : str
        ``"x"``, ``"y"`` or ``"z"`` (the output).
    order : int
        Poles of the direct path (dead-time approximation excluded).
    num, den : ndarray
        Direct path ``setpoint -> position`` (continuous, highest power
        first, ``den`` monic; includes the first-order Padé factor of the
        dead time when ``dead_time > 0``).
    poles, pole_std : ndarray
        Poles of the direct path (rad/s) and their 1-sigma uncertainty, from
        the parameter covariance (white residuals assumed).
    damping, natural_frequency_hz : ndarray
        Per pole (same order as ``poles``).
    dc_gain : float
        Gain of the direct path at ``s = 0`` (1 exactly unless ``free_dc``).
    peak_db : float
        Largest gain of the direct path (dB).
    fit, fit_estimation : float
        NRMSE fit (%) of the simulated output on the held-out samples (the
        estimation samples when ``holdout = 0``) and on the estimation samples.
    error_fit : float
        NRMSE fit (%) of the tracking error ``r - y`` by the model's ``r - yhat``
        on the same samples as ``fit``. Much lower than ``fit`` (a position fit is
        dominated by the setpoint): it says how much of the error a learned shift
        built on this model can act on; below about 50 % most of the error is what
        the model does not explain (wind, disturbances, noise).
    band_hz : tuple of float
        Trusted band ``(f_lo, f_hi)`` Hz (see :mod:`pmol.identification`).
    excited_hz : tuple of float
        Where the setpoint moves (Hz): the poles must lie within a factor 3 of it.
    coupling : dict
        Kept coupling paths into this axis, by input axis.
    dropped : dict
        Candidate coupling inputs left out, input axis -> reason.
    segments : list of (float, float)
        Times (s) of the segments used, ``[t0, t1]``.
    held_out : list of (float, float)
        Times (s) of the held-out parts.
    offsets : list of float
        Constant per segment (m), only with a free DC gain; zeros otherwise.
    dead_time : float
        Dead time (s) beyond the zero-order hold (``(delay - 1) dt``).
    residual_rms : float
        RMS of the simulation error on the estimation samples (m).
    order_scan : dict
        Order -> held-out fit (%) or the reason it was refused.
    warnings : list of str
        What an engineer must know before using the model.
    """

    axis: str
    order: int
    num: NDArray
    den: NDArray
    poles: NDArray
    pole_std: NDArray
    dc_gain: float
    peak_db: float
    fit: float
    fit_estimation: float
    band_hz: tuple[float, float]
    excited_hz: tuple[float, float] = (math.nan, math.nan)
    coupling: dict[str, CouplingModel] = field(default_factory=dict)
    dropped: dict[str, str] = field(default_factory=dict)
    segments: list[tuple[float, float]] = field(default_factory=list)
    held_out: list[tuple[float, float]] = field(default_factory=list)
    offsets: list[float] = field(default_factory=list)
    dead_time: float = 0.0
    residual_rms: float = math.nan
    order_scan: dict[int, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    error_fit: float = math.nan
    # for plots: frequency grid (Hz), response-to-error power ratio (dB), relative uncertainty
    _freq: NDArray | None = field(default=None, repr=False)
    _snr_db: NDArray | None = field(default=None, repr=False)
    _rel_std: NDArray | None = field(default=None, repr=False)

    @property
    def damping(self) -> NDArray:
        return damping(self.poles)

    @property
    def natural_frequency_hz(self) -> NDArray:
        return natural_frequency_hz(self.poles)

    @property
    def zeros(self) -> NDArray:
        """Zeros of the direct path (rad/s; dead-time approximation included)."""
        num = np.trim_zeros(np.asarray(self.num, dtype=float), "f")
        return np.roots(num) if num.size > 1 else np.zeros(0, dtype=complex)

    @property
    def nums(self) -> dict[str, NDArray]:
        """Input axis -> numerator of its path (the diagonal first)."""
        out = {self.axis: self.num}
        out.update({j: c.num for j, c in self.coupling.items()})
        return out

    def entries(self) -> dict[str, tuple[NDArray, NDArray]]:
        """Entry name -> (num, den): ``"x"`` for the diagonal, ``"zy"`` for couplings."""
        out = {self.axis: (self.num, self.den)}
        for c in self.coupling.values():
            out[c.name] = (c.num, c.den)
        return out


@dataclass(frozen=True)
class AxisStatus:
    """Whether an axis was identified, and why not.

    Attributes
    ----------
    axis : str
    identified : bool
    reason : str
        Why not (empty when identified).
    segments : tuple of (float, float)
        Times (s) of the segments that were tried.
    """

    axis: str
    identified: bool
    reason: str = ""
    segments: tuple[tuple[float, float], ...] = ()


@dataclass
class IdentifiedModel:
    """Closed-loop model of a vehicle identified from one record.

    Attributes
    ----------
    axes : dict
        Output axis -> :class:`AxisModel`, the identified axes only.
    status : dict
        Every axis looked at -> :class:`AxisStatus` (identified or why not).
    dt : float
        Sample period of the data (s).
    method : str
        Identification method (``"oe"``, ``"arx"``, ...).
    holdout : float
        Fraction of every segment (at its end) held out for validation.
    n_samples : int
        Samples in the record.
    delay : int
        Input-output delay in samples (1: zero-order hold only).
    free_dc : bool
        The DC gain was fitted (else ``P(0) = I``: direct paths 1, couplings 0).
    source : str
        Where the data came from (file name), for the metadata.
    t : ndarray
        ``(N,)`` sample times (s).
    u, y, yhat : ndarray
        ``(N, 3)`` setpoint and position (m, one common origin per axis) and
        the model's simulated output (NaN outside the segments).

    ``ok`` when every axis looked at was identified (:class:`pmol.Result`).
    """

    axes: dict[str, AxisModel]
    status: dict[str, AxisStatus]
    dt: float
    method: str
    holdout: float
    n_samples: int
    delay: int
    source: str
    free_dc: bool
    t: NDArray = field(repr=False)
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
        """Axis -> continuous poles of the direct path (rad/s)."""
        return {a: m.poles for a, m in self.axes.items()}

    @property
    def dc_gain(self) -> dict[str, float]:
        """Axis -> DC gain of the direct path."""
        return {a: m.dc_gain for a, m in self.axes.items()}

    @property
    def band_hz(self) -> dict[str, tuple[float, float]]:
        """Axis -> trusted band (Hz)."""
        return {a: m.band_hz for a, m in self.axes.items()}

    @property
    def not_identified(self) -> dict[str, str]:
        """Axis -> why it was not identified."""
        return {a: s.reason for a, s in self.status.items() if not s.identified}

    @property
    def warnings(self) -> tuple[str, ...]:
        """Every axis' warnings, prefixed with the axis."""
        return tuple(f"{a}: {w}" for a, m in self.axes.items() for w in m.warnings)

    @property
    def ok(self) -> bool:
        """True when every axis looked at was identified."""
        return not self.not_identified

    @property
    def message(self) -> str:
        """One line: the fit of every identified axis and why the others were not."""
        parts = [f"{a} fit {m.fit:.1f} %" for a, m in self.axes.items()]
        parts += [f"{a} not identified ({why})" for a, why in self.not_identified.items()]
        return f"{self.method} model at dt = {self.dt:g} s: " + "; ".join(parts)

    def summary(self) -> str:
        """Per-axis fit, poles, damping and trusted band, or why not, as lines of text."""
        fit_on = "held-out" if self.holdout > 0 else "estimation"
        dc = "free DC gain" if self.free_dc else "DC gain 1 (integral action)"
        lines = [f"{self.method} model at dt = {self.dt:g} s from {self.n_samples} samples, {dc}"]
        for a in AXES:
            st = self.status.get(a)
            if st is None:
                continue
            if not st.identified:
                lines.append(f"  {a}: NOT identified: {st.reason}")
                continue
            m = self.axes[a]
            order_ = np.lexsort((m.poles.imag, np.abs(m.poles)))
            poles = ", ".join(
                f"{_pole_str(p)} (+-{sd:.2g})"
                for p, sd in zip(m.poles[order_], m.pole_std[order_], strict=True)
            )
            zeta = ", ".join(f"{z:.2f}" for z in m.damping[order_])
            fn = ", ".join(f"{f:.3g}" for f in m.natural_frequency_hz[order_])
            lo, hi = m.band_hz
            segs = ", ".join(f"{t0:.1f}-{t1:.1f}" for t0, t1 in m.segments)
            lines.append(
                f"  {a}: fit {m.fit:.1f} % ({fit_on}), order {m.order}, DC gain {m.dc_gain:.3f}, "
                f"trusted {lo:.3g}-{hi:.3g} Hz, segments {segs} s"
            )
            lines.append(
                f"     tracking error r - y explained: {m.error_fit:.1f} % (same samples)"
                + (
                    ": most of the error is not in the model, learned shifts will act on "
                    "little of it"
                    if m.error_fit < EXPLAINED_MIN
                    else ""
                )
            )
            zs = ", ".join(_pole_str(z) for z in sorted_poles(m.zeros)) or "none"
            lines.append(f"     poles [{poles}] rad/s; damping [{zeta}]; f_n [{fn}] Hz")
            lines.append(f"     zeros [{zs}] rad/s")
            if m.dead_time > 0:
                lines.append(f"     dead time {m.dead_time:g} s (first-order Pade in the model)")
            for c in m.coupling.values():
                lines.append(
                    f"     coupling {c.name} kept: DC {c.dc_gain:.3g}, poles "
                    f"[{', '.join(_pole_str(p) for p in c.poles)}] rad/s, "
                    f"{100 * c.contribution:.2g} % of the output, held-out error "
                    f"-{100 * c.held_out_gain:.2g} %"
                )
            for j, why in m.dropped.items():
                lines.append(f"     coupling {j}{a} dropped: {why}")
            for w in m.warnings:
                lines.append(f"     WARNING: {w}")
        return "\n".join(lines)

    def to_frame(self):
        """One row per axis looked at (status, fit, order, DC gain, band, poles); needs pandas."""
        try:
            import pandas as pd
        except ImportError as exc:
            raise OptionalDependencyError("pandas", "frame", "IdentifiedModel.to_frame") from exc
        rows = []
        for a, st in self.status.items():
            m = self.axes.get(a)
            rows.append(
                {
                    "axis": a,
                    "identified": st.identified,
                    "reason": st.reason,
                    "fit_percent": m.fit if m else math.nan,
                    "order": m.order if m else 0,
                    "dc_gain": m.dc_gain if m else math.nan,
                    "band_lo_hz": m.band_hz[0] if m else math.nan,
                    "band_hi_hz": m.band_hz[1] if m else math.nan,
                    "poles": [complex(p) for p in sorted_poles(m.poles)] if m else [],
                    "coupling": ",".join(c.name for c in m.coupling.values()) if m else "",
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
            for name, (n_, d_) in self.axes[a].entries().items():
                j = AXES.index(name[0])
                num[i][j] = list(np.trim_zeros(np.asarray(n_), "f"))
                den[i][j] = list(d_)
        return control.tf(
            num, den, inputs=[f"sp_{a}" for a in AXES], outputs=[f"pos_{a}" for a in AXES]
        )

    def to_table(self) -> dict[str, Any]:
        """The ``[vehicles.NAME]`` table: entries of the identified axes and the metadata
        (:func:`~pmol.identification.model_table`)."""
        return model_table(self)

    def to_toml(self, name: str) -> str:
        """The model file text: ``[vehicles.NAME]`` entries and ``.identification``
        (:func:`~pmol.identification.model_toml`)."""
        return model_toml(self, name)

    def write(self, path: str | os.PathLike, name: str) -> Path:
        """Write :meth:`to_toml` to ``path`` atomically (nothing is left on error)."""
        return write_model(self, path, name)

    def vehicle_model(self, name: str = "identified", dt: float | None = None):
        """A :class:`pmol.models.VehicleModel` from the model file table.

        ``dt`` defaults to the data's sample period.
        """
        from pmol.models import VehicleModel

        return VehicleModel.from_table(name, self.to_table(), self.dt if dt is None else dt)

    # ---------------------------------------------------------------- plot
    def plot(self, path: str | os.PathLike | None = None):
        """Measured vs simulated output and Bode plots with the trusted band shaded.

        Times are the record's own clock (:attr:`t`). The Bode panels show the
        model, the response measured from the data (dots, where the data are
        coherent) and flag resonances outside the trusted band
        (:func:`~pmol.identification.plot_model`). Saves to ``path``
        (atomically) when given. Returns the matplotlib ``Figure`` (one that cannot be
        drawn shows why: :func:`pmol.results.safe_figure`).
        """
        fig = safe_figure(lambda: plot_model(self), "the figure of the identified model")
        if path is not None:
            from pmol.io import atomic_path

            path = Path(path)
            with atomic_path(path) as tmp:
                fig.savefig(tmp, format=path.suffix.lstrip(".") or "png", dpi=110)
        return fig


def _pole_str(p: complex) -> str:
    if abs(p.imag) < 1e-9 * max(1.0, abs(p)):
        return f"{p.real:.4g}"
    return f"{p.real:.4g}{p.imag:+.4g}j"


# -- from model_file ----------------------------------------------------------------------
def _check_name(name: object) -> str:
    ok = isinstance(name, str) and name and all(c.isalnum() or c in "_-" for c in name)
    if not ok:
        raise InputError("name", "a vehicle name of letters, digits, '_' or '-'", name)
    return name


def _floats(a) -> list[float]:
    return [float(v) for v in np.asarray(a, dtype=float).ravel()]


def _pole_pairs(p: NDArray) -> list[list[float]]:
    return [[float(x.real), float(x.imag)] for x in p]


def model_table(model: IdentifiedModel) -> dict[str, Any]:
    """The ``[vehicles.NAME]`` table: entries of the identified axes and the metadata."""
    out: dict[str, Any] = {}
    coupling = {}
    for a in AXES:
        m = model.axes.get(a)
        if m is None:
            continue
        for name, (num, den) in m.entries().items():
            tab = {"num": _floats(np.trim_zeros(np.asarray(num), "f")), "den": _floats(den)}
            if len(name) == 1:
                out[name] = tab
            else:
                coupling[name] = tab
    if coupling:
        out["coupling"] = coupling
    out["identification"] = _metadata(model)
    return out


def _metadata(model: IdentifiedModel) -> dict[str, Any]:
    from pmol import __version__

    meta: dict[str, Any] = {
        "method": model.method,
        "source": model.source,
        "dt": model.dt,
        "samples": model.n_samples,
        "holdout": model.holdout,
        "fit_on": "held-out" if model.holdout > 0 else "estimation",
        "dc_gain": "free" if model.free_dc else "unit (P(0) = I: integral action)",
        "pmol_version": __version__,
        "identified": [a for a in AXES if a in model.axes],
        "not_identified": [a for a in AXES if a in model.status and a not in model.axes],
    }
    for a in AXES:
        st = model.status.get(a)
        if st is None:
            continue
        if not st.identified:
            meta[a] = {
                "status": "not identified",
                "reason": st.reason,
                "segments_s": [[t0, t1] for t0, t1 in st.segments],
            }
            continue
        m = model.axes[a]
        order_ = np.lexsort((m.poles.imag, np.abs(m.poles)))
        p = m.poles[order_]
        info: dict[str, Any] = {
            "status": "identified",
            "fit_percent": round(m.fit, 3),
            "fit_estimation_percent": round(m.fit_estimation, 3),
            "error_fit_percent": round(m.error_fit, 3),
            "order": m.order,
            "dc_gain": m.dc_gain,
            "peak_db": round(m.peak_db, 3),
            "band_hz": [m.band_hz[0], m.band_hz[1]],
            "excited_hz": [m.excited_hz[0], m.excited_hz[1]],
            "poles": _pole_pairs(p),
            "pole_std": _floats(m.pole_std[order_]),
            "zeros": _pole_pairs(sorted_poles(m.zeros)),
            "damping": [round(float(z), 4) for z in damping(p)],
            "natural_frequency_hz": [float(f) for f in natural_frequency_hz(p)],
            "segments_s": [[t0, t1] for t0, t1 in m.segments],
            "held_out_s": [[t0, t1] for t0, t1 in m.held_out],
            "dead_time": m.dead_time,
            "residual_rms": m.residual_rms,
            "coupling_kept": [c.name for c in m.coupling.values()],
        }
        if model.free_dc:
            info["offsets"] = _floats(m.offsets)
        if m.dropped:
            info["coupling_dropped"] = {f"{j}{a}": why for j, why in m.dropped.items()}
        for c in m.coupling.values():
            info[f"coupling_{c.name}"] = {
                "poles": _pole_pairs(c.poles),
                "dc_gain": c.dc_gain,
                "contribution": c.contribution,
                "p_value": c.p_value,
                "held_out_gain": c.held_out_gain,
            }
        if m.warnings:
            info["warnings"] = list(m.warnings)
        meta[a] = info
    return meta


def model_toml(model: IdentifiedModel, name: str) -> str:
    """The model file text: ``[vehicles.NAME]`` entries and ``.identification``.

    Written by ``tomli_w`` (floats with full precision). Axes that were not
    identified have no entry (``identification.<axis>.status = "not
    identified"`` and the reason say why); such a file is a partial vehicle.
    """
    import tomli_w

    name = _check_name(name)
    tab = model_table(model)
    head = [
        f"# Closed loop of {name!r} identified by pmol ({model.method}) from "
        f"{model.source or 'data'}",
        "# continuous-time transfer functions from position setpoint to position,",
        "# coefficients highest power of s first; pmol discretises them with ZOH.",
    ]
    for a, why in model.not_identified.items():
        head.append(f"# axis {a} NOT identified: {why}")
    for w in model.warnings:
        head.append(f"# WARNING {w}")
    return "\n".join(head) + "\n" + tomli_w.dumps({"vehicles": {name: _plain(tab)}})


def write_model(model: IdentifiedModel, path: str | os.PathLike, name: str) -> Path:
    """Write :func:`model_toml` to ``path`` atomically (nothing is left on error)."""
    text = model_toml(model, name)
    path = Path(path)
    atomic_write_text(path, text)
    return path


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


# -- from model_plot ----------------------------------------------------------------------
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
