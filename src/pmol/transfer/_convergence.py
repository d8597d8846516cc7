"""The seed's convergence quantity, computed on the filters actually used.

The seed's condition is ``|| [ ..., Lambda_k^-1 M_k^-1 (alpha_k I + F_k L_k), ... ] ||_inf < 1``.
Written for any law, ``E_k`` is the total map from the source's shift ``s_k`` to the
learner's shift: directly (``S_k``) and through the source's error
``h_k = ... + F_k s_k`` (``H_k F_k``), so ``E_k = S_k - H_k P_k``. For the seed's law
and commuting (diagonal) maps this is exactly the seed's expression; for the exact
law with exact models it vanishes. The quantity is
``sup_f sigma_max([E_1(f), ..., E_N(f)])`` over the frequency grid of
:func:`pmol.lti.frequency_grid` (400 log-spaced points from 1 mHz to
0.999 Nyquist).

Robust version. With a multiplicative uncertainty ``P_k,true = (I + Delta_k W) P_k``
(``|Delta_k| <= 1``, ``|W(f)|`` the weight), ``E_k,true = E_k - H_k Delta_k W P_k``,
so ``sigma_max([..., E_k,true, ...]) <= sigma_max([..., E_k, ...]) +
|W| sqrt(sum_k sigma_max(H_k)^2 sigma_max(P_k)^2)``. With an uncertainty given,
``holds`` is the robust condition: the bound below 1 at every frequency. For the
exact law the nominal part vanishes and the certificate is the second term: how
much of a model error the law passes on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from pmol.lti import frequency_grid
from pmol.models import VehicleModel
from pmol.results import StaticResult, frequency_figure
from pmol.transfer._design import LawFilters


@dataclass(frozen=True)
class ConvergenceReport(StaticResult):
    """The convergence quantity and where it peaks (:class:`pmol.Result`: ``ok`` is
    :attr:`holds`; the figure is ``sigma`` over frequency against the bound).

    Attributes
    ----------
    value
        ``sup_f sigma_max([E_1 ... E_N])``.
    holds
        ``value < bound``.
    bound
        1, as in the seed's unified condition.
    peak_hz
        Frequency of the peak (Hz).
    per_source
        ``sup_f sigma_max(E_k)`` for each term.
    """

    value: float
    holds: bool
    bound: float
    peak_hz: float
    per_source: tuple[float, ...]
    f_hz: NDArray[np.float64]
    sigma: NDArray[np.float64]
    nominal_value: float | None = None
    nominal_holds: bool | None = None
    robust_sigma: NDArray[np.float64] | None = None
    uncertainty: dict | None = None

    @property
    def ok(self) -> bool:
        """Whether the condition holds."""
        return bool(self.holds)

    @property
    def message(self) -> str:
        """One line: the quantity against its bound, and where it peaks."""
        kind = "robust convergence quantity" if self.uncertainty else "convergence quantity"
        rel = "<" if self.holds else ">="
        return (
            f"{kind} {self.value:.4g} {rel} {self.bound:g} "
            f"({'holds' if self.holds else 'fails'}; peak at {self.peak_hz:.3g} Hz)"
        )

    def _figure(self):
        curves = {"nominal": self.sigma, "robust": self.robust_sigma}
        return frequency_figure(self.f_hz, curves, bound=self.bound, title=self.message)

    def to_dict(self) -> dict:
        """JSON-able summary."""
        out = {
            "value": self.value,
            "holds": self.holds,
            "bound": self.bound,
            "peak_hz": self.peak_hz,
            "per_source": list(self.per_source),
        }
        if self.uncertainty is not None:
            out.update(
                robust=True,
                nominal_value=self.nominal_value,
                nominal_holds=self.nominal_holds,
                uncertainty=self.uncertainty,
            )
        return out


def convergence_check(
    filters: Sequence[LawFilters],
    sources: Sequence[VehicleModel],
    bound: float = 1.0,
    uncertainty: object | None = None,
    post: object | None = None,
) -> ConvergenceReport:
    """Evaluate the quantity for the terms ``filters`` of sources ``sources``.

    ``uncertainty`` (a table ``{kind = "multiplicative", bound, above_hz}`` or an
    :class:`~pmol.models.UncertaintyWeight`) makes the check robust.
    ``post`` is a causal filter on the learner's whole shift (anything with a
    ``response(f_hz)``, e.g. :class:`pmol.transfer.CausalLowpass`): every
    map is multiplied by it.
    """
    if not filters:
        raise ValueError("no learning terms to check")
    f = frequency_grid(filters[0].inverse.dt)
    blocks = []
    per = []
    spread = np.zeros(f.size)
    gain = None if post is None else post.response(f)[:, None, None]
    for filt, model in zip(filters, sources, strict=True):
        H, S = filt.frequency_maps(f)
        if gain is not None:
            H, S = gain * H, gain * S
        Pk = model.discrete.freqresp(f)
        E = S - H @ Pk
        blocks.append(E)
        per.append(float(np.max(np.linalg.svd(E, compute_uv=False)[:, 0])))
        spread += (
            np.linalg.svd(H, compute_uv=False)[:, 0] * np.linalg.svd(Pk, compute_uv=False)[:, 0]
        ) ** 2
    stacked = np.concatenate(blocks, axis=2)
    sigma = np.linalg.svd(stacked, compute_uv=False)[:, 0]
    if uncertainty is None:
        i = int(np.argmax(sigma))
        value = float(sigma[i])
        return ConvergenceReport(
            value, bool(value < bound), bound, float(f[i]), tuple(per), f, sigma
        )
    from pmol.models import UncertaintyWeight

    w = UncertaintyWeight.parse(uncertainty)
    robust = sigma + w.magnitude(f) * np.sqrt(spread)
    i = int(np.argmax(robust))
    value = float(robust[i])
    nominal = float(sigma.max())
    return ConvergenceReport(
        value,
        bool(value < bound),
        bound,
        float(f[i]),
        tuple(per),
        f,
        sigma,
        nominal_value=nominal,
        nominal_holds=bool(nominal < bound),
        robust_sigma=robust,
        uncertainty={"kind": w.kind, "bound": w.bound, "above_hz": w.above_hz},
    )
