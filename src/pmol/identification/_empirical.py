"""The frequency response measured from the data, without a model.

:func:`empirical_response` estimates ``H(f)`` from setpoint to position by Welch
cross-spectra of the first differences, with the coherence of each axis: what the
identification's plot (and the reports) set beside the fitted model.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def empirical_response(
    u: NDArray, y: NDArray, dt: float, segments: int = 8
) -> tuple[NDArray, NDArray | None, NDArray]:
    """The frequency response measured from data: ``(f_hz, H, coherence)``.

    Welch cross-spectra of the first differences of ``u`` and ``y`` (``(N, 3)``;
    the difference is the same filter on both, so ``H`` is unchanged) give
    ``H(f) = S_yu S_uu^-1`` over the excited inputs (``(F, 3, 3)``, zero for
    unexcited ones) and the ordinary coherence of each diagonal entry
    (``(F, 3)``). ``H`` is ``None`` when no input moves.
    """
    from scipy import signal

    u, y = np.asarray(u, float), np.asarray(y, float)
    ok = np.all(np.isfinite(u), axis=1) & np.all(np.isfinite(y), axis=1)
    if not ok.all():  # the longest stretch without a gap
        edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(int), [0]])))
        runs = edges.reshape(-1, 2)
        if runs.size == 0:
            return np.zeros(0), None, np.zeros((0, 3))
        a, b = runs[np.argmax(runs[:, 1] - runs[:, 0])]
        u, y = u[a:b], y[a:b]
    du, dy = np.diff(u, axis=0), np.diff(y, axis=0)
    n = du.shape[0]
    nper = min(n // 2, max(16, n // segments))  # several segments: a meaningful coherence
    exc = [j for j in range(du.shape[1]) if np.ptp(du[:, j]) > 0]
    if not exc or n < 16:
        return np.zeros(0), None, np.zeros((0, 3))
    kw = dict(fs=1.0 / dt, nperseg=nper, detrend="constant")
    f, _ = signal.welch(du[:, exc[0]], **kw)
    Suu = np.zeros((f.size, len(exc), len(exc)), complex)
    Syu = np.zeros((f.size, 3, len(exc)), complex)
    for a, j in enumerate(exc):
        for b, k in enumerate(exc):
            Suu[:, a, b] = signal.csd(du[:, j], du[:, k], **kw)[1]
        for i in range(3):
            Syu[:, i, a] = signal.csd(du[:, j], dy[:, i], **kw)[1]
    H = np.zeros((f.size, 3, 3), complex)
    coh = np.zeros((f.size, 3))
    keep = f > 0
    # S_yu[i, j] = E[conj(U_j) Y_i] = (H S_uu^T)[i, j], so H = S_yu S_uu^-T
    Hx = np.linalg.solve(Suu[keep], Syu[keep].transpose(0, 2, 1))
    H[np.ix_(keep, range(3), exc)] = Hx.transpose(0, 2, 1)
    for a, j in enumerate(exc):
        Syy = signal.welch(dy[:, j], **kw)[1]
        with np.errstate(invalid="ignore", divide="ignore"):
            coh[:, j] = np.abs(Syu[:, j, a]) ** 2 / (Suu[:, a, a].real * Syy)
    coh = np.nan_to_num(coh)
    return f[keep], H[keep], coh[keep]
