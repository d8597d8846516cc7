"""pmol: Physical-Model-Oriented Learning for UAV fleets.

A target vehicle learns the shift of its position setpoint from the flights of
other vehicles (other dynamics, scaled routes, a few samples ahead of it or
from stored logs).

Conventions
-----------
* Every time series is an array of shape ``(samples, channels)``, in SI units
  (s, m), sampled uniformly with period ``dt`` (s). Channel order is x, y, z.
* Every model and signal carries its ``dt``; combining mismatched ones is an error.
* Signals fed to the learning laws are deviations from the flight's start point.

The names below are imported on first use, so ``import pmol`` stays fast.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_API = {
    "load_scenario": "pmol.scenario",
    "parse_scenario": "pmol.scenario",
    "run_scenario": "pmol.scenario",
    "load_builtin": "pmol.scenario",
    "VehicleModel": "pmol.models",
    "DiscreteSS": "pmol.lti",
    "Route": "pmol.references",
    "ZeroPhaseFIR": "pmol.lti",
    "make_inverse": "pmol.inverse",
    "SourceTerm": "pmol.transfer",
    "design_term": "pmol.transfer",
    "learn_shift": "pmol.transfer",
    "convergence_check": "pmol.transfer",
    "StreamingTerm": "pmol.transfer",
    "StreamingLearner": "pmol.transfer",
    "learn_from_records": "pmol.transfer",
    "run_trials": "pmol.ilc",
    "ilc_convergence": "pmol.ilc",
    "constrain_shift": "pmol.limits",
    "solve_tracking_qp": "pmol.limits",
    "SetpointGovernor": "pmol.limits",
    "IlcLaw": "pmol.ilc",
    "TrialBounds": "pmol.ilc",
    "LtvIlcLaw": "pmol.ilc",
    "assess_shift": "pmol.transfer",
    "identify": "pmol.identification",
    "design_excitation": "pmol.identification",
    "FlightRecord": "pmol.io",
    "read_record": "pmol.io",
    "write_record": "pmol.io",
    "import_ulog": "pmol.io.logs",
    "import_log": "pmol.io.logs",
    "fly_rotorpy": "pmol.sim.rotorpy",
    "fly_linear": "pmol.sim",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str) -> Any:
    if name in _API:
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'pmol' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
