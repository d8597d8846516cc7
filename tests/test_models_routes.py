"""Vehicle models, routes and robust filters against analytic and independent results."""

from __future__ import annotations

import control
import numpy as np
import pytest

from pmol.errors import InputError, ModelError
from pmol.lti import ZeroPhaseFIR, apply_with_preview
from pmol.models import VehicleModel
from pmol.references import Route

from conftest import COUPLED, SEED_A

DT = 0.01


def test_zoh_discretisation_matches_python_control():
    m = VehicleModel.from_table("C", COUPLED, DT)
    z = np.exp(1j * np.linspace(0.01, 3.0, 9))
    G = m.discrete.evaluate(z)
    where = {(0, 0): "x", (1, 1): "y", (2, 2): "z", (1, 2): "zy", (2, 0): "xz"}
    for (i, j), key in where.items():
        e = COUPLED[key] if len(key) == 1 else COUPLED["coupling"][key]
        d = control.sample_system(control.tf(e["num"], e["den"]), DT, "zoh")
        np.testing.assert_allclose(G[:, i, j], d(z), rtol=1e-9)
    # entries that are not given are zero
    np.testing.assert_allclose(G[:, 0, 1], 0, atol=1e-14)
    assert m.is_integrating()
    np.testing.assert_allclose(m.discrete.dcgain(), np.eye(3), atol=1e-12)


def test_seed_training_vehicle_overshoot_is_analytic():
    m = VehicleModel.from_table("A", SEED_A, DT)
    zeta = 0.37
    analytic = 1 + np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2))  # 1.2865...
    assert abs(m.step_peak() - analytic) < 2e-4  # sampled at dt = 0.01 s


def test_from_control_matches_tables_and_the_continuous_response():
    one, two = [1.0], [1.0, 2.96, 16.0]
    tf = control.tf(
        [[[16.0], [0.0], [0.0]], [[0.0], [16.0], [0.0]], [[0.0], [0.0], [16.0]]],
        [[two, one, one], [one, two, one], [one, one, two]],
    )
    a = VehicleModel.from_control("tf", tf, DT)
    b = VehicleModel.from_table("A", SEED_A, DT)
    siso = control.ss(control.tf([16.0], two))
    ss_sys = control.append(siso, siso, siso)
    ss = VehicleModel.from_control("ss", ss_sys, DT)
    u = np.random.default_rng(0).normal(size=(300, 3))
    np.testing.assert_allclose(a.discrete.run(u), b.discrete.run(u), atol=1e-12)
    np.testing.assert_allclose(ss.discrete.run(u), b.discrete.run(u), atol=1e-10)
    f = np.array([0.1, 1.0, 5.0])
    want = 16.0 / ((2j * np.pi * f) ** 2 + 2.96 * 2j * np.pi * f + 16.0)
    np.testing.assert_allclose(b.frequency_response(f)[:, 1, 1], want, rtol=1e-12)
    with pytest.raises(ModelError, match="continuous-time"):
        VehicleModel.from_control("d", control.sample_system(ss_sys, DT), DT)


@pytest.mark.parametrize(
    "entry,match",
    [
        ({"num": [1.0], "den": [1.0, 1.0, -2.0]}, "unstable"),
        ({"num": [1.0, 0.0], "den": [1.0, 1.0]}, "biproper"),
        ({"num": [1.0], "den": [0.0, 1.0]}, "leading coefficient"),
        ({"num": "x", "den": [1.0, 1.0]}, "list of numbers"),
        ({"num": [1.0]}, r"vehicles\.V\.y\.den"),
        ({"num": [1.0], "den": [1.0, 1.0], "gain": 2}, r"y\.gain: expected one of the keys"),
    ],
)
def test_bad_models_name_vehicle_and_axis(entry, match):
    table = {**SEED_A, "y": entry}
    with pytest.raises((InputError, ModelError), match=match) as info:
        VehicleModel.from_table("V", table, DT)
    assert "vehicles.V.y" in str(info.value)


def test_route_samples_follow_the_documented_formula():
    wp = [[0, 0, 0], [2, 0, 0], [2, 4, 1]]
    w = np.asarray(wp, float)
    blends = (
        ("step", lambda t: 1.0),
        ("linear", lambda t: t),
        ("minjerk", lambda t: 10 * t**3 - 15 * t**4 + 6 * t**5),
    )
    for shape, b in blends:
        ref = Route(wp, shape, 1.0, 0.5).sample(0.1)
        assert ref.samples == round(2.5 / 0.1) + 1
        for i, t in enumerate(ref.t):
            j = min(int(np.floor(t + 1e-9)), 2)
            want = w[2] if j >= 2 else w[j] + b(t - j) * (w[j + 1] - w[j])
            np.testing.assert_allclose(ref.positions[i], want, atol=1e-12)
    ref = Route(wp, "minjerk", 1.0, 0.5).sample(0.1)
    moved = ref.transformed([2.0, 0.5, -1.0], [4.0, 0.0, 1.0])
    np.testing.assert_allclose(moved.positions, [4, 0, 1] + (ref.positions - w[0]) * [2, 0.5, -1])
    with pytest.raises(InputError, match="reference.waypoints"):
        Route([[0, 0, 0]], "minjerk", 1.0, 0.5)
    with pytest.raises(InputError, match="reference.shape"):
        Route(wp, "cubic", 1.0, 0.5)


def test_zero_phase_lowpass_has_unit_dc_zero_phase_and_attenuates():
    q = ZeroPhaseFIR.lowpass(5.0, DT)
    np.testing.assert_allclose(q.taps, q.taps[::-1])
    r = q.response([0.0, 2.5, 5.0, 10.0], DT)
    assert abs(r[0] - 1) < 1e-12 and abs(r[1] - 1) < 0.01 and abs(r[2] - 0.5) < 0.01
    assert abs(r[3]) < 0.01  # better than -40 dB one octave above the cutoff
    t = np.arange(2000) * DT
    x = np.sin(2 * np.pi * 1.0 * t)[:, None]
    y = apply_with_preview(x, q, None)
    mid = slice(q.half, -q.half)
    np.testing.assert_allclose(y[mid], x[mid] * q.response([1.0], DT)[0], atol=1e-10)  # no lag
    with pytest.raises(InputError, match="cutoff_hz"):
        ZeroPhaseFIR.lowpass(60.0, DT)
