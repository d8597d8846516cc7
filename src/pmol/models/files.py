"""Vehicle-model files.

A model file is TOML with one or more ``[vehicles.NAME]`` tables in the
scenario's format (a scenario file is one too; ``pmol identify`` writes one).
"""

from __future__ import annotations

import os
from collections.abc import Iterable

from pmol.errors import InputError
from pmol.models.vehicle import VehicleModel
from pmol.validate import read_toml

__all__ = ["load_vehicle_models"]


def load_vehicle_models(paths: Iterable[str | os.PathLike], dt: float) -> dict[str, VehicleModel]:
    """Every ``[vehicles.NAME]`` model in the files, discretised at ``dt``."""
    out: dict[str, VehicleModel] = {}
    for p in paths:
        data = read_toml(p)
        vehicles = data.get("vehicles")
        if not isinstance(vehicles, dict) or not vehicles:
            raise InputError(str(p), "a TOML file with [vehicles.NAME] tables", sorted(data))
        for name, table in vehicles.items():
            if isinstance(table, dict) and table.get("identify") is True:
                raise InputError(
                    f"{p}: vehicles.{name}",
                    "a model (x, y, z entries)",
                    "identify = true",
                    hint="identify it first with pmol identify",
                )
            if name in out:
                raise InputError(f"{p}: vehicles.{name}", "a vehicle name used once", name)
            out[name] = VehicleModel.from_table(name, table, dt, where=f"{p}: vehicles.{name}")
    return out
