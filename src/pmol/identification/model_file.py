"""The model file of an identification: ``[vehicles.NAME]`` entries and their metadata.

:func:`model_table` is the table pmol's vehicle-model files hold (the continuous
transfer functions of the identified axes, and under ``identification`` how they
were found: method, fit, poles, bands, couplings kept and dropped, warnings, and
for every axis not identified the reason); :func:`model_toml` its text (written by
``tomli_w``), :func:`write_model` the file, atomically. The methods
:meth:`~pmol.identification.model.IdentifiedModel.to_table`, ``to_toml`` and
``write`` call these.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from pmol.errors import InputError
from pmol.identification.quality import damping, natural_frequency_hz, sorted_poles
from pmol.io import atomic_write_text
from pmol.validate import AXES

if TYPE_CHECKING:
    from pmol.identification.model import IdentifiedModel

__all__ = ["model_table", "model_toml", "write_model"]


def _check_name(name: object) -> str:
    ok = isinstance(name, str) and name and all(c.isalnum() or c in "_-" for c in name)
    if not ok:
        raise InputError("name", "a vehicle name of letters, digits, '_' or '-'", name)
    return name


def _floats(a) -> list[float]:
    return [float(v) for v in np.asarray(a, dtype=float).ravel()]


def _pole_pairs(p: NDArray) -> list[list[float]]:
    return [[float(x.real), float(x.imag)] for x in p]


def model_table(model: IdentifiedModel) -> dict[str, Any]:
    """The ``[vehicles.NAME]`` table: entries of the identified axes and the metadata."""
    out: dict[str, Any] = {}
    coupling = {}
    for a in AXES:
        m = model.axes.get(a)
        if m is None:
            continue
        for name, (num, den) in m.entries().items():
            tab = {"num": _floats(np.trim_zeros(np.asarray(num), "f")), "den": _floats(den)}
            if len(name) == 1:
                out[name] = tab
            else:
                coupling[name] = tab
    if coupling:
        out["coupling"] = coupling
    out["identification"] = _metadata(model)
    return out


def _metadata(model: IdentifiedModel) -> dict[str, Any]:
    from pmol import __version__

    meta: dict[str, Any] = {
        "method": model.method,
        "source": model.source,
        "dt": model.dt,
        "samples": model.n_samples,
        "holdout": model.holdout,
        "fit_on": "held-out" if model.holdout > 0 else "estimation",
        "dc_gain": "free" if model.free_dc else "unit (P(0) = I: integral action)",
        "pmol_version": __version__,
        "identified": [a for a in AXES if a in model.axes],
        "not_identified": [a for a in AXES if a in model.status and a not in model.axes],
    }
    for a in AXES:
        st = model.status.get(a)
        if st is None:
            continue
        if not st.identified:
            meta[a] = {
                "status": "not identified",
                "reason": st.reason,
                "segments_s": [[t0, t1] for t0, t1 in st.segments],
            }
            continue
        m = model.axes[a]
        order_ = np.lexsort((m.poles.imag, np.abs(m.poles)))
        p = m.poles[order_]
        info: dict[str, Any] = {
            "status": "identified",
            "fit_percent": round(m.fit, 3),
            "fit_estimation_percent": round(m.fit_estimation, 3),
            "error_fit_percent": round(m.error_fit, 3),
            "order": m.order,
            "dc_gain": m.dc_gain,
            "peak_db": round(m.peak_db, 3),
            "band_hz": [m.band_hz[0], m.band_hz[1]],
            "excited_hz": [m.excited_hz[0], m.excited_hz[1]],
            "poles": _pole_pairs(p),
            "pole_std": _floats(m.pole_std[order_]),
            "zeros": _pole_pairs(sorted_poles(m.zeros)),
            "damping": [round(float(z), 4) for z in damping(p)],
            "natural_frequency_hz": [float(f) for f in natural_frequency_hz(p)],
            "segments_s": [[t0, t1] for t0, t1 in m.segments],
            "held_out_s": [[t0, t1] for t0, t1 in m.held_out],
            "dead_time": m.dead_time,
            "residual_rms": m.residual_rms,
            "coupling_kept": [c.name for c in m.coupling.values()],
        }
        if model.free_dc:
            info["offsets"] = _floats(m.offsets)
        if m.dropped:
            info["coupling_dropped"] = {f"{j}{a}": why for j, why in m.dropped.items()}
        for c in m.coupling.values():
            info[f"coupling_{c.name}"] = {
                "poles": _pole_pairs(c.poles),
                "dc_gain": c.dc_gain,
                "contribution": c.contribution,
                "p_value": c.p_value,
                "held_out_gain": c.held_out_gain,
            }
        if m.warnings:
            info["warnings"] = list(m.warnings)
        meta[a] = info
    return meta


def model_toml(model: IdentifiedModel, name: str) -> str:
    """The model file text: ``[vehicles.NAME]`` entries and ``.identification``.

    Written by ``tomli_w`` (floats with full precision). Axes that were not
    identified have no entry (``identification.<axis>.status = "not
    identified"`` and the reason say why); such a file is a partial vehicle.
    """
    import tomli_w

    name = _check_name(name)
    tab = model_table(model)
    head = [
        f"# Closed loop of {name!r} identified by pmol ({model.method}) from "
        f"{model.source or 'data'}",
        "# continuous-time transfer functions from position setpoint to position,",
        "# coefficients highest power of s first; pmol discretises them with ZOH.",
    ]
    for a, why in model.not_identified.items():
        head.append(f"# axis {a} NOT identified: {why}")
    for w in model.warnings:
        head.append(f"# WARNING {w}")
    return "\n".join(head) + "\n" + tomli_w.dumps({"vehicles": {name: _plain(tab)}})


def write_model(model: IdentifiedModel, path: str | os.PathLike, name: str) -> Path:
    """Write :func:`model_toml` to ``path`` atomically (nothing is left on error)."""
    text = model_toml(model, name)
    path = Path(path)
    atomic_write_text(path, text)
    return path


def _plain(v: Any) -> Any:
    """``v`` with numpy scalars and tuples turned into the types ``tomli_w`` writes."""
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_plain(x) for x in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    return v
