"""Excitation routes for identifying a vehicle's closed loop.

:func:`design_excitation` builds a position-setpoint route (deviation from the
start point, m) that starts and ends at rest at zero and respects an amplitude
(per axis, m), a speed and an acceleration limit (norm of the 3-D vector, m/s
and m/s^2, checked on the sampled route by finite differences).

Kinds
-----
``"multisine"`` (default)
    A sum of sines on harmonics ``k / T`` of the active part ``T`` of the
    route that lie in ``band_hz``, spaced logarithmically by default (as many
    lines per decade at 0.1 Hz as at 3 Hz; a linear grid would put nearly all
    lines, and the acceleration budget, at the top of the band). The lines are
    dealt out to the axes in turn (line 0 to the first axis, line 1 to the
    second, ...), so every axis has
    its own frequency grid and the cross terms (``z`` setpoint to ``y``
    position, ...) are identifiable from one flight. Line amplitudes follow the
    limits: flat up to the frequency at which a sine of the full amplitude
    would reach the speed or acceleration limit, then falling as ``1/f`` or
    ``1/f^2``, so that no single line eats the budget. Phases are Schroeder's
    (generalised to the shaped spectrum: low crest factor, no randomness) or
    random (``phases="random"``, best crest factor of 8 draws from ``rng``).
``"prbs"``
    A maximum-length binary sequence with clock ``0.4 / f_hi`` and a period of
    at least ``1 / f_lo``; the axes take shifts of one period by a third (so
    they are uncorrelated), then two moving averages smooth the edges so the
    speed and acceleration limits can be met at full amplitude.

Both fade in and out with a quintic smoothstep (value, speed and acceleration
zero at the ends) after ``rest`` seconds at zero, and are finally scaled down
(never up) until every limit holds on the sampled signal.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from pmol import validate
from pmol.errors import InputError, OptionalDependencyError
from pmol.io import atomic_path
from pmol.validate import options_of

AXES = "".join(validate.AXES)
#: excitation signals
KINDS = ("multisine", "prbs")
#: multisine phase choices
PHASES = ("schroeder", "random")
#: planned bytes per sample of an excitation (measured peak growth: 230 B)
EXCITATION_BYTES = 1024


def finite_differences(route: NDArray, dt: float) -> tuple[NDArray, NDArray]:
    """Speed and acceleration of a sampled route by finite differences.

    Returns
    -------
    v : ndarray
        ``(N-1, 3)`` m/s, ``(x[k+1] - x[k]) / dt``.
    a : ndarray
        ``(N-2, 3)`` m/s^2, ``(x[k+1] - 2 x[k] + x[k-1]) / dt^2``.
    """
    x = np.asarray(route, dtype=float)
    return np.diff(x, axis=0) / dt, np.diff(x, n=2, axis=0) / dt**2


def power_in_band(x: NDArray, dt: float, band_hz: tuple[float, float]) -> NDArray:
    """Fraction of the power of each column of ``x`` (mean removed) in ``band_hz``.

    From the periodogram (no window) of the whole signal; ``nan`` for a zero column.
    """
    x = np.asarray(x, dtype=float)
    x = x - x.mean(axis=0)
    X = np.abs(np.fft.rfft(x, axis=0)) ** 2
    f = np.fft.rfftfreq(x.shape[0], dt)
    inside = (f >= band_hz[0]) & (f <= band_hz[1])
    total = X.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(total > 0, X[inside].sum(axis=0) / total, np.nan)


@dataclass(frozen=True, eq=False)
class Excitation:
    """An excitation route and its properties.

    Attributes
    ----------
    t : ndarray
        ``(N,)`` s, from 0.
    route : ndarray
        ``(N, 3)`` m, setpoint deviation from the start point (x, y, z).
    dt : float
        Sample period (s).
    kind : str
        ``"multisine"`` or ``"prbs"``.
    band_hz : tuple of float
        The requested band (Hz).
    axes : str
        The excited axes, e.g. ``"xyz"``.
    frequencies_hz : tuple of ndarray
        The lines of each axis (multisine; empty for PRBS and unused axes).
    crest_factor : ndarray
        ``(3,)`` peak / RMS of each axis over its full-amplitude part (``nan`` unused).
    peak : ndarray
        ``(3,)`` m, largest ``|route|`` per axis.
    peak_speed, peak_accel : float
        Largest norm of the finite-difference speed (m/s) and acceleration (m/s^2).
    band_power : ndarray
        ``(3,)`` fraction of each axis' power inside ``band_hz``.
    limiting : str
        The limit that set the final scale: ``"amplitude"``, ``"max_speed"`` or
        ``"max_accel"``.
    limits : dict
        ``amplitude`` (m), ``max_speed`` (m/s), ``max_accel`` (m/s^2) asked for.
    """

    t: NDArray
    route: NDArray
    dt: float
    kind: str
    band_hz: tuple[float, float]
    axes: str
    frequencies_hz: tuple[NDArray, NDArray, NDArray]
    crest_factor: NDArray
    peak: NDArray
    peak_speed: float
    peak_accel: float
    band_power: NDArray
    limiting: str
    limits: dict = field(default_factory=dict)

    @property
    def duration(self) -> float:
        """``t[-1]`` (s)."""
        return float(self.t[-1])

    def summary(self) -> str:
        """A few lines describing the route (for the command line)."""
        lim = self.limits
        lines = [
            f"{self.kind} excitation: {self.route.shape[0]} samples, dt = {self.dt:g} s, "
            f"{self.duration:g} s, band {self.band_hz[0]:g}-{self.band_hz[1]:g} Hz",
            f"peak speed {self.peak_speed:.3f} m/s (limit {lim.get('max_speed', math.nan):g}), "
            f"peak acceleration {self.peak_accel:.3f} m/s^2 "
            f"(limit {lim.get('max_accel', math.nan):g}); set by {self.limiting}",
        ]
        for j, ax in enumerate(AXES):
            if ax not in self.axes:
                lines.append(f"  {ax}: not excited")
                continue
            nf = self.frequencies_hz[j].size
            grid = f", {nf} lines" if nf else ""
            lines.append(
                f"  {ax}: peak {self.peak[j]:.3f} m (limit {lim.get('amplitude', math.nan):g}), "
                f"crest factor {self.crest_factor[j]:.2f}, "
                f"{100 * self.band_power[j]:.1f} % of power in band{grid}"
            )
        return "\n".join(lines)

    def to_frame(self):
        """pandas DataFrame with ``t, ref_x.., setpoint_x..`` (extra ``pmol[frame]``)."""
        try:
            import pandas as pd
        except ImportError as exc:
            raise OptionalDependencyError("pandas", "frame", "Excitation.to_frame") from exc
        return pd.DataFrame(self._columns())

    def _columns(self) -> dict[str, NDArray]:
        cols = {"t": self.t}
        for g in ("ref", "setpoint"):
            for j, ax in enumerate(AXES):
                cols[f"{g}_{ax}"] = self.route[:, j]
        return cols

    def write_csv(self, path: str | os.PathLike) -> Path:
        """Write ``t, ref_x, ref_y, ref_z, setpoint_x, setpoint_y, setpoint_z`` atomically.

        ``setpoint_*`` equal ``ref_*`` (no shift), so the file can be streamed
        as it is. Values use 17 significant digits.
        """
        path = Path(path)
        cols = self._columns()
        data = np.column_stack(list(cols.values()))
        with atomic_path(path) as tmp:
            np.savetxt(tmp, data, fmt="%.17g", delimiter=",", header=",".join(cols), comments="")
        return path


# ------------------------------------------------------------------ checks
def _smoothstep(x: NDArray) -> NDArray:
    x = np.clip(x, 0.0, 1.0)
    return x**3 * (10 - 15 * x + 6 * x**2)


def _schroeder(harmonics: NDArray, power: NDArray) -> NDArray:
    """Generalised Schroeder phases for lines at ``harmonics`` with relative ``power``."""
    p = power / power.sum()
    phases = np.zeros(harmonics.size)
    for k in range(1, harmonics.size):
        phases[k] = -2 * np.pi * np.sum((harmonics[k] - harmonics[:k]) * p[:k])
    return phases


def _deriv(spec: NDArray, h: NDArray, w: NDArray, order: int) -> NDArray:
    """Spectrum of the ``order``-th time derivative of a line spectrum at harmonics ``h``."""
    out = np.zeros_like(spec)
    out[h] = spec[h] * (1j * w) ** order
    return out


def _crest(x: NDArray) -> float:
    rms = float(np.sqrt(np.mean(x**2)))
    return float(np.max(np.abs(x)) / rms) if rms > 0 else math.nan


@dataclass(frozen=True)
class ExcitationOptions:
    """What :func:`design_excitation` takes as options (its keywords; see there)."""

    kind: str = "multisine"
    band_hz: tuple[float, float] = (0.1, 2.0)
    amplitude: float = 0.5
    max_speed: float = 2.0
    max_accel: float = 4.0
    axes: str = "xyz"
    phases: str = "schroeder"
    rest: float = 1.0
    fade: float | None = None
    grid: str = "log"
    lines_per_decade: float = 40.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "amplitude", validate.positive("amplitude", self.amplitude))
        object.__setattr__(self, "max_speed", validate.positive("max_speed", self.max_speed))
        object.__setattr__(self, "max_accel", validate.positive("max_accel", self.max_accel))
        object.__setattr__(self, "rest", validate.nonnegative("rest", self.rest))
        if self.kind not in KINDS:
            raise InputError("kind", "'multisine' or 'prbs'", self.kind)
        if self.grid not in ("log", "linear"):
            raise InputError("grid", "'log' or 'linear'", self.grid)
        object.__setattr__(
            self, "lines_per_decade", validate.positive("lines_per_decade", self.lines_per_decade)
        )
        if self.phases not in PHASES:
            raise InputError("phases", "'schroeder' or 'random'", self.phases)


def design_excitation(
    dt: float,
    duration: float,
    options: ExcitationOptions | None = None,
    *,
    rng: np.random.Generator | None = None,
    **fields: Any,
) -> Excitation:
    """Design an excitation route (setpoint deviation) for identification.

    Parameters
    ----------
    options, **fields
        A :class:`ExcitationOptions`, or its fields as keywords (below).
    dt
        Sample period (s).
    duration
        Total length (s), rest and fades included.
    kind
        ``"multisine"`` or ``"prbs"`` (see the module doc).
    band_hz
        ``(f_lo, f_hi)`` Hz to excite, ``0 < f_lo < f_hi <= 1 / (2 dt)``.
    amplitude
        Largest deviation per axis (m).
    max_speed, max_accel
        Limits on the norm of the speed (m/s) and acceleration (m/s^2) of the
        sampled route (finite differences).
    axes
        Axes to excite, e.g. ``"xyz"`` or ``"z"``; the others stay at zero.
    rng
        Random generator for ``phases="random"`` and the PRBS start state;
        a fresh unseeded one if omitted.
    phases
        Multisine phases: ``"schroeder"`` or ``"random"``.
    rest
        Seconds at zero at the start and at the end.
    fade
        Seconds of fade-in and fade-out; default 10 % of the active part.
    grid
        Multisine lines: ``"log"`` (default), harmonics spaced by at least
        ``10^(1/lines_per_decade)`` (all axes together), so every decade gets
        the same number of lines; ``"linear"``, every harmonic in the band.
    lines_per_decade
        Density of the logarithmic grid (all axes together).

    Returns
    -------
    Excitation

    Raises
    ------
    InputError
        For a bad argument (named), or a band that holds no frequency line
        for some axis at this duration.
    """
    o = options_of(ExcitationOptions, options, fields, "design_excitation")
    kind, band_hz, amplitude, max_speed = o.kind, o.band_hz, o.amplitude, o.max_speed
    max_accel, axes, phases, rest, fade = o.max_accel, o.axes, o.phases, o.rest, o.fade
    grid, lines_per_decade = o.grid, o.lines_per_decade
    dt = validate.sample_period("dt", dt)
    duration = validate.positive("duration", duration)
    try:
        f_lo, f_hi = (float(b) for b in band_hz)
    except (TypeError, ValueError):
        raise InputError("band_hz", "two numbers (f_lo, f_hi) in Hz", band_hz) from None
    nyq = 0.5 / dt
    if not (math.isfinite(f_lo) and math.isfinite(f_hi) and 0 < f_lo < f_hi <= nyq):
        raise InputError("band_hz", f"0 < f_lo < f_hi <= Nyquist = {nyq:g} Hz", band_hz)
    active = validate.axis_letters("axes", axes)
    n = validate.sample_count(duration, dt, EXCITATION_BYTES)
    n_rest = int(round(rest / dt))
    n_act = n - 2 * n_rest
    if n_act < 16:
        raise InputError(
            "duration",
            f"a duration leaving at least 16 samples after 2 x rest = {2 * rest:g} s",
            duration,
        )
    t_act = np.arange(n_act) * dt
    T = n_act * dt
    if fade is None:
        fade = 0.1 * T
    fade = validate.positive("fade", fade)
    if 2 * fade > T:
        raise InputError("fade", f"at most half the active part ({T / 2:g} s)", fade)
    rng = np.random.default_rng() if rng is None else rng
    if not isinstance(rng, np.random.Generator):
        raise InputError("rng", "a numpy.random.Generator", type(rng).__name__)

    freqs: list[NDArray] = [np.array([]) for _ in AXES]
    raw = np.zeros((n_act, 3))
    if kind == "multisine":
        h = np.arange(math.ceil(f_lo * T - 1e-9), math.floor(f_hi * T + 1e-9) + 1)
        h = h[(h >= 1) & (2 * h < n_act)]
        if h.size >= 4 + 2 * len(active):  # keep the lines' main lobes (+-1/T) inside the band
            h = h[2:-2]
        if grid == "log" and h.size:
            ratio = 10.0 ** (1.0 / lines_per_decade)
            picked = [int(h[0])]
            while True:
                nxt = max(picked[-1] + 1, math.ceil(picked[-1] * ratio - 1e-9))
                if nxt > h[-1]:
                    break
                picked.append(nxt)
            h = np.array(picked)
        if h.size < len(active):
            raise InputError(
                "band_hz",
                f"a band holding at least {len(active)} harmonics of 1/{T:g} s "
                "(widen the band or lengthen the duration)",
                band_hz,
            )
        w = 2 * np.pi * h / T
        w_v = max_speed / amplitude
        w_a = math.sqrt(max_accel / amplitude)
        amp = 1.0 / np.maximum.reduce([np.ones_like(w), w / w_v, (w / w_a) ** 2])
        for k, j in enumerate(active):
            hh, aa = h[k :: len(active)], amp[k :: len(active)]
            freqs[j] = hh / T
            ww = 2 * np.pi * hh / T
            limits = (amplitude, max_speed, max_accel)
            raw[:, j] = _multisine_axis(hh, aa, ww, n_act, phases, rng, limits)
    else:
        raw = _prbs(dt, (f_lo, f_hi), rng, n_act, active, (amplitude, max_speed, max_accel))
    crest = np.full(3, np.nan)
    win = _smoothstep(t_act / fade) * _smoothstep((T - dt - t_act) / fade)
    full = win >= 1.0 - 1e-12
    for j in active:
        crest[j] = _crest(raw[full, j] - raw[full, j].mean())
    x = raw * win[:, None]
    # scale each axis to its own limits, then all together for the norms
    limits = (amplitude, max_speed, max_accel)
    route, v, a, limiting = _scaled_route(x, dt, active, limits, (n, n_rest, n_act))
    return Excitation(
        t=np.arange(n) * dt,
        route=route,
        dt=dt,
        kind=kind,
        band_hz=(f_lo, f_hi),
        axes="".join(AXES[j] for j in active),
        frequencies_hz=tuple(freqs),
        crest_factor=crest,
        peak=np.max(np.abs(route), axis=0),
        peak_speed=float(np.max(np.linalg.norm(v, axis=1))),
        peak_accel=float(np.max(np.linalg.norm(a, axis=1))),
        band_power=power_in_band(route, dt, (f_lo, f_hi)),
        limiting=limiting,
        limits={"amplitude": amplitude, "max_speed": max_speed, "max_accel": max_accel},
    )


def _scaled_route(x, dt: float, active, limits, sizes):
    """Each axis scaled to its own limits, then the whole route (between rests) to the norms."""
    amplitude, max_speed, max_accel = limits
    n, n_rest, n_act = sizes
    for j in active:
        v, a = finite_differences(x[:, j : j + 1], dt)
        s = min(
            amplitude / np.max(np.abs(x[:, j])),
            max_speed / np.max(np.abs(v)),
            max_accel / np.max(np.abs(a)),
        )
        x[:, j] *= s
    route = np.zeros((n, 3))
    route[n_rest : n_rest + n_act] = x
    v, a = finite_differences(route, dt)
    ratios = {
        "amplitude": np.max(np.abs(route)) / amplitude,
        "max_speed": np.max(np.linalg.norm(v, axis=1)) / max_speed,
        "max_accel": np.max(np.linalg.norm(a, axis=1)) / max_accel,
    }
    limiting = max(ratios, key=ratios.get)
    g = 1.0 / max(1.0, ratios[limiting]) * (1 - 1e-9)
    route *= g
    v, a = finite_differences(route, dt)
    return route, v, a, limiting


def _multisine_axis(hh, aa, ww, n_act: int, phases: str, rng, limits) -> NDArray:
    """One axis of a multisine: harmonics ``hh`` with amplitudes ``aa`` (rad/s ``ww``), the
    phases (Schroeder's or random) allowing the largest scale under the three ``limits``."""
    amplitude, max_speed, max_accel = limits
    if phases == "schroeder":
        # Schroeder phases for the power of position, speed and acceleration:
        # keep the set that allows the largest scale under the three limits
        ph = [_schroeder(hh, (aa * ww**p) ** 2) for p in (0, 1, 2)]
    else:
        ph = [rng.uniform(0, 2 * np.pi, hh.size) for _ in range(8)]
    best, best_scale = None, -1.0
    for phi in ph:
        spec = np.zeros(n_act // 2 + 1, dtype=complex)
        spec[hh] = 0.5 * n_act * aa * np.exp(1j * (phi - np.pi / 2))
        x = np.fft.irfft(spec, n_act)  # = sum_k aa_k sin(2 pi hh_k t / T + phi_k)
        v = np.fft.irfft(_deriv(spec, hh, ww, 1), n_act)
        acc = np.fft.irfft(_deriv(spec, hh, ww, 2), n_act)
        scale = min(
            amplitude / np.abs(x).max(),
            max_speed / np.abs(v).max(),
            max_accel / np.abs(acc).max(),
        )
        if scale > best_scale:
            best, best_scale = x, scale
    return best


def _prbs(dt: float, band, rng, n_act: int, active, limits) -> NDArray:
    """A smoothed maximum-length PRBS on the ``active`` axes (``n_act`` samples), shifted in
    phase from axis to axis, for the ``band`` (Hz) and the three ``limits``."""
    f_lo, f_hi = band
    amplitude, max_speed, max_accel = limits
    raw = np.zeros((n_act, 3))
    tc = max(dt, round(0.4 / f_hi / dt) * dt)
    ck = int(round(tc / dt))
    nbits = max(3, math.ceil(math.log2(1.0 / (f_lo * tc) + 1)))
    state = rng.integers(0, 2, nbits)
    if not state.any():
        state[0] = 1
    seq = signal.max_len_seq(nbits, state=state)[0].astype(float) * 2 - 1
    period = seq.size
    reps = math.ceil(n_act / (period * ck)) + 1
    for k, j in enumerate(active):
        s = np.roll(seq, -(k * period // len(active)))
        raw[:, j] = np.repeat(np.tile(s, reps), ck)[:n_act]
    t1 = max(dt, 2 * amplitude / max_speed)
    t2 = max(dt, 4 * amplitude / (t1 * max_accel))
    for tk in (t1, t2):
        # a kernel longer than the signal would change its length (np.convolve "same"
        # returns the longer of the two); the final scaling enforces the limits anyway
        m = min(max(1, int(round(tk / dt))), max(1, n_act // 2))
        kern = np.ones(m) / m
        raw = np.column_stack([np.convolve(raw[:, c], kern, mode="same") for c in range(3)])
    return raw
