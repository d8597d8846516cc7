"""Choosing the sources' weights from the data (``weight = "auto"``).

Each source term ``s_k^`` is an estimate of the same shift; the law combines them
as ``sum_k w_k s_k^`` with ``sum_k w_k = 1``. With independent errors the
best linear unbiased combination weighs each estimate by the inverse of its
error variance. The part of that variance the data reveal is the measurement
noise: a source whose positions carry white noise of standard deviation
``sigma_k`` (per axis) passes it to its estimate through the term's map from
``h_k`` to ``s_k^`` (``H_k``), with variance

    var_k = sum_axes sigma_k,a^2 * ||H_k[:, a]||_2^2

(``||.||_2`` the H2 norm, computed on a uniform frequency grid). ``sigma_k`` is
estimated from the source's own error by the third-difference estimator
``sigma = 1.4826 MAD(diff3(h)) / sqrt(20)`` (white noise has
``var(diff3) = 20 sigma^2``): at the sample rates of position loops a flight's
third difference (jerk times ``dt^3``) is far below the noise's, and the median
ignores the few samples where the route turns sharply.

Fixed weights keep their value; the "auto" sources share the rest,
``1 - sum(fixed)``, in proportion to ``1 / var_k``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.lti import midpoint_grid
from pmol.results import StaticResult
from pmol.transfer._design import LawFilters


def noise_std_estimate(h: ArrayLike) -> NDArray[np.float64]:
    """White-noise standard deviation per channel (m) of a signal ``(N, c)``."""
    h = np.asarray(h, dtype=float)
    d3 = np.diff(h, n=3, axis=0)
    mad = np.median(np.abs(d3 - np.median(d3, axis=0)), axis=0)
    return 1.4826 * mad / np.sqrt(20.0)


def h2_gain_per_input(filters: LawFilters, points: int = 4096) -> NDArray[np.float64]:
    """``||H_k[:, a]||_2^2`` for each input axis ``a`` of the map ``h_k -> s_k^``.

    The weight of the term is included. White noise of variance ``sigma^2`` on
    input ``a`` gives the estimate a variance (summed over its three axes) of
    ``sigma^2`` times this gain.
    """
    f = midpoint_grid(filters.inverse.dt, points)
    H, _ = filters.frequency_maps(f)
    w = filters.weight if filters.weight != 0 else 1.0
    H = H / w
    return np.mean(np.sum(np.abs(H) ** 2, axis=1), axis=0)


@dataclass(frozen=True)
class FusionReport(StaticResult):
    """How the weights were chosen (:class:`pmol.Result`; always ``ok``).

    Attributes
    ----------
    weights
        The weights used, one per source (fixed ones unchanged).
    auto
        Which sources had ``weight = "auto"``.
    noise_std_m
        Estimated noise per source and axis (m).
    variance
        Estimated noise variance of each source's estimate (m^2, summed over axes).
    """

    weights: tuple[float, ...]
    auto: tuple[bool, ...]
    noise_std_m: tuple[tuple[float, float, float], ...]
    variance: tuple[float, ...]

    @property
    def ok(self) -> bool:
        """True: weights were chosen."""
        return True

    @property
    def message(self) -> str:
        """One line: the weights, auto ones marked."""
        marks = [" (auto)" if a else "" for a in self.auto]
        w = ", ".join(f"{v:.3g}{m}" for v, m in zip(self.weights, marks, strict=True))
        return f"weights by inverse variance of each estimate's noise: {w}"

    def _columns(self) -> dict:
        return {
            "weight": list(self.weights),
            "auto": list(self.auto),
            "variance_m2": list(self.variance),
        }

    def to_dict(self) -> dict:
        """JSON-able summary (``metrics.json`` ``fusion``)."""
        return {
            "weights": list(self.weights),
            "auto": list(self.auto),
            "noise_std_m": [list(n) for n in self.noise_std_m],
            "estimate_variance_m2": list(self.variance),
            "rule": "inverse variance of each estimate's measurement-noise part",
        }


def inverse_variance_weights(
    weights: Sequence[float | None],
    errors: Sequence[NDArray],
    filters: Sequence[LawFilters],
) -> FusionReport:
    """Resolve ``None`` ("auto") weights by inverse-variance weighting.

    Parameters
    ----------
    weights
        Per source: a fixed weight or ``None`` for auto.
    errors
        Each source's measured tracking error ``h_k`` ``(N, 3)``.
    filters
        Each source's term designed with weight 1.
    """
    sig = [noise_std_estimate(e) for e in errors]
    var = np.array(
        [float(np.dot(s**2, h2_gain_per_input(f))) for s, f in zip(sig, filters, strict=True)]
    )
    auto = np.array([w is None for w in weights])
    fixed = sum(w for w in weights if w is not None)
    out = np.array([0.0 if w is None else float(w) for w in weights])
    if auto.any():
        share = 1.0 - fixed
        v = var[auto]
        if np.all(v <= 0):
            inv = np.ones_like(v)  # noise-free data: nothing to tell them apart
        else:
            inv = 1.0 / np.maximum(v, 1e-12 * v.max())
        out[auto] = share * inv / inv.sum()
    return FusionReport(
        tuple(out.tolist()),
        tuple(bool(a) for a in auto),
        tuple(tuple(float(x) for x in s) for s in sig),
        tuple(var.tolist()),
    )
