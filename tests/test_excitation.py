"""Tests of pmol.identification: limits, rest at the ends, spectrum in the band."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pmol.cli import main
from pmol.errors import InputError
from pmol.identification import design_excitation


def _diffs(x, dt):
    """Independent finite differences (not the module's helper)."""
    v = (x[1:] - x[:-1]) / dt
    a = (x[2:] - 2 * x[1:-1] + x[:-2]) / dt**2
    return v, a


def _check_limits(ex, amplitude, max_speed, max_accel):
    x = ex.route
    v, a = _diffs(x, ex.dt)
    assert np.abs(x).max() <= amplitude * (1 + 1e-9)
    assert np.linalg.norm(v, axis=1).max() <= max_speed * (1 + 1e-9)
    assert np.linalg.norm(a, axis=1).max() <= max_accel * (1 + 1e-9)
    # starts and ends at rest at zero: position, speed and acceleration
    for end in (0, -1):
        assert np.all(x[end] == 0.0)
    assert np.abs(v[0]).max() < 1e-9 and np.abs(v[-1]).max() < 1e-9
    assert np.abs(a[0]).max() < 1e-9 and np.abs(a[-1]).max() < 1e-9


def _band_fraction(x, dt, band):
    X = np.abs(np.fft.rfft(x - x.mean(axis=0), axis=0)) ** 2
    f = np.fft.rfftfreq(x.shape[0], dt)
    inside = (f >= band[0]) & (f <= band[1])
    return X[inside].sum(axis=0) / X.sum(axis=0), X, f


@pytest.mark.parametrize("phases", ["schroeder", "random"])
def test_multisine_limits_rest_and_band(phases):
    band = (0.1, 5.0)
    ex = design_excitation(
        0.01,
        60.0,
        band_hz=band,
        amplitude=0.5,
        max_speed=2.0,
        max_accel=4.0,
        rng=np.random.default_rng(3),
        phases=phases,
    )
    assert ex.route.shape == (6001, 3) and ex.t[-1] == pytest.approx(60.0)
    _check_limits(ex, 0.5, 2.0, 4.0)
    # one limit is active (the route is scaled up to it, not left tiny)
    v, a = _diffs(ex.route, ex.dt)
    ratios = [
        np.abs(ex.route).max() / 0.5,
        np.linalg.norm(v, axis=1).max() / 2.0,
        np.linalg.norm(a, axis=1).max() / 4.0,
    ]
    assert max(ratios) == pytest.approx(1.0, abs=1e-6)
    frac, X, f = _band_fraction(ex.route, ex.dt, band)
    assert np.all(frac > 0.95), frac
    # each axis has its own lines: its power sits on its lines, not on the others'
    for j in range(3):
        for k in range(3):
            if j != k:
                assert not set(ex.frequencies_hz[j]).intersection(ex.frequencies_hz[k])
    assert all(g.size >= 10 for g in ex.frequencies_hz)
    assert np.all((ex.crest_factor > 1.0) & (ex.crest_factor < 5.0))


def test_multisine_cross_spectrum_is_separated():
    ex = design_excitation(0.02, 40.0, band_hz=(0.2, 3.0), rng=np.random.default_rng(0))
    n_rest = round(1.0 / ex.dt)
    x = ex.route[n_rest : ex.route.shape[0] - n_rest]  # the active part: T = 38 s
    X = np.fft.rfft(x, axis=0)
    f = np.fft.rfftfreq(x.shape[0], ex.dt)
    for j in range(3):
        idx = np.searchsorted(f, ex.frequencies_hz[j] - 1e-9)
        own = np.sum(np.abs(X[idx, j]) ** 2)
        for k in range(3):
            if k != j:  # the other axes have (almost) nothing on j's lines
                assert np.sum(np.abs(X[idx, k]) ** 2) < 0.05 * own


def test_prbs_limits_and_band():
    band = (0.1, 2.0)
    ex = design_excitation(
        0.01,
        60.0,
        kind="prbs",
        band_hz=band,
        amplitude=0.5,
        max_speed=2.0,
        max_accel=4.0,
        rng=np.random.default_rng(1),
    )
    _check_limits(ex, 0.5, 2.0, 4.0)
    frac, _, _ = _band_fraction(ex.route, ex.dt, band)
    assert np.all(frac > 0.75), frac
    # the three axes are nearly uncorrelated
    c = np.corrcoef(ex.route.T)
    assert np.abs(c[np.triu_indices(3, 1)]).max() < 0.3


def test_axes_subset_and_determinism():
    a = design_excitation(0.01, 30.0, axes="z", band_hz=(0.2, 2.0))
    b = design_excitation(0.01, 30.0, axes="z", band_hz=(0.2, 2.0))
    assert np.array_equal(a.route, b.route)  # Schroeder phases: no randomness
    assert np.all(a.route[:, :2] == 0) and np.abs(a.route[:, 2]).max() > 0.05
    r1 = design_excitation(0.01, 30.0, phases="random", rng=np.random.default_rng(7))
    r2 = design_excitation(0.01, 30.0, phases="random", rng=np.random.default_rng(7))
    assert np.array_equal(r1.route, r2.route)


@pytest.mark.parametrize(
    ("kwargs", "where"),
    [
        ({"band_hz": (0.1, 80.0)}, "band_hz"),
        ({"band_hz": (2.0, 1.0)}, "band_hz"),
        ({"amplitude": -1.0}, "amplitude"),
        ({"max_speed": float("nan")}, "max_speed"),
        ({"axes": "xw"}, "axes"),
        ({"kind": "chirp"}, "kind"),
        ({"band_hz": (0.1, 0.12)}, "band_hz"),
    ],
)
def test_bad_arguments_name_the_argument(kwargs, where):
    with pytest.raises(InputError) as err:
        design_excitation(0.01, 20.0, **kwargs)
    assert err.value.where == where


def test_too_short_duration():
    with pytest.raises(InputError) as err:
        design_excitation(0.01, 2.0)
    assert err.value.where == "duration"


@settings(max_examples=12, deadline=None)
@given(
    dt=st.sampled_from([0.005, 0.01, 0.02]),
    duration=st.floats(10.0, 40.0),
    amplitude=st.floats(0.05, 2.0),
    max_speed=st.floats(0.1, 5.0),
    max_accel=st.floats(0.2, 10.0),
    kind=st.sampled_from(["multisine", "prbs"]),
)
def test_limits_always_hold(dt, duration, amplitude, max_speed, max_accel, kind):
    ex = design_excitation(
        dt,
        duration,
        kind=kind,
        band_hz=(0.2, 2.0),
        amplitude=amplitude,
        max_speed=max_speed,
        max_accel=max_accel,
        rng=np.random.default_rng(0),
    )
    _check_limits(ex, amplitude, max_speed, max_accel)


def test_cli_excite_writes_csv(tmp_path, capsys):
    out = tmp_path / "exc.csv"
    rc = main(
        [
            "excite",
            "--dt",
            "0.01",
            "--duration",
            "30",
            "--band",
            "0.1",
            "3",
            "--amplitude",
            "0.4",
            "--max-speed",
            "1.5",
            "--max-accel",
            "3",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "crest factor" in text and "peak speed" in text
    header = out.read_text().splitlines()[0].split(",")
    assert header == ["t", "ref_x", "ref_y", "ref_z", "setpoint_x", "setpoint_y", "setpoint_z"]
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    ex = design_excitation(
        0.01, 30.0, band_hz=(0.1, 3.0), amplitude=0.4, max_speed=1.5, max_accel=3.0
    )
    assert np.array_equal(data[:, 1:4], ex.route) and np.array_equal(data[:, 4:], data[:, 1:4])
    assert np.allclose(data[:, 0], np.arange(3001) * 0.01, atol=1e-12)


def test_cli_excite_bad_input_writes_nothing(tmp_path, capsys):
    out = tmp_path / "exc.csv"
    rc = main(
        ["excite", "--dt", "0.01", "--duration", "30", "--band", "0.1", "90", "--out", str(out)]
    )
    assert rc == 2
    assert "--band" in capsys.readouterr().err
    assert not out.exists() and list(tmp_path.iterdir()) == []
