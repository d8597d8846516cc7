"""Subspace identification through optional libraries (sippy_unipi, nfoursid).

Each fits one output from its inputs as a discrete state-space model of the
requested order (``D`` forced to, or dropped at, zero: a position closed loop
has no feedthrough) and returns the continuous model by the exact ZOH inverse.
They are here to compare with and for users who prefer them; the default
method is the output-error fit (see :mod:`pmol.identification`).
"""

from __future__ import annotations

import contextlib
import io

import numpy as np
from numpy.typing import NDArray

from pmol.errors import ModelError, OptionalDependencyError
from pmol.identification._arx import discrete_to_continuous
from pmol.identification._zoh import shift

#: method name -> (package, what it runs)
SUBSPACE_METHODS = {
    "n4sid": ("sippy_unipi", "N4SID"),
    "moesp": ("sippy_unipi", "MOESP"),
    "nfoursid": ("nfoursid", "PO-MOESP"),
}
#: Block rows (future horizon) of the Hankel matrices.
BLOCK_ROWS = 20


def fit_subspace(
    u: NDArray,
    y: NDArray,
    dt: float,
    n: int,
    inputs: list[int],
    *,
    method: str,
    delay: int = 1,
    n_est: int | None = None,
) -> tuple[NDArray, dict[int, NDArray]]:
    """Continuous ``(den, nums)`` of one output from a subspace method.

    Raises
    ------
    OptionalDependencyError
        If the method's package is not installed.
    ModelError
        If the discrete model has no continuous ZOH equivalent.
    """
    n_est = y.size if n_est is None else n_est
    ue = shift(np.asarray(u, dtype=float)[:n_est][:, inputs], delay - 1)
    ye = np.asarray(y, dtype=float)[:n_est]
    package, algo = SUBSPACE_METHODS[method]
    if package == "sippy_unipi":
        try:
            import sippy_unipi
        except ImportError as exc:
            raise OptionalDependencyError(
                "sippy_unipi", "sysid", f"identification with method={method!r}"
            ) from exc
        with contextlib.redirect_stdout(io.StringIO()):
            model = sippy_unipi.system_identification(
                ye[None, :],
                ue.T,
                algo,
                SS_fixed_order=n,
                SS_f=BLOCK_ROWS,
                tsample=dt,
                SS_D_required=False,
            )
        A, B, C = np.asarray(model.A), np.asarray(model.B), np.asarray(model.C)
    else:
        try:
            import pandas as pd
            from nfoursid.nfoursid import NFourSID
        except ImportError as exc:
            raise OptionalDependencyError(
                "nfoursid", "sysid", f"identification with method={method!r}"
            ) from exc
        cols = {f"u{k}": ue[:, k] for k in range(ue.shape[1])}
        cols["y"] = ye
        sid = NFourSID(
            pd.DataFrame(cols),
            output_columns=["y"],
            input_columns=list(cols)[:-1],
            num_block_rows=BLOCK_ROWS,
        )
        sid.subspace_identification()
        ss, _ = sid.system_identification(rank=n)
        A, B, C = np.asarray(ss.a), np.asarray(ss.b), np.asarray(ss.c)
    if A.shape != (n, n) or not np.all(np.isfinite(A)):
        raise ModelError(f"{method}: no model of order {n} was found")
    return discrete_to_continuous(A, B, C.reshape(1, n), dt, inputs)
