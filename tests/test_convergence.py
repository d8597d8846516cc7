"""The seed's convergence quantity against an independent transfer-function computation."""

from __future__ import annotations

import control
import numpy as np

from pmol.lti import ZeroPhaseFIR, frequency_grid
from pmol.models import VehicleModel
from pmol.transfer import convergence_check, design_term

from conftest import SEED_A, SEED_B

DT = 0.01


def _tf(table):
    e = table["x"]
    return control.sample_system(control.tf(e["num"], e["den"]), DT, "zoh")


def test_seed_law_quantity_equals_the_seed_formula_for_diagonal_loops():
    A = VehicleModel.from_table("A", SEED_A, DT)
    B = VehicleModel.from_table("B", SEED_B, DT)
    lam = np.array([2.0, 0.5, 0.5])
    q = ZeroPhaseFIR.lowpass(8.0, DT)
    filt = design_term("seed", B, A, lam, weight=1.0, q=q)
    rep = convergence_check([filt], [A])
    f = frequency_grid(DT)
    z = np.exp(2j * np.pi * f * DT)
    P, Pk = _tf(SEED_B)(z), _tf(SEED_A)(z)
    G, Gk = P / (1 - P), Pk / (1 - Pk)
    alpha = q.response(f, DT)
    L = alpha / P  # L_k = -alpha F^-1 = alpha P^-1
    F_k = -Pk
    per_axis = [np.abs(1 / lam[i] * (Gk / G) * (alpha + F_k * L)) for i in range(3)]
    want = np.max(per_axis, axis=0)
    np.testing.assert_allclose(rep.sigma, want, rtol=1e-7)
    assert np.isclose(rep.value, want.max(), rtol=1e-7)
    assert rep.holds == (want.max() < 1)


def test_exact_law_quantity_vanishes_with_exact_models_and_two_sources_stack():
    A = VehicleModel.from_table("A", SEED_A, DT)
    B = VehicleModel.from_table("B", SEED_B, DT)
    f1 = design_term("exact", B, A, [2.0, 0.5, 0.5], weight=0.5)
    f2 = design_term("exact", B, B, [1.0, 1.0, 1.0], weight=0.5)
    rep = convergence_check([f1, f2], [A, B])
    assert rep.value < 1e-9 and rep.holds
    s1 = design_term("seed", B, A, [2.0, 0.5, 0.5], weight=0.5)
    s2 = design_term("seed", B, A, [1.0, 1.0, 1.0], weight=0.5)
    one, two = convergence_check([s1], [A]), convergence_check([s1, s2], [A, A])
    # stacking terms side by side can only raise sigma_max: [E1, E2] >= E1
    assert np.all(two.sigma >= one.sigma - 1e-12)
    assert np.isclose(two.per_source[0], one.value)


def test_robust_quantity_bounds_every_perturbed_source_model():
    from pmol.models import UncertaintyWeight

    A = VehicleModel.from_table("A", SEED_A, DT)
    B = VehicleModel.from_table("B", SEED_B, DT)
    unc = {"kind": "multiplicative", "bound": 0.3, "above_hz": 2.0}
    w = UncertaintyWeight.parse(unc)
    rng = np.random.default_rng(3)
    for law in ("exact", "seed"):
        filt = design_term(law, B, A, [2.0, 0.5, 0.5], weight=1.0)
        rep = convergence_check([filt], [A], uncertainty=unc)
        f = rep.f_hz
        H, S = filt.frequency_maps(f)
        Pk = A.discrete.freqresp(f)
        worst = np.zeros(f.size)
        for _ in range(200):
            # a perturbation Delta with |Delta| <= 1 at every frequency (complex, full 3 x 3)
            D = rng.normal(size=(f.size, 3, 3)) + 1j * rng.normal(size=(f.size, 3, 3))
            D /= np.linalg.svd(D, compute_uv=False)[:, :1, None]
            true = (np.eye(3) + w.magnitude(f)[:, None, None] * D) @ Pk
            E = S - H @ true
            worst = np.maximum(worst, np.linalg.svd(E, compute_uv=False)[:, 0])
        assert np.all(worst <= rep.robust_sigma * (1 + 1e-9))
        assert rep.holds == (rep.value < 1) and rep.nominal_value <= rep.value
        # the bound is not loose by much: the sampled worst case comes within 20 % of it
        assert worst.max() > 0.8 * rep.value


def test_the_weight_s_high_pass_is_its_magnitude_at_the_prewarped_frequency():
    """``UncertaintyWeight.high_pass``: the bilinear transform maps ``f`` to the analog
    ``tan(pi f dt) / (pi dt)``, where the discrete gain equals ``magnitude`` (analytic)."""
    from scipy.signal import freqz

    from pmol.models import UncertaintyWeight

    w, dt = UncertaintyWeight(0.3, 3.0), 0.01
    b, a = w.high_pass(dt)
    assert a[0] == 1.0 and b.shape == a.shape == (2,)
    f = np.array([0.1, 1.0, 3.0, 10.0, 40.0])
    _, h = freqz(b, a, worN=f, fs=1.0 / dt)
    f_analog = np.tan(np.pi * f * dt) / (np.pi * dt)
    np.testing.assert_allclose(np.abs(h), w.magnitude(f_analog), rtol=1e-12)
