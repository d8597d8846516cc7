"""Gradient, model-free and rho-penalised norm-optimal ILC; input entry; zeros on the circle.

Independent truth: dense lifted matrices (``tests/lifted.py`` from scipy's
transfer-function ZOH, and ``tests/ilc_peer.py`` from powers of ``A``), dense
solves of the normal equations, singular values by LAPACK, and the divergence of
the dense iteration just above the proven step bound.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

import ilc_peer as peer
from pmol.errors import InputError, LearningError
from pmol.ilc import (
    IlcLaw,
    adjoint,
    hinf_norm,
    ilc_convergence,
    lifted_norm,
    run_trials,
    step_bound,
)
from pmol.lti import DiscreteSS, ZeroPhaseFIR
from pmol.models import VehicleModel

from conftest import COUPLED, SEED_A
from lifted import lifted_advanced

DT = 0.01


def coupled() -> VehicleModel:
    return VehicleModel.from_table("C", COUPLED, DT)


def test_adjoint_is_the_lifted_transpose():
    rng = np.random.default_rng(3)
    A = np.diag([0.9, -0.5, 0.3]) + 0.05 * rng.standard_normal((3, 3))
    sys = DiscreteSS(
        A,
        rng.standard_normal((3, 2)),
        rng.standard_normal((4, 3)),
        rng.standard_normal((4, 2)),
        0.1,
    )
    n = 40
    H = sys.markov(n)  # (n, 4, 2)
    T = np.zeros((n, 4, n, 2))
    for t in range(n):
        for s in range(t + 1):
            T[t, :, s, :] = H[t - s]
    T = T.reshape(4 * n, 2 * n)
    e = rng.standard_normal((n, 4))
    np.testing.assert_allclose(adjoint(sys, e).ravel(), T.T @ e.ravel(), rtol=1e-12, atol=1e-12)
    # long records go through the chunked runner
    e = rng.standard_normal((1500, 4))
    x = rng.standard_normal((1500, 2))
    lhs = np.sum(sys.run(x) * e)  # <G x, e> = <x, G' e>
    assert lhs == pytest.approx(np.sum(x * adjoint(sys, e)), rel=1e-10)


def test_gradient_step_equals_the_dense_law_on_a_coupled_loop():
    model = coupled()
    n = 120
    Pa = lifted_advanced(COUPLED, DT, n - 1)
    law = IlcLaw.design("gradient", model, beta=0.3)
    h = np.random.default_rng(1).standard_normal((n, 3))
    np.testing.assert_allclose(law.step(h).ravel(), 0.3 * Pa.T @ h[1:].ravel(), atol=1e-12)
    np.testing.assert_allclose(law.lifted_gain(n), 0.3 * Pa.T, atol=1e-13)


def test_the_step_bound_is_proven_tight_and_refused_above():
    P = peer.discrete("Gu")
    Pa = peer.lifted("Gu", n=peer.N + 1)[1:, :-1]  # z Gu over the 471 reachable samples
    s_lift = np.linalg.norm(Pa, 2)
    hinf = hinf_norm(P)
    # the lifted norm never exceeds the H-infinity norm, and tends to it
    assert s_lift <= hinf * (1 + 1e-9)
    assert s_lift > 0.95 * hinf
    # power iteration: a lower estimate, within 0.1 % after 300 steps (clustered top values)
    est = lifted_norm(P.advanced(), peer.N - 1)
    assert 0.999 * s_lift < est <= s_lift * (1 + 1e-12)
    # on the lifted model the iteration e <- (I - beta Pa Pa') e: stable below 2 / sigma^2,
    # divergent above it
    E = np.eye(Pa.shape[0]) - (2.0 / s_lift**2) * 1.02 * (Pa @ Pa.T)
    assert np.abs(np.linalg.eigvalsh(E)).max() > 1.0
    E = np.eye(Pa.shape[0]) - step_bound(P) * 0.999 * (Pa @ Pa.T)
    assert np.abs(np.linalg.eigvalsh(E)).max() < 1.0
    model = peer.vehicle("Gu")
    bound = step_bound(model.discrete)
    assert bound == pytest.approx(2.0 / hinf**2)
    assert IlcLaw.design("gradient", model).gains["beta"] == pytest.approx(bound / 2)
    with pytest.raises(LearningError, match=r"beta = 700 diverges on the model.*below 2 / "):
        IlcLaw.design("gradient", model, beta=700.0)
    with pytest.raises(InputError):
        IlcLaw.design("gradient", model, beta=-1.0)
    # model-free has no model to refuse a step with: the check reports it before flying
    law = IlcLaw.design("model-free", model, beta=1000.0)
    conv = ilc_convergence(model, law, peer.N)
    assert not conv.monotonic and law.gains["beta"] == 1000.0
    assert IlcLaw.design("model-free", model).gains["beta"] == pytest.approx(bound / 2)


def test_default_gradient_converges_monotonically_on_a_coupled_truth():
    model = coupled()
    r = np.zeros((300, 3))
    r[:, 0] = np.sin(np.linspace(0, 2 * np.pi, 300))
    r[:, 2] = 0.5 * (1 - np.cos(np.linspace(0, 2 * np.pi, 300)))
    res = run_trials(model, model, r, law="gradient", trials=8)
    assert res.convergence.monotonic and not res.warnings
    assert all(b < a for a, b in zip(res.rms_from_t1, res.rms_from_t1[1:], strict=False))
    assert res.rms_from_t1[-1] < 0.5 * res.rms_from_t1[0]


def test_model_free_equals_gradient_with_the_true_adjoint():
    model = VehicleModel.from_table("A", SEED_A, DT)
    num = np.polymul(SEED_A["x"]["num"], [20.0])
    den = np.polymul(SEED_A["x"]["den"], [1.0, 20.0])
    third = {a: {"num": list(num), "den": list(den)} for a in "xyz"}
    truth = VehicleModel.from_table("T", third, DT)
    r = np.zeros((200, 3))
    r[:, 1] = np.linspace(0, 1, 200) ** 2
    mf = run_trials(truth, model, r, law="model-free", alpha=0.5, beta=0.8, trials=4)
    # the same iteration with the truth's lifted transpose, dense
    Pa = lifted_advanced(third, DT, 199)
    u = np.zeros(3 * 199)
    for j in range(4):
        e = r[1:].ravel() - Pa @ (r[:-1].ravel() + u)
        np.testing.assert_allclose(mf.errors[j][1:].ravel(), e, atol=1e-11)
        u = u + 0.8 * Pa.T @ e
    assert mf.probe_flights == 8
    with pytest.raises(InputError, match="rollout"):
        mf.law.update(np.zeros((200, 3)), r)


def test_model_free_noise_enters_as_beta_over_alpha():
    model = VehicleModel.from_table("A", SEED_A, DT)
    r = np.zeros((400, 3))
    law = IlcLaw.design("model-free", model, alpha=2.0, beta=0.5)
    rng = np.random.default_rng(0)
    sigma = 0.01

    def probe(shift):  # the route at rest, only noise: the step is noise alone
        return model.discrete.run(shift) + sigma * rng.standard_normal(shift.shape)

    s = law.update(np.zeros((400, 3)), r, probe)
    expect = np.sqrt(2) * sigma * 0.5 / 2.0
    assert np.std(s) == pytest.approx(expect, rel=0.1)


def test_norm_optimal_rho_equals_the_dense_minimiser():
    model = coupled()
    n = 90
    m = n - 1
    lam, mu, rho = 1e-3, 2e-3, 5e-3
    law = IlcLaw.design("norm-optimal", model, lam=lam, mu=mu, rho=rho)
    rng = np.random.default_rng(5)
    h, s = rng.standard_normal((n, 3)), rng.standard_normal((n, 3))
    Pa = lifted_advanced(COUPLED, DT, m)
    Dm = np.kron(np.eye(m) - np.eye(m, k=-1), np.eye(3))
    u = s[:-1].ravel()
    # argmin |e - Pa du|^2 + lam |du|^2 + mu |D du|^2 + rho |u + du|^2
    lhs = Pa.T @ Pa + (lam + rho) * np.eye(3 * m) + mu * Dm.T @ Dm
    du = np.linalg.solve(lhs, Pa.T @ h[1:].ravel() - rho * u)
    np.testing.assert_allclose(law.step(h, s).ravel(), du, atol=1e-10)
    # the lifted trial map with the leak: u' = (I - R - L Pa) u + L d
    L, R = law.lifted_gain(n), law.lifted_leak(n)
    np.testing.assert_allclose(L @ h[1:].ravel() - R @ u, du, atol=1e-10)
    conv = ilc_convergence(model, law, n)
    assert conv.space == "shift" and conv.monotonic


def test_rho_leaves_a_bounded_error_and_resists_noise():
    """rho trades the last error for a bounded shift: measured over 10 noisy trials."""
    gu = peer.vehicle("Gu")
    truth = (peer.vehicle("Gr", True), peer.vehicle("Gu", True))
    r = peer.reference3()
    out = {}
    for rho in (0.0, 1e-3):
        res = run_trials(
            truth,
            gu,
            r,
            entry="input",
            law="norm-optimal",
            lam=1e-4,
            rho=rho,
            trials=10,
            noise_std=0.01,
            rng=np.random.default_rng(0),
        )
        out[rho] = (peer.error_norm(res.errors[-1]), np.abs(res.next_shift).max())
    assert out[1e-3][1] < out[0.0][1]  # the penalised shift is smaller ...
    assert out[1e-3][0] > out[0.0][0]  # ... and the leak leaves more error


def test_inverse_of_gu_uses_the_finite_trial_inverse_and_says_so():
    law = IlcLaw.design("inverse", peer.vehicle("Gu"), gamma=0.5)
    assert "at z = 1" in law.notes[0] and "finite-trial" in law.notes[0]
    # the lifted inverse: Pa L = gamma I on the reachable samples
    n = 200
    Pa = peer.lifted("Gu", n=n + 1)[1:, :-1]
    L = law.lifted_gain(n, [0])
    np.testing.assert_allclose(Pa[: n - 1, : n - 1] @ L, 0.5 * np.eye(n - 1), atol=1e-8)


def _gu_with_lag() -> VehicleModel:
    """Gu with a lag 30 / (s + 30): a zero at z = 1 and a sampling zero outside."""
    A, B, C, D = peer.closed_loops()["Gu"]
    la, lb, lc, ld = signal.tf2ss([30.0], [1.0, 30.0])
    Aa = np.block([[A, B @ lc], [np.zeros((1, A.shape[0])), la]])
    Ba = np.vstack([np.zeros((A.shape[0], 1)), lb])
    Ca = np.hstack([C, np.zeros((1, 1))])
    I3 = np.eye(3)
    cont = (np.kron(I3, Aa), np.kron(I3, Ba), np.kron(I3, Ca), np.zeros((3, 3)))
    return VehicleModel("GuLag", None, peer.TS, continuous=cont)


def test_refusals_name_the_zeros_and_what_to_use():
    m = _gu_with_lag()
    with pytest.raises(LearningError) as exc:
        IlcLaw.design("inverse", m)
    msg = str(exc.value)
    assert "outside the unit circle" in msg and "noncausal_inverse=True" in msg
    assert "'norm-optimal'" in msg and "non-minimum" not in msg
    with pytest.raises(LearningError) as exc:
        IlcLaw.design("inverse", m, noncausal_inverse=True)
    msg = str(exc.value)
    assert "[1, 1, 1] on it" in msg and "noncausal_inverse=True was given" in msg
    assert "or noncausal_inverse=True" not in msg


def test_describe_with_a_q_without_cutoff_runs():
    model = VehicleModel.from_table("A", SEED_A, DT)
    q = ZeroPhaseFIR(np.array([0.25, 0.5, 0.25]), cutoff_hz=None)
    r = np.zeros((100, 3))
    r[:, 0] = np.linspace(0, 1, 100)
    res = run_trials(model, model, r, law="p", q=q, trials=2)
    assert "3 taps" in res.law.describe()


def test_entry_input_needs_a_two_argument_flight():
    gu = peer.vehicle("Gu")
    with pytest.raises(InputError, match="entry"):
        run_trials(gu, gu, peer.reference3(), law="p", trials=1, entry="plant")
    with pytest.raises(InputError, match="fly"):
        run_trials(3.0, gu, peer.reference3(), law="p", trials=1, entry="input")


@pytest.mark.parametrize(
    "law, gains",
    [("gradient", {}), ("model-free", {"alpha": 0.5}), ("norm-optimal", {"rho": 1e-4})],
)
def test_scenario_iterations_take_the_new_laws(law, gains):
    from pmol.scenario import parse_scenario, run_scenario

    from conftest import SEED_B

    data = {
        "name": "laws",
        "dt": 0.01,
        "reference": {
            "waypoints": [[0, 0, 0], [1, 0, 0], [1, 1, 0.5]],
            "shape": "minjerk",
            "segment_time": 1.2,
            "final_hold": 0.5,
        },
        "vehicles": {"A": SEED_A, "B": SEED_B},
        "target": {"vehicle": "B"},
        "sources": [{"vehicle": "A", "start": [3, 0, 0], "lead": 1, "weight": 1.0}],
        "learning": {"law": "exact"},
        "truth": {"seed": 0},
        "iterations": {"trials": 3, "law": law, "start": "zero", "gains": gains},
    }
    res = run_scenario(parse_scenario(data))
    rms = res.metrics()["trials"]["rms_error_m"]
    assert rms[-1] < 0.9 * rms[0]
    bad = dict(data, iterations={"trials": 1, "law": law, "gains": {"kp": 1.0}})
    with pytest.raises(InputError, match="iterations.gains"):
        parse_scenario(bad)


def _tf_table(which: str, jl: float) -> dict:
    A, B, C, D = peer.closed_loops(jl)[which]
    num, den = signal.ss2tf(A, B, C, D)
    num = np.trim_zeros(np.where(np.abs(num[0]) < 1e-9, 0.0, num[0]), "f")
    e = {"num": num.tolist(), "den": den.tolist()}
    return {"x": e, "y": e, "z": e}


def test_scenario_entry_input_learns_at_the_plant_input():
    from pmol.scenario import parse_scenario, run_scenario

    data = {
        "name": "input",
        "dt": peer.TS,
        "reference": {
            "waypoints": [[0, 0, 0], [1, 0, 0], [1, 1, 0.5]],
            "shape": "minjerk",
            "segment_time": 2.0,
            "final_hold": 1.0,
        },
        "vehicles": {"A": SEED_A, "T": _tf_table("Gr", 1.0)},
        "target": {"vehicle": "T"},
        "sources": [{"vehicle": "A", "start": [3, 0, 0], "lead": 1, "weight": 1.0}],
        "learning": {"law": "exact"},
        "truth": {"seed": 0, "vehicles": {"T": _tf_table("Gr", 1.5)}},
        "iterations": {
            "trials": 4,
            "law": "norm-optimal",
            "start": "zero",
            "entry": "input",
            "gains": {"lam": 1e-4, "rho": 1e-5},
            "input_loop": _tf_table("Gu", 1.0),
            "input_truth": _tf_table("Gu", 1.5),
        },
    }
    res = run_scenario(parse_scenario(data))
    rms = res.metrics()["trials"]["rms_error_m"]
    assert all(b < a for a, b in zip(rms, rms[1:], strict=False))
    # the same trials through run_trials with the fixture's state-space loops
    r = res.trials.route
    truth = (peer.vehicle("Gr", True), peer.vehicle("Gu", True))
    ref = run_trials(
        truth,
        peer.vehicle("Gu"),
        r,
        entry="input",
        law="norm-optimal",
        lam=1e-4,
        rho=1e-5,
        trials=5,
    )
    np.testing.assert_allclose(res.trials.rms, ref.rms, rtol=1e-6)
    assert np.all(res.target.shift == 0)  # the setpoint was not shifted
    bad = {**data, "iterations": {**data["iterations"], "start": "transfer"}}
    with pytest.raises(InputError, match="iterations.start"):
        parse_scenario(bad)
    bad = {**data, "iterations": {**data["iterations"], "entry": "setpoint"}}
    with pytest.raises(InputError, match="iterations.input_loop"):
        parse_scenario(bad)


@pytest.mark.parametrize("zeta", [0.3, 0.01, 0.001])
def test_hinf_norm_finds_a_sharp_resonance(zeta):
    """Against a 400,000-point grid and the analytic continuous peak (ZOH at 100 Hz)."""
    wn = 2 * np.pi * 3.1
    m = VehicleModel.from_table(
        "R", {a: {"num": [wn**2], "den": [1.0, 2 * zeta * wn, wn**2]} for a in "xyz"}, DT
    )
    f = np.linspace(0, 0.5 / DT, 400_001)
    num, den, _ = signal.cont2discrete(([wn**2], [1.0, 2 * zeta * wn, wn**2]), DT, "zoh")
    _, h = signal.freqz(np.ravel(num), den, worN=f, fs=1 / DT)
    grid = np.abs(h).max()
    got = hinf_norm(m.discrete)
    assert got >= grid * (1 - 1e-9)
    assert got <= grid * (1 + 1e-4)  # the grid is within 1e-4 of the peak


def test_frequency_condition_with_rho_is_the_shift_map_lam_over_p2_lam_rho():
    """SISO per axis, no Q: the shift map's gain is ``lam / (|P|^2 + lam + rho)``.

    Without the leak the condition read ``(lam + rho) / (|P|^2 + lam + rho)``.
    """
    from pmol.ilc import ilc_convergence
    from pmol.lti import frequency_grid
    from pmol.models import VehicleModel

    from conftest import SEED_B

    model = VehicleModel.from_table("B", SEED_B, 0.01)
    lam, rho = 1e-2, 0.5
    law = IlcLaw.design("norm-optimal", model, lam=lam, rho=rho)
    conv = ilc_convergence(model, law, 200)
    f = frequency_grid(0.01, linear_points=2001, highest=1.0)
    p2 = np.abs(model.discrete.freqresp(f)[:, 0, 0]) ** 2
    expected = float(np.max(lam / (p2 + lam + rho)))
    assert conv.hinf == pytest.approx(expected, rel=1e-9)
    assert conv.hinf < float(np.max((lam + rho) / (p2 + lam + rho)))
