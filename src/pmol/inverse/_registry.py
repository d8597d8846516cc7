r"""The inverses by name: the one registry, and :func:`make_inverse`.

A learning law needs the inverse of the learner's closed loop ``P`` (square,
strictly proper, ``D = 0``) with one sample of advance: given ``x`` ``(N, m)``
with ``x[t]`` the output wanted at sample ``t + 1``, find ``u`` with
``(P u)[t + 1] = x[t]``, i.e. ``(z P) u = x``. :data:`INVERSES` maps each name a
user may write (``[learning] inverse = ...``, ``make_inverse(method=...)``) to its
factory and a one-line summary; the scenario parser, the CLI choices and the
docs take their lists from it (:data:`METHODS` is its keys, in order). The kinds
are described in :mod:`pmol.inverse`; ``"auto"`` picks one:

``"auto"``
    ``causal`` for a minimum-phase ``P``, else ``norm-optimal`` with the preview
    given (measured at least as accurate as ``stable`` at every preview:
    ``benchmarks/bench_inversion.py``).

Previews count samples of ``x`` (already advanced by one): a source that flies
``L`` samples ahead of the learner gives ``available = L - 1`` (as in
:func:`pmol.transfer.apply_term`). Each inverse runs in batch (``apply``)
and sample by sample (``stepper``), see :mod:`pmol.inverse`.

Example
-------
>>> inv = make_inverse(P, preview=lead - 1)          # doctest: +SKIP
>>> u = inv.apply(np.vstack([w[1:], w[-1:]]), lead - 1)  # doctest: +SKIP
>>> inv.describe()["method"], inv.preview_needed        # doctest: +SKIP
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from pmol.errors import InputError, ModelError
from pmol.inverse._base import Inverse, check_available, check_system
from pmol.inverse._kinds import Design, build_causal, build_norm_optimal, build_stable, build_zpetc
from pmol.lti import DiscreteSS, format_zeros, one_step_inverse


@dataclass(frozen=True)
class InverseKind:
    """One entry of :data:`INVERSES`.

    Attributes
    ----------
    name
        What a user writes.
    summary
        One line for help texts and docs.
    build
        ``build(design, notes) -> Inverse``; raises :class:`~pmol.errors.LearningError`
        where the kind does not apply to the loop.
    """

    name: str
    summary: str
    build: Callable[..., Inverse]


def _auto(d: Design, notes: tuple[str, ...] = ()) -> Inverse:
    """``causal`` for a minimum-phase loop, else ``norm-optimal`` (see the module doc)."""
    osi = d.osi
    if osi.system is None:
        return build_norm_optimal(d, (f"no one-sample inverse ({osi.reason}): norm-optimal",))
    if osi.minimum_phase:
        big = float(np.abs(osi.zeros).max()) if osi.zeros.size else 0.0
        return build_causal(d, (f"minimum phase (largest zero magnitude {big:.4g}): causal",))
    if osi.on_circle.size:
        return build_norm_optimal(
            d, (f"zeros {format_zeros(osi.on_circle)} on the unit circle: norm-optimal",)
        )
    # benchmarks/bench_inversion.py: norm-optimal is at least as accurate as stable
    # inversion at every preview (it also acts before t_0 and at the record's end)
    a = d.preview
    window = "the whole record" if a is None else f"a receding window of {max(a, 0)}"
    return build_norm_optimal(
        d,
        (
            f"non-minimum phase (zeros {format_zeros(osi.unstable)}): norm-optimal over "
            f"{window} samples",
        ),
    )


#: Every inverse by the name a user writes, in the order the docs list them.
INVERSES: Mapping[str, InverseKind] = MappingProxyType(
    {
        k.name: k
        for k in (
            InverseKind(
                "auto",
                "causal for a minimum-phase loop, else norm-optimal with the preview given",
                _auto,
            ),
            InverseKind(
                "causal",
                "inv(zP) as a recursion: exact, no preview; minimum-phase loops only",
                build_causal,
            ),
            InverseKind(
                "zpetc",
                "Tomizuka's zero-phase-error tracking controller per axis (decoupled loops)",
                build_zpetc,
            ),
            InverseKind(
                "stable",
                "stable non-causal inversion: exact with the preview its unstable zeros need",
                build_stable,
            ),
            InverseKind(
                "norm-optimal",
                "LQ tracking with preview (w_s |u|^2 + w_d |du|^2): bounded for every loop",
                build_norm_optimal,
            ),
        )
    }
)
#: The names of :data:`INVERSES`.
METHODS: tuple[str, ...] = tuple(INVERSES)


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
        A name of :data:`INVERSES`: ``"auto"``, ``"causal"``, ``"zpetc"``, ``"stable"``
        or ``"norm-optimal"``.
    preview
        The preview the inverse will have, samples of ``x`` beyond ``t`` (``None``:
        the whole record). ``auto`` chooses with it; :meth:`Inverse.describe`
        reports the truncation error for it. ``apply`` and ``stepper`` take their own.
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
    P = check_system(P)
    if method not in INVERSES:
        raise InputError("method", f"one of {list(METHODS)}", method)
    preview = check_available(preview, "preview")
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
    design = Design(
        P,
        one_step_inverse(P),
        preview,
        float(tol),
        (w_s, w_d),
        "auto" if method == "auto" else "user",
    )
    return INVERSES[method].build(design)
