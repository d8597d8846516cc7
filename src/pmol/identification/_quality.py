"""What a flight-control engineer checks before trusting a closed-loop model.

* **Damping and natural frequency** of every pole: ``zeta = -Re(p) / |p|``,
  ``f_n = |p| / (2 pi)`` (a real pole has ``zeta = 1``).
* **Resonance**: a complex pair with ``zeta <`` :data:`MIN_DAMPING`, or a
  peak of the direct path's gain above :data:`MAX_PEAK_DB` dB. A position
  loop that rings like that is rare; a fit that produces one usually
  explains noise or a disturbance, and inverting it (learning) puts a sharp
  notch into the shift.
* **Support**: the natural frequency of every complex pole pair must lie
  within a factor :data:`POLE_BAND_FACTOR` of the excited band (where the
  setpoint moves, see :func:`pmol.identification.excited_band`): an
  oscillation far above what the setpoint excites is not determined by the
  data, whatever its reported uncertainty. A real pole above it only says
  that the loop is fast there (noted, not refused; e.g. ArduPilot's loiter,
  whose velocity feed-forward makes the position follow a stick-driven
  target within a sample or two). No pole may lie far below the band, and
  the model must have a trusted band at all.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

#: Least damping ratio of a complex pole pair.
MIN_DAMPING = 0.2
#: Largest peak of the direct path's gain (dB, i.e. ``|P(j w)|`` at most ~2).
MAX_PEAK_DB = 6.0
#: A pole's natural frequency may lie at most this factor outside the excited band.
POLE_BAND_FACTOR = 3.0


def damping(poles: NDArray) -> NDArray:
    """Damping ratio of each (stable) pole; 1 for a real pole."""
    p = np.asarray(poles, dtype=complex)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = -p.real / np.abs(p)
    return np.where(np.abs(p.imag) > 1e-9 * np.maximum(np.abs(p), 1.0), z, 1.0)


def natural_frequency_hz(poles: NDArray) -> NDArray:
    """``|p| / (2 pi)`` of each pole (Hz)."""
    return np.abs(np.asarray(poles, dtype=complex)) / (2 * math.pi)


def sorted_poles(p: NDArray) -> NDArray:
    """Poles (or zeros) by magnitude, then imaginary part: the order of reports and files."""
    p = np.asarray(p, dtype=complex)
    return p[np.lexsort((p.imag, np.abs(p)))]


def peak_gain_db(num: NDArray, den: NDArray, f_max_hz: float) -> tuple[float, float]:
    """Largest ``20 log10 |num/den (j 2 pi f)|`` for ``0 <= f <= f_max_hz``, and where (Hz).

    A dense logarithmic grid, refined around every pole's natural frequency.
    """
    p = np.roots(den)
    f = np.concatenate(
        [
            [0.0],
            np.geomspace(1e-4, f_max_hz, 2000),
            *[
                np.linspace(0.8, 1.2, 81) * fn * math.sqrt(max(1 - 2 * z**2, 0.0))
                for fn, z in zip(natural_frequency_hz(p), damping(p), strict=True)
            ],
        ]
    )
    f = f[(f >= 0) & (f <= f_max_hz)]
    s = 2j * math.pi * f
    g = np.abs(np.polyval(num, s) / np.polyval(den, s))
    k = int(np.argmax(g))
    return float(20 * np.log10(max(g[k], 1e-300))), float(f[k])


def resonance(
    poles: NDArray, num: NDArray | None, den: NDArray | None, f_max_hz: float
) -> str | None:
    """Why the model resonates (damping below :data:`MIN_DAMPING`, peak above
    :data:`MAX_PEAK_DB`), or ``None``. ``num``/``den`` ``None``: damping only."""
    p = np.asarray(poles, dtype=complex)
    z = damping(p)
    low = (z < MIN_DAMPING) & (np.abs(p.imag) > 0)
    if np.any(low):
        k = int(np.argmin(np.where(low, z, np.inf)))
        return (
            f"resonance: a pole pair with damping {z[k]:.3g} (< {MIN_DAMPING:g}) at "
            f"{natural_frequency_hz(p)[k]:.3g} Hz"
        )
    if num is not None and den is not None:
        peak, where = peak_gain_db(num, den, f_max_hz)
        if peak > MAX_PEAK_DB:
            return (
                f"resonance: a gain peak of {peak:+.1f} dB (> {MAX_PEAK_DB:g} dB) at {where:.3g} Hz"
            )
    return None


def resonances_outside_band(
    num: NDArray, den: NDArray, band_hz: tuple[float, float], f_max_hz: float
) -> list[tuple[float, float]]:
    """``(frequency in Hz, peak in dB)`` of a resonant gain peak outside ``band_hz``.

    The same criterion as the identification's warning
    (:func:`peak_gain_db` above :data:`MAX_PEAK_DB`): a peak the data did not
    determine when it lies outside the trusted band (or there is none).
    """
    peak, where = peak_gain_db(np.asarray(num, float), np.asarray(den, float), f_max_hz)
    lo, hi = band_hz
    if peak > MAX_PEAK_DB and (math.isnan(lo) or not lo <= where <= hi):
        return [(where, peak)]
    return []


def _is_complex(p: NDArray) -> NDArray:
    return np.abs(p.imag) > 1e-9 * np.maximum(np.abs(p), 1.0)


def unsupported_poles(
    poles: NDArray, excited_hz: tuple[float, float], trusted_hz: tuple[float, float]
) -> str | None:
    """Why the poles are not supported by the data (see the module doc), or ``None``.

    A complex pair above the excited band claims an oscillation the setpoint
    never excited; a real pole above it only says that the loop is fast there
    (:func:`fast_poles`). Poles below the band are refused either way.
    """
    if math.isnan(trusted_hz[0]):
        return "no trusted band: the data determine the response at no frequency"
    lo, hi = excited_hz
    if math.isnan(lo):
        return "the setpoint does not move: no excited band"
    p = np.asarray(poles, dtype=complex)
    fn = natural_frequency_hz(p)
    bad = ((fn > hi * POLE_BAND_FACTOR) & _is_complex(p)) | (fn < lo / POLE_BAND_FACTOR)
    if not np.any(bad):
        return None
    shown = ", ".join(f"{x:.3g}" for x in np.unique(np.round(fn[bad], 4)))
    return (
        f"poles at {shown} Hz lie outside what the excited band {lo:.3g}-{hi:.3g} Hz supports "
        f"(x{POLE_BAND_FACTOR:g}): the setpoint does not excite them"
    )


def fast_poles(poles: NDArray, excited_hz: tuple[float, float]) -> str | None:
    """A note when real poles lie above what the setpoint excites (a fast loop), or ``None``."""
    p = np.asarray(poles, dtype=complex)
    fn = natural_frequency_hz(p)
    hi = excited_hz[1]
    fast = (fn > hi * POLE_BAND_FACTOR) & ~_is_complex(p)
    if math.isnan(hi) or not np.any(fast):
        return None
    shown = ", ".join(f"{x:.3g}" for x in np.unique(np.round(fn[fast], 4)))
    return (
        f"real poles at {shown} Hz lie above what the setpoint excites (up to {hi:.3g} Hz): "
        "the data show that the loop is fast there, not where its poles are"
    )
