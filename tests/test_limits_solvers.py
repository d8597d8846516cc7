"""The solver registry (pmol.limits): one list of names, each adapter on the same QP."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from pmol.errors import InputError
from pmol.limits import DEFAULT_SOLVER, SOLVERS, BandedQP, constrain_shift, make_solver
from pmol.models import VehicleModel
from pmol.references import Route

from conftest import COUPLED


def problem():
    dt = 0.05
    wp = np.array([[4.0, 0.0, 1.0], [5.0, 0.0, 1.0], [5.0, -0.5, 1.3]])
    ref = Route(wp, "minjerk", 0.6, 1.0).sample(dt).positions[:40]
    P = VehicleModel.from_table("C", COUPLED, dt).discrete
    s_hat = 0.4 * np.sin(np.arange(40)[:, None] * dt * np.array([9.0, 7.0, 5.0]))
    return P, ref, s_hat, dt


def test_registry_names_the_default_and_refuses_others():
    assert DEFAULT_SOLVER == "auto" and DEFAULT_SOLVER in SOLVERS
    assert list(SOLVERS) == ["piqp", "clarabel", "osqp", "ocp", "auto"]
    P, ref, s_hat, dt = problem()
    qp = BandedQP(P, 10, dt=dt, limits={"max_shift": 1.0}, input_weight=1e-6)
    with pytest.raises(InputError, match="solver"):
        make_solver("ipm", qp)
    with pytest.raises(InputError, match="solver_options"):
        constrain_shift(P, ref, s_hat, dt, max_shift=0.2, solver_options={"no_such": 1})


def test_the_default_takes_ocp_on_long_problems_with_numba_and_piqp_on_short_ones():
    from pmol.limits import AUTO_OCP_SAMPLES

    P, *_ = problem()
    for L in (AUTO_OCP_SAMPLES - 1, AUTO_OCP_SAMPLES):
        qp = BandedQP(P, L, dt=0.05, limits={"max_shift": 1.0}, input_weight=1e-6)
        long = L >= AUTO_OCP_SAMPLES and importlib.util.find_spec("numba") is not None
        assert make_solver("auto", qp).name == ("ocp" if long else "piqp")


@pytest.mark.parametrize("name", list(SOLVERS))
def test_every_registered_solver_meets_the_limits_at_the_same_optimum(name):
    if importlib.util.find_spec(SOLVERS[name].package) is None:
        pytest.skip(f"{SOLVERS[name].package} not installed (pip install 'pmol[qp]')")
    P, ref, s_hat, dt = problem()
    lim = {"max_shift": 0.3, "max_speed": 4.0, "max_accel": 40.0}
    best = constrain_shift(P, ref, s_hat, dt, **lim)
    res = constrain_shift(P, ref, s_hat, dt, solver=name, **lim)
    # the solver that ran ("auto" resolved: PIQP on a 40-sample QP) and the one asked for
    assert res.solver.solver == ("piqp" if name == "auto" else name)
    assert res.solver.requested == name
    rel = 1e-3 if name == "osqp" else 1e-8  # first order vs interior point
    assert res.solver.objective == pytest.approx(best.solver.objective, rel=rel)
    c = np.vstack([ref[:1], ref[:1], ref + res.shift])
    d1 = np.diff(c, axis=0)
    assert np.max(np.abs(res.shift)) <= 0.3
    assert np.max(np.abs(d1[1:] / dt)) <= 4.0
    assert np.max(np.abs(np.diff(d1, axis=0) / dt**2)) <= 40.0
