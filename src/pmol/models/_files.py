"""Vehicle-model files.

A model file is TOML with one or more ``[vehicles.NAME]`` tables in the
scenario's format (a scenario file is one too; ``pmol identify`` writes one).
Every table is checked as in a scenario (unknown keys with a "did you mean"
hint); errors name the file and the field.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping

from pmol.errors import InputError
from pmol.models._vehicle import VehicleModel
from pmol.validate import identifier, read_toml, sample_period


def load_vehicle_models(paths: Iterable[str | os.PathLike], dt: float) -> dict[str, VehicleModel]:
    """Every ``[vehicles.NAME]`` model in the files, discretised at ``dt``."""
    dt = sample_period("dt", dt)
    out: dict[str, VehicleModel] = {}
    for p in paths:
        data = read_toml(p)
        vehicles = data.get("vehicles")
        if not isinstance(vehicles, Mapping) or not vehicles:
            raise InputError(str(p), "a TOML file with [vehicles.NAME] tables", sorted(data))
        for name, table in vehicles.items():
            where = f"{p}: vehicles.{name}"
            identifier(f"{p}: vehicles", name)
            if isinstance(table, Mapping) and table.get("identify") is True:
                raise InputError(
                    where,
                    "a model (x, y, z entries)",
                    "identify = true",
                    hint="identify it first with pmol identify",
                )
            if name in out:
                raise InputError(where, "a vehicle name used once", name)
            out[name] = VehicleModel.from_table(name, table, dt, where=where)
    return out
