"""Measures of tracking error used throughout pmol (arrays ``(samples, 3)``, m)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["rms_error", "max_error", "fit_percent", "EXPLAINED_MIN"]

#: fit (%) of a tracking error by a model below which most of it is not in the model
EXPLAINED_MIN = 50.0


def rms_error(err: ArrayLike, start: int = 0) -> float:
    """``sqrt(mean_t |e_t|^2)`` over samples ``start ..``, 3-D norm (m)."""
    e = np.asarray(err, dtype=float)[start:]
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def max_error(err: ArrayLike) -> float:
    """``max_t |e_t|``, 3-D norm (m)."""
    return float(np.max(np.linalg.norm(np.asarray(err, dtype=float), axis=1)))


def fit_percent(ys: list[ArrayLike], yhats: list[ArrayLike]) -> float:
    """NRMSE fit (%) over segments: ``100 (1 - ||y - yhat|| / ||y - mean(y)||)``.

    Each segment (a 1-D array) is taken about its own mean; the norms pool every
    segment's samples. ``-inf`` when every segment is constant (nothing to explain).
    """
    num = sum(
        float(np.sum((np.asarray(y) - np.asarray(h)) ** 2)) for y, h in zip(ys, yhats, strict=True)
    )
    den = sum(float(np.sum((np.asarray(y) - np.mean(y)) ** 2)) for y in ys if np.size(y))
    if den == 0:
        return -math.inf
    return float(100.0 * (1.0 - math.sqrt(num / den)))
