"""DiscreteSS: batch recursion and stepper against lifted matrices and transfer functions."""

from __future__ import annotations

import numpy as np
import pytest

from pmol.errors import InputError, ModelError
from pmol.lti.statespace import DiscreteSS, block_diag, static_gain
from pmol.models.vehicle import VehicleModel

from conftest import COUPLED, SEED_A
from lifted import lifted, stack, unstack

DT = 0.01


def _random_ss(rng, n=5, m=3, p=3, radius=0.95, d=False):
    A = rng.normal(size=(n, n))
    A *= radius / max(abs(np.linalg.eigvals(A)))
    D = rng.normal(size=(p, m)) if d else np.zeros((p, m))
    return DiscreteSS(A, rng.normal(size=(n, m)), rng.normal(size=(p, n)), D, DT, "rand")


@pytest.mark.parametrize("N", [1, 7, 63, 64, 65, 200, 333])
def test_run_matches_lifted_simulation_for_any_length(N):
    # independent truth: transfer functions discretised by scipy and lifted by hand
    model = VehicleModel.from_table("C", COUPLED, DT)
    rng = np.random.default_rng(1)
    u = rng.normal(size=(N, 3))
    want = unstack(lifted(COUPLED, DT, N) @ stack(u))
    got = model.discrete.run(u)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)


def test_stepper_matches_batch_and_carries_state(rng=None):
    rng = np.random.default_rng(2)
    sys = _random_ss(rng, d=True)
    u = rng.normal(size=(333, 3))
    y_batch, x_end = sys.run(u, return_state=True)
    st = sys.stepper()
    y_step = np.array([st.step(ui) for ui in u])
    np.testing.assert_allclose(y_step, y_batch, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(st.x, x_end, rtol=1e-10, atol=1e-12)
    # continuing from the returned state equals one long run
    u2 = rng.normal(size=(50, 3))
    np.testing.assert_allclose(
        sys.run(u2, x0=x_end), sys.run(np.vstack([u, u2]))[333:], rtol=1e-10, atol=1e-12
    )


def test_series_inverse_and_algebra_at_random_points():
    rng = np.random.default_rng(3)
    a, b = _random_ss(rng, d=True), _random_ss(rng, n=4, d=True)
    z = np.exp(1j * rng.uniform(0, np.pi, 7)) * rng.uniform(1.05, 2, 7)
    Ga, Gb = a.evaluate(z), b.evaluate(z)
    np.testing.assert_allclose((a @ b).evaluate(z), Ga @ Gb, rtol=1e-9)
    np.testing.assert_allclose((a + b).evaluate(z), Ga + Gb, rtol=1e-9)
    np.testing.assert_allclose((a - b).evaluate(z), Ga - Gb, rtol=1e-9)
    np.testing.assert_allclose(a.inverse().evaluate(z), np.linalg.inv(Ga), rtol=1e-8)
    K = rng.normal(size=(3, 3))
    np.testing.assert_allclose(a.scaled(left=K, right=K.T).evaluate(z), K @ Ga @ K.T, rtol=1e-9)
    P = _random_ss(rng)
    np.testing.assert_allclose(
        P.advanced().evaluate(z), z[:, None, None] * P.evaluate(z), rtol=1e-9
    )
    np.testing.assert_allclose(static_gain(K, DT).run(np.eye(3)), K.T)
    bd = block_diag([a, b])
    np.testing.assert_allclose(bd.evaluate(z)[:, :3, 3:], 0)


def test_divide_by_difference_is_exact():
    P = VehicleModel.from_table("A", SEED_A, DT).discrete
    T = DiscreteSS(P.A, P.B, -P.C, np.eye(3), DT, "T")
    Tt = T.divide_by_difference()
    z = np.array([0.3 + 0.4j, -0.8, 1.5j, 2.0])
    np.testing.assert_allclose(
        Tt.evaluate(z) * (1 - 1 / z)[:, None, None], T.evaluate(z), rtol=1e-9, atol=1e-12
    )
    assert Tt.is_stable()
    with pytest.raises(ModelError, match="does not vanish"):
        P.divide_by_difference()


def test_shape_and_timebase_errors_name_the_thing():
    rng = np.random.default_rng(4)
    a = _random_ss(rng)
    with pytest.raises(InputError, match=r"rand.run\(u\): expected an array of shape \(N, 3\)"):
        a.run(np.zeros((10, 2)))
    other = DiscreteSS(a.A, a.B, a.C, a.D, 0.02, "slow")
    with pytest.raises(ModelError, match="sample periods differ"):
        a @ other
    with pytest.raises(ModelError, match="strictly proper"):
        a.advanced().advanced()
    with pytest.raises(ModelError, match="singular"):
        a.inverse()
    with pytest.raises(InputError, match="dt"):
        DiscreteSS(a.A, a.B, a.C, a.D, -1.0)
