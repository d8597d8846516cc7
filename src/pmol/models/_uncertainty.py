"""Model uncertainty weights for robust convergence checks.

A multiplicative uncertainty says the true closed loop is ``(I + Delta W) P`` with
``|Delta| <= 1`` and ``|W(j 2 pi f)|`` the weight: small at low frequency, where a
position loop's model is good, and ``bound`` above ``above_hz``. Both the transfer
law's certificate (:mod:`pmol.transfer`) and the ILC conditions
(:mod:`pmol.ilc`) use it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError


@dataclass(frozen=True)
class UncertaintyWeight:
    """Multiplicative model uncertainty ``P_true = (I + Delta W) P``, ``|Delta| <= 1``.

    Parameters
    ----------
    bound
        ``|W|`` reached above ``above_hz`` (e.g. 0.3 for 30 %).
    above_hz
        Frequency (Hz) from which the uncertainty is ``bound``.
    kind
        ``"multiplicative"`` (the only kind).
    """

    bound: float
    above_hz: float
    kind: str = "multiplicative"

    def __post_init__(self) -> None:
        if self.kind != "multiplicative":
            raise InputError("uncertainty.kind", "'multiplicative'", self.kind)
        for key in ("bound", "above_hz"):
            v = getattr(self, key)
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
            if not ok or v <= 0:
                raise InputError(f"uncertainty.{key}", "a positive number", v)

    @property
    def corner_hz(self) -> float:
        """Corner frequency of the high pass, ``above_hz / 3`` (Hz)."""
        return self.above_hz / 3.0

    def magnitude(self, f_hz: ArrayLike) -> NDArray[np.float64]:
        """``|W(j 2 pi f)| = bound x / sqrt(1 + x^2)``, ``x = f / corner_hz``."""
        x = np.asarray(f_hz, dtype=float) / self.corner_hz
        return self.bound * x / np.sqrt(1.0 + x**2)

    def high_pass(self, dt: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The weight as a first-order high pass ``bound s / (s + 2 pi corner_hz)`` on a
        grid of ``dt`` (s): ``(b, a)`` of ``scipy.signal.lfilter`` (bilinear transform,
        ``a[0] = 1``), the filter that widens a predicted quantity into its band."""
        from scipy.signal import bilinear

        wc = 2 * np.pi * self.corner_hz
        b, a = bilinear([self.bound, 0.0], [1.0, wc], fs=1.0 / dt)
        return np.asarray(b, dtype=float), np.asarray(a, dtype=float)

    @classmethod
    def parse(cls, spec: Any) -> UncertaintyWeight | None:
        """``None``, an :class:`UncertaintyWeight` or ``{"kind", "bound", "above_hz"}``."""
        if spec is None or isinstance(spec, UncertaintyWeight):
            return spec
        if not isinstance(spec, Mapping):
            raise InputError(
                "uncertainty", "a table {kind = 'multiplicative', bound, above_hz}", spec
            )
        unknown = set(spec) - {"kind", "bound", "above_hz"}
        if unknown:
            raise InputError("uncertainty", "only the keys kind, bound, above_hz", sorted(unknown))
        for key in ("bound", "above_hz"):
            if key not in spec:
                raise InputError(f"uncertainty.{key}", "a positive number (missing)")
        return cls(spec["bound"], spec["above_hz"], spec.get("kind", "multiplicative"))
