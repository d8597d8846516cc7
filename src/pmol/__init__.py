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

The Python path
---------------
::

    import control, pmol
    A = pmol.VehicleModel.from_control("A", control.tf([16], [1, 2.96, 16]), 0.01)
    B = pmol.VehicleModel.from_control("B", control.tf([36], [1, 7.2, 36]), 0.01)
    route = pmol.Route([[0, 0, 0], [1, 0, 0], [1, 1, 0.5]]).sample(0.01)
    src = pmol.fly(A, route.transformed(scale=[2, 0.5, 0.5], start=[4, 0, 0]))
    learned = pmol.learn_shift(B, [src], law="exact", lead=1)
    after = pmol.fly(B, route, shift=learned)       # a pmol.Flight
    after.rms_error, after.plot(compare=pmol.fly(B, route)), after.to_frame()

Real data: ``pmol.load_flight(path)`` (any log format), ``pmol.identify(flight)``,
``pmol.learn_shift(vehicle, [flight], route=...)``. Every result has the protocol
:class:`Result` (``dt``, ``warnings``, ``ok``, ``message``, ``plot()``, ``to_frame()``).

The names below are imported on first use, so ``import pmol`` stays fast.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_API = {
    # the Python path: models, routes, flights, learning
    "VehicleModel": "pmol.models",
    "Route": "pmol.references",
    "SampledRoute": "pmol.references",
    "Flight": "pmol.io",
    "fly": "pmol.sim",
    "learn_shift": "pmol.learn",
    "LearnedShift": "pmol.transfer",
    "load_flight": "pmol.io",
    "identify": "pmol.identification",
    "Result": "pmol.results",
    # scenarios
    "load_scenario": "pmol.scenario",
    "parse_scenario": "pmol.scenario",
    "run_scenario": "pmol.scenario",
    "load_builtin": "pmol.scenario",
    # the parts
    "DiscreteSS": "pmol.lti",
    "ZeroPhaseFIR": "pmol.lti",
    "make_inverse": "pmol.inverse",
    "SourceTerm": "pmol.transfer",
    "design_term": "pmol.transfer",
    "combine_terms": "pmol.transfer",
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
    "design_excitation": "pmol.identification",
    "read_record": "pmol.io",
    "write_record": "pmol.io",
    "write_shift": "pmol.io",
    "import_ulog": "pmol.io.logs",
    "import_log": "pmol.io.logs",
    "fly_rotorpy": "pmol.sim.rotorpy",
    "fly_linear": "pmol.sim",
    "RotorPySpec": "pmol.sim",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str) -> Any:
    if name in _API:
        return getattr(importlib.import_module(_API[name]), name)
    raise AttributeError(f"module 'pmol' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
