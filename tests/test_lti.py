"""DiscreteSS: batch recursion and stepper against lifted matrices and transfer functions."""

from __future__ import annotations

import numpy as np
import pytest

from pmol.errors import InputError, ModelError
from pmol.lti import DiscreteSS, block_diag, static_gain
from pmol.models import VehicleModel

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


# -- the one LQ-tracking solver -----------------------------------------------------------------
def _lifted(G: DiscreteSS, n: int) -> np.ndarray:
    """``y = G u`` lifted over ``n`` samples from the Markov parameters (sample-major)."""
    H = G.markov(n)
    p, m = G.n_outputs, G.n_inputs
    L = np.zeros((n, p, n, m))
    for k in range(n):
        idx = np.arange(n - k)
        L[idx + k, :, idx, :] = H[k]
    return L.reshape(n * p, n * m)


def _sqrtm(W: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(W)
    return V @ np.diag(np.sqrt(np.maximum(w, 0))) @ V.T


def test_lq_tracking_equals_the_lifted_least_squares_with_every_weight():
    """Per-channel and matrix weights, a rate weight and a change weight |u - p|^2_Wc."""
    from pmol.lti import LQTracking

    G = VehicleModel.from_table("C", COUPLED, DT).discrete.advanced()
    n, m = 70, 3
    rng = np.random.default_rng(5)
    x = np.cumsum(rng.normal(size=(n, 3)), axis=0) * 1e-2
    prev = rng.normal(size=(n, 3)) * 0.1
    Wy = np.array([[2.0, 0.3, 0.0], [0.3, 1.0, 0.1], [0.0, 0.1, 0.5]])
    Wu, Wd, Wc = np.array([1e-6, 1e-5, 1e-4]), np.array([1e-4, 0.0, 1e-3]), 1e-3
    lq = LQTracking(G, input_weight=Wu, rate_weight=Wd, change_weight=Wc, output_weight=Wy)
    got = lq.solve(x, previous=prev)
    # independent truth: one stacked least-squares problem
    Pa = _lifted(G, n)
    D = np.eye(n * m) - np.eye(n * m, k=-m)
    rows = [
        np.kron(np.eye(n), _sqrtm(Wy)) @ Pa,
        np.kron(np.eye(n), np.diag(np.sqrt(Wu))),
        np.kron(np.eye(n), np.diag(np.sqrt(Wd))) @ D,
        np.sqrt(Wc) * np.eye(n * m),
    ]
    rhs = [
        np.kron(np.eye(n), _sqrtm(Wy)) @ x.ravel(),
        np.zeros(n * m),
        np.zeros(n * m),
        np.sqrt(Wc) * prev.ravel(),
    ]
    ref = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0].reshape(n, m)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-8 * np.abs(ref).max())
    # a record longer than the Riccati transient (stationary gains for most samples): the
    # optimality condition Pa'Wy(Pa u - x) + Wu u + D'Wd D u + Wc (u - p) = 0, lifted
    n = lq.riccati_steps + 200
    x = np.cumsum(rng.normal(size=(n, 3)), axis=0) * 1e-2
    prev = rng.normal(size=(n, 3)) * 0.1
    u = lq.solve(x, previous=prev).ravel()
    Pa = _lifted(G, n)

    def per_sample(W, v):  # the block-diagonal kron(I_n, W) applied to v
        return (v.reshape(n, -1) @ np.atleast_2d(W).T).ravel()

    def diff(v):  # D v, D' v: the lifted first difference with u[-1] = 0
        d = v.reshape(n, m)
        return np.vstack([d[:1], d[1:] - d[:-1]]).ravel()

    def diff_t(v):
        d = v.reshape(n, m)
        return np.vstack([d[:-1] - d[1:], d[-1:]]).ravel()

    rhs = Pa.T @ per_sample(Wy, x.ravel()) + Wc * prev.ravel()
    res = (
        Pa.T @ per_sample(Wy, Pa @ u)
        + per_sample(np.diag(Wu), u)
        + diff_t(per_sample(np.diag(Wd), diff(u)))
        + Wc * u
        - rhs
    )
    assert np.linalg.norm(res) <= 1e-10 * np.linalg.norm(rhs)


def test_lq_tracking_refuses_weights_that_do_not_determine_the_input():
    from pmol.lti import LQTracking

    A, B, C = np.array([[0.5]]), np.array([[1.0]]), np.array([[1.0]])
    G = DiscreteSS(A, B, C, np.zeros((1, 1)), DT, "delay")  # D = 0: y does not see u_t
    with pytest.raises(InputError, match="input_weight"):
        LQTracking(G)
    with pytest.raises(InputError, match="rate_weight"):
        LQTracking(G, input_weight=1.0, rate_weight=-1.0)
    with pytest.raises(InputError, match="output_weight"):
        LQTracking(G, input_weight=1.0, output_weight=[1.0, 2.0])
    lq = LQTracking(G, input_weight=1e-3)
    with pytest.raises(InputError, match="previous"):
        lq.solve(np.zeros((5, 1)), previous=np.zeros((4, 1)))


# -- frequency grid, channel groups, zeros, discretisation ---------------------------------------
def test_frequency_grid_is_log_spaced_and_joins_a_linear_part():
    from pmol.lti import frequency_grid, midpoint_grid

    f = frequency_grid(DT)
    assert f.size == 400 and f[0] == pytest.approx(1e-3) and f[-1] == pytest.approx(49.95)
    np.testing.assert_allclose(np.diff(np.log(f)), np.log(f[1] / f[0]), rtol=1e-9)
    g = frequency_grid(DT, linear_points=2001, highest=1.0)
    assert g[0] == 0.0 and g[-1] == pytest.approx(50.0) and np.all(np.diff(g) > 0)
    assert np.isin(np.linspace(0, 50.0, 2001), g).all() and g.size <= 2401
    mid = midpoint_grid(DT, 4)
    np.testing.assert_allclose(mid, [6.25, 18.75, 31.25, 43.75])
    with pytest.raises(InputError, match="lowest_hz"):
        frequency_grid(DT, lowest_hz=60.0)


def test_channel_groups_and_restrict():
    from pmol.lti import channel_groups, is_decoupled, restrict

    from conftest import COUPLED_B

    seed = VehicleModel.from_table("A", SEED_A, DT).discrete
    coupled = VehicleModel.from_table("C", COUPLED, DT).discrete  # zy and xz: all linked
    yx = VehicleModel.from_table("D", COUPLED_B, DT).discrete  # y setpoint moves x
    assert channel_groups(seed) == [[0], [1], [2]] and is_decoupled(seed)
    assert channel_groups(coupled) == [[0, 1, 2]]
    assert channel_groups(yx) == [[0, 1], [2]]
    assert channel_groups(seed, yx) == [[0, 1], [2]]  # any system links them
    z = np.array([0.3 + 0.4j, -0.8, 1.5j, 2.0])
    for g in channel_groups(yx):
        sub = restrict(yx, g)
        full = yx.evaluate(z)[:, g][:, :, g]
        np.testing.assert_allclose(sub.evaluate(z), full, rtol=1e-12, atol=1e-15)
        assert sub.n_states < yx.n_states


def test_one_step_inverse_zeros_are_the_zoh_zeros_and_judge_minimum_phase():
    from scipy import signal

    from pmol.lti import one_step_inverse

    lag = {"num": [16.0 * 20.0], "den": list(np.polymul([1.0, 2.96, 16.0], [1.0, 20.0]))}
    for table, mp in ((SEED_A, True), ({"x": lag, "y": lag, "z": lag}, False)):
        P = VehicleModel.from_table("P", table, DT).discrete
        osi = one_step_inverse(P)
        numd, _, _ = signal.cont2discrete((table["x"]["num"], table["x"]["den"]), DT, "zoh")
        want = np.roots(np.trim_zeros(np.ravel(numd), "f"))
        # per axis: the ZOH zeros and one at the origin from the advance
        got = np.sort_complex(osi.zeros[np.abs(osi.zeros) > 1e-9])
        np.testing.assert_allclose(got, np.sort_complex(np.tile(want, 3)), rtol=1e-7)
        assert osi.minimum_phase is mp and (osi.unstable.size == 0) is mp
    A, B, C = np.array([[0.5, 0.0], [1.0, 0.0]]), np.array([[1.0], [0.0]]), np.array([[0.0, 1.0]])
    osi = one_step_inverse(DiscreteSS(A, B, C, np.zeros((1, 1)), DT, "two delays"))
    assert osi.system is None and "singular" in osi.reason and not osi.minimum_phase


def test_zoh_is_python_controls_sampling():
    import control

    from pmol.lti import zoh

    num, den = [16.0 * 20.0], np.polymul([1.0, 2.96, 16.0], [1.0, 20.0])
    ss = control.tf2ss(control.tf(num, den))
    P = zoh(ss.A, ss.B, ss.C, ss.D, DT, "lag")
    ref = control.sample_system(control.tf(num, den), DT, "zoh")
    z = np.exp(1j * np.linspace(0.01, 3.1, 9))
    np.testing.assert_allclose(P.evaluate(z)[:, 0, 0], ref(z), rtol=1e-9)


# -- the one zero-phase filter application -------------------------------------------------------
def _rest_rule(x, taps, available):
    """The preview rule written out: sum_i c_i x_e[min(t + i, t + a)], x_e 0 before, held after."""
    N, K = x.shape[0], (len(taps) - 1) // 2
    out = np.zeros_like(x)
    for t in range(N):
        for i, c in zip(range(-K, K + 1), taps, strict=True):
            j = t + i if available is None else min(t + i, t + available)
            if j >= 0:
                out[t] += c * x[min(j, N - 1)]
    return out


@pytest.mark.parametrize("N", [1, 2, 7, 150])
def test_zero_phase_application_batch_stepper_and_edges(N):
    from scipy.ndimage import correlate1d

    from pmol.lti import ZeroPhaseFIR, apply_with_preview

    rng = np.random.default_rng(N)
    x = rng.normal(size=(N, 3))
    for fir in (ZeroPhaseFIR.lowpass(10.0, DT), ZeroPhaseFIR.lowpass(2.0, DT)):  # K 23, 113
        for a in (None, -130, -5, -1, 0, 1, 4, fir.half, fir.half + 7):
            want = _rest_rule(x, fir.taps, a)
            np.testing.assert_allclose(apply_with_preview(x, fir, a), want, atol=1e-13)
            st = fir.stepper(a)
            got = [y for row in x for y in st.push(row.copy())] + st.finish()
            np.testing.assert_allclose(np.array(got), want, atol=1e-13)
            assert st.buffer_sizes()["ring"] <= fir.half + max(abs(a or 0), fir.half) + 1
        for edges, mode in (("mirror", "mirror"), ("hold", "nearest")):
            want = correlate1d(x, fir.taps, axis=0, mode=mode)
            got = apply_with_preview(x, fir, None, edges=edges)
            np.testing.assert_allclose(got, want, atol=1e-13)
    with pytest.raises(InputError, match="edges"):
        apply_with_preview(x, fir, None, edges="wrap")
    with pytest.raises(InputError, match="available"):
        apply_with_preview(x, fir, 3, edges="mirror")


def test_expm_small_and_zoh_against_scipy():
    from scipy import linalg, signal

    from pmol.lti import expm_small, zoh_matrices

    rng = np.random.default_rng(7)
    for scale in (1e-3, 0.3, 4.0, 60.0):  # below and above the scaling threshold
        M = scale * rng.standard_normal((5, 5))
        ref = linalg.expm(M)
        assert np.allclose(expm_small(M), ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())
    A, B = rng.standard_normal((4, 4)), rng.standard_normal((4, 2))
    Ad, Bd = zoh_matrices(A, B, 0.01)
    Ad2, Bd2, *_ = signal.cont2discrete((A, B, np.eye(4), np.zeros((4, 2))), 0.01, "zoh")
    assert np.allclose(Ad, Ad2, atol=1e-14) and np.allclose(Bd, Bd2, atol=1e-15)
