"""Identification on known closed loops: every failure of issue 7 on simulated flights.

Truth is independent of pmol: python-control simulates the known continuous
transfer functions (``sample_system`` ZOH + ``forced_response``), each path on
its own, from rest, long before the record starts ("mid-flight"); 2 mm white
measurement noise.
"""

from __future__ import annotations

import control
import numpy as np
import pytest

from pmol.errors import ModelError
from pmol.identification import design_excitation, identify

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

DT = 0.01
NOISE = 0.002
# the known loop: poles -12, -3.6 +- 4.8j, DC gain 1
D3 = np.convolve([1.0, 7.2, 36.0], [1.0, 12.0])
LOOP = ([D3[-1]], D3)
COUPLING_ZY = ([0.5, 0.0], [1.0, 3.0, 4.0])  # transient z setpoint -> y position
F_CHECK = np.geomspace(0.05, 3.0, 200)  # Hz


def simulate(entries, u, rng, noise=NOISE):
    """``entries``: {(out, in): (num, den)} continuous, each path simulated on its own."""
    y = np.zeros_like(u)
    t = np.arange(u.shape[0]) * DT
    for (i, j), (num, den) in entries.items():
        sysd = control.sample_system(control.tf(num, den), DT, method="zoh")
        y[:, i] += control.forced_response(sysd, T=t, U=u[:, j]).outputs
    return y + noise * rng.standard_normal(y.shape)


def response(num, den, f=F_CHECK):
    s = 2j * np.pi * f
    return np.polyval(num, s) / np.polyval(den, s)


def pole_error(found, true):
    found, true = np.asarray(found, complex), np.asarray(true, complex)
    assert found.size == true.size
    return max(np.min(np.abs(found - p)) / abs(p) for p in true)


@pytest.fixture(scope="module")
def coupled_midflight():
    """All three axes excited independently; the record starts 30 s into the flight."""
    rng = np.random.default_rng(3)
    ex = design_excitation(
        DT, 90.0, band_hz=(0.05, 3.0), amplitude=0.5, max_speed=2.0, max_accel=15.0, rng=rng
    )
    truth = {(0, 0): LOOP, (1, 1): LOOP, (2, 2): LOOP, (1, 2): COUPLING_ZY}
    y = simulate(truth, ex.route, rng)
    cut = int(round(30.0 / DT))
    u, y = ex.route[cut:], y[cut:]
    return u, y, identify(u, y, DT, source="mid-flight")


def test_record_cut_mid_flight_starts_away_from_rest(coupled_midflight):
    u, y, _ = coupled_midflight
    assert np.max(np.abs(u[0] - y[0])) > 0.05  # the setpoint is not where the vehicle is


def test_each_path_within_10_percent_and_the_coupling_within_003(coupled_midflight):
    _, _, model = coupled_midflight
    G = response(*LOOP)
    for ax in "xyz":
        m = model.axes[ax]
        err = np.abs(response(m.num, m.den) - G) / np.abs(G)
        assert err.max() < 0.10, (ax, err.max(), m.poles)
        assert m.dc_gain == 1.0 and m.fit > 95.0
        assert np.all(m.damping > 0.5), m.poles  # no spurious near-undamped pair
    c = model.axes["y"].coupling["z"]
    assert np.abs(response(c.num, c.den) - response(*COUPLING_ZY)).max() < 0.03
    assert c.dc_gain == 0.0
    assert pole_error(c.poles, np.roots(COUPLING_ZY[1])) < 0.1  # its own poles


def test_no_coupling_is_kept_that_the_truth_lacks(coupled_midflight):
    _, _, model = coupled_midflight
    kept = {c.name for m in model.axes.values() for c in m.coupling.values()}
    assert kept == {"zy"}
    for name in ("yx", "zx", "xy", "xz", "yz"):
        why = model.axes[name[1]].dropped[name[0]]
        assert why.startswith(("not significant", "does not improve", "too small")), why


def test_offset_from_the_setpoint_at_t0_gives_unbiased_poles():
    """Issue 7: the first setpoint 0.44 m away from the position biased the poles
    (-22.8, -3.33 +- 4.6j with a fitted offset of -0.42 m); the initial state is now
    estimated."""
    rng = np.random.default_rng(0)
    ex = design_excitation(
        DT, 60.0, band_hz=(0.1, 3.0), amplitude=0.5, max_speed=2.0, max_accel=15.0, axes="x"
    )
    u = ex.route.copy()
    u[:, 0] += 0.44  # at rest at 0, the record's setpoint starts 0.44 m away
    y = simulate({(0, 0): LOOP}, u, rng)
    assert u[0, 0] - y[0, 0] == pytest.approx(0.44, abs=0.01)
    m = identify(u, y, DT, axes="x", coupling=False).axes["x"]
    assert m.order == 3
    assert pole_error(m.poles, np.roots(D3)) < 0.05, m.poles
    assert abs(m.offsets[0]) < 0.01  # the transient is not taken for an offset


def test_a_resonance_is_refused_unless_allowed():
    """Damping 0.12: refused by default; kept with a loud warning on request."""
    rng = np.random.default_rng(1)
    wn, zeta = 5.0, 0.12
    res = ([wn**2], [1.0, 2 * zeta * wn, wn**2])
    ex = design_excitation(DT, 40.0, band_hz=(0.1, 3.0), amplitude=0.3, axes="xy")
    y = simulate({(0, 0): LOOP, (1, 1): res}, ex.route, rng)
    model = identify(ex.route, y, DT, axes="xy", coupling=False)
    assert model.status["x"].identified
    assert not model.status["y"].identified
    assert "damping" in model.status["y"].reason and "allow_resonance" in model.status["y"].reason
    kept = identify(ex.route, y, DT, axes="y", coupling=False, allow_resonance=True)
    m = kept.axes["y"]
    assert m.damping.min() == pytest.approx(zeta, abs=0.02)
    assert any("damping" in w for w in m.warnings) and "WARNING" in kept.summary()
    assert "# WARNING y: resonance" in kept.to_toml("v")


def test_dc_gain_is_one_unless_freed():
    """A loop with DC gain 1.10 (no integral action): 1 by default, 1.10 and a warning
    with ``free_dc``."""
    rng = np.random.default_rng(2)
    truth = {(0, 0): ([1.1 * 16.0], [1.0, 4.8, 16.0])}
    ex = design_excitation(DT, 40.0, band_hz=(0.1, 3.0), amplitude=0.5, axes="x")
    y = simulate(truth, ex.route, rng)
    assert identify(ex.route, y, DT, axes="x", coupling=False).axes["x"].dc_gain == 1.0
    m = identify(ex.route, y, DT, axes="x", coupling=False, free_dc=True).axes["x"]
    assert m.dc_gain == pytest.approx(1.10, abs=0.01)
    assert any("DC gain 1.10" in w for w in m.warnings)


def test_unexcited_axis_is_reported_and_the_others_identified():
    rng = np.random.default_rng(6)
    ex = design_excitation(DT, 30.0, band_hz=(0.1, 3.0), amplitude=0.5, axes="xz")
    truth = {(0, 0): LOOP, (1, 1): LOOP, (2, 2): LOOP}
    y = simulate(truth, ex.route, rng)
    model = identify(ex.route, y, DT, coupling=False, fallback=False)
    assert set(model.axes) == {"x", "z"}
    assert model.not_identified["y"].startswith("no excitation")
    assert "y: NOT identified: no excitation" in model.summary()
    text = model.to_toml("v")
    assert "# axis y NOT identified: no excitation" in text
    table = tomllib.loads(text)["vehicles"]["v"]
    assert "y" not in table and table["identification"]["y"]["status"] == "not identified"


def test_landing_is_left_out():
    """Issue 7: a window including the landing gave a fit of -61 %. Here z flies a
    multisine, then is commanded 1 m below the ground and sits on it for 10 s."""
    rng = np.random.default_rng(7)
    ex = design_excitation(DT, 40.0, band_hz=(0.1, 2.0), amplitude=0.4, axes="z")
    hover = 2.0
    n_land = int(10.0 / DT)
    u = np.vstack([ex.route, np.zeros((n_land, 3))])
    u[:, 2] += hover
    k_land = ex.route.shape[0]
    descent = np.linspace(hover, -1.0, 300)  # 3 s ramp to 1 m below the ground
    u[k_land : k_land + 300, 2] = descent
    u[k_land + 300 :, 2] = -1.0
    y = simulate({(2, 2): LOOP}, u - [0, 0, hover], rng) + [0, 0, hover]
    y[:, 2] = np.maximum(y[:, 2], 0.0)  # the ground
    model = identify(u, y, DT, axes="z", coupling=False)
    m = model.axes["z"]
    assert m.fit > 90.0
    assert m.segments[-1][1] < (k_land + 300) * DT  # the ground contact is out
    assert pole_error(m.poles, np.roots(D3)) < 0.15
    # with the whole record as one segment the model is refused, as it should be ...
    kw = dict(axes="z", coupling=False, segments=None, min_fit=80.0)
    with pytest.raises(ModelError):
        identify(u, y, DT, fallback=False, **kw)
    # ... and with the fallback the answer is an assumption, flagged, not a model
    whole = identify(u, y, DT, **kw)
    assert whole.axes == {} and whole.not_identified["z"]
    assert whole.assumed["z"].source == "delay model"


def test_error_fit_is_what_the_true_loop_explains_of_the_tracking_error():
    """``error_fit``: noise-free it is ~100 %; with noise, the truth's own error fit.

    The expected value is computed from the truth alone: ``1 - ||n|| / ||e + n - mean||``
    with ``e`` the true loop's error and ``n`` the measurement noise, over the record.
    """
    rng = np.random.default_rng(11)
    ex = design_excitation(
        DT, 60.0, band_hz=(0.05, 3.0), amplitude=0.5, max_speed=2.0, max_accel=15.0, rng=rng
    )
    u = ex.route
    truth = {(0, 0): LOOP, (1, 1): LOOP, (2, 2): LOOP}
    clean = simulate(truth, u, rng, noise=0.0)
    m = identify(u, clean, DT, source="clean").axes["x"]
    assert m.error_fit > 99.0
    noise = 0.02  # 2 cm: a noticeable share of the loop's ~5-10 cm tracking error
    n = noise * rng.standard_normal(clean.shape)
    e = u[:, 0] - clean[:, 0] - n[:, 0]
    expected = 100 * (1 - np.linalg.norm(n[:, 0]) / np.linalg.norm(e - e.mean()))
    m = identify(u, clean + n, DT, source="noisy").axes["x"]
    assert expected < 90.0  # the case is one where the noise matters
    assert m.error_fit == pytest.approx(expected, abs=4.0), (m.error_fit, expected)
    assert m.error_fit < m.fit  # a position fit flatters the model
