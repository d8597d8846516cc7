"""Parametrisation of the output-error fit: every parameter value a stable denominator.

A path's monic denominator of degree ``n`` (time normalised by the path's
``w0``, rad/s) is a product of quadratic factors ``s^2 + e^p s + e^q`` (and one
``s + e^r`` for odd ``n``); the search variables are those logarithms (shifted by
``_SHIFT``). Here: the conversions between those parameters, denominators and
poles, the search bounds for a range of pole magnitudes, the DC-gain constraint on
the numerator, the conversion back to physical units, and the starting poles
(:func:`factor_params`, :func:`butterworth_poles`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "FD_STEP",
    "den_from_params",
    "poles_from_params",
    "factor_params",
    "butterworth_poles",
    "asc_numerator",
    "all_bounds",
    "physical_numerator",
    "norm_radius",
]

#: Step of the central differences on the (log) denominator parameters.
FD_STEP = 1e-6
#: The search variables are ``log(coefficient) + _SHIFT``: scipy's trust region starts
#: with a radius of ``|x0|``, which would be ~0 for log-coefficients near 0.
_SHIFT = 4.0


def _factors(x: NDArray, n: int) -> list[NDArray]:
    theta = np.asarray(x) - _SHIFT
    out = [np.array([1.0, np.exp(theta[2 * q]), np.exp(theta[2 * q + 1])]) for q in range(n // 2)]
    if n % 2:
        out.append(np.array([1.0, np.exp(theta[-1])]))
    return out


def den_from_params(x: NDArray, n: int) -> NDArray:
    """The monic normalised denominator (highest power first) of parameters ``x``."""
    den = np.array([1.0])
    for f in _factors(x, n):
        den = np.convolve(den, f)
    return den


def poles_from_params(x: NDArray, n: int) -> NDArray:
    """Roots factor by factor (exact for repeated roots, unlike ``np.roots`` of the product)."""
    out = []
    for f in _factors(x, n):
        if f.size == 2:
            out.append(complex(-f[1]))
        else:
            disc = f[1] ** 2 - 4 * f[2]
            r = np.sqrt(complex(disc))
            out += [(-f[1] + r) / 2, (-f[1] - r) / 2]
    return np.array(out, dtype=complex)


def factor_params(poles: NDArray, n: int) -> NDArray:
    """Parameters of the stable factorisation closest to ``poles`` (normalised units).

    Unstable poles are reflected into the left half plane, complex pairs go
    into quadratic factors, real poles are paired slowest first (the fastest
    real pole is the linear factor for odd ``n``).
    """
    p = np.asarray(poles, dtype=complex)
    p = -np.abs(p.real) + 1j * p.imag
    p = np.where(np.abs(p.real) < 1e-6, -1e-6 + 1j * p.imag, p)
    cplx = p[p.imag > 1e-9]
    real = np.sort(np.abs(p[np.abs(p.imag) <= 1e-9].real))
    theta: list[float] = []
    quads = [(-2 * c.real, abs(c) ** 2) for c in cplx]
    linear = None
    if n % 2:
        if real.size:
            linear, real = real[-1], real[:-1]
        else:  # cannot happen for a real polynomial; be safe
            c1, c0 = quads.pop()
            linear = np.sqrt(c0)
    for k in range(0, real.size - 1, 2):
        quads.append((real[k] + real[k + 1], real[k] * real[k + 1]))
    if real.size % 2:
        quads.append((2 * real[-1], real[-1] ** 2))
    quads = quads[: n // 2]
    while len(quads) < n // 2:
        quads.append((np.sqrt(2.0), 1.0))
    for c1, c0 in quads:
        theta += [np.log(max(c1, 1e-12)), np.log(max(c0, 1e-12))]
    if n % 2:
        theta.append(np.log(max(linear, 1e-12)))
    return np.array(theta) + _SHIFT


def butterworth_poles(n: int, w: float) -> NDArray:
    """The ``n`` Butterworth poles of radius ``w``."""
    k = np.arange(n)
    return w * np.exp(1j * (np.pi / 2 + (2 * k + 1) * np.pi / (2 * n)))


def asc_numerator(b_free: NDArray, den_n: NDArray, dc: float | None, n: int) -> NDArray:
    """Normalised numerator, ascending powers (``n_num`` coefficients), with the DC constraint."""
    if dc is None:
        return np.asarray(b_free, dtype=float)
    return np.concatenate([[dc * den_n[-1]], b_free])


def _bounds(n: int, w0: float, w_min: float, w_max: float):
    lo_w, hi_w = w_min / w0, w_max / w0
    lo, hi = [], []
    for _ in range(n // 2):
        lo += [np.log(2 * 0.005 * lo_w), np.log(lo_w**2)]
        hi += [np.log(2 * hi_w), np.log(hi_w**2)]
    if n % 2:
        lo.append(np.log(lo_w))
        hi.append(np.log(hi_w))
    return np.array(lo) + _SHIFT, np.array(hi) + _SHIFT


def norm_radius(poles: NDArray, w_min: float, w_max: float) -> float:
    """A path's time normalisation ``w0`` (rad/s): the geometric mean of its pole
    magnitudes, each clipped to ``[w_min, w_max]``."""
    p = np.clip(np.abs(np.asarray(poles, dtype=complex)), w_min, w_max)
    return float(np.exp(np.mean(np.log(p))))


def all_bounds(paths, w0s, w_min, w_max):
    """Lower and upper bounds of every path's parameters for pole magnitudes in
    ``[w_min, w_max]`` (rad/s)."""
    b = [_bounds(p.order, w, w_min, w_max) for p, w in zip(paths, w0s, strict=True)]
    return np.concatenate([x[0] for x in b]), np.concatenate([x[1] for x in b])


def physical_numerator(b_asc: NDArray, w0: float, n: int) -> NDArray:
    """Normalised ascending numerator coefficients -> physical, highest power first."""
    # b'(s') = sum_k b_k s'^k, times w0^n: coefficient of s^k is b_k w0^(n - k)
    k = np.arange(b_asc.size)
    return (b_asc * w0 ** (n - k))[::-1]
