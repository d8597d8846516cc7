"""Trial-to-trial ILC: updates and convergence conditions against lifted truth, and trials.

Independent truth: lifted (Toeplitz) matrices built from scipy's transfer-function
ZOH discretisation (``tests/lifted.py``), the zero-phase filter lifted by hand,
dense solves of the norm-optimal normal equations, and the normal-equation
residual evaluated with ``scipy.signal.lfilter``. Nominal loop: the seed's
training vehicle (2nd order, wn = 4 rad/s, zeta = 0.37); truth: the same loop
with an extra pole at 20 rad/s (3rd order, DC gain 1).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from pmol.errors import InputError, LearningError
from pmol.ilc import IlcLaw, NormOptimalSolver, ilc_convergence, run_trials
from pmol.lti import ZeroPhaseFIR
from pmol.models import UncertaintyWeight, VehicleModel
from pmol.references import Route
from pmol.signals import rms_error

from conftest import COUPLED, SEED_A
from lifted import lifted_advanced

DT = 0.01
BOX = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.5], [0, 0, 1]]
W_EXAMPLE = {"kind": "multiplicative", "bound": 0.3, "above_hz": 2.0}


def third_order(table: dict, pole: float = 20.0) -> dict:
    """``table`` with an extra pole at ``pole`` rad/s in every axis (DC gain kept)."""
    out = {}
    for ax in "xyz":
        num, den = table[ax]["num"], table[ax]["den"]
        out[ax] = {
            "num": list(np.convolve(num, [pole])),
            "den": list(np.convolve(den, [1.0, pole])),
        }
    return out


TRUTH = third_order(SEED_A)


@pytest.fixture(scope="module")
def nominal():
    return VehicleModel.from_table("nominal", SEED_A, DT)


@pytest.fixture(scope="module")
def truth():
    return VehicleModel.from_table("truth", TRUTH, DT)


def route(seg: float = 0.6, hold: float = 0.6, shape: str = "minjerk") -> np.ndarray:
    return Route(BOX, shape, seg, hold).sample(DT).deviation()


# -- independent lifted laws ----------------------------------------------------------
def lifted_law(kind: str, table: dict, n: int, **g) -> np.ndarray:
    """``L`` on the ``n - 1`` reachable samples, from scipy's ZOH transfer functions."""
    m = n - 1
    eye = np.eye(m)
    if kind == "p":
        return np.kron(eye, g["kp"] * np.eye(3))
    if kind == "pd":
        kp, kd = g["kp"], g["kd"]
        return np.kron(eye, (kp + kd / DT) * np.eye(3)) - np.kron(
            np.eye(m, k=-1), kd / DT * np.eye(3)
        )
    Pa = lifted_advanced(table, DT, m)
    if kind == "inverse":
        return g.get("gamma", 1.0) * np.linalg.inv(Pa)
    D = np.kron(eye - np.eye(m, k=-1), np.eye(3))
    lhs = Pa.T @ Pa + g["lam"] * np.eye(3 * m) + g.get("mu", 0.0) * D.T @ D
    return np.linalg.solve(lhs, Pa.T)


def lifted_q(taps: np.ndarray, n: int) -> np.ndarray:
    """Zero-phase FIR on ``n`` samples, the record mirrored about its end samples."""
    K = (len(taps) - 1) // 2
    Q = np.zeros((n, n))
    for t in range(n):
        for i, c in zip(range(-K, K + 1), taps, strict=True):
            j = abs(t + i) % (2 * (n - 1))  # mirrored, repeatedly for long filters
            j = 2 * (n - 1) - j if j > n - 1 else j
            Q[t, j] += c
    return Q


def lifted_update(L: np.ndarray, Q: np.ndarray | None, s: np.ndarray, h: np.ndarray):
    u = s[:-1].ravel() + L @ h[1:].ravel()
    if Q is not None:
        u = np.kron(Q, np.eye(3)) @ u
    u = u.reshape(-1, 3)
    return np.vstack([u, u[-1:]])


CASES = [
    ("p", {"kp": 0.7}),
    ("pd", {"kp": 0.5, "kd": 0.02}),
    ("inverse", {"gamma": 0.8}),
    ("norm-optimal", {"lam": 1e-4}),
    ("norm-optimal", {"lam": 1e-3, "mu": 1e-2}),
]


@pytest.mark.parametrize("tab_name", ["seed", "coupled"])
@pytest.mark.parametrize("cutoff", [None, 8.0])
@pytest.mark.parametrize("kind,gains", CASES, ids=[f"{k}-{len(g)}" for k, g in CASES])
def test_update_equals_lifted_update(kind, gains, cutoff, tab_name):
    table = {"seed": SEED_A, "coupled": COUPLED}[tab_name]
    model = VehicleModel.from_table(tab_name, table, DT)
    n = 90  # lifted matrices of 267 x 267
    rng = np.random.default_rng(3)
    h = 0.05 * rng.normal(size=(n, 3))
    s = 0.1 * rng.normal(size=(n, 3))
    law = IlcLaw.design(kind, model, q=cutoff, **gains)
    got = law.update(s, h)
    Q = None if cutoff is None else lifted_q(ZeroPhaseFIR.lowpass(cutoff, DT).taps, n - 1)
    want = lifted_update(lifted_law(kind, table, n, **gains), Q, s, h)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())
    # the law's own lifted operator is the same map
    L = lifted_law(kind, table, n, **gains)
    np.testing.assert_allclose(law.lifted_gain(n), L, rtol=0, atol=1e-9 * np.abs(L).max())


def test_q_hold_edges_hold_the_end_samples(nominal):
    rng = np.random.default_rng(4)
    h, s = rng.normal(size=(120, 3)), rng.normal(size=(120, 3))
    law = IlcLaw.design("p", nominal, kp=0.5, q=4.0, q_edges="hold")
    x = s[:-1] + 0.5 * h[1:]
    K = law.q.half
    padded = np.pad(x, ((K, K), (0, 0)), mode="edge")  # both ends held
    u = np.stack([np.convolve(padded[:, c], law.q.taps, mode="valid") for c in range(3)], 1)
    np.testing.assert_allclose(law.update(s, h), np.vstack([u, u[-1:]]), atol=1e-12)


def test_norm_optimal_riccati_solves_the_normal_equations_on_a_long_trial():
    # N = 60 000 (10 min at 100 Hz): no dense matrix; check the residual of
    # (Pa' Pa + lam I + mu D' D) u = Pa' e with operators applied by scipy.signal.lfilter
    N, lam, mu = 60_000, 1e-4, 1e-3
    model = VehicleModel.from_table("A", SEED_A, DT)
    num, den, _ = signal.cont2discrete((SEED_A["x"]["num"], SEED_A["x"]["den"]), DT, method="zoh")
    num = np.ravel(num)

    def Pa(v):  # (Pa v)[t] = (P v)[t + 1]
        return signal.lfilter(num, den, np.append(v, 0.0))[1:]

    def PaT(v):  # Toeplitz: Pa' = J Pa J
        return Pa(v[::-1])[::-1]

    def DTD(v):
        d = v - np.append(0.0, v[:-1])
        return d - np.append(d[1:], 0.0)

    rng = np.random.default_rng(5)
    e = np.cumsum(rng.normal(size=(N, 3)), axis=0) * 1e-3 + rng.normal(size=(N, 3)) * 2e-3
    solver = NormOptimalSolver(model.discrete.advanced(), N, lam, mu)
    u = solver.solve(e)
    for ax in range(3):
        rhs = PaT(e[:, ax])
        res = PaT(Pa(u[:, ax])) + lam * u[:, ax] + mu * DTD(u[:, ax]) - rhs
        assert np.linalg.norm(res) <= 1e-9 * np.linalg.norm(rhs)


def test_exact_model_inverse_with_gamma_1_zeroes_the_error_after_one_trial(nominal):
    r = route()
    res = run_trials(nominal, nominal, r, trials=3, law="inverse", gamma=1.0)
    scale = np.abs(r).max()
    assert res.rms_from_t1[0] > 0.1  # no learning: a real error
    assert np.abs(res.errors[1][1:]).max() < 1e-9 * scale
    assert np.abs(res.errors[2][1:]).max() < 1e-9 * scale
    conv = res.convergence
    assert conv.spectral_radius < 1e-12 and conv.sigma_max < 1e-9 and conv.hinf < 1e-9
    # a step route: the error at t_0 cannot be changed, every later sample can
    rs = route(shape="step")
    res = run_trials(nominal, nominal, rs, trials=2, law="inverse", check="off")
    assert np.abs(rs[0]).max() > 0.5
    np.testing.assert_allclose(res.errors[1][0], rs[0], atol=1e-12)
    assert np.abs(res.errors[1][1:]).max() < 1e-9 * np.abs(res.shifts[1]).max()


def test_inverse_law_refuses_a_non_minimum_phase_model(truth):
    # the 3rd-order loop has a sampling zero near -3.7: its causal inverse diverges
    with pytest.raises(LearningError, match=r"zeros \[-3\.\d+, -3\.\d+, -3\.\d+\] outside"):
        IlcLaw.design("inverse", truth)
    IlcLaw.design("norm-optimal", truth)  # the lifted law is bounded


def test_noncausal_inverse_on_request_for_a_non_minimum_phase_model(truth):
    law = IlcLaw.design("inverse", truth, noncausal_inverse=True)
    assert not law.causal
    r = route()
    res = run_trials(truth, truth, r, trials=2, law=law, check="off")
    # bounded and nearly exact, except what needs action before t_0 (no pre-actuation)
    assert res.relative()[1] < 1e-3
    n = 60
    conv = ilc_convergence(truth, law, n)
    Pa = lifted_advanced(TRUTH, DT, n - 1)
    L = law.lifted_gain(n)
    M = np.eye(3 * (n - 1)) - Pa @ L
    assert conv.sigma_max == pytest.approx(np.linalg.norm(M, 2), rel=1e-6)
    assert not conv.monotonic  # the lifted map says what noise will do to it


def test_lifted_conditions_against_independent_lifted_maps(nominal, truth):
    n = 80
    for kind, gains, cutoff in [
        ("p", {"kp": 3.0}, None),
        ("inverse", {"gamma": 1.0}, None),
        ("norm-optimal", {"lam": 1e-4}, None),
        ("inverse", {"gamma": 0.5}, 1.0),
    ]:
        conv = ilc_convergence(nominal, kind, n, q=cutoff, gains=gains, plant=truth)
        L = lifted_law(kind, SEED_A, n, **gains)
        Pa = lifted_advanced(TRUTH, DT, n - 1)
        if cutoff is None:
            M = np.eye(3 * (n - 1)) - Pa @ L
            assert conv.space == "error"
        else:
            Q = lifted_q(ZeroPhaseFIR.lowpass(cutoff, DT).taps, n - 1)
            M = np.kron(Q, np.eye(3)) @ (np.eye(3 * (n - 1)) - L @ Pa)
            assert conv.space == "shift"
        sig = np.linalg.norm(M, 2)
        assert conv.sigma_max == pytest.approx(sig, rel=1e-7)
        if conv.lower_triangular:
            # lower-triangular lifted map: the spectral radius is the largest |diagonal|
            assert np.allclose(np.triu(M, 1), 0.0)
            assert conv.spectral_radius == pytest.approx(np.abs(np.diag(M)).max(), rel=1e-12)
        else:
            rho = np.abs(np.linalg.eigvals(M)).max()
            assert conv.spectral_radius == pytest.approx(rho, rel=1e-6, abs=1e-9)


def test_hinf_bound_is_the_long_trial_limit_and_matches_scipy(nominal):
    # P-type, no Q: E is lower-triangular Toeplitz, sigma_max grows with N to the H-inf norm
    sig = [ilc_convergence(nominal, "p", n, gains={"kp": 1.0}).sigma_max for n in (50, 200, 600)]
    conv = ilc_convergence(nominal, "p", 600, gains={"kp": 1.0})
    assert sig[0] < sig[1] < sig[2] <= conv.hinf * (1 + 1e-9)
    assert sig[2] > 0.97 * conv.hinf
    num, den, _ = signal.cont2discrete((SEED_A["x"]["num"], SEED_A["x"]["den"]), DT, "zoh")
    w = 2 * np.pi * conv.peak_hz * DT
    _, Pz = signal.freqz(np.ravel(num), den, worN=[w])
    assert conv.hinf == pytest.approx(abs(1 - np.exp(1j * w) * Pz[0]), rel=1e-9)


def test_uncertainty_weight_and_robust_condition(nominal):
    W = UncertaintyWeight.parse(W_EXAMPLE)
    assert W.magnitude(2.0) == pytest.approx(0.3 * 3 / np.sqrt(10))
    assert W.magnitude(1e4) == pytest.approx(0.3, rel=1e-6)
    assert W.magnitude(0.0) == 0.0
    conv = ilc_convergence(nominal, "p", 100, q=1.0, gains={"kp": 0.5}, uncertainty=W_EXAMPLE)
    # independent evaluation of sup |Q| (|1 - zPL| + |zPL W|) on the report's grid
    num, den, _ = signal.cont2discrete((SEED_A["x"]["num"], SEED_A["x"]["den"]), DT, "zoh")
    w = 2 * np.pi * conv.f_hz * DT
    _, Pz = signal.freqz(np.ravel(num), den, worN=w)
    zPL = 0.5 * np.exp(1j * w) * Pz
    q = np.abs(ZeroPhaseFIR.lowpass(1.0, DT).response(conv.f_hz, DT))
    fc = 2.0 / 3.0
    Wm = 0.3 * (conv.f_hz / fc) / np.sqrt(1 + (conv.f_hz / fc) ** 2)
    assert conv.robust == pytest.approx(np.max(q * (np.abs(1 - zPL) + np.abs(zPL) * Wm)), 1e-9)
    assert conv.robust >= conv.hinf
    with pytest.raises(InputError, match="uncertainty.kind"):
        UncertaintyWeight.parse({"kind": "additive", "bound": 0.3, "above_hz": 2.0})
    with pytest.raises(InputError, match="uncertainty.above_hz"):
        UncertaintyWeight.parse({"bound": 0.3})


@pytest.mark.parametrize("lam", [1e-6, 1e-4, 1e-3])
def test_norm_optimal_converges_monotonically_with_mismatch_and_noise(nominal, truth, lam):
    r = route()
    res = run_trials(
        truth,
        nominal,
        r,
        trials=7,
        law="norm-optimal",
        lam=lam,
        noise_std=0.002,
        rng=np.random.default_rng(11),
        uncertainty=W_EXAMPLE,
        check_samples=150,
    )
    # the designer's check (nominal model + 30 % uncertainty above 2 Hz) holds
    assert res.warnings == ()
    conv = res.convergence
    assert conv.asymptotic and conv.monotonic and conv.robust_holds
    # observed: each trial's true error below the last, within the noise (0.1 x 2 mm)
    steps = np.diff(res.rms_from_t1)
    assert np.all(steps < 0.1 * 0.002), steps
    assert np.all(steps[:4] < 0)
    assert res.relative()[-1] < 0.005  # below 0.5 % of no learning after six updates
    # on the true loop the strict condition fails only by a hair, near Nyquist, where
    # the phase mismatch exceeds 90 degrees and the law barely learns
    on_truth = ilc_convergence(
        nominal, "norm-optimal", r.shape[0], gains={"lam": lam}, plant=truth, max_lifted=150
    )
    assert on_truth.asymptotic
    assert 1.0 < on_truth.sigma_max < 1.0 + 5e-3
    assert on_truth.f_hz[on_truth.gain > 1.0].min() > 40.0


def test_norm_optimal_with_q_is_strictly_monotonic_on_the_truth(nominal, truth):
    # a 5 Hz Q removes the band near Nyquist where the phase mismatch exceeds 90 degrees
    law = IlcLaw.design("norm-optimal", nominal, lam=1e-4, q=5.0)
    conv = ilc_convergence(nominal, law, 301, plant=truth)
    assert conv.monotonic and conv.sigma_max < 1.0 and conv.hinf < 1.0
    # noise-free: the shift's distance to the fixed point shrinks at least by sigma_max
    r = route()
    res = run_trials(truth, nominal, r, trials=60, law=law, check="off")
    u = res.shifts[:, :-1, :].reshape(res.trials, -1)
    d = np.linalg.norm(u[1:-1] - u[-1], axis=1)  # u_60 stands in for the fixed point
    ratios = d[1:10] / d[:9]
    assert np.all(ratios <= conv.sigma_max + 1e-6), ratios


def test_high_gain_p_type_fails_the_monotonic_condition_and_the_error_grows(nominal, truth):
    r = route()
    conv = ilc_convergence(nominal, "p", r.shape[0], gains={"kp": 3.0}, plant=truth)
    # asymptotically stable (|1 - kp CB| < 1) but far from monotonic
    assert conv.asymptotic and not conv.monotonic and not conv.hinf_holds
    assert conv.sigma_max > 3.0
    res = run_trials(
        truth,
        nominal,
        r,
        trials=5,
        law="p",
        kp=3.0,
        noise_std=0.002,
        rng=np.random.default_rng(2),
        uncertainty=W_EXAMPLE,
    )
    assert any("monotonic condition fails" in w for w in res.warnings)
    growth = res.rms_from_t1[1:] / res.rms_from_t1[:-1]
    assert np.all(growth > 2.0), growth
    # noise-free the reachable error obeys ||e_{j+1}|| <= sigma_max ||e_j||
    res = run_trials(truth, nominal, r, trials=4, law="p", kp=3.0, check="off")
    e = np.linalg.norm(res.errors[:, 1:, :].reshape(res.trials, -1), axis=1)
    assert np.all(e[1:] <= conv.sigma_max * e[:-1] * (1 + 1e-9))
    with pytest.raises(LearningError, match="monotonic"):
        run_trials(truth, nominal, r, trials=2, law="p", kp=3.0, check="raise")


def test_unfiltered_inverse_with_model_mismatch_diverges(nominal, truth):
    r = route()
    conv = ilc_convergence(nominal, "inverse", r.shape[0], plant=truth)
    # the true CB is 16 x smaller: 1 - CB_t / CB_n is inside the unit circle, but
    # |1 - zP_t / zP_n| reaches 7.7 at Nyquist: transient growth without end in sight
    assert conv.asymptotic and conv.spectral_radius == pytest.approx(0.9364, abs=1e-4)
    assert not conv.monotonic and conv.hinf > 5.0 and conv.peak_hz > 45.0
    res = run_trials(
        truth,
        nominal,
        r,
        trials=8,
        law="inverse",
        noise_std=0.002,
        rng=np.random.default_rng(3),
        q_from_data=False,  # unfiltered (the Q-filter from the data stops the growth)
    )
    rel = res.relative()
    assert rel[1] < 0.3  # the first update helps ...
    assert rel[-1] > 10 * rel[2] and rel[-1] > 1.0  # ... then the error grows past no learning


def test_run_trials_result_and_transferred_start(nominal, truth):
    r = route()
    s0 = IlcLaw.design("inverse", nominal).update(np.zeros_like(r), r - nominal.discrete.run(r))
    res = run_trials(
        truth,
        nominal,
        r,
        trials=3,
        law="norm-optimal",
        s0=s0,
        baseline=True,
        noise_std=0.002,
        rng=np.random.default_rng(0),
        check_samples=100,
    )
    assert res.rms_from_t1[0] < 0.3 * res.no_learning_rms_from_t1  # transfer helps
    assert res.no_learning_rms == pytest.approx(rms_error(r - truth.discrete.run(r)))
    assert res.rms[0] == pytest.approx(rms_error(res.errors[0]))
    assert res.trials_to(0.05) == 1 and res.trials_to(1e-9) is None
    np.testing.assert_array_equal(res.shifts[0], s0)
    frame = res.to_frame()
    assert list(frame["trial"]) == [0, 1, 2]
    assert {"rms_m", "rms_from_t1_m", "relative_from_t1", "shift_max_m"} <= set(frame)
    fig = res.plot()
    assert fig.axes[0].get_yscale() == "log"
    # a nonlinear or black-box truth: any callable
    res2 = run_trials(
        lambda sp: truth.discrete.run(sp), nominal, r, trials=2, law="p", q=0.3, check="off"
    )
    np.testing.assert_allclose(res2.errors[0], r - truth.discrete.run(r))


def test_run_trials_input_errors(nominal):
    r = route()
    with pytest.raises(InputError, match="law"):
        run_trials(nominal, nominal, r, trials=2, law="pid")
    with pytest.raises(InputError, match="gains of law 'p'"):
        run_trials(nominal, nominal, r, trials=2, law="p", kd=0.1)
    with pytest.raises(InputError, match="route"):
        run_trials(nominal, nominal, r[:, :2], trials=2, law="p")
    with pytest.raises(InputError, match="s0"):
        run_trials(nominal, nominal, r, trials=2, law="p", s0=np.zeros((3, 3)))
    with pytest.raises(InputError, match="rng"):
        run_trials(nominal, nominal, r, trials=2, law="p", noise_std=0.002)
    with pytest.raises(InputError, match="trials"):
        run_trials(nominal, nominal, r, trials=0, law="p")
    with pytest.raises(InputError, match="fly"):
        run_trials(lambda sp: sp[:-1], nominal, r, trials=1, law="p", check="off")
    law = IlcLaw.design("p", nominal)
    with pytest.raises(InputError, match="no q or gains"):
        run_trials(nominal, nominal, r, trials=1, law=law, kp=2.0)
    with pytest.raises(InputError, match="kp"):
        IlcLaw.design("p", nominal, kp=[1.0, 2.0])
    with pytest.raises(InputError, match="lam"):
        IlcLaw.design("norm-optimal", nominal, lam=-1.0)
