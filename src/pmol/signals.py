"""Measures of tracking error used throughout pmol (arrays ``(samples, 3)``, m)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["rms_error", "max_error"]


def rms_error(err: ArrayLike, start: int = 0) -> float:
    """``sqrt(mean_t |e_t|^2)`` over samples ``start ..``, 3-D norm (m)."""
    e = np.asarray(err, dtype=float)[start:]
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1))))


def max_error(err: ArrayLike) -> float:
    """``max_t |e_t|``, 3-D norm (m)."""
    return float(np.max(np.linalg.norm(np.asarray(err, dtype=float), axis=1)))
