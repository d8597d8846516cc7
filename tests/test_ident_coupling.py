"""Couplings against the analytic frequency responses (issue 18, item 5).

The issue's case: a known z -> y coupling ``0.5 s / (s^2 + 3 s + 4)`` beside the direct y
path ``16 / (s^2 + 2.96 s + 16)``, every axis flown with the default multisine (60 s,
0.1-5 Hz, 0.5 m, 2 m/s, 8 m/s^2) and 2 mm white position noise (python-control ZOH,
independent of pmol). Tolerance: the largest absolute error of the identified coupling's
frequency response over the excited band 0.1-5 Hz is at most 0.03 (the issue's bound;
``benchmarks/bench_ident_crazyflie.py`` measures below 0.002). A diagonal plant with the
same noise keeps no coupling at all.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from pmol.identification import design_excitation, identify
from test_ident_known import DT, simulate

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

COUPLING = ([0.5, 0.0], [1.0, 3.0, 4.0])
DIRECT = ([16.0], [1.0, 2.96, 16.0])
BAND = np.geomspace(0.1, 5.0, 300)  # Hz, the excited band


def _response(num, den, f=BAND):
    s = 2j * np.pi * f
    return np.polyval(num, s) / np.polyval(den, s)


def _route(seed):
    rng = np.random.default_rng(seed)
    ex = design_excitation(
        DT, 60.0, band_hz=(0.1, 5.0), amplitude=0.5, max_speed=2.0, max_accel=8.0, rng=rng
    )
    return ex.route, rng


@pytest.mark.parametrize("seed", [0, 1])
def test_the_known_coupling_within_003_with_its_significance(seed):
    u, rng = _route(seed)
    truth = {(0, 0): DIRECT, (1, 1): DIRECT, (2, 2): DIRECT, (1, 2): COUPLING}
    y = simulate(truth, u, rng)
    model = identify(u, y, DT, axes="y")
    m = model.axes["y"]
    assert list(m.coupling) == ["z"]  # the x setpoint moves too: not kept
    c = m.coupling["z"]
    err = np.abs(_response(c.num, c.den) - _response(*COUPLING))
    assert err.max() <= 0.03, err.max()
    assert np.abs(_response(m.num, m.den) - _response(*DIRECT)).max() <= 0.03
    # its significance: the Wald statistic, its p-value, the held-out gain
    dof = 1  # 0.5 s: one free numerator coefficient (DC gain fixed to 0)
    assert c.p_value == pytest.approx(stats.chi2.sf(c.wald_chi2, dof), rel=1e-6, abs=1e-300)
    assert c.p_value < 1e-3 and c.held_out_gain > 0.01
    assert f"Wald chi2 {c.wald_chi2:.3g}" in model.summary()
    info = tomllib.loads(model.to_toml("v"))["vehicles"]["v"]["identification"]["y"]
    kept = info["coupling_zy"]
    assert kept["wald_chi2"] == pytest.approx(c.wald_chi2) and kept["p_value"] == c.p_value
    assert kept["held_out_gain"] == pytest.approx(c.held_out_gain)


def test_a_diagonal_plant_with_noise_keeps_no_coupling():
    u, rng = _route(2)
    y = simulate({(0, 0): DIRECT, (1, 1): DIRECT, (2, 2): DIRECT}, u, rng)
    model = identify(u, y, DT)
    assert set(model.axes) == {"x", "y", "z"}
    for a, m in model.axes.items():
        assert m.coupling == {}, (a, m.coupling)
        assert len(m.dropped) == 2  # both other inputs were tried, each with its reason
