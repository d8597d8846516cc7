r"""What every inverse of ``z P`` offers, and the checks and reports they share.

An inverse maps ``x`` ``(N, m)``, with ``x[t]`` the output wanted at sample
``t + 1``, to the shift ``u`` with ``(z P) u ~ x``, under the preview rule: the
output at ``t`` uses ``x[.. t + available]`` only (``available=None``: the whole
record; negative: the data are late); samples beyond are held at the last
available one, samples after the record at its last one, and before the record
``x`` is at rest (zero). It runs

* in batch, :meth:`Inverse.apply` on a whole record, and
* sample by sample, :meth:`Inverse.stepper`: ``push(x_t)`` returns the outputs
  now computable (output ``t`` as soon as ``x[t + a']`` is in, ``a'`` the preview
  it uses, at most ``available``), ``finish()`` the rest with the record's last
  sample held. With an integer ``available`` its memory is fixed (a ring of
  ``a' + 1`` samples and the recursions' states) and a sample costs ``O(a')``;
  with ``None`` it keeps the record and emits at ``finish()``.

Both give the same numbers (to rounding; the tests check 1e-10).
"""

from __future__ import annotations

import numbers
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pmol.errors import InputError, LearningError, ModelError
from pmol.lti import UNIT_TOL, DiscreteSS, Stage

_DEFAULT = object()


@runtime_checkable
class Inverse(Protocol):
    """What every inverse of ``z P`` offers (see the module doc)."""

    method: str
    preview_needed: int

    def apply(self, x: ArrayLike, available: int | None = None) -> NDArray: ...

    def stepper(self, available: int | None) -> Stage: ...

    def frequency_response(self, f_hz: ArrayLike, available: int | None = None) -> NDArray: ...

    def truncation_error(self, available: int | None) -> float: ...

    def describe(self, available: int | None = ...) -> dict: ...


def check_available(available: object, where: str = "available") -> int | None:
    """``available`` as an int, or ``None`` (the whole record)."""
    if available is None:
        return None
    if isinstance(available, bool) or not isinstance(available, numbers.Integral):
        raise InputError(
            where, "an integer number of samples or None (the whole record)", available
        )
    return int(available)


def check_system(P: object) -> DiscreteSS:
    """``P`` as a square strictly proper :class:`DiscreteSS`, else an error naming it."""
    if not isinstance(P, DiscreteSS):
        raise InputError("P", "a pmol.lti.DiscreteSS closed loop", type(P).__name__)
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


def pairs(z: NDArray) -> list[list[float]]:
    """Zeros as ``[re, im]`` pairs, largest magnitude first (JSON)."""
    z = np.asarray(z, dtype=complex)
    z = z[np.argsort(-np.abs(z), kind="stable")]
    return [[round(float(v.real), 12), round(float(v.imag), 12)] for v in z]


class InverseBase:
    """Shared validation and reporting; subclasses define ``_run``, ``_stepper``,
    ``_response`` and ``_truncation``."""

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
        a = check_available(available)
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

    def stepper(self, available: int | None) -> Stage:
        """:meth:`apply` sample by sample, with ``available`` samples of preview.

        ``push(x_t)`` (``x_t`` of shape ``(m,)``) returns the outputs now computable,
        ``finish()`` the rest; the outputs equal ``apply(x, available)``. Memory is
        fixed for an integer ``available`` (see the module doc); ``None`` keeps the
        record and emits at ``finish()``.
        """
        return self._stepper(check_available(available))

    def frequency_response(
        self, f_hz: ArrayLike, available: int | None = None
    ) -> NDArray[np.complex128]:
        """Response ``(nf, m, m)`` of the map ``x -> u`` at ``f_hz`` (Hz).

        ``available=None``: with the whole record (for ``norm-optimal``, the
        stationary operator far from the ends of the record).
        """
        return self._response(
            np.atleast_1d(np.asarray(f_hz, dtype=float)), check_available(available)
        )

    def truncation_error(self, available: int | None) -> float:
        """Relative truncation-error bound for ``available`` samples of preview.

        ``e(a)`` with ``|u_a[t] - u[t]| <= e(a) |F(1)| max_k |x[t+k] - x[t+a]|``: the l1
        mass of the taps on samples the preview does not give (they are held),
        relative to the steady-state gain ``F(1)``; 0 when nothing is missing.
        ``preview_needed`` is the smallest preview with ``e <= tol``.
        """
        return float(self._truncation(check_available(available)))

    def describe(self, available: int | None | object = _DEFAULT) -> dict:
        """JSON-able summary, with the truncation error for ``available``.

        ``available`` defaults to the preview the inverse was designed for.
        """
        a = self.preview if available is _DEFAULT else check_available(available)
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
            "zeros": pairs(self.zeros),
            "unstable_zeros": pairs(self.unstable_zeros),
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

    def _stepper(self, a: int | None) -> Stage:  # pragma: no cover - abstract
        raise NotImplementedError

    def _response(self, f: NDArray, a: int | None) -> NDArray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _truncation(self, a: int | None) -> float:  # pragma: no cover - abstract
        raise NotImplementedError
