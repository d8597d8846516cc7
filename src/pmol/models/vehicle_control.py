"""A vehicle's closed loop to and from python-control systems.

:meth:`VehicleModel.from_control <pmol.models.vehicle.VehicleModel.from_control>` and
:meth:`VehicleModel.to_control <pmol.models.vehicle.VehicleModel.to_control>` call
:func:`from_control` and :func:`to_control`; python-control is imported only here,
when they run.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from pmol.errors import InputError, ModelError
from pmol.models.entry import TransferEntry, check_entry
from pmol.validate import AXES

if TYPE_CHECKING:
    from pmol.models.vehicle import VehicleModel

__all__ = ["check_continuous", "from_control", "siso_entry", "to_control"]


def from_control(cls: type[VehicleModel], name: str, system: Any, dt: float) -> VehicleModel:
    """Build a ``cls`` model from python-control systems (see ``VehicleModel.from_control``)."""
    import control

    if isinstance(system, Mapping) or (
        isinstance(system, (list, tuple)) and not isinstance(system, str)
    ):
        items = (
            dict(system) if isinstance(system, Mapping) else dict(zip(AXES, system, strict=False))
        )
        if not isinstance(system, Mapping) and len(system) != 3:
            raise InputError(
                f"vehicles.{name}", "three SISO systems [x, y, z]", f"{len(system)} systems"
            )
        table: dict[str, Any] = {}
        coupling: dict[str, Any] = {}
        for key, sys in items.items():
            where = f"vehicles.{name}.{key}"
            entry = siso_entry(where, sys, control)
            if key in AXES:
                table[key] = entry
            elif isinstance(key, str) and len(key) == 2:
                coupling[key] = entry
            else:
                raise InputError(where, "an axis x, y, z or a coupling name like 'zy'", key)
        if coupling:
            table["coupling"] = coupling
        return cls.from_table(name, table, dt)
    sys = system
    if getattr(sys, "ninputs", None) == 1 and getattr(sys, "noutputs", None) == 1:
        raise InputError(
            f"vehicles.{name}",
            "one SISO system per axis, e.g. {'x': P, 'y': P, 'z': P}, or a 3 x 3 system",
            "a single SISO system",
        )
    if getattr(sys, "ninputs", None) != 3 or getattr(sys, "noutputs", None) != 3:
        raise InputError(
            f"vehicles.{name}",
            "a 3-input, 3-output python-control system, or one SISO system per axis",
            (getattr(sys, "noutputs", None), getattr(sys, "ninputs", None)),
        )
    check_continuous(name, sys)
    if isinstance(sys, control.TransferFunction):
        entries = {}
        for i in range(3):
            for j in range(3):
                num = np.asarray(sys.num[i][j], dtype=float)
                if not np.any(num):
                    continue
                axis = AXES[i] if i == j else f"coupling.{AXES[j]}{AXES[i]}"
                entries[(i, j)] = TransferEntry.parse(
                    f"vehicles.{name}.{axis}", {"num": num.tolist(), "den": list(sys.den[i][j])}
                )
                check_entry(entries[(i, j)], dt, diagonal=i == j)
        return cls(name, entries, dt)
    ss = control.ss(sys)
    return cls(name, None, dt, continuous=(ss.A, ss.B, ss.C, ss.D))


def check_continuous(name: str, sys: Any) -> None:
    """Refuse a discrete-time system: pmol discretises the continuous loop itself."""
    if sys.dt not in (0, None) and sys.dt is not True:
        raise ModelError(
            f"vehicle {name!r}: give the continuous-time closed loop (found a discrete "
            f"system with dt = {sys.dt}); pmol discretises it at the scenario's dt"
        )


def siso_entry(where: str, sys: Any, control: Any) -> dict[str, list[float]]:
    """The ``{num, den}`` table of one continuous SISO python-control system."""
    if not isinstance(sys, (control.TransferFunction, control.StateSpace)):
        raise InputError(where, "a python-control TransferFunction or StateSpace", sys)
    if sys.ninputs != 1 or sys.noutputs != 1:
        raise InputError(where, "a SISO system", (sys.noutputs, sys.ninputs))
    if sys.dt not in (0, None) and sys.dt is not True:
        raise ModelError(
            f"{where}: give the continuous-time closed loop (found a discrete system "
            f"with dt = {sys.dt}); pmol discretises it at the scenario's dt"
        )
    tf = control.tf(sys)
    num = np.atleast_1d(np.asarray(tf.num[0][0], dtype=float))
    den = np.atleast_1d(np.asarray(tf.den[0][0], dtype=float))
    # a state-space realisation leaves rounding residue (1e-15 s + 16): drop it
    num = np.where(np.abs(num) < 1e-12 * np.abs(num).max(), 0.0, num)
    return {"num": np.trim_zeros(num, "f").tolist(), "den": den.tolist()}


def to_control(model: VehicleModel, discrete: bool = False, form: str = "ss") -> Any:
    """``model`` as a python-control system (see ``VehicleModel.to_control``)."""
    import control

    if form not in ("ss", "tf"):
        raise InputError("form", "'ss' or 'tf'", form)
    names = dict(inputs=[f"sp_{a}" for a in AXES], outputs=[f"pos_{a}" for a in AXES])
    if discrete:
        d = model.discrete
        sys = control.ss(d.A, d.B, d.C, d.D, model.dt, **names)
    elif form == "tf" and model.entries:
        num = [[[0.0] for _ in AXES] for _ in AXES]
        den = [[[1.0] for _ in AXES] for _ in AXES]
        for (i, j), e in model.entries.items():
            num[i][j], den[i][j] = list(e.num), list(e.den)
        return control.tf(num, den, **names)
    else:
        sys = control.ss(*model.continuous, **names)
    return control.tf(sys) if form == "tf" else sys
