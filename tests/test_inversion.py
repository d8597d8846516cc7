"""Model inversion (pmol.inverse) against independent lifted computations.

The truth is built from the continuous transfer-function entries through scipy's
ZOH discretisation (``tests/lifted.py`` style, no pmol state space): lifted
Toeplitz matrices of ``z P`` from Markov parameters, solved by least squares, and
transfer functions evaluated from the discrete polynomials.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import signal

from pmol.errors import InputError, LearningError, ModelError
from pmol.inverse import METHODS, Inverse, make_inverse
from pmol.lti import DiscreteSS, block_diag
from pmol.models import VehicleModel
from pmol.references import Route

from conftest import COUPLED
from lifted import entries_of, markov

DT = 0.01


def second(wn: float, zeta: float) -> dict:
    return {"num": [wn**2], "den": [1.0, 2 * zeta * wn, wn**2]}


def third(wn: float, zeta: float, p: float) -> dict:
    """``wn^2 p / ((s^2 + 2 zeta wn s + wn^2)(s + p))``: an attitude lag at ``p`` rad/s."""
    return {"num": [wn**2 * p], "den": list(np.polymul([1.0, 2 * zeta * wn, wn**2], [1.0, p]))}


MP = {a: second(4.0, 0.37) for a in "xyz"}  # 16 / (s^2 + 2.96 s + 16)
NMP = {"x": third(4.0, 0.37, 10.0), "y": third(4.0, 0.37, 20.0), "z": third(4.0, 0.37, 30.0)}
NMP20 = {a: third(4.0, 0.37, 20.0) for a in "xyz"}
NMP_COUPLED = {
    "x": third(5.0, 0.5, 10.0),
    "y": third(4.0, 0.37, 20.0),
    "z": third(6.0, 0.6, 30.0),
    "coupling": {  # z setpoint moves y, x setpoint moves z (zero DC gain, through the lag)
        "zy": {"num": [2.0, 0.0], "den": list(np.polymul([1, 6, 9], [1, 20]))},
        "xz": {"num": [-1.5, 0.0], "den": list(np.polymul([1, 5, 6], [1, 20]))},
    },
}
TABLES = {"mp": MP, "mp-coupled": COUPLED, "nmp": NMP, "nmp20": NMP20, "nmp-coupled": NMP_COUPLED}
BOX = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.5], [0, 0, 1]]


def model(key: str) -> DiscreteSS:
    return VehicleModel.from_table(key, TABLES[key], DT).discrete


def route(seg: float = 0.6, hold: float = 0.4, points=BOX) -> np.ndarray:
    return Route(points, "minjerk", seg, hold).sample(DT).deviation()


# -- independent lifted truth ----------------------------------------------------------------
def lifted_adv(key: str, n: int) -> np.ndarray:
    """``z P`` lifted over ``n`` samples: block ``[t, s] = H[t - s + 1]``."""
    H = markov(TABLES[key], DT, n + 1)[1:]
    L = np.zeros((3 * n, 3 * n))
    for k in range(n):
        for t in range(k, n):
            L[3 * t : 3 * t + 3, 3 * (t - k) : 3 * (t - k) + 3] = H[k]
    return L


def fly(key: str, u: np.ndarray) -> np.ndarray:
    """``P u`` (deviations) by the lifted convolution with the Markov parameters."""
    n = u.shape[0]
    H = markov(TABLES[key], DT, n)
    y = np.zeros_like(u)
    for k in range(1, n):
        y[k:] += u[: n - k] @ H[k].T
    return y


def adv(w: np.ndarray) -> np.ndarray:
    """``x[t] = w[t + 1]``, the last sample held."""
    return np.vstack([w[1:], w[-1:]])


def desired(key: str, r: np.ndarray) -> np.ndarray:
    """``w = (I - P) r``: the error a shift has to remove."""
    return r - fly(key, r)


def tf_eval(key: str, f_hz: np.ndarray) -> np.ndarray:
    """``z P(z)`` at ``z = exp(j 2 pi f dt)`` from the ZOH transfer-function polynomials."""
    z = np.exp(2j * np.pi * f_hz * DT)
    out = np.zeros((f_hz.size, 3, 3), dtype=complex)
    for (i, j), (num, den) in entries_of(TABLES[key]).items():
        numd, dend, _ = signal.cont2discrete((num, den), DT, method="zoh")
        out[:, i, j] = z * np.polyval(np.ravel(numd), z) / np.polyval(dend, z)
    return out


def zoh_zeros(entry: dict) -> np.ndarray:
    numd, _, _ = signal.cont2discrete((entry["num"], entry["den"]), DT, method="zoh")
    return np.roots(np.trim_zeros(np.ravel(numd), "f"))


def rel_rms(e: np.ndarray, ref: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e[1:] ** 2)) / np.sqrt(np.mean(ref[1:] ** 2)))


# -- causal ----------------------------------------------------------------------------------
@pytest.mark.parametrize("key", ["mp", "mp-coupled"])
def test_causal_inverse_equals_lifted_solve_on_minimum_phase_loops(key):
    rng = np.random.default_rng(1)
    x = adv(desired(key, route())) + 1e-3 * rng.normal(size=(route().shape[0], 3))
    n = x.shape[0]
    ref = np.linalg.solve(lifted_adv(key, n), x.ravel()).reshape(n, 3)
    inv = make_inverse(model(key), "causal")
    assert inv.method == "causal" and inv.preview_needed == 0
    got = inv.apply(x, 0)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * np.abs(ref).max())
    np.testing.assert_allclose(inv.apply(x, None), got, rtol=0, atol=1e-12 * np.abs(ref).max())
    assert make_inverse(model(key), "auto").method == "causal"


def test_causal_refuses_non_minimum_phase_and_names_the_zeros():
    zeta = [z for z in zoh_zeros(NMP["y"]) if abs(z) > 1][0]  # about -3.53
    with pytest.raises(LearningError, match="non-minimum phase") as exc:
        make_inverse(model("nmp"), "causal")
    assert f"{zeta.real:.6g}" in str(exc.value)


# -- stable --------------------------------------------------------------------------------------
def preactuated_lifted_inverse(key: str, x: np.ndarray, pre: int = 30, post: int = 30):
    """The bounded exact inverse by lifted least squares, with room before and after.

    The record is padded with ``pre`` samples at rest before it and ``post`` held
    samples after; the first two input samples are free (their equations dropped),
    so the minimum-norm solution of ``zP u = x`` may pre-actuate instead of
    diverging. Independent of any state-space split.
    """
    n = x.shape[0]
    L = pre + n + post
    xe = np.vstack([np.zeros((pre, 3)), x, np.repeat(x[-1:], post, axis=0)])
    A = lifted_adv(key, L)[6:]
    u = np.linalg.lstsq(A, xe[2:].ravel(), rcond=None)[0].reshape(L, 3)
    return u[pre : pre + n]


@pytest.mark.parametrize("key", ["nmp", "nmp-coupled"])
def test_stable_inverse_equals_lifted_exact_inverse(key):
    x = adv(desired(key, route(seg=0.5, hold=0.3, points=BOX[:3])))
    ref = preactuated_lifted_inverse(key, x)
    inv = make_inverse(model(key), "stable")
    got = inv.apply(x, None)
    scale = np.abs(ref).max()
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * scale)
    # ample finite preview: the same to the truncation bound
    a = inv.preview_needed + 15
    np.testing.assert_allclose(inv.apply(x, a), got, rtol=0, atol=1e-9 * scale)


def test_stable_frequency_response_inverts_the_advanced_loop():
    f = np.linspace(0.0, 49.9, 40)
    inv = make_inverse(model("nmp-coupled"), "stable")
    prod = inv.frequency_response(f) @ tf_eval("nmp-coupled", f)
    np.testing.assert_allclose(prod, np.broadcast_to(np.eye(3), prod.shape), atol=1e-8)


def test_stable_truncation_error_decays_like_the_unstable_zero():
    key = "nmp"
    zetas = [next(z for z in zoh_zeros(NMP[a]) if abs(z) > 1) for a in "xyz"]
    inv = make_inverse(model(key), "stable", tol=1e-6)
    x = adv(desired(key, route()))
    exact = inv.apply(x, None)
    leads = np.arange(6, 15)
    err = np.array([np.abs(inv.apply(x, int(a)) - exact).max(axis=0) for a in leads])
    for i, zeta in enumerate(zetas):  # per axis: |du| ~ |zeta|^-a
        slope = np.polyfit(leads, np.log(err[:, i]), 1)[0]
        assert slope == pytest.approx(-np.log(abs(zeta)), rel=0.02)
    # the estimate bounds the error: |du| <= e(a) |F(1)| max |x[t+k] - x[t+a]|
    slowest = min(abs(z) for z in zetas)
    est = np.array([inv.truncation_error(int(a)) for a in leads])
    dc = np.linalg.norm(inv.frequency_response([0.0])[0])
    assert np.all(err.max(axis=1) <= est * dc * 2 * np.abs(x).max())
    need = inv.preview_needed
    assert inv.truncation_error(need) <= 1e-6 < inv.truncation_error(need - 1)
    assert inv.describe()["error_decay_per_sample"] == pytest.approx(1 / slowest, rel=1e-9)
    # one zero for all axes: the estimate decays exactly like it
    zeta = next(z for z in zoh_zeros(NMP20["x"]) if abs(z) > 1)
    one = make_inverse(model("nmp20"), "stable")
    ratios = [one.truncation_error(a + 1) / one.truncation_error(a) for a in range(0, 20)]
    np.testing.assert_allclose(ratios, 1 / abs(zeta), rtol=1e-7)


# -- norm-optimal ----------------------------------------------------------------------------
def lifted_adv_axis(key: str, i: int, n: int) -> np.ndarray:
    """``z P_ii`` lifted over ``n`` samples (a diagonal loop decouples per axis)."""
    h = markov(TABLES[key], DT, n + 1)[1:, i, i]
    L = np.zeros((n, n))
    for k in range(n):
        L[np.arange(k, n), np.arange(0, n - k)] = h[k]
    return L


def regularised_lstsq(Pa, x, w_s, w_d, m):
    """``argmin |x - Pa u|^2 + w_s |u|^2 + w_d |D u|^2`` = ``(Pa'Pa + w_s I + w_d D'D)^-1 Pa' x``.

    Solved as the stacked least-squares problem (better conditioned than the
    normal equations); ``D`` is the lifted first difference with ``u[-1] = 0``, ``m``
    channels per sample.
    """
    n = Pa.shape[1]
    D = np.eye(n) - np.eye(n, k=-m)
    A = np.vstack([Pa, np.sqrt(w_s) * np.eye(n), np.sqrt(w_d) * D])
    b = np.concatenate([x.ravel(), np.zeros(2 * n)])
    return np.linalg.lstsq(A, b, rcond=None)[0]


def lifted_norm_optimal(key, x, w_s, w_d):
    n = x.shape[0]
    if "coupling" in TABLES[key]:
        return regularised_lstsq(lifted_adv(key, n), x, w_s, w_d, 3).reshape(n, 3)
    cols = [regularised_lstsq(lifted_adv_axis(key, i, n), x[:, i], w_s, w_d, 1) for i in range(3)]
    return np.stack(cols, axis=1)


@pytest.mark.parametrize(
    "key,weights,seg",
    [
        ("mp", (1e-8, 0.0), 0.4),
        ("nmp", (1e-8, 0.0), 0.4),
        ("nmp", (1e-4, 1e-3), 0.4),
        ("nmp", (0.0, 1e-5), 0.4),
        ("nmp", (1e-4, 1e-3), 0.02),  # a record shorter than the Riccati transient
        ("nmp-coupled", (1e-8, 0.0), 0.25),
        ("nmp-coupled", (1e-4, 1e-3), 0.25),
    ],
)
def test_norm_optimal_equals_lifted_solution(key, weights, seg):
    rng = np.random.default_rng(2)
    r = route(seg=seg, hold=seg)
    x = adv(desired(key, r)) + 1e-4 * rng.normal(size=r.shape)
    inv = make_inverse(model(key), "norm-optimal", weights=weights)
    if key == "nmp" and seg > 0.1:
        assert inv.lq.riccati_steps < x.shape[0]  # the stationary part is exercised
    got = inv.apply(x, None)
    ref = lifted_norm_optimal(key, x, *weights)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-8 * np.abs(ref).max())


@pytest.mark.parametrize("a", [-1, 0, 4])
def test_norm_optimal_receding_window_is_the_lifted_problem_at_each_sample(a):
    """At ``t``: past shift fixed, ``x`` held beyond ``t + a``, a long horizon ``H``."""
    key, (w_s, w_d) = "nmp", (1e-6, 1e-5)
    x = adv(desired(key, route(seg=0.3, hold=0.2, points=BOX[:3])))
    n = x.shape[0]
    inv = make_inverse(model(key), "norm-optimal", weights=(w_s, w_d))
    u = inv.apply(x, a)
    H = 150  # long enough: the finite-horizon answer has converged to 1e-11
    for i in range(3):  # diagonal loop: one lifted problem per axis
        Pa = lifted_adv_axis(key, i, n + H)
        for t in (0, 31, n - 3):
            idx = np.minimum(np.arange(t, t + H), min(t + a, n - 1))
            target = np.where(idx >= 0, x[np.maximum(idx, 0), i], 0.0)
            rhs = target - Pa[t : t + H, :t] @ u[:t, i]
            D = np.eye(H) - np.eye(H, k=-1)
            prev = np.zeros(H)
            prev[0] = u[t - 1, i] if t else 0.0
            M = np.vstack([Pa[t : t + H, t : t + H], np.sqrt(w_s) * np.eye(H), np.sqrt(w_d) * D])
            b = np.concatenate([rhs, np.zeros(H), np.sqrt(w_d) * prev])
            sol = np.linalg.lstsq(M, b, rcond=None)[0]
            assert u[t, i] == pytest.approx(sol[0], abs=1e-7 * np.abs(u).max())


def test_norm_optimal_frequency_response_is_the_regularised_inverse():
    w_s, w_d = 1e-6, 1e-4
    f = np.linspace(0.0, 49.9, 30)
    Pa = tf_eval("nmp-coupled", f)
    inv = make_inverse(model("nmp-coupled"), "norm-optimal", weights=(w_s, w_d))
    z = np.exp(2j * np.pi * f * DT)
    w = w_s + w_d * np.abs(1 - 1 / z) ** 2
    PaH = np.conj(np.transpose(Pa, (0, 2, 1)))
    ref = np.linalg.solve(PaH @ Pa + w[:, None, None] * np.eye(3), PaH)
    got = inv.frequency_response(f)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-7 * np.abs(ref).max())


@pytest.mark.parametrize(
    "key,method,available",
    [
        ("mp", "causal", -2),
        ("nmp-coupled", "stable", None),
        ("nmp-coupled", "stable", 3),
        ("nmp-coupled", "stable", -2),
        ("nmp", "zpetc", 0),
        ("nmp", "zpetc", None),
        ("nmp-coupled", "norm-optimal", None),
        ("nmp-coupled", "norm-optimal", 2),
        ("nmp-coupled", "norm-optimal", -1),
        ("nmp-coupled", "norm-optimal", 60),  # more taps than the direct product: FFT
    ],
)
def test_frequency_response_is_the_steady_state_of_apply(key, method, available):
    """A sinusoid through ``apply`` (with the preview rule) against ``frequency_response``."""
    f, n = 3.7, 3500
    t = np.arange(n)
    phase = np.array([0.0, 1.0, 2.5])
    x = np.cos(2 * np.pi * f * DT * t[:, None] + phase)
    inv = make_inverse(model(key), method)
    u = inv.apply(x, available)
    H = inv.frequency_response([f], available)[0]
    ref = np.real(np.exp(2j * np.pi * f * DT * t[:, None]) * (H @ np.exp(1j * phase)))
    mid = slice(2500, 3000)  # away from the start (the MP zero at -0.99 is slow) and the end
    np.testing.assert_allclose(u[mid], ref[mid], rtol=0, atol=1e-8 * np.abs(ref).max())


# -- ZPETC ------------------------------------------------------------------------------------
def tomizuka_zpetc(entry: dict, x: np.ndarray) -> np.ndarray:
    """ZPETC from the ZOH polynomials with lfilter (SISO), x already advanced by one."""
    numd, den, _ = signal.cont2discrete((entry["num"], entry["den"]), DT, method="zoh")
    b = np.trim_zeros(np.ravel(numd), "f")  # B(z^-1) of z P
    zeros = np.roots(b)
    bu = np.real(np.poly(zeros[np.abs(zeros) > 1]))  # 1 + beta_1 z^-1 + ...
    bs = b[0] * np.real(np.poly(zeros[np.abs(zeros) <= 1]))
    s = bu.size - 1
    n = x.size
    # x at rest before the record, held after it; y from t = -s on, since y[-1] sees x[0]
    xe = np.concatenate([np.zeros(s), x, np.repeat(x[-1], s)])
    # B_u*(q^-1) x[t + s] = sum_k beta_k x[t + k]
    y = sum(bu[k] * xe[k : k + n + s] for k in range(s + 1)) / bu.sum() ** 2
    return signal.lfilter(den, bs, y)[s:]


def test_zpetc_equals_tomizukas_formula_and_has_zero_phase():
    key = "nmp"
    x = adv(desired(key, route()))
    inv = make_inverse(model(key), "zpetc")
    assert inv.preview_needed == 1  # one unstable zero per axis
    got = inv.apply(x, None)
    for i, a in enumerate("xyz"):
        ref = tomizuka_zpetc(NMP[a], x[:, i])
        np.testing.assert_allclose(got[:, i], ref, rtol=0, atol=1e-9 * np.abs(ref).max())
    np.testing.assert_allclose(inv.apply(x, 1), got, rtol=0, atol=1e-12 * np.abs(got).max())
    f = np.linspace(0.0, 49.9, 25)
    comp = tf_eval(key, f) @ inv.frequency_response(f)
    diag = np.diagonal(comp, axis1=1, axis2=2)
    np.testing.assert_allclose(diag.imag, 0.0, atol=1e-9)  # zero phase
    np.testing.assert_allclose(diag[0].real, 1.0, atol=1e-9)  # unit DC gain
    for i, a in enumerate("xyz"):
        zu = [z for z in zoh_zeros(NMP[a]) if abs(z) > 1][0].real
        zz = np.exp(-2j * np.pi * f * DT)
        np.testing.assert_allclose(
            diag[:, i].real, np.abs(1 - zu * zz) ** 2 / (1 - zu) ** 2, rtol=1e-8
        )


def test_zpetc_refuses_coupled_loops():
    with pytest.raises(LearningError, match="coupled"):
        make_inverse(model("nmp-coupled"), "zpetc")


# -- tracking ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "key,method,available,weights",
    [
        ("mp", "causal", 0, None),
        ("nmp", "stable", None, None),
        ("nmp", "stable", 40, None),
        ("nmp", "norm-optimal", None, (1e-10, 0.0)),
        ("nmp", "norm-optimal", 40, (1e-10, 0.0)),
        ("nmp-coupled", "stable", 40, None),
        ("nmp-coupled", "norm-optimal", None, (1e-10, 0.0)),
    ],
)
def test_tracking_error_below_a_thousandth_of_no_learning(key, method, available, weights):
    r = route(seg=1.0, hold=0.8)
    w = desired(key, r)  # no-learning error
    kw = {} if weights is None else {"weights": weights}
    u = make_inverse(model(key), method, **kw).apply(adv(w), available)
    e = w - fly(key, u)
    assert rel_rms(e, w) < 1e-3


# -- the preview rule ----------------------------------------------------------------------
@pytest.mark.parametrize(
    "key,method",
    [
        ("mp", "causal"),
        ("nmp", "stable"),
        ("nmp", "zpetc"),
        ("nmp", "norm-optimal"),
        ("nmp-coupled", "stable"),
    ],
)
@pytest.mark.parametrize("available", [-3, -1, 0, 2, 9, 60])
def test_output_ignores_samples_beyond_the_preview(key, method, available):
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.normal(size=(160, 3)), axis=0) * 1e-2
    inv = make_inverse(model(key), method)
    u = inv.apply(x, available)
    for t0 in (20, 90):
        x2 = x.copy()
        x2[t0 + available + 1 :] += rng.normal(size=x2[t0 + available + 1 :].shape)
        u2 = inv.apply(x2, available)
        scale = np.abs(u).max()
        np.testing.assert_allclose(u2[: t0 + 1], u[: t0 + 1], rtol=0, atol=1e-12 * scale)
        assert np.abs(u2[t0 + 1 :] - u[t0 + 1 :]).max() > 1e-6 * scale  # later ones do change


def test_late_data_are_held_at_the_last_available_sample():
    """``available = -d``: the output is the operator applied to the record held at t - d."""
    inv = make_inverse(model("nmp"), "stable")
    rng = np.random.default_rng(4)
    x = np.cumsum(rng.normal(size=(80, 3)), axis=0) * 1e-2
    d = 3
    u = inv.apply(x, -d)
    for t in (d, 40, 79):
        held = x.copy()
        held[t - d + 1 :] = x[t - d]
        np.testing.assert_allclose(
            u[t], inv.apply(held, None)[t], rtol=0, atol=1e-10 * np.abs(u).max()
        )
    np.testing.assert_array_equal(u[:d], 0.0)  # nothing known yet: at rest


# -- auto and boundedness -----------------------------------------------------------------------
def test_auto_is_bounded_for_every_lead_and_picks_the_right_inverse():
    P = model("nmp")
    x = adv(desired("nmp", route(hold=2.0)))  # settled at the end: no kink where it is held
    for lead in range(0, 51):
        a = lead - 1
        inv = make_inverse(P, "auto", preview=a)
        u = inv.apply(x, a)
        assert np.all(np.isfinite(u)) and np.abs(u).max() < 20 * np.abs(x).max()
        assert inv.method == "norm-optimal"  # the more accurate one at every preview
        assert inv.chosen_by == "auto" and inv.describe()["notes"]
    assert make_inverse(P, "auto").method == "norm-optimal"
    assert make_inverse(model("mp"), "auto", preview=0).method == "causal"


@pytest.mark.parametrize("method", [m for m in METHODS if m != "causal"])
def test_white_noise_gives_bounded_output_within_the_l1_gain(method):
    P = model("nmp")
    inv = make_inverse(P, method)
    assert isinstance(inv, Inverse)
    rng = np.random.default_rng(6)
    x = rng.normal(size=(3000, 3))
    for a in (None, -2, 0, 5, 100):
        u = inv.apply(x, a)
        assert np.all(np.isfinite(u))
        if method in ("stable", "zpetc"):
            c, g, _ = inv.operator.l1_parts()
            assert np.abs(u).max() <= (c.sum() + g.sum()) * np.abs(x).max()


def unit_circle_zero_loop() -> DiscreteSS:
    """Diagonal ``P = 0.2 (z + 1) / ((z - 0.5)(z - 0.2))`` per axis: a zero at -1."""
    num, den = [0.2, 0.2], np.polymul([1, -0.5], [1, -0.2])  # DC gain 1
    A, B, C, D = signal.tf2ss(num, den)
    axis = DiscreteSS(A, B, C, D, DT, "axis")
    return block_diag([axis] * 3, "P_circle")


def test_zero_on_the_unit_circle_is_refused_and_auto_stays_bounded():
    P = unit_circle_zero_loop()
    for method in ("stable", "zpetc", "causal"):
        with pytest.raises(LearningError, match="unit circle"):
            make_inverse(P, method)
    inv = make_inverse(P, "auto", preview=10, weights=(1e-4, 0.0))
    assert inv.method == "norm-optimal"
    x = np.ones((200, 3))
    u = inv.apply(x, 10)
    assert np.all(np.isfinite(u)) and np.abs(u).max() < 1e5


def test_higher_relative_degree_needs_norm_optimal():
    A, B, C, D = signal.tf2ss([0.5], np.polymul([1, -0.5], [1, 0.0]))  # 0.5 / (z (z - 0.5))
    P = block_diag([DiscreteSS(A, B, C, D, DT, "axis")] * 3, "P_delay")
    with pytest.raises(LearningError, match="CB"):
        make_inverse(P, "stable")
    inv = make_inverse(P, "auto")
    assert inv.method == "norm-optimal"
    assert np.all(np.isfinite(inv.apply(np.ones((50, 3)), None)))


# -- reports, errors, speed ---------------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
def test_describe_is_json_and_states_the_preview(method):
    key = "mp" if method == "causal" else "nmp"
    inv = make_inverse(model(key), method, preview=3)
    d = json.loads(json.dumps(inv.describe()))
    assert d["method"] == inv.method and d["preview_needed"] == inv.preview_needed
    assert d["preview"] == 3 and d["truncation_error"] >= 0
    assert inv.frequency_response([0.0, 1.0]).shape == (2, 3, 3)


def test_bad_arguments_are_named():
    P = model("nmp")
    with pytest.raises(InputError, match="method"):
        make_inverse(P, "magic")
    with pytest.raises(InputError, match="weights"):
        make_inverse(P, "norm-optimal", weights=(0.0, 0.0))
    with pytest.raises(InputError, match="weights"):
        make_inverse(P, "norm-optimal", weights=(-1.0, 0.0))
    with pytest.raises(InputError, match="tol"):
        make_inverse(P, tol=0.0)
    with pytest.raises(InputError, match="preview"):
        make_inverse(P, preview=1.5)
    with pytest.raises(InputError, match="P"):
        make_inverse("not a system")
    with pytest.raises(ModelError, match="strictly proper"):
        make_inverse(P.advanced())
    inv = make_inverse(P, "stable")
    with pytest.raises(InputError, match="available"):
        inv.apply(np.zeros((5, 3)), "3")
    with pytest.raises(InputError, match=r"x: expected an array of shape \(N, 3\)"):
        inv.apply(np.zeros((5, 2)), None)
    with pytest.raises(InputError, match="finite"):
        inv.apply(np.full((5, 3), np.nan), None)
    assert inv.apply(np.zeros((0, 3)), None).shape == (0, 3)


def _zoh_advanced(entry: dict):
    """``x -> (z P) x`` of one axis by ``lfilter`` on the ZOH polynomials (independent of pmol)."""
    numd, den, _ = signal.cont2discrete((entry["num"], entry["den"]), DT, method="zoh")
    num = np.ravel(numd)
    return lambda v: signal.lfilter(num, den, np.append(v, 0.0))[1:]


def test_a_ten_minute_flight_is_inverted_exactly_by_recursions():
    """60 000 samples: each inverse solves its problem, in memory linear in N.

    (Time is measured by ``benchmarks/bench_inversion.py``, not here.) The truth is
    ``lfilter`` on the ZOH polynomials: the stable inverse reproduces ``x`` through
    ``z P`` once the transient of the pre-actuation it cannot do has died out; the
    norm-optimal one satisfies its normal equations. The traced peak memory stays
    below 2 kB per sample (a lifted N x N matrix would need 29 GB).
    """
    import tracemalloc

    P = model("nmp")
    rng = np.random.default_rng(7)
    N = 60_000
    x = np.cumsum(rng.normal(size=(N, 3)), axis=0) * 1e-3
    w_s, w_d = 1e-6, 1e-5
    for method, kw in (("stable", {}), ("norm-optimal", {"weights": (w_s, w_d)})):
        inv = make_inverse(P, method, **kw)
        tracemalloc.start()
        u = inv.apply(x, None)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert np.all(np.isfinite(u)) and peak < 2_000 * N
        for i, a in enumerate("xyz"):
            Pa = _zoh_advanced(NMP[a])
            if method == "stable":
                r = Pa(u[:, i]) - x[:, i]
                assert np.abs(r[3000:]).max() < 1e-10 * np.abs(x[:, i]).max()
                continue

            def DTD(v):
                d = v - np.append(0.0, v[:-1])
                return d - np.append(d[1:], 0.0)

            def PaT(v, Pa=Pa):  # Toeplitz: Pa' = J Pa J
                return Pa(v[::-1])[::-1]

            rhs = PaT(x[:, i])
            res = PaT(Pa(u[:, i])) + w_s * u[:, i] + w_d * DTD(u[:, i]) - rhs
            assert np.linalg.norm(res) <= 1e-10 * np.linalg.norm(rhs)


# -- sample by sample --------------------------------------------------------------------------
STEP_CASES = [
    ("mp", "causal"),
    ("mp-coupled", "causal"),
    ("nmp", "stable"),
    ("nmp-coupled", "stable"),
    ("nmp", "zpetc"),
    ("nmp", "norm-optimal"),
    ("nmp-coupled", "norm-optimal"),
]


@pytest.mark.parametrize("key,method", STEP_CASES)
@pytest.mark.parametrize("available", [None, -3, -1, 0, 1, 5, 60])
def test_stepper_equals_apply(key, method, available):
    """``stepper(a)``: push the record sample by sample, then ``finish``: ``apply(x, a)``."""
    rng = np.random.default_rng(8)
    x = np.cumsum(rng.normal(size=(240, 3)), axis=0) * 1e-2
    inv = make_inverse(model(key), method, weights=(1e-6, 1e-5))
    want = inv.apply(x, available)
    st = inv.stepper(available)
    got = []
    for t, row in enumerate(x):
        out = st.push(row.copy())
        got.extend(out)
        if available is not None:
            # out as soon as its preview is in (at most `available`), never ahead of the input
            assert st.lookahead <= max(available, 0)
            assert len(got) == max(0, t + 1 - st.lookahead)
    got.extend(st.finish())
    got = np.array(got)
    assert got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-10 * max(1.0, np.abs(want).max()))
    sizes = st.buffer_sizes()
    if available is None:
        assert sizes == {"record": 0}  # handed over at finish
    else:
        assert max(sizes.values()) <= max(abs(available), st.lookahead) + 1


def test_norm_optimal_stepper_costs_the_preview_not_the_record():
    """One sample of the receding law: one product with a (m, m (a' + 1)) matrix and a model step.

    The sizes are fixed by the preview ``a`` (``a' = min(a, taps)``), the same for a
    record of 100 or 10 000 samples.
    """
    inv = make_inverse(model("nmp"), "norm-optimal")
    for a in (0, 3, 12):
        sizes = []
        for n in (100, 10_000):
            st = inv.stepper(a)
            for row in np.ones((n, 3)):
                st.push(row)
            sizes.append(st.buffer_sizes())
            assert st.matrix.shape == (3, 3 * (a + 1))
        assert sizes[0] == sizes[1] == {"ring": a + 1}
