"""The output-error problem by variable projection: stacked segments, path simulations.

:class:`OEProblem` holds the segments of one output stacked, the layout of the
linear parameters (free numerator coefficients of every path, then per segment the
initial state of every path's modes and the offset), and the simulated paths for a
denominator parameter vector (cached). For a given ``theta`` the linear parameters
are solved by least squares (:func:`linear_ls`); the residual and Kaufman's
variable-projection Jacobian (finite differences of the simulated paths) are what
``scipy.optimize.least_squares`` searches with (:func:`pmol.identification.oe.fit_oe`).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import linalg

from pmol.identification.oe_params import FD_STEP, den_from_params, poles_from_params
from pmol.identification.zoh import path_responses

__all__ = ["OEProblem", "linear_ls"]


class OEProblem:
    """Stacked segments, the linear-parameter layout and the cached path simulations."""

    def __init__(self, segs, dt, paths, w0s, offset):
        self.segs = segs
        self.paths = list(paths)
        self.w0 = [float(w) for w in w0s]
        self.dtn = [dt * w for w in self.w0]
        self.offset = bool(offset)
        sizes = [s.y.size for s in segs]
        self.starts = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        self.R = int(self.starts[-1])
        self.y = np.concatenate([s.y for s in segs])
        est = np.zeros(self.R, dtype=bool)
        for k, s in enumerate(segs):
            est[self.starts[k] : self.starts[k] + s.n_est] = True
        self.est = est
        self.n_est = int(est.sum())
        self.th_slices, k = [], 0
        for p in self.paths:
            self.th_slices.append(slice(k, k + p.order))
            k += p.order
        self.n_theta = k
        self.num_slices, k = [], 0
        for p in self.paths:
            m = p.n_num - (p.dc is not None)
            self.num_slices.append(slice(k, k + m))
            k += m
        self.n_num = k
        self.n_modes = sum(p.order for p in self.paths)
        self.per_seg = self.n_modes + int(self.offset)
        self.n_lin = self.n_num + len(segs) * self.per_seg
        self._cache: dict = {}
        self._key = None

    def path_blocks(self, k: int, th: NDArray):
        """Forced columns (R, m), fixed part (R,), free columns (R, n) of path ``k``."""
        key = (k, th.tobytes())
        hit = self._cache.get(key)
        if hit is not None:
            return hit
        p = self.paths[k]
        n = p.order
        den_n = den_from_params(th, n)
        poles = poles_from_params(th, n)
        forced = np.empty((self.R, n))
        free = np.empty((self.R, n))
        for s, seg in enumerate(self.segs):
            r = slice(self.starts[s], self.starts[s + 1])
            forced[r], free[r] = path_responses(den_n, self.dtn[k], seg.u[:, p.inp], poles=poles)
        if p.dc is None:
            fixed = np.zeros(self.R)
            cols = forced[:, : p.n_num]
        else:
            fixed = p.dc * den_n[-1] * forced[:, 0]
            cols = forced[:, 1 : p.n_num]
        out = (cols, fixed, free)
        if len(self._cache) > 64:
            self._cache.clear()
        self._cache[key] = out
        return out

    def assemble(self, theta: NDArray):
        Phi = np.zeros((self.R, self.n_lin))
        f = np.zeros(self.R)
        mode0 = 0
        for k in range(len(self.paths)):
            cols, fixed, free = self.path_blocks(k, theta[self.th_slices[k]])
            Phi[:, self.num_slices[k]] = cols
            f += fixed
            n = self.paths[k].order
            for s in range(len(self.segs)):
                r = slice(self.starts[s], self.starts[s + 1])
                c0 = self.n_num + s * self.per_seg + mode0
                Phi[r, c0 : c0 + n] = free[r]
            mode0 += n
        if self.offset:
            for s in range(len(self.segs)):
                r = slice(self.starts[s], self.starts[s + 1])
                Phi[r, self.n_num + s * self.per_seg + self.n_modes] = 1.0
        return Phi, f

    def _eval(self, theta: NDArray):
        key = theta.tobytes()
        if self._key != key:
            Phi, f = self.assemble(theta)
            PhiE = Phi[self.est]
            beta = linear_ls(PhiE, self.y[self.est] - f[self.est])
            r = self.y[self.est] - f[self.est] - PhiE @ beta
            self._key, self._state = key, (Phi, f, beta, r)
        return self._state

    def contribution(self, k: int, th: NDArray, beta: NDArray) -> NDArray:
        """Path ``k``'s part of ``Phi beta + f`` (all rows), including its free response."""
        cols, fixed, free = self.path_blocks(k, th)
        out = cols @ beta[self.num_slices[k]] + fixed
        mode0 = sum(p.order for p in self.paths[:k])
        n = self.paths[k].order
        for s in range(len(self.segs)):
            r = slice(self.starts[s], self.starts[s + 1])
            c0 = self.n_num + s * self.per_seg + mode0
            out[r] += free[r] @ beta[c0 : c0 + n]
        return out

    def raw_jacobian(self, theta: NDArray, beta: NDArray, central: bool = True) -> NDArray:
        """``d(Phi beta + f) / d theta`` at fixed ``beta`` (estimation rows).

        Central differences, or forward ones (half the simulations) for the search.
        """
        D = np.empty((self.n_est, self.n_theta))
        for k in range(len(self.paths)):
            sl = self.th_slices[k]
            th = theta[sl]
            base = None if central else self.contribution(k, th, beta)[self.est]
            for q in range(th.size):
                e = np.zeros(th.size)
                e[q] = FD_STEP
                hi = self.contribution(k, th + e, beta)[self.est]
                if central:
                    lo = self.contribution(k, th - e, beta)[self.est]
                    D[:, sl.start + q] = (hi - lo) / (2 * FD_STEP)
                else:
                    D[:, sl.start + q] = (hi - base) / FD_STEP
        return D

    def residual(self, theta: NDArray) -> NDArray:
        r = self._eval(theta)[3]
        if not np.all(np.isfinite(r)):
            return np.full(self.n_est, 1e3)
        return r

    def jacobian(self, theta: NDArray) -> NDArray:
        """Kaufman's variable-projection Jacobian ``-(I - P_Phi) dPhi/dtheta beta``."""
        Phi, _, beta, r = self._eval(theta)
        if not np.all(np.isfinite(r)):
            return np.zeros((self.n_est, theta.size))
        D = self.raw_jacobian(theta, beta, central=False)
        PhiE = Phi[self.est]
        D = D - PhiE @ linear_ls(PhiE, D)
        return -D


def linear_ls(phi: NDArray, y: NDArray) -> NDArray:
    """Least squares by column-scaled normal equations (Cholesky), SVD if ill-conditioned."""
    if phi.shape[1] == 0:
        return np.zeros((0,) + y.shape[1:])
    scale = np.sqrt(np.einsum("ij,ij->j", phi, phi))
    scale[scale == 0] = 1.0
    ps = phi / scale
    G = ps.T @ ps
    try:
        c, low = linalg.cho_factor(G)
        if np.linalg.cond(G) < 1e10:
            beta = linalg.cho_solve((c, low), ps.T @ y)
            return beta / (scale if beta.ndim == 1 else scale[:, None])
    except linalg.LinAlgError:
        pass
    beta, *_ = np.linalg.lstsq(ps, y, rcond=None)
    return beta / (scale if beta.ndim == 1 else scale[:, None])
