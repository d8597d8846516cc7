r"""Model inversion that never blows up, for any preview.

A learning law needs the inverse of the learner's closed loop ``P`` (square,
strictly proper, ``D = 0``) with one sample of advance: given ``x`` ``(N, m)``
with ``x[t]`` the output wanted at sample ``t + 1``, find ``u`` with
``(P u)[t + 1] = x[t]``, i.e. ``(z P) u = x``. :func:`make_inverse` returns an
:class:`Inverse` of one of these kinds:

``"causal"``
    ``inv(zP)``, a recursion whose poles are the zeros of ``P``. Exact, needs no
    preview beyond ``x[t]``; refused for a non-minimum-phase ``P`` (it diverges).
``"stable"``
    Stable non-causal inversion: ``inv(zP)`` split (ordered real Schur form and
    a Sylvester equation, MIMO) into a stable part run forwards and an
    anti-stable part given its bounded solution, an anticausal sum over the
    preview. Exact for the whole record; with ``a`` samples of preview the
    truncation error decays like ``|zeta|^-a`` for the unstable zero ``zeta``
    nearest the circle.
``"zpetc"``
    Tomizuka's zero-phase-error tracking controller per axis (diagonal ``P``
    only): zero phase, unit DC gain, ``s`` samples of preview for ``s`` unstable
    zeros; not exact at higher frequencies.
``"norm-optimal"``
    ``min |x - zP u|^2 + w_s |u|^2 + w_d |Delta u|^2`` by LQ tracking with preview
    (Riccati recursions, linear in ``N``): over the whole record it is exactly
    the lifted ``(P'P + w_s I + w_d D'D)^-1 P' x``; with a finite preview it is the
    receding-horizon law. Bounded for every ``P`` and preview.
``"auto"``
    ``causal`` for a minimum-phase ``P``, else ``norm-optimal`` with the preview
    given (measured at least as accurate as ``stable`` at every preview:
    ``benchmarks/bench_inversion.py``).

The preview rule (as :func:`pmol.lti.zerophase.apply_with_preview`): the output
at ``t`` uses ``x[.. t + available]`` only (``available=None``: the whole record,
negative: the data are late); samples beyond are held at the last available one,
samples after the record at its last one, and before the record ``x`` is at
rest (zero). ``causal``, ``stable`` and ``zpetc`` output at ``t`` the operator
applied to that held record; ``norm-optimal`` with a finite preview is a
receding-horizon law whose model state follows the shift it has already output.
Every output is finite for finite input; no unstable recursion is ever run
forwards.

Previews count samples of ``x`` (already advanced by one): a source that flies
``L`` samples ahead of the learner gives ``available = L - 1`` (as in
:func:`pmol.transfer.laws.apply_term`).

Example
-------
>>> inv = make_inverse(P, preview=lead - 1)          # doctest: +SKIP
>>> u = inv.apply(np.vstack([w[1:], w[-1:]]), lead - 1)  # doctest: +SKIP
>>> inv.describe()["method"], inv.preview_needed        # doctest: +SKIP
"""

from __future__ import annotations

import numbers
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, LearningError, ModelError
from pmol.inverse.lq import PreviewLQ
from pmol.inverse.split import UNIT_TOL, SplitOperator, needed_preview, stable_split
from pmol.inverse.zpetc import zpetc_split
from pmol.lti.statespace import DiscreteSS

__all__ = [
    "METHODS",
    "Inverse",
    "CausalInverse",
    "StableInverse",
    "ZPETCInverse",
    "NormOptimalInverse",
    "make_inverse",
]

METHODS = ("auto", "causal", "zpetc", "stable", "norm-optimal")
_DEFAULT = object()


@runtime_checkable
class Inverse(Protocol):
    """What every inverse of ``z P`` offers."""

    method: str
    preview_needed: int

    def apply(self, x: NDArray, available: int | None) -> NDArray: ...

    def frequency_response(self, f_hz: ArrayLike) -> NDArray: ...

    def describe(self) -> dict: ...


# -- validation -----------------------------------------------------------------------------
def _check_available(available: object, where: str = "available") -> int | None:
    if available is None:
        return None
    if isinstance(available, bool) or not isinstance(available, numbers.Integral):
        raise InputError(
            where, "an integer number of samples or None (the whole record)", available
        )
    return int(available)


def _check_system(P: object) -> DiscreteSS:
    if not isinstance(P, DiscreteSS):
        raise InputError("P", "a pmol.lti.statespace.DiscreteSS closed loop", type(P).__name__)
    if P.n_inputs != P.n_outputs or P.n_inputs == 0:
        raise ModelError(
            f"{P.name}: only a square system can be inverted, found {P.n_outputs} outputs and "
            f"{P.n_inputs} inputs"
        )
    if np.any(P.D != 0):
        raise ModelError(
            f"{P.name}: the closed loop must be strictly proper (D = 0): a setpoint moves the "
            "position one sample later"
        )
    return P


def _pairs(z: NDArray) -> list[list[float]]:
    z = np.asarray(z, dtype=complex)
    z = z[np.argsort(-np.abs(z), kind="stable")]
    return [[round(float(v.real), 12), round(float(v.imag), 12)] for v in z]


def _fmt(z: NDArray) -> str:
    z = np.asarray(z, dtype=complex)
    z = z[np.argsort(-np.abs(z), kind="stable")]
    real = np.abs(z.imag) <= 1e-12 * np.maximum(np.abs(z), 1.0)
    parts = [
        f"{v.real:.6g}" if r else f"{v.real:.6g}{v.imag:+.6g}j"
        for v, r in zip(z, real, strict=True)
    ]
    return "[" + ", ".join(parts) + "]"


# -- the inverses ------------------------------------------------------------------------------
class _InverseBase:
    """Shared validation and reporting; subclasses define ``_run`` and ``_response``."""

    method = "base"

    def __init__(
        self,
        P: DiscreteSS,
        *,
        preview_needed: int,
        preview: int | None,
        tol: float,
        zeros: NDArray | None,
        notes: tuple[str, ...] = (),
        chosen_by: str = "user",
    ) -> None:
        self.system = P
        self.dt = P.dt
        self.preview_needed = int(preview_needed)
        self.preview = preview
        self.tol = float(tol)
        self.zeros = np.zeros(0, dtype=complex) if zeros is None else np.asarray(zeros)
        self.notes = tuple(notes)
        self.chosen_by = chosen_by

    @property
    def unstable_zeros(self) -> NDArray:
        """Zeros of ``P`` on or outside the unit circle.

        ``zeros`` are the poles of ``inv(zP)``: the transmission zeros of ``P``
        and ``m`` at the origin from the advance (empty if ``CB`` is singular).
        """
        return self.zeros[np.abs(self.zeros) >= 1.0 - UNIT_TOL]

    def apply(self, x: ArrayLike, available: int | None = None) -> NDArray[np.float64]:
        """The shift ``u`` ``(N, m)`` with ``(z P) u ~ x`` (m).

        Parameters
        ----------
        x
            Advanced desired output ``(N, m)``: ``x[t]`` is wanted at sample ``t + 1`` (m).
        available
            Samples of ``x`` beyond ``t`` known at ``t`` (``None``: the whole record;
            may be 0 or negative). Samples beyond are held at the last available one.

        Returns
        -------
        ndarray, shape (N, m)
            Finite for any finite ``x``.
        """
        a = _check_available(available)
        m = self.system.n_inputs
        xa = np.asarray(x, dtype=float)
        if xa.ndim != 2 or xa.shape[1] != m:
            raise InputError("x", f"an array of shape (N, {m})", xa.shape)
        if not np.all(np.isfinite(xa)):
            bad = int(np.sum(~np.all(np.isfinite(xa), axis=1)))
            raise InputError("x", "finite values", f"{bad} samples with NaN or inf")
        if xa.shape[0] == 0:
            return np.zeros((0, m))
        u = self._run(xa, a)
        if not np.all(np.isfinite(u)):  # pragma: no cover - guarded by construction
            raise LearningError(f"{self.method} inverse of {self.system.name}: non-finite output")
        return u

    def frequency_response(
        self, f_hz: ArrayLike, available: int | None = None
    ) -> NDArray[np.complex128]:
        """Response ``(nf, m, m)`` of the map ``x -> u`` at ``f_hz`` (Hz).

        ``available=None``: with the whole record (for ``norm-optimal``, the
        stationary operator far from the ends of the record).
        """
        return self._response(
            np.atleast_1d(np.asarray(f_hz, dtype=float)), _check_available(available)
        )

    def truncation_error(self, available: int | None) -> float:
        """Relative truncation-error bound for ``available`` samples of preview.

        ``e(a)`` with ``|u_a[t] - u[t]| <= e(a) |F(1)| max_k |x[t+k] - x[t+a]|``: the l1
        mass of the taps on samples the preview does not give (they are held),
        relative to the steady-state gain ``F(1)``; 0 when nothing is missing.
        ``preview_needed`` is the smallest preview with ``e <= tol``.
        """
        return float(self._truncation(_check_available(available)))

    def describe(self, available: int | None | object = _DEFAULT) -> dict:
        """JSON-able summary, with the truncation error for ``available``.

        ``available`` defaults to the preview the inverse was designed for.
        """
        a = self.preview if available is _DEFAULT else _check_available(available)
        out = {
            "method": self.method,
            "chosen_by": self.chosen_by,
            "system": self.system.name,
            "dt": self.dt,
            "states": self.system.n_states,
            "preview_needed": self.preview_needed,
            "tol": self.tol,
            "preview": a,
            "truncation_error": self.truncation_error(a),
            "truncation_error_meaning": (
                "bound on |u - u_exact| / (|F(1)| max |x[t+k] - x[t+preview]|): the l1 mass of "
                "the taps beyond the preview relative to the steady-state gain F(1); 0 = exact"
            ),
            "zeros": _pairs(self.zeros),
            "unstable_zeros": _pairs(self.unstable_zeros),
            "notes": list(self.notes),
        }
        out.update(self._extra())
        return out

    def _extra(self) -> dict:
        return {}

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self.system.name!r}, preview_needed={self.preview_needed}, "
            f"chosen_by={self.chosen_by!r})"
        )

    # subclasses
    def _run(self, x: NDArray, a: int | None) -> NDArray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _response(self, f: NDArray, a: int | None) -> NDArray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _truncation(self, a: int | None) -> float:  # pragma: no cover - abstract
        raise NotImplementedError


class _SplitInverse(_InverseBase):
    """An inverse held as a :class:`~pmol.inverse.split.SplitOperator`."""

    def __init__(self, P: DiscreteSS, op: SplitOperator, **kw) -> None:
        self.operator = op
        super().__init__(P, **kw)

    def _run(self, x, a):
        return self.operator.apply(x, a)

    def _response(self, f, a):
        return self.operator.response(f, a)

    def _truncation(self, a):
        return self.operator.truncation_error(a)

    def _extra(self) -> dict:
        return {
            "causal_states": self.operator.causal.n_states,
            "anticausal_taps": self.operator.anti_length(),
        }


class CausalInverse(_SplitInverse):
    """``inv(zP)``: exact with ``x[t]`` at ``t``; only for minimum-phase loops."""

    method = "causal"


class StableInverse(_SplitInverse):
    """Stable non-causal inversion: forward stable part, anticausal anti-stable part."""

    method = "stable"

    def _extra(self) -> dict:
        out = super()._extra()
        z = np.abs(self.unstable_zeros)
        out["slowest_unstable_zero_magnitude"] = float(z.min()) if z.size else None
        out["error_decay_per_sample"] = float(1.0 / z.min()) if z.size else 0.0
        return out


class ZPETCInverse(_SplitInverse):
    """Tomizuka's ZPETC per axis (diagonal loops only)."""

    method = "zpetc"

    def __init__(self, P: DiscreteSS, op: SplitOperator, axis_zeros: list, **kw) -> None:
        self.axis_zeros = axis_zeros
        super().__init__(P, op, **kw)

    def _extra(self) -> dict:
        out = super()._extra()
        out["unstable_zeros_per_axis"] = [_pairs(z) for z in self.axis_zeros]
        out["exact"] = False
        out["gain_error"] = "zP F = |B_u(e^-jw)|^2 / B_u(1)^2: zero phase, 1 at DC only"
        return out


class NormOptimalInverse(_InverseBase):
    """``min |x - zP u|^2 + w_s |u|^2 + w_d |Delta u|^2`` (LQ tracking with preview).

    ``available=None``: the minimiser over the whole record (the lifted
    solution). A finite ``available = a``: at each ``t`` the infinite-horizon
    problem from the model state, ``x`` held at ``x[t + a]`` beyond the preview;
    only its first sample is output (receding horizon).
    """

    method = "norm-optimal"

    def __init__(self, P: DiscreteSS, lq: PreviewLQ, **kw) -> None:
        self.lq = lq
        super().__init__(P, **kw)

    @property
    def weights(self) -> tuple[float, float]:
        return (self.lq.w_s, self.lq.w_d)

    def _run(self, x, a):
        return self.lq.full_horizon(x) if a is None else self.lq.receding(x, a)

    def _response(self, f, a):
        return self.lq.response(f, a)

    def _truncation(self, a):
        if a is None:
            return 0.0
        norms = self.lq.anti.tap_norms()
        loop, dc = _lq_scales(self.lq)
        if a < 0:
            return float(loop * norms.sum() / dc)
        return float(loop * norms[a + 1 :].sum() / dc)

    def _extra(self) -> dict:
        return {
            "weights": list(self.weights),
            "riccati_steps": self.lq.riccati_steps,
            "closed_loop_radius": float(np.max(np.abs(np.linalg.eigvals(self.lq.Acl)))),
            "exact": False,
            "horizon": "whole record (lifted solution)"
            if self.preview is None
            else "receding, x held beyond the preview",
        }


# -- construction -----------------------------------------------------------------------------
def _lq_scales(lq: PreviewLQ) -> tuple[float, float]:
    """``|T_cl(1)|`` (the loop from feedforward to shift) and ``|F(1)|`` (steady state)."""
    loop = float(np.linalg.norm(lq.closed_loop.evaluate(1.0)[0]))
    dc = float(np.linalg.norm(lq.response(np.zeros(1), None)[0]))
    return loop, dc if dc > 0 else 1.0


def _norm_needed(lq: PreviewLQ, tol: float) -> int:
    loop, dc = _lq_scales(lq)
    return needed_preview(lq.anti.tap_norms(), tol * dc / max(loop, 1e-300))


def _is_diagonal(P: DiscreteSS) -> bool:
    H = P.markov(P.n_states + 2)[1:]
    off = H.copy()
    idx = np.arange(P.n_inputs)
    off[:, idx, idx] = 0.0
    scale = max(np.abs(H[:, idx, idx]).max(), 1e-300)
    return bool(np.abs(off).max() <= 1e-12 * scale)


def make_inverse(
    P: DiscreteSS,
    method: str = "auto",
    *,
    preview: int | None = None,
    tol: float = 1e-6,
    weights: tuple[float, float] = (1e-8, 0.0),
) -> Inverse:
    """Build an inverse of ``z P`` that stays bounded.

    Parameters
    ----------
    P
        The closed loop (square, strictly proper, stable), sample period ``P.dt`` (s).
    method
        ``"auto"``, ``"causal"``, ``"stable"``, ``"zpetc"`` or ``"norm-optimal"``
        (see the module doc).
    preview
        The preview the inverse will have, samples of ``x`` beyond ``t`` (``None``:
        the whole record). ``auto`` chooses with it; :meth:`Inverse.describe`
        reports the truncation error for it. ``apply`` takes its own.
    tol
        Relative truncation error for which ``preview_needed`` is stated.
    weights
        ``(w_s, w_d)`` of ``norm-optimal`` (dimensionless, ``u`` and ``x`` in m).

    Returns
    -------
    Inverse

    Raises
    ------
    LearningError
        ``causal`` for a loop with zeros on or outside the unit circle; ``stable``
        and ``zpetc`` for zeros on it; ``zpetc`` for a coupled loop; any but
        ``norm-optimal`` when ``CB`` (the first Markov parameter) is singular.
    """
    P = _check_system(P)
    if method not in METHODS:
        raise InputError("method", f"one of {list(METHODS)}", method)
    preview = _check_available(preview, "preview")
    if not (isinstance(tol, numbers.Real) and 0 < float(tol) < 1):
        raise InputError("tol", "a relative error in (0, 1)", tol)
    try:
        w_s, w_d = (float(w) for w in weights)
    except (TypeError, ValueError):
        raise InputError("weights", "two numbers (w_s, w_d)", weights) from None
    if not (np.isfinite(w_s) and np.isfinite(w_d) and w_s >= 0 and w_d >= 0 and w_s + w_d > 0):
        raise InputError("weights", "two finite numbers >= 0, not both zero", weights)
    if not P.is_stable():
        raise ModelError(
            f"{P.name}: the closed loop is unstable (pole radius "
            f"{P.spectral_radius():.6g}); pmol inverts stable closed loops"
        )
    common = dict(preview=preview, tol=float(tol))
    zP = P.advanced(f"z{P.name}")
    try:
        inv = zP.inverse(f"inv(z{P.name})")
        zeros = inv.poles()
    except ModelError as exc:
        inv, zeros, why = None, None, str(exc)
    chosen_by = "auto" if method == "auto" else "user"

    def norm_optimal(notes=()):
        lq = PreviewLQ(P, w_s, w_d)
        return NormOptimalInverse(
            P,
            lq,
            preview_needed=_norm_needed(lq, tol),
            zeros=zeros,
            notes=notes,
            chosen_by=chosen_by,
            **common,
        )

    if method == "norm-optimal":
        return norm_optimal()
    if inv is None:
        if method == "auto":
            return norm_optimal((f"no one-sample inverse ({why}): norm-optimal",))
        raise LearningError(
            f"{P.name}: {method} inversion needs an invertible first Markov parameter CB "
            f"({why}); use method='norm-optimal'"
        )
    mag = np.abs(zeros)
    unstable = zeros[mag >= 1.0 - UNIT_TOL]
    on_circle = zeros[np.abs(mag - 1.0) <= UNIT_TOL]

    def causal(notes=()):
        return CausalInverse(
            P,
            SplitOperator(inv),
            preview_needed=0,
            zeros=zeros,
            notes=notes,
            chosen_by=chosen_by,
            **common,
        )

    def stable(notes=()):
        op, _ = stable_split(inv)
        return StableInverse(
            P,
            op,
            preview_needed=op.preview_needed(tol),
            zeros=zeros,
            notes=notes,
            chosen_by=chosen_by,
            **common,
        )

    if method == "causal":
        if unstable.size:
            raise LearningError(
                f"{P.name} is non-minimum phase: zeros {_fmt(unstable)} on or outside the unit "
                "circle, so its causal inverse diverges; use method='stable' (with preview), "
                "'norm-optimal' or 'auto'"
            )
        return causal()
    if on_circle.size and method in ("stable", "zpetc"):
        raise LearningError(
            f"{P.name} has zeros {_fmt(on_circle)} on the unit circle: no bounded {method} "
            "inverse exists; use method='norm-optimal'"
        )
    if method == "stable":
        return stable()
    if method == "zpetc":
        if not _is_diagonal(P):
            raise LearningError(
                f"{P.name} is coupled (off-diagonal entries are non-zero): ZPETC is a per-axis "
                "(SISO) design; use method='stable' or 'norm-optimal', which invert the coupled "
                "loop exactly"
            )
        op, axis_zeros = zpetc_split(P)
        need = max((z.size for z in axis_zeros), default=0)
        return ZPETCInverse(
            P, op, axis_zeros, preview_needed=need, zeros=zeros, chosen_by=chosen_by, **common
        )
    # auto
    if not unstable.size:
        return causal((f"minimum phase (largest zero magnitude {mag.max():.4g}): causal",))
    if on_circle.size:
        return norm_optimal((f"zeros {_fmt(on_circle)} on the unit circle: norm-optimal",))
    # benchmarks/bench_inversion.py: norm-optimal is at least as accurate as stable
    # inversion at every preview (it also acts before t_0 and at the record's end)
    window = "the whole record" if preview is None else f"a receding window of {max(preview, 0)}"
    return norm_optimal(
        (f"non-minimum phase (zeros {_fmt(unstable)}): norm-optimal over {window} samples",)
    )
