"""LTV lifted model and LTV norm-optimal ILC (pmol.ilc, pmol.sim.rotorpy).

Independent truths: the lifted LTI trial map of ``tests/lifted.py`` (scipy transfer
functions, no pmol state space); the dense lifted normal equations; the LTI law of
:mod:`pmol.ilc`; the scalar RotorPy port and re-simulated RotorPy flights.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from pmol.errors import InputError
from pmol.ilc import IlcLaw, LtvIlcLaw, LtvModel, ltv_norm_optimal, run_ltv_trials, run_trials
from pmol.models import VehicleModel
from pmol.sim.rotorpy import jacobians_along

from conftest import COUPLED, SEED_B
from lifted import lifted_advanced

DT = 0.02
N = 60
HAS_ROTORPY = importlib.util.find_spec("rotorpy") is not None


def _dense(Pa: np.ndarray, e: np.ndarray, lam: float, mu: float) -> np.ndarray:
    """The norm-optimal minimiser from the lifted normal equations."""
    M = e.shape[0]
    m = Pa.shape[1] // M
    Dm = np.kron(np.eye(M) - np.eye(M, k=-1), np.eye(m))
    lhs = Pa.T @ Pa + lam * np.eye(M * m) + mu * Dm.T @ Dm
    return np.linalg.solve(lhs, Pa.T @ e.ravel()).reshape(M, m)


def _linearised_lti(model: VehicleModel, rng: np.random.Generator) -> LtvModel:
    """The linear simulator's one-step map, linearised by finite differences along a flight."""
    ss = model.discrete
    u = rng.normal(size=(N, 3))
    x = np.zeros((N, ss.n_states))
    for t in range(N - 1):
        x[t + 1] = ss.A @ x[t] + ss.B @ u[t]

    def step(X, U):
        return X @ ss.A.T + U @ ss.B.T

    h = (np.full(ss.n_states, 1e-3), np.full(3, 1e-3))
    A, B = jacobians_along(step, x[:-1], u[:-1], *h, rows=100)  # a few samples per batch
    A1, B1 = jacobians_along(step, x[:-1], u[:-1], *h)  # all in one batch
    np.testing.assert_array_equal(A, A1)
    np.testing.assert_array_equal(B, B1)
    return LtvModel(A, B, ss.C, DT)


def test_ltv_of_the_linear_simulator_is_the_lti_lifted_map():
    model = VehicleModel.from_table("C", COUPLED, DT)
    ltv = _linearised_lti(model, np.random.default_rng(0))
    ref = lifted_advanced(COUPLED, DT, N - 1)
    got = ltv.lifted()
    assert got.shape == ref.shape == (3 * (N - 1), 3 * (N - 1))
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10 * np.abs(ref).max())
    # the forward recursion is the same map
    u = np.random.default_rng(1).normal(size=(N, 3))
    np.testing.assert_allclose(ltv.response(u)[1:].ravel(), ref @ u[:-1].ravel(), atol=1e-10)


@pytest.mark.parametrize(("lam", "mu"), [(1e-4, 0.0), (1e-3, 1e-2)])
def test_ltv_riccati_equals_the_lti_law_and_the_dense_solve(lam, mu):
    model = VehicleModel.from_table("C", COUPLED, DT)
    ltv = _linearised_lti(model, np.random.default_rng(2))
    h = np.random.default_rng(3).normal(size=(N, 3))
    got = ltv_norm_optimal(ltv, h[1:], lam, mu)
    lti = IlcLaw.design("norm-optimal", model, lam=lam, mu=mu).step(h)
    dense = _dense(lifted_advanced(COUPLED, DT, N - 1), h[1:], lam, mu)
    scale = np.abs(dense).max()
    np.testing.assert_allclose(got, dense, rtol=0, atol=1e-8 * scale)
    np.testing.assert_allclose(lti, dense, rtol=0, atol=1e-8 * scale)


def test_ltv_riccati_on_a_time_varying_model_equals_the_dense_solve():
    rng = np.random.default_rng(4)
    M, n, m, p = 40, 4, 2, 3
    A = np.empty((M, n, n))
    for t in range(M):  # a rotating, decaying state matrix: truly time varying
        c, s = np.cos(0.1 * t), np.sin(0.1 * t)
        rot = np.eye(n)
        rot[:2, :2] = [[c, -s], [s, c]]
        A[t] = 0.9 * rot @ np.diag([1.0, 0.8, 0.95, 0.7]) + 0.05 * rng.normal(size=(n, n))
    B = rng.normal(size=(M, n, m))
    C = rng.normal(size=(M + 1, p, n))
    ltv = LtvModel(A, B, C, 0.01)
    e = rng.normal(size=(M, p))
    for lam, mu in ((1e-2, 0.0), (1e-3, 0.5)):
        dense = _dense(ltv.lifted(), e, lam, mu)
        got = ltv_norm_optimal(ltv, e, lam, mu)
        np.testing.assert_allclose(got, dense, rtol=0, atol=1e-9 * np.abs(dense).max())
    # the dense map is what response() does
    u = rng.normal(size=(M + 1, m))
    np.testing.assert_allclose(ltv.lifted() @ u[:-1].ravel(), ltv.response(u)[1:].ravel())


def test_ltv_law_on_an_lti_truth_flies_as_the_lti_law():
    model = VehicleModel.from_table("C", COUPLED, DT)
    t = np.arange(N) * DT
    ref = np.c_[np.sin(2 * t), 0.5 * (1 - np.cos(3 * t)), 0.3 * t]
    law = LtvIlcLaw.design_ltv(
        model, ref, lambda sp: LtvModel.from_discrete(model, sp.shape[0]), lam=1e-4, mu=1e-3
    )
    kw = {"noise_std": 1e-3}
    got = run_ltv_trials(model, law, trials=3, rng=np.random.default_rng(7), **kw)
    lti = run_trials(
        model,
        model,
        ref,
        trials=3,
        law="norm-optimal",
        lam=1e-4,
        mu=1e-3,
        check="off",
        rng=np.random.default_rng(7),
        **kw,
    )
    np.testing.assert_allclose(got.shifts, lti.shifts, rtol=0, atol=1e-9)
    assert len(law.history) == 3
    assert got.rms[-1] < 0.1 * got.rms[0]


def test_bad_inputs_are_input_errors():
    with pytest.raises(InputError, match="A"):
        LtvModel(np.zeros((3, 2)), np.zeros((3, 2, 1)), np.zeros((1, 2)), 0.1)
    with pytest.raises(InputError, match="B"):
        LtvModel(np.zeros((3, 2, 2)), np.zeros((2, 2, 1)), np.zeros((1, 2)), 0.1)
    ltv = LtvModel(np.zeros((3, 2, 2)), np.ones((3, 2, 1)), np.ones((1, 2)), 0.1)
    with pytest.raises(InputError, match="e"):
        ltv_norm_optimal(ltv, np.zeros((4, 1)), 1e-3)
    with pytest.raises(InputError, match="lam"):
        ltv_norm_optimal(ltv, np.zeros((3, 1)), -1.0)
    with pytest.raises(InputError, match="dx"):
        jacobians_along(lambda X, U: X, np.zeros((2, 2)), np.zeros((2, 1)), [0.0, 1.0], [1.0])


# --------------------------------------------------------------------------- RotorPy

rotorpy = pytest.mark.skipif(not HAS_ROTORPY, reason="RotorPy is not installed (extra 'rotorpy')")


def _eight(
    dt: float, seconds: float, period: float = 3.0, a: float = 1.2, hold: float = 0.3
) -> np.ndarray:
    """A figure-eight from rest to rest (1 s smooth phase-rate ramps), absolute, 1 m high."""
    t = np.arange(int(round(seconds / dt)) + 1) * dt
    up = np.clip(t, 0, 1)
    dn = np.clip(seconds - hold - t, 0, 1)
    rate = 2 * np.pi / period * up * up * (3 - 2 * up) * dn * dn * (3 - 2 * dn)
    phase = np.cumsum(rate) * dt
    return np.c_[a * np.sin(phase), 0.5 * a * np.sin(2 * phase), np.ones_like(t)]


@rotorpy
def test_batch_loop_reproduces_the_scalar_flight():
    from pmol.sim.rotorpy import BatchLoop, fly_rotorpy, linearize_flight, resolve_vehicle

    sp = _eight(0.01, 1.5)
    lin = linearize_flight(sp, 0.01, vehicle="crazyflie")
    fl = fly_rotorpy(sp, 0.01, vehicle="crazyflie")
    np.testing.assert_array_equal(lin.positions, fl.pos)
    loop = BatchLoop(resolve_vehicle("crazyflie"), True, 0.01, 5)
    full = np.zeros((lin.states.shape[0], 20))
    full[:, loop.keep()] = lin.states
    nxt = loop.sample(full[:-1], sp[:-1])[:, loop.keep()]
    scale = np.abs(lin.states).max(axis=0)
    assert np.all(np.abs(nxt - lin.states[1:]) <= 1e-10 * scale)


@rotorpy
def test_ltv_predicts_a_perturbed_rotorpy_flight_better_than_hover_lti():
    from pmol.sim import RotorPySimulator
    from pmol.sim.rotorpy import fly_rotorpy, linearize_flight

    dt = 0.01
    sp = _eight(dt, 3.0)  # up to 3.0 m/s and 1.1 g
    lin = linearize_flight(sp, dt, vehicle="crazyflie")
    ltv = LtvModel(lin.A, lin.B, lin.C, dt)
    t = np.arange(sp.shape[0]) * dt
    ds = np.zeros_like(sp)  # a 2 cm smooth bump on x and y
    bump = 0.02 * np.sin(np.pi * np.clip((t - 0.8) / 1.5, 0, 1)) ** 2
    ds[:, 0], ds[:, 1] = bump, -bump
    base = fly_rotorpy(sp, dt, vehicle="crazyflie").pos
    dy = fly_rotorpy(sp + ds, dt, vehicle="crazyflie").pos - base
    hover = RotorPySimulator("cf", dt, "crazyflie").linearised()
    err_ltv = np.abs(ltv.response(ds) - dy).max()
    err_lti = np.abs(hover.discrete.run(ds) - dy).max()
    # measured: |dy| 15.8 mm; LTV 1.5e-5 m off (second order in the bump), hover LTI 8.5e-4 m
    assert np.abs(dy).max() > 0.015
    assert err_ltv < 1e-3 * np.abs(dy).max()
    assert err_ltv < 0.03 * err_lti


@rotorpy
def test_ltv_ilc_on_rotorpy_beats_the_hover_lti_law():
    from pmol.ilc import rotorpy_linearizer
    from pmol.sim import RotorPySimulator

    dt = 0.02
    sp = _eight(dt, 4.0, period=3.0, a=1.0, hold=0.5)  # up to 3.0 m/s and 0.95 g
    origin = sp[0]
    route = sp - origin
    sim = RotorPySimulator("cf", dt, "crazyflie")
    hover = sim.linearised()

    def fly(dev):
        return sim.fly(origin + dev, origin) - origin

    lti = run_trials(fly, hover, route, trials=4, law="norm-optimal", lam=1e-4, check="off")
    law = LtvIlcLaw.design_ltv(hover, route, rotorpy_linearizer(origin, dt), lam=1e-4)
    ltv = run_ltv_trials(fly, law, trials=4)
    np.testing.assert_array_equal(ltv.rms[0], lti.rms[0])  # the same no-learning flight
    assert len(law.history) == 4
    # measured (mm): no learning 732; after 3 updates LTI 13.5, LTV 2.2
    assert ltv.rms[3] < 0.3 * lti.rms[3]
    assert ltv.rms[3] < 0.005 * ltv.rms[0]


@rotorpy
def test_trust_region_keeps_the_ltv_law_converging_where_the_rotors_saturate():
    """A 2.8 m/s, 8.7 m/s^2 min-jerk route: the full LTV step diverges, the trust region not.

    Without ``predict`` the Gauss-Newton step on the linearisation grows the shift
    to metres where the rotors saturate and the error rises from trial 1; with the
    nonlinear model's prediction (``rotorpy_predictor``) ``lam`` is raised until the
    predicted error falls, and the error falls on every trial.
    """
    from pmol.ilc import rotorpy_linearizer, rotorpy_predictor
    from pmol.references import Route
    from pmol.sim import RotorPySimulator

    dt = 0.01
    way = np.array([[0, 0, 1], [1.5, 0, 1], [1.5, 1.5, 1.3], [0, 0, 1]], float)
    ref = Route(way, shape="minjerk", segment_time=1.0, final_hold=0.5).sample(dt)
    origin, route = ref.start, ref.deviation()
    sim = RotorPySimulator("cf", dt, "crazyflie")
    hover = sim.linearised()

    def fly(dev):
        return sim.fly(origin + dev, origin) - origin

    plain = LtvIlcLaw.design_ltv(hover, route, rotorpy_linearizer(origin, dt), lam=1e-4)
    full = run_ltv_trials(fly, plain, trials=4)
    law = LtvIlcLaw.design_ltv(
        hover,
        route,
        rotorpy_linearizer(origin, dt),
        lam=1e-4,
        predict=rotorpy_predictor(origin, dt),
    )
    safe = run_ltv_trials(fly, law, trials=4)
    # measured (mm, no noise): full steps 949, 130, 149, 252; trust region 949, 130, 85, 67
    assert full.rms[3] > 1.5 * full.rms[1]
    assert np.all(np.diff(safe.rms) < 0)
    assert safe.rms[3] < 0.7 * safe.rms[1]
    assert max(law.steps) > 1e-4  # lam was raised on some update
    assert law.steps[0] == pytest.approx(1e-4)  # the first step passed as it was


def test_first_update_on_the_nominal_model_then_linearised():
    """``first_update="nominal"``: update 1 is the LTI law's, later ones are linearised."""
    model = VehicleModel.from_table("B", SEED_B, DT)
    route = np.zeros((N, 3))
    route[:, 0] = np.sin(np.linspace(0, 3, N))
    calls = []

    def linearize(sp):
        calls.append(sp.copy())
        return LtvModel.from_discrete(model, sp.shape[0])

    law = LtvIlcLaw.design_ltv(model, route, linearize, lam=1e-3, first_update="nominal")
    lti = IlcLaw.design("norm-optimal", model, lam=1e-3)
    h = route - model.discrete.run(route)
    s1 = law.update(np.zeros_like(route), h)
    np.testing.assert_allclose(s1, lti.update(np.zeros_like(route), h), atol=1e-12)
    assert calls == []  # the first update did not linearise
    law.update(s1, h)
    assert len(calls) == 1
    with pytest.raises(InputError, match="first_update"):
        LtvIlcLaw.design_ltv(model, route, linearize, first_update="hover")


def test_a_designed_ltv_law_starts_every_run_afresh():
    """Reusing one law: its second run's first update is again on the nominal model."""
    model = VehicleModel.from_table("B", SEED_B, DT)
    route = np.zeros((N, 3))
    route[:, 0] = np.sin(np.linspace(0, 3, N))
    calls = []

    def linearize(sp):
        calls.append(1)
        return LtvModel.from_discrete(model, sp.shape[0])

    law = LtvIlcLaw.design_ltv(model, route, linearize, lam=1e-3, first_update="nominal")
    first = run_ltv_trials(model, law, trials=3)
    second = run_ltv_trials(model, law, trials=3)
    np.testing.assert_array_equal(first.rms, second.rms)
    assert len(law.history) == 3 and len(calls) == 4  # 2 linearised updates per run
